"""dynlcd.experiments.synthetic_world: projection by hand, image statistics per group."""

from __future__ import annotations

import numpy as np

from dynlcd.experiments import synthetic_world as sw


def test_lidar_in_image_by_hand():
    P = np.array([[100.0, 0, 50, 0], [0, 100.0, 40, 0], [0, 0, 1, 0]])
    Tr = np.eye(4)[:3]  # velodyne = camera, for the arithmetic
    scan = np.array([[0.0, 0.0, 10.0, 0.5],    # centre: (50, 40), depth 10
                     [1.0, -0.5, 5.0, 0.5],    # (70, 30), depth 5
                     [0.0, 0.0, 0.5, 0.5],     # too close
                     [0.0, 0.0, -4.0, 0.5],    # behind
                     [100.0, 0.0, 10.0, 0.5]])  # right of the image
    uv, depth = sw.lidar_in_image(scan, P, Tr, (80, 100))
    np.testing.assert_allclose(uv, [[50, 40], [70, 30]])
    np.testing.assert_allclose(depth, [10, 5])


def test_image_stats_table_averages_per_group():
    flat = np.full((40, 60), 128, np.uint8)
    rng = np.random.default_rng(0)
    noisy = rng.integers(0, 256, (40, 60)).astype(np.uint8)
    t = sw.image_stats_table({"flat": [flat, flat], "noisy": [noisy], "none": []})
    assert t.column("images") == ["flat", "noisy"] and t.column("n") == [2, 1]
    flat_row, noisy_row = t
    assert flat_row["mean"] == 128 and flat_row["std"] == 0 and flat_row["gradient"] == 0 and flat_row["FAST"] == 0
    assert noisy_row["gradient"] > 100 and noisy_row["FAST"] > 0
