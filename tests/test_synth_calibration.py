"""The kitti-like streets stay inside their calibration bands against real KITTI (small town, a few frames)."""

import numpy as np
import pytest

from dynlcd.experiments import calibration as C
from dynlcd.paths import data_root

ROOT = data_root(None)
needs_real = pytest.mark.skipif(ROOT is None, reason="real KITTI data folder not found")


def test_scan_stats_on_a_hand_made_scan():
    # road at z = -1.73 (8 x 8 m of returns 1 m apart), one 0.4 m cell with a return 1 m above it, one moving point
    g = np.array([(x, y, -1.73, 0.1) for x in range(-4, 4) for y in range(-4, 4)], np.float32)
    pts = np.r_[g, [[10.1, 0.1, -0.73, 0.2]]].astype(np.float32)
    lab = np.zeros(len(pts), np.uint32)
    lab[-1] = 254
    s = C.scan_stats(pts, lab)
    assert s["points"] == 65 and s["structure_cells"] == 1
    assert s["moving_share"] == pytest.approx(1 / 65)
    assert abs(C.road_height(pts) + 1.73) < 0.05
    with pytest.raises(ValueError, match="points"):
        C.scan_stats(np.zeros((3, 2)))


@needs_real
@pytest.mark.parametrize("preset", ["kitti-like", "kitti-loops"])
def test_kitti_like_inside_bands_small_town(preset):
    # kitti-loops: the regime preset (its own route, road relief and street-to-street variety) keeps the bands too
    synth = C.synthetic_samples(preset, 0, 4)
    real = C.real_samples(ROOT)
    table = C.compare({**synth, "false_verification": []}, {**real, "false_verification": []})
    judged = {r["statistic"]: r for r in table if r["inside"] != "not judged"}
    assert {"structure_cells", "range_median", "range_p90", "points", "sift_keypoints", "moving_share"} <= set(judged)
    out = {k: (r["synthetic_value"], r["real_value"], r["band"]) for k, r in judged.items() if r["inside"] != "in"}
    assert not out, f"outside their bands: {out}"
    # the 6 m clearance holds to the agents' bodies: the near end of the moving returns stays beyond it
    near = [s["moving_range_p5"] for s in synth["scans"] if np.isfinite(s["moving_range_p5"])]
    assert near and min(near) > 6.0, near
    # the real column is computed from the files, not typed in
    assert len(real["scans"]) == 6 and all(s["points"] > 100_000 for s in real["scans"])


def test_diagnostics_hand_made_rates_and_moving_share():
    scans = [{"seed": 0, "frame": k, "points": 100, "moving_share": v, "moving_range_median": d,
              "moving_range_p5": d - 1} for k, (v, d) in enumerate([(0.0, float("nan")), (0.02, 20.0), (0.2, 3.0)])]
    fv = [{"seed": 0, "inliers": n, "verified": n >= 25} for n in (30, 10, 12, 14)]
    real_fv = [{"inliers": n, "verified": False} for n in (6, 8)]
    d = {r["quantity"]: r for r in C.diagnostics({"scans": scans, "false_verification": fv},
                                                 {"scans": scans[:2], "false_verification": real_fv})}
    # pooled (0 + 2 + 20) / 300; without the largest scan (frame 2): 2 / 200
    assert d["moving share, pooled [bootstrap over scans]"]["synthetic"].startswith("7.33 %")
    assert "frame 2); 1.00 %" in d["moving share: the largest scan; pooled without it"]["synthetic"]
    assert d["median range of the moving returns (m), median over scans"]["synthetic"].startswith("11.5 (3.0–20.0, n=2)")
    # 1/4 with Wilson [0.0456, 0.6994]; 0/2 with [0, 0.6576]; Fisher's exact p = 1
    lo, hi = C._wilson(1, 4)
    assert abs(lo - 0.0456) < 1e-3 and abs(hi - 0.6994) < 1e-3
    assert d["false verification [Wilson 95 %]"]["synthetic"] == "1/4 = 25.00 % [4.56 %, 69.94 %]"
    assert d["false verification [Wilson 95 %]"]["real KITTI"] == "0/2 = 0.00 % [0.00 %, 65.76 %]"
    assert d["synthetic vs real false verification: Fisher's exact test"]["synthetic"] == "p = 1.00"
    assert d["RANSAC inliers of the unrelated pairs, median (range)"]["synthetic"] == "13 (10–30)"
    assert d["false verification, town 0"]["synthetic"].startswith("1/4")
    # 0/n's Wilson upper bound 1.96^2 / (n + 1.96^2) falls below 0.0456 from n = 81
    need = d["real unrelated pairs needed for 0/n to fall below the synthetic rate's lower bound"]["synthetic"]
    assert need.startswith("81 ")
    lo, hi = C._bootstrap_pooled(scans)
    assert 0 <= lo <= 22 / 300 <= hi <= 0.2


def test_scan_stats_moving_range():
    pts = np.array([[3.0, 4.0, -1.73, 0.0], [6.0, 8.0, -1.0, 0.0], [1.0, 0.0, -1.73, 0.0]], np.float32)
    s = C.scan_stats(pts, np.array([254, 252, 40], np.uint32))
    assert s["moving_range_median"] == pytest.approx(7.5) and s["moving_range_p5"] == pytest.approx(5.25)
    assert np.isnan(C.scan_stats(pts)["moving_range_median"])


def test_ground_roughness_of_a_plane_and_of_a_bumpy_one():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-20, 20, (2, 4000))
    keep = np.hypot(x, y) > 4.5
    x, y = x[keep], y[keep]
    flat = np.c_[x, y, -1.73 + 0.01 * x, np.zeros_like(x)]        # a tilted plane: no roughness
    assert C.ground_roughness(flat) < 1e-9
    bumpy = flat.copy()
    bumpy[:, 2] += rng.normal(0, 0.05, len(x))
    assert C.ground_roughness(bumpy) == pytest.approx(0.05, rel=0.15)
    assert np.isnan(C.ground_roughness(flat[:50]))
    assert "ground_roughness" in C.scan_stats(bumpy)
