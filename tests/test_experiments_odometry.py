"""The noisy odometry of the seed-001 real-time check: exact without noise, drifting with it, flips where it says."""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd.experiments._odometry import OdometryNoise, noisy_poses, pose_errors


def _track(n=60, step=4.0):
    """A ground-truth drive: straight, then a left turn."""
    T = np.tile(np.eye(4), (n, 1, 1))
    yaw = np.r_[np.zeros(n // 2), np.linspace(0, np.pi / 2, n - n // 2)]
    xy = np.cumsum(step * np.c_[np.cos(yaw), np.sin(yaw)], axis=0)
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = np.cos(yaw), -np.sin(yaw), np.sin(yaw), np.cos(yaw)
    T[:, :2, 3] = xy
    return T


def test_without_noise_the_odometry_is_the_truth():
    T = _track()
    odo, flipped = noisy_poses(T, OdometryNoise(yaw_sigma=0.0, trans_sigma=0.0, flips=0))
    np.testing.assert_allclose(odo, T, atol=1e-9)
    assert flipped.size == 0
    assert pose_errors(T, odo)["position max"] < 1e-9


def test_flipped_frames_are_turned_by_180_degrees_and_nothing_else():
    T = _track()
    odo, flipped = noisy_poses(T, OdometryNoise(yaw_sigma=0.0, trans_sigma=0.0, flips=3), seed=7)
    assert len(flipped) == 3 and 0 not in flipped and np.all(np.diff(flipped) > 0)
    rel = np.einsum("nji,njk->nik", T[:, :3, :3], odo[:, :3, :3])
    head = np.degrees(np.abs(np.arctan2(rel[:, 1, 0], rel[:, 0, 0])))
    np.testing.assert_allclose(head[flipped], 180.0, atol=1e-6)
    np.testing.assert_allclose(np.delete(head, flipped), 0.0, atol=1e-6)
    np.testing.assert_allclose(odo[:, :3, 3], T[:, :3, 3], atol=1e-9)      # positions untouched


def test_noise_drifts_is_seeded_and_keeps_rigid_poses():
    T = _track()
    noise = OdometryNoise(yaw_sigma=0.5, trans_sigma=0.02, flips=0)
    a, _ = noisy_poses(T, noise, seed=1)
    b, _ = noisy_poses(T, noise, seed=1)
    c, _ = noisy_poses(T, noise, seed=2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    np.testing.assert_allclose(a[0], T[0])
    err = np.linalg.norm(a[:, :3, 3] - T[:, :3, 3], axis=1)
    assert err[-1] > err[5] > 0                                          # the error accumulates
    R = a[:, :3, :3]
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", R, R), np.tile(np.eye(3), (len(R), 1, 1)), atol=1e-9)


def test_bad_noise_and_poses_are_refused():
    with pytest.raises(ValueError, match="yaw_sigma"):
        OdometryNoise(yaw_sigma=-1)
    with pytest.raises(ValueError, match="flips"):
        OdometryNoise(flips=1.5)
    with pytest.raises(ValueError, match=r"poses: expected shape \(F, 4, 4\)"):
        noisy_poses(np.zeros((3, 3, 3)), OdometryNoise())
