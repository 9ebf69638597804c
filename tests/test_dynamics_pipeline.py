"""The sequence-level helpers of dynlcd.dynamics on a tiny hand-made world."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from dynlcd.dynamics import auc_table, moving_features, replay, run_sequence, sample_cross_path
from dynlcd.features.base import Features

TR = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])  # LiDAR x forward -> camera z
P = np.array([[100.0, 0, 100, 0], [0, 100.0, 50, 0], [0, 0, 1, 0]])


class OccupancyExtractor:
    """Keypoints at occupied BEV pixels; descriptor = the 3 channels + 1 (test double)."""

    name, dim = "occupancy", 4

    def extract(self, image):
        occ = image[..., 0] > 0
        rows, cols = np.nonzero(occ)
        kp = np.c_[cols, rows].astype(np.float32)
        d = np.c_[image[rows, cols], np.ones(len(rows))].astype(np.float32)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return Features(kp, d, np.ones(len(kp), np.float32))

    def describe_at(self, image, points):
        return np.tile(np.array([1, 1, 1, 1], np.float32) / 2, (len(points), 1))


def _world(frames=8):
    rng = np.random.default_rng(0)
    posts = np.c_[rng.uniform(0, 40, 25), rng.uniform(-15, 15, 25)]
    out = []
    for t in range(frames):
        pose = np.eye(4)
        pose[0, 3] = 1.0 * t
        mover = np.array([[15.0 + 2.0 * t, 3.0]])
        pts, lab = [], []
        for xy, cls in ((posts, 50), (mover, 252)):
            local = xy - pose[:2, 3]
            for z in np.linspace(-1.0, 0.5, 4):
                pts.append(np.c_[local, np.full(len(local), z), np.full(len(local), 0.5)])
                lab.append(np.full(len(local), cls, np.uint32))
        out.append(SimpleNamespace(scan=np.vstack(pts).astype(np.float32), labels=np.concatenate(lab),
                                   image_0=np.zeros((100, 200), np.uint8), pose=pose))
    return out


class FakeDataset:
    def __init__(self, frames):
        self.frames = frames
        self.calib = {"P0": P, "Tr": TR}
        self.poses_lidar = np.stack([f.pose for f in frames])

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, i):
        return self.frames[i]


def test_sample_cross_path_shapes_and_validity():
    fr = _world(1)[0]
    smp = sample_cross_path(fr.scan, fr.image_0, P, TR, OccupancyExtractor())
    assert len(smp) > 20 and smp.f_bev.shape == (len(smp), 4) and smp.f_img.shape == (len(smp), 4)
    # only features ahead of the car and inside the image are valid; invalid rows are zero
    xy = smp.bev.config.pixel_to_metric(smp.bev_xy)
    assert (xy[smp.valid, 0] > 0).all() and 0 < smp.valid.sum() < len(smp)
    assert (smp.f_img[~smp.valid] == 0).all()


def test_moving_features_dilation():
    fr = _world(1)[0]
    smp = sample_cross_path(fr.scan, fr.image_0, P, TR, OccupancyExtractor())
    m0 = moving_features(smp.bev, fr.labels, smp.bev_xy, radius=0)
    m1 = moving_features(smp.bev, fr.labels, smp.bev_xy, radius=1)
    assert m0.sum() == 1 and m1.sum() >= m0.sum() and (m1 | ~m0).all()


def test_run_sequence_persistence_finds_the_mover_and_replay_matches():
    ds = FakeDataset(_world())
    res = run_sequence(ds, OccupancyExtractor(), "default", label_radius=0)
    assert [r.index for r in res] == list(range(len(ds)))
    auc = auc_table(res, names=("s2", "q"), skip=2)
    assert auc["n_moving"] == len(ds) - 2
    assert auc["s2"] > 0.95  # the mover always lands on a cell seen empty before
    again = replay(res, ds.poses_lidar, "default")
    for a, b in zip(res, again, strict=True):
        np.testing.assert_array_equal(a.out.q, b.out.q)
    with pytest.raises(ValueError, match="no frame has labels"):
        auc_table([type(r)(r.index, r.sample, r.out, None) for r in res])


def test_run_sequence_needs_poses():
    ds = FakeDataset(_world(2))
    ds.poses_lidar = None
    with pytest.raises(ValueError, match="poses"):
        run_sequence(ds, OccupancyExtractor())
