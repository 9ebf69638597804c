"""Seed 004, Table I: salient SURF points against fixed partitions inside RTAB-Map's detector, cross-validated by place.

Every setting of :mod:`dynlcd.experiments.partition_surface` runs once per
detector setting in ``rules`` (presets of :data:`dynlcd.rtabmap.PRESETS`):
``"rtabmap"``, RTAB-Map's ``Parameters.h`` defaults, and ``"paper"``, what
seed 004 plausibly ran (its RTAB-Map releases compared an image's
descriptors with half the mean words per location). The choice of setting
is the paper's heuristic, made honest:

- the evaluated frames of each dataset are cut into ``n_folds`` folds along
  the route that share no place (:func:`dynlcd.experiments.place_cv.place_folds`);
- for each fold, the other folds are the validation part: a setting
  qualifies when it accepted at least ``min_true_loops`` true loops there
  with a precision whose Wilson 95 % lower bound is above chance, the
  qualifying ones are ranked by validation ``key`` (AP), and the choice is
  scored on the fold; with none qualifying the paper's default (20 x 20
  partitions, SURF at OpenCV's default 100) is scored, marked not chosen;
- Table I pools the folds: every test frame is scored by a setting chosen
  without it. The Spearman rank correlation between validation and test
  AP over the settings says whether validation predicted the test.

:func:`verdicts` turns a result into the page's claims, each rule written
there; :func:`result_box` is the page's opening.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field, replace

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments import partition_surface, place_cv
from dynlcd.experiments._base import Table, resolve_conf

__all__ = ["Conf", "confs", "conf_for", "main", "wilson", "precision_at_recall", "Result", "verdicts", "result_box",
           "bad_signatures", "PAPER", "FALLBACK"]

#: Table I of seed 004, precision in percent: {(dataset, method): value}.
PAPER = {("Lip6 Indoor", "salient"): 23.47, ("Lip6 Indoor", "fixed"): 24.25,
         ("New College", "salient"): 59.17, ("New College", "fixed"): 69.07,
         ("City Centre", "salient"): 95.75, ("City Centre", "fixed"): 91.85}

#: The paper's settings, scored (marked not chosen) where validation cannot choose.
FALLBACK = {"fixed": ("20x20", "20x20px"), "salient": ("SURF 100",)}


@dataclass(frozen=True)
class Conf:
    """Settings of Table I.

    Attributes
    ----------
    surface : partition_surface.Conf
        Data and candidates (its ``detector`` is set from ``rules``).
    rules : tuple of str
        Detector presets of :data:`dynlcd.rtabmap.PRESETS`; the first is
        RTAB-Map's defaults, the last the setting the verdicts judge.
    n_folds : int
        Folds along the route, disjoint in place.
    min_true_loops : int
        Accepted true loops a setting needs on validation (with a precision above chance).
    key : str
        Validation metric the choice maximises.
    n_boot, block, seed : int
        Moving-block bootstrap of the paired differences (blocks of ``block`` frames).
    """

    surface: partition_surface.Conf = field(default_factory=partition_surface.Conf)
    rules: tuple = ("rtabmap", "paper")
    n_folds: int = 4
    min_true_loops: int = 3
    key: str = "average_precision"
    n_boot: int = 2000
    block: int = 10
    seed: int = 0


confs = Presets("table1 experiment", {
    "smoke": Conf(surface=partition_surface.confs["smoke"], n_boot=500),
    "full": Conf(surface=partition_surface.confs["full"]),
})


def conf_for(conf: Conf | str = "smoke", *, data_root: str | None = None) -> Conf:
    """A preset (or conf) with the real-data folder set (a location, not a setting: the preset's numbers stay)."""
    c = resolve_conf(conf, confs)
    return c if data_root is None else replace(c, surface=replace(c.surface, data_root=str(data_root)))


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a proportion ``k / n`` at normal quantile ``z``: :func:`dynlcd.metrics.wilson_interval`.

    ``(0, 1)`` when n = 0 (no accepted loop: every precision is plausible).

    Examples
    --------
    >>> [round(x, 3) for x in wilson(17, 18)]
    [0.742, 0.99]
    """
    from dynlcd import metrics

    return metrics.wilson_interval(k, n, metrics.z_to_level(z))


def precision_at_recall(scores, correct, has_loop, recall: float) -> float:
    """Best precision among thresholds reaching at least ``recall`` (NaN if none does)."""
    from dynlcd import metrics

    if not np.isfinite(recall):
        return float("nan")
    c = metrics.pr_curve(scores, correct, has_loop)
    ok = c.recall >= recall - 1e-12
    return float(c.precision[ok].max()) if ok.any() else float("nan")


@dataclass
class Result:
    """Table I and what it rests on.

    Attributes
    ----------
    table : Table
        One row per (rules, dataset, method), pooled over the folds' test frames.
    choices : Table
        One row per (rules, dataset, method, fold): the setting chosen on the
        other folds (``chosen`` False: none passed the bar, the paper's
        default was scored), its validation counts, ``spearman``, ``test_rank``.
    comparison : Table
        Per (rules, dataset): fixed minus salient on the same test frames,
        precision and AP, each with its bootstrap interval.
    surface : dict
        ``{rules: Table}``: every setting over all evaluated frames (``split="all"``).
    data : Table
        Per dataset: what it is, frames evaluated, dropped at fold seams, chance.
    conf : Conf
    """

    table: Table
    choices: Table
    comparison: Table
    surface: dict
    data: Table
    conf: Conf


def _fallback(rows: list[dict], method: str) -> int | None:
    names = [r["setting"] for r in rows]
    for want in FALLBACK[method]:
        if want in names:
            return names.index(want)
    return 0 if rows else None


def _summary(rows: list[dict]) -> Table:
    """Every setting over all its evaluated frames, in the surface plot's columns."""
    out = []
    for r in rows:
        m = place_cv.scores(r, np.arange(len(r["scores"])))
        out.append(dict(dataset=r["dataset"], method=r["method"], setting=r["setting"], coverage=r["coverage"],
                        split="all", descriptors=r["descriptors"], tp=m["tp"], n_accepted=m["accepted"],
                        precision=m["precision"], average_precision=m["average_precision"],
                        recall_at_full_precision=m["recall_at_full_precision"], n_bad=m["n_bad"],
                        n_frames=m["n_frames"], map_bad=r["map_bad"], map_merged=r["map_merged"],
                        map_frames=r["map_frames"]))
    return Table(out)


def main(conf: Conf | str = "smoke", *, cache_dir: str | os.PathLike | None = None, progress: bool = False,
         use_cache: bool = True, **overrides) -> Result:
    """Run the surface under every rule set, cross-validate the choice by place, pool Table I."""
    from dynlcd.rtabmap import PRESETS

    conf = resolve_conf(conf, confs, **overrides)
    bad = sorted(set(conf.rules) - set(PRESETS))
    if bad or not conf.rules:
        raise ValueError(f"rules: expected presets of dynlcd.rtabmap.PRESETS {sorted(PRESETS)}, got {list(conf.rules)}")
    if conf.n_folds < 2 or conf.min_true_loops < 1:
        raise ValueError(f"n_folds, min_true_loops: expected >= 2 and >= 1, got {conf.n_folds}, {conf.min_true_loops}")
    runs = {rules: partition_surface.main(replace(conf.surface, detector=rules), cache_dir=cache_dir,
                                          progress=progress, use_cache=use_cache) for rules in conf.rules}
    info = partition_surface.places(conf.surface)
    folds = {ds: place_cv.place_folds(d["places"], conf.n_folds, d["order"]) for ds, d in info.items()}
    data = Table(dict(dataset=ds, describe=d["describe"], frames=len(d["frames"]),
                      dropped=int((folds[ds] < 0).sum()), folds=conf.n_folds, chance=float(np.mean(d["chance"])),
                      disjoint=place_cv.disjoint(d["places"], folds[ds])) for ds, d in info.items())
    table: list[dict] = []
    choices: list[dict] = []
    comparison: list[dict] = []
    surfaces: dict[str, Table] = {}
    for rules, rows in runs.items():
        surfaces[rules] = _summary(rows)
        for ds, d in info.items():
            pooled = {}
            for method in ("salient", "fixed"):
                cand = [r for r in rows if r["dataset"] == ds and r["method"] == method]
                if not cand:
                    continue
                ch, test = place_cv.cross_validate(cand, folds[ds], d["chance"], key=conf.key,
                                                   min_true_loops=conf.min_true_loops,
                                                   fallback=_fallback(cand, method))
                choices.extend(dict(rules=rules, dataset=ds, method=method, **c) for c in ch)
                pooled[method] = test
                used = Counter(cand[int(i)]["setting"] for i in test["setting"]) if len(test["frames"]) else Counter()
                s, c, h, a = test["scores"], test["correct"].astype(bool), test["has_loop"].astype(bool), \
                    test["accepted"].astype(bool)
                tp, acc = int((a & c).sum()), int(a.sum())
                lo, hi = wilson(tp, acc)
                from dynlcd import metrics

                table.append(dict(
                    rules=rules, dataset=ds, method=method,
                    setting=", ".join(f"{k} ({v} frames)" for k, v in used.most_common()) if used else "none",
                    main_setting=used.most_common(1)[0][0] if used else None,
                    chosen_folds=int(sum(x["chosen"] for x in ch)), folds=len(ch),
                    precision=tp / acc if acc else float("nan"), tp=tp, accepted=acc, wilson_lo=lo, wilson_hi=hi,
                    average_precision=metrics.average_precision(s, c, h),
                    recall_at_full_precision=metrics.recall_at_full_precision(s, c, h),
                    n_frames=int(len(s)), n_loops=int(h.sum()), n_bad=int(test["bad"].astype(bool).sum()),
                    descriptors=float(np.mean([cand[int(i)]["descriptors"] for i in test["setting"]]))
                    if len(test["setting"]) else float("nan"),
                    spearman_median=float(np.nanmedian([x["spearman"] for x in ch]))
                    if np.isfinite([x["spearman"] for x in ch]).any() else float("nan"),
                    paper=PAPER[("Lip6 Indoor", method)]))
            if len(pooled) == 2 and np.array_equal(pooled["fixed"]["frames"], pooled["salient"]["frames"]):
                f_, s_ = ({k: np.asarray(v, bool) if k in ("correct", "has_loop", "accepted") else v
                           for k, v in pooled[m].items()} for m in ("fixed", "salient"))
                row = dict(rules=rules, dataset=ds)
                for measure in ("precision", "average_precision"):
                    dv, lo, hi = place_cv.paired_difference(f_, s_, measure, n_boot=conf.n_boot, block=conf.block,
                                                            seed=conf.seed)
                    row.update({f"{measure}_diff": dv, f"{measure}_lo": lo, f"{measure}_hi": hi})
                row["verdict"] = _order_verdict(row)
                comparison.append(row)
    return Result(Table(table), Table(choices), Table(comparison), surfaces, data, conf)


def _order_verdict(row: dict) -> str:
    """Fixed vs salient on the paper's measure: ahead / behind when the interval of the difference excludes 0."""
    d, lo, hi = row["precision_diff"], row["precision_lo"], row["precision_hi"]
    if not np.isfinite(d):
        return "inconclusive: a method accepted no loop"
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo <= 0 <= hi:
        return "inconclusive: the interval of the difference spans 0"
    return "fixed ahead" if lo > 0 else "salient ahead"


def _row(rows, **eq):
    return next((r for r in rows if all(r.get(k) == v for k, v in eq.items())), None)


def _pct(r) -> str:
    if r is None:
        return "not run"
    if not r["accepted"]:
        return f"no loop accepted (0/0; {r['n_bad']}/{r['n_frames']} bad signatures)"
    return (f"{100 * r['precision']:.1f} % ({r['tp']}/{r['accepted']}, 95 % CI {100 * r['wilson_lo']:.0f}-"
            f"{100 * r['wilson_hi']:.0f} %)")


def verdicts(result: Result) -> list[dict]:
    """The page's claims as keyword arguments of :func:`dynlcd.scorecard.claim`, one rule each.

    Judged under the last detector setting of ``conf.rules`` (the paper's
    plausible one), on the real corridor, the stand-in for Lip6 Indoor:

    - a Table I cell (L6I, per method) is *reproduced* when the paper's
      precision lies inside our Wilson 95 % interval, else it *differs*
      (other data; under RTAB-Map's defaults the share of bad signatures is
      given as the reason when no loop was accepted);
    - "fixed partitioning beats salient points" is *reproduced* when the
      bootstrap interval of (fixed - salient) precision lies above 0,
      *differs* when below, *inconclusive* when it spans 0 or a method
      accepted nothing;
    - "the heuristic finds 20 x 20 partitions best" (the paper's reading: a
      grid of 20 x 20) is *reproduced* when most folds chose a 20 x 20 grid
      on validation, *inconclusive* when no fold passed the bar, else it
      *differs*; the validation-test rank correlation is given beside it;
    - New College and City Centre are *not reproducible here* (not in the
      data folder).
    """
    from dynlcd import scorecard

    conf = result.conf
    judge, default = conf.rules[-1], conf.rules[0]
    ds = "real corridor"
    d = _row(result.data, dataset=ds)
    data = d["describe"] + f"; {conf.n_folds} folds disjoint in place" if d else "real corridor not found"
    out = []
    for method, label in (("salient", "salient points"), ("fixed", "fixed partitioning")):
        r, r0 = _row(result.table, rules=judge, dataset=ds, method=method), _row(result.table, rules=default,
                                                                                 dataset=ds, method=method)
        paper = PAPER[("Lip6 Indoor", method)]
        if r is None:
            out.append(dict(paper="004", item=f"Table I, L6I, {label}, precision", paper_value=f"{paper} %",
                            ours="not run", data=data, settings="-", status="not reproducible here",
                            why="the corridor (the stand-in for Lip6 Indoor) is not in the data folder"))
            continue
        inside = r["accepted"] > 0 and r["wilson_lo"] <= paper / 100 <= r["wilson_hi"]
        why = "" if inside else (
            f"the paper's {paper} % lies outside our 95 % interval ({100 * r['wilson_lo']:.0f}-"
            f"{100 * r['wilson_hi']:.0f} %), on other data than Lip6 Indoor"
            if r["accepted"] else f"no loop accepted on the test frames ({r['n_bad']}/{r['n_frames']} bad signatures)")
        if r0 is not None and r0 is not r:
            why += (f"; under RTAB-Map's defaults ({default!r}): {_pct(r0)}" if why else "")
        out.append(dict(paper="004", item=f"Table I, L6I, {label}, precision",
                        paper_value=scorecard.paper_value("004", f"Table I, Lip6 Indoor, {label}"),
                        ours=_pct(r) + (f"; RTAB-Map's defaults: {_pct(r0)}" if r0 is not None and r0 is not r else ""),
                        data=data, settings=f"detector {judge!r}; setting chosen per fold on the others: "
                                            f"{r['setting']}", status="reproduced" if inside else "differs", why=why))
    cmp_ = _row(result.comparison, rules=judge, dataset=ds)
    if cmp_ is not None:
        v = cmp_["verdict"]
        status = {"fixed ahead": "reproduced", "salient ahead": "differs"}.get(v, "inconclusive")
        out.append(dict(paper="004", item="Table I, L6I: fixed partitioning beats salient points",
                        paper_value=scorecard.paper_value("004", "Table I, Lip6 Indoor, fixed partitioning ahead of "
                                                                 "salient points"),
                        ours=(f"precision fixed - salient {_signed(cmp_['precision_diff'])} [{_signed(cmp_['precision_lo'])}, "
                              f"{_signed(cmp_['precision_hi'])}], AP {_signed(cmp_['average_precision_diff'])} "
                              f"[{_signed(cmp_['average_precision_lo'])}, {_signed(cmp_['average_precision_hi'])}]"),
                        data=data, settings=f"detector {judge!r}; the same test frames; moving-block bootstrap "
                                            f"({conf.block} frames, {conf.n_boot} resamples)",
                        status=status, why="" if status == "reproduced" else v.split(": ", 1)[-1]))
    ch = [c for c in result.choices if c["rules"] == judge and c["dataset"] == ds and c["method"] == "fixed"]
    chosen = [c["setting"] for c in ch if c["chosen"]]
    rho = [c["spearman"] for c in ch]
    rho_txt = "validation-test Spearman " + ", ".join("nan" if not np.isfinite(x) else f"{x:+.2f}" for x in rho)
    if not ch:
        status, why, ours = "not reproducible here", "the corridor is not in the data folder", "not run"
    elif not chosen:
        status, why = "inconclusive", f"no setting passed the bar on any fold's validation part ({rho_txt})"
        ours = "no choice"
    else:
        grids = Counter(s.split(", window")[0] for s in chosen)
        top, n_top = grids.most_common(1)[0]
        ok = top == "20x20" and n_top > len(ch) / 2
        status = "reproduced" if ok else "differs"
        why = "" if ok else f"most folds chose {top} ({n_top}/{len(ch)}); {rho_txt}"
        ours = f"chosen per fold: {', '.join(c['setting'] or 'none' for c in ch)} ({rho_txt})"
    out.append(dict(paper="004", item="Sec. 4, the heuristic finds 20 x 20 partitions best",
                    paper_value=scorecard.paper_value("004", "Sec. 4, the heuristic finds 20 x 20 partitions best"),
                    ours=ours, data=data,
                    settings=(f"'20 x 20' read as a grid of 20 x 20 partitions (the paper's Sec. 3.4); grids "
                              f"{list(conf.surface.counts)} x windows {list(conf.surface.coverages)}; bar: >= "
                              f"{conf.min_true_loops} true loops and a Wilson lower bound above chance; rank by "
                              f"{conf.key.replace('_', ' ')}"), status=status, why=why))
    for col, short in (("New College", "NC"), ("City Centre", "CiC")):
        for label in ("salient points", "fixed partitioning"):
            out.append(dict(paper="004", item=f"Table I, {short}, {label}, precision",
                            paper_value=scorecard.paper_value("004", f"Table I, {col}, {label}"), ours="not run",
                            data="none", settings="-", status="not reproducible here",
                            why=f"{col} is not in our data folder" + (
                                " (and the paper says it has no real ground truth)" if col == "New College" else "")))
    return out


def _signed(x) -> str:
    return "nan" if x is None or not np.isfinite(x) else f"{x:+.3f}"


def result_box(result: Result) -> str:
    """The page's opening: Table I under both detector settings beside the paper's, and the verdicts."""
    conf = result.conf
    lines = ["**Table I, precision at the acceptance threshold** (the paper's measure) on the test frames of "
             f"{conf.n_folds} folds disjoint in place, each scored by the setting chosen on the other folds:", ""]
    rows = []
    for r in result.table:
        rows.append({"detector": r["rules"], "data": r["dataset"], "method": r["method"],
                     "paper % (Lip6 Indoor)": f"{r['paper']:.2f}", "ours": _pct(r),
                     "AP": r["average_precision"], "descriptors / image": r["descriptors"],
                     "settings used": r["setting"]})
    lines.append(Table(rows).to_markdown(digits=3))
    lines.append("")
    for c in result.comparison:
        lines.append(f"* {c['rules']!r}, {c['dataset']}: fixed - salient precision {_signed(c['precision_diff'])} "
                     f"[{_signed(c['precision_lo'])}, {_signed(c['precision_hi'])}]: **{c['verdict']}**.")
    from dynlcd.rtabmap import PRESETS

    d0 = PRESETS[conf.rules[0]]
    thr = int(d0.bad_sign_ratio * d0.max_features) if d0.max_features else None
    if thr is not None:
        worst = [r for r in result.table if r["rules"] == conf.rules[0]]
        each = "; ".join(f"{r['dataset']}, {r['method']} ({r['descriptors']:.0f} descriptors an image): "
                         f"{r['n_bad']}/{r['n_frames']}" for r in worst)
        lines.append(f"* Under RTAB-Map's defaults an image with fewer than {thr} descriptors "
                     f"(`Kp/BadSignRatio` {d0.bad_sign_ratio:g} x `Kp/MaxFeatures` {d0.max_features}) is a bad "
                     f"signature: no words, no search. Bad test frames: {each}.")
    from dynlcd.experiments._pages import result_admonition

    return result_admonition(lines, [v for v in verdicts(result) if v["status"] != "not reproducible here"])


def bad_signatures(result: Result) -> Table:
    """Why a detector setting detects nothing: per (rules, dataset, setting), descriptors per image against the
    bad-signature threshold, and the share of images that were bad signatures (mapping and search)."""
    from dynlcd.rtabmap import PRESETS

    rows = []
    for rules, surf in result.surface.items():
        cfg = PRESETS[rules]
        thr = (f"{int(cfg.bad_sign_ratio * cfg.max_features)} (Kp/BadSignRatio x Kp/MaxFeatures)" if cfg.max_features
               else f"{cfg.bad_sign_ratio:g} x mean words per location")
        for r in surf:
            rows.append(dict(rules=rules, dataset=r["dataset"], setting=r["setting"], descriptors=r["descriptors"],
                             bad_below=thr, map_bad=f"{r['map_bad']}/{r['map_frames']}",
                             searched_bad=f"{r['n_bad']}/{r['n_frames']}", rehearsed=f"{r['map_merged']}/{r['map_frames']}",
                             accepted=r["n_accepted"]))
    return Table(rows)


