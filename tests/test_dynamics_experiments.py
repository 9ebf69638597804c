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


def _diffs(oracle, fused):
    rows = []
    for who, (d, lo, hi) in (("oracle-moving+churn", oracle), ("fused", fused)):
        rows.append({"row": who, "metric": "AP", "diff": d, "low": lo, "high": hi, "significant": lo > 0 or hi < 0})
    return Table(rows)


@pytest.mark.parametrize("oracle, fused, word", [
    ((0.10, 0.05, 0.15), (0.04, 0.01, 0.07), "reproduced"),
    ((0.10, 0.05, 0.15), (0.01, -0.02, 0.04), "no significant fused gain"),
    ((0.10, 0.05, 0.15), (-0.05, -0.08, -0.02), "significantly worse"),
    ((0.02, -0.01, 0.05), (0.04, 0.01, 0.07), "not testable"),
])
def test_verdict_rule_is_gated_by_the_oracle(oracle, fused, word):
    v = table3.verdicts(_diffs(oracle, fused))[0]
    assert word in v["verdict"]


def test_fig7_rule():
    m = "AP"

    def level(name, o, f):
        return {"level": name, f"oracle gain, {m}": o[0], f"oracle low, {m}": o[1], f"oracle high, {m}": o[2],
                f"fused gain, {m}": f[0], f"fused low, {m}": f[1], f"fused high, {m}": f[2]}

    grows = Table([level("low", (0.05, 0.01, 0.1), (0.01, -0.01, 0.03)), level("high", (0.1, 0.05, 0.2), (0.05, 0.02, 0.08))])
    assert fig7.verdict(grows, m)["status"] == "reproduced"
    flat = Table([level("low", (0.05, 0.01, 0.1), (0.06, 0.02, 0.1)), level("high", (0.1, 0.05, 0.2), (0.05, 0.02, 0.08))])
    assert fig7.verdict(flat, m)["status"] == "differs"
    none = Table([level("low", (0.0, -0.1, 0.1), (0.05, 0.02, 0.08))])
    assert fig7.verdict(none, m)["status"] == "not testable"


def test_auc_and_mid_high_precision():
    assert table3._auc(np.array([0, 0, 1, 1], bool), np.array([0.1, 0.2, 0.8, 0.9])) == 1.0
    assert table3._auc(np.array([0, 1, 0, 1], bool), np.array([0.1, 0.2, 0.3, 0.4])) == 0.75
    assert np.isnan(table3._auc(np.ones(3, bool), np.arange(3.0)))
    from dynlcd import metrics as M

    curve = M.pr_curve(np.array([0.9, 0.8, 0.7, 0.6]), np.array([1, 1, 0, 1], bool), np.ones(4, bool))
    assert 0.8 < table3.mid_high_precision(curve, 0.75) < 1.0        # 1 up to recall 0.5, then 0.75
    assert table3.mid_high_precision(curve, 1.0) < 0.5                 # beyond the reachable recall: 0
