"""Seed-001 experiment logic: per-keypoint ground truth, the oracle-gated verdict rule, Fig. 7's rule."""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd.bev import BevConfig, point_cloud_to_bev
from dynlcd.datasets.base import Frame
from dynlcd.experiments import Table, fig7, table3


def _frame():
    pts = np.array([[10.0, 5.0, -1.0, 0.5],     # moving person
                    [-12.0, 3.0, -1.0, 0.5],    # churned parked car (instance 7)
                    [-20.0, -15.0, -1.0, 0.5],  # parked car that stays (instance 8)
                    [25.0, 25.0, -1.0, 0.5]], np.float32)  # building
    lab = np.array([254, (7 << 16) | 10, (8 << 16) | 10, 50], np.uint32)
    return Frame(index=0, scan=pts, labels=lab)


def test_keypoint_labels_use_the_3x3_neighbourhood():
    cfg = BevConfig()
    f = _frame()
    bev = point_cloud_to_bev(f.scan, cfg)
    w = cfg.shape[1]
    rc = [divmod(int(c), w) for c in bev.cell_of_point]           # (row, col) of each point
    kp = np.array([[rc[0][1], rc[0][0]], [rc[0][1] + 1, rc[0][0] + 1], [rc[0][1] + 3, rc[0][0]],
                   [rc[1][1], rc[1][0] - 1], [rc[2][1], rc[2][0]], [rc[3][1], rc[3][0]]], float)
    out = table3.keypoint_labels(f, cfg, kp, churned={7})
    assert out["moving"].tolist() == [True, True, False, False, False, False]
    assert out["churn"].tolist() == [False, False, False, True, False, False]
    own_cell = table3.keypoint_labels(f, cfg, kp, churned={7}, radius=0)
    assert own_cell["moving"].tolist() == [True, False, False, False, False, False]
    empty = table3.keypoint_labels(Frame(index=0, scan=f.scan), cfg, kp, churned={7})
    assert not empty["moving"].any() and not empty["churn"].any()


def _diffs(oracle, fused, metrics=("AP",), row="fused", gate="oracle-moving+churn", p=None):
    """Hand-made :func:`table3.differences` rows: (diff, low, high) per metric for the oracle and the judged row."""
    rows = []
    for k, m in enumerate(metrics):
        for who, vals in ((gate, oracle), (row, fused)):
            d, lo, hi = vals[k] if isinstance(vals, list) else vals
            pv = (p or {}).get((who, m), 0.001 if (lo > 0 or hi < 0) else 0.5)
            rows.append({"row": who, "metric": m, "diff": d, "low": lo, "high": hi, "p": pv,
                         "significant": lo > 0 or hi < 0})
    return Table(rows)


# the page's per-metric rule: one test per outcome
def test_metric_rule_fused_gain_where_the_oracle_gains_is_reproduced():
    v = table3.metric_verdicts(_diffs((0.10, 0.05, 0.15), (0.04, 0.01, 0.07)))[0]
    assert v["verdict"].startswith("reproduced")


def test_metric_rule_no_fused_gain_where_the_oracle_gains_differs():
    v = table3.metric_verdicts(_diffs((0.10, 0.05, 0.15), (0.01, -0.02, 0.04)))[0]
    assert v["verdict"] == "differs (no significant fused gain)"


def test_metric_rule_oracle_without_gain_is_not_testable():
    v = table3.metric_verdicts(_diffs((0.02, -0.01, 0.05), (0.04, 0.01, 0.07)))[0]
    assert v["verdict"].startswith("not testable")


def test_metric_rule_repair_a_fused_loss_is_reported_even_without_an_oracle_gain():
    # issue 29: on the kitti-like town fused was -0.007 [-0.017, -0.0002] while the oracle gained nothing
    v = table3.metric_verdicts(_diffs((0.0, -0.01, 0.01), (-0.007, -0.017, -0.0002)))[0]
    assert v["verdict"] == "differs (fused significantly worse than the baseline)"
    v = table3.metric_verdicts(_diffs((0.10, 0.05, 0.15), (-0.05, -0.08, -0.02)))[0]
    assert "significantly worse" in v["verdict"]


def test_metric_rule_judges_the_ransac_row_against_its_own_oracle():
    d = _diffs((0.10, 0.05, 0.15), (0.04, 0.01, 0.07), row="fused+ransac", gate="oracle-moving+churn+ransac")
    assert table3.metric_verdicts(d, "fused+ransac")[0]["verdict"].startswith("reproduced")


# the scorecard's family rule: every inlier threshold, Holm-corrected
THR = (25, 40, 60)
MS = [table3.verified(t) for t in THR]


def _family(oracle, fused, p):
    return table3.family_verdict(_diffs(oracle, fused, MS, p={(w, table3.verified(t)): v for (w, t), v in p.items()}),
                                 THR)


def test_family_rule_holm_keeps_a_lone_marginal_oracle_gain_from_counting():
    # issue 29: a significant oracle gain at 40 inliers only (+0.018 [+0.001, +0.040]), p = 0.03 unadjusted:
    # Holm over three thresholds multiplies the smallest p by 3, so it no longer counts
    o = [(0.0, -0.01, 0.01), (0.018, 0.001, 0.040), (0.0, -0.01, 0.01)]
    f = [(0.0, -0.01, 0.01)] * 3
    p = {("oracle-moving+churn", 25): 0.9, ("oracle-moving+churn", 40): 0.03, ("oracle-moving+churn", 60): 0.8,
         ("fused", 25): 0.9, ("fused", 40): 0.9, ("fused", 60): 0.9}
    v = _family(o, f, p)
    assert v["status"] == "not testable" and "Holm over 3" in v["why"]
    # sorted 0.03, 0.8, 0.9 -> x3, x2, x1 = 0.09, 1.6, 0.9 -> clipped running max 0.09, 1, 1
    assert [t["oracle p (Holm)"] for t in v["tests"]] == pytest.approx([1.0, 0.09, 1.0])


def test_family_rule_a_strong_oracle_gain_without_fused_gain_differs():
    o = [(0.0, -0.01, 0.01), (0.05, 0.02, 0.08), (0.0, -0.01, 0.01)]
    f = [(0.0, -0.01, 0.01)] * 3
    p = {("oracle-moving+churn", 25): 0.9, ("oracle-moving+churn", 40): 0.002, ("oracle-moving+churn", 60): 0.8,
         ("fused", 25): 0.9, ("fused", 40): 0.9, ("fused", 60): 0.9}
    v = _family(o, f, p)
    assert v["status"] == "differs" and "40 inliers" in v["why"]


def test_family_rule_fused_gain_where_the_oracle_gains_is_reproduced():
    o = [(0.05, 0.02, 0.08)] * 3
    f = [(0.03, 0.01, 0.05), (0.0, -0.01, 0.01), (0.0, -0.01, 0.01)]
    p = {("oracle-moving+churn", t): 0.002 for t in THR} | {("fused", 25): 0.004, ("fused", 40): 0.9,
                                                            ("fused", 60): 0.9}
    assert _family(o, f, p)["status"] == "reproduced"


def test_family_rule_a_fused_loss_at_any_threshold_differs_first():
    o = [(0.05, 0.02, 0.08)] * 3
    f = [(0.03, 0.01, 0.05), (0.0, -0.01, 0.01), (-0.03, -0.05, -0.01)]
    p = {("oracle-moving+churn", t): 0.002 for t in THR} | {("fused", 25): 0.004, ("fused", 40): 0.9,
                                                            ("fused", 60): 0.003}
    v = _family(o, f, p)
    assert v["status"] == "differs" and "worse than the baseline at 60" in v["why"]


def test_holm_and_bootstrap_p_by_hand():
    from dynlcd.experiments import _paired

    # sorted 0.01, 0.03, 0.04 -> x3, x2, x1 = 0.03, 0.06, 0.04 -> running max 0.03, 0.06, 0.06
    assert _paired.holm([0.01, 0.04, 0.03]).tolist() == pytest.approx([0.03, 0.06, 0.06])
    assert np.isnan(_paired.holm([np.nan, 0.02])[0]) and _paired.holm([np.nan, 0.02])[1] == pytest.approx(0.02)
    assert _paired.bootstrap_p(np.full(99, 0.1)) == pytest.approx(0.02)       # (1 + 0) / 100, twice
    assert _paired.bootstrap_p(np.r_[np.full(50, -1.0), np.full(49, 1.0)]) == pytest.approx(1.0)
    r = _paired.ratio(np.array([1.0, 2.0, 3.0]), np.array([2.0, 4.0, 0.0]), 1.0, 2.0)
    assert r["ratio"] == 0.5 and r["kept"] == 2 and r["low"] == pytest.approx(0.5)


def test_verification_weights_leave_a_constant_and_oracle_weights_unchanged():
    assert table3.verification_weights(np.full(5, 0.495)).tolist() == [1.0] * 5
    assert table3.verification_weights(np.array([0.0, 1, 1, 0])).tolist() == [0, 1, 1, 0]
    w = table3.verification_weights(np.array([0.4, 0.5, 0.6]))        # median 0.5: 0.8, 1, 1.2 -> capped at 1
    assert w.tolist() == pytest.approx([0.8, 1.0, 1.0])
    assert table3.verification_weights(np.zeros(3)).tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="finite non-negative"):
        table3.verification_weights(np.array([-1.0]))


def test_conf_refuses_a_constant_tuned_on_the_test_towns_unknown_rows_and_too_few_resamples():
    with pytest.raises(ValueError, match="also test seeds"):
        table3.Table3Conf(test_seeds=(201,), val_seeds=(201,))
    with pytest.raises(ValueError, match="rows: expected a subset"):
        table3.Table3Conf(rows=("fused",))
    with pytest.raises(ValueError, match="netvlad"):
        table3.Table3Conf(netvlad="trained-on-the-test-towns")
    with pytest.raises(ValueError, match="n_boot >= 119"):       # 2 / (B + 1) * 3 must reach 0.05
        table3.Table3Conf(n_boot=100)


def test_fig7_rule_by_status():
    def pt(name, x, o, f, p_f=None):
        r = {"point": name, "dynamic keypoints": x}
        for m in MS:
            r |= {f"oracle gain, {m}": o[0], f"oracle low, {m}": o[1], f"oracle high, {m}": o[2],
                  f"fused gain, {m}": f[0], f"fused low, {m}": f[1], f"fused high, {m}": f[2],
                  f"fused p, {m}": p_f if p_f is not None else (0.001 if f[1] > 0 or f[2] < 0 else 0.5)}
        return r

    rng = np.random.default_rng(0)

    def boots(points, spread=0.005):
        return {(r["point"], "fused", m): r[f"fused gain, {m}"] + spread * rng.standard_normal(200)
                for r in points for m in MS}

    grows = Table([pt("low", 0.05, (0.05, 0.01, 0.1), (0.01, -0.01, 0.03)),
                   pt("mid", 0.2, (0.08, 0.03, 0.12), (0.03, 0.0, 0.06)),
                   pt("high", 0.4, (0.1, 0.05, 0.2), (0.05, 0.02, 0.08))])
    assert fig7.rule(grows, boots(grows), THR)["status"] == "reproduced"
    flat = Table([pt("low", 0.05, (0.05, 0.01, 0.1), (0.06, 0.02, 0.1)), pt("high", 0.4, (0.1, 0.05, 0.2),
                                                                            (0.05, 0.02, 0.08))])
    assert fig7.rule(flat, boots(flat), THR)["status"] == "differs"
    one = Table([pt("low", 0.05, (0.0, -0.1, 0.1), (0.05, 0.02, 0.08)), pt("high", 0.4, (0.1, 0.05, 0.2),
                                                                           (0.05, 0.02, 0.08))])
    assert fig7.rule(one, boots(one), THR)["status"] == "not testable"
    worse = Table([pt("none", 0.0, (0.0, 0.0, 0.0), (-0.03, -0.05, -0.01), p_f=0.001),
                   pt("high", 0.4, (0.1, 0.05, 0.2), (0.05, 0.02, 0.08))])
    v = fig7.rule(worse, boots(worse), THR)
    assert v["status"] == "differs" and "none at 25 inliers" in v["why"]
    assert fig7.slope(np.array([0.0, 1.0, 2.0]), np.array([1.0, 3.0, 5.0])) == pytest.approx(2.0)
    assert np.isnan(fig7.slope(np.array([1.0, 1.0]), np.array([0.0, 1.0])))


def test_auc_and_mid_high_precision():
    assert table3.label_auc(np.array([0, 0, 1, 1], bool), np.array([0.1, 0.2, 0.8, 0.9])) == 1.0
    assert table3.label_auc(np.array([0, 1, 0, 1], bool), np.array([0.1, 0.2, 0.3, 0.4])) == 0.75
    assert np.isnan(table3.label_auc(np.ones(3, bool), np.arange(3.0)))
    from dynlcd import metrics as M

    curve = M.pr_curve(np.array([0.9, 0.8, 0.7, 0.6]), np.array([1, 1, 0, 1], bool), np.ones(4, bool))
    assert 0.8 < table3.mid_high_precision(curve, 0.75) < 1.0        # 1 up to recall 0.5, then 0.75
    assert table3.mid_high_precision(curve, 1.0) < 0.5                 # beyond the reachable recall: 0


def test_dose_response_plot_draws_each_curve_at_the_measured_shares():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dynlcd import viz

    m = "AP"

    def pt(name, x, g):
        return {"point": name, "dynamic keypoints": x,
                **{f"{w} {k}, {m}": v for w in ("oracle", "fused", "oracle-all")
                   for k, v in (("gain", g), ("low", g - 0.01), ("high", g + 0.01))}}

    ax = viz.plot_dose_response([pt("b", 0.4, 0.1), pt("a", 0.0, 0.0)], m)
    assert len(ax.containers) == 3                                   # oracle, fused, every vehicle and person
    xs = sorted(round(float(v), 1) for v in ax.containers[1].lines[0].get_xdata())
    assert xs == [0.0, 40.0]                                         # percent, sorted by the share
    plt.close("all")


def _fake_town(seed, rng, better=(), n=160, thresholds=(25, 40, 60)):
    """A town result with every Table 3 row; rows in ``better`` find their true match far more often."""
    has = rng.random(n) < 0.6
    rows = {}
    for name in table3.ROWS:
        c = has & (rng.random(n) < (0.9 if name in better else 0.4))
        r = {"sim_s": rng.random(n) + c, "sim_c": c, "has": has, "r1": c & has, "rk": has}
        for t in thresholds:
            r[f"ver{t}_s"], r[f"ver{t}_c"], r[f"ver{t}_tier"] = rng.random(n) + c, c, np.ones(n, int)
        rows[name] = {k: np.asarray(v).tolist() for k, v in r.items()}
    return {"seed": seed, "frames": n + 60, "queries": n, "loop_queries": int(has.sum()), "extractor": "builtin",
            "rows": rows}


PAPER = {"Table 3, baseline AP (KITTI-360-00)": "0.895", "Table 3, fused AP (KITTI-360-00)": "0.945",
         "Table 3, a single cue raises precision and loses some recall": "both single cues",
         "Fig. 8, PR curves of the ablation": "fused steadier", "Sec. 3.2, headroom on KITTI-360-09": "96.8 %"}


def test_claims_of_a_hand_made_result_follow_the_rule():
    rng = np.random.default_rng(0)
    conf = table3.Table3Conf(test_seeds=(201, 202), n_boot=150)
    good = table3.assemble(conf, [_fake_town(s, rng, better=("fused", table3.ORACLE)) for s in (201, 202)])
    claims = {c["item"]: c for c in table3.verdicts(good, paper=PAPER)}
    rule = claims["Table 3: fusing both cues raises AP over the baseline (oracle-gated)"]
    assert rule["status"] == "reproduced" and "Holm p" in rule["ours"] and "fused - constant" in rule["ours"]
    assert claims["Table 3, baseline, AP"]["paper_value"] == "0.895" and "loop queries of 320" in \
        claims["Table 3, baseline, AP"]["ours"]
    assert {c["paper"] for c in claims.values()} == {"001"}
    nothing = table3.assemble(conf, [_fake_town(s, rng) for s in (201, 202)])
    rule = {c["item"]: c for c in table3.verdicts(nothing, paper=PAPER)}[
        "Table 3: fusing both cues raises AP over the baseline (oracle-gated)"]
    assert rule["status"] == "not reproducible here" and "oracle" in rule["why"]
    levels = {"kitti-like": nothing, "high-dynamic": good}
    side = table3.side_by_side(levels)
    assert side.where(row=table3.LABELS["baseline"])[0]["paper AP, KITTI-360-00"] == "0.895"
    text = table3.headline(levels)
    assert "**high-dynamic**" in text and "reproduced" in text and "not testable" in text
