"""dynlcd.roms.newton: the second-order finish against cvxpy, its derivatives, its split, and how it is wired in."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from test_roms_fast import TIGHT, _problem, cvxpy_references  # noqa: E402  (tests/ is on sys.path): the same problems, the same reference

from dynlcd import roms
from dynlcd.roms import newton as nw


@pytest.fixture(scope="module")
def reference():
    """cvxpy optima, computed once (m = 24, n = 200: enough rows for the finish's size rule)."""
    return cvxpy_references(*_problem(24, 200, 4, 5, seed=21))


@pytest.mark.parametrize("variant", roms.VARIANTS)
@pytest.mark.parametrize("frac", [0.01, 0.05, 0.2, 0.5])
def test_solve_with_the_finish_matches_cvxpy(reference, variant, frac):
    """Default (finish for one regulariser) and forced finish: certified at 1e-6, within 1e-6 of Clarabel."""
    D, B, g, lam1, lam2, f_star = reference[variant, frac]
    M = roms.RomsMap(D, g)
    for newton in (None, True):
        res = M.solve(B, lam1, lam2, gap_tol=1e-6, newton=newton)
        assert res.converged and res.gap <= 1e-6 and res.method in ("admm", "admm+newton")
        f = roms.roms_objective(res.A, D, B, g, lam1, lam2)
        assert f == pytest.approx(res.final_objective, rel=1e-12)
        assert abs(f - f_star) / f_star <= 1e-6
        assert (f - f_star) / f <= res.gap + 1e-8  # the certificate bounds the true gap
        theta = res.theta
        assert np.linalg.norm(theta, axis=0).max() <= 1 + 1e-12
        assert (f - float(np.sum(theta * B))) / f == pytest.approx(res.gap, abs=1e-12)
    off = M.solve(B, lam1, lam2, gap_tol=1e-6, newton=False)
    assert off.method == "admm" and off.converged


def test_the_finish_is_what_certifies_one_regulariser(reference):
    """ℓ2,1 and G1 below λ_max: the certified answer is the finish's in most settings, in fewer ADMM iterations."""
    finished = 0
    for variant in ("l21", "g1"):
        for frac in (0.01, 0.05, 0.2):
            D, B, g, lam1, lam2, _ = reference[variant, frac]
            M = roms.RomsMap(D, g)
            res = M.solve(B, lam1, lam2, gap_tol=1e-6)
            off = M.solve(B, lam1, lam2, gap_tol=1e-6, newton=False)
            finished += res.method == "admm+newton"
            if res.method == "admm+newton":
                assert res.iterations < off.iterations
    assert finished >= 5


@pytest.mark.parametrize("variant", roms.VARIANTS)
def test_variational_form_gradient_and_hessian_by_finite_differences(variant):
    rng = np.random.default_rng(1)
    m, n, s = 12, 30, 4
    D = rng.standard_normal((m, n))
    D /= np.linalg.norm(D, axis=0)
    B = rng.standard_normal((m, s))
    M = roms.RomsMap(D, roms.contiguous_groups(n, 5))
    q = nw._Query(M, B)
    lam1, lam2 = {"l21": (0.3, 0.0), "g1": (0.0, 0.3), "full": (0.3, 0.2)}[variant]
    prob = nw._FORMS[variant](M, q, lam1, lam2)
    x = rng.uniform(0.1, 1.0, prob.size)

    def grad(xx):
        _, st = prob.value(xx)
        return prob.grad(xx, st, M.DT @ q.theta(st["Th"], xx[prob.size - s:]))

    eps = 1e-6
    E = np.eye(prob.size)
    g_fd = np.array([(prob.value(x + eps * e)[0] - prob.value(x - eps * e)[0]) / (2 * eps) for e in E])
    np.testing.assert_allclose(grad(x), g_fd, atol=1e-6 * np.abs(g_fd).max())
    _, st = prob.value(x)
    free = np.arange(prob.size)
    H = np.zeros((prob.size, prob.size))
    for pos, Hb in prob.hess(x, st, M.DT @ q.theta(st["Th"], x[prob.size - s:]), free):
        H[np.ix_(free[pos], free[pos])] = Hb
    H_fd = np.array([(grad(x + eps * e) - grad(x - eps * e)) / (2 * eps) for e in E])
    np.testing.assert_allclose(H, H_fd, atol=1e-6 * np.abs(H_fd).max())


def test_variational_value_is_eq8_at_its_own_primal_point_at_the_optimum(reference):
    """At the finish's answer the weight form's minimum equals Eq. 8 (and cvxpy's optimum)."""
    D, B, g, lam1, lam2, f_star = reference["l21", 0.05]
    M = roms.RomsMap(D, g)
    res = M.solve(B, lam1, lam2, gap_tol=1e-9, newton=True)
    assert res.converged
    q = nw._Query(M, B)
    prob = nw._Rows(M, q, lam1, lam2)
    x = prob.init(res.A, np.linalg.norm(D @ res.A - B, axis=0))
    f, _ = prob.value(x)
    assert f == pytest.approx(f_star, rel=1e-6)


def test_corner_split_finds_a_feasible_split_when_one_exists():
    rng = np.random.default_rng(4)
    starts, sizes = np.array([0, 5]), np.array([5, 5])
    lam1, lam2 = 0.7, 0.5
    # C = Z1 + Z2 with rows of Z1 at 0.9 λ1 and blocks of Z2 at 0.9 λ2: feasible with slack
    Z1 = rng.standard_normal((10, 3))
    Z1 *= 0.9 * lam1 / np.linalg.norm(Z1, axis=1, keepdims=True)
    Z2 = rng.standard_normal((10, 3))
    for a in starts:
        Z2[a:a + 5] *= 0.9 * lam2 / np.linalg.norm(Z2[a:a + 5], axis=0, keepdims=True)
    C = Z1 + Z2
    free = np.ones((10, 3), dtype=bool)
    Z = nw._corner_split(C, 0.5 * C, free, starts, sizes, lam1, lam2)
    assert np.linalg.norm(Z, axis=1).max() <= lam1 * (1 + 1e-12)
    blocks = np.sqrt(np.add.reduceat((C - Z) ** 2, starts, axis=0))
    assert blocks.max() <= lam2 * (1 + 1e-6)
    # fixed entries are kept
    free[:, 0] = False
    Zf = nw._corner_split(C, Z1, free, starts, sizes, lam1, lam2)
    np.testing.assert_array_equal(Zf[:, 0], Z1[:, 0])


def test_newton_arguments_are_checked():
    D, B, g = _problem(10, 20, 3, 5, seed=1)
    M = roms.RomsMap(D, g)
    with pytest.raises(ValueError, match="newton_steps"):
        M.solve(B, 0.1, 0.0, newton_steps=-1)
    with pytest.raises(ValueError, match="newton_from"):
        M.solve(B, 0.1, 0.0, newton_from=0.0)
    with pytest.raises(ValueError, match="newton: expected"):
        M.solve(B, 0.1, 0.0, newton="yes")


@pytest.mark.parametrize("variant", roms.VARIANTS)
def test_queries_outside_the_range_of_a_short_map(variant):
    """m = 40 > n = 20: part of each b_i no A can fit (β_i > 0 in the finish); still the optimum, certified."""
    D, B, g = _problem(40, 20, 4, 5, seed=5)
    l1m, l2m = roms.lambda_max(D, B, g)
    lam1, lam2 = roms.variant_lambdas(variant, 0.2 * l1m, 0.2 * l2m)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Solution may be inaccurate")
        _, f_star = roms.solve_roms_cvxpy(D, B, g, lam1, lam2, **TIGHT)
    res = roms.RomsMap(D, g).solve(B, lam1, lam2, gap_tol=1e-6, newton=True)
    assert res.converged and res.gap <= 1e-6
    assert abs(res.final_objective - f_star) / f_star <= 1e-6
    if variant == "g1":
        assert res.method == "admm+newton"
