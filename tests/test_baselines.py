import numpy as np
import pytest

from dynlcd.baselines import scans_of
from dynlcd.baselines.m2dp import M2DPBaseline, M2DPConfig, m2dp_descriptor
from dynlcd.baselines.mapclosures import MapClosuresBaseline, MapClosuresBaselineConfig, local_map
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


def test_local_maps_split_by_distance_and_sit_in_the_anchor_frame(world):
    from scipy.spatial import cKDTree

    from dynlcd.baselines.mapclosures import split_local_maps

    scans, T = world
    maps = split_local_maps(T, 15.0)
    assert np.concatenate(maps).tolist() == list(range(len(T)))
    for m in maps:
        assert np.linalg.norm(T[m, :3, 3] - T[m[0], :3, 3], axis=1).max() <= 15.0
    # a static world seen from frame 10: merged scans land on the single-scan points
    m = local_map(scans, T, [10, 11, 12], 10, 0.5, 50.0)
    only = local_map(scans, T, [10], 10, 0.5, 50.0)
    d, _ = cKDTree(only).query(m)
    assert np.median(d) < 0.5


def test_mapclosures_inserts_every_query_and_respects_exclusion(world):
    scans, T = world
    c = MapClosuresBaseline(MapClosuresBaselineConfig(k=5, exclusion=15, map_range=10.0)).retrieve(
        scans_of(scans), poses_lidar=T)
    assert c.indices.shape == (80, 5)
    for i, row in enumerate(c.indices):
        assert np.all(row[row >= 0] < i - 15)
    got = c.indices[:, 0] >= 0
    assert got[45:].mean() > 0.5  # the second lap finds the first
    assert _ap(c, T, 15)["average_precision"] > 0.5
    with pytest.raises(ValueError, match="poses_lidar"):
        MapClosuresBaseline().retrieve(scans, poses_lidar=T[:3])
