"""dynlcd.roms.polish: full ROMS's Newton finish on the ADMM support, against cvxpy, by finite differences, wired in."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_roms_fast import TIGHT, _problem, cvxpy_references  # noqa: E402  (tests/ is on sys.path)

from dynlcd import roms
from dynlcd.roms import polish as pl


@pytest.fixture(scope="module")
def reference():
    """cvxpy optima, computed once (m = 24, n = 200, groups of 4, s = 5), as in test_roms_newton."""
    return cvxpy_references(*_problem(24, 200, 4, 5, seed=21))


def _restricted(seed=3):
    rng = np.random.default_rng(seed)
    m, p, s = 10, 12, 3
    D = rng.standard_normal((m, p))
    B = rng.standard_normal((m, s))
    mask = rng.uniform(size=(p, s)) < 0.7
    mask[:, 0] = True
    starts, sizes = np.array([0, 4, 8]), np.array([4, 4, 4])
    prob = pl._Restricted(D, B, 0.3, 0.2, mask, starts, sizes)
    A = np.where(mask, rng.standard_normal((p, s)), 0.0)
    return prob, A, mask


def test_restricted_gradient_and_hessian_product_by_finite_differences():
    prob, A, mask = _restricted()
    f, R, rn = prob.value(A)
    g, h = prob.derivs(A, R, rn)
    eps = 1e-6
    idx = np.argwhere(mask)
    g_fd = np.zeros_like(A)
    for j, i in idx:
        E = np.zeros_like(A)
        E[j, i] = eps
        g_fd[j, i] = (prob.value(A + E)[0] - prob.value(A - E)[0]) / (2 * eps)
    np.testing.assert_allclose(g, g_fd, atol=1e-7 * np.abs(g_fd).max())
    V = np.where(mask, np.random.default_rng(9).standard_normal(A.shape), 0.0)

    def grad(X):
        return prob.derivs(X, *prob.value(X)[1:])[0]

    Hv_fd = (grad(A + eps * V) - grad(A - eps * V)) / (2 * eps)
    np.testing.assert_allclose(prob.hv(h, V), Hv_fd, atol=1e-6 * np.abs(Hv_fd).max())
    # the Jacobi preconditioner is the Hessian's diagonal
    for j, i in idx[:5]:
        E = np.zeros_like(A)
        E[j, i] = 1.0
        assert h["diag"][j, i] == pytest.approx(prob.hv(h, E)[j, i], rel=1e-10)


def test_polish_on_the_optimal_support_is_the_optimum_certified():
    """From a polished solve's support (exact zeros): polished again it matches cvxpy, certified at ≤ 1e-9."""
    D, B, g = _problem(24, 200, 4, 5, seed=21)
    l1m, l2m = roms.lambda_max(D, B, g)
    lam1, lam2 = 0.3 * l1m, 0.3 * l2m
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        _, f_star = roms.solve_roms_cvxpy(D, B, g, lam1, lam2, **TIGHT)
    M = roms.RomsMap(D, g)
    res = M.solve(B, lam1, lam2, gap_tol=1e-6)
    assert res.converged and res.method == "admm+newton"
    A0 = res.A
    pr = pl.polish_support(M, B, lam1, lam2, A0, A0, gap_tol=1e-9)
    assert pr is not None and pr.converged and pr.gap <= 1e-9
    f = roms.roms_objective(pr.A, D, B, g, lam1, lam2)
    assert f == pytest.approx(pr.primal, rel=1e-12)
    assert abs(f - f_star) / f_star <= 1e-6
    assert pr.dual <= f_star * (1 + 1e-7)  # a lower bound on the optimum (Clarabel's own accuracy ~1e-8)
    assert np.linalg.norm(pr.theta, axis=0).max() <= 1 + 1e-12
    assert float(np.sum(pr.theta * B)) == pytest.approx(pr.dual, rel=1e-12)
    assert np.all(pr.A[A0 == 0] == 0)  # exact zeros off the support


def test_polish_on_a_wrong_support_never_certifies_falsely(reference):
    """Entries of the optimal support removed: the result is still a valid bound pair, and no false certificate."""
    D, B, g, lam1, lam2, f_star = reference["full", 0.05]
    M = roms.RomsMap(D, g)
    res = M.solve(B, lam1, lam2, gap_tol=1e-6)
    A = res.A.copy()
    rows = np.flatnonzero(np.any(A != 0, axis=1))
    A[rows[: max(1, len(rows) // 3)]] = 0.0  # a third of the support's rows dropped
    pr = pl.polish_support(M, B, lam1, lam2, A, A, gap_tol=1e-6)
    if pr is not None:
        assert pr.dual <= f_star * (1 + 1e-7) and pr.primal >= f_star * (1 - 1e-7)
        assert not pr.converged or (pr.primal - f_star) / pr.primal <= 1e-6
    assert pl.polish_support(M, B, lam1, lam2, np.zeros_like(A), np.zeros_like(A)) is None  # empty support


def test_full_solves_end_with_the_polish_and_match_cvxpy(reference):
    """Full ROMS as the experiments call it (finish on): certified at 1e-6, within 1e-6 of Clarabel; the polish
    certifies some of them, in fewer ADMM iterations than the ADMM alone."""
    finished = 0
    for frac in (0.01, 0.05, 0.2, 0.5):
        D, B, g, lam1, lam2, f_star = reference["full", frac]
        M = roms.RomsMap(D, g)
        res = M.solve(B, lam1, lam2, gap_tol=1e-6)
        off = M.solve(B, lam1, lam2, gap_tol=1e-6, newton=False)
        assert res.converged and off.converged
        f = roms.roms_objective(res.A, D, B, g, lam1, lam2)
        assert abs(f - f_star) / f_star <= 1e-6
        if res.method == "admm+newton":
            finished += 1
            assert res.iterations < off.iterations
    assert finished >= 1


def test_full_solves_are_deterministic_with_the_polish(reference):
    from threadpoolctl import threadpool_limits

    D, B, g, lam1, lam2, _ = reference["full", 0.2]
    out = []
    for threads in (1, 2):
        with threadpool_limits(threads):
            r = roms.RomsMap(D, g).solve(B, lam1, lam2, gap_tol=1e-6)
        out.append((r.A.tobytes(), r.theta.tobytes(), r.iterations, r.method))
    assert out[0] == out[1]
