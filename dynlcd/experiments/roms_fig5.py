"""Fig. 5 of ROMS (parameter study) under the Table II protocol, on the validation part only.

(a) λ1 × λ2 of the full version and (b) the sequence length come from the
validation runs of :mod:`dynlcd.experiments.roms_table2` (same queries at
random offsets, same features); (c) compares query sequences that do not
overlap (stride s) with 50 % overlap (stride s/2); (d) runs the full
version on each modality alone and on the chosen feature set. Every point
is reported for the paper's score and for the order-aware one, with its
count and Wilson interval. The test part is never touched.

(a) and (b) are sweeps (:func:`dynlcd.experiments.sweep`) of
:func:`~dynlcd.experiments.roms_table2.validation_point`, one ROMS run per
(λ1, λ2, s), cached per point: the points Table II already ran are read from
the cache, the others run here or, with ``client=``, as Dask tasks, and an
interrupted study resumes.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dynlcd.experiments import roms_table2
from dynlcd.experiments._base import Table, cached, grid, resolve_conf, sweep

__all__ = ["Conf", "confs", "main"]


@dataclass(frozen=True)
class Conf:
    """Settings of the parameter study.

    Attributes
    ----------
    table2 : roms_table2.Conf
        The Table II conf whose validation runs give (a) and (b) and whose
        choices (features, λ) the other studies use.
    modalities : tuple of str
        Single modalities of study (d).
    scores : tuple of str
        Score variants reported (see :func:`dynlcd.roms.score_names`).
    """

    table2: roms_table2.Conf = field(default_factory=lambda: roms_table2.confs["full"])
    modalities: tuple = ("intensity", "ldb", "gist", "hog")
    scores: tuple = ("paper", "diagonal")


confs = {
    "full": Conf(),
    "smoke": Conf(table2=roms_table2.confs["smoke"], modalities=("hog",)),
}


def _sweep(conf: Conf, points: list, *, client, cache_dir, use_cache) -> Table:
    """Validation points as one sweep: a row per point and score in ``conf.scores``, with its λ1, λ2 and s."""
    rows = sweep(roms_table2.validation_point, list(dict.fromkeys(points)), client=client,
                 columns=("lam1", "lam2", "s"), cache_dir=cache_dir, use_cache=use_cache)
    return Table(r for r in rows if r["score"] in conf.scores)


def _run(conf: Conf, t2: dict, cache_dir, client=None, use_cache: bool = True) -> dict:
    c2 = conf.table2
    lams = [float(x) for x in c2.lambda_grid]
    feats = t2["chosen_features"]
    base = roms_table2.PointConf(c2, feats["modalities"], int(feats["pca"]), lam1=0.0, lam2=0.0, s=c2.s_ref)
    # (a): the full version's lambda grid at s_ref, and each regulariser alone, per score
    single = [replace(base, lam1=a) for a in lams] + [replace(base, lam2=b) for b in lams]
    ta = _sweep(conf, grid(base, lam1=lams, lam2=lams) + single, client=client, cache_dir=cache_dir,
                use_cache=use_cache)
    keep = ("score", "lam1", "lam2", "r100", "ap")
    fig_a = [{k: r[k] for k in keep} for r in ta if r["lam1"] and r["lam2"]]
    lam_only = [{k: r[k] for k in keep} for r in ta if not r["lam1"] or not r["lam2"]]
    # the lambda each score chose for the full version
    chosen = {}
    for sc in conf.scores:
        rows = [r for r in fig_a if r["score"] == sc]
        best = max(rows, key=lambda r: (r["r100"], r["ap"]))
        chosen[sc] = (best["lam1"], best["lam2"])
    # (b): sequence length at that lambda, per score
    tb = _sweep(conf, [replace(base, lam1=chosen[sc][0], lam2=chosen[sc][1], s=s) for sc in conf.scores
                       for s in c2.seq_lens], client=client, cache_dir=cache_dir, use_cache=use_cache)
    fig_b = []
    for sc in conf.scores:
        for s in c2.seq_lens:
            r = next(r for r in tb if r["score"] == sc and (r["lam1"], r["lam2"], r["s"]) == (*chosen[sc], s))
            fig_b.append(dict(score=sc, s=s, lam1=r["lam1"], lam2=r["lam2"], r100=r["r100"], k100=r["k100"],
                              n=r["n"], ap=r["ap"], ci=r["r100_ci"], curve=r["curve"]))
    # (c), (d): at the chosen lambda, here
    # (b): sequence length at that lambda (validation rows of table2, or run here)
    maps, queries = roms_table2.load_images(c2)
    N = len(maps)
    n_val = int(round(c2.val_fraction * N))
    starts = np.asarray(t2["starts"]["validation"])
    mods = t2["chosen_features"]["modalities"].split("+")
    raw = {k: roms_table2.raw_features(c2, k, maps, queries, cache_dir=cache_dir)
           for k in sorted(set(mods) | set(conf.modalities))}
    Xm, Xq = roms_table2._features(raw, mods, t2["chosen_features"]["pca"], n_val)
    Xm, Xq = Xm[:n_val], Xq[:n_val]
    fig_c, fig_d = [], []
    for sc in conf.scores:
        lam = chosen[sc]
        s = c2.s_ref
        for label, stride in (("no overlap", s), ("50 % overlap", max(1, s // 2))):
            st = np.arange(0, n_val - s + 1, stride)
            r = roms_table2._roms(Xm, Xq, st, s, *lam, c2)[sc]
            fig_c.append(dict(score=sc, overlap=label, r100=r["r100"], k100=r["k100"], n=r["n"], ap=r["ap"],
                              curve=r["curve"]))
        for name in dict.fromkeys(list(conf.modalities) + ["+".join(mods)]):
            ms = name.split("+")
            Ym, Yq = roms_table2._features(raw, ms, t2["chosen_features"]["pca"], n_val)
            r = roms_table2._roms(Ym[:n_val], Yq[:n_val], starts, s, *lam, c2)[sc]
            fig_d.append(dict(score=sc, modality=name, multimodal=len(ms) > 1, r100=r["r100"], k100=r["k100"],
                              n=r["n"], ap=r["ap"], curve=r["curve"]))
    return {"a": fig_a, "a_single": lam_only, "b": fig_b, "c": fig_c, "d": fig_d,
            "chosen_lambda": {k: list(v) for k, v in chosen.items()}, "n_val": n_val,
            "chosen_features": t2["chosen_features"]}


def main(conf: Conf | str = "full", *, data_root=None, cache_dir=None, progress: bool = False,
         use_cache: bool = True, client=None, **overrides):
    """Run (or read from the cache) the study; returns tables ``a``, ``a_single``, ``b``, ``c``, ``d``.

    ``data_root`` (optional) replaces the Table II conf's data folder.
    ``client`` (:func:`dynlcd.parallel.client`) runs the validation points
    of (a), (b) and of the Table II run as Dask tasks; the results equal the
    serial ones.
    """
    conf = resolve_conf(conf, confs, **overrides)
    if data_root is not None:
        conf = replace(conf, table2=replace(conf.table2, data_root=str(data_root)))
    t2 = roms_table2.main(conf.table2, cache_dir=cache_dir, progress=progress, use_cache=use_cache, client=client)
    out = cached("roms_fig5", conf, lambda: _run(conf, t2, cache_dir, client, use_cache),
                 inputs=roms_table2.inputs(conf.table2), cache_dir=cache_dir, use_cache=use_cache)
    for k in ("a", "a_single", "b", "c", "d"):
        out[k] = Table(out[k])
    return out
