"""Cross-validation over places: folds that share no place, a bar on precision, and the choice it makes.

A setting chosen on frames that share places with the test frames is
chosen on the test. :func:`place_folds` cuts the evaluated frames into
contiguous blocks along the route and drops the frames at the seams whose
places (true matches, or frames within the truth radius) are touched by
another fold, so that no place is in two folds (:func:`disjoint` checks it).

:func:`scores` reads a setting's metrics on any set of frames from its
per-frame outcome. :func:`qualifies` is the bar a setting must pass on
validation before it is ranked: at least ``min_true_loops`` accepted true
loops *and* a precision whose Wilson 95 % lower bound is above the chance
that a random hypothesis is right (so "3 of 81 accepted loops right" at a
chance of 1.6 % does not pass). :func:`cross_validate` runs the choice on
each fold's validation part (the other folds) and scores the choice on the
fold, with the Spearman rank correlation between the validation and the
test metric over the settings beside it. :func:`paired_difference` is the
moving-block bootstrap interval of a difference between two methods on the
same frames.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dynlcd.experiments._base import Table

__all__ = ["place_folds", "disjoint", "scores", "qualifies", "choose", "cross_validate", "paired_difference",
           "spearman", "wilson_lower"]


def place_folds(places: Sequence[frozenset], n_folds: int, order: np.ndarray | None = None) -> np.ndarray:
    """Fold of each frame (``-1``: dropped at a seam), folds contiguous along ``order``, disjoint in place.

    Parameters
    ----------
    places : sequence of frozenset, length F
        The places (any hashable ids) each frame touches.
    n_folds : int
        At least 2.
    order : ndarray (F,), optional
        Position of each frame along the route (default the frame index).

    Returns
    -------
    ndarray (F,), int64

    Examples
    --------
    >>> place_folds([frozenset({i, i + 1}) for i in range(6)], 2).tolist()
    [0, 0, -1, -1, 1, 1]
    """
    if int(n_folds) < 2:
        raise ValueError(f"n_folds: expected >= 2, got {n_folds}")
    n = len(places)
    if n < n_folds:
        raise ValueError(f"places: expected at least n_folds = {n_folds} frames, got {n}")
    idx = np.argsort(np.arange(n) if order is None else np.asarray(order), kind="stable")
    fold = np.empty(n, np.int64)
    for k, part in enumerate(np.array_split(idx, int(n_folds))):
        fold[part] = k
    touched: dict = {}
    for i, ps in enumerate(places):
        for p in ps:
            touched.setdefault(p, set()).add(int(fold[i]))
    seam = np.array([any(len(touched[p]) > 1 for p in ps) for ps in places], bool)
    fold[seam] = -1
    return fold


def disjoint(places: Sequence[frozenset], fold: np.ndarray) -> bool:
    """True when no place is touched by frames of two folds (dropped frames ignored)."""
    owner: dict = {}
    for ps, f in zip(places, np.asarray(fold).tolist(), strict=True):
        if f < 0:
            continue
        for p in ps:
            if owner.setdefault(p, f) != f:
                return False
    return True


def wilson_lower(k: int, n: int) -> float:
    """Lower end of the 95 % Wilson score interval of ``k / n`` (scipy's; NaN when n = 0)."""
    if n <= 0:
        return float("nan")
    from scipy.stats import binomtest

    return float(binomtest(int(k), int(n)).proportion_ci(0.95, method="wilson").low)


def scores(row: dict, frames: np.ndarray) -> dict:
    """A setting's metrics on ``frames`` (positions into its per-frame arrays)."""
    from dynlcd import metrics

    f = np.asarray(frames, np.int64)
    s, c, h, a = row["scores"][f], row["correct"][f], row["has_loop"][f], row["accepted"][f]
    tp, acc = int((a & c).sum()), int(a.sum())
    return dict(tp=tp, accepted=acc, precision=tp / acc if acc else float("nan"),
                recall=tp / h.sum() if h.sum() else float("nan"),
                average_precision=metrics.average_precision(s, c, h),
                recall_at_full_precision=metrics.recall_at_full_precision(s, c, h),
                n_frames=int(len(f)), n_loops=int(h.sum()), n_bad=int(row["bad"][f].sum()))


def qualifies(m: dict, chance: float, *, min_true_loops: int = 3) -> bool:
    """The bar: ``min_true_loops`` accepted true loops and a Wilson lower bound of precision above ``chance``."""
    return m["tp"] >= min_true_loops and wilson_lower(m["tp"], m["accepted"]) > chance


def _num(v) -> float:
    v = float(v) if v is not None else float("nan")
    return v if np.isfinite(v) else -np.inf


def choose(candidates: Sequence[dict], chance: float, *, key: str = "average_precision",
           min_true_loops: int = 3) -> int | None:
    """Index of the candidate the bar lets through with the best ``key`` (ties: recall at 100 % precision,
    then fewer descriptors), or None when none passes."""
    ok = [i for i, m in enumerate(candidates) if qualifies(m, chance, min_true_loops=min_true_loops)]
    if not ok:
        return None
    return max(ok, key=lambda i: (_num(candidates[i][key]), _num(candidates[i]["recall_at_full_precision"]),
                                  -candidates[i].get("descriptors", 0.0)))


def spearman(a: Sequence[float], b: Sequence[float]) -> float:
    """Spearman rank correlation over the pairs where both are finite (NaN below 3 pairs or without spread)."""
    from scipy.stats import spearmanr

    x, y = np.asarray(a, float), np.asarray(b, float)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
        return float("nan")
    return float(spearmanr(x[ok], y[ok]).statistic)


def cross_validate(rows: Sequence[dict], fold: np.ndarray, chance: np.ndarray, *, key: str = "average_precision",
                   min_true_loops: int = 3, fallback: int | None = None) -> tuple[Table, dict]:
    """Choose on each fold's validation part (the other folds), score on the fold.

    Parameters
    ----------
    rows : sequence of dict
        The settings of one method on one dataset (per-frame arrays, ``setting``, ``descriptors``).
    fold : ndarray (F,), int
        :func:`place_folds`.
    chance : ndarray (F,)
        Chance that a random hypothesis of each frame is right.
    key, min_true_loops
        See :func:`choose`.
    fallback : int, optional
        The setting used on a fold where none passes the bar (marked not chosen).

    Returns
    -------
    choices : Table
        One row per fold: ``fold``, ``setting`` (None: nothing passed, no
        fallback), ``chosen``, the validation metrics of the setting
        (``val_*``), ``chance``, ``spearman`` (validation vs test ``key``
        over the settings), ``test_rank`` (1 = the best on the fold's test).
    test : dict
        ``frames`` (the pooled test frames, fold by fold) and, per frame, the
        outcome of the setting chosen without it: ``scores``, ``correct``,
        ``has_loop``, ``accepted``, ``bad``, ``setting`` (index into rows).
    """
    fold = np.asarray(fold, np.int64)
    out: list[dict] = []
    pooled: dict[str, list[np.ndarray]] = {k: [] for k in ("frames", "scores", "correct", "has_loop", "accepted", "bad",
                                                            "setting")}
    for k in range(int(fold.max()) + 1):
        val, test = np.flatnonzero((fold >= 0) & (fold != k)), np.flatnonzero(fold == k)  # positions
        v = [dict(scores(r, val), descriptors=r.get("descriptors", 0.0)) for r in rows]
        t = [scores(r, test) for r in rows]
        c = float(np.mean(chance[val])) if len(val) else 0.0
        pick = choose(v, c, key=key, min_true_loops=min_true_loops)
        chosen = pick is not None
        if pick is None:
            pick = fallback
        rank = None
        if pick is not None:
            order = sorted(range(len(t)), key=lambda i: -_num(t[i][key]))
            rank = order.index(pick) + 1
            for name in ("scores", "correct", "has_loop", "accepted", "bad"):
                pooled[name].append(rows[pick][name][test])
            pooled["frames"].append(test)
            pooled["setting"].append(np.full(len(test), pick))
        m = v[pick] if pick is not None else {}
        out.append(dict(fold=k, setting=rows[pick]["setting"] if pick is not None else None, chosen=chosen,
                        val_frames=int(len(val)), test_frames=int(len(test)), chance=c,
                        val_tp=m.get("tp"), val_accepted=m.get("accepted"), val_precision=m.get("precision"),
                        val_ap=m.get("average_precision"),
                        spearman=spearman([x[key] for x in v], [x[key] for x in t]), test_rank=rank,
                        n_settings=len(rows)))
    joined = {n: (np.concatenate(x) if x else np.zeros(0)) for n, x in pooled.items()}
    return Table(out), joined


def paired_difference(a: dict, b: dict, measure: str = "precision", *, n_boot: int = 2000, block: int = 10,
                      seed: int = 0) -> tuple[float, float, float]:
    """``measure(a) - measure(b)`` on the same frames, with a moving-block bootstrap 95 % interval.

    ``a`` and ``b`` hold per-frame arrays over the same frames, in route
    order (``scores``, ``correct``, ``has_loop``, ``accepted``); blocks of
    ``block`` consecutive frames are resampled together (neighbouring frames
    see the same place). Resamples where either measure is undefined (no
    accepted loop) are left out. Returns (difference, low, high); NaN when the
    difference itself is undefined.
    """
    from dynlcd import metrics

    def value(d, ix):
        if measure == "precision":
            acc = d["accepted"][ix]
            n = acc.sum()
            return (acc & d["correct"][ix]).sum() / n if n else float("nan")
        if measure == "average_precision":
            return metrics.average_precision(d["scores"][ix], d["correct"][ix], d["has_loop"][ix])
        raise ValueError(f"measure: expected 'precision' or 'average_precision', got {measure!r}")

    n = len(a["accepted"])
    if n != len(b["accepted"]):
        raise ValueError(f"a, b: expected the same frames, got {n} and {len(b['accepted'])}")
    full = np.arange(n)
    diff = value(a, full) - value(b, full)
    if not np.isfinite(diff) or n == 0:
        return float("nan"), float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    L = max(1, min(int(block), n))
    starts = np.arange(n - L + 1)
    n_blocks = int(np.ceil(n / L))
    boot = []
    for _ in range(int(n_boot)):
        ix = (rng.choice(starts, n_blocks)[:, None] + np.arange(L)[None]).ravel()[:n]
        d = value(a, ix) - value(b, ix)
        if np.isfinite(d):
            boot.append(d)
    if len(boot) < 0.5 * n_boot:
        return float(diff), float("nan"), float("nan")
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return float(diff), float(lo), float(hi)
