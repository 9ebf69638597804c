"""The seed-001 baseline diagnosis and the regime bands of issue 29."""

import math

import pytest

from dynlcd.experiments import baseline_diagnosis as B


def test_regime_bands_are_the_ones_fixed_before_the_run():
    # written down before any regime preset was measured (issue 29); a change here is a change of the claim
    assert B.REGIME_BANDS["similarity_ap"][:2] == ("min", 0.85)
    assert B.REGIME_BANDS["top5"][:2] == ("min", 0.90)
    assert B.REGIME_BANDS["wrong_verified"][0] == "max" and B.REGIME_BANDS["wrong_verified"][2] == 0.02
    assert B.REGIME_BANDS["ground_roughness"] == ("ratio", 0.75, 1.3)
    assert B.REGIME_BANDS["spacing"] == ("ratio", 0.75, 1.3)
    assert B.REGIME_INLIERS == 25
    assert "08" not in B.REAL_SEQUENCES and "00" in B.REAL_SEQUENCES


def test_judge_each_kind_of_band():
    assert B.judge("similarity_ap", 0.85) and not B.judge("similarity_ap", 0.849)
    assert B.judge("top5", 0.95) and not B.judge("top5", 0.5)
    assert B.judge("wrong_verified", 0.02) and not B.judge("wrong_verified", 0.021)
    assert B.judge("ground_roughness", 0.065, 0.065) and not B.judge("ground_roughness", 0.01, 0.065)
    assert B.judge("ground_roughness", 0.065, None) is None
    assert B.judge("unrelated_inliers", (8, 14), (6, 16)) and not B.judge("unrelated_inliers", (12, 23), (6, 16))
    assert B.judge("unrelated_inliers", (8, 14), None) is None
    assert B.judge("reverse_share", 0.10, 0.16) and not B.judge("reverse_share", 0.77, 0.16)
    assert B.judge("similarity_ap", math.nan) is None
    with pytest.raises(ValueError, match="expected one of"):
        B.judge("ap", 0.9)
