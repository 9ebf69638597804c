"""dynlcd.roms: Eq. 8, Algorithm 1 (IRLS) against cvxpy, Theorem 1, variants, bad input."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from dynlcd import roms


def _problem(m, n, s, group, seed, rank=None, noise=0.1):
    rng = np.random.default_rng(seed)
    if rank is None:
        D = rng.standard_normal((m, n))
    else:  # rank-deficient templates
        D = rng.standard_normal((m, rank)) @ rng.standard_normal((rank, n))
    D /= np.linalg.norm(D, axis=0)
    # the query is explained by one template group, plus noise
    j0 = (n // 2 // group) * group
    A_true = np.zeros((n, s))
    A_true[j0:j0 + group, :] = rng.random((min(group, n - j0), s))
    B = D @ A_true + noise * rng.standard_normal((m, s)) / np.sqrt(m)
    return D, B, roms.contiguous_groups(n, group)


def test_objective_hand_computed():
    D = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    B = np.array([[1.0, 0.0], [0.0, 2.0]])
    A = np.array([[1.0, 0.0], [0.0, 1.0], [3.0, 4.0]])
    groups = np.array([0, 0, 1])
    # residuals: col0 0, col1 (0, -1) -> 1 ; rows: 1, 1, 5 ; groups per frame: (1, 3), (1, 4)
    assert roms.roms_objective(A, D, B, groups, 0, 0) == pytest.approx(1.0)
    assert roms.roms_objective(A, D, B, groups, 2.0, 0) == pytest.approx(1.0 + 2 * 7)
    assert roms.roms_objective(A, D, B, groups, 0, 0.5) == pytest.approx(1.0 + 0.5 * 9)
    z = 1e-2
    expect = (np.sqrt(0 + z) + np.sqrt(1 + z)) + 1.0 * sum(np.sqrt(v + z) for v in (1, 1, 25)) \
        + 1.0 * sum(np.sqrt(v + z) for v in (1, 9, 1, 16))
    assert roms.roms_objective_smoothed(A, D, B, groups, 1.0, 1.0, z) == pytest.approx(expect)


@pytest.mark.parametrize(
    "m,n,s,group,lam1,lam2,rank",
    [
        (30, 20, 4, 5, 0.3, 0.3, None),  # n <= m: Gram / Cholesky systems
        (20, 60, 5, 6, 0.2, 0.5, None),  # m < n: Woodbury
        (25, 40, 3, 4, 0.5, 0.0, None),  # l2,1 only
        (25, 40, 3, 4, 0.0, 0.8, None),  # G1 only
        (30, 40, 4, 5, 0.2, 0.4, 8),  # rank-deficient D
        (40, 12, 6, 3, 1.0, 2.0, None),  # strong regularisation
    ],
)
def test_irls_matches_cvxpy(m, n, s, group, lam1, lam2, rank):
    D, B, g = _problem(m, n, s, group, seed=m + n + s, rank=rank)
    res = roms.solve_roms(D, B, g, lam1, lam2)
    A_ref, val = roms.solve_roms_cvxpy(D, B, g, lam1, lam2)
    assert res.converged
    assert res.A.shape == (n, s)
    ours = roms.roms_objective(res.A, D, B, g, lam1, lam2)
    assert ours == pytest.approx(res.final_objective, rel=1e-12)
    # equal optimum within a relative gap of 1e-4 (never meaningfully below the solver's)
    assert abs(ours - val) / val <= 1e-4
    assert roms.roms_objective(A_ref, D, B, g, lam1, lam2) == pytest.approx(val, rel=1e-5)


@pytest.mark.parametrize("seed", range(4))
def test_theorem1_monotone_decrease(seed):
    rng = np.random.default_rng(100 + seed)
    m, n, s, group = rng.integers(8, 30), rng.integers(10, 50), rng.integers(2, 6), rng.integers(2, 6)
    D = rng.standard_normal((m, n))
    B = rng.standard_normal((m, s))
    lam1, lam2 = rng.uniform(0, 1.5, size=2)
    res = roms.solve_roms(D, B, roms.contiguous_groups(n, group), lam1, lam2, zeta=1e-8, max_iter=300, prune=0)
    f = res.smoothed
    assert len(f) == res.iterations + 1
    assert np.all(np.diff(f) <= 1e-12 * f[:-1]), np.diff(f).max()
    assert f[-1] < f[0]


def test_woodbury_and_cholesky_forms_agree():
    D, B, g = _problem(15, 40, 3, 5, seed=7)
    a = roms.solve_roms(D, B, g, 0.3, 0.3, method="woodbury", max_iter=15, tol=1e-15, prune=0)
    b = roms.solve_roms(D, B, g, 0.3, 0.3, method="cholesky", max_iter=15, tol=1e-15, prune=0)
    np.testing.assert_allclose(a.A, b.A, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(a.smoothed, b.smoothed, rtol=1e-10)


def test_zero_lambdas_is_a_least_absolute_deviation_fit():
    # lam1 = lam2 = 0: each frame minimises ||D a_i - b_i||_2, a least-squares fit
    rng = np.random.default_rng(3)
    D = rng.standard_normal((30, 10))
    B = rng.standard_normal((30, 4))
    g = roms.contiguous_groups(10, 5)
    res = roms.solve_roms(D, B, g, 0, 0)
    ls = np.linalg.lstsq(D, B, rcond=None)[0]
    np.testing.assert_allclose(res.A, ls, atol=1e-10)
    expect = np.linalg.norm(D @ ls - B, axis=0).sum()
    assert res.final_objective == pytest.approx(expect)
    _, val = roms.solve_roms_cvxpy(D, B, g, 0, 0)
    assert abs(res.final_objective - val) / val <= 1e-6
    # with more templates than features (and full row rank) the fit is exact
    D2 = rng.standard_normal((8, 20))
    res2 = roms.solve_roms(D2, rng.standard_normal((8, 3)), roms.contiguous_groups(20, 4), 0, 0)
    assert res2.final_objective < 1e-10


def test_variants_and_large_lambda():
    assert roms.variant_lambdas("l21", 1, 2) == (1.0, 0.0)
    assert roms.variant_lambdas("g1", 1, 2) == (0.0, 2.0)
    assert roms.variant_lambdas("full", 1, 2) == (1.0, 2.0)
    with pytest.raises(ValueError, match="variant"):
        roms.variant_lambdas("lasso", 1, 2)
    # regularisation far above ||D^T r||: the optimum is A = 0, objective sum ||b_i||
    D, B, g = _problem(20, 30, 3, 5, seed=1)
    res = roms.solve_roms(D, B, g, 50.0, 50.0)
    assert np.abs(res.A).max() < 1e-5
    assert res.final_objective == pytest.approx(np.linalg.norm(B, axis=0).sum(), rel=1e-5)


def test_g1_selects_the_true_group_and_decision_rule():
    rng = np.random.default_rng(5)
    m, n, s, group = 60, 40, 5, 5
    D = rng.standard_normal((m, n))
    D /= np.linalg.norm(D, axis=0)
    B = D[:, 20:25] + 0.02 * rng.standard_normal((m, s))  # frame i = template 20 + i
    g = roms.contiguous_groups(n, group)
    res = roms.solve_roms(D, B, g, 0.05, 0.2)
    sc = roms.group_scores(res.A, g)
    assert sc.shape == (8,)
    assert int(np.argmax(sc)) == 4
    gid, score = roms.detect_loop(res.A, g, tau=0.5)
    assert gid == 4 and score == pytest.approx(sc[4])
    assert roms.detect_loop(res.A, g, tau=score + 1)[0] == -1
    m_ = roms.roms_match(D, g, B, roms.PRESETS["full"], lam1=0.05, lam2=0.2)
    assert m_.best_group == 4 and 20 <= m_.template < 25


def test_update_templates():
    D = np.ones((3, 4))
    g = np.array([0, 0, 1, 1])
    D2, g2 = roms.update_templates(D, g, np.zeros((3, 2)))
    assert D2.shape == (3, 6) and g2.tolist() == [0, 0, 1, 1, 2, 2]
    with pytest.raises(ValueError, match="already used"):
        roms.update_templates(D, g, np.zeros((3, 2)), group_id=1)
    with pytest.raises(ValueError, match="rows"):
        roms.update_templates(D, g, np.zeros((2, 2)))


def test_bad_input():
    D = np.ones((5, 6))
    B = np.ones((5, 2))
    g = roms.contiguous_groups(6, 2)
    with pytest.raises(ValueError, match="contiguous"):
        roms.solve_roms(D, B, np.array([0, 0, 1, 1, 0, 0]), 1, 1)
    with pytest.raises(ValueError, match=r"groups: expected shape \(6,\)"):
        roms.solve_roms(D, B, g[:5], 1, 1)
    with pytest.raises(TypeError, match="integer"):
        roms.solve_roms(D, B, g.astype(float), 1, 1)
    with pytest.raises(ValueError, match="B: expected 5 rows"):
        roms.solve_roms(D, np.ones((4, 2)), g, 1, 1)
    with pytest.raises(ValueError, match=r"D: expected shape \(N, D\)"):
        roms.solve_roms(np.ones(5), B, g, 1, 1)
    bad = D.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="D: contains NaN"):
        roms.solve_roms(bad, B, g, 1, 1)
    with pytest.raises(ValueError, match="B: contains NaN"):
        roms.solve_roms(D, np.full((5, 2), np.inf), g, 1, 1)
    with pytest.raises(ValueError, match="lam1"):
        roms.solve_roms(D, B, g, -0.1, 1)
    with pytest.raises(ValueError, match="lam2"):
        roms.solve_roms(D, B, g, 0.1, np.nan)
    with pytest.raises(ValueError, match="A: expected shape"):
        roms.roms_objective(np.ones((6, 3)), D, B, g, 1, 1)
    with pytest.raises(ValueError, match="max_iter"):
        roms.solve_roms(D, B, g, 1, 1, max_iter=0)
    with pytest.raises(ValueError, match="method"):
        roms.solve_roms(D, B, g, 1, 1, method="qr")


def test_non_convergence_is_reported(caplog):
    D, B, g = _problem(20, 40, 4, 5, seed=2)
    with caplog.at_level(logging.WARNING, logger="dynlcd.roms"):
        res = roms.solve_roms(D, B, g, 0.2, 0.2, max_iter=3, tol=1e-14)
    assert not res.converged
    assert res.iterations == 3 and len(res.objective) == 4
    assert "not converged" in caplog.text


def test_pruning_changes_the_optimum_negligibly():
    D, B, g = _problem(20, 80, 4, 8, seed=9)
    a = roms.solve_roms(D, B, g, 0.2, 0.3, prune=0)
    b = roms.solve_roms(D, B, g, 0.2, 0.3, prune=1e-6)
    assert abs(a.final_objective - b.final_objective) / a.final_objective < 1e-5


@pytest.mark.parametrize("variant", ["l21", "g1"])
def test_lambda_max_is_the_zero_threshold(variant):
    D, B, g = _problem(20, 30, 3, 5, seed=4)
    l1max, l2max = roms.lambda_max(D, B, g)
    lam = l1max if variant == "l21" else l2max
    for scale, zero in [(1.05, True), (0.8, False)]:
        l1, l2 = roms.variant_lambdas(variant, scale * lam, scale * lam)
        A, _ = roms.solve_roms_cvxpy(D, B, g, l1, l2)
        assert (np.abs(A).max() < 1e-6) == zero


def test_match_and_evaluate_sequences():
    rng = np.random.default_rng(8)
    n, m, s = 60, 40, 5
    mapf = rng.standard_normal((n, m))
    mapf /= np.linalg.norm(mapf, axis=1, keepdims=True)
    query = mapf + 0.05 * rng.standard_normal((n, m))
    starts = np.arange(0, n - s + 1, s)
    res = roms.match_sequences(mapf, query, starts, s, s, 0.05, 0.2, tol=1e-4, max_iter=300)
    assert set(res.centre) == set(roms.score_names())
    for name in roms.score_names():
        np.testing.assert_array_less(np.abs(res.centre[name] - (starts + (s - 1) / 2)), s / 2)
    assert res.converged.all() and (res.gap <= 1e-4).all()
    ev = roms.evaluate_sequences(res.centre["paper"], res.score, starts, s)
    assert ev["acc"] == 1.0 and ev["r100"] == 1.0 and ev["k100"] == ev["n"] == len(starts)
    assert ev["r100_ci"][0] < 1.0 == ev["r100_ci"][1]
    # a prediction one sequence too far is wrong
    ev2 = roms.evaluate_sequences(res.centre["paper"] + s + 1, res.score, starts, s)
    assert ev2["acc"] == 0.0
    with pytest.raises(ValueError, match="starts"):
        roms.match_sequences(mapf, query, [n - 2], s, s, 0.1, 0.1)


def test_viz_roms_plots_run():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dynlcd import metrics, viz

    D, B, g = _problem(15, 30, 3, 5, seed=11)
    res = roms.solve_roms(D, B, g, 0.2, 0.2, max_iter=20)
    assert viz.plot_roms_convergence(res.objective, res.final_objective * 0.99, smoothed=res.smoothed) is not None
    assert viz.plot_roms_weights(res.A, g, true_rows=(10, 14)) is not None
    pr = metrics.pr_curve(np.array([0.9, 0.5, 0.1]), np.array([True, False, True]), np.ones(3, bool))
    assert viz.plot_pr_curves({"a": pr}) is not None
    assert viz.plot_lambda_grid(np.eye(2), [0.1, 0.2], [0.1, 0.2]) is not None
    assert viz.plot_speed([100, 200], [0.1, 0.3], [1.0, np.nan]) is not None
    assert viz.plot_sequence_match([np.zeros((8, 16))] * 2, [np.ones((8, 16))] * 2) is not None
    plt.close("all")


# ----------------------------------------------------- certificate, exact solver


@pytest.mark.parametrize(
    "m,n,s,group,lam1,lam2",
    [
        (30, 60, 4, 5, 0.2, 0.3),  # m < n, both regularisers
        (40, 30, 5, 5, 0.3, 0.0),  # l2,1 only
        (25, 50, 3, 5, 0.0, 0.4),  # G1 only
    ],
)
def test_active_set_solver_matches_cvxpy_and_certifies(m, n, s, group, lam1, lam2):
    D, B, g = _problem(m, n, s, group, seed=3 * m + n)
    _, f_star = roms.solve_roms_cvxpy(D, B, g, lam1, lam2)
    res = roms.solve_roms_active(D, B, g, lam1, lam2, tol=1e-5)
    assert res.converged and res.method == "active-set"
    f = roms.roms_objective(res.A, D, B, g, lam1, lam2)
    # equal objective: within 1e-4 of the cvxpy optimum (explicit tolerance), and the certificate is an upper bound
    assert (f - f_star) / f_star <= 1e-4
    assert res.gap <= 1e-5
    assert (f - f_star) / f <= res.gap + 1e-7  # cvxpy's own accuracy is ~1e-8


def test_certificate_brackets_the_optimum_at_any_point():
    D, B, g = _problem(20, 40, 4, 5, seed=21)
    starts, sizes = roms.check_groups(g, 40)
    _, f_star = roms.solve_roms_cvxpy(D, B, g, 0.2, 0.3)
    rng = np.random.default_rng(0)
    for scale in (0.0, 0.1, 1.0):
        A = scale * rng.standard_normal((40, 4))
        c = roms.duality_gap(A, D, B, starts, sizes, 0.2, 0.3)
        assert c.dual <= f_star * (1 + 1e-7) and c.primal >= f_star * (1 - 1e-7)
        assert c.primal == pytest.approx(roms.roms_objective(A, D, B, g, 0.2, 0.3))


def test_converged_means_a_certified_gap():
    D, B, g = _problem(20, 60, 5, 6, seed=2)
    loose = roms.solve_roms(D, B, g, 0.2, 0.5, tol=1e-2, max_iter=3)
    assert not loose.converged and loose.gap > 1e-4
    tight = roms.solve_roms(D, B, g, 0.2, 0.5)
    assert tight.converged and tight.gap <= 1e-4


def test_active_set_above_lambda_max_returns_zero():
    D, B, g = _problem(20, 30, 3, 5, seed=4)
    l1max, l2max = roms.lambda_max(D, B, g)
    res = roms.solve_roms_active(D, B, g, 1.01 * l1max, 1.01 * l2max)
    assert res.converged and not np.any(res.A) and res.iterations == 0


def test_active_set_bad_input():
    D, B, g = _problem(10, 20, 3, 5, seed=1)
    with pytest.raises(ValueError, match="lam1, lam2"):
        roms.solve_roms_active(D, B, g, 0.0, 0.0)
    with pytest.raises(ValueError, match="tol"):
        roms.solve_roms_active(D, B, g, 0.1, 0.1, tol=0)


# ----------------------------------------------------------------------- scores


def test_paper_score_ignores_order_and_diagonal_does_not():
    n, s = 40, 5
    starts, sizes = roms.check_groups(roms.contiguous_groups(n, s), n)
    A = np.zeros((n, s))
    A[12 + np.arange(s), np.arange(s)] = 1.0  # an unaligned diagonal starting at template 12
    val, cen, anc = roms.candidate_scores(A, starts, sizes, "diagonal")
    assert int(np.argmax(val)) == 12 and val.max() == pytest.approx(1.0)
    assert cen[12] == pytest.approx(12 + (s - 1) / 2)
    shuffled = A[:, [4, 0, 3, 1, 2]]  # same templates, frames out of order
    pv, _, _ = roms.candidate_scores(A, starts, sizes, "paper")
    pv2, _, _ = roms.candidate_scores(shuffled, starts, sizes, "paper")
    np.testing.assert_allclose(pv, pv2)
    dv2, _, _ = roms.candidate_scores(shuffled, starts, sizes, "diagonal")
    assert dv2.max() < 0.5
    # a velocity band recovers a query at 1.5 templates per frame
    B2 = np.zeros((n, s))
    B2[(3 + np.rint(1.5 * np.arange(s))).astype(int), np.arange(s)] = 1.0
    plain, _, _ = roms.candidate_scores(B2, starts, sizes, "diagonal")
    band, _, _ = roms.candidate_scores(B2, starts, sizes, "diagonal", roms.velocity_band(0.5, 5))
    assert band.max() == pytest.approx(1.0) and plain.max() < 1.0


def test_calibrated_confidence_excludes_neighbours():
    value = np.array([0.1, 0.9, 0.85, 0.2, 0.3])
    centre = anchor = np.array([0.0, 10.0, 20.0, 30.0, 40.0])
    raw = roms.decide(value, centre, anchor, "raw", window=15)
    cal = roms.decide(value, centre, anchor, "calibrated", window=15)
    assert raw.confidence == pytest.approx(0.9) and raw.centre == 10.0
    assert cal.second == pytest.approx(0.3) and cal.confidence == pytest.approx(0.6)  # 0.85 is a neighbour
    with pytest.raises(ValueError, match="confidence"):
        roms.decide(value, centre, anchor, "ratio", window=1)
    with pytest.raises(ValueError, match="score"):
        roms.candidate_scores(np.zeros((4, 2)), np.array([0]), np.array([4]), "order")


def test_wilson_interval():
    lo, hi = roms.wilson(0, 24)
    assert lo == 0.0 and 0.1 < hi < 0.2
    lo, hi = roms.wilson(12, 24)
    assert lo < 0.5 < hi and hi - 0.5 == pytest.approx(0.5 - lo)


def test_match_sequences_keeps_the_weights_it_scored():
    rng = np.random.default_rng(9)
    n, m, s = 40, 20, 4
    mapf = rng.standard_normal((n, m))
    query = mapf + 0.1 * rng.standard_normal((n, m))
    starts = np.array([0, 9, 21, 30])
    kept = roms.match_sequences(mapf, query, starts, s, s, 0.05, 0.1, solver="active", tol=1e-4, keep_weights=True)
    plain = roms.match_sequences(mapf, query, starts, s, s, 0.05, 0.1, solver="active", tol=1e-4)
    assert plain.weights is None and len(kept.weights) == len(starts)
    gs, gz = roms.check_groups(roms.contiguous_groups(n, s), n)
    for q, absA in enumerate(kept.weights):
        assert absA.shape == (n, s) and (absA >= 0).all()
        value, centre, anchor = roms.candidate_scores(absA, gs, gz, "paper")
        assert roms.decide(value, centre, anchor, window=1.5 * s).centre == kept.centre["paper"][q]
    np.testing.assert_array_equal(kept.centre["diagonal"], plain.centre["diagonal"])
