"""The fast certified solver of Eq. 8: ADMM on the problem's shape, stopped by the duality gap.

Eq. 8 is split into four blocks that each have a closed-form step,

.. math::

    \\min_{A, r, X, Y}\\; \\sum_i \\lVert r_i\\rVert_2 + \\lambda_1 \\lVert X\\rVert_{2,1}
    + \\lambda_2 \\lVert Y\\rVert_{G_1}
    \\quad\\text{s.t.}\\quad DA - B = r,\\; A = X,\\; A = Y,

and solved by ADMM (scaled duals U, V, W; penalties ρ for the residual and
σ1, σ2 for the two copies):

1. the A-step is the ridge system ``(D^T D + c I) A = D^T w + q`` with
   ``c = (σ1 + σ2) / ρ``; by the push-through identity it needs only the
   m×m matrix ``D D^T``, whose eigendecomposition is computed once per map
   (:class:`RomsMap`), so any ``c`` costs two products with D (O(m n s))
   and no n×n system is ever formed;
2. the r-, X- and Y-steps are group shrinkages of residual columns, rows of
   A and per-frame group blocks (over-relaxed, factor ``relax``);
3. σ1, σ2 follow residual balancing (each copy's relative primal and dual
   residuals kept within a factor ``balance`` of each other);
4. once the groups that are non-zero or dual-violated are at most 60 % of
   the map, the iterations continue on their templates only (a working
   set with its own m×m factor); groups the full certificate finds violated
   are added back;
5. for one regulariser (ℓ2,1 or G1), once the gap is below ``newton_from``
   (1e-2) or the support has not changed for 3 certificates, a
   second-order finish (:func:`dynlcd.roms.newton.newton_finish`: projected
   Newton on the variational form of Eq. 8, r×r and free×free linear algebra)
   starts from the ADMM copies; for both regularisers, once the gap is below
   ``newton_from`` and the support on which the two copies agree has held
   for two certificates, Newton on Eq. 8 restricted to that support
   (:func:`dynlcd.roms.polish.polish_support`, conjugate gradients, products
   with the support's templates only). Either finish is certified by the
   same whole-map gap, and the ADMM goes on unchanged when a try does not
   reach ``gap_tol``.

**Certificate and stopping rule.** Every ``check_every`` iterations the
dual point of the splitting is made feasible and compared with the primal
value. ``Θ = -ρ U`` has columns of norm at most 1 by construction; over the
*whole* map ``C = D^T Θ`` is split group by group into ``Z1 + Z2`` (rows of
Z1 within λ1, group blocks of Z2 within λ2), taking per group the best of
the ADMM split ``Z1 = σ1 V`` (or ``Z2 = σ2 W``), the scalar split
``Z1 = α C`` and a rows-first projection; Θ is scaled by ``1 / max(1, t)``
with ``t`` the largest violation. Then ``<Θ, B> / max(1, t) <= P* <= P(A)``
(:mod:`dynlcd.roms.certificate`), and the solver stops at the first check
whose relative gap ``(P(A) - dual) / P(A)`` is at most ``gap_tol``, or after
``max_iter`` iterations. ``converged`` means exactly that the gap was
certified; the returned A is the best of the row-sparse X and block-sparse
Y (exact zeros) or of the finish's iterates (exact zeros off the support),
the one the certificate was computed for.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from dynlcd._checks import check_positive
from dynlcd.roms.core import RomsResult, _as_matrix, _check_lambda, check_groups

__all__ = ["RomsMap", "solve_roms_fast"]

log = logging.getLogger(__name__)

#: for both regularisers the support finish is tried from a gap of ``POLISH_FROM * newton_from`` (2.5e-3 by
#: default): on the benchmark's whole-map queries every try above it was on a support that was still wrong
POLISH_FROM = 0.25


def _col_norms(X: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ms,ms->s", X, X))


def _row_norms(X: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ns,ns->n", X, X))


def _balance(A, X, X_prev, V, sigma, nA, balance):
    """Residual balancing of one copy ``A = X``: double σ (halve the scaled dual V) or the reverse.

    The relative primal residual ``||A - X|| / max(||A||, ||X||)`` and the
    relative dual residual ``||X - X_prev|| / ||V||`` are kept within a
    factor ``balance`` of each other.
    """
    pres = np.linalg.norm(A - X) / max(nA, float(np.linalg.norm(X)))
    dres = np.linalg.norm(X - X_prev) / max(float(np.linalg.norm(V)), 1e-30)
    if pres > balance * dres:
        return sigma * 2.0, V / 2.0
    if dres > balance * pres:
        return sigma / 2.0, V * 2.0
    return sigma, V


class RomsMap:
    """A map prepared for many Eq. 8 solves: templates, groups and the m×m factor.

    Building it costs one ``D D^T`` (O(m² n)) and one m×m eigendecomposition
    (O(m³)), paid once per map, like a KD-tree build; every query solve then
    costs O(m n s) per iteration.

    Parameters
    ----------
    D : array_like, shape (m, n), float
        Templates as columns.
    groups : array_like, shape (n,), int
        Contiguous group id of each template.

    Attributes
    ----------
    D : ndarray, shape (m, n), float64
    starts, sizes : ndarray, shape (k,), int
        Group runs (see :func:`dynlcd.roms.check_groups`).
    gram : ndarray, shape (m, m), float64
        ``D D^T``.
    eigvals : ndarray, shape (m,), float64
    eigvecs : ndarray, shape (m, m), float64
        ``D D^T = Q diag(eigvals) Q^T``.
    """

    def __init__(self, D, groups):
        D = _as_matrix(D, "D")
        self.D = np.ascontiguousarray(D)
        self.DT = np.ascontiguousarray(D.T)
        self.m, self.n = D.shape
        self.starts, self.sizes = check_groups(groups, self.n)
        self.groups = np.asarray(groups)
        self.gram = self.D @ self.DT
        ev, Q = np.linalg.eigh(self.gram)
        self.eigvals = np.maximum(ev, 0.0)
        self.eigvecs = np.ascontiguousarray(Q)
        self.col_scale = float(np.sqrt(np.mean(np.einsum("mn,mn->n", D, D))))
        self._cast: dict = {}
        self._range: tuple | None = None  # range(D) and D in it, for the second-order finish (dynlcd.roms.newton)

    def _factors(self, dtype):
        """D, D^T, D D^T and its eigendecomposition in the iteration's dtype (cast once per map)."""
        key = np.dtype(dtype).str
        if key not in self._cast:
            self._cast[key] = tuple(np.ascontiguousarray(x, dtype=dtype)
                                    for x in (self.D, self.DT, self.gram, self.eigvals, self.eigvecs))
        return self._cast[key]

    # ------------------------------------------------------------- block helpers

    def _block_norms(self, X):
        """(k, s) norms of the per-frame group blocks."""
        return np.sqrt(np.add.reduceat(X * X, self.starts, axis=0))

    def _group_max_rows(self, X):
        """(k,) largest row norm in each group."""
        return np.maximum.reduceat(_row_norms(X), self.starts)

    def shrink_rows(self, X, thr):
        nx = _row_norms(X)
        return X * np.maximum(0.0, 1.0 - thr / np.maximum(nx, 1e-30))[:, None]

    def shrink_blocks(self, X, thr):
        nb = self._block_norms(X)
        return X * np.repeat(np.maximum(0.0, 1.0 - thr / np.maximum(nb, 1e-30)), self.sizes, axis=0)

    def objective(self, A, R, lam1, lam2):
        """Eq. 8 at A with residual ``R = D A - B`` already known."""
        f = float(_col_norms(R).sum())
        if lam1 > 0:
            f += lam1 * float(_row_norms(A).sum())
        if lam2 > 0:
            f += lam2 * float(self._block_norms(A).sum())
        return f

    def violation(self, C, lam1, lam2, splits=()):
        """Per group, the smallest ``t`` found with ``C = Z1 + Z2``, rows of Z1 ≤ tλ1, blocks of Z2 ≤ tλ2.

        Parameters
        ----------
        C : ndarray, shape (n, s)
            ``D^T Θ``.
        lam1, lam2 : float
        splits : sequence of ndarray, shape (n, s)
            Candidate Z1 (the ADMM split); ``C - Z1`` is the matching Z2.

        Returns
        -------
        ndarray, shape (k,)
            An upper bound on each group's dual norm (≤ 1: feasible).
        """
        if lam2 == 0:
            return self._group_max_rows(C) / lam1
        blocks = self._block_norms(C).max(axis=1)
        if lam1 == 0:
            return blocks / lam2
        rows = self._group_max_rows(C)
        with np.errstate(divide="ignore", invalid="ignore"):  # Z1 = alpha C, alpha chosen per group
            best = np.where((rows > 0) & (blocks > 0), rows * blocks / (lam1 * blocks + lam2 * rows), 0.0)
        nr = _row_norms(C)
        rows_first = C * np.minimum(1.0, lam1 / np.maximum(nr, 1e-30))[:, None]
        for Z1 in (rows_first, *splits):
            t = np.maximum(self._group_max_rows(Z1) / lam1, self._block_norms(C - Z1).max(axis=1) / lam2)
            best = np.minimum(best, t)
        return best

    def certify(self, theta, B, lam1, lam2, splits=()):
        """Scale a dual point feasible over the whole map (float64): its value is a lower bound on Eq. 8.

        Parameters
        ----------
        theta : ndarray, shape (m, s), float64
            Any dual point (e.g. ``-ρU`` of the ADMM, or the Newton finish's).
        B : ndarray, shape (m, s), float64
        lam1, lam2 : float
        splits : sequence of ndarray (n, s) or callable
            Candidate row parts Z1 of ``C = D^T theta`` (see :meth:`violation`);
            a callable is called with C (None results are skipped).

        Returns
        -------
        dual : float
            ``<theta, B> / scale`` with ``scale = max(1, t, max_i ||theta_i||)``.
        theta : ndarray, shape (m, s)
            ``theta / scale`` (feasible).
        C : ndarray, shape (n, s)
            ``D^T theta`` (unscaled).
        t : ndarray, shape (k,)
            Per-group violation of the unscaled point.
        """
        C = self.DT @ theta
        cand = [z(C) if callable(z) else z for z in splits]
        tg = self.violation(C, lam1, lam2, [z for z in cand if z is not None])
        scale = max(1.0, float(tg.max()), float(_col_norms(theta).max()))
        return float(np.einsum("ms,ms->", theta, B)) / scale, theta / scale, C, tg

    # --------------------------------------------------------------------- solve

    def solve(self, B, lam1: float, lam2: float, *, gap_tol: float = 1e-4, max_iter: int = 20000,
              check_every: int = 10, A0=None, theta0=None, relax: float = 1.6, balance: float = 5.0,
              dtype: str = "auto", working_set: bool = True, newton: bool | None = None, newton_from: float = 1e-2,
              newton_steps: int = 10, warn: bool = True) -> RomsResult:
        """Eq. 8 for one query sequence, to a certified relative duality gap ``gap_tol``.

        Parameters
        ----------
        B : array_like, shape (m, s), float
            The query sequence, one frame per column.
        lam1, lam2 : float, >= 0
            Weights of ``||A||_{2,1}`` (rows) and ``||A||_{G1}`` (per-frame group blocks).
        gap_tol : float
            Stop at the first certificate with relative gap ``<= gap_tol``
            (``converged`` is True iff that happened).
        max_iter : int
            ADMM iteration budget.
        check_every : int
            Iterations between two certificates (each costs about two iterations).
        A0 : array_like, shape (n, s), optional
            Warm start (e.g. the previous query's A shifted by one frame, or
            the previous λ's solution).
        theta0 : array_like, shape (m, s), optional
            Warm start of the dual (``result.theta`` of a previous solve).
        relax : float in (0, 2)
            Over-relaxation factor.
        balance : float > 1
            Residual-balancing threshold for σ1, σ2.
        dtype : {"auto", "float32", "float64"}
            Precision of the ADMM iterations. ``"auto"``: float32 when
            ``gap_tol >= 1e-5`` (half the memory traffic; its rounding,
            ~1e-7 relative, is far below such a gap), switched to float64 at
            the first certificate that finds a residual column exactly 0 (the
            exact-fit regime of small λ, where float32 rounding of ``D A - B``
            would stall the gap) or a gap above 0.9 times the gap five
            certificates earlier; float64 throughout otherwise. The
            certificate and the returned A are always float64: the primal
            value, ``D^T Θ``, the split and the scaling are computed in double
            precision from the iterate, so the bound holds whatever the
            iteration's precision.
        working_set : bool
            Iterate on a working set of groups once it is small: at a
            certificate, the groups that are non-zero in the iterate or whose
            dual constraint is violated; when they are at most 60 % of the
            map, the ADMM continues on their templates only (their own m×m
            factor), and every later certificate, still over the whole map,
            adds back any group outside whose constraint it finds violated
            (when that makes it more than 60 % of the map, the iterations go
            back to the whole map for good). The stopping rule is unchanged:
            the gap of the full problem.
        newton : bool, optional
            Try the second-order finish (:func:`dynlcd.roms.newton.newton_finish`)
            from the ADMM iterate at the first certificate whose gap is at
            most ``newton_from`` or whose support (the non-zero pattern of
            the copies) has not changed for 3 certificates, and again
            whenever the gap has halved or the support has settled on a new
            pattern since the last try (at most 4 tries), and only while the
            non-zero rows of the iterate are at most ``min(n / 2, 15 √n)``
            (the finish's Newton system is free × free, never n × n; at this
            size a step costs about as much as a few dozen ADMM
            iterations). For both regularisers the finish is instead
            :func:`dynlcd.roms.polish.polish_support` (the variational form is
            degenerate where a zero row meets a zero block): tried once per
            support of the copies that held for two certificates, at a gap
            of at most ``POLISH_FROM * newton_from`` (2.5e-3), at most 6 times. Its iterates are
            certified by the same whole-map duality gap; the solve stops as
            soon as one of them reaches ``gap_tol``, otherwise the ADMM goes
            on from where it was (a failed try changes nothing but the time).
            Default (None): on (measured in ``benchmarks/roms_vs_cvxpy.py``,
            book chapter on seed 002).
        newton_from : float
            The ADMM gap at which the finish is first tried.
        newton_steps : int
            Newton steps per try.
        warn : bool
            Log a warning when the gap was not certified.

        Returns
        -------
        RomsResult
            ``A`` (n, s); ``objective`` Eq. 8 at every certificate; ``gap``
            the certified relative gap; ``iterations``; ``theta`` (m, s) the
            best feasible dual point found; ``active`` the group indices of
            the final working set (all groups when it was never restricted);
            ``method = "admm"``, or ``"admm+newton"`` when the returned A or
            θ is the second-order finish's.
        """
        m, n = self.m, self.n
        B = _as_matrix(B, "B")
        if B.shape[0] != m:
            raise ValueError(f"B: expected {m} rows (feature dimension m of D), got shape {B.shape}")
        s = B.shape[1]
        lam1, lam2 = _check_lambda(lam1, "lam1"), _check_lambda(lam2, "lam2")
        check_positive(gap_tol, "gap_tol")
        if max_iter < 1 or check_every < 1:
            raise ValueError(f"max_iter, check_every: expected >= 1, got {max_iter}, {check_every}")
        if not (0 < relax < 2):
            raise ValueError(f"relax: expected a value in (0, 2), got {relax}")
        if max(newton_steps, 0) != newton_steps:
            raise ValueError(f"newton_steps: expected an int >= 0, got {newton_steps}")
        check_positive(newton_from, "newton_from")
        if newton not in (None, True, False):
            raise ValueError(f"newton: expected None, True or False, got {newton!r}")
        if not (balance > 1):
            raise ValueError(f"balance: expected > 1, got {balance}")
        if A0 is not None:
            A0 = _as_matrix(A0, "A0", (n, s))
        if theta0 is not None:
            theta0 = _as_matrix(theta0, "theta0", (m, s))
        if dtype not in ("auto", "float32", "float64"):
            raise ValueError(f"dtype: expected 'auto', 'float32' or 'float64', got {dtype!r}")
        work = np.float32 if dtype == "float32" or (dtype == "auto" and gap_tol >= 1e-5) else np.float64
        D, DT, G, ev, Q = self._factors(work)
        nb = _col_norms(B)
        f0 = float(nb.sum())

        if lam1 == 0 and lam2 == 0:  # frames decouple into least-squares fits
            A = np.linalg.lstsq(self.D, B, rcond=None)[0]
            f = float(_col_norms(self.D @ A - B).sum())
            return RomsResult(A, np.array([f]), np.array([f]), 0, True, 0.0, "lstsq", 0.0)

        # A = 0 is optimal iff the residual directions at 0 are dual feasible
        theta_at0 = B / np.maximum(nb, 1e-30)
        if f0 == 0 or self.violation(DT @ theta_at0, lam1, lam2).max() <= 1.0:
            return RomsResult(np.zeros((n, s)), np.array([f0]), np.array([f0]), 0, True, 0.0, "admm", 0.0,
                              theta=theta_at0)

        use1, use2 = lam1 > 0, lam2 > 0
        if newton is None:
            newton = True
        bscale = max(float(nb.mean()), 1e-30)
        rho = 1.0 / bscale
        # σ in the units of the curvature λ/||a|| of each regulariser at a typical weight ||a|| ~ ||b|| / ||d||
        s1 = 7.0 * lam1 * self.col_scale / bscale if use1 else 0.0
        s2 = 7.0 * lam2 * self.col_scale / bscale if use2 else 0.0

        # state, in the iteration's precision
        B64, B = B, B.astype(work)
        if A0 is None:
            X = np.zeros((n, s), dtype=work)
            r = -B
        else:
            X = A0.astype(work)
            r = D @ X - B
        Y = X.copy()
        U = np.zeros((m, s), dtype=work) if theta0 is None else (-theta0 / rho).astype(work)
        V = np.zeros((n, s), dtype=work)
        W = np.zeros((n, s), dtype=work)
        if A0 is not None:  # duals of the copies from A0's own optimality conditions
            if use1:
                nr = _row_norms(X)
                V = (lam1 / s1) * X / np.where(nr > 0, nr, np.inf)[:, None]
            if use2:
                nbk = np.repeat(self._block_norms(X), self.sizes, axis=0)
                W = (lam2 / s2) * X / np.where(nbk > 0, nbk, np.inf)
        history: list[float] = []
        gaps: list[float] = []
        best_P, best_A, best_dual, best_theta = np.inf, X.astype(np.float64), 0.0, theta_at0
        gap = np.inf
        it = 0
        a = relax
        cur, sel = self, None  # the map iterated on, and its template indices in this map (None: all)
        kept_V = kept_W = V
        k = len(self.starts)
        tries, last_try = 0, np.inf
        from_newton = [False, False]  # whether best_A, best_theta are the finish's
        sig, last_sig, same = None, None, 0  # the support of the copies, and for how many checks it has not changed

        def full(x):
            if sel is None:
                return x
            out = np.zeros((n, s), dtype=x.dtype)
            out[sel] = x
            return out

        while it < max_iter:
            it += 1
            # A-step: (D^T D + c I) A = D^T w + q, c = (s1 + s2) / rho, through the m×m factor
            c = (s1 + s2) / rho
            w = B + r - U
            if use1 and use2:
                q = (s1 * (X - V) + s2 * (Y - W)) / rho
            elif use1:
                q = (s1 / rho) * (X - V)
            else:
                q = (s2 / rho) * (Y - W)
            Dq = D @ q
            z = Q @ ((Q.T @ (G @ w + Dq)) / (c + ev)[:, None])
            wz = w - z
            A = (q + DT @ wz) / c
            DA = (Dq + G @ wz) / c
            # r-, X-, Y-steps (over-relaxed) and scaled dual updates
            Rh = a * (DA - B) + (1 - a) * r
            T = Rh + U
            ntc = _col_norms(T)
            r = T * np.maximum(0.0, 1.0 - (1.0 / rho) / np.maximum(ntc, 1e-30))
            U = T - r
            if use1:
                X_prev = X
                T = a * A + (1 - a) * X + V
                X = cur.shrink_rows(T, lam1 / s1)
                V = T - X
            if use2:
                Y_prev = Y
                T = a * A + (1 - a) * Y + W
                Y = cur.shrink_blocks(T, lam2 / s2)
                W = T - Y
            if it % check_every and it < max_iter:
                continue
            # ---- certificate on the whole map, in float64 whatever the iteration's precision
            theta = -rho * U.astype(np.float64)
            splits = []
            if use1 and use2:
                Z1, Z2 = s1 * full(V).astype(np.float64), s2 * full(W).astype(np.float64)
                splits = [Z1, lambda C, Z2=Z2: C - Z2, lambda C, Z1=Z1, Z2=Z2: 0.5 * (Z1 + C - Z2)]
            dual, theta_f, C, tg = self.certify(theta, B64, lam1, lam2, splits)
            for cand in ([X] if use1 else []) + ([Y] if use2 else []):
                cand = cand.astype(np.float64)
                P = cur.objective(cand, cur.D @ cand - B64, lam1, lam2)
                if P < best_P:
                    best_P, best_A, from_newton[0] = P, full(cand), False
            if dual > best_dual:
                best_dual, best_theta, from_newton[1] = dual, theta_f, False
            history.append(best_P)
            gap = (best_P - best_dual) / best_P if best_P > 0 else 0.0
            if gap <= gap_tol:
                break
            small = trigger = False
            both = use1 and use2
            if newton and newton_steps and tries < (6 if both else 4):
                if both:  # the support the finish works on: where the two copies agree
                    Emask = (X != 0) & (Y != 0)
                    new_sig = np.packbits(Emask).tobytes()
                else:
                    new_sig = np.packbits((X if use1 else Y) != 0).tobytes()
                same = same + 1 if new_sig == sig else 0
                sig = new_sig
                # the finish's system is (free rows)²: tried only while the rows of X are few (≤ n/2 and 15 √n)
                small = not use1 or both or int(np.count_nonzero(np.any(X != 0, axis=1))) <= min(n // 2, 15 * np.sqrt(n))
            if small and both:  # Newton on the support, once per support that held for two certificates
                trigger = same >= 1 and sig != last_sig and gap <= POLISH_FROM * newton_from
            elif small:
                trigger = (gap <= newton_from and gap <= 0.5 * last_try) or (same >= 3 and sig != last_sig)
            if trigger:
                # ---- second-order finish from this iterate, certified on the whole map
                tries, last_try, last_sig = tries + 1, gap, sig
                t_try = time.process_time()
                fin: Any
                if both:
                    from dynlcd.roms.polish import polish_support

                    fin = polish_support(self, B64, lam1, lam2, full(X).astype(np.float64),
                                        full(Y).astype(np.float64), s1 * full(V).astype(np.float64),
                                        gap_tol=gap_tol, max_steps=newton_steps, abandon=0.5 * gap)
                else:
                    fin = self._newton(B64, lam1, lam2, full(X).astype(np.float64) if use1 else None,
                                      full(Y).astype(np.float64) if use2 else None, None, gap_tol, newton_steps)
                log.debug("newton try %d at ADMM gap %.2e (iteration %d): %s, %.1f ms CPU", tries, gap, it,
                          "no step" if fin is None else f"{fin.steps} steps, gap {fin.gap:.2e}",
                          1e3 * (time.process_time() - t_try))
                if fin is not None and (fin.primal < best_P or fin.dual > best_dual):
                    if fin.primal < best_P:
                        best_P, best_A, from_newton[0] = fin.primal, fin.A, True
                    if fin.dual > best_dual:
                        best_dual, best_theta, from_newton[1] = fin.dual, fin.theta, True
                    history[-1] = best_P
                    gap = (best_P - best_dual) / best_P if best_P > 0 else 0.0
                    if gap <= gap_tol:
                        break
            gaps.append(gap)
            stalled = len(gaps) > 5 and gap > 0.9 * gaps[-6]
            if work == np.float32 and (stalled or not np.all(np.any(r, axis=0))):
                # a residual column exactly 0 (the exact-fit regime of small λ: the gap is relative to a small P
                # and float32 rounding of D A - B stalls it), or no progress in 5 checks: go on in float64
                work = np.float64
                D, DT, G, ev, Q = cur._factors(work)
                B = B64
                r, U, X, V, Y, W, A = (x.astype(work) for x in (r, U, X, V, Y, W, A))
                X_prev, Y_prev = X_prev.astype(work) if use1 else X, Y_prev.astype(work) if use2 else Y
            # ---- residual balancing of the copy penalties
            nA = max(float(np.linalg.norm(A)), 1e-30)
            if use1:
                s1, V = _balance(A, X, X_prev, V, s1, nA, balance)
            if use2:
                s2, W = _balance(A, Y, Y_prev, W, s2, nA, balance)
            # ---- working set: restrict to the support and the violated groups, or add violated groups back
            if working_set:
                support = np.zeros(k, dtype=bool)
                for cand in ([X] if use1 else []) + ([Y] if use2 else []):
                    support |= np.add.reduceat(np.abs(full(cand)).sum(axis=1), self.starts) > 0
                violated = tg > 1.0
                inside: np.ndarray = np.ones(k, dtype=bool)
                if sel is not None:
                    inside = np.add.reduceat(np.isin(np.arange(n), sel).astype(np.intp), self.starts) > 0
                want = None
                if sel is None and len(gaps) >= 2 and 0 < (support | violated).sum() <= 0.6 * k:
                    want = support | violated
                elif sel is not None and np.any(violated & ~inside):
                    want = inside | violated
                if want is not None and sel is not None and want.sum() > 0.6 * k:
                    want, working_set = np.ones(k, dtype=bool), False  # grew back: the whole map from here on
                if want is not None:
                    new = np.flatnonzero(np.repeat(want, self.sizes))
                    # the copies' duals of the groups left out are kept, and restored when they come back
                    Vf, Wf = full(V), full(W)
                    if sel is not None:
                        out_rows = ~np.isin(np.arange(n), sel)
                        Vf[out_rows], Wf[out_rows] = kept_V[out_rows], kept_W[out_rows]
                    kept_V, kept_W = Vf, Wf
                    X, Y, A, X_prev, Y_prev = (full(x)[new] for x in (X, Y, A, X_prev if use1 else X,
                                                                       Y_prev if use2 else Y))
                    V, W = Vf[new], Wf[new]
                    sel = new
                    cur = RomsMap(self.D[:, sel], self.groups[sel]) if len(sel) < n else self
                    if cur is self:
                        sel = None
                    D, DT, G, ev, Q = cur._factors(work)
        converged = bool(gap <= gap_tol)
        if not converged and warn:
            log.warning("solve_roms_fast: not converged: certified relative gap %.3g > gap_tol %.3g after %d iterations",
                        gap, gap_tol, it)
        obj = np.asarray(history)
        ws_groups = np.arange(k) if sel is None else np.flatnonzero(np.add.reduceat(
            np.isin(np.arange(n), sel).astype(np.intp), self.starts) > 0)
        method = "admm+newton" if any(from_newton) else "admm"
        return RomsResult(np.array(best_A), obj, obj.copy(), it, converged, 0.0, method, float(gap), ws_groups,
                          theta=best_theta)

    def _newton(self, B, lam1, lam2, X, Y, Z1, gap_tol, steps):
        """One try of the second-order finish from the ADMM copies X (row-sparse) and Y (block-sparse)."""
        from dynlcd.roms.newton import newton_finish

        def certify(theta, make_A, make_split):
            C = self.DT @ theta
            A = make_A(C)
            P = self.objective(A, self.D @ A - B, lam1, lam2)
            dual, theta_f, _, _ = self.certify(theta, B, lam1, lam2, [make_split] if lam1 > 0 and lam2 > 0 else [])
            return P, dual, theta_f, C, A

        A0 = X if X is not None else Y
        nu0 = _col_norms(self.D @ A0 - B)
        return newton_finish(self, B, lam1, lam2, A0, nu0, A0_blocks=Y, gap_tol=gap_tol, max_steps=steps,
                             certify=certify, split0=Z1)


def solve_roms_fast(D, B, groups, lam1: float, lam2: float, *, prepared: RomsMap | None = None,
                    **kw) -> RomsResult:
    """Eq. 8 by ADMM to a certified relative duality gap (the solver the experiments call).

    Parameters
    ----------
    D : array_like, shape (m, n), float
        Templates as columns.
    B : array_like, shape (m, s), float
        The query sequence.
    groups : array_like, shape (n,), int
        Contiguous group id of each template.
    lam1, lam2 : float, >= 0
    prepared : RomsMap, optional
        The map already prepared (:class:`RomsMap`), to pay its m×m factor
        once for many queries; it must have been built from this D and groups.
    **kw
        Passed to :meth:`RomsMap.solve` (``gap_tol``, ``max_iter``,
        ``check_every``, ``A0``, ``theta0``, ``relax``, ``balance``, ``warn``).

    Returns
    -------
    RomsResult
        See :meth:`RomsMap.solve`.
    """
    if prepared is None:
        prepared = RomsMap(D, groups)
    else:
        shape = np.shape(D)
        if shape != (prepared.m, prepared.n):
            raise ValueError(f"D: expected shape ({prepared.m}, {prepared.n}) (the prepared map), got {shape}")
    return prepared.solve(B, lam1, lam2, **kw)
