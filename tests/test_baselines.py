import dataclasses

import numpy as np
import pytest

from dynlcd.baselines import scans_of
from dynlcd.baselines.m2dp import M2DPBaseline, M2DPConfig, m2dp_descriptor
from dynlcd.baselines.mapclosures import MapClosuresBaseline, MapClosuresBaselineConfig
from dynlcd.baselines.scancontext import (
    ScanContext,
    ScanContextConfig,
    column_shift_distance,
    ring_key,
    scan_context,
)
from dynlcd.groundtruth import loop_pairs
from dynlcd.metrics import per_query, summary


def _world(seed=0, n_per_lap=40, laps=2, radius=25.0):
    """Boxes of random size in a 160 m square; a circle driven twice (second lap 0.4 m wider)."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform(-80, 80, (220, 2))
    size = rng.uniform(0.5, 3.0, (220, 2))
    height = rng.uniform(0.5, 4.0, 220)
    pts = []
    for c, s, h in zip(centres, size, height, strict=True):
        u = rng.uniform(-0.5, 0.5, (120, 2)) * s
        z = rng.uniform(-1.7, h, 120)
        pts.append(np.c_[c + u, z])
    world = np.concatenate(pts)
    th = np.tile(np.linspace(0, 2 * np.pi, n_per_lap, endpoint=False), laps)
    r = radius + 0.4 * np.repeat(np.arange(laps), n_per_lap)
    yaw = th + np.pi / 2
    T = np.tile(np.eye(4), (len(th), 1, 1))
    T[:, 0, 3], T[:, 1, 3] = r * np.cos(th), r * np.sin(th)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = np.cos(yaw), -np.sin(yaw), np.sin(yaw), np.cos(yaw)
    scans = []
    for Ti in T:
        local = (world[:, :2] - Ti[:2, 3]) @ Ti[:2, :2]
        keep = np.linalg.norm(local, axis=1) < 50
        scans.append(np.c_[local[keep], world[keep, 2], np.full(keep.sum(), 0.3)].astype(np.float32))
    return scans, T


@pytest.fixture(scope="module")
def world():
    return _world()


def _ap(cands, T, gap):
    truth = loop_pairs(T[:, :3, 3], radius=4.0, min_gap=gap)
    s, c, h = per_query(cands.indices[:, 0], cands.scores[:, 0], truth)
    return summary(s, c, h)


def test_scan_context_hand_computed_bins():
    cfg = ScanContextConfig(n_rings=4, n_sectors=4, max_range=8.0, lidar_height=1.0)
    # (x, y, z): ring = r / 2, sector = angle / 90 deg
    pts = np.array([[1.0, 0.1, 0.5], [1.0, 0.1, 1.5], [-0.1, 5.0, 0.0], [-7.0, -0.1, -3.0], [9.0, 0, 0]])
    sc = scan_context(pts, cfg)
    expect = np.zeros((4, 4))
    expect[0, 0] = 2.5  # max of z + 1 = 1.5 and 2.5
    expect[2, 1] = 1.0
    expect[3, 2] = 0.0  # below the ground offset: clipped to 0 (still empty)
    np.testing.assert_allclose(sc, expect)
    np.testing.assert_allclose(ring_key(sc), [0.25, 0, 0.25, 0])


def test_column_shift_recovers_a_yaw_rotation(world):
    scans, _ = world
    cfg = ScanContextConfig()
    a = scans[3]
    k = 13  # sectors
    yaw = 2 * np.pi * k / cfg.n_sectors
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    b = a.copy()
    b[:, :2] = a[:, :2] @ R.T
    sa, sb = scan_context(a, cfg), scan_context(b, cfg)
    d, shift = column_shift_distance(sa, sb[None])
    assert d[0] < 0.05
    assert shift[0] == k
    np.testing.assert_allclose(ring_key(sa), ring_key(sb), atol=0.05)
    d_other, _ = column_shift_distance(sa, scan_context(scans[20], cfg)[None])
    assert d_other[0] > d[0] + 0.1


def test_scan_context_retrieval_finds_the_second_lap(world):
    scans, T = world
    c = ScanContext(ScanContextConfig(k=5, exclusion=15)).retrieve(scans)
    assert c.indices.shape == (80, 5)
    assert np.all(c.indices[:16] == -1)
    for i, row in enumerate(c.indices):
        assert np.all(row[row >= 0] < i - 15)
    assert _ap(c, T, 15)["average_precision"] > 0.8


def test_m2dp_matches_the_package_up_to_sign(world):
    from m2dp import M2DP

    scan = world[0][0]
    ours = m2dp_descriptor(scan, M2DPConfig(max_points=10**9))
    ref, _ = M2DP(scan[:, :3].astype(np.float64))
    assert ours.shape == (192,)
    assert min(np.abs(ours - ref).max(), np.abs(ours + ref).max()) < 1e-12
    u = ours[:64]
    assert u[np.argmax(np.abs(u))] > 0


def test_m2dp_is_rotation_invariant(world):
    scan = world[0][5]
    yaw = 1.0
    R = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    rot = scan.copy()
    rot[:, :2] = scan[:, :2] @ R.T
    cfg = M2DPConfig(max_points=10**9)
    a, b = m2dp_descriptor(scan, cfg), m2dp_descriptor(rot, cfg)
    assert abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)) > 0.99


def test_m2dp_retrieval_runs_with_the_shared_interface():
    scans, T = _world(n_per_lap=20)
    c = M2DPBaseline(M2DPConfig(k=5, exclusion=8, max_points=2000)).retrieve(scans)
    assert c.indices.shape == (40, 5)
    for i, row in enumerate(c.indices):
        assert np.all(row[row >= 0] < i - 8)
    m = _ap(c, T, 8)
    assert m["n_loops"] > 15 and np.isfinite(m["average_precision"])


class _RecordingMapClosures:
    """Stands in for ``map_closures.MapClosures``: records every map it is given, returns set closures."""

    calls: list = []

    def __init__(self, config=None):
        self.config = config

    def get_closures(self, map_id, points):
        from types import SimpleNamespace

        type(self).calls.append((int(map_id), np.array(points, dtype=np.float64)))
        # map m >= 4 closes with every map up to m - 4, with 2, 5, 6 or 11 inliers (5 is not kept: "more than 5")
        return [SimpleNamespace(source_id=r, target_id=map_id, number_of_inliers=[2, 5, 6, 11][r % 4],
                                pose=np.eye(4)) for r in range(max(0, map_id - 3))]

    def get_density_map_from_id(self, map_id):
        return np.zeros((2, 2))

    def get_ground_alignment_from_id(self, map_id):
        return np.eye(4)


def _upstream_pipeline_run(monkeypatch, scans, T, max_range):
    """The package's own ``MapClosurePipeline`` with its odometry replaced by the poses ``T`` (T[0] = I)."""
    import sys
    from types import ModuleType, SimpleNamespace

    import map_closures.map_closures
    from map_closures.voxel_map import VoxelMap

    class Odometry:  # KISS-ICP as the pipeline uses it: the range-cropped frame and the frame's pose
        def __init__(self, config):
            self.k, self.last_pose, self.local_map = 0, np.eye(4), SimpleNamespace(point_cloud=lambda: None)

        def register_frame(self, frame, timestamps):
            r = np.linalg.norm(frame, axis=1)
            self.last_pose, self.k = T[self.k], self.k + 1
            return frame[(r > 0) & (r < max_range)], None

    kiss = ModuleType("kiss_icp")
    kiss_config, kiss_main = ModuleType("kiss_icp.config"), ModuleType("kiss_icp.kiss_icp")
    kiss_config.KISSConfig = lambda: SimpleNamespace(mapping=SimpleNamespace(), data=SimpleNamespace())
    kiss_main.KissICP = Odometry
    for name, mod in (("kiss_icp", kiss), ("kiss_icp.config", kiss_config), ("kiss_icp.kiss_icp", kiss_main)):
        monkeypatch.setitem(sys.modules, name, mod)
    monkeypatch.setattr(map_closures.map_closures, "MapClosures", _RecordingMapClosures)
    monkeypatch.delitem(sys.modules, "map_closures.pipeline", raising=False)
    from map_closures.pipeline import MapClosurePipeline

    class Data(list):
        sequence_id = "test"

        def __getitem__(self, i):
            return np.asarray(scans[i], np.float64)[:, :3], None

    data = Data(scans)
    pipe = MapClosurePipeline.__new__(MapClosurePipeline)
    pipe.__init__(data, None, ".")
    # the pipeline ties the map extent, the voxel map's reach and the scan crop to KISS-ICP's max_range
    pipe._map_range = max_range
    pipe.voxel_local_map = VoxelMap(pipe.closure_config.density_map_resolution, max_range)
    _RecordingMapClosures.calls = []
    pipe._run_pipeline()
    return pipe, list(_RecordingMapClosures.calls)


def test_local_maps_and_closures_are_the_package_pipelines(world, monkeypatch):
    import map_closures.map_closures

    scans, T = world
    T = np.linalg.inv(T[0]) @ T  # the odometry's frame: the first pose is the identity
    R = 30.0
    upstream, up_calls = _upstream_pipeline_run(monkeypatch, scans, T, R)
    cfg = MapClosuresBaselineConfig(map_range=R, max_range=R)
    _RecordingMapClosures.calls = []
    maps, kept = MapClosuresBaseline(cfg).closures(scans, poses_lidar=T)
    ours = list(_RecordingMapClosures.calls)
    assert len(maps) == len(up_calls) >= 8
    # the same local maps, point for point (the package's voxel map, fed the same frames)
    for (uid, upts), (oid, opts), lm in zip(up_calls, ours, maps, strict=True):
        assert uid == oid == lm.id and np.array_equal(opts, lm.points)
        np.testing.assert_array_equal(upts[np.lexsort(upts.T)], opts[np.lexsort(opts.T)])
    # frame ranges: upstream's [start, end + 1) repeats each closing scan as the next map's origin
    ranges = upstream.data.local_maps_scan_index_range
    assert [lm.frames[-1] + 1 for lm in maps] == [b for _, b in ranges]
    assert [lm.frames[0] for lm in maps[1:]] == [a + 1 for a, _ in ranges[1:]]
    assert all(np.array_equal(lm.origin, T[ranges[m][0]]) for m, lm in enumerate(maps))
    # the pipeline's filter: more than inliers_threshold (5) inliers
    up = [(int(c[0]), int(c[1])) for c in upstream.data.closures]
    assert [(c.reference, c.query) for c in kept] == up and len(up) > 0
    assert all(c.inliers > 5 for c in kept)
    # carried over: a later map holds points of the frames before its own, within max_range
    assert np.setdiff1d(maps[3].members, maps[3].frames).size > 0
    fresh, _ = MapClosuresBaseline(dataclasses.replace(cfg, carry_over=False)).closures(scans, poses_lidar=T)
    assert all(np.array_equal(f.frames, m.frames) for f, m in zip(fresh, maps, strict=True))
    assert sum(len(f.points) for f in fresh[1:]) < sum(len(m.points) for m in maps[1:])
    assert all(np.array_equal(f.members, f.frames) for f in fresh)
    assert map_closures.map_closures.MapClosures is _RecordingMapClosures


def test_inliers_threshold_filters_closures(world, monkeypatch):
    import map_closures.map_closures

    scans, T = world
    monkeypatch.setattr(map_closures.map_closures, "MapClosures", _RecordingMapClosures)
    base = MapClosuresBaselineConfig(map_range=30.0, max_range=30.0)
    counts = {}
    for thr in (0, 5, 10):
        _, kept = MapClosuresBaseline(dataclasses.replace(base, inliers_threshold=thr)).closures(scans, poses_lidar=T)
        counts[thr] = len(kept)
        assert all(c.inliers > thr for c in kept)
    assert counts[0] > counts[5] > counts[10] > 0


def test_mapclosures_finds_the_second_lap_and_respects_exclusion(world):
    scans, T = world
    # 10 m maps carrying over 50 m (the toy world is a 160 m loop; the pipeline's 100 m would be one lap a map)
    cfg = MapClosuresBaselineConfig(k=5, exclusion=15, map_range=10.0, max_range=50.0)
    c = MapClosuresBaseline(cfg).retrieve(scans_of(scans), poses_lidar=T)
    assert c.indices.shape == (80, 5)
    for i, row in enumerate(c.indices):
        assert np.all(row[row >= 0] < i - 15)
    got = c.indices[:, 0] >= 0
    assert got[45:].mean() > 0.4 and not got[:30].any()  # the second lap finds the first
    assert _ap(c, T, 15)["average_precision"] > 0.5
    with pytest.raises(ValueError, match="poses_lidar"):
        MapClosuresBaseline().retrieve(scans, poses_lidar=T[:3])


def test_local_maps_of_the_real_08_pair_keep_up_to_20_points_a_voxel(shared_data):
    from map_closures.voxel_map import VoxelMap

    from dynlcd.baselines.mapclosures import crop_scan, local_maps

    seq = shared_data / "kitti" / "odometry" / "dataset" / "sequences" / "08" / "velodyne"
    for frame in (720, 1500):
        scan = np.fromfile(seq / f"{frame:06d}.bin", np.float32).reshape(-1, 4)
        (lm,) = local_maps([scan], np.eye(4)[None])
        ref = VoxelMap(0.5, 100.0)
        ref.integrate_frame(crop_scan(scan, 100.0), np.eye(4))
        assert np.array_equal(lm.points, ref.point_cloud()) and lm.frames.tolist() == [0]
        # up to 20 points a 0.5 m voxel: about 4.5 times what one point per voxel keeps
        _, per_voxel = np.unique(np.floor(lm.points / 0.5).astype(np.int64), axis=0, return_counts=True)
        assert per_voxel.max() == 20 and len(lm.points) > 3 * len(per_voxel)
