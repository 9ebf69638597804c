"""Odometry that is not the ground truth: drifting poses with a few flipped headings, for the seed-001 checks.

Suppression's persistence cue places every scan in a world-fixed grid with
its pose, and the real-time preset's rotation search takes each pair's
relative yaw from the poses (``rotation_search="odometry"``), so both depend
on how good the odometry is. :func:`noisy_poses` makes a seeded odometry
from ground-truth LiDAR poses:

- each frame-to-frame motion gets a random yaw error (``yaw_sigma`` degrees,
  one sigma) and a random planar translation error proportional to the
  distance moved (``trans_sigma`` as a share of it, per axis); the errors
  accumulate, as dead reckoning drifts;
- ``flips`` frames (never the first) have their heading turned by 180°
  about their own position: an odometry glitch for that frame alone, the
  next frame continuing from the drifting track.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OdometryNoise", "noisy_poses", "pose_errors"]


@dataclass(frozen=True)
class OdometryNoise:
    """How the odometry departs from the ground truth (fixed before any run).

    Attributes
    ----------
    yaw_sigma : float
        Degrees of yaw error per frame-to-frame motion (one sigma).
    trans_sigma : float
        Translation error per motion, as a share of the distance moved, per axis.
    flips : int
        Frames whose heading is turned by 180° (single-frame glitches).
    seed : int
        Added to the town's seed: the same town and noise give the same odometry.
    """

    yaw_sigma: float = 0.2
    trans_sigma: float = 0.01
    flips: int = 3
    seed: int = 0

    def __post_init__(self):
        if not (np.isfinite(self.yaw_sigma) and self.yaw_sigma >= 0):
            raise ValueError(f"yaw_sigma: expected a finite number >= 0 (degrees), got {self.yaw_sigma}")
        if not (np.isfinite(self.trans_sigma) and self.trans_sigma >= 0):
            raise ValueError(f"trans_sigma: expected a finite number >= 0, got {self.trans_sigma}")
        if int(self.flips) != self.flips or self.flips < 0:
            raise ValueError(f"flips: expected an integer >= 0, got {self.flips}")


def _rot_z(deg: float) -> np.ndarray:
    a = np.radians(deg)
    m = np.eye(4)
    m[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return m


def noisy_poses(poses: np.ndarray, noise: OdometryNoise, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Odometry from ground-truth poses (see the module docstring).

    Parameters
    ----------
    poses : ndarray, shape (F, 4, 4), float
        Ground-truth sensor → world poses.
    noise : OdometryNoise
    seed : int
        The town's seed (added to ``noise.seed``).

    Returns
    -------
    odometry : ndarray, shape (F, 4, 4), float64
        The same first pose, then the drifting track with the flipped frames.
    flipped : ndarray, shape (flips,), int64
        Indices of the frames whose heading is flipped (sorted).
    """
    T = np.asarray(poses, float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"poses: expected shape (F, 4, 4), got {T.shape}")
    n = len(T)
    rng = np.random.default_rng([int(seed), int(noise.seed), 0x0D0])
    out = np.empty_like(T)
    if n == 0:
        return out, np.zeros(0, np.int64)
    out[0] = T[0]
    yaw = rng.normal(0.0, noise.yaw_sigma, n)
    xy = rng.normal(0.0, noise.trans_sigma, (n, 2))
    for k in range(1, n):
        d = np.linalg.solve(T[k - 1], T[k])          # ground-truth motion in the previous frame
        e = _rot_z(yaw[k])
        e[:2, 3] = xy[k] * np.linalg.norm(d[:3, 3])
        out[k] = out[k - 1] @ d @ e
    flipped = np.sort(rng.choice(np.arange(1, n), size=min(int(noise.flips), n - 1), replace=False)).astype(np.int64)
    track = out.copy()
    for k in flipped:
        out[k] = track[k] @ _rot_z(180.0)
    return out, flipped


def pose_errors(truth: np.ndarray, odometry: np.ndarray) -> dict:
    """How far an odometry is from the truth: position error (m) and absolute heading error (degrees).

    Both trajectories start at the same pose, so no alignment is made.
    Returns the median and maximum of each over the frames.
    """
    T, odo = np.asarray(truth, float), np.asarray(odometry, float)
    if T.shape != odo.shape or T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"truth, odometry: expected equal shapes (F, 4, 4), got {T.shape} and {odo.shape}")
    pos = np.linalg.norm(T[:, :3, 3] - odo[:, :3, 3], axis=1)
    rel = np.einsum("nji,njk->nik", T[:, :3, :3], odo[:, :3, :3])
    head = np.degrees(np.abs(np.arctan2(rel[:, 1, 0], rel[:, 0, 0])))
    return {"position median": float(np.median(pos)), "position max": float(pos.max()),
            "heading median": float(np.median(head)), "heading max": float(head.max())}
