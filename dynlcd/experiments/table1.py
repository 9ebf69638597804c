"""Seed 004, Table I: salient SURF points against fixed partitions inside RTAB-Map's detector.

For each dataset the heuristic chooses, on the validation part only, the
fixed-partition setting (grid x window) and the salient-point setting (SURF
threshold), with :func:`dynlcd.experiments.partition_surface.choose`
(enough accepted true loops, then validation AP). Table I then reports, on
the test part:

- the paper's measure, precision at the acceptance threshold, with its
  count (TP / accepted) and a Wilson 95 % interval;
- average precision and recall at 100 % precision over the acceptance score;
- precision at matched recall: both methods read off their PR curves at the
  lower of their two recalls, so neither wins by accepting less (NaN when
  one of them found no true loop at its threshold).

``rules`` runs the whole protocol under RTAB-Map's rules (default) and, for
the sensitivity rows (real corridor only), under the module's former rules
(departures: z-score likelihood, highest-posterior acceptance, proportional
transition).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

import numpy as np

from dynlcd.experiments import partition_surface
from dynlcd.experiments._base import Table, resolve_conf

__all__ = ["Conf", "confs", "main", "wilson", "precision_at_recall", "Result", "RULES"]

#: Detector rules: RTAB-Map's (defaults) and the former ones (departures), as RtabmapConfig overrides.
RULES = {
    "rtabmap": (),
    "former": (("likelihood", "zscore"), ("acceptance", "max"), ("transition", "proportional")),
}


@dataclass(frozen=True)
class Conf:
    """Settings of Table I.

    Attributes
    ----------
    surface : partition_surface.Conf
        Data, candidates and the choice rule.
    rules : tuple of str
        Keys of :data:`RULES`; the first is the headline.
    sensitivity_counts, sensitivity_cells, sensitivity_coverages : tuple
        The (smaller) grid x window candidates of the sensitivity rules, run
        on the real corridor only.
    """

    surface: partition_surface.Conf = field(default_factory=partition_surface.Conf)
    rules: tuple = ("rtabmap",)
    sensitivity_counts: tuple = (8, 20)
    sensitivity_cells: tuple = (20,)
    sensitivity_coverages: tuple = (1.0, 3.0)


confs = {
    "smoke": Conf(surface=partition_surface.confs["smoke"], sensitivity_cells=()),
    "full": Conf(surface=partition_surface.confs["full"], rules=("rtabmap", "former")),
}

#: The sensitivity rules run on the real corridor only (the synthetic set is dropped to save time).
_REAL_ONLY = {"former"}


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
        One row per (rules, dataset, method) on the test part; ``chosen``
        False: validation could not choose (no setting had enough accepted
        true loops) and the paper's default setting is shown instead.
    surface : dict
        ``{rules: Table}`` of every setting on validation and test.
    choices : Table
        The setting chosen per (rules, dataset, method), with its validation
        counts (``setting`` None: no setting had enough accepted true loops).
    """

    table: Table
    surface: dict
    choices: Table


def _test_row(rows, dataset, method, setting):
    for r in rows:
        if r["dataset"] == dataset and r["method"] == method and r["setting"] == setting and r["split"] == "test":
            return r
    raise KeyError(f"no test row for {dataset} / {method} / {setting}")


def _fallback(rows, dataset, method):
    """The paper's default setting when validation cannot choose: SURF's first threshold
    (OpenCV's default), 20 x 20 partitions with the cell as window (else the first grid)."""
    names = [r["setting"] for r in rows if r["dataset"] == dataset and r["method"] == method and r["split"] == "test"]
    if not names:
        return None
    if method == "fixed":
        for want in ("20x20", "20x20px"):
            if want in names:
                return want
    return names[0]


def main(conf: Conf | str = "smoke", *, cache_dir: str | os.PathLike | None = None, progress: bool = False,
         use_cache: bool = True, **overrides) -> Result:
    """Choose on validation, report on test (see the module docstring)."""
    conf = resolve_conf(conf, confs, **overrides)
    bad = sorted(set(conf.rules) - set(RULES))
    if bad:
        raise ValueError(f"rules: expected some of {sorted(RULES)}, got {bad}")
    surfaces, table, choices = {}, [], []
    for rules in conf.rules:
        sc = replace(conf.surface, detector=RULES[rules])
        if rules in _REAL_ONLY:
            sc = replace(sc, synthetic=None, counts=conf.sensitivity_counts, cells=conf.sensitivity_cells,
                         coverages=conf.sensitivity_coverages)
        rows = partition_surface.main(sc, cache_dir=cache_dir, progress=progress, use_cache=use_cache)
        surfaces[rules] = rows
        for dataset in dict.fromkeys(r["dataset"] for r in rows):
            picked = {}
            for method in ("salient", "fixed"):
                ch = partition_surface.choose(rows, dataset, method, key=sc.key, min_true_loops=sc.min_true_loops)
                choices.append(dict(rules=rules, dataset=dataset, method=method,
                                    setting=None if ch is None else ch["setting"],
                                    val_tp=None if ch is None else ch["tp"],
                                    val_accepted=None if ch is None else ch["n_accepted"],
                                    val_ap=None if ch is None else ch["average_precision"]))
                if ch is not None:
                    picked[method] = dict(_test_row(rows, dataset, method, ch["setting"]), chosen=True)
                else:  # no signal on validation: the paper's default, marked as not chosen
                    fallback = _fallback(rows, dataset, method)
                    if fallback is not None:
                        picked[method] = dict(_test_row(rows, dataset, method, fallback), chosen=False)
            if not picked:
                continue
            matched = min((r["recall"] if np.isfinite(r["recall"]) else 0.0) for r in picked.values())
            for method, r in picked.items():
                lo, hi = wilson(r["tp"], r["n_accepted"])
                table.append(dict(
                    rules=rules, dataset=dataset, method=method, setting=r["setting"], chosen=r["chosen"],
                    precision=r["precision"], tp=r["tp"], accepted=r["n_accepted"], wilson_lo=lo, wilson_hi=hi,
                    recall=r["recall"], average_precision=r["average_precision"],
                    recall_at_full_precision=r["recall_at_full_precision"], matched_recall=matched,
                    precision_at_matched_recall=(precision_at_recall(r["scores"], r["correct"], r["has_loop"], matched)
                                                 if matched > 0 else float("nan")),
                    n_frames=r["n_frames"], n_loops=r["n_loops"]))
    return Result(Table(table), surfaces, Table(choices))
