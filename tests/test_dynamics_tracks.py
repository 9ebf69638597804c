"""Persistence smoothed per feature track (dynlcd.dynamics.tracks): hand-computed values, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd.bev import BevConfig, point_cloud_to_bev
from dynlcd.dynamics import (
    CrossPathSample,
    DynamicSuppressor,
    FrameResult,
    TrackConfig,
    TrackPersistence,
    associate,
    replay_tracks,
)


def test_associate_nearest_within_radius_one_to_one():
    # cur 0 is 0.1 m from prev 0; cur 1 is 0.2 m from prev 0 (taken) and 0.8 m from prev 1 (> radius)
    np.testing.assert_array_equal(associate([[0, 0], [1, 0]], [[0.1, 0], [0.2, 0], [5, 5]], 0.5), [0, -1, -1])
    # nearest first, not first come: cur 1 (0.1 m) wins prev 0 over cur 0 (0.3 m)
    np.testing.assert_array_equal(associate([[0, 0]], [[0.3, 0], [0.1, 0]], 0.5), [-1, 0])
    # the radius is inclusive; empty sets give no links
    np.testing.assert_array_equal(associate([[0, 0]], [[0.5, 0]], 0.5), [0])
    assert associate(np.zeros((0, 2)), [[0, 0]], 0.5).tolist() == [-1]
    assert len(associate([[0, 0]], np.zeros((0, 2)), 0.5)) == 0
    with pytest.raises(ValueError, match="radius"):
        associate([[0, 0]], [[0, 0]], 0.0)


def test_track_smoothing_hand_values():
    tp = TrackPersistence(TrackConfig(radius=0.6, forgetting=0.9, prior=0.5, prior_weight=1.0))
    s2, ro, ids = tp.step([[0.0, 0.0]], [1.0])
    np.testing.assert_allclose(s2, [(0.5 + 1.0) / 2])
    np.testing.assert_allclose(ro, [0.1])
    # frame 2: the keypoint is re-detected 0.1 m away with evidence 0; a new one has none
    s2, ro, ids2 = tp.step([[0.1, 0.0], [10.0, 10.0]], [0.0, np.nan])
    np.testing.assert_allclose(s2, [(0.5 + 0.9 * 1.0 + 0.0) / (1 + 0.9 + 1.0), 0.5])
    np.testing.assert_allclose(ro, [0.1 * 1.9, 0.0])
    assert ids2[0] == ids[0] and ids2[1] != ids[0]
    np.testing.assert_array_equal(tp.lengths, [2, 1])
    # frame 3: the first track's keypoint jumps 1 m (a moving car): a new track, the prior again
    s2, ro, ids3 = tp.step([[1.1, 0.0]], [np.nan])
    np.testing.assert_allclose(s2, [0.5])
    assert ids3[0] not in (ids2[0], ids2[1])
    tp.reset()
    assert len(tp.lengths) == 0


def test_track_bad_input():
    tp = TrackPersistence()
    with pytest.raises(ValueError, match="evidence"):
        tp.step([[0.0, 0.0]], [1.5])
    with pytest.raises(ValueError, match="evidence"):
        tp.step([[0.0, 0.0]], [0.5, 0.5])
    with pytest.raises(ValueError, match="world_xy"):
        tp.step([0.0, 0.0], [0.5])
    with pytest.raises(ValueError, match="forgetting"):
        TrackConfig(forgetting=1.0)
    with pytest.raises(TypeError, match="config"):
        TrackPersistence(3)


def test_evidence_at_pools_the_neighbourhood_and_skips_unseen_cells():
    sup = DynamicSuppressor("default")  # lambda 0.9, H0 = M0 = 0.5
    pose = np.eye(4)
    xy = np.array([[100.0, 100.0]])
    cell = sup.world_cells(xy, pose)
    assert np.isnan(sup.evidence_at(cell)).all()           # nothing seen yet
    hit = np.zeros(sup.bev.shape, bool)
    hit[100, 100] = True
    sup.step(xy, np.ones((1, 4)), np.ones((1, 4)), np.array([False]), pose, hit_map=hit)
    # the hit cell: H = M = 0.9 * 0.5 + 1, S2 = 0; its exposed, unhit neighbours: H = 0.45, M = 1.45
    np.testing.assert_allclose(sup.evidence_at(cell, radius=0), [0.0], atol=1e-7)  # c = 1e-8 in Eq. 5
    nb = cell + (1, 0)
    np.testing.assert_allclose(sup.evidence_at(nb, radius=0), [1 - 0.45 / 1.45])
    np.testing.assert_allclose(sup.evidence_at(nb, radius=1), [0.0], atol=1e-7)  # the hit cell is next to it
    np.testing.assert_allclose(sup.evidence_at(cell + (2, 0), radius=1), [1 - 0.45 / 1.45])
    # a cell far outside the field of view was never exposed: no evidence
    assert np.isnan(sup.evidence_at(cell + 1000)).all()
    with pytest.raises(ValueError, match="radius"):
        sup.evidence_at(cell, radius=-1)


def _frame(index, points, bev_xy):
    bev = point_cloud_to_bev(points, BevConfig())
    n = len(bev_xy)
    smp = CrossPathSample(bev=bev, bev_xy=np.asarray(bev_xy, np.float32), f_bev=np.ones((n, 4), np.float32),
                          f_img=np.zeros((n, 4), np.float32), valid=np.zeros(n, bool),
                          uv=np.full((n, 2), np.nan), scores=np.ones(n, np.float32))
    return FrameResult(index=index, sample=smp, out=None, moving=np.array([False, True]))


def test_replay_tracks_a_wall_stays_static_a_box_moving_onto_free_road_reads_dynamic():
    cfg = BevConfig()
    g = np.arange(-10, 10, 0.2)
    road = np.array([(x, y, -1.73) for x in g for y in g])
    wall = np.array([(5.0, y, z) for y in np.arange(-3, 3, 0.1) for z in (-1.0, 0.0)])

    def box(x0):
        return np.array([(x, y, -0.8) for x in np.arange(x0, x0 + 1.0, 0.1) for y in np.arange(-6.0, -5.0, 0.1)])

    frames = []
    for k in range(4):
        x0 = -8.0 + 2.0 * k   # 2 m per frame: beyond the 0.6 m association radius
        pts = np.vstack([road, wall, box(x0)])
        kp = cfg.metric_to_pixel(np.array([[5.0, 0.0], [x0 + 0.5, -5.5]]))
        frames.append(_frame(k, pts, kp))
    poses = np.repeat(np.eye(4)[None], 4, axis=0)
    out = replay_tracks(frames, poses, "default")
    last = out[-1].out
    # the wall keypoint keeps one track over the 4 frames, the box starts a new one each frame
    np.testing.assert_array_equal(last.extra["track_length"], [4, 1])
    # the wall's cells were hit every frame (S2 near 0); the box lands on road seen free (S2 high)
    assert last.s2[0] < 0.2 < 0.6 < last.s2[1]
    assert last.q[1] > last.q[0]
    assert np.isnan(last.s1).all()


def test_auc_interval_hand_value():
    from dynlcd.experiments.cues import auc_interval

    # Hanley-McNeil: A = 0.8, 10 positives, 20 negatives
    a, n1, n0 = 0.8, 10, 20
    q1, q2 = a / (2 - a), 2 * a * a / (1 + a)
    se = np.sqrt((a * (1 - a) + (n1 - 1) * (q1 - a * a) + (n0 - 1) * (q2 - a * a)) / (n1 * n0))
    lo, hi = auc_interval(a, n1, n0)
    assert lo == pytest.approx(a - 1.959964 * se) and hi == pytest.approx(min(1.0, a + 1.959964 * se))
    assert 0.6 < lo < 0.7   # se = 0.0936 by hand
    # one moving keypoint: nearly uninformative
    lo, hi = auc_interval(0.8, 1, 424)
    assert hi - lo > 0.4
    assert np.isnan(auc_interval(float("nan"), 3, 3)[0]) and np.isnan(auc_interval(0.7, 0, 3)[0])
