"""data_synth: configs, presets, output layout, determinism, cache, CLI, errors."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import pytest

import data_synth
from data_synth import presets
from data_synth.build import config_hash, generate, plan
from data_synth.cli import main as cli_main
from data_synth.writer import read_calib

# A small, fast configuration: few frames, small images, a coarse LiDAR.
SMALL = {"frames": 3, "camera.width": 160, "camera.height": 48, "camera.fx": 92.8, "camera.fy": 92.8,
         "camera.cx": 78.4, "camera.cy": 23.9, "lidar.azimuth_resolution": 1.0, "dynamic_ratio": 0.1}


def small(name="town-loop", **kw):
    return presets.get(name, **{**SMALL, **kw})


def digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth") / "ds"
    return generate(small(seed=5), root)


def test_presets_names_and_overrides():
    assert presets.names() == ["town-loop", "kitti-like", "high-dynamic", "kitti-loops", "high-dynamic-loops",
                              "kitti-trajectory", "multi-traversal", "corridor"]
    cfg = presets.get("town-loop", seed=3, frames=10, **{"camera.width": 320}, lidar={"beams": 32})
    assert (cfg.seed, cfg.frames, cfg.camera.width, cfg.lidar.beams) == (3, 10, 320, 32)
    assert presets.get("multi-traversal", traversals=3).conditions[2].name == "winter-snow"


def test_presets_are_frozen_and_get_leaves_them_alone():
    import dataclasses

    before = presets.PRESETS["town-loop"]
    cfg = presets.get("town-loop", seed=4, **{"camera.width": 320})
    assert presets.PRESETS["town-loop"] == before and before.camera.width != 320 and cfg.camera.width == 320
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 5  # type: ignore[misc]
    assert presets.get("kitti-loops").world.ground_relief == 0.2 and presets.PRESETS["kitti-like"].world.ground_relief == 0


@pytest.mark.parametrize("kw, word", [
    ({"dynamic_ratio": -0.1}, "dynamic_ratio"),
    ({"frames": 0}, "frames"),
    ({"seed": -1}, "seed"),
    ({"step": 0}, "step"),
    ({"camera.width": 0}, "camera.width"),
    ({"lidar.fov_down": 5.0}, "lidar.fov_down"),
    ({"appearance.season": "monsoon"}, "appearance.season"),
    ({"bogus": 1}, "bogus"),
    ({"camera.bogus": 1}, "unknown synthetic-world camera setting(s) ['bogus']"),
    ({"traversals": 2}, "traversals"),
])
def test_impossible_parameters_name_the_parameter(kw, word):
    with pytest.raises(ValueError, match=re.escape(word)):
        presets.get("town-loop", **kw)


def test_unknown_preset_and_missing_poses():
    with pytest.raises(ValueError, match="unknown synthetic-world preset 'nope'"):
        presets.get("nope")
    with pytest.raises(ValueError, match="poses_path"):
        presets.get("kitti-trajectory")


def test_too_many_frames_for_the_route():
    with pytest.raises(ValueError, match="frames=100000"):
        plan(presets.get("town-loop", frames=100000, dynamic_ratio=0.0))


def test_layout_is_readable_with_plain_numpy(dataset):
    seq = dataset / "sequences" / "00"
    meta = json.loads((dataset / "meta.json").read_text())
    assert meta["version"] == data_synth.__version__ and meta["seed"] == 5
    assert meta["config"]["frames"] == 3
    import cv2

    for i in range(3):
        pts = np.fromfile(seq / "velodyne" / f"{i:06d}.bin", dtype=np.float32).reshape(-1, 4)
        lab = np.fromfile(seq / "labels" / f"{i:06d}.label", dtype=np.uint32)
        tim = np.fromfile(seq / "velodyne_time" / f"{i:06d}.bin", dtype=np.float32)
        assert len(pts) == len(lab) == len(tim) > 1000
        r = np.linalg.norm(pts[:, :3], axis=1)
        assert r.min() >= 1.9 and r.max() <= 80.5
        assert 0 <= pts[:, 3].min() and pts[:, 3].max() <= 1
        assert np.abs(tim).max() <= 0.05 + 1e-6
        sem = lab & 0xFFFF
        assert set(np.unique(sem)) <= set(meta["labels"].values())
        assert {40, 50}.issubset(set(np.unique(sem)))
        g = cv2.imread(str(seq / "image_0" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        c = cv2.imread(str(seq / "image_2" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        m = cv2.imread(str(seq / "dynamic_0" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        assert g.shape == (48, 160) and g.dtype == np.uint8 and c.shape == (48, 160, 3)
        assert m.shape == (48, 160) and set(np.unique(m)) <= {0, 255}
        assert g.std() > 10  # textured, not flat
    calib = read_calib(seq / "calib.txt")
    assert set(calib) == {"P0", "P1", "P2", "P3", "Tr"}
    np.testing.assert_allclose(calib["P0"][:, :3], [[92.8, 0, 78.4], [0, 92.8, 23.9], [0, 0, 1]])
    np.testing.assert_allclose(calib["Tr"][:3, :3] @ calib["Tr"][:3, :3].T, np.eye(3), atol=1e-12)
    times = np.loadtxt(seq / "times.txt")
    np.testing.assert_allclose(times, [0.0, 0.1, 0.2])
    poses = np.loadtxt(dataset / "poses" / "00.txt").reshape(-1, 3, 4)
    assert poses.shape == (3, 3, 4)
    np.testing.assert_allclose(poses[0], np.eye(4)[:3], atol=1e-9)
    # About 1 m per frame, forward along the camera z axis (KITTI convention).
    assert 0.6 < poses[1, 2, 3] < 1.4 and abs(poses[1, 0, 3]) < 0.3


def test_same_config_and_seed_give_identical_bytes(dataset, tmp_path):
    again = generate(small(seed=5), tmp_path / "again")
    assert digest(again) == digest(dataset)


def test_parallel_workers_give_the_same_bytes(tmp_path):
    cfg = small(seed=8, frames=16, **{"camera.width": 64, "camera.height": 20, "lidar.azimuth_resolution": 2.0})
    a = generate(cfg, tmp_path / "one", workers=1)
    b = generate(cfg, tmp_path / "two", workers=2)
    assert digest(a) == digest(b)


def test_different_seeds_give_different_towns():
    a, b = plan(small(seed=1, dynamic_ratio=0.0))[0], plan(small(seed=2, dynamic_ratio=0.0))[0]
    assert len(a.world.prims) != len(b.world.prims) or not np.allclose(a.world.prims.center, b.world.prims.center)
    assert config_hash(small(seed=1)) != config_hash(small(seed=2))


def test_existing_folder_refused_unless_overwrite(dataset):
    with pytest.raises(FileExistsError, match="overwrite"):
        generate(small(seed=5), dataset)


def test_interrupted_run_leaves_nothing(tmp_path, monkeypatch):
    import data_synth.build as build

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(build, "render_sequence", boom)
    with pytest.raises(KeyboardInterrupt):
        generate(small(seed=6), tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_cache_reuses_a_complete_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("DATA_SYNTH_CACHE", str(tmp_path))
    cfg = small(seed=7, frames=1)
    p1 = generate(cfg)
    assert p1.parent == tmp_path and config_hash(cfg) in p1.name
    stamp = (p1 / "meta.json").stat().st_mtime_ns
    p2 = generate(small(seed=7, frames=1))
    assert p2 == p1 and (p2 / "meta.json").stat().st_mtime_ns == stamp
    assert generate(small(seed=7, frames=2)) != p1


def test_cli_generate_and_errors(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["generate", "--preset", "town-loop", "--out", str(out), "--seed", "3", "--frames", "1",
            "--dynamic-ratio", "0", "--no-progress", "--set", "camera.width=64", "--set", "camera.height=20",
            "--set", "lidar.azimuth_resolution=2.0"]
    assert cli_main(args) == 0
    assert (out / "meta.json").is_file()
    assert cli_main(args) == 1
    assert "exists" in capsys.readouterr().err
    assert cli_main(args + ["--overwrite"]) == 0
    assert cli_main(["generate", "--preset", "nope", "--out", str(tmp_path / "x")]) == 1
    assert cli_main(["generate", "--preset", "town-loop", "--dynamic-ratio", "-1", "--out", str(tmp_path / "x")]) == 1
    assert "dynamic_ratio" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_town_loop_route_revisits_with_reverse():
    sp = plan(presets.get("town-loop", dynamic_ratio=0.0, parked_share=0.0))[0]
    xy = sp.track.xy
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert steps.sum() >= 1000 and 0.9 < steps.mean() < 1.1
    fwd = sp.track.T_w_cam[:, :2, 2]
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    i = np.arange(len(xy))
    loop = (d <= 4.0) & (i[:, None] - i[None] > 50)
    same = loop & (np.einsum("ik,jk->ij", fwd, fwd) > 0.5)
    rev = loop & (np.einsum("ik,jk->ij", fwd, fwd) < -0.5)
    assert same.any(1).sum() > 50 and rev.any(1).sum() > 50
    # Several separate revisit episodes; the first comes before frame 300.
    has = loop.any(1)
    assert np.flatnonzero(has)[0] < 300
    assert (np.diff(has.astype(int)) == 1).sum() >= 3


def test_town_nested_route_revisits_in_the_direction_first_driven():
    # KITTI 00 revisits 5 of its 791 loop queries in reverse; the town-nested route none, with several episodes
    for seed in (0, 201):
        sp = plan(presets.get("kitti-loops", seed=seed, dynamic_ratio=0.0, parked_share=0.0))[0]
        xy = sp.track.xy
        steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        assert steps.sum() >= 1200 and 0.9 < steps.mean() < 1.1
        fwd = sp.track.T_w_cam[:, :2, 2]
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        i = np.arange(len(xy))
        loop = (d <= 4.0) & (i[:, None] - i[None] > 50)
        cos = np.einsum("ik,jk->ij", fwd, fwd)
        assert not (loop & (cos < -0.5)).any()                 # no reverse revisit
        has = loop.any(1)
        assert has.sum() > 250 and (np.diff(has.astype(int)) == 1).sum() >= 3
    # the town itself does not depend on the route
    a = plan(presets.get("kitti-like", seed=3, frames=5, dynamic_ratio=0.0, parked_share=0.0))[0].world
    b = plan(presets.get("kitti-like", seed=3, frames=5, dynamic_ratio=0.0, parked_share=0.0, route="town-nested"))[0].world
    assert np.array_equal(a.prims.center, b.prims.center) and np.array_equal(a.ground.code, b.ground.code)


def test_streets_differ_in_the_regime_presets_and_not_elsewhere():
    import dataclasses

    from data_synth.config import WorldConfig
    from data_synth.town import BAY_PITCH, build_town

    def town(**kw):
        return build_town(WorldConfig(**kw), np.random.default_rng(5), 5)

    plain, varied = town(), town(sidewalk_spread=0.4, bay_jitter=0.5, bay_offset=0.25)
    # off (the default): the old 6.5 m grid, both sides of a street at the same bays, one kerb offset
    xs = plain[0].info["xs"]
    side = sorted(sl.y for sl in plain[2] if abs(sl.x - (xs[1] + 5.7 - 1.1)) < 1e-9)
    gaps = np.diff(side)
    assert np.allclose(gaps[gaps < 10], BAY_PITCH)
    # on: bays 6.0-7.0 m apart (no fixed period), each side its own, cars 0-0.25 m off the lane's centre
    xs = varied[0].info["xs"]
    east = sorted((sl.y, sl.x) for sl in varied[2] if abs(sl.x - (xs[1] + 4.6)) < 0.3)
    west = sorted((sl.y, sl.x) for sl in varied[2] if abs(sl.x - (xs[1] - 4.6)) < 0.3)
    g = np.diff([y for y, _ in east])
    g = g[g < 10]
    assert len(g) > 20 and g.min() >= 6.0 - 1e-9 and g.max() <= 7.0 + 1e-9 and g.std() > 0.2
    assert not np.allclose([y for y, _ in east][:5], [y for y, _ in west][:5])
    off = np.abs([x - (xs[1] + 4.6) for _, x in east])
    assert off.max() <= 0.25 + 1e-9 and off.std() > 0.05
    # sidewalks: the lots (terrain or building fronts) start at different depths behind the kerb
    assert not np.array_equal(plain[0].ground.code, varied[0].ground.code)
    # the regime presets have it, the calibrated kitti-like streets and the default town do not
    w = presets.get("kitti-loops").world
    assert (w.sidewalk_spread, w.bay_jitter, w.bay_offset) == (0.4, 0.5, 0.25)
    for name in ("kitti-like", "town-loop", "high-dynamic"):
        w = presets.get(name).world
        assert (w.sidewalk_spread, w.bay_jitter, w.bay_offset) == (0.0, 0.0, 0.0), name
    # a sidewalk too wide for the smallest block is refused, naming the field
    with pytest.raises(ValueError, match="block_min"):
        dataclasses.replace(WorldConfig(), sidewalk_width=8.0, sidewalk_spread=0.9).validate()


def test_ground_relief_is_world_fixed_bounded_and_off_by_default():
    from data_synth.raycast import ground_relief
    from dynlcd.experiments.calibration import ground_roughness

    x, y = np.meshgrid(np.linspace(0, 60, 121), np.linspace(0, 60, 121))
    h = ground_relief(x, y, 0.2, 3.0, 7)
    assert np.abs(h).max() <= 0.2 and h.std() > 0.02
    assert np.array_equal(h, ground_relief(x, y, 0.2, 3.0, 7))          # the same place, the same bump
    assert not np.array_equal(h, ground_relief(x, y, 0.2, 3.0, 8))
    assert "ground_relief" not in plan(small(frames=2))[0].world.info   # off unless asked for
    flat = small(frames=3, dynamic_ratio=0.0, parked_share=0.0, **{"lidar.range_noise": 0.0})
    rough = small(frames=3, dynamic_ratio=0.0, parked_share=0.0, **{"lidar.range_noise": 0.0,
                                                                    "world.ground_relief": 0.2})
    from data_synth.build import STREAM, rng_for
    from data_synth.render import Renderer
    from data_synth.sensors import velo_to_cam

    out = []
    for cfg in (flat, rough):
        sp = plan(cfg)[0]
        r = Renderer(sp.world, sp.agents, cfg.camera, cfg.lidar, sp.appearance)
        T = sp.track.T_w_cam[1] @ velo_to_cam(cfg.camera.height_m, cfg.lidar.height_m)
        pts = r.lidar(T, float(sp.track.t[1]), float(sp.track.ground_z[1]), rng=rng_for(cfg.seed, STREAM["lidar"], 0, 1)).points
        out.append(ground_roughness(pts))
    assert out[1] > out[0] + 0.02, out
    with pytest.raises(ValueError, match="ground_relief"):
        small(**{"world.ground_relief": 2.0})


def test_semi_static_parked_cars_change_between_visits():
    sp = plan(presets.get("town-loop", dynamic_ratio=0.0, parked_change=0.5))[0]
    p = sp.world.prims
    changing = np.isfinite(p.t_on) | np.isfinite(p.t_off)
    assert changing.any() and (p.label[changing] == 10).all()
    xy, t = sp.track.xy, sp.track.t
    seen_both = 0
    for ev in sp.events:
        d = np.hypot(xy[:, 0] - ev["x"], xy[:, 1] - ev["y"])
        before = (d < 20) & (t < ev["t"])
        after = (d < 20) & (t > ev["t"])
        assert d[np.argmin(np.abs(t - ev["t"]))] > 70   # never changes in view
        seen_both += bool(before.any() and after.any())
    assert seen_both >= 10


def test_multi_traversal_frames_aligned_by_place():
    cfg = presets.get("multi-traversal", frames=40, traversals=3, dynamic_ratio=0.0)
    plans = plan(cfg)
    assert [p.number for p in plans] == [0, 1, 2]
    assert [p.appearance.name for p in plans] == ["summer-day", "night", "winter-snow"]
    for p in plans[1:]:
        assert np.linalg.norm(p.track.xy - plans[0].track.xy, axis=1).max() < 1.0


def test_kitti_trajectory_reproduces_the_poses(tmp_path):
    # A made-up KITTI poses file: an S-curve with a climb, camera frame (x right, y down, z forward).
    n = 60
    s = np.arange(n) * 1.0
    x = 8 * np.sin(s / 20)
    yaw = np.arctan2(np.gradient(x), 1.0)
    P = np.zeros((n, 3, 4))
    for k in range(n):
        c, si = np.cos(yaw[k]), np.sin(yaw[k])
        P[k, :, :3] = [[c, 0, si], [0, 1, 0], [-si, 0, c]]
        P[k, :, 3] = [x[k], -0.02 * s[k], s[k]]
    P[:, :, :3] = P[:, :, :3] @ P[0, :, :3].T
    path = tmp_path / "07.txt"
    np.savetxt(path, P.reshape(n, 12))
    cfg = presets.get("kitti-trajectory", poses_path=str(path), frames=50, poses_start=5, dynamic_ratio=0.0,
                      **{k: v for k, v in SMALL.items() if k not in ("frames", "dynamic_ratio")})
    sp = plan(cfg)[0]
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3] = P
    expect = np.linalg.inv(T[5])[None] @ T[5:55]
    np.testing.assert_allclose(sp.track.kitti_poses(), expect, atol=1e-9)
    assert len(sp.world.prims) > 10


def test_corridor_plan_has_walls_and_reversal():
    sp = plan(presets.get("corridor", frames=300, dynamic_ratio=0.0))[0]
    assert sp.world.indoor and (sp.world.prims.label == 50).sum() >= 9
    fwd = sp.track.T_w_cam[:, :2, 2]
    assert np.abs(np.diff(sp.track.s)).mean() == pytest.approx(0.5, rel=0.2)
    assert fwd.shape == (300, 2)


def test_kitti_trajectory_on_real_kitti_poses(shared_data, tmp_path):
    poses = shared_data / "kitti" / "odometry" / "dataset" / "poses" / "00.txt"
    if not poses.is_file():
        pytest.skip(f"{poses} not found")
    cfg = presets.get("kitti-trajectory", poses_path=str(poses), **{**SMALL, "frames": 2})
    root = generate(cfg, tmp_path / "k00")
    written = np.loadtxt(root / "poses" / "00.txt")
    np.testing.assert_allclose(written, np.loadtxt(poses)[:2], atol=1e-8)
    assert json.loads((root / "meta.json").read_text())["config"]["route"] == "kitti-trajectory"


def test_every_metres_and_write_kitti_poses_roundtrip(tmp_path):
    from data_synth.trajectory import every_metres, read_kitti_poses, write_kitti_poses

    T = np.tile(np.eye(4), (11, 1, 1))
    T[:, 2, 3] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10]  # 1 m a frame, straight ahead (camera z)
    np.testing.assert_array_equal(every_metres(T, 4.0), [0, 4, 8])
    np.testing.assert_array_equal(every_metres(T, 2.5), [0, 3, 5, 8])  # first pose at or beyond 2.5, 5, 7.5
    T[:, 1, 3] = 100.0 * np.arange(11)  # camera y (down) is not driven distance
    np.testing.assert_array_equal(every_metres(T, 4.0), [0, 4, 8])
    np.testing.assert_array_equal(every_metres(T[:1], 4.0), [0])
    with pytest.raises(ValueError, match="step"):
        every_metres(T, 0.0)
    with pytest.raises(ValueError, match="poses_cam"):
        every_metres(T[:, :3], 1.0)
    path = write_kitti_poses(tmp_path / "p.txt", T[[0, 4, 8]])
    np.testing.assert_allclose(read_kitti_poses(path), T[[0, 4, 8]], atol=1e-6)
    assert [p.name for p in tmp_path.iterdir()] == ["p.txt"]


def test_config_hash_reads_a_poses_file_given_with_a_tilde(tmp_path, monkeypatch):
    from data_synth.build import config_hash
    from data_synth.trajectory import write_kitti_poses

    monkeypatch.setenv("HOME", str(tmp_path))
    T = np.tile(np.eye(4), (3, 1, 1))
    write_kitti_poses(tmp_path / "p.txt", T)
    a = config_hash(presets.get("kitti-trajectory", poses_path="~/p.txt", frames=3))
    T[1, 2, 3] = 5.0
    write_kitti_poses(tmp_path / "p.txt", T)
    assert config_hash(presets.get("kitti-trajectory", poses_path="~/p.txt", frames=3)) != a
