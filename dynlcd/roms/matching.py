"""Matching query sequences against a grouped map, and scoring the matches."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np

from dynlcd._presets import Presets
from dynlcd.roms.core import (
    RomsResult,
    _as_matrix,
    check_groups,
    contiguous_groups,
    solve_roms,
    variant_lambdas,
)
from dynlcd.roms.decision import _group_scores
from dynlcd.roms.exact import solve_roms_active
from dynlcd.roms.fast import RomsMap
from dynlcd.roms.scores import CONFIDENCES, SCORES, candidate_scores, decide

__all__ = ["RomsConfig", "PRESETS", "RomsMatch", "roms_match", "SequenceMatches", "match_sequences", "SOLVERS",
           "score_names", "evaluate_sequences", "wilson"]

log = logging.getLogger(__name__)




@dataclass(frozen=True)
class RomsConfig:
    """Settings of ROMS sequence matching.

    Attributes
    ----------
    variant : str
        ``"l21"``, ``"g1"`` or ``"full"`` (see ``dynlcd.roms.VARIANTS``).
    lam1, lam2 : float
        Regulariser weights (the variant zeroes one of them).
    tau : float
        Decision threshold on the group score (paper: close to 1).
    tol, max_iter : float, int
        Passed to :func:`solve_roms`.
    """

    variant: str = "full"
    lam1: float = 0.1
    lam2: float = 0.1
    tau: float = 0.5
    tol: float = 1e-6
    max_iter: int = 200

    def lambdas(self) -> tuple[float, float]:
        return variant_lambdas(self.variant, self.lam1, self.lam2)


#: Named configurations: the paper's three versions (see :data:`dynlcd.roms.VARIANTS`).
PRESETS = Presets("ROMS", {
    "full": RomsConfig(variant="full"),
    "l21": RomsConfig(variant="l21"),
    "g1": RomsConfig(variant="g1"),
})


@dataclass(frozen=True)
class RomsMatch:
    """Outcome of matching one query sequence.

    Attributes
    ----------
    group : int
        Best group id, or -1 below ``tau``.
    best_group : int
        Best group id regardless of ``tau``.
    score : float
        Its decision score ``sum_i ||a_i^j||_1 / s``.
    template : int
        Index (column of D) of the template with the largest row ℓ1 weight in the best group.
    result : RomsResult
    """

    group: int
    best_group: int
    score: float
    template: int
    result: RomsResult


def roms_match(D, groups, B, config: RomsConfig = PRESETS["full"], **overrides) -> RomsMatch:
    """Solve Eq. 8 for one query and apply the decision rule.

    Parameters
    ----------
    D : array_like, shape (m, n), float
    groups : array_like, shape (n,), int
    B : array_like, shape (m, s), float
    config : RomsConfig
    **overrides
        Fields of ``config`` to replace (e.g. ``lam1=1.0``).
    """
    if overrides:
        config = replace(config, **overrides)
    lam1, lam2 = config.lambdas()
    res = solve_roms(D, B, groups, lam1, lam2, tol=config.tol, max_iter=config.max_iter)
    starts, sizes = check_groups(groups, res.A.shape[0])
    scores = _group_scores(np.abs(res.A), starts)
    j = int(np.argmax(scores))
    gid = int(np.asarray(groups)[starts[j]])
    rows = np.abs(res.A[starts[j]:starts[j] + sizes[j]]).sum(axis=1)
    tpl = int(starts[j] + np.argmax(rows))
    return RomsMatch(gid if scores[j] >= config.tau else -1, gid, float(scores[j]), tpl, res)


def score_names(scores=SCORES, confidences=CONFIDENCES) -> list[str]:
    """``"paper"``, ``"paper+calibrated"``, ``"diagonal"``, ``"diagonal+calibrated"`` (raw has no suffix)."""
    return [sc if cf == "raw" else f"{sc}+{cf}" for sc in scores for cf in confidences]


@dataclass(frozen=True)
class SequenceMatches:
    """ROMS run over many query sequences against one map.

    Attributes
    ----------
    starts : ndarray, shape (K,), int
        First query frame of each sequence.
    centre : dict of str to ndarray, shape (K,), float
        Per score variant (:func:`score_names`), the predicted map position
        of each sequence's centre.
    confidence : dict of str to ndarray, shape (K,), float
        Per score variant, the confidence (higher = more confident).
    iterations : ndarray, shape (K,), int
    gap : ndarray, shape (K,), float
        Certified relative duality gap of each solve.
    converged : ndarray, shape (K,), bool
        ``gap <= gap_tol``.
    weights : list of ndarray, shape (n, s), float64, optional
        ``|A|`` of every solve (``keep_weights=True`` only).
    """

    starts: np.ndarray
    centre: dict = field(default_factory=dict)
    confidence: dict = field(default_factory=dict)
    iterations: np.ndarray | None = None
    gap: np.ndarray | None = None
    converged: np.ndarray | None = None
    weights: list | None = None

    @property
    def score(self) -> np.ndarray:
        """The paper's raw group score (the decision statistic as written)."""
        return self.confidence["paper"]


#: Solvers :func:`match_sequences` dispatches to, and their default iteration budgets.
SOLVERS = {"fast": 20000, "irls": 100, "active": 100}


def match_sequences(map_feats, query_feats, starts, seq_len: int, group_len: int, lam1: float, lam2: float,
                    *, solver: str = "fast", tol: float = 1e-3, gap_tol: float = 1e-4, max_iter: int | None = None,
                    prune: float = 1e-10, velocities=(1.0,), progress: bool = False,
                    prepared: RomsMap | None = None, keep_weights: bool = False) -> SequenceMatches:
    """Match query sequences ``query_feats[t : t + seq_len]`` (t in ``starts``) against a grouped map.

    Parameters
    ----------
    map_feats : array_like, shape (N, m)
        One template per row, in traversal order; grouped into runs of ``group_len``.
    query_feats : array_like, shape (Q, m)
    starts : array_like of int, shape (K,)
        Any frames (need not be multiples of ``group_len``).
    seq_len, group_len : int
    lam1, lam2 : float
    solver : {"fast", "irls", "active"}
        ``"fast"`` (default): :func:`dynlcd.roms.solve_roms_fast` (ADMM, stops
        at the certified relative gap ``gap_tol``; the map's m×m factor is
        computed once for all queries, and a query that starts one frame
        after the previous one is warm-started from its solution shifted by
        one frame). ``"irls"``: Algorithm 1, :func:`dynlcd.roms.solve_roms`
        (stops on the relative decrease ``tol``, then checks the gap).
        ``"active"``: :func:`dynlcd.roms.solve_roms_active` (stops at
        certified gap ``tol``, warm-started from the previous query's active groups).
    tol, gap_tol, max_iter, prune
        Solver settings; every solve reports its certified gap, and
        ``converged`` is ``gap <= gap_tol``. ``max_iter`` defaults to the
        solver's budget in :data:`SOLVERS` (ADMM iterations are cheap and
        many: 20,000; reweighting iterations: 100). ``tol`` and ``prune``
        are not used by ``"fast"``.
    velocities : sequence of float
        For the ``"diagonal"`` score (see :func:`dynlcd.roms.scores.velocity_band`).
    progress : bool
        A tqdm bar over the queries.
    prepared : RomsMap, optional
        The map already prepared for ``"fast"`` (built from ``map_feats.T``
        and groups of ``group_len``), when one map is matched many times
        (e.g. a λ grid); built here otherwise.
    keep_weights : bool
        Keep every solve's ``|A|`` (``SequenceMatches.weights``), e.g. for a
        failure gallery that must show the very solves a table scored.

    Returns
    -------
    SequenceMatches
        Every score variant of :func:`score_names`, from the same solves.
    """
    M = _as_matrix(map_feats, "map_feats")
    Qf = _as_matrix(query_feats, "query_feats")
    if M.shape[1] != Qf.shape[1]:
        raise ValueError(f"query_feats: expected {M.shape[1]} columns (as map_feats), got {Qf.shape[1]}")
    starts = np.asarray(starts, dtype=np.intp)
    if np.any(starts < 0) or np.any(starts + seq_len > len(Qf)):
        raise ValueError(f"starts: each sequence must lie inside the {len(Qf)} query frames")
    if solver not in SOLVERS:
        raise ValueError(f"solver: expected one of {tuple(SOLVERS)}, got {solver!r}")
    if max_iter is None:
        max_iter = SOLVERS[solver]
    D = np.ascontiguousarray(M.T)
    groups = contiguous_groups(D.shape[1], group_len)
    gstart, gsize = check_groups(groups, D.shape[1])
    if solver == "fast":
        if prepared is None:
            prepared = RomsMap(D, groups)
        elif (prepared.m, prepared.n) != D.shape or not np.array_equal(prepared.sizes, gsize):
            raise ValueError(f"prepared: expected a map of shape {D.shape} in groups of {group_len}, got "
                             f"({prepared.m}, {prepared.n}) in groups of {int(prepared.sizes[0])}")
        G = None
    else:
        G = D.T @ D
    K = len(starts)
    names = score_names()
    centre = {k: np.empty(K) for k in names}
    conf = {k: np.empty(K) for k in names}
    its, gaps = np.empty(K, dtype=np.intp), np.empty(K)
    windows = {"paper": 1.5 * group_len, "diagonal": float(seq_len)}
    loop = range(K)
    if progress:
        from tqdm.auto import tqdm

        loop = tqdm(loop, desc="ROMS queries")
    active = None
    kept: list | None = [] if keep_weights else None
    prev_t, prev = -2, None
    for q in loop:
        t = int(starts[q])
        Bq = Qf[t:t + seq_len].T
        if solver == "fast":
            A0 = theta0 = None
            if prev is not None and prev.theta is not None and t == prev_t + 1:  # s - 1 frames shared: shift by one
                A0 = np.concatenate([prev.A[:, 1:], prev.A[:, -1:]], axis=1)
                theta0 = np.concatenate([prev.theta[:, 1:], prev.theta[:, -1:]], axis=1)
            assert prepared is not None
            res = prepared.solve(Bq, lam1, lam2, gap_tol=gap_tol, max_iter=max_iter, A0=A0, theta0=theta0, warn=False)
            prev_t, prev = t, res
        elif solver == "irls":
            res = solve_roms(D, Bq, groups, lam1, lam2, tol=tol, max_iter=max_iter, gram=G, prune=prune,
                             gap_tol=gap_tol, warn=False)
        else:
            res = solve_roms_active(D, Bq, groups, lam1, lam2, tol=tol, max_iter=max_iter, gram=G, active=active,
                                    warn=False)
            active = res.active
        absA = np.abs(res.A)
        if kept is not None:
            kept.append(absA)
        for sc in SCORES:
            value, cen, anchor = candidate_scores(absA, gstart, gsize, sc, velocities)
            for cf in CONFIDENCES:
                name = sc if cf == "raw" else f"{sc}+{cf}"
                d = decide(value, cen, anchor, cf, window=windows[sc])
                centre[name][q], conf[name][q] = d.centre, d.confidence
        its[q], gaps[q] = res.iterations, res.gap
    conv = gaps <= gap_tol
    if not conv.all():
        log.info("match_sequences: %d of %d solves above gap_tol %.3g (worst %.3g)", int((~conv).sum()), K,
                 gap_tol, float(gaps.max()))
    return SequenceMatches(starts, centre, conf, its, gaps, conv, kept)


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n at normal quantile ``z``: :func:`dynlcd.metrics.wilson_interval`."""
    from dynlcd import metrics

    return metrics.wilson_interval(k, n, metrics.z_to_level(z))


def evaluate_sequences(centre, score, starts, seq_len: int, tolerance: float | None = None) -> dict:
    """Score sequence matches against aligned ground truth (query place t = map place t).

    A query sequence starting at ``t`` is correct when the predicted map place
    of its centre is within ``tolerance`` (default ``seq_len``) places of
    ``t + (seq_len - 1) / 2``. Every query has a true match.

    Parameters
    ----------
    centre : array_like, shape (K,), float
        Predicted map place of each sequence centre.
    score : array_like, shape (K,), float
        Confidence (higher = more confident).
    starts : array_like, shape (K,), int
    seq_len : int
    tolerance : float, optional

    Returns
    -------
    dict
        ``correct`` (K,) bool, ``r100`` (recall at 100 % precision), ``n``
        (queries), ``k100`` (queries recalled at 100 % precision),
        ``r100_ci`` (Wilson 95 %), ``ap``, ``acc`` (fraction correct),
        ``n_correct``, ``acc_ci``, ``pr`` (:class:`dynlcd.metrics.PRCurve`).
    """
    from dynlcd import metrics

    centre = np.asarray(centre, dtype=float)
    starts = np.asarray(starts)
    if centre.shape != starts.shape or np.shape(score) != starts.shape:
        raise ValueError(f"centre, score, starts: expected equal shapes, got {centre.shape}, "
                         f"{np.shape(score)}, {starts.shape}")
    tol = float(seq_len if tolerance is None else tolerance)
    correct = np.abs(centre - (starts + (seq_len - 1) / 2)) <= tol
    has_loop = np.ones_like(correct)
    n = int(len(correct))
    r100 = metrics.recall_at_full_precision(score, correct, has_loop)
    k100 = int(round(r100 * n))
    nc = int(correct.sum())
    return dict(correct=correct, r100=r100, n=n, k100=k100, r100_ci=wilson(k100, n),
                ap=metrics.average_precision(score, correct, has_loop), acc=float(correct.mean()), n_correct=nc,
                acc_ci=wilson(nc, n), pr=metrics.pr_curve(score, correct, has_loop))
