"""dynlcd.experiments.kitti_trajectory: where the poses come from (real KITTI or the synthetic route)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dynlcd.experiments import kitti_trajectory as kt


def _conf(**kw):
    return dataclasses.replace(kt.confs["smoke"], **kw)


def test_auto_takes_the_real_poses_only_where_the_file_is(tmp_path):
    assert kt.poses_source(_conf(poses="auto", data_root=str(tmp_path))) == "synthetic"
    p = tmp_path / "kitti" / "odometry" / "dataset" / "poses"
    p.mkdir(parents=True)
    (p / "00.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    assert kt.poses_source(_conf(poses="auto", data_root=str(tmp_path))) == "kitti"
    assert kt.poses_source(_conf(poses="synthetic", data_root=str(tmp_path))) == "synthetic"
    assert kt.poses_source(_conf(poses="kitti", data_root=str(tmp_path))) == "kitti"


def test_unknown_source_is_refused():
    with pytest.raises(ValueError, match="poses: expected one of"):
        kt.poses_source(_conf(poses="kitti360"))


def test_real_source_without_the_file_names_it(tmp_path):
    with pytest.raises(FileNotFoundError, match="00.txt"):
        kt._poses_file(_conf(poses="kitti", data_root=str(tmp_path)), tmp_path / "cache")


def test_synthetic_poses_file_is_the_route_subsampled_and_reproducible(tmp_path):
    from data_synth.trajectory import every_metres, read_kitti_poses

    conf = _conf(poses="synthetic", frames=400, step=12.0)
    path, n, rate, idx = kt._poses_file(conf, tmp_path / "a")
    track = kt._synthetic_track(conf)
    full = track.kitti_poses()[:400]
    pick = every_metres(full, 12.0)
    assert n == len(pick) == len(idx) and list(idx) == list(pick)
    np.testing.assert_allclose(read_kitti_poses(path), full[pick], atol=1e-6)
    # the route is driven at the preset's speed: frames 12 m apart come at speed / 12 m per second
    speed = np.linalg.norm(np.diff(track.xy, axis=0), axis=1).sum() / (track.t[-1] - track.t[0])
    assert rate == pytest.approx(speed / 12.0, rel=0.05)
    again, *_ = kt._poses_file(conf, tmp_path / "b")
    assert again.read_bytes() == path.read_bytes()


def test_synthetic_route_revisits_in_the_driven_range():
    rv = kt.real_revisits(_conf(poses="synthetic"))
    assert rv["source"] == "synthetic"
    assert rv["truth"].has_loop.sum() > 50
    assert any(s["inside the driven range"] for s in rv["segments"])


def _result(fused_diff, poses="synthetic"):
    """A hand-made :func:`kt.main` result: the fields :func:`kt.claim` reads, three thresholds."""
    from dynlcd.experiments import Table, table3

    rows = []
    for t in (25, 40, 60):
        for who, (d, lo, hi) in (("oracle-moving+churn", (0.10, 0.05, 0.15)), ("fused", fused_diff)):
            sig = lo > 0 or hi < 0
            rows.append({"row": who, "metric": table3.verified(t), "diff": d, "low": lo, "high": hi,
                         "p": 0.001 if sig else 0.5, "significant": sig})
    conf = dataclasses.asdict(kt.confs["smoke"])
    return {"differences": Table(rows), "conf": {"thresholds": [25, 40, 60]}, "conf_trajectory": conf,
            "towns": [{"frames": 140, "loop_queries": 30, "extractor": "builtin"}], "real_frames": [0, 1699],
            "poses": poses}


PAPER = {"Table 3, baseline AP (KITTI-360-00)": 0.895, "Table 3, fused AP (KITTI-360-00)": 0.945}


def test_claim_status_is_table3s_family_rule_over_every_threshold():
    ok = kt.claim(_result((0.04, 0.01, 0.07)), paper=PAPER)
    assert ok["status"] == "reproduced" and ok["why"] == ""
    assert "0.895 -> 0.945" in ok["paper_value"] and "not KITTI's" in ok["data"]
    worse = kt.claim(_result((-0.05, -0.08, -0.02)), paper=PAPER)
    assert worse["status"] == "differs" and "significantly worse" in worse["why"]
    flat = kt.claim(_result((0.0, -0.01, 0.01)), paper=PAPER)
    assert flat["status"] == "differs" and "oracle gains" in flat["why"]


def test_claim_names_real_poses_only_when_they_were_driven():
    assert kt.describe_source(_result((0.0, -0.01, 0.01), poses="kitti")) == "real KITTI 00 poses"
    assert "synthetic" in kt.describe_source(_result((0.0, -0.01, 0.01)))
