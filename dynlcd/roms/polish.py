"""The second-order finish of full ROMS: Newton on the support found by the ADMM, certified by the whole-map gap.

For both regularisers the variational finish (:mod:`dynlcd.roms.newton`) is
degenerate where a zero row meets a zero block. This finish works on Eq. 8
itself instead. Once the ADMM's support has settled, the entries
``E = {(j, i): x_ji ≠ 0 and y_ji ≠ 0}`` (the row-sparse and the block-sparse
copy agree) are fixed and Eq. 8 restricted to them,

.. math::

    F(a) = \\sum_i \\lVert D_{E_i} a_{E_i} - b_i\\rVert + \\lambda_1 \\sum_j \\lVert a^j\\rVert
    + \\lambda_2 \\sum_{g,i} \\lVert a_i^g\\rVert,

is smooth while every residual column, row and block of the support is
non-zero. Its minimiser is found by Newton steps whose systems are solved
by preconditioned conjugate gradients (each Hessian product costs two
products with the support's templates, O(m · rows · s); no matrix of the
support's size is formed, let alone an n×n one), globalised by an Armijo
search on F.

**Certificate.** At the polished point the dual point is the residual
direction ``θ_i = -(D a_i - b_i) / ||D a_i - b_i||`` and ``C = D^T θ`` is split
as the subgradients say: ``Z1 = λ1 a^j / ||a^j||`` on the support's rows,
``Z2 = λ2 a_i^g / ||a_i^g||`` on its blocks, so ``Z1 = C`` on a zero row's
entries in a non-zero block, ``Z2 = C`` on a zero block's entries in a
non-zero row, and where a zero row meets a zero block the split is
completed from the ADMM's own split (then by alternating projections,
:func:`dynlcd.roms.newton._corner_split`, in the groups still violated).
That candidate goes through the same whole-map certificate as every ADMM
iterate (:meth:`dynlcd.roms.RomsMap.certify`: θ scaled by the largest
violation), so a wrong support can only cost time, never a false
certificate.
"""

from __future__ import annotations

import logging

import numpy as np

from dynlcd.roms.newton import NewtonResult, _corner_split

__all__ = ["polish_support"]

log = logging.getLogger(__name__)

#: rows and blocks of the ADMM support below this fraction of the largest are left out of the polish
PRUNE = 1e-6
#: a polish whose certified gap is still above this after two Newton steps is on a wrong support: it stops
ABANDON = 1e-2


class _Restricted:
    """Eq. 8 on a fixed support: values, gradients and Hessian products on the support's rows (p of them)."""

    def __init__(self, D, B, lam1, lam2, mask, starts, sizes):
        self.D, self.B, self.lam1, self.lam2 = D, B, lam1, lam2
        self.DT = np.ascontiguousarray(D.T)
        self.mask = mask  # (p, s) bool
        self.starts, self.sizes = starts, sizes
        self.rep = np.repeat(np.arange(len(starts)), sizes)  # the group of each support row
        self.col2 = np.einsum("pm,pm->p", self.DT, self.DT)[:, None]

    def _bn(self, A):
        return np.sqrt(np.add.reduceat(A * A, self.starts, axis=0))

    def value(self, A):
        R = self.D @ A - self.B
        rn = np.sqrt(np.einsum("ms,ms->s", R, R))
        f = rn.sum() + self.lam1 * np.sqrt(np.einsum("ps,ps->p", A, A)).sum() + self.lam2 * self._bn(A).sum()
        return float(f), R, rn

    def derivs(self, A, R, rn):
        """Gradient on the support and the pieces of the Hessian product (None when a norm of the support is 0)."""
        an = np.sqrt(np.einsum("ps,ps->p", A, A))
        bn = self._bn(A)
        row_on = self.mask.any(axis=1)
        blk_on = np.add.reduceat(self.mask, self.starts, axis=0) > 0
        if np.any(rn <= 0) or np.any(an[row_on] <= 0) or np.any(bn[blk_on] <= 0):
            return None
        U = R / rn
        an_s = np.where(an > 0, an, np.inf)[:, None]
        bn_s = np.repeat(np.where(bn > 0, bn, np.inf), self.sizes, axis=0)
        Ahat, Bhat = A / an_s, A / bn_s
        g = (self.DT @ U + self.lam1 * Ahat + self.lam2 * Bhat) * self.mask
        dres = (self.col2 - (self.DT @ U) ** 2) / rn
        diag = dres + self.lam1 * (1 - Ahat ** 2) / an_s + self.lam2 * (1 - Bhat ** 2) / bn_s
        diag = np.where(self.mask, np.maximum(diag, 1e-12 * float(diag[self.mask].max(initial=1.0))), 1.0)
        return g, dict(U=U, rn=rn, Ahat=Ahat, l1an=self.lam1 / an_s, Bhat=Bhat, l2bn=self.lam2 / bn_s, diag=diag)

    def hv(self, h, V):
        """The Hessian of F on the support times V (p, s)."""
        U = h["U"]
        W = self.D @ V
        W -= U * (U * W).sum(axis=0)
        W /= h["rn"]
        out = self.DT @ W
        Ah = h["Ahat"]
        out += h["l1an"] * (V - Ah * (Ah * V).sum(axis=1)[:, None])
        hb = h["Bhat"]
        dotb = np.add.reduceat(hb * V, self.starts, axis=0)
        out += h["l2bn"] * (V - hb * dotb[self.rep])
        out *= self.mask
        return out



def _pcg(hv, g, prec, mask, iters: int, rtol: float):
    """Solve ``H d = -g`` on the mask by conjugate gradients preconditioned by ``prec`` (Jacobi: the diagonal);
    stops on negative curvature."""
    d = np.zeros_like(g)
    r = -g
    z = prec(r)
    p = z.copy()
    rz = float(np.sum(r * z))
    r0 = np.sqrt(float(np.sum(r * r)))
    k = 0
    for k in range(1, iters + 1):  # noqa: B007
        Hp = hv(p)
        pHp = float(np.sum(p * Hp))
        if pHp <= 0:
            break
        alpha = rz / pHp
        d += alpha * p
        r -= alpha * Hp
        if np.sqrt(float(np.sum(r * r))) <= rtol * r0:
            break
        z = prec(r)
        rz_new = float(np.sum(r * z))
        p = z + (rz_new / rz) * p
        rz = rz_new
    return d * mask, k


def polish_support(M, B, lam1: float, lam2: float, X, Y, Z1_admm=None, *, gap_tol: float = 1e-4,
                   max_steps: int = 8, cg_iters: int = 100, abandon: float = 1.0) -> NewtonResult | None:
    """Newton on Eq. 8 restricted to the support on which the ADMM copies ``X`` and ``Y`` agree, certified.

    Parameters
    ----------
    M : RomsMap
        The prepared map (the whole map: the certificate is over all of it).
    B : ndarray, shape (m, s), float64
    lam1, lam2 : float, > 0
    X, Y : ndarray, shape (n, s), float64
        The ADMM's row-sparse and block-sparse copies; the support is
        where both are non-zero, the start their mean there.
    Z1_admm : ndarray, shape (n, s), optional
        The ADMM's row part of the split (``σ1 V``), used where a zero row
        meets a zero block.
    gap_tol : float
        Certified relative gap to reach.
    max_steps, cg_iters : int
        Newton steps, and CG iterations per step, at most.
    abandon : float
        Stop after two steps when the certified gap is still above
        ``min(ABANDON, abandon)`` (the caller passes half its own gap: a
        polish that has not beaten it by then is on a wrong support).

    Returns
    -------
    NewtonResult or None
        The certified polished pair (``converged`` iff its gap ≤ gap_tol),
        or None when the support is empty or a norm of it vanished (the
        ADMM goes on).
    """
    n, s = X.shape
    E = (X != 0) & (Y != 0)
    # rows and blocks of the support that are rounding-sized (the ADMM shrinks them to 0 only slowly) leave it:
    # F is not smooth there
    A0 = np.where(E, 0.5 * (X + Y), 0.0)
    an0 = np.sqrt(np.einsum("ns,ns->n", A0, A0))
    bn0 = np.sqrt(np.add.reduceat(A0 * A0, M.starts, axis=0))
    E &= (an0 > PRUNE * max(float(an0.max(initial=0.0)), 1e-300))[:, None]
    E &= np.repeat(bn0 > PRUNE * max(float(bn0.max(initial=0.0)), 1e-300), M.sizes, axis=0)
    rows = np.flatnonzero(E.any(axis=1))
    if len(rows) == 0:
        return None
    # the support's rows, grouped as in the map (runs of equal group id)
    gid = M.groups[rows]
    starts = np.flatnonzero(np.r_[True, gid[1:] != gid[:-1]])
    sizes = np.diff(np.r_[starts, len(rows)])
    prob = _Restricted(np.ascontiguousarray(M.D[:, rows]), B, lam1, lam2, E[rows], starts, sizes)
    A = np.where(E[rows], 0.5 * (X[rows] + Y[rows]), 0.0)
    f, R, rn = prob.value(A)
    steps = ncg = 0
    g0 = g_prev = None
    cert = None  # the certificate of the current point, when already computed
    for steps in range(max_steps + 1):  # noqa: B007 (steps is reported)
        der = prob.derivs(A, R, rn)
        if der is None:
            log.debug("polish: a norm of the support vanished at step %d", steps)
            return None
        g, h = der
        gn = float(np.sqrt(np.sum(g * g)))
        g0 = gn if g0 is None else g0
        if gn <= 1e-11 * max(g0, 1e-300) or gn <= 1e-13 * max(f, 1e-300) or steps == max_steps:
            break
        if g_prev is not None and steps >= 3 and gn > 0.25 * g_prev:
            break  # not the fast local convergence of the right support: certify what there is and stop
        if steps == 2:  # two steps in: on the right support the gap is already small, on a wrong one it is not
            cert = _certify(M, B, lam1, lam2, rows, A, Z1_admm)
            P2, dual2 = cert[2], cert[3]
            if P2 - dual2 <= gap_tol * P2 or P2 - dual2 > min(ABANDON, abandon) * P2:
                break
            cert = None
        g_prev = gn
        # inexact Newton: CG to a relative residual min(0.1, ||g|| / ||g0||)
        d, k = _pcg(lambda V, h=h: prob.hv(h, V), g, lambda R, dg=h["diag"]: R / dg, E[rows], cg_iters, min(0.1, gn / g0))
        ncg += k
        slope = float(np.sum(g * d))
        if not slope < 0:
            break
        t = 1.0
        while t > 1e-8:
            An = A + t * d
            fn, Rn, rnn = prob.value(An)
            if fn <= f + 1e-4 * t * slope:
                break
            t *= 0.5
        else:
            break
        A, f, R, rn = An, fn, Rn, rnn
    Af, theta_f, P, dual, tmax = cert if cert is not None else _certify(M, B, lam1, lam2, rows, A, Z1_admm)
    log.debug("polish: %d steps (%d cg), %d entries on %d rows, gap %.2e (largest violation %.6f)", steps, ncg,
              int(E.sum()), len(rows), (P - dual) / P, tmax)
    return NewtonResult(Af, theta_f, P, dual, steps, P - dual <= gap_tol * P)


def _certify(M, B, lam1, lam2, rows, A, Z1_admm):
    """Eq. 8 at the support's point A (rows ``rows`` of the map) and its whole-map dual bound (see the module)."""
    n, s = M.n, B.shape[1]
    Af = np.zeros((n, s))
    Af[rows] = A
    an = np.sqrt(np.einsum("ns,ns->n", Af, Af))
    bn = np.repeat(M._block_norms(Af), M.sizes, axis=0)
    row_on = (an > 0)[:, None]
    blk_on = bn > 0
    Z1p = lam1 * Af / np.where(an > 0, an, np.inf)[:, None]
    Z2p = lam2 * Af / np.where(bn > 0, bn, np.inf)
    corner = ~row_on & ~blk_on
    RR = M.D @ Af - B
    theta = -RR / np.sqrt(np.einsum("ms,ms->s", RR, RR))

    def split(guess):
        def make(C):
            corners = guess(C) if callable(guess) else guess
            Z1 = np.where(row_on, Z1p, np.where(blk_on, C - Z2p, corners))
            bad = np.flatnonzero(M.violation(C, lam1, lam2, [Z1]) > 1.0)
            if len(bad):
                idx = np.concatenate([np.arange(M.starts[b], M.starts[b] + M.sizes[b]) for b in bad])
                sub = np.concatenate([[0], np.cumsum(M.sizes[bad])[:-1]])
                Z1[idx] = _corner_split(C[idx], Z1[idx], corner[idx], sub, M.sizes[bad], lam1, lam2, iters=20)
            return Z1
        return make

    # corner guess: the ADMM's split (else the corners halved between rows and blocks)
    guesses = [Z1_admm] if Z1_admm is not None else [lambda C: 0.5 * C]
    P = M.objective(Af, RR, lam1, lam2)
    dual, theta_f, _, tg = M.certify(theta, B, lam1, lam2, [split(q) for q in guesses])
    return Af, theta_f, P, dual, float(tg.max())
