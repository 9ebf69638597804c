"""The second-order finish of the fast solver: projected Newton on the variational form of Eq. 8.

Every norm in Eq. 8 is a minimum of quadratics,
``λ ||x|| = min_{w > 0} ||x||² / (2 w) + λ² w / 2`` (at ``w = ||x|| / λ``),
so with one weight per residual column (ν_i), per row (μ_j) and per group
block (κ_gi) Eq. 8 is a weighted ridge problem in A, which is solved in
closed form. What is left is a smooth convex function of the weights alone,

.. math::

    f(\\mu, \\kappa, \\nu) = \\tfrac12 \\sum_i \\hat b_i^\\top (K_i + \\nu_i I)^{-1} \\hat b_i
    + \\tfrac12 \\sum_i (\\nu_i + \\beta_i / \\nu_i)
    + \\tfrac12 \\lambda_1^2 \\sum_j \\mu_j + \\tfrac12 \\lambda_2^2 \\sum_{g,i} \\kappa_{gi},
    \\qquad K_i = \\hat D \\operatorname{diag}(h_{\\cdot i}) \\hat D^\\top,

minimised over weights ≥ 0, whose minimum is the optimum of Eq. 8. Here
``h_ji = μ_j`` (ℓ2,1 only), ``κ_{g(j) i}`` (G1 only) or
``μ_j κ / (μ_j + κ)`` (both); ``D̂ = Q^T D`` and ``b̂_i = Q^T b_i`` live in
the range of D (``Q``, r ≤ m columns, from the map's m×m factor) and
``β_i`` is the squared part of ``b_i`` outside it, which no A can fit. At
any weights, ``θ_i = (K_i + ν_i I)^{-1} b̂_i`` gives a dual point and
``a_ji = h_ji d̂_j^T θ_i`` a primal point, so every iterate is certified by
the same duality gap as the ADMM iterates (:mod:`dynlcd.roms.fast`).

The bound-constrained minimisation is a projected Newton method: the
weights at 0 whose gradient is positive stay out, the others form the free
set, the Newton model ``min g·d + d·H d / 2`` subject to ``w + d ≥ 0`` is
solved by a few primal–dual active-set passes, and an Armijo search along
``w + α d`` (feasible for every α ≤ 1) globalises it. The linear algebra is
r×r (K_i, its eigendecomposition or Cholesky factor) and, on the free set
only, the Hessian (free × free, rank ≤ r s) — never n×n. Started from an
ADMM iterate whose support is nearly right, it needs a handful of steps
where ADMM's slow linear tail needs hundreds of iterations.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import linalg

__all__ = ["NewtonResult", "newton_finish"]

log = logging.getLogger(__name__)

#: relative size under which an eigenvalue of D D^T counts as zero (the features' null space)
RANGE_TOL = 1e-9


@dataclass(frozen=True)
class NewtonResult:
    """What :func:`newton_finish` returns.

    Attributes
    ----------
    A : ndarray, shape (n, s), float64
        The best primal point found (exact zeros off the support).
    theta : ndarray, shape (m, s), float64
        Its feasible dual point (scaled).
    primal, dual : float
        Eq. 8 at ``A`` and ``<theta, B>``, so ``dual <= P* <= primal``.
    steps : int
        Newton steps taken.
    converged : bool
        ``(primal - dual) / primal <= gap_tol``.
    """

    A: np.ndarray
    theta: np.ndarray
    primal: float
    dual: float
    steps: int
    converged: bool

    @property
    def gap(self) -> float:
        return float((self.primal - self.dual) / self.primal) if self.primal > 0 else 0.0


# ------------------------------------------------------------------ the map's range


def map_range(M):
    """``(Q, D̂, D̂^T)`` of a :class:`~dynlcd.roms.RomsMap`: an orthonormal basis of range(D) and D in it (cached)."""
    if getattr(M, "_range", None) is None:
        ev = M.eigvals
        keep = ev > RANGE_TOL * max(float(ev.max()), 1e-300)
        Q = np.ascontiguousarray(M.eigvecs[:, keep])
        Dh = np.ascontiguousarray(Q.T @ M.D)
        M._range = (Q, Dh, np.ascontiguousarray(Dh.T))
    return M._range


class _Query:
    """One query in the range of D: ``b̂ = Q^T b`` and the unreachable part ``β_i = ||b_i - Q b̂_i||²``."""

    def __init__(self, M, B):
        Q, self.Dh, self.DhT = map_range(M)
        self.Q = Q
        self.B = B
        self.Bh = Q.T @ B
        self.Bnull = B - Q @ self.Bh
        beta = np.einsum("ms,ms->s", self.Bnull, self.Bnull)
        beta[beta <= 1e-24 * np.einsum("ms,ms->s", B, B)] = 0.0  # rounding of an exact fit
        self.beta = beta
        self.r, self.s = self.Bh.shape

    def nu_terms(self, nu):
        """``β/ν``, ``β/ν²`` and ``β/ν³`` (0 where β = 0)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            pos = self.beta > 0
            return tuple(np.where(pos, self.beta / nu ** p, 0.0) for p in (1, 2, 3))

    def theta(self, Th, nu):
        """Θ in the original space: ``Q θ̂_i + (b_i - Q b̂_i) / ν_i``."""
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(self.beta > 0, 1.0 / nu, 0.0)
        return self.Q @ Th + self.Bnull * w


def _frame_factors(q: _Query, h, nu):
    """Per frame, the Cholesky factor of ``K_i + ν_i I`` (``K_i = D̂ diag(h_·i) D̂^T``) and ``θ̂_i``; None if singular."""
    Ls, Th = [], np.empty_like(q.Bh)
    for i in range(q.s):
        J = np.flatnonzero(h[:, i] > 0)
        W = q.Dh[:, J] * np.sqrt(h[J, i])
        K = W @ W.T  # one symmetric rank-|J| product (numpy calls syrk for W @ W.T)
        K[np.diag_indices_from(K)] += nu[i]
        try:
            L = linalg.cholesky(K, lower=True, check_finite=False)
        except linalg.LinAlgError:
            return None
        if np.min(np.abs(np.diag(L))) <= 1e-7 * np.max(np.abs(np.diag(L))):
            return None
        Ls.append(L)
        Th[:, i] = linalg.cho_solve((L, True), q.Bh[:, i], check_finite=False)
    return Ls, Th


# ----------------------------------------------------------- the three variational forms


class _Rows:
    """ℓ2,1 only: weights μ (n rows) and ν (s); one K for every frame, through its eigendecomposition."""

    def __init__(self, M, q: _Query, lam1: float, lam2: float):
        self.M, self.q, self.lam = M, q, lam1
        self.n, self.s = M.n, q.s
        self.size = self.n + self.s

    def init(self, A, nu):
        return np.concatenate([np.sqrt(np.einsum("ns,ns->n", A, A)) / self.lam, nu])

    def value(self, x):
        q, mu, nu = self.q, x[:self.n], x[self.n:]
        J = np.flatnonzero(mu > 0)
        if np.any((nu <= 0) & (q.beta > 0)):
            return np.inf, None
        DJ = q.Dh[:, J]
        W = DJ * np.sqrt(mu[J])
        K = W @ W.T  # one symmetric rank-|J| product (numpy calls syrk for W @ W.T)
        ev, P = linalg.eigh(K, check_finite=False)
        ev = np.maximum(ev, 0.0)
        den = ev[:, None] + nu[None, :]
        if np.any(den <= 1e-13 * max(float(ev.max(initial=0.0)), 1e-300)):
            return np.inf, None
        Bt = P.T @ q.Bh
        Tt = Bt / den
        Th = P @ Tt
        f = 0.5 * (np.sum(Bt * Tt) + q.nu_terms(nu)[0].sum() + nu.sum() + self.lam ** 2 * mu.sum())
        return float(f), dict(P=P, den=den, Tt=Tt, Th=Th)

    def grad(self, x, st, C):
        nu = x[self.n:]
        g_mu = 0.5 * (self.lam ** 2 - np.einsum("ns,ns->n", C, C))
        g_nu = 0.5 * (1.0 - np.einsum("rs,rs->s", st["Th"], st["Th"]) - self.q.nu_terms(nu)[1])
        return np.concatenate([g_mu, g_nu])

    def hess(self, x, st, C, free):
        """Dense Hessian on ``free`` (sorted indices): rows couple through frames sharing ν (Hadamard form)."""
        n, nu = self.n, x[self.n:]
        F = free[free < n]
        Fn = free[free >= n] - n
        P, den, Tt = st["P"], st["den"], st["Tt"]
        Dt = P.T @ self.q.Dh[:, F]  # (r, |F|)
        CF = C[F]
        H = np.zeros((len(F) + len(Fn), len(F) + len(Fn)))
        # frames with equal ν share (K + ν I)^{-1}: H_μμ = Σ_groups (Dt^T W Dt) ∘ (C_g C_g^T)
        vals, inv = np.unique(nu, return_inverse=True)
        for k in range(len(vals)):
            cols = np.flatnonzero(inv == k)
            Dw = Dt / np.sqrt(den[:, cols[0]])[:, None]
            Cg = CF[:, cols]
            H[:len(F), :len(F)] += (Dw.T @ Dw) * (Cg @ Cg.T)
        b3 = self.q.nu_terms(nu)[2]
        for a, i in enumerate(Fn):
            u = Tt[:, i] / den[:, i]
            H[:len(F), len(F) + a] = H[len(F) + a, :len(F)] = CF[:, i] * (Dt.T @ u)
            H[len(F) + a, len(F) + a] = float(Tt[:, i] @ u) + b3[i]
        return [(np.arange(len(free)), H)]

    def primal(self, x, C):
        return x[:self.n, None] * C

    def split(self, x, C):
        return None


class _Blocks:
    """G1 only: weights κ (one per group and frame, frame-major) and ν; the frames decouple (one Cholesky each)."""

    def __init__(self, M, q: _Query, lam1: float, lam2: float):
        self.M, self.q, self.lam = M, q, lam2
        self.k, self.s = len(M.starts), q.s
        self.size = self.k * self.s + self.s
        self.tmpl_group = np.repeat(np.arange(self.k), M.sizes)

    def init(self, A, nu):
        kap = np.sqrt(np.add.reduceat(A * A, self.M.starts, axis=0)) / self.lam  # (k, s)
        return np.concatenate([kap.T.ravel(), nu])

    def _weights(self, x):
        """(n, s) template weights κ_{g(j) i}."""
        return x[:self.k * self.s].reshape(self.s, self.k).T[self.tmpl_group]

    def value(self, x):
        q, nu = self.q, x[self.k * self.s:]
        if np.any((nu <= 0) & (q.beta > 0)):
            return np.inf, None
        h = self._weights(x)
        fac = _frame_factors(q, h, nu)
        if fac is None:
            return np.inf, None
        Ls, Th = fac
        kap = x[:self.k * self.s]
        f = 0.5 * (np.sum(q.Bh * Th) + q.nu_terms(nu)[0].sum() + nu.sum() + self.lam ** 2 * kap.sum())
        return float(f), dict(L=Ls, Th=Th)

    def grad(self, x, st, C):
        nu = x[self.k * self.s:]
        blk = np.add.reduceat(C * C, self.M.starts, axis=0)  # (k, s)
        g_k = 0.5 * (self.lam ** 2 - blk.T.ravel())
        g_nu = 0.5 * (1.0 - np.einsum("rs,rs->s", st["Th"], st["Th"]) - self.q.nu_terms(nu)[1])
        return np.concatenate([g_k, g_nu])

    def hess(self, x, st, C, free):
        """One block per frame: its free κ and its ν."""
        k, s, nu = self.k, self.s, x[self.k * self.s:]
        starts, sizes = self.M.starts, self.M.sizes
        b3 = self.q.nu_terms(nu)[2]
        frame = np.where(free < k * s, free // k, free - k * s)
        blocks = []
        for i in range(s):
            pos = np.flatnonzero(frame == i)
            idx = free[pos]
            gk = idx[idx < k * s] - i * k
            L = st["L"][i]
            cols = np.concatenate([np.arange(starts[g], starts[g] + sizes[g]) for g in gk]) if len(gk) else \
                np.zeros(0, dtype=np.intp)
            W = self.q.Dh[:, cols] * C[cols, i]
            if len(gk):
                W = np.add.reduceat(W, np.concatenate([[0], np.cumsum(sizes[gk])[:-1]]), axis=1)
            V = linalg.solve_triangular(L, W, lower=True, check_finite=False)
            nb = len(gk) + (len(idx) > len(gk))
            H = np.zeros((nb, nb))
            H[:len(gk), :len(gk)] = V.T @ V
            if len(idx) > len(gk):
                u = linalg.solve_triangular(L, st["Th"][:, i], lower=True, check_finite=False)
                H[:len(gk), -1] = H[-1, :len(gk)] = V.T @ u
                H[-1, -1] = float(u @ u) + b3[i]
            blocks.append((pos, H))
        return blocks

    def primal(self, x, C):
        return self._weights(x) * C

    def split(self, x, C):
        return None


class _Full:
    """Both regularisers: μ (rows), κ (blocks, frame-major) and ν; entry weights ``h = μ κ / (μ + κ)``."""

    def __init__(self, M, q: _Query, lam1: float, lam2: float):
        self.M, self.q, self.lam1, self.lam2 = M, q, lam1, lam2
        self.n, self.k, self.s = M.n, len(M.starts), q.s
        self.size = self.n + self.k * self.s + self.s
        self.tmpl_group = np.repeat(np.arange(self.k), M.sizes)
        self.split0: np.ndarray | None = None  # a split to start the corners from (the ADMM's)

    def init(self, A, nu, A2=None):
        A2 = A if A2 is None else A2
        mu = np.sqrt(np.einsum("ns,ns->n", A, A)) / self.lam1
        kap = np.sqrt(np.add.reduceat(A2 * A2, self.M.starts, axis=0)) / self.lam2
        return np.concatenate([mu, kap.T.ravel(), nu])

    def _parts(self, x):
        n, k, s = self.n, self.k, self.s
        mu = x[:n]
        kap = x[n:n + k * s].reshape(s, k).T[self.tmpl_group]  # (n, s)
        return mu, kap, x[n + k * s:]

    def _h(self, mu, kap):
        tot = mu[:, None] + kap
        with np.errstate(divide="ignore", invalid="ignore"):
            h = np.where((mu[:, None] > 0) & (kap > 0), mu[:, None] * kap / tot, 0.0)
            p = np.where(tot > 0, (kap / tot) ** 2, 0.0)  # ∂h/∂μ
            qd = np.where(tot > 0, (mu[:, None] / tot) ** 2, 0.0)  # ∂h/∂κ
        return h, p, qd, tot

    def value(self, x):
        q = self.q
        mu, kap, nu = self._parts(x)
        if np.any((nu <= 0) & (q.beta > 0)):
            return np.inf, None
        h = self._h(mu, kap)[0]
        fac = _frame_factors(q, h, nu)
        if fac is None:
            return np.inf, None
        Ls, Th = fac
        f = 0.5 * (np.sum(q.Bh * Th) + q.nu_terms(nu)[0].sum() + nu.sum()
                   + self.lam1 ** 2 * mu.sum() + self.lam2 ** 2 * x[self.n:self.n + self.k * self.s].sum())
        return float(f), dict(L=Ls, Th=Th)

    def grad(self, x, st, C):
        mu, kap, nu = self._parts(x)
        _, p, qd, _ = self._h(mu, kap)
        C2 = C * C
        g_mu = 0.5 * (self.lam1 ** 2 - np.einsum("ns,ns->n", C2, p))
        g_k = 0.5 * (self.lam2 ** 2 - np.add.reduceat(C2 * qd, self.M.starts, axis=0).T.ravel())
        g_nu = 0.5 * (1.0 - np.einsum("rs,rs->s", st["Th"], st["Th"]) - self.q.nu_terms(nu)[1])
        return np.concatenate([g_mu, g_k, g_nu])

    def hess(self, x, st, C, free):
        """Dense Hessian on ``free``: per frame, the entries touched by a free μ or κ (rank ≤ r each)."""
        n, k, s = self.n, self.k, self.s
        mu, kap, nu = self._parts(x)
        _, p, qd, tot = self._h(mu, kap)
        b3 = self.q.nu_terms(nu)[2]
        pos = np.full(self.size, -1)
        pos[free] = np.arange(len(free))
        H = np.zeros((len(free), len(free)))
        fmu = pos[:n] >= 0
        for i in range(s):
            pk = pos[n + i * k:n + (i + 1) * k][self.tmpl_group]  # (n,) position of the entry's block weight
            # entries whose h moves with a free weight: ∂h/∂μ ≠ 0 and μ free, or ∂h/∂κ ≠ 0 and κ free
            t = np.flatnonzero((fmu & (p[:, i] > 0)) | ((pk >= 0) & (qd[:, i] > 0)))
            pn = pos[n + k * s + i]
            L = st["L"][i]
            if len(t):
                V = linalg.solve_triangular(L, self.q.Dh[:, t] * C[t, i], lower=True, check_finite=False)
                # Jacobian of h_t: p_t on μ_j (if free), q_t on κ_{g(j) i} (if free), one column each
                Jrows = np.concatenate([pos[t][fmu[t] & (p[t, i] > 0)], pk[t][(pk[t] >= 0) & (qd[t, i] > 0)]])
                Jt = np.concatenate([np.flatnonzero(fmu[t] & (p[t, i] > 0)), np.flatnonzero((pk[t] >= 0) & (qd[t, i] > 0))])
                Jv = np.concatenate([p[t, i][fmu[t] & (p[t, i] > 0)], qd[t, i][(pk[t] >= 0) & (qd[t, i] > 0)]])
                # VJ = V @ J^T (r × |free|), accumulated by column
                VJ = np.zeros((V.shape[0], len(free)))
                np.add.at(VJ.T, Jrows, (V[:, Jt] * Jv).T)
                used = np.unique(Jrows)
                H[np.ix_(used, used)] += VJ[:, used].T @ VJ[:, used]
                if pn >= 0:
                    u = linalg.solve_triangular(L, st["Th"][:, i], lower=True, check_finite=False)
                    col = VJ[:, used].T @ u
                    H[used, pn] += col
                    H[pn, used] += col
                # curvature of h: (c²/(μ+κ)³) (κ, -μ)(κ, -μ)^T on the entries with μ + κ > 0
                c2 = C[t, i] ** 2 / np.where(tot[t, i] > 0, tot[t, i], np.inf) ** 3
                j_mu, j_k = pos[t], pk[t]
                vm, vk = kap[t, i], -mu[t]
                om, ok = (j_mu >= 0), (j_k >= 0)
                np.add.at(H, (j_mu[om], j_mu[om]), c2[om] * vm[om] ** 2)
                np.add.at(H, (j_k[ok], j_k[ok]), c2[ok] * vk[ok] ** 2)
                both = om & ok
                np.add.at(H, (j_mu[both], j_k[both]), c2[both] * vm[both] * vk[both])
                np.add.at(H, (j_k[both], j_mu[both]), c2[both] * vm[both] * vk[both])
            if pn >= 0:
                u = linalg.solve_triangular(L, st["Th"][:, i], lower=True, check_finite=False)
                H[pn, pn] += float(u @ u) + b3[i]
        return [(np.arange(len(free)), H)]

    def primal(self, x, C):
        mu, kap, _ = self._parts(x)
        return self._h(mu, kap)[0] * C

    def split(self, x, C):
        """The row part Z1 of ``C = Z1 + Z2`` at these weights (exact at the optimum, refined in the corners).

        Where a row weight μ_j > 0 the row of Z1 is ``λ1 a^j / ||a^j|| = C κ / (μ + κ)``;
        where a block weight κ_gi > 0 the block of Z2 is ``C μ / (μ + κ)``. Both
        are exact at the optimum. The corners (μ_j = 0 and κ_gi = 0) are free:
        in the groups this split leaves violated they are chosen by alternating
        projections (:func:`_corner_split`) onto what the fixed entries leave
        of the row budget λ1 and the block budget λ2.
        """
        mu, kap, _ = self._parts(x)
        h = self._h(mu, kap)[0]
        on = h > 0  # the entries of A = h C that are non-zero
        row_on = on.any(axis=1)[:, None]
        blk_on = np.repeat(np.add.reduceat(on, self.M.starts, axis=0) > 0, self.M.sizes, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            Z1 = np.where(on, C * kap / (mu[:, None] + kap), np.where(row_on, 0.0, np.where(blk_on, C, 0.5 * C)))
        M = self.M
        bad = np.flatnonzero(M.violation(C, self.lam1, self.lam2, [Z1]) > 1.0)
        if len(bad):
            rows = np.concatenate([np.arange(M.starts[g], M.starts[g] + M.sizes[g]) for g in bad])
            sub_starts = np.concatenate([[0], np.cumsum(M.sizes[bad])[:-1]])
            corner = ~row_on[rows] & ~blk_on[rows]
            if self.split0 is not None:
                Z1[rows] = np.where(corner, self.split0[rows], Z1[rows])
            Z1[rows] = _corner_split(C[rows], Z1[rows], corner, sub_starts, M.sizes[bad], self.lam1, self.lam2)
        return Z1


def _ball(X, norms, radius):
    """Scale each row (or entry group) of X whose norm exceeds its radius back onto the ball."""
    return X * np.minimum(1.0, radius / np.maximum(norms, 1e-300))


def _corner_split(C, Z1, free, starts, sizes, lam1: float, lam2: float, iters: int = 200):
    """Complete a split ``C = Z1 + Z2`` on the ``free`` entries by alternating projections.

    Parameters
    ----------
    C, Z1 : ndarray, shape (p, s)
        The rows of some whole groups; Z1's entries outside ``free`` are kept.
    free : ndarray, shape (p, s), bool
    starts, sizes : ndarray, shape (k,)
        The groups' runs of rows.
    lam1, lam2 : float

    Returns
    -------
    ndarray, shape (p, s)
        Z1 with its free entries chosen so that the rows of Z1 are within λ1
        (exactly) and the blocks of ``C - Z1`` within λ2 (approximately, when
        the two sets meet); its violation is measured by
        :meth:`~dynlcd.roms.RomsMap.violation` like any candidate.
    """
    fixed = ~free
    Zd = np.where(fixed, Z1, 0.0)
    r_row = np.sqrt(np.maximum(lam1 ** 2 - np.einsum("ps,ps->p", Zd, Zd), 0.0))[:, None]
    Z2d = np.where(fixed, C - Z1, 0.0)
    r_blk = np.sqrt(np.maximum(lam2 ** 2 - np.add.reduceat(Z2d * Z2d, starts, axis=0), 0.0))
    r_blk = np.repeat(r_blk, sizes, axis=0)
    Cf = np.where(free, C, 0.0)
    F = np.where(free, Z1, 0.0)
    for _ in range(iters):
        T = Cf - F  # the free part of Z2, projected onto its blocks' budget
        T = _ball(T, np.repeat(np.sqrt(np.add.reduceat(T * T, starts, axis=0)), sizes, axis=0), r_blk)
        F = Cf - T  # then the free part of Z1 onto its rows' budget
        F = _ball(F, np.sqrt(np.einsum("ps,ps->p", F, F))[:, None], r_row)
    return Zd + F


_FORMS: dict[str, Any] = {"l21": _Rows, "g1": _Blocks, "full": _Full}


def _variant(lam1, lam2):
    return "full" if lam1 > 0 and lam2 > 0 else ("l21" if lam1 > 0 else "g1")


def _box_newton(H, g, x, passes: int = 10):
    """``min g·d + d·H d / 2`` subject to ``x + d >= 0`` by primal–dual active-set passes (then clipped feasible)."""
    p = len(g)
    scale = max(float(np.trace(H)) / max(p, 1), 1e-300)
    Hd = H + (1e-12 * scale) * np.eye(p)
    bound: np.ndarray = np.zeros(p, dtype=bool)
    d: np.ndarray = np.zeros(p)
    for _ in range(passes):
        fr = ~bound
        d = np.where(bound, -x, 0.0)
        rhs = -(g[fr] + Hd[np.ix_(fr, bound)] @ d[bound])
        Hff = Hd[np.ix_(fr, fr)]
        try:
            d[fr] = linalg.solve(Hff, rhs, assume_a="pos", check_finite=False)
        except (linalg.LinAlgError, ValueError):
            d[fr] = linalg.lstsq(Hff, rhs, check_finite=False)[0]
        mult = g + Hd @ d
        new = np.where(bound, mult >= 0, x + d < 0)
        if np.array_equal(new, bound):
            break
        bound = new
    return np.maximum(d, -x)


def newton_finish(M, B, lam1: float, lam2: float, A0, nu0, *, A0_blocks=None, gap_tol: float = 1e-4,
                  max_steps: int = 20, enter_min: int = 10, certify=None, split0=None) -> NewtonResult:
    """Projected Newton on the variational form of Eq. 8 from an iterate, stopped by the certified gap.

    Parameters
    ----------
    M : RomsMap
        The prepared map.
    B : ndarray, shape (m, s), float64
        The query.
    lam1, lam2 : float
        Not both 0.
    A0 : ndarray, shape (n, s)
        Starting iterate: its row norms (ℓ2,1) or block norms (G1) set the
        weights μ = ||a^j|| / λ1, κ = ||a_i^g|| / λ2 (exact zeros stay out).
    nu0 : ndarray, shape (s,)
        Starting residual norms ν.
    A0_blocks : ndarray, shape (n, s), optional
        For both regularisers, the iterate the block weights come from (the
        ADMM's block-sparse copy); ``A0`` then gives the row weights.
    gap_tol : float
        Stop at the first certified relative gap ``<= gap_tol``.
    max_steps : int
        Newton steps at most.
    enter_min : int
        Weights at 0 with a negative gradient enter the free set most
        violated first, at most ``max(enter_min, #weights > 0)`` per step.
    certify : callable
        ``certify(theta, make_A, make_split) -> (primal, dual, theta_feasible, C, A)``
        with ``C = D^T theta``, ``A = make_A(C)`` and the candidate row part
        ``make_split(C)`` of ``C = Z1 + Z2`` (or None): the map's
        full-problem certificate (:meth:`RomsMap.certify`).
    split0 : ndarray, shape (n, s), optional
        For both regularisers, a row part of the split to start the free
        corners of the split from (the ADMM's ``σ1 V``).

    Returns
    -------
    NewtonResult
        The best certified pair seen (``converged`` iff its gap ≤ gap_tol).
    """
    variant = _variant(lam1, lam2)
    q = _Query(M, B)
    prob = _FORMS[variant](M, q, lam1, lam2)
    if variant == "full":
        prob.split0 = split0
    nu = np.maximum(np.asarray(nu0, dtype=np.float64), np.sqrt(q.beta))
    x = prob.init(A0, nu, A0_blocks) if variant == "full" else prob.init(A0, nu)
    f, st = prob.value(x)
    if not np.isfinite(f):  # a singular K with ν = 0: start the residual weights off the bound
        x[prob.size - q.s:] = np.maximum(nu, 1e-3 * np.linalg.norm(B, axis=0))
        f, st = prob.value(x)
    best = None
    steps = stale = 0
    while np.isfinite(f):
        Th = q.theta(st["Th"], x[prob.size - q.s:])
        P, dual, theta, C, A = certify(Th, lambda C, x=x: prob.primal(x, C), lambda C, x=x: prob.split(x, C))
        if best is None or P - dual < 0.5 * (best.primal - best.dual):
            stale = 0
        else:
            stale += 1
        if best is None or P - dual < best.primal - best.dual:
            best = NewtonResult(A, theta, P, dual, steps, P - dual <= gap_tol * P)
        if best.converged or steps >= max_steps:
            break
        if stale >= 2:  # the gap stopped halving
            break
        g = prob.grad(x, st, C)
        # free weights: the positive ones and, most violated first, at most as many entering ones
        enter = np.flatnonzero((x == 0) & (g < 0))
        npos = int((x > 0).sum())
        if len(enter) > max(enter_min, npos):
            enter = enter[np.argsort(g[enter], kind="stable")[:max(enter_min, npos)]]
        free = np.union1d(np.flatnonzero(x > 0), enter)
        log.debug("newton step %d: gap %.2e, %d weights > 0, %d entering", steps, (P - dual) / P, npos, len(enter))
        d = np.zeros_like(x)
        for pos, H in prob.hess(x, st, C, free):
            idx = free[pos]
            d[idx] = _box_newton(H, g[idx], x[idx])
        slope = float(g @ d)
        if not slope < 0:
            log.debug("newton: no descent direction at step %d", steps)
            break
        alpha = 1.0
        while alpha > 1e-10:
            xn = np.maximum(x + alpha * d, 0.0)
            fn, stn = prob.value(xn)
            if fn <= f + 1e-4 * alpha * slope:
                break
            alpha *= 0.5
        else:
            log.debug("newton: line search failed at step %d", steps)
            break
        x, f, st = xn, fn, stn
        steps += 1
    if best is None:
        return NewtonResult(np.zeros((M.n, q.s)), np.zeros_like(B), np.inf, 0.0, steps, False)
    return NewtonResult(best.A, best.theta, best.primal, best.dual, steps, best.converged)
