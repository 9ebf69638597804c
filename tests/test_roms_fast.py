"""dynlcd.roms.fast: the ADMM solver against cvxpy, its certificate, warm starts, bad input, determinism."""

from __future__ import annotations

import logging
import warnings

import numpy as np
import pytest

from dynlcd import roms

#: Clarabel to a tight tolerance: the reference optimum f* (relative accuracy ~1e-9).
TIGHT = dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)


def _problem(m, n, s, group, seed, noise=0.3):
    """Unit-norm templates, a query following one group (the templates of neighbouring groups are correlated)."""
    rng = np.random.default_rng(seed)
    base = rng.standard_normal((m, n // 2 + 1))
    D = base[:, np.arange(n) // 2] + 0.5 * rng.standard_normal((m, n))  # neighbours alike, as along a route
    D /= np.linalg.norm(D, axis=0)
    j0 = (n // 3 // group) * group
    B = D[:, j0:j0 + s] + noise * rng.standard_normal((m, s)) / np.sqrt(m)
    return D, B, roms.contiguous_groups(n, group)


def cvxpy_references(D, B, g, fracs=(0.01, 0.05, 0.2, 0.5)):
    """cvxpy optima of one problem for every version and λ fraction: {(variant, frac): (D, B, g, lam1, lam2, f*)}."""
    out = {}
    l1m, l2m = roms.lambda_max(D, B, g)
    for variant in roms.VARIANTS:
        for frac in fracs:
            lam1, lam2 = roms.variant_lambdas(variant, frac * l1m, frac * l2m)
            with warnings.catch_warnings():  # at 1e-10 Clarabel may call one solve "inaccurate" (still ~1e-9)
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                _, f_star = roms.solve_roms_cvxpy(D, B, g, lam1, lam2, **TIGHT)
            out[variant, frac] = (D, B, g, lam1, lam2, f_star)
    return out


@pytest.fixture(scope="module")
def reference():
    """cvxpy optima of the test problem, computed once."""
    return cvxpy_references(*_problem(24, 60, 4, 5, seed=7))


@pytest.mark.parametrize("variant", roms.VARIANTS)
@pytest.mark.parametrize("frac", [0.01, 0.05, 0.2, 0.5])
def test_fast_matches_cvxpy_and_its_certificate_is_a_bound(reference, variant, frac):
    D, B, g, lam1, lam2, f_star = reference[variant, frac]
    res = roms.solve_roms_fast(D, B, g, lam1, lam2, gap_tol=1e-6)
    assert res.converged and res.gap <= 1e-6 and res.method in ("admm", "admm+newton")
    f = roms.roms_objective(res.A, D, B, g, lam1, lam2)
    assert f == pytest.approx(res.final_objective, rel=1e-12)
    # equal optimum: within 1e-6 relative of Clarabel's (explicit tolerance; Clarabel's own error ~1e-9)
    assert abs(f - f_star) / f_star <= 1e-6
    # the certificate bounds the true gap from above, never below it
    assert (f - f_star) / f <= res.gap + 1e-8
    # the returned dual point is feasible and its value is the certified lower bound
    theta = res.theta
    assert np.linalg.norm(theta, axis=0).max() <= 1 + 1e-12
    dual = float(np.sum(theta * B))
    assert dual <= f_star * (1 + 1e-8)
    assert (f - dual) / f == pytest.approx(res.gap, abs=1e-12)


def test_certificate_never_below_the_true_gap_along_the_iterations(reference):
    D, B, g, lam1, lam2, f_star = reference["full", 0.05]
    for budget in (10, 30, 60, 120):
        res = roms.solve_roms_fast(D, B, g, lam1, lam2, gap_tol=1e-12, max_iter=budget, warn=False)
        f = res.final_objective
        assert f >= f_star * (1 - 1e-9)
        assert (f - f_star) / f <= res.gap + 1e-8


def test_zero_is_optimal_above_lambda_max():
    D, B, g = _problem(20, 40, 4, 5, seed=3)
    l1m, l2m = roms.lambda_max(D, B, g)
    for lam1, lam2 in ((1.01 * l1m, 0.0), (0.0, 1.01 * l2m), (0.6 * l1m, 0.6 * l2m)):
        res = roms.solve_roms_fast(D, B, g, lam1, lam2)
        assert res.converged and res.gap == 0.0 and res.iterations == 0 and not np.any(res.A)
    # lam1 = lam2 = 0: the least-squares fit
    res = roms.solve_roms_fast(D, B, g, 0.0, 0.0)
    np.testing.assert_allclose(res.A, np.linalg.lstsq(D, B, rcond=None)[0])


def test_warm_starts_reach_the_same_optimum(reference):
    D, B, g, lam1, lam2, f_star = reference["full", 0.05]
    M = roms.RomsMap(D, g)
    cold = M.solve(B, lam1, lam2, gap_tol=1e-6)
    # along a λ path: start from the solution at 2λ
    other = M.solve(B, 2 * lam1, 2 * lam2, gap_tol=1e-6)
    warm = M.solve(B, lam1, lam2, gap_tol=1e-6, A0=other.A, theta0=other.theta)
    # along a sequence: the previous window shifted by one frame
    shifted = M.solve(B, lam1, lam2, gap_tol=1e-6, A0=np.roll(cold.A, 1, axis=1), theta0=np.roll(cold.theta, 1, axis=1))
    restart = M.solve(B, lam1, lam2, gap_tol=1e-6, A0=cold.A, theta0=cold.theta)
    for r in (warm, shifted, restart):
        assert r.converged
        assert abs(r.final_objective - f_star) / f_star <= 1e-6
    assert restart.iterations <= cold.iterations


def test_working_set_gives_the_same_certified_optimum():
    D, B, g = _problem(60, 300, 4, 5, seed=12)  # 60 groups, few of them non-zero at 0.4 λ_max
    l1m, l2m = roms.lambda_max(D, B, g)
    for variant in roms.VARIANTS:
        lam1, lam2 = roms.variant_lambdas(variant, 0.4 * l1m, 0.4 * l2m)
        # the ADMM alone (the second-order finish, tests/test_roms_newton.py, often certifies before the working set starts)
        ws = roms.solve_roms_fast(D, B, g, lam1, lam2, gap_tol=1e-6, newton=False)
        plain = roms.solve_roms_fast(D, B, g, lam1, lam2, gap_tol=1e-6, working_set=False, newton=False)
        assert ws.converged and plain.converged
        assert len(plain.active) == 60 and len(ws.active) < 30  # the working set was used, and certified on all 60
        assert abs(ws.final_objective - plain.final_objective) <= 2e-6 * plain.final_objective
        outside = np.setdiff1d(np.arange(60), ws.active)
        assert not np.any(ws.A[np.isin(g, outside)])


def test_prepared_map_gives_the_same_bytes_and_solve_is_deterministic(reference):
    D, B, g, lam1, lam2, _ = reference["l21", 0.2]
    a = roms.solve_roms_fast(D, B, g, lam1, lam2)
    b = roms.solve_roms_fast(D, B, g, lam1, lam2, prepared=roms.RomsMap(D, g))
    c = roms.solve_roms_fast(D.copy(), B.copy(), g, lam1, lam2)
    assert a.A.tobytes() == b.A.tobytes() == c.A.tobytes()
    assert a.theta.tobytes() == c.theta.tobytes() and a.iterations == c.iterations and a.gap == c.gap


def test_non_convergence_is_reported(reference, caplog):
    D, B, g, lam1, lam2, _ = reference["l21", 0.05]
    with caplog.at_level(logging.WARNING, logger="dynlcd.roms"):
        res = roms.solve_roms_fast(D, B, g, lam1, lam2, gap_tol=1e-12, max_iter=5)
    assert not res.converged and res.iterations == 5 and res.gap > 1e-12
    assert "not converged" in caplog.text


def test_bad_input_is_refused_before_solving():
    D, B, g = _problem(10, 20, 3, 5, seed=1)
    M = roms.RomsMap(D, g)
    with pytest.raises(ValueError, match=r"B: expected 10 rows"):
        M.solve(np.ones((9, 3)), 0.1, 0.1)
    with pytest.raises(ValueError, match=r"A0: expected shape \(20, 3\), got \(20, 2\)"):
        M.solve(B, 0.1, 0.1, A0=np.zeros((20, 2)))
    with pytest.raises(ValueError, match=r"theta0: expected shape \(10, 3\)"):
        M.solve(B, 0.1, 0.1, theta0=np.zeros((3, 10)))
    with pytest.raises(ValueError, match="lam1"):
        M.solve(B, -1.0, 0.1)
    with pytest.raises(ValueError, match="gap_tol"):
        M.solve(B, 0.1, 0.1, gap_tol=0)
    with pytest.raises(ValueError, match="relax"):
        M.solve(B, 0.1, 0.1, relax=2.5)
    with pytest.raises(ValueError, match="max_iter"):
        M.solve(B, 0.1, 0.1, max_iter=0)
    with pytest.raises(ValueError, match=r"D: expected shape \(10, 20\) \(the prepared map\), got \(10, 19\)"):
        roms.solve_roms_fast(D[:, :19], B, g[:19], 0.1, 0.1, prepared=M)
    with pytest.raises(ValueError, match=r"groups: expected shape \(20,\)"):
        roms.RomsMap(D, g[:5])
    with pytest.raises(ValueError, match="D: contains NaN"):
        roms.RomsMap(np.full((10, 20), np.nan), g)


def test_match_sequences_fast_is_the_default_and_certifies_every_solve():
    rng = np.random.default_rng(8)
    n, m, s = 60, 40, 5
    mapf = rng.standard_normal((n, m))
    mapf /= np.linalg.norm(mapf, axis=1, keepdims=True)
    query = mapf + 0.05 * rng.standard_normal((n, m))
    starts = np.array([0, 1, 2, 10, 20, 21, 40])  # runs of consecutive windows are warm-started
    res = roms.match_sequences(mapf, query, starts, s, s, 0.05, 0.2)
    assert res.converged.all() and (res.gap <= 1e-4).all() and (res.iterations >= 0).all()
    for name in roms.score_names():
        np.testing.assert_array_less(np.abs(res.centre[name] - (starts + (s - 1) / 2)), s / 2)
    ref = roms.match_sequences(mapf, query, starts, s, s, 0.05, 0.2, solver="active", tol=1e-6, max_iter=2000)
    np.testing.assert_allclose(res.confidence["paper"], ref.confidence["paper"], rtol=1e-2)
    D = np.ascontiguousarray(mapf.T)
    M = roms.RomsMap(D, roms.contiguous_groups(n, s))
    again = roms.match_sequences(mapf, query, starts, s, s, 0.05, 0.2, prepared=M)
    assert again.confidence["paper"].tobytes() == res.confidence["paper"].tobytes()
    with pytest.raises(ValueError, match="prepared"):
        roms.match_sequences(mapf, query, starts, s, s, 0.05, 0.2, prepared=roms.RomsMap(D[:, :50],
                                                                                        roms.contiguous_groups(50, s)))
    with pytest.raises(ValueError, match="solver"):
        roms.match_sequences(mapf, query, starts, s, s, 0.05, 0.2, solver="newton")
