"""dynlcd.viz.features: the plots draw what they are given and check shapes."""

from __future__ import annotations

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")

from dynlcd import viz  # noqa: E402


def test_plot_keypoints_and_matches():
    import matplotlib.pyplot as plt

    img = np.zeros((40, 120), np.uint8)
    kp = np.array([[10.0, 5.0], [50.0, 20.0], [100.0, 30.0]])
    ax = viz.plot_feature_keypoints(img, kp, np.array([0.1, 0.5, 0.9]))
    assert ax.collections[0].get_offsets().shape == (3, 2)
    m = np.array([[0, 1], [2, 0]])
    ax = viz.plot_feature_matches(img, img, kp, kp, m, np.array([True, False]))
    lines = ax.collections[0].get_segments()
    # wide images stack vertically: the second image is shifted down by its height
    np.testing.assert_allclose(lines[0], [[10, 5], [50, 60]])
    assert "50% inliers" in ax.get_title()
    ax = viz.plot_feature_matches(img, img, kp, kp, m, stack="horizontal")
    np.testing.assert_allclose(ax.collections[0].get_segments()[1], [[100, 30], [130, 5]])
    with pytest.raises(ValueError, match="inliers"):
        viz.plot_feature_matches(img, img, kp, kp, m, np.array([True]))
    with pytest.raises(ValueError, match="scores"):
        viz.plot_feature_keypoints(img, kp, np.zeros(2))
    ax = viz.plot_method_bars(["a", "b"], [0.5, 0.25])
    assert [t.get_text() for t in ax.texts] == ["0.50", "0.25"]
    plt.close("all")


def test_names_are_not_shadowed_by_another_area():
    from dynlcd.viz import features

    for name in features.__all__:
        assert getattr(viz, name) is getattr(features, name), f"viz.{name} is not dynlcd.viz.features.{name}"
