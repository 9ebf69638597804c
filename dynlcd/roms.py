"""ROMS: sequence matching by structured sparsity (seed 002, Zhang et al. 2016).

A query sequence ``B`` (m, s) of s frames is explained by grouped templates
``D`` (m, n) through a weight matrix ``A`` (n, s) that minimises Eq. 8

.. math::

    \\lVert (DA - B)^\\top \\rVert_{2,1} + \\lambda_1 \\lVert A \\rVert_{2,1}
    + \\lambda_2 \\lVert A \\rVert_{G_1},

where :math:`\\lVert (DA-B)^\\top\\rVert_{2,1} = \\sum_i \\lVert D a_i - b_i\\rVert_2`
(one term per query frame, an absolute loss), :math:`\\lVert A\\rVert_{2,1} =
\\sum_j \\lVert a^j \\rVert_2` over the *rows* of ``A`` (one per template, across
the s frames) and :math:`\\lVert A\\rVert_{G_1} = \\sum_i \\sum_g \\lVert a_i^g\\rVert_2`
over per-frame, per-group blocks.

:func:`solve_roms` is Algorithm 1 (iteratively reweighted least squares) on
the ζ-smoothed objective of the paper's footnote; every square root
:math:`\\lVert x\\rVert_2` becomes :math:`\\sqrt{\\lVert x\\rVert_2^2 + \\zeta}`.
Each iteration solves, for every frame i,

.. math::

    (D^\\top D + \\operatorname{diag}(c_i))\\, a_i = D^\\top b_i,\\qquad
    c_i = (\\lambda_1 V + \\lambda_2 W^i) / u_{ii},

the paper's Eq. 11 divided by :math:`u_{ii}`. No inverse is formed: when
``n <= m`` each n×n system is Cholesky-factorised; when ``m < n`` the
push-through (Woodbury) identity
:math:`a_i = C_i^{-1} D^\\top (I_m + D C_i^{-1} D^\\top)^{-1} b_i` needs one m×m
Cholesky per frame, O(n m²) instead of O(n³).

:func:`solve_roms_cvxpy` states the unsmoothed Eq. 8 in cvxpy (Clarabel), the
reference the tests and the benchmark compare against.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np
from scipy import linalg

__all__ = [
    "RomsResult",
    "RomsConfig",
    "PRESETS",
    "VARIANTS",
    "variant_lambdas",
    "check_groups",
    "contiguous_groups",
    "roms_objective",
    "lambda_max",
    "roms_objective_smoothed",
    "solve_roms",
    "solve_roms_cvxpy",
    "group_scores",
    "detect_loop",
    "update_templates",
    "RomsMatch",
    "roms_match",
    "SequenceMatches",
    "match_sequences",
    "evaluate_sequences",
]

log = logging.getLogger(__name__)

#: The three versions of the paper (Sec. IV-A): which regulariser is kept.
VARIANTS = ("l21", "g1", "full")


def variant_lambdas(variant: str, lam1: float, lam2: float) -> tuple[float, float]:
    """λ1, λ2 of one of the paper's three versions.

    ``"l21"``: ℓ2,1 only (λ2 = 0); ``"g1"``: G1 only (λ1 = 0); ``"full"``: both.
    """
    if variant == "l21":
        return float(lam1), 0.0
    if variant == "g1":
        return 0.0, float(lam2)
    if variant == "full":
        return float(lam1), float(lam2)
    raise ValueError(f"variant: expected one of {VARIANTS}, got {variant!r}")


# ---------------------------------------------------------------- input checks


def check_groups(groups, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Validate a group labelling and return its run boundaries.

    Parameters
    ----------
    groups : array_like, shape (n,), int
        Group id of each template; every id must occupy one contiguous run.
    n : int
        Number of templates.

    Returns
    -------
    starts : ndarray, shape (k,), int
        Index of the first template of each group, in order.
    sizes : ndarray, shape (k,), int
        Number of templates in each group.
    """
    g = np.asarray(groups)
    if g.shape != (n,):
        raise ValueError(f"groups: expected shape ({n},) (one id per template), got {g.shape}")
    if n == 0:
        raise ValueError("groups: expected at least one template, got n = 0")
    if not np.issubdtype(g.dtype, np.integer):
        raise TypeError(f"groups: expected an integer array, got dtype {g.dtype}")
    change = np.flatnonzero(g[1:] != g[:-1]) + 1
    starts = np.concatenate([[0], change]).astype(np.intp)
    ids = g[starts]
    if len(np.unique(ids)) != len(ids):
        seen, dup = set(), None
        for v in ids.tolist():
            if v in seen:
                dup = v
                break
            seen.add(v)
        raise ValueError(f"groups: group ids must be contiguous runs; id {dup} appears in more than one run")
    sizes = np.diff(np.concatenate([starts, [n]])).astype(np.intp)
    return starts, sizes


def contiguous_groups(n: int, size: int) -> np.ndarray:
    """Group ids ``0, 0, …, 1, 1, …`` for n templates in runs of ``size`` (last run may be shorter).

    Returns
    -------
    ndarray, shape (n,), int64
    """
    if size < 1:
        raise ValueError(f"size: expected >= 1, got {size}")
    return (np.arange(n) // size).astype(np.int64)


def _as_matrix(x, name: str, shape=None) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D array, got shape {x.shape}")
    if shape is not None and x.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: contains non-finite values (nan or inf)")
    return x


def _check_lambda(lam, name: str) -> float:
    lam = float(lam)
    if not np.isfinite(lam) or lam < 0:
        raise ValueError(f"{name}: expected a finite value >= 0, got {lam}")
    return lam


def _check_problem(D, B, groups, lam1, lam2):
    D = _as_matrix(D, "D")
    B = _as_matrix(B, "B")
    if B.shape[0] != D.shape[0]:
        raise ValueError(f"B: expected {D.shape[0]} rows (feature dimension m of D), got shape {B.shape}")
    starts, sizes = check_groups(groups, D.shape[1])
    return D, B, starts, sizes, _check_lambda(lam1, "lam1"), _check_lambda(lam2, "lam2")


# ------------------------------------------------------------------ objectives


def _terms(A, D, B, starts):
    """Squared norms of: residual columns (s,), rows of A (n,), group blocks (k, s)."""
    R = D @ A - B
    res2 = np.einsum("ms,ms->s", R, R)
    row2 = np.einsum("ns,ns->n", A, A)
    grp2 = np.add.reduceat(A * A, starts, axis=0)
    return res2, row2, grp2


def roms_objective(A, D, B, groups, lam1: float, lam2: float) -> float:
    """Eq. 8 exactly: ``sum_i ||D a_i - b_i||_2 + lam1 sum_j ||a^j||_2 + lam2 sum_i sum_g ||a_i^g||_2``.

    Parameters
    ----------
    A : array_like, shape (n, s), float
        Weights; column i explains query frame i, row j belongs to template j.
    D : array_like, shape (m, n), float
        Templates as columns.
    B : array_like, shape (m, s), float
        Query frames as columns.
    groups : array_like, shape (n,), int
        Contiguous group id of each template.
    lam1, lam2 : float, >= 0
        Weights of the ℓ2,1 and G1 regularisers.

    Returns
    -------
    float
    """
    D, B, starts, _, lam1, lam2 = _check_problem(D, B, groups, lam1, lam2)
    A = _as_matrix(A, "A", (D.shape[1], B.shape[1]))
    res2, row2, grp2 = _terms(A, D, B, starts)
    return float(np.sqrt(res2).sum() + lam1 * np.sqrt(row2).sum() + lam2 * np.sqrt(grp2).sum())


def roms_objective_smoothed(A, D, B, groups, lam1: float, lam2: float, zeta: float) -> float:
    """The footnote's ζ-smoothed objective (each ``||x||`` replaced by ``sqrt(||x||² + zeta)``).

    This is what :func:`solve_roms` decreases monotonically (Theorem 1). Same
    arguments as :func:`roms_objective`, plus ``zeta`` (> 0).
    """
    D, B, starts, _, lam1, lam2 = _check_problem(D, B, groups, lam1, lam2)
    A = _as_matrix(A, "A", (D.shape[1], B.shape[1]))
    res2, row2, grp2 = _terms(A, D, B, starts)
    return _smoothed(res2, row2, grp2, lam1, lam2, zeta)


def _smoothed(res2, row2, grp2, lam1, lam2, zeta):
    f = np.sqrt(res2 + zeta).sum()
    if lam1 > 0:
        f += lam1 * np.sqrt(row2 + zeta).sum()
    if lam2 > 0:
        f += lam2 * np.sqrt(grp2 + zeta).sum()
    return float(f)


def lambda_max(D, B, groups) -> tuple[float, float]:
    """Smallest λ1 (with λ2 = 0) and smallest λ2 (with λ1 = 0) for which A = 0 is optimal.

    At A = 0 the loss has subgradient ``-D^T [b_1/||b_1||, …, b_s/||b_s||]``
    =: ``-C`` (n, s). A = 0 is optimal for the ℓ2,1-only problem iff
    ``λ1 >= max_j ||c^j||_2`` (rows), and for the G1-only problem iff
    ``λ2 >= max_{i,g} ||c_i^g||_2`` (per-frame group blocks). Useful to put λ
    on a scale that does not depend on the features.

    Returns
    -------
    lam1_max, lam2_max : float
    """
    D, B, starts, _, _, _ = _check_problem(D, B, groups, 0.0, 0.0)
    nb = np.linalg.norm(B, axis=0)
    C = D.T @ (B / np.where(nb > 0, nb, 1.0))
    lam1 = float(np.sqrt((C * C).sum(axis=1)).max())
    lam2 = float(np.sqrt(np.add.reduceat(C * C, starts, axis=0)).max())
    return lam1, lam2


# --------------------------------------------------------------------- solver


@dataclass(frozen=True)
class RomsResult:
    """What :func:`solve_roms` returns.

    Attributes
    ----------
    A : ndarray, shape (n, s), float64
        The weight matrix after the last iteration.
    objective : ndarray, shape (iterations + 1,), float64
        Eq. 8 (unsmoothed) at the initial point and after each iteration.
    smoothed : ndarray, shape (iterations + 1,), float64
        The ζ-smoothed objective at the same points (non-increasing, Theorem 1).
    iterations : int
        Number of reweighting iterations done.
    converged : bool
        True when the relative decrease of the smoothed objective fell below
        ``tol`` before ``max_iter``; False means the result is not converged.
    zeta : float
        The smoothing constant used (absolute, in squared feature units).
    method : str
        ``"auto"``, ``"cholesky"``, ``"woodbury"`` (as requested), or
        ``"lstsq"`` when λ1 = λ2 = 0 (the frames decouple into least-squares fits).
    """

    A: np.ndarray
    objective: np.ndarray
    smoothed: np.ndarray
    iterations: int
    converged: bool
    zeta: float
    method: str

    @property
    def final_objective(self) -> float:
        """Eq. 8 at the returned ``A``."""
        return float(self.objective[-1])


class _Systems:
    """The per-frame linear systems of one IRLS step, ``(D^T D + C_i) a_i = D^T b_i``.

    Templates whose term ``||d_j||^2 / c_ij`` is below ``prune`` are
    *negligible*: they are left out of the system matrix of that frame, and
    their weights follow from the kept ones, ``a_P = C_P^-1 (D_P^T b - G_PK a_K)``
    (exact for ``prune = 0``). For the kept set K the smaller of two exact
    forms is factorised by Cholesky, never inverted:

    * ``|K| <= m``: ``(C_K + G_KK) a_K = (D^T b)_K`` with the Gram matrix ``G = D^T D``;
    * ``|K| > m``: push-through / Woodbury, ``y = (I_m + D_K C_K^-1 D_K^T)^-1 b``,
      ``a = C^-1 D^T y`` -- O(|K| m^2) instead of O(|K|^3).
    """

    def __init__(self, D, B, prune, method, gram=None):
        self.D, self.B, self.prune, self.method = D, B, prune, method
        self.DT = np.ascontiguousarray(D.T)
        self.DtB = self.DT @ B
        self.colsq = np.einsum("mn,mn->n", D, D)
        self._G = gram

    @property
    def G(self):
        if self._G is None:
            self._G = self.DT @ self.D
        return self._G

    def solve(self, cinv):
        m, n = self.D.shape
        s = cinv.shape[1]
        A = np.empty((n, s))
        keep_all = cinv * self.colsq[:, None] > self.prune
        if self.method in ("auto", "woodbury") and m < n and keep_all.all():
            return self._woodbury_all(cinv)
        for i in range(s):
            w = cinv[:, i]
            keep = np.flatnonzero(w * self.colsq > self.prune) if self.prune > 0 else np.arange(n)
            k = len(keep)
            use_gram = self.method == "cholesky" or (self.method == "auto" and k <= m)
            if k == 0:
                A[:, i] = w * self.DtB[:, i]
                continue
            if use_gram:
                G = self.G
                K = G[np.ix_(keep, keep)] if k < n else G.copy()
                K.flat[:: k + 1] += 1.0 / w[keep]
                cf = linalg.cho_factor(K, lower=True, overwrite_a=True, check_finite=False)
                aK = linalg.cho_solve(cf, self.DtB[keep, i], check_finite=False)
                if k < n:
                    A[:, i] = w * (self.DtB[:, i] - G[:, keep] @ aK)
                A[keep, i] = aK
            else:
                if k == n:
                    M = (self.D * w) @ self.DT
                else:
                    M = (self.D[:, keep] * w[keep]) @ self.DT[keep]
                M.flat[:: m + 1] += 1.0
                cf = linalg.cho_factor(M, lower=True, overwrite_a=True, check_finite=False)
                y = linalg.cho_solve(cf, self.B[:, i], check_finite=False)
                A[:, i] = w * (self.DT @ y)
        return A

    def _woodbury_all(self, cinv):
        """Every template kept, m < n: ``M_i = I + (D C_i^-1/2)(D C_i^-1/2)^T`` by a symmetric rank-k update each."""
        m = self.D.shape[0]
        s = cinv.shape[1]
        Y = np.empty((m, s))
        sq = np.sqrt(cinv)
        for i in range(s):
            X = np.asfortranarray(self.D * sq[:, i])
            M = linalg.blas.dsyrk(1.0, X, beta=1.0, c=np.eye(m, order="F"), lower=0)  # upper triangle of I + X X^T
            cf = linalg.cho_factor(M, lower=False, overwrite_a=True, check_finite=False)
            Y[:, i] = linalg.cho_solve(cf, self.B[:, i], check_finite=False)
        return cinv * (self.DT @ Y)


def solve_roms(
    D,
    B,
    groups,
    lam1: float,
    lam2: float,
    *,
    tol: float = 1e-8,
    max_iter: int = 1000,
    zeta: float | None = None,
    A0=None,
    method: str = "auto",
    prune: float = 1e-10,
    gram=None,
) -> RomsResult:
    """Algorithm 1: IRLS for Eq. 8 with the footnote's ζ smoothing.

    Parameters
    ----------
    D : array_like, shape (m, n), float
        Templates as columns (features of the map frames).
    B : array_like, shape (m, s), float
        The query sequence, one frame per column.
    groups : array_like, shape (n,), int
        Contiguous group id of each template (a template sequence each).
    lam1, lam2 : float, >= 0
        Weights of ``||A||_{2,1}`` (rows) and ``||A||_{G1}`` (per-frame group blocks).
    tol : float
        Stop when the smoothed objective decreases by less than ``tol`` times
        its value in one iteration.
    max_iter : int
        Iteration budget; if reached first, ``converged`` is False and a
        warning is logged.
    zeta : float, optional
        Smoothing constant (absolute). Default ``1e-14 * mean_i ||b_i||²``
        (or 1e-14 if B is zero), small enough that the smoothed and the
        exact objective agree to well below 1e-4 relative.
    A0 : array_like, shape (n, s), optional
        Starting point. Default: the first reweighted step with all norms
        set to 1 (``c = lam1 + lam2``), or the least-squares fit when λ1 = λ2 = 0.
    method : {"auto", "cholesky", "woodbury"}
        Linear-system form. ``"auto"`` (default) factorises, per frame, the
        smaller of the ``|K|×|K|`` Gram system and the m×m Woodbury system, K
        being the templates that are not negligible (see ``prune``).
    prune : float
        A template whose term ``||d_j||² / c_ij`` in the frame's system is
        below ``prune`` (relative to the identity of the Woodbury matrix) is
        left out of that frame's system matrix; its weight is still updated
        from the kept ones. 0 keeps every template (the literal Algorithm 1).
        The default 1e-10 changes the optimum by far less than the 1e-4
        relative gap the tests check against cvxpy.
    gram : array_like, shape (n, n), optional
        ``D.T @ D`` if already known (a fixed map queried many times).

    Returns
    -------
    RomsResult
    """
    D, B, starts, sizes, lam1, lam2 = _check_problem(D, B, groups, lam1, lam2)
    if max_iter < 1:
        raise ValueError(f"max_iter: expected >= 1, got {max_iter}")
    if gram is not None:
        gram = _as_matrix(gram, "gram", (n_templates := D.shape[1], n_templates))
    if not (prune >= 0):
        raise ValueError(f"prune: expected >= 0, got {prune}")
    if not (tol > 0):
        raise ValueError(f"tol: expected > 0, got {tol}")
    m, n = D.shape
    s = B.shape[1]
    if zeta is None:
        scale = float(np.mean(np.einsum("ms,ms->s", B, B)))
        zeta = 1e-14 * (scale if scale > 0 else 1.0)
    zeta = float(zeta)
    if not (zeta > 0 and np.isfinite(zeta)):
        raise ValueError(f"zeta: expected a finite value > 0, got {zeta}")

    def record(A):
        res2, row2, grp2 = _terms(A, D, B, starts)
        exact = float(np.sqrt(res2).sum() + lam1 * np.sqrt(row2).sum() + lam2 * np.sqrt(grp2).sum())
        return exact, _smoothed(res2, row2, grp2, lam1, lam2, zeta), res2, row2, grp2

    # λ1 = λ2 = 0: the frames decouple into least-squares fits (||r|| and ||r||² share minimisers)
    if lam1 == 0 and lam2 == 0:
        A = np.linalg.lstsq(D, B, rcond=None)[0]
        exact, smooth, *_ = record(A)
        return RomsResult(A, np.array([exact]), np.array([smooth]), 0, True, zeta, "lstsq")

    if method not in ("auto", "cholesky", "woodbury"):
        raise ValueError(f"method: expected 'auto', 'cholesky' or 'woodbury', got {method!r}")
    systems = _Systems(D, B, prune, method, gram)
    step = systems.solve

    if A0 is None:
        A = step(np.full((n, s), 1.0 / (lam1 + lam2)))
    else:
        A = _as_matrix(A0, "A0", (n, s)).copy()

    exact, smooth, res2, row2, grp2 = record(A)
    objective, smoothed = [exact], [smooth]
    converged = False
    it = 0
    for _ in range(max_iter):
        it += 1
        # Eq. 9-11 weights: U from residual columns, V from rows of A, W^i from group blocks
        u = 0.5 / np.sqrt(res2 + zeta)  # (s,)
        c = np.zeros((n, s))
        if lam1 > 0:
            c += (lam1 * 0.5 / np.sqrt(row2 + zeta))[:, None]
        if lam2 > 0:
            c += np.repeat(lam2 * 0.5 / np.sqrt(grp2 + zeta), sizes, axis=0)
        cinv = u[None, :] / c
        A = step(cinv)
        exact, smooth, res2, row2, grp2 = record(A)
        objective.append(exact)
        smoothed.append(smooth)
        if smoothed[-2] - smooth <= tol * abs(smoothed[-2]):
            converged = True
            break
    if not converged:
        log.warning("solve_roms: not converged after %d iterations (last relative decrease %.3g > tol %.3g)",
                    max_iter, (smoothed[-2] - smoothed[-1]) / max(abs(smoothed[-2]), 1e-300), tol)
    return RomsResult(A, np.asarray(objective), np.asarray(smoothed), it, converged, zeta, method)


def solve_roms_cvxpy(D, B, groups, lam1: float, lam2: float, *, solver: str = "CLARABEL", **solver_kw):
    """Eq. 8 (unsmoothed) solved by cvxpy, the reference for :func:`solve_roms`.

    Parameters are those of :func:`roms_objective`; ``solver`` and
    ``solver_kw`` go to ``cvxpy.Problem.solve``.

    Returns
    -------
    A : ndarray, shape (n, s), float64
    value : float
        The optimal value reported by the solver.
    """
    import cvxpy as cp

    D, B, starts, sizes, lam1, lam2 = _check_problem(D, B, groups, lam1, lam2)
    n, s = D.shape[1], B.shape[1]
    A = cp.Variable((n, s))
    terms = [cp.sum(cp.norm(D @ A - B, 2, axis=0))]
    if lam1 > 0:
        terms.append(lam1 * cp.sum(cp.norm(A, 2, axis=1)))
    if lam2 > 0:
        blocks = [cp.sum(cp.norm(A[a:a + z, :], 2, axis=0)) for a, z in zip(starts.tolist(), sizes.tolist(), strict=True)]
        terms.append(lam2 * cp.sum(cp.hstack(blocks)))
    prob = cp.Problem(cp.Minimize(cp.sum(cp.hstack(terms))))
    prob.solve(solver=solver, **solver_kw)
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise RuntimeError(f"solve_roms_cvxpy: solver {solver} returned status {prob.status!r}")
    return np.asarray(A.value, dtype=np.float64), float(prob.value)


# ------------------------------------------------------- decision and update


def group_scores(A, groups) -> np.ndarray:
    """The decision statistic of Sec. III-B: ``sum_i ||a_i^j||_1 / s`` for every group j.

    Parameters
    ----------
    A : array_like, shape (n, s), float
    groups : array_like, shape (n,), int

    Returns
    -------
    ndarray, shape (k,), float64
        One score per group, groups in order of appearance.
    """
    A = _as_matrix(A, "A")
    starts, _ = check_groups(groups, A.shape[0])
    return _group_scores(np.abs(A), starts)


def _group_scores(absA: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """:func:`group_scores` on ``|A|`` with checked group starts (no validation, for loops)."""
    return np.add.reduceat(absA, starts, axis=0).sum(axis=1) / absA.shape[1]


def detect_loop(A, groups, tau: float) -> tuple[int, float]:
    """Apply the decision rule: the best group if its score reaches ``tau``.

    Returns
    -------
    group : int
        Id (value in ``groups``) of the best-scoring group, or -1 when its
        score is below ``tau`` (no loop).
    score : float
        The best group's score.
    """
    scores = group_scores(A, groups)
    starts, _ = check_groups(groups, np.asarray(A).shape[0])
    j = int(np.argmax(scores))
    gid = int(np.asarray(groups)[starts[j]])
    return (gid if scores[j] >= tau else -1), float(scores[j])


def update_templates(D, groups, B, group_id: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Template update ``D <- [D, B]``: the processed query becomes a new group.

    Parameters
    ----------
    D : array_like, shape (m, n), float
    groups : array_like, shape (n,), int
    B : array_like, shape (m, s), float
    group_id : int, optional
        Id of the new group (default: max existing id + 1).

    Returns
    -------
    D : ndarray, shape (m, n + s), float64
    groups : ndarray, shape (n + s,), int64
    """
    D = _as_matrix(D, "D")
    B = _as_matrix(B, "B")
    if B.shape[0] != D.shape[0]:
        raise ValueError(f"B: expected {D.shape[0]} rows, got shape {B.shape}")
    check_groups(groups, D.shape[1])
    g = np.asarray(groups, dtype=np.int64)
    new = int(g.max()) + 1 if group_id is None else int(group_id)
    if new in set(g.tolist()):
        raise ValueError(f"group_id: {new} is already used by an existing group")
    return np.hstack([D, B]), np.concatenate([g, np.full(B.shape[1], new, dtype=np.int64)])


# -------------------------------------------------------- matching a sequence


@dataclass(frozen=True)
class RomsConfig:
    """Settings of ROMS sequence matching.

    Attributes
    ----------
    variant : str
        ``"l21"``, ``"g1"`` or ``"full"`` (see :data:`VARIANTS`).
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


#: Named configurations: the paper's three versions (see :data:`VARIANTS`).
PRESETS = {
    "full": RomsConfig(variant="full"),
    "l21": RomsConfig(variant="l21"),
    "g1": RomsConfig(variant="g1"),
}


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


@dataclass(frozen=True)
class SequenceMatches:
    """ROMS run over many query sequences against one map.

    Attributes
    ----------
    starts : ndarray, shape (K,), int
        First query frame of each sequence.
    group : ndarray, shape (K,), int
        Best template group (index in order of appearance).
    centre : ndarray, shape (K,), float
        Predicted map position of the sequence centre: the ``|A|``-weighted mean
        template index inside the best group.
    score : ndarray, shape (K,), float
        Decision score of the best group (higher = more confident).
    iterations : ndarray, shape (K,), int
    converged : ndarray, shape (K,), bool
    """

    starts: np.ndarray
    group: np.ndarray
    centre: np.ndarray
    score: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


def match_sequences(map_feats, query_feats, starts, seq_len: int, group_len: int, lam1: float, lam2: float,
                    *, tol: float = 1e-3, max_iter: int = 100, prune: float = 1e-10) -> SequenceMatches:
    """Match query sequences ``query_feats[t : t + seq_len]`` (t in ``starts``) against a grouped map.

    Parameters
    ----------
    map_feats : array_like, shape (N, m)
        One template per row, in traversal order; grouped into runs of ``group_len``.
    query_feats : array_like, shape (Q, m)
    starts : array_like of int, shape (K,)
    seq_len, group_len : int
    lam1, lam2 : float
    tol, max_iter, prune
        Passed to :func:`solve_roms` (a loose ``tol`` suffices for ranking).

    Returns
    -------
    SequenceMatches
    """
    M = _as_matrix(map_feats, "map_feats")
    Qf = _as_matrix(query_feats, "query_feats")
    if M.shape[1] != Qf.shape[1]:
        raise ValueError(f"query_feats: expected {M.shape[1]} columns (as map_feats), got {Qf.shape[1]}")
    starts = np.asarray(starts, dtype=np.intp)
    if np.any(starts < 0) or np.any(starts + seq_len > len(Qf)):
        raise ValueError(f"starts: each sequence must lie inside the {len(Qf)} query frames")
    D = np.ascontiguousarray(M.T)
    groups = contiguous_groups(D.shape[1], group_len)
    gstart, gsize = check_groups(groups, D.shape[1])
    G = D.T @ D
    K = len(starts)
    out = {k: np.empty(K, dtype=t) for k, t in
           [("group", np.intp), ("centre", float), ("score", float), ("iterations", np.intp), ("converged", bool)]}
    for q, t in enumerate(starts):
        res = solve_roms(D, Qf[t:t + seq_len].T, groups, lam1, lam2, tol=tol, max_iter=max_iter, gram=G,
                         prune=prune)
        absA = np.abs(res.A)
        sc = _group_scores(absA, gstart)
        j = int(np.argmax(sc))
        w = absA[gstart[j]:gstart[j] + gsize[j]].sum(axis=1)
        idx = np.arange(gstart[j], gstart[j] + gsize[j])
        out["group"][q] = j
        out["centre"][q] = float((w * idx).sum() / w.sum()) if w.sum() > 0 else float(idx.mean())
        out["score"][q] = sc[j]
        out["iterations"][q] = res.iterations
        out["converged"][q] = res.converged
    return SequenceMatches(starts, **out)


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
        ``correct`` (K,) bool, ``r100`` (recall at 100 % precision), ``ap``,
        ``acc`` (fraction correct), ``pr`` (:class:`dynlcd.metrics.PRCurve`).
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
    return dict(correct=correct, r100=metrics.recall_at_full_precision(score, correct, has_loop),
                ap=metrics.average_precision(score, correct, has_loop), acc=float(correct.mean()),
                pr=metrics.pr_curve(score, correct, has_loop))
