"""Loop-closure metrics: one protocol for every experiment.

The protocol
------------
Each query ``q`` is given its **best candidate** and that candidate's
**score** (higher = more confident). A threshold ``t`` turns scores into
decisions: the query *claims a loop* when ``score >= t``. Per query we need
three arrays of length ``Q``:

``scores``
    float, the best candidate's score. ``-inf`` means "no candidate" (the
    query never claims a loop). NaN is refused.
``correct``
    bool, the best candidate is a true match (from a :class:`~dynlcd.groundtruth.LoopTruth`).
``has_loop``
    bool, the query has at least one true match. ``correct`` implies
    ``has_loop``.

At threshold ``t``:

* a **true positive** is a claimed loop whose candidate is correct;
* a **false positive** is any other claimed loop: a wrong candidate on a
  query that has a loop, *and* any claim on a query without a loop;
* **recall** counts over the queries that have a loop:
  ``TP / has_loop.sum()``; **precision** is ``TP / (TP + FP)``.

Sweeping ``t`` over the distinct scores, from the highest down, gives the
precision–recall curve (:func:`pr_curve`). Tied scores enter together: a
threshold never separates two queries with the same score. Recall may stay
below 1 even at the lowest threshold (loop queries whose best candidate is
wrong are never recovered).

Undefined values are NaN, never a silent 0: a metric that needs recall
returns NaN when no query has a loop; :func:`precision` returns NaN when no
query claims a loop at the threshold. Empty inputs (``Q == 0``) give NaN.

Relation to scikit-learn: with ``y_true = correct`` and ``y_score = scores``
precision is identical, and recall differs by the constant factor
``correct.sum() / has_loop.sum()`` (scikit-learn divides by the number of
correct candidates, we by the number of loop queries). So
``average_precision == sklearn.average_precision_score(correct, scores) *
correct.sum() / has_loop.sum()``; they coincide when every loop query's best
candidate is correct.

Two "Recall@100" readings (the book's "Conventions and choices",
``book/conventions.md``): :func:`recall_at_full_precision`
(the highest recall at 100 % precision, ROMS and the FUSIONLCD evaluation
code) and :func:`recall_at_top_k` with ``k = 100`` (a true match among the
top 100 retrieved candidates, the text of the dynamic-suppression paper).

Counts get their interval from :func:`wilson_interval` (scipy's Wilson
score interval; the one helper every experiment calls).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "evaluate",
    "PRCurve",
    "Counts",
    "check_inputs",
    "pr_curve",
    "average_precision",
    "f1_max",
    "recall_at_full_precision",
    "precision",
    "recall",
    "counts",
    "recall_at_top_k",
    "per_query",
    "summary",
    "paired_bootstrap",
    "wilson_interval",
    "z_to_level",
]


def check_inputs(scores, correct, has_loop):
    """Validate and convert the three per-query arrays.

    Returns
    -------
    scores : ndarray, shape (Q,), float64
    correct : ndarray, shape (Q,), bool
    has_loop : ndarray, shape (Q,), bool

    Raises
    ------
    ValueError
        Wrong shapes, NaN scores, or ``correct`` where ``has_loop`` is False.
    """
    from dynlcd._checks import as_1d

    s = as_1d(scores, "scores", dtype=np.float64, finite=False)  # -inf is "no candidate"; NaN refused below
    c = as_1d(correct, "correct", n=len(s))
    h = as_1d(has_loop, "has_loop", n=len(s))
    for name, v in (("correct", c), ("has_loop", h)):
        if v.dtype != bool and not np.all((v == 0) | (v == 1)):
            raise ValueError(f"{name}: expected booleans")
    c, h = c.astype(bool), h.astype(bool)
    if np.isnan(s).any():
        raise ValueError(f"scores: {int(np.isnan(s).sum())} NaN values; use -inf for 'no candidate'")
    if np.any(c & ~h):
        bad = np.flatnonzero(c & ~h)[:5]
        raise ValueError(f"correct is True where has_loop is False (queries {bad.tolist()}...)")
    return s, c, h


@dataclass(frozen=True)
class PRCurve:
    """Precision and recall at each distinct score, highest threshold first.

    Attributes
    ----------
    thresholds : ndarray, shape (T,), float64
        Distinct finite-or-``+inf`` scores, decreasing. At ``thresholds[k]``
        the queries with ``score >= thresholds[k]`` claim a loop.
    precision, recall : ndarray, shape (T,), float64
    tp, fp : ndarray, shape (T,), int64
        Cumulative true / false positives.
    n_loops : int
        Number of queries with a loop (recall's denominator).
    """

    thresholds: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    tp: np.ndarray
    fp: np.ndarray
    n_loops: int

    @property
    def f1(self) -> np.ndarray:
        """F1 score at each threshold (0 where precision + recall is 0)."""
        p, r = self.precision, self.recall
        s = p + r
        return np.divide(2 * p * r, s, out=np.zeros_like(s), where=s > 0)


def pr_curve(scores, correct, has_loop) -> PRCurve:
    """Precision–recall curve of the best-candidate protocol.

    Parameters
    ----------
    scores : array_like, shape (Q,), float
    correct : array_like, shape (Q,), bool
    has_loop : array_like, shape (Q,), bool

    Returns
    -------
    PRCurve
        One point per distinct score (ties grouped), decreasing threshold.
        ``recall`` is NaN when no query has a loop. Queries scored ``-inf``
        never claim a loop. Empty curve (T = 0) when no query has a finite score.
    """
    s, c, h = check_inputs(scores, correct, has_loop)
    n_loops = int(h.sum())
    keep = s > -np.inf
    s, c = s[keep], c[keep]
    order = np.argsort(-s, kind="mergesort")
    s, c = s[order], c[order]
    tp = np.cumsum(c, dtype=np.int64)
    fp = np.cumsum(~c, dtype=np.int64)
    # last index of each tie group: a threshold admits all equal scores at once
    last = np.flatnonzero(np.r_[s[1:] != s[:-1], True]) if len(s) else np.zeros(0, np.int64)
    tp, fp, thr = tp[last], fp[last], s[last]
    prec = tp / np.maximum(tp + fp, 1)
    rec = tp / n_loops if n_loops else np.full(len(tp), np.nan)
    return PRCurve(thr, prec.astype(np.float64), np.asarray(rec, np.float64), tp, fp, n_loops)


def average_precision(scores, correct, has_loop) -> float:
    r"""Average precision, step-wise (as :func:`sklearn.metrics.average_precision_score`).

    .. math:: \mathrm{AP} = \sum_k (R_k - R_{k-1})\, P_k, \qquad R_0 = 0,

    over the points of :func:`pr_curve`. Each recall step is weighted by the
    precision *at* the new point; there is no interpolation: AP is the mean,
    over the loop queries recovered, of the precision at which each was
    recovered (times the reachable recall). The trapezoidal area under the
    PR curve (``sklearn.metrics.auc(recall, precision)``) instead averages
    ``P_{k-1}`` and ``P_k`` on each step. Points on those straight lines are
    not reached by any threshold, so the trapezoid can land above AP (a
    precision drop between two points) or below it (a vertical drop at
    constant recall, then a rise), and it also depends on where the curve is
    started at recall 0 (from the first point it misses the area below the
    first recall). The step-wise AP is never above the maximum precision.

    Recall counts over ``has_loop`` (see the module notes), so AP is at most
    the largest achievable recall. NaN when no query has a loop.
    """
    curve = pr_curve(scores, correct, has_loop)
    if curve.n_loops == 0:
        return float("nan")
    if len(curve.recall) == 0:
        return 0.0
    dr = np.diff(np.r_[0.0, curve.recall])
    return float(np.sum(dr * curve.precision))


def f1_max(scores, correct, has_loop, *, return_threshold: bool = False):
    """Maximum F1 score over all thresholds.

    Returns
    -------
    float, or (float, float) with ``return_threshold=True``
        F1max (0 when nothing is ever correct; NaN when no query has a loop)
        and the threshold attaining it (the highest one on ties; NaN when
        undefined).
    """
    curve = pr_curve(scores, correct, has_loop)
    if curve.n_loops == 0 or len(curve.thresholds) == 0:
        val = float("nan") if curve.n_loops == 0 else 0.0
        return (val, float("nan")) if return_threshold else val
    f1 = curve.f1
    k = int(np.argmax(f1))
    return (float(f1[k]), float(curve.thresholds[k])) if return_threshold else float(f1[k])


def recall_at_full_precision(scores, correct, has_loop, *, return_threshold: bool = False):
    """Highest recall at 100 % precision ("recall at 100 % precision").

    Thresholds are lowered from the top score while every claimed loop is
    correct; a tie group that contains a wrong candidate is admitted whole, so
    it ends the run. If the top-scored query is wrong the result is 0.

    Returns
    -------
    float, or (float, float) with ``return_threshold=True``
        Recall (NaN when no query has a loop) and the lowest threshold that
        keeps precision at 1 (``+inf`` when none does: nothing may be claimed).
    """
    curve = pr_curve(scores, correct, has_loop)
    if curve.n_loops == 0:
        return (float("nan"), float("nan")) if return_threshold else float("nan")
    ok = np.flatnonzero(curve.fp == 0)
    if len(ok) == 0:
        return (0.0, float("inf")) if return_threshold else 0.0
    k = int(ok[-1])
    return (float(curve.recall[k]), float(curve.thresholds[k])) if return_threshold else float(curve.recall[k])


@dataclass(frozen=True)
class Counts:
    """Decisions at one threshold.

    ``tp + fp`` queries claim a loop. ``fn = n_loops - tp`` loop queries are
    not recovered (including those that claimed a wrong candidate, which are
    therefore counted in both ``fp`` and ``fn``); ``tn`` queries without a
    loop claim nothing. So ``tp + fp + fn + tn`` can exceed Q.
    """

    tp: int
    fp: int
    fn: int
    tn: int
    n_loops: int

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else float("nan")

    @property
    def recall(self) -> float:
        return self.tp / self.n_loops if self.n_loops else float("nan")


def counts(scores, correct, has_loop, threshold: float) -> Counts:
    """Counts of true/false positives and negatives at ``score >= threshold``."""
    s, c, h = check_inputs(scores, correct, has_loop)
    claim = s >= threshold
    tp = int(np.sum(claim & c))
    fp = int(np.sum(claim & ~c))
    n_loops = int(h.sum())
    tn = int(np.sum(~claim & ~h))
    return Counts(tp, fp, n_loops - tp, tn, n_loops)


def precision(scores, correct, has_loop, threshold: float) -> float:
    """Precision at a decision threshold (claims are ``score >= threshold``).

    NaN when no query claims a loop. A claim on a query without a loop is a
    false positive. (Seed 004's Table I reports this at the detector's own
    acceptance threshold.)
    """
    return counts(scores, correct, has_loop, threshold).precision


def recall(scores, correct, has_loop, threshold: float) -> float:
    """Recall at a decision threshold, over queries with a loop (NaN if none)."""
    return counts(scores, correct, has_loop, threshold).recall


def _truth_rows(truth, queries, n_rows):
    """Return (is_match(row, cols) function, has_loop per row) for a LoopTruth or a bool matrix."""
    if hasattr(truth, "is_match") and hasattr(truth, "has_loop"):
        nq = truth.shape[0]
        q = np.arange(n_rows) if queries is None else np.asarray(queries, dtype=np.int64)
        if q.shape != (n_rows,):
            raise ValueError(f"queries: expected shape ({n_rows},), got {q.shape}")
        if n_rows and (q.min() < 0 or q.max() >= nq):
            raise ValueError(f"queries: expected indices in [0, {nq})")
        return (lambda rows, cols: truth.is_match(q[rows], cols)), truth.has_loop[q]
    m = np.asarray(truth, dtype=bool)
    if m.ndim != 2:
        raise ValueError(f"truth: expected a LoopTruth or a (Q, R) bool matrix, got shape {m.shape}")
    q = np.arange(n_rows) if queries is None else np.asarray(queries, dtype=np.int64)
    if q.shape != (n_rows,):
        raise ValueError(f"queries: expected shape ({n_rows},), got {q.shape}")
    if n_rows and (q.min() < 0 or q.max() >= m.shape[0]):
        raise ValueError(f"queries: expected indices in [0, {m.shape[0]})")
    R = m.shape[1]

    def is_match(rows, cols):
        cols = np.asarray(cols, dtype=np.int64)
        valid = (cols >= 0) & (cols < R)
        return valid & m[q[rows], np.where(valid, cols, 0)]

    return is_match, m[q].any(axis=1)


def recall_at_top_k(candidates, truth, k: int, *, queries=None) -> float:
    """Fraction of loop queries with a true match among their first ``k`` candidates.

    Parameters
    ----------
    candidates : array_like, shape (Q, K), int
        Ranked reference indices per query, best first; ``-1`` pads rows
        with fewer than ``K`` candidates (never a match). If ``K < k`` all
        ``K`` columns are used.
    truth : LoopTruth or array_like (Q_truth, R) bool
    k : int
        Number of top candidates considered (``k >= 1``).
    queries : array_like, shape (Q,), int, optional
        The truth row of each candidate row; default ``0 … Q-1``.

    Returns
    -------
    float
        Hits over the queries that have a loop; queries without a loop are
        ignored (this reading has no false positives). NaN when no query
        has a loop.
    """
    cand = np.asarray(candidates)
    if cand.ndim != 2:
        raise ValueError(f"candidates: expected shape (Q, K), got {cand.shape}")
    if cand.size and not np.issubdtype(cand.dtype, np.integer):
        raise ValueError(f"candidates: expected integer frame indices, got dtype {cand.dtype}")
    k = int(k)
    if k < 1:
        raise ValueError(f"k: expected >= 1, got {k}")
    is_match, has = _truth_rows(truth, queries, cand.shape[0])
    if not has.any():
        return float("nan")
    top = cand[:, :k].astype(np.int64)
    rows = np.arange(cand.shape[0])[:, None]
    hit = is_match(np.broadcast_to(rows, top.shape), top).any(axis=1) if top.size else np.zeros(len(cand), bool)
    return float(hit[has].mean())


def per_query(best, scores, truth, *, queries=None):
    """Turn each query's best candidate into the three metric inputs.

    Parameters
    ----------
    best : array_like, shape (Q,), int
        Best reference index per query (``-1``: no candidate).
    scores : array_like, shape (Q,), float
        Its score; set to ``-inf`` where ``best == -1``.
    truth : LoopTruth or (Q_truth, R) bool matrix
    queries : array_like, shape (Q,), int, optional
        Truth row of each query; default ``0 … Q-1``.

    Returns
    -------
    scores : ndarray (Q,) float64, correct : ndarray (Q,) bool, has_loop : ndarray (Q,) bool
    """
    b = np.asarray(best, dtype=np.int64)
    s = np.asarray(scores, dtype=np.float64)
    if b.ndim != 1 or s.shape != b.shape:
        raise ValueError(f"best, scores: expected equal shapes (Q,), got {b.shape} and {s.shape}")
    is_match, has = _truth_rows(truth, queries, len(b))
    correct = is_match(np.arange(len(b)), b) if len(b) else np.zeros(0, bool)
    s = np.where(b < 0, -np.inf, s)
    return s, np.asarray(correct, bool), np.asarray(has, bool)


def summary(scores, correct, has_loop) -> dict:
    """AP, F1max and recall at 100 % precision in one dict (plus counts)."""
    s, c, h = check_inputs(scores, correct, has_loop)
    return dict(average_precision=average_precision(s, c, h), f1_max=f1_max(s, c, h),
                recall_at_full_precision=recall_at_full_precision(s, c, h),
                n_queries=int(len(s)), n_loops=int(h.sum()), n_correct=int(c.sum()))


def evaluate(best, scores, candidates, truth, *, k: int = 100, queries=None) -> dict:
    """The book's loop-closure protocol in one dict.

    :func:`summary` of the final decisions (``best``, ``scores``) plus
    :func:`recall_at_top_k` over the first ``k`` retrieved ``candidates``,
    with ``top_k`` and the ground truth's ``convention``.

    Parameters
    ----------
    best : array_like, shape (Q,), int
        Final candidate per query (-1: none).
    scores : array_like, shape (Q,), float
    candidates : array_like, shape (Q, K), int
        Retrieved frames per query, best first.
    truth : dynlcd.groundtruth.LoopTruth
    k : int
    queries : array_like, shape (Q,), int, optional
        Frame of each row (default: row i is frame i).
    """
    s, c, h = per_query(best, scores, truth, queries=queries)
    out = summary(s, c, h)
    out["recall_at_top_k"] = recall_at_top_k(candidates, truth, k, queries=queries)
    out["top_k"] = int(k)
    out["convention"] = dict(getattr(truth, "convention", {}) or {})
    return out


def paired_bootstrap(a, b, truth, *, metric: str = "average_precision", n_boot: int = 1000, seed: int = 0,
                     level: float = 0.95) -> dict:
    """Paired bootstrap over queries of ``metric(b) - metric(a)`` for two runs on the same sequence.

    Queries are resampled with replacement (the same sample for both runs),
    so the interval says whether a difference is larger than what the
    choice of queries alone produces.

    Parameters
    ----------
    a, b : dynlcd.pipeline.RunResult
        Two runs with the same queries (anything with ``best`` ``(Q,)`` int,
        ``score`` ``(Q,)`` float and ``candidates.queries`` ``(Q,)`` int).
    truth : dynlcd.groundtruth.LoopTruth
    metric : {"average_precision", "f1_max", "recall_at_full_precision"}
    n_boot : int
    seed : int
    level : float
        Two-sided confidence level of the interval.

    Returns
    -------
    dict
        ``diff`` (on all queries), ``low``, ``high`` (percentile interval),
        ``n_boot``, ``level``, ``metric``.
    """
    fn = {"average_precision": average_precision, "f1_max": f1_max,
          "recall_at_full_precision": recall_at_full_precision}
    if metric not in fn:
        raise ValueError(f"metric: expected one of {sorted(fn)}, got {metric!r}")
    if not np.array_equal(a.candidates.queries, b.candidates.queries):
        raise ValueError("a, b: the two runs must have the same queries")
    q = a.candidates.queries
    sa, ca, ha = per_query(a.best, a.score, truth, queries=q)
    sb, cb, hb = per_query(b.best, b.score, truth, queries=q)
    f = fn[metric]
    diff = float(f(sb, cb, hb) - f(sa, ca, ha))
    rng = np.random.default_rng(seed)
    d = np.empty(n_boot)
    for k in range(n_boot):
        i = rng.integers(0, len(q), len(q))
        d[k] = f(sb[i], cb[i], hb[i]) - f(sa[i], ca[i], ha[i])
    d = d[np.isfinite(d)]
    lo, hi = (np.quantile(d, [(1 - level) / 2, (1 + level) / 2]) if len(d) else (np.nan, np.nan))
    return dict(diff=diff, low=float(lo), high=float(hi), n_boot=int(n_boot), level=float(level), metric=metric)


def z_to_level(z: float) -> float:
    """The two-sided confidence level of a normal quantile ``z`` (1.96 gives 0.9500042)."""
    from scipy.special import ndtr

    return float(2.0 * ndtr(float(z)) - 1.0)


def wilson_interval(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a proportion ``k / n``: ``scipy.stats.binomtest(k, n).proportion_ci(level, "wilson")``.

    The one interval of counts in the library (every experiment's "17/18
    [0.742, 0.990]"). scipy's bounds are exactly 0 at ``k = 0`` and exactly
    1 at ``k = n``.

    Parameters
    ----------
    k : int
        Successes, ``0 <= k <= n``.
    n : int
        Trials, ``>= 0``.
    level : float
        Two-sided confidence level in (0, 1) (:func:`z_to_level` converts a
        normal quantile such as 1.96).

    Returns
    -------
    (float, float)
        ``(low, high)``. With ``n = 0`` (no trials; scipy refuses them) the
        result is defined as ``(0.0, 1.0)``: every proportion is plausible,
        which is also the limit of Wilson's formula as ``n -> 0`` (centre
        1/2, half-width 1/2). The proportion itself stays undefined (NaN)
        wherever the caller reports it.

    Examples
    --------
    >>> [round(x, 3) for x in wilson_interval(17, 18)]
    [0.742, 0.99]
    >>> wilson_interval(0, 0)
    (0.0, 1.0)
    """
    from scipy.stats import binomtest

    from dynlcd._checks import check_fraction, check_int

    n = check_int(n, "n", minimum=0)
    k = check_int(k, "k", minimum=0, maximum=n)
    level = check_fraction(level, "level", open_low=True, open_high=True)
    if n == 0:
        return 0.0, 1.0
    ci = binomtest(k, n).proportion_ci(confidence_level=level, method="wilson")
    return float(ci.low), float(ci.high)
