"""Eq. 8 of ROMS: the objective, Algorithm 1 (IRLS) and the cvxpy reference.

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
from dataclasses import dataclass

import numpy as np
from scipy import linalg

from dynlcd._checks import as_array, check_positive

__all__ = [
    "RomsResult",
    "VARIANTS",
    "variant_lambdas",
    "check_groups",
    "contiguous_groups",
    "roms_objective",
    "lambda_max",
    "roms_objective_smoothed",
    "solve_roms",
    "solve_roms_cvxpy",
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
    """A finite float64 matrix (``dynlcd._checks.as_array``), of ``shape`` when given."""
    return as_array(x, name, shape=shape if shape is not None else (None, None), dtype=np.float64)


def _check_lambda(lam, name: str) -> float:
    return check_positive(lam, name, allow_zero=True)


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
        True when the *certified* relative gap to the optimum (``gap``, a
        duality gap, see :mod:`dynlcd.roms.certificate`) is at most the
        solver's gap tolerance; False means not certified.
    zeta : float
        The smoothing constant used (absolute, in squared feature units).
    method : str
        ``"auto"``, ``"cholesky"``, ``"woodbury"`` (as requested), or
        ``"lstsq"`` when λ1 = λ2 = 0 (the frames decouple into least-squares
        fits), ``"active-set"`` for :func:`dynlcd.roms.solve_roms_active`.
    gap : float
        Certified relative gap ``(P(A) - dual) / P(A)`` at the returned A
        (an upper bound on ``(P(A) - P*) / P(A)``).
    active : ndarray of int, optional
        Active group indices (active-set solver only), for warm starts.
    theta : ndarray, shape (m, s), optional
        The feasible dual point behind ``gap`` (:func:`dynlcd.roms.solve_roms_fast`),
        a warm start for the next solve.
    """

    A: np.ndarray
    objective: np.ndarray
    smoothed: np.ndarray
    iterations: int
    converged: bool
    zeta: float
    method: str
    gap: float = float("nan")
    active: np.ndarray | None = None
    theta: np.ndarray | None = None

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
    gap_tol: float = 1e-4,
    zeta: float | None = None,
    A0=None,
    method: str = "auto",
    prune: float = 1e-10,
    gram=None,
    warn: bool = True,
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
        Algorithm 1's "while not converge": the smoothed objective decreases
        by less than ``tol`` times its value in one iteration. From then on
        the duality gap is checked every 10 iterations and the solver stops
        as soon as it is certified below ``gap_tol`` (or at ``max_iter``).
    max_iter : int
        Iteration budget.
    gap_tol : float
        ``converged`` is True iff, at exit, the certified relative duality
        gap (``result.gap``) is at most ``gap_tol``; otherwise a warning is
        logged. A small relative decrease alone is not convergence: at
        ``tol = 1e-3`` IRLS can stop 0.5 % above the optimum.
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
    warn : bool
        Log a warning when the gap is not certified (callers that report
        the gap of many solves turn it off).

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
        return RomsResult(A, np.array([exact]), np.array([smooth]), 0, True, zeta, "lstsq", 0.0)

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
    from dynlcd.roms.certificate import duality_gap

    it = 0
    gap = np.inf
    small_step = False
    while it < max_iter:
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
        small_step = small_step or smoothed[-2] - smooth <= tol * abs(smoothed[-2])
        # after the paper's stopping rule, keep going (checking every 10 steps) until the gap is certified
        if small_step and (it % 10 == 0 or smoothed[-2] - smooth <= tol * abs(smoothed[-2])):
            gap = duality_gap(A, D, B, starts, sizes, lam1, lam2, zeta=zeta, primal=exact).rel_gap
            if gap <= gap_tol:
                break
    if not np.isfinite(gap) or it >= max_iter:
        gap = duality_gap(A, D, B, starts, sizes, lam1, lam2, zeta=zeta, primal=exact).rel_gap
    converged = gap <= gap_tol
    if not converged and warn:
        log.warning("solve_roms: not converged: certified relative gap %.3g > gap_tol %.3g after %d iterations", gap, gap_tol, it)
    return RomsResult(A, np.asarray(objective), np.asarray(smoothed), it, converged, zeta, method, float(gap))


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


