"""Tests of dynlcd.metrics: against scikit-learn where definitions coincide, by hand elsewhere."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import auc, average_precision_score, precision_recall_curve

from dynlcd import metrics as M
from dynlcd.groundtruth import LoopTruth


def random_case(seed, q=200, p_loop=0.6, p_correct=0.7, ties=False):
    rng = np.random.default_rng(seed)
    has = rng.random(q) < p_loop
    correct = has & (rng.random(q) < p_correct)
    s = rng.normal(size=q) + 1.5 * correct
    if ties:
        s = np.round(s, 0)
    return s, correct, has


@pytest.mark.parametrize("ties", [False, True])
def test_ap_equals_sklearn_when_every_loop_query_is_correct(ties):
    s, c, h = random_case(0, p_correct=1.0, ties=ties)
    assert np.array_equal(c, h)
    assert M.average_precision(s, c, h) == pytest.approx(average_precision_score(c, s), abs=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_ap_is_sklearn_scaled_by_reachable_recall(seed):
    s, c, h = random_case(seed, ties=seed % 2 == 0)
    ref = average_precision_score(c, s) * c.sum() / h.sum()
    assert M.average_precision(s, c, h) == pytest.approx(ref, abs=1e-12)


def test_pr_curve_matches_sklearn_points():
    s, c, h = random_case(3, p_correct=1.0, ties=True)
    curve = M.pr_curve(s, c, h)
    p, r, t = precision_recall_curve(c, s, drop_intermediate=False)
    # sklearn: ascending thresholds plus a final (P=1, R=0) point; ours: descending, no extra point
    ours = {float(a): (pp, rr) for a, pp, rr in zip(curve.thresholds, curve.precision, curve.recall, strict=True)}
    for a, pp, rr in zip(t, p[:-1], r[:-1], strict=True):
        assert ours[float(a)] == pytest.approx((pp, rr))
    assert np.all(np.diff(curve.thresholds) < 0) and np.all(np.diff(curve.recall) >= 0)


def test_hand_worked_example():
    # scores, correct, has_loop for 6 queries
    s = np.array([0.9, 0.8, 0.7, 0.6, 0.5, 0.4])
    c = np.array([1, 1, 0, 1, 0, 0], bool)
    h = np.array([1, 1, 1, 1, 0, 1], bool)  # 5 loop queries; q2 and q5 have wrong best candidates
    curve = M.pr_curve(s, c, h)
    np.testing.assert_allclose(curve.precision, [1, 1, 2 / 3, 3 / 4, 3 / 5, 3 / 6])
    np.testing.assert_allclose(curve.recall, [1 / 5, 2 / 5, 2 / 5, 3 / 5, 3 / 5, 3 / 5])
    # AP = 0.2*1 + 0.2*1 + 0 + 0.2*0.75 = 0.55
    assert M.average_precision(s, c, h) == pytest.approx(0.55)
    # trapezoidal AUC differs: it is not the same quantity
    assert auc(curve.recall, curve.precision) != pytest.approx(0.55)
    assert M.recall_at_full_precision(s, c, h, return_threshold=True) == (pytest.approx(0.4), 0.8)
    f1, t = M.f1_max(s, c, h, return_threshold=True)
    # F1 at t=0.6: P=.75 R=.6 -> 2*.45/1.35 = 0.6667; at 0.8: P=1 R=.4 -> 0.5714
    assert f1 == pytest.approx(2 * 0.75 * 0.6 / 1.35) and t == 0.6
    assert M.precision(s, c, h, 0.55) == pytest.approx(0.75)
    assert M.precision(s, c, h, 0.45) == pytest.approx(0.6)  # claim on loop-less q4 is a false positive
    assert M.recall(s, c, h, 0.55) == pytest.approx(0.6)
    k = M.counts(s, c, h, 0.45)
    assert (k.tp, k.fp, k.fn, k.tn) == (3, 2, 2, 0)


def test_ties_are_admitted_together():
    s = np.array([1.0, 1.0, 0.5])
    c = np.array([True, False, True])
    h = np.array([True, True, True])
    # the top tie contains a wrong candidate: no threshold keeps precision at 1
    assert M.recall_at_full_precision(s, c, h) == 0.0
    curve = M.pr_curve(s, c, h)
    assert len(curve.thresholds) == 2 and curve.precision[0] == 0.5
    # permuting tied queries changes nothing
    assert M.average_precision(s[[1, 0, 2]], c[[1, 0, 2]], h) == M.average_precision(s, c, h)


def test_no_candidate_and_no_loop_cases():
    s = np.array([-np.inf, 0.3, 0.2])
    c = np.array([False, True, False])
    h = np.array([True, True, False])
    curve = M.pr_curve(s, c, h)
    assert curve.thresholds.tolist() == [0.3, 0.2]  # -inf never claims
    assert M.recall_at_full_precision(s, c, h) == 0.5
    # no loop query at all: recall-based metrics are NaN, precision is defined
    h0 = np.zeros(3, bool)
    c0 = np.zeros(3, bool)
    assert np.isnan(M.average_precision(s, c0, h0)) and np.isnan(M.f1_max(s, c0, h0))
    assert np.isnan(M.recall_at_full_precision(s, c0, h0))
    assert M.precision(s, c0, h0, 0.0) == 0.0
    assert np.isnan(M.precision(s, c0, h0, 1.0))  # nothing claimed
    # empty input
    e = np.zeros(0)
    assert np.isnan(M.average_precision(e, e.astype(bool), e.astype(bool)))
    assert len(M.pr_curve(e, e.astype(bool), e.astype(bool)).thresholds) == 0
    # loops exist but nothing ever correct
    assert M.average_precision([0.5], [False], [True]) == 0.0
    assert M.f1_max([0.5], [False], [True]) == 0.0


def test_bad_inputs():
    with pytest.raises(ValueError, match="correct: expected shape"):
        M.average_precision([0.1, 0.2], [True], [True, True])
    with pytest.raises(ValueError, match="NaN"):
        M.average_precision([np.nan], [False], [True])
    with pytest.raises(ValueError, match="has_loop is False"):
        M.average_precision([0.1], [True], [False])
    with pytest.raises(ValueError, match="scores: expected shape"):
        M.average_precision(np.zeros((2, 2)), [True], [True])


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 60), st.integers(0, 2**31 - 1), st.booleans())
def test_property_ap_bounds_and_sklearn(q, seed, ties):
    s, c, h = random_case(seed, q=q, ties=ties)
    ap = M.average_precision(s, c, h)
    if not h.any():
        assert np.isnan(ap)
        return
    reach = c.sum() / h.sum()
    assert -1e-12 <= ap <= reach + 1e-12
    assert M.recall_at_full_precision(s, c, h) <= reach + 1e-12
    if c.any() and (~c).any():
        assert ap == pytest.approx(average_precision_score(c, s) * reach, abs=1e-9)


def test_recall_at_top_k_hand_worked():
    gt = LoopTruth.from_pairs(4, [[2, 0], [3, 1], [3, 0]])  # queries 2 and 3 have loops
    cand = np.array([[1, 2, -1], [0, -1, -1], [1, 3, 0], [1, 2, 0]])
    assert M.recall_at_top_k(cand, gt, 1) == 0.5  # q3 hits at rank 1, q2 does not
    assert M.recall_at_top_k(cand, gt, 2) == 0.5
    assert M.recall_at_top_k(cand, gt, 3) == 1.0
    assert M.recall_at_top_k(cand, gt, 100) == 1.0  # K < k uses all columns
    assert M.recall_at_top_k(cand, gt.to_matrix(), 3) == 1.0
    assert M.recall_at_top_k(cand[2:], gt, 1, queries=[2, 3]) == 0.5
    assert np.isnan(M.recall_at_top_k(cand[:2], gt, 3, queries=[0, 1]))
    with pytest.raises(ValueError, match="k: expected"):
        M.recall_at_top_k(cand, gt, 0)
    with pytest.raises(ValueError, match="candidates: expected shape"):
        M.recall_at_top_k(cand[0], gt, 1)


def test_top_k_is_monotone_in_k_and_top1_bounds_full_precision():
    rng = np.random.default_rng(5)
    n = 300
    x = np.c_[np.cos(np.linspace(0, 4 * np.pi, n)), np.sin(np.linspace(0, 4 * np.pi, n))] * 30
    from dynlcd.groundtruth import loop_pairs

    gt = loop_pairs(x, 4.0, 50)
    cand = np.stack([rng.permutation(n)[:20] for _ in range(n)])
    r = [M.recall_at_top_k(cand, gt, k) for k in (1, 5, 10, 20)]
    assert all(a <= b for a, b in zip(r, r[1:], strict=False))
    scores = rng.random(n)
    s, c, h = M.per_query(cand[:, 0], scores, gt)
    assert M.recall_at_full_precision(s, c, h) <= r[0] + 1e-12
    assert np.array_equal(h, gt.has_loop)


def test_per_query_marks_missing_candidates():
    gt = LoopTruth.from_pairs(3, [[2, 0]])
    s, c, h = M.per_query([-1, 0, 0], [0.9, 0.5, 0.4], gt)
    assert s[0] == -np.inf and c.tolist() == [False, False, True] and h.tolist() == [False, False, True]
    out = M.summary(s, c, h)
    assert out["average_precision"] == pytest.approx(0.5)  # q1's wrong claim ranks above the hit
    assert out["recall_at_full_precision"] == 0.0 and out["n_loops"] == 1


def test_evaluation_plots_draw(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dynlcd import viz

    s, c, h = random_case(2, q=50)
    curve = M.pr_curve(s, c, h)
    ax = viz.plot_pr_curves({"a": curve})
    assert len(ax.lines) >= 1
    assert len(viz.plot_score_ranking(s, c, h, threshold=0.0).patches) >= 50
    assert viz.plot_ap_vs_trapezoid(curve).collections
    ax = viz.plot_recall_at_k([1, 10], {"a": [0.2, 0.5]}, full_precision={"a": 0.1})
    assert len(ax.lines) == 2
    plt.close("all")


def test_wilson_interval_is_scipys_and_the_old_names_call_it():
    from scipy.stats import binomtest

    from dynlcd import roms
    from dynlcd.experiments import calibration, realtime, single_image, table1

    for k, n in [(0, 1), (1, 1), (0, 24), (12, 24), (17, 18), (3, 1000)]:
        ref = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert M.wilson_interval(k, n) == (ref.low, ref.high)
        for f in (roms.wilson, table1.wilson, calibration._wilson, realtime._wilson):
            assert f(k, n) == pytest.approx((ref.low, ref.high), abs=1e-4)  # z = 1.96, not 1.959964...
        assert single_image.wilson_interval(k, n) == (ref.low, ref.high)
    # hand-computed: 17/18 at z = 1.96; 0/n's upper bound z^2 / (n + z^2)
    assert M.wilson_interval(17, 18) == pytest.approx((0.7424, 0.9901), abs=1e-4)
    lo, hi = M.wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(1.959964**2 / (10 + 1.959964**2), rel=1e-6)
    assert M.wilson_interval(5, 5)[1] == 1.0
    # n = 0, which scipy refuses: every proportion is plausible, for every name
    for f in (M.wilson_interval, roms.wilson, table1.wilson, calibration._wilson, realtime._wilson,
              single_image.wilson_interval):
        assert f(0, 0) == (0.0, 1.0)
    assert M.wilson_interval(3, 10, level=0.9) == pytest.approx(
        tuple(binomtest(3, 10).proportion_ci(0.9, "wilson")), abs=1e-15)
    assert M.z_to_level(1.959963984540054) == pytest.approx(0.95, abs=1e-15)
    for bad, match in (((5, 4), "k: expected an integer in"), ((-1, 4), "k: expected"), ((1, -2), "n: expected"),
                       ((1.5, 4), "k: expected an integer")):
        with pytest.raises((ValueError, TypeError), match=match):
            M.wilson_interval(*bad)
    with pytest.raises(ValueError, match="level"):
        M.wilson_interval(1, 4, level=1.0)
