"""Fig. 5 of ROMS (parameter study) under the Table II protocol, on the validation part only.

Every panel is a sweep (:func:`dynlcd.experiments.sweep`) of
:func:`~dynlcd.experiments.roms_table2.roms_point`, one certified ROMS run
per point, cached per point (the points Table II already ran are read from
the cache; with ``client=`` the others run as Dask tasks; an interrupted
study resumes):

(a) the full version over Table II's final λ1 × λ2 grid (fractions of
    λ_max, edge extensions included) at ``s_ref``, and each regulariser
    alone on its own grid;
(b) the sequence length over the full version's final s grid, at the λ each
    score chose;
(c) block-aligned query sequences that do not overlap (stride s) against
    50 % overlap (stride s/2), at ``s_ref`` and the chosen λ;
(d) the full version on each modality alone, on their ensemble and on the
    feature set chosen for Table II.

Every point is reported for the paper's score and the order-aware one, with
its count, Wilson interval and certified solves. The test part is never
touched.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from dynlcd._presets import Presets
from dynlcd.experiments import roms_table2
from dynlcd.experiments._base import Table, cached, grid, resolve_conf, sweep

__all__ = ["Conf", "confs", "main", "verdicts"]


@dataclass(frozen=True)
class Conf:
    """Settings of the parameter study.

    Attributes
    ----------
    table2 : roms_table2.Conf
        The Table II conf whose validation part, features, grids and choices the study uses.
    modalities : tuple of str
        Single modalities of study (d).
    scores : tuple of str
        Score variants reported (see :func:`dynlcd.roms.score_names`).
    """

    table2: roms_table2.Conf = field(default_factory=lambda: roms_table2.confs["full"])
    modalities: tuple = ("intensity", "ldb", "gist", "hog")
    scores: tuple = ("paper", "diagonal")


confs = Presets("roms_fig5 experiment", {
    "full": Conf(),
    "smoke": Conf(table2=roms_table2.confs["smoke"], modalities=("hog", "intensity")),
})

_KEEP = ("score", "f1", "f2", "lam1", "lam2", "s", "r100", "k100", "n", "ci_lo", "ci_hi", "ap", "acc", "alt_r100",
         "alt_k100", "certified", "n_solves", "gap_max", "cert_r100", "cert_k100", "cert_n", "curve")


_COLUMNS = ("modalities", "pca", "f1", "f2", "s", "stride")


def _sweep(conf: Conf, pcs: list, *, client, cache_dir, use_cache) -> Table:
    """Points as one sweep: a row per point and score in ``conf.scores`` (summaries, no per-query arrays)."""
    rows = sweep(roms_table2.roms_point, list(dict.fromkeys(pcs)), client=client, columns=_COLUMNS,
                 cache_dir=cache_dir, use_cache=use_cache)
    return Table({k: r[k] for k in (*_COLUMNS, *_KEEP) if k in r} for r in rows if r["score"] in conf.scores)


def _run(conf: Conf, t2: dict, cache_dir, client=None, use_cache: bool = True) -> dict:
    c2 = conf.table2
    feats = t2["chosen_features"]
    base = roms_table2.PointConf(c2, feats["modalities"], int(feats["pca"]), f1=0.0, f2=0.0, s=c2.s_ref)
    kw = dict(client=client, cache_dir=cache_dir, use_cache=use_cache)
    g = t2["lambda_grids"]
    # (a) the full version's final grid, and each regulariser alone on its own
    single = [replace(base, f1=a) for a in g["l21"]["f1"]] + [replace(base, f2=b) for b in g["g1"]["f2"]]
    ta = _sweep(conf, grid(base, f1=g["full"]["f1"], f2=g["full"]["f2"]) + single, **kw)
    fig_a = Table(r for r in ta if r["f1"] and r["f2"])
    a_single = Table(r for r in ta if not (r["f1"] and r["f2"]))
    # the λ and s grid each score chose for the full version (Table II's choices, on this validation part)
    ch = {sc: next(c for c in t2["choices"] if c["row"] == f"{roms_table2.VARIANT_ROWS['full']}, {sc}")
          for sc in conf.scores}
    lam = {sc: (float(ch[sc]["f1"]), float(ch[sc]["f2"])) for sc in conf.scores}
    s_grid = {sc: [int(x) for x in str(ch[sc]["s_grid"]).split(", ")] for sc in conf.scores}
    # (b) sequence length at that λ
    tb = _sweep(conf, [replace(base, f1=lam[sc][0], f2=lam[sc][1], s=s) for sc in conf.scores for s in s_grid[sc]],
                **kw)
    fig_b = Table(r for sc in conf.scores for r in tb
                  if r["score"] == sc and (r["f1"], r["f2"]) == lam[sc] and r["s"] in s_grid[sc])
    # (c) overlap of block-aligned queries, (d) modality, at s_ref and the chosen λ
    s = c2.s_ref
    tc = _sweep(conf, [replace(base, f1=lam[sc][0], f2=lam[sc][1], stride=k) for sc in conf.scores
                       for k in (s, max(1, s // 2))], **kw)
    fig_c = Table(dict(r, overlap="no overlap" if r["stride"] == s else "50 % overlap") for sc in conf.scores
                  for r in tc if r["score"] == sc and (r["f1"], r["f2"]) == lam[sc])
    # each modality alone, their ensemble, and the set chosen for Table II
    names = list(dict.fromkeys([*conf.modalities, "+".join(conf.modalities), feats["modalities"]]))
    td = _sweep(conf, [replace(base, modalities=m, f1=lam[sc][0], f2=lam[sc][1]) for sc in conf.scores
                       for m in names], **kw)
    fig_d = Table(dict(r, modality=r["modalities"], multimodal="+" in r["modalities"]) for sc in conf.scores
                  for r in td if r["score"] == sc and (r["f1"], r["f2"]) == lam[sc])
    # every solve behind the figure, once per point (rows of one point share its solves)
    seen = {}
    for r in [*ta, *tb, *tc, *td]:
        seen[tuple(r[k] for k in _COLUMNS)] = (
            r["certified"], r["n_solves"])
    solves = {"certified": sum(k for k, _ in seen.values()), "n": sum(n for _, n in seen.values()),
              "points": len(seen)}
    return {"a": fig_a, "a_single": a_single, "b": fig_b, "c": fig_c, "d": fig_d,
            "chosen_lambda": {k: list(v) for k, v in lam.items()},
            "choices": {sc: {k: ch[sc][k] for k in ("lam_how", "lam_edge", "lam_extended", "s_how", "s_edge")}
                        for sc in conf.scores},
            "n_val": t2["n_val"], "first": t2["first"], "places": t2["places"], "windows": t2["windows"],
            "gap_tol": t2["gap_tol"], "chosen_features": feats, "solves": solves, "s_ref": s,
            "n_queries": len(t2["starts"]["validation"])}


def main(conf: Conf | str = "full", *, data_root=None, cache_dir=None, progress: bool = False,
         use_cache: bool = True, client=None, **table2_overrides):
    """Run (or read from the cache) the study; returns tables ``a``, ``a_single``, ``b``, ``c``, ``d`` and ``solves``.

    ``data_root`` and ``table2_overrides`` (``first``, ``places``, …) replace
    fields of the Table II conf. ``client`` (:func:`dynlcd.parallel.client`)
    runs every panel's points, and those of the Table II run, as Dask tasks;
    the results equal the serial ones.
    """
    conf = resolve_conf(conf, confs)
    if data_root is not None:
        table2_overrides["data_root"] = str(data_root)
    if table2_overrides:
        conf = replace(conf, table2=resolve_conf(conf.table2, {}, **table2_overrides))
    t2 = roms_table2.main(conf.table2, cache_dir=cache_dir, progress=progress, use_cache=use_cache, client=client)
    out = cached("roms_fig5", conf, lambda: _run(conf, t2, cache_dir, client, use_cache), cache_dir=cache_dir,
                 use_cache=use_cache, inputs=roms_table2.inputs(conf.table2))
    for k in ("a", "a_single", "b", "c", "d"):
        out[k] = Table(out[k])
    return out


# --------------------------------------------------------------- verdicts


def _pct(r) -> str:
    return f"{100 * r['r100']:.1f} % ({r['k100']}/{r['n']}, 95 % CI {100 * r['ci_lo']:.1f}–{100 * r['ci_hi']:.1f})"


def _best(rows):
    return max(rows, key=lambda r: (r["r100"], r["ap"]))


def verdicts(result: dict) -> Table:
    """One verdict per Fig. 5 claim and score, computed from the result (never typed in a notebook).

    Rules (each has a unit test):

    * **5a, both regularisers needed, G1 weighted more**: reproduced when the
      best point of the λ1 × λ2 grid recalls more queries than the best
      single-regulariser point and has λ2 > λ1; the text says whether the
      two are clearly apart (Wilson intervals) or within noise;
    * **5b, longer sequences perform better**: reproduced when recall never
      falls as s grows and the longest s recalls more than the shortest
      (flat at zero is no gain);
    * **5c, overlap barely matters**: reproduced when the AP of no overlap
      and of 50 % overlap differ by at most 0.05;
    * **5d, the ensemble is best**: reproduced when the best multimodal set
      (the ensemble of the studied modalities, or the set chosen for Table
      II) recalls at least as much as the best single modality.

    Returns
    -------
    Table
        Columns ``item, paper_value, ours, data, settings, status, why``:
        the keyword arguments of :func:`dynlcd.scorecard.claim`.
    """
    from dynlcd import scorecard

    rows = []
    data = (f"Nordland validation part of places {result['first']}–{result['first'] + result['places'] - 1} "
            f"({result['n_val']} places, {result['n_queries']} queries at random offsets, correct within "
            f"±{result['windows'][0]} places)")

    def add(item, **kw):
        rows.append({"item": item, "paper_value": scorecard.paper_value("002", item.split(",")[0]), "data": data,
                     **kw})

    a, single, b, c, d = (Table(result[k]) for k in ("a", "a_single", "b", "c", "d"))
    for sc in result["chosen_lambda"]:
        ch = result.get("choices", {}).get(sc, {})
        # 5a
        if a.where(score=sc) and single.where(score=sc):
            best, one = _best(a.where(score=sc)), _best(single.where(score=sc))
            ok = best["k100"] > one["k100"] and best["lam2"] > best["lam1"]
            apart = best["ci_lo"] > one["ci_hi"]
            why = "" if ok else ("the best grid point does not recall more than one regulariser alone"
                                 if best["k100"] <= one["k100"] else "the best grid point has lam2 <= lam1")
            add(f"Fig. 5a, both regularisers needed, G1 weighted more ({sc} score)",
                ours=f"best lam1/lam1_max={best['f1']:g}, lam2/lam2_max={best['f2']:g} (lam1={best['lam1']:.3g}, "
                     f"lam2={best['lam2']:.3g}): {_pct(best)} vs one regulariser {_pct(one)}"
                     f" ({'clearly apart' if apart else 'intervals overlap'})"
                     + (f"; choice by {ch['lam_how']}" if ch.get("lam_how", "recall") != "recall" else ""),
                status="reproduced" if ok else "differs", why=why,
                settings=f"{len(a.where(score=sc))}-point grid of fractions of lambda_max, s={result['s_ref']}")
        # 5b
        bb = sorted(b.where(score=sc), key=lambda r: r["s"])
        if len(bb) >= 2:
            ks = [r["k100"] for r in bb]
            ok = all(y >= x for x, y in zip(ks, ks[1:], strict=False)) and ks[-1] > ks[0]
            add(f"Fig. 5b, longer sequences perform better ({sc} score)",
                ours=", ".join(f"s={r['s']}: {_pct(r)}" for r in bb), status="reproduced" if ok else "differs",
                why="" if ok else ("recall is zero at every s" if not any(ks) else
                                   "recall does not grow with s under this score"),
                settings=f"lam1/lam1_max={bb[0]['f1']:g}, lam2/lam2_max={bb[0]['f2']:g}")
        # 5c
        cc = {r["overlap"]: r for r in c.where(score=sc)}
        if len(cc) == 2:
            diff = abs(cc["no overlap"]["ap"] - cc["50 % overlap"]["ap"])
            ok = diff <= 0.05
            add(f"Fig. 5c, overlap gives almost identical performance ({sc} score)",
                ours=f"AP {cc['no overlap']['ap']:.3f} (none, {cc['no overlap']['n']} queries) vs "
                     f"{cc['50 % overlap']['ap']:.3f} (50 %, {cc['50 % overlap']['n']} queries)",
                status="reproduced" if ok else "differs", why="" if ok else f"AP differs by {diff:.3f} > 0.05",
                settings=f"block-aligned starts, stride s and s/2, s={result['s_ref']}")
        # 5d
        dd = d.where(score=sc)
        if dd:
            multi = [r for r in dd if r["multimodal"]]
            singles = [r for r in dd if not r["multimodal"]]
            best1 = _best(singles) if singles else None
            bestm = _best(multi) if multi else None
            ok = bestm is not None and best1 is not None and bestm["k100"] >= best1["k100"]
            if ok:
                why = ""
            elif bestm is None or best1 is None:
                why = "no ensemble among the feature sets studied" if bestm is None else "no single modality studied"
            else:
                why = (f"the best ensemble ({bestm['modality']}) recalls less than the best single modality "
                       f"({best1['modality']})")
            add(f"Fig. 5d, the ensemble of modalities is best ({sc} score)",
                ours=", ".join(f"{r['modality']}: {_pct(r)}" for r in dd), status="reproduced" if ok else "differs",
                why=why, settings=f"full ROMS, PCA {result['chosen_features']['pca']}, s={result['s_ref']}")
    return Table(rows)
