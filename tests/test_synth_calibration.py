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
def test_kitti_like_inside_bands_small_town():
    synth = C.synthetic_samples("kitti-like", 0, 4)
    real = C.real_samples(ROOT)
    table = C.compare({**synth, "false_verification": []}, {**real, "false_verification": []})
    judged = {r["statistic"]: r for r in table if r["inside"] != "not judged"}
    assert {"structure_cells", "range_median", "range_p90", "points", "sift_keypoints", "moving_share"} <= set(judged)
    out = {k: (r["synthetic_value"], r["real_value"], r["band"]) for k, r in judged.items() if r["inside"] != "in"}
    assert not out, f"outside their bands: {out}"
    # the real column is computed from the files, not typed in
    assert len(real["scans"]) == 6 and all(s["points"] > 100_000 for s in real["scans"])
