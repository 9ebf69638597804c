"""A faster exact solver for Eq. 8: safe screening, an active set of groups and a certified gap.

Most template groups are zero at the optimum. :func:`solve_roms_active`

1. screens: at A = 0 the dual point ``θ_i = b_i / ||b_i||`` tells, per group,
   how far it is from optimal-at-zero (:func:`dynlcd.roms.certificate.group_violation`);
   only the groups that violate it most enter the active set;
2. runs Algorithm 1 (IRLS, the same ζ-smoothed reweighting) on the active
   templates only, all s frames in one batched linear solve;
3. every few iterations computes the duality gap of the *full* problem
   (:func:`dynlcd.roms.certificate.duality_gap`); groups outside the active
   set whose dual constraint is violated are added, groups whose weights
   vanished are dropped (they come back if the certificate asks);
4. stops when the certified relative gap is at most ``tol``.

``converged`` therefore means: Eq. 8 at the returned A is within ``tol``
(relative) of the optimum, by a dual certificate. The previous query's
active groups can be passed as a warm start (consecutive queries share
most of the map).
"""

from __future__ import annotations

import logging

import numpy as np

from dynlcd.roms.certificate import duality_gap, group_violation
from dynlcd.roms.core import RomsResult, _as_matrix, _check_problem

__all__ = ["solve_roms_active"]

log = logging.getLogger(__name__)


def _irls_step(G, DtB, DS, B, A, starts_l, sizes_l, lam1, lam2, zeta):
    """One reweighted step on the active templates (all frames batched)."""
    nS, s = A.shape
    R = B - DS @ A
    res2 = np.einsum("ms,ms->s", R, R)
    u = 0.5 / np.sqrt(res2 + zeta)
    c = np.zeros((nS, s))
    if lam1 > 0:
        c += (0.5 * lam1 / np.sqrt(np.einsum("ns,ns->n", A, A) + zeta))[:, None]
    if lam2 > 0:
        grp2 = np.add.reduceat(A * A, starts_l, axis=0)
        c += np.repeat(0.5 * lam2 / np.sqrt(grp2 + zeta), sizes_l, axis=0)
    w = u[None, :] / c  # (nS, s)
    m = DS.shape[0]
    if nS <= m:
        M = np.broadcast_to(G, (s, nS, nS)).copy()
        M[:, np.arange(nS), np.arange(nS)] += (1.0 / w).T
        return np.linalg.solve(M, DtB.T[:, :, None])[:, :, 0].T
    # push-through: a_i = w_i * D^T (I + D W_i D^T)^-1 b_i
    M = np.empty((s, m, m))
    for i in range(s):
        M[i] = (DS * w[:, i]) @ DS.T
    M[:, np.arange(m), np.arange(m)] += 1.0
    Y = np.linalg.solve(M, B.T[:, :, None])[:, :, 0].T
    return w * (DS.T @ Y)


def _restricted_objective(DS, B, A, starts_l, lam1, lam2, zeta):
    R = B - DS @ A
    f = np.sqrt(np.einsum("ms,ms->s", R, R) + zeta).sum()
    if lam1 > 0:
        f += lam1 * np.sqrt(np.einsum("ns,ns->n", A, A) + zeta).sum()
    if lam2 > 0:
        f += lam2 * np.sqrt(np.add.reduceat(A * A, starts_l, axis=0) + zeta).sum()
    return float(f)


def solve_roms_active(D, B, groups, lam1: float, lam2: float, *, tol: float = 1e-5, max_iter: int = 2000,
                      zeta: float | None = None, gram=None, active=None, init_groups: int = 8,
                      check_every: int = 5, drop: float = 1e-9, warn: bool = True) -> RomsResult:
    """Eq. 8 to a certified relative gap ``tol``, by IRLS on an active set of groups.

    Parameters
    ----------
    D : array_like, shape (m, n), float
    B : array_like, shape (m, s), float
    groups : array_like, shape (n,), int
        Contiguous group id of each template.
    lam1, lam2 : float, >= 0, not both 0
    tol : float
        Target relative duality gap; ``converged`` is True iff it was certified.
    max_iter : int
        Budget of reweighting iterations over all active sets.
    zeta : float, optional
        Smoothing constant (default ``1e-14 * mean ||b_i||²``, as :func:`dynlcd.roms.solve_roms`).
    gram : array_like, shape (n, n), optional
        ``D.T @ D`` of a fixed map (only its active block is read).
    active : array_like of int, optional
        Group *indices* (0..k-1, order of appearance) to start from, e.g. the
        previous query's ``result.active``.
    init_groups : int
        Groups taken from the screening when ``active`` is not given.
    check_every : int
        Iterations between two certificates.
    drop : float
        A group whose weights fall below ``drop`` times the largest group
        norm leaves the active set.
    warn : bool
        Log a warning when the gap is not certified.

    Returns
    -------
    RomsResult
        ``A`` full (n, s) with exact zeros outside the active set; ``gap`` the
        certified relative gap; ``active`` the final active group indices;
        ``method = "active-set"``.
    """
    D, B, starts, sizes, lam1, lam2 = _check_problem(D, B, groups, lam1, lam2)
    if lam1 == 0 and lam2 == 0:
        raise ValueError("lam1, lam2: the active-set solver needs a regulariser (use solve_roms for lam = 0)")
    if not (tol > 0):
        raise ValueError(f"tol: expected > 0, got {tol}")
    if max_iter < 1 or check_every < 1:
        raise ValueError(f"max_iter, check_every: expected >= 1, got {max_iter}, {check_every}")
    m, n = D.shape
    s = B.shape[1]
    k = len(starts)
    if gram is not None:
        gram = _as_matrix(gram, "gram", (n, n))
    if zeta is None:
        scale = float(np.mean(np.einsum("ms,ms->s", B, B)))
        zeta = 1e-14 * (scale if scale > 0 else 1.0)
    zeta = float(zeta)
    DtB = D.T @ B

    # screening at A = 0
    nb = np.sqrt(np.einsum("ms,ms->s", B, B))
    t0 = group_violation(DtB / np.maximum(nb, 1e-300), starts, sizes, lam1, lam2)
    f0 = float(nb.sum())
    if t0.max() <= 1.0:  # A = 0 is optimal
        A = np.zeros((n, s))
        return RomsResult(A, np.array([f0]), np.array([f0]), 0, True, zeta, "active-set", 0.0,
                          np.zeros(0, dtype=np.intp))
    if active is None:
        order = np.argsort(-t0)
        act = set(order[: max(1, init_groups)][t0[order[: max(1, init_groups)]] > 1.0].tolist())
    else:
        act = {int(g) for g in np.asarray(active).ravel() if 0 <= int(g) < k}
        if not act:
            act = {int(np.argmax(t0))}
    A = np.zeros((n, s))
    objective = [f0]
    it = 0
    gap = np.inf
    converged = False
    while it < max_iter:
        ag = np.array(sorted(act), dtype=np.intp)
        idx = np.concatenate([np.arange(starts[g], starts[g] + sizes[g]) for g in ag])
        sizes_l = sizes[ag]
        starts_l = np.concatenate([[0], np.cumsum(sizes_l)[:-1]]).astype(np.intp)
        DS = D[:, idx]
        G = gram[np.ix_(idx, idx)] if gram is not None else DS.T @ DS
        AS = A[idx]
        w0 = 1.0 / (lam1 + lam2)
        if not np.any(AS):  # fresh set: first step with unit norms
            if len(idx) <= m:
                AS = np.linalg.solve(G + np.eye(len(idx)) / w0, DtB[idx])
            else:
                AS = w0 * (DS.T @ np.linalg.solve(np.eye(m) + w0 * DS @ DS.T, B))
        else:  # groups just added start from a small step along the residual, not at 0 (IRLS keeps zeros)
            zero = ~np.any(AS, axis=1)
            if zero.any():
                AS[zero] = 0.1 * w0 * (DS[:, zero].T @ (B - DS @ AS))
        changed = False

        beta = 0.5
        while it < max_iter:
            for _ in range(check_every):
                new = _irls_step(G, DtB[idx], DS, B, AS, starts_l, sizes_l, lam1, lam2, zeta)
                it += 1
                f_new = _restricted_objective(DS, B, new, starts_l, lam1, lam2, zeta)
                # safeguarded extrapolation along the last step (kept only if it lowers the objective)
                ext = new + beta * (new - AS)
                f_ext = _restricted_objective(DS, B, ext, starts_l, lam1, lam2, zeta)
                if f_ext < f_new:
                    AS, beta = ext, min(2.0 * beta, 8.0)
                else:
                    AS, beta = new, max(0.5 * beta, 0.25)
            A = np.zeros((n, s))
            A[idx] = AS
            cert = duality_gap(A, D, B, starts, sizes, lam1, lam2, zeta=zeta)
            objective.append(cert.primal)
            gap = cert.rel_gap
            if gap <= tol:
                converged = True
                break
            outside = np.setdiff1d(np.flatnonzero(cert.t > 1.0 + 0.5 * tol), ag)
            if outside.size:  # the certificate names groups the active set lacks
                worst = outside[np.argsort(-cert.t[outside])][: max(2, len(ag) // 4)]
                act |= set(worst.tolist())
                changed = True
            gn = np.sqrt(np.add.reduceat(AS * AS, starts_l, axis=0).sum(axis=1))
            small = ag[gn < drop * gn.max()]
            if small.size and len(ag) - small.size >= 1:
                act -= set(small.tolist())
                changed = True
            if changed:
                break
        if converged:
            break
    if not converged and warn:
        log.warning("solve_roms_active: not converged: certified relative gap %.3g > tol %.3g after %d iterations", gap, tol, it)
    obj = np.asarray(objective)
    return RomsResult(A, obj, obj.copy(), it, converged, zeta, "active-set", float(gap),
                      np.array(sorted(act), dtype=np.intp))
