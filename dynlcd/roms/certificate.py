"""A certified bound on the distance to the optimum of Eq. 8: the duality gap.

Writing each loss term as ``||r|| = max_{||θ|| <= 1} <θ, r>`` gives the dual
of Eq. 8,

.. math::

    \\max_\\Theta\\; \\langle \\Theta, B\\rangle \\quad\\text{s.t.}\\quad
    \\lVert\\theta_i\\rVert_2 \\le 1,\\;\\; D^\\top\\Theta = Z_1 + Z_2,\\;\\;
    \\lVert z_1^j\\rVert_2 \\le \\lambda_1 \\;(\\text{rows}),\\;\\;
    \\lVert (z_2)_i^g\\rVert_2 \\le \\lambda_2 \\;(\\text{group blocks}).

Every feasible Θ gives a lower bound on the optimum, so for any A,
``P(A) - <Θ, B>`` bounds ``P(A) - P*`` from above: a *certificate*, not an
estimate. From an iterate A we take the residual directions
``θ_i = (b_i - D a_i) / sqrt(||b_i - D a_i||² + ζ)`` and split
``C = D^T Θ`` into ``Z1 + Z2``. The split decouples by template group (a row
belongs to one group, a block to one group), so each group takes the best of
a few exact splits: the smoothed stationarity split ``Z1 = λ1 a^j /
sqrt(||a^j||² + ζ)`` (exact at the smoothed optimum), a scalar split
``Z1 = α C``, and "rows first" / "blocks first" projections. Θ is then scaled
by ``1 / max(1, t)`` with ``t`` the largest ratio of a row or block norm to
its λ, which makes it feasible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Certificate", "duality_gap", "group_violation"]


@dataclass(frozen=True)
class Certificate:
    """Primal value, a dual lower bound and their gap.

    Attributes
    ----------
    primal : float
        Eq. 8 at the iterate.
    dual : float
        A lower bound on the optimum (the dual objective at a feasible point).
    t : ndarray, shape (k,), float64
        Per group, how far the unscaled dual point is from feasible
        (``<= 1``: feasible). Groups outside an active set with ``t > 1`` are
        the ones a solver must add.
    """

    primal: float
    dual: float
    t: np.ndarray

    @property
    def gap(self) -> float:
        """``primal - dual`` (>= 0 up to rounding): bounds ``P(A) - P*``."""
        return float(self.primal - self.dual)

    @property
    def rel_gap(self) -> float:
        """``gap / primal`` (0 when the primal value is 0)."""
        return float(self.gap / self.primal) if self.primal > 0 else 0.0


def _pad_index(starts: np.ndarray, sizes: np.ndarray, n: int) -> np.ndarray:
    """(k, L) template index of each group slot, ``n`` (a zero row) for padding."""
    L = int(sizes.max())
    off = np.arange(L)
    idx = starts[:, None] + off[None, :]
    return np.where(off[None, :] < sizes[:, None], idx, n)


def _split_t(C3, Z3, lam1, lam2):
    """Per-group t of the exact split C = Z1 + (C - Z1), arrays (k, L, s)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.sqrt(np.einsum("kls,kls->kl", Z3, Z3)).max(axis=1) / lam1
        Y = C3 - Z3
        b = np.sqrt(np.einsum("kls,kls->ks", Y, Y)).max(axis=1) / lam2
    return np.maximum(r, b)


def _project_rows(X, radius):
    nr = np.sqrt(np.einsum("kls,kls->kl", X, X))
    return X * np.minimum(1.0, radius / np.maximum(nr, 1e-300))[:, :, None]


def _project_blocks(X, radius):
    nb = np.sqrt(np.einsum("kls,kls->ks", X, X))
    return X * np.minimum(1.0, radius / np.maximum(nb, 1e-300))[:, None, :]


def _support_splits(C3, A3, row_act, blk_act, rn, lam1, lam2):
    """Splits from a guessed support: KKT on the support, C split greedily on the rest.

    On an active row and active block ``z1 = lam1 a / ||a^j||``; an active
    row in a zero block has ``z1 = 0``; a zero row in an active block has
    ``z2 = 0`` (``z1 = C``); the entries of zero rows in zero blocks are
    free, given first to the rows' or first to the blocks' remaining budget.
    """
    both = row_act[:, :, None] & blk_act[:, None, :]
    zr_ab = (~row_act)[:, :, None] & blk_act[:, None, :]
    free = (~row_act)[:, :, None] & (~blk_act)[:, None, :]
    Zfix = np.where(both, lam1 * A3 / np.maximum(rn, 1e-300)[:, :, None], 0.0) + np.where(zr_ab, C3, 0.0)
    F = np.where(free, C3, 0.0)
    out = []
    # rows first
    budget = np.maximum(lam1 * lam1 - np.einsum("kls,kls->kl", Zfix, Zfix), 0.0)
    fn = np.sqrt(np.einsum("kls,kls->kl", F, F))
    out.append(Zfix + F * np.minimum(1.0, np.sqrt(budget) / np.maximum(fn, 1e-300))[:, :, None])
    # blocks first: the zero blocks' fixed part is C on active rows
    Y = np.where(row_act[:, :, None] & (~blk_act)[:, None, :], C3, 0.0)
    bbudget = np.maximum(lam2 * lam2 - np.einsum("kls,kls->ks", Y, Y), 0.0)
    fb = np.sqrt(np.einsum("kls,kls->ks", F, F))
    out.append(Zfix + F * (1.0 - np.minimum(1.0, np.sqrt(bbudget) / np.maximum(fb, 1e-300)))[:, None, :])
    return out


def group_violation(C, starts, sizes, lam1: float, lam2: float, A=None, zeta: float = 0.0) -> np.ndarray:
    """Per group, the smallest ``t`` found such that ``C`` splits into feasible ``t Z1 + t Z2``.

    Parameters
    ----------
    C : ndarray, shape (n, s)
        ``D^T Θ``.
    starts, sizes : ndarray, shape (k,), int
        Group runs (see :func:`dynlcd.roms.check_groups`).
    lam1, lam2 : float
    A : ndarray, shape (n, s), optional
        The primal iterate; adds the stationarity split.
    zeta : float
        Smoothing constant of that split.

    Returns
    -------
    ndarray, shape (k,), float64
        An upper bound on the dual norm of each group's block of ``C``.
    """
    n, s = C.shape
    if lam1 == 0 and lam2 == 0:
        return np.where(np.abs(C).max(axis=1) > 0, np.inf, 0.0)[starts]  # only C = 0 is feasible
    idx = _pad_index(starts, sizes, n)
    C3 = np.vstack([C, np.zeros((1, s))])[idx]  # (k, L, s)
    row = np.sqrt(np.einsum("kls,kls->kl", C3, C3)).max(axis=1)
    col = np.sqrt(np.einsum("kls,kls->ks", C3, C3)).max(axis=1)
    if lam2 == 0:
        return row / lam1
    if lam1 == 0:
        return col / lam2
    with np.errstate(divide="ignore", invalid="ignore"):
        best = np.where((row > 0) & (col > 0), row * col / (lam1 * col + lam2 * row), 0.0)  # Z1 = alpha C
    cands = [_project_rows(C3, lam1)]  # rows first
    cands.append(C3 - _project_blocks(C3, lam2))  # blocks first
    if A is not None:
        A3 = np.vstack([A, np.zeros((1, s))])[idx]
        rn = np.sqrt(np.einsum("kls,kls->kl", A3, A3))
        bn = np.sqrt(np.einsum("kls,kls->ks", A3, A3))
        cands.append(lam1 * A3 / np.sqrt(rn * rn + zeta + 1e-300)[:, :, None])  # smoothed stationarity
        top = max(float(rn.max()), 1e-300)
        for rel in (1e-3, 1e-5, 1e-7):
            cands += _support_splits(C3, A3, rn > rel * top, bn > rel * top, rn, lam1, lam2)
    for Z in cands:
        best = np.minimum(best, _split_t(C3, Z, lam1, lam2))
    return best


def duality_gap(A, D, B, starts, sizes, lam1: float, lam2: float, *, zeta: float = 0.0, R=None,
                primal: float | None = None) -> Certificate:
    """Certified gap of an iterate of Eq. 8 (inputs already checked).

    Parameters
    ----------
    A : ndarray, shape (n, s)
    D : ndarray, shape (m, n)
    B : ndarray, shape (m, s)
    starts, sizes : ndarray, shape (k,), int
    lam1, lam2 : float
    zeta : float
        Smoothing of the residual directions and of the stationarity split
        (the solver's ζ; 0 for an unsmoothed iterate).
    R : ndarray, shape (m, s), optional
        ``B - D A`` if already known.
    primal : float, optional
        Eq. 8 at A if already known.

    Returns
    -------
    Certificate
    """
    if R is None:
        R = B - D @ A
    res = np.sqrt(np.einsum("ms,ms->s", R, R))
    if primal is None:
        grp2 = np.add.reduceat(A * A, starts, axis=0)
        primal = float(res.sum() + lam1 * np.sqrt(np.einsum("ns,ns->n", A, A)).sum()
                       + lam2 * np.sqrt(grp2).sum())
    Theta = R / np.maximum(np.sqrt(res * res + zeta), 1e-300)
    t = group_violation(D.T @ Theta, starts, sizes, lam1, lam2, A=A, zeta=zeta)
    dual = float(np.einsum("ms,ms->", Theta, B)) / max(1.0, float(t.max()))
    return Certificate(float(primal), max(dual, 0.0), t)
