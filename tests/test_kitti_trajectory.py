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
