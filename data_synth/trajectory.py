"""The ego vehicle's track: frame times, camera poses and LiDAR poses.

Poses are 4x4 world-from-sensor transforms. The camera frame is KITTI's
(x right, y down, z forward); the LiDAR frame is the velodyne's (x forward,
y left, z up), related by the rig's ``Tr`` (velodyne -> camera 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from data_synth.route import Route, smooth_noise

#: camera axes expressed in the vehicle frame (x forward, y left, z up): columns = cam x, y, z.
R_VEH_CAM = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], np.float64)


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


@dataclass
class EgoTrack:
    """Frames of one sequence.

    Attributes
    ----------
    t : (N,) float64          frame times, seconds
    s : (N,) float64          arc length along the route's centre line
    T_w_cam : (N, 4, 4)       world-from-camera-0 poses
    ground_z : (N,) float64   height of the local ground plane under the vehicle
    """

    t: np.ndarray
    s: np.ndarray
    T_w_cam: np.ndarray
    ground_z: np.ndarray

    @property
    def xy(self) -> np.ndarray:
        return self.T_w_cam[:, :2, 3]

    def __len__(self):
        return len(self.t)

    def kitti_poses(self) -> np.ndarray:
        """Poses in KITTI's convention: camera-0 frame i expressed in camera-0 frame 0, (N, 4, 4)."""
        inv0 = np.linalg.inv(self.T_w_cam[0])
        return inv0[None] @ self.T_w_cam


def vehicle_pose(x, y, z, yaw, pitch=0.0, roll=0.0) -> np.ndarray:
    """World-from-camera pose of a camera at (x, y, z) on a vehicle with yaw/pitch/roll."""
    T = np.eye(4)
    T[:3, :3] = rot_z(yaw) @ rot_y(pitch) @ rot_x(roll) @ R_VEH_CAM
    T[:3, 3] = (x, y, z)
    return T


def drive_route(route: Route, *, frames: int | None, step: float, frame_rate: float, lane_offset: float,
                cam_height: float, rng: np.random.Generator, lateral_jitter: float = 0.25, speed_jitter: float = 0.15,
                start: float = 5.0, wobble: float = np.radians(0.3), s_profile: np.ndarray | None = None) -> EgoTrack:
    """Drive along ``route`` at about ``step`` metres per frame in the lane ``lane_offset`` to the right.

    ``s_profile`` (N,) fixes the arc length of every frame (multi-traversal: frames aligned by place).
    """
    if s_profile is None:
        avail = route.length - start - 5.0
        n_max = int(avail / step)
        if n_max < 1:
            raise ValueError(f"route of {route.length:.0f} m is too short for step={step}")
        n = n_max if frames is None else frames
        if n > n_max:
            raise ValueError(f"frames={frames} needs {frames * step:.0f} m but the route has only {avail:.0f} m "
                             f"(at most {n_max} frames at step={step})")
        k = np.arange(n)
        v = step * (1 + smooth_noise(k / frame_rate, rng, speed_jitter, periods=(15.0, 37.0)))
        s = start + np.r_[0.0, np.cumsum(v[:-1])]
        s = start + (s - start) * min(1.0, (step * (n - 1)) / max(s[-1] - start, 1e-9)) if n > 1 else s
    else:
        s = np.asarray(s_profile, float)
        n = len(s)
    t = np.arange(n) / frame_rate
    lat = lane_offset + smooth_noise(s, rng, lateral_jitter, periods=(35.0, 80.0))
    xy, h, z = route.at(s, lat)
    # Heading: follow the offset path's tangent.
    dxy = np.gradient(xy, axis=0) if n > 1 else np.array([[np.cos(h[0]), np.sin(h[0])]])
    yaw = np.arctan2(dxy[:, 1], dxy[:, 0]) if n > 1 else h
    pitch = smooth_noise(t, rng, wobble, periods=(3.0, 7.0))
    roll = smooth_noise(t, rng, wobble, periods=(4.0, 9.0))
    T = np.stack([vehicle_pose(xy[i, 0], xy[i, 1], z[i] + cam_height, yaw[i], pitch[i], roll[i]) for i in range(n)])
    return EgoTrack(t=t, s=s, T_w_cam=T, ground_z=z.copy())


def read_kitti_poses(path) -> np.ndarray:
    """Read a KITTI poses file (12 finite floats a line, rigid poses) into (N, 4, 4).

    Checked line by line by the project's one pose reader
    (``dynlcd.datasets.formats.read_pose_rows``): a bad line is refused with
    the file and line named.
    """
    from dynlcd.datasets.formats import read_pose_rows

    return read_pose_rows(path, 12)


def write_kitti_poses(path, poses: np.ndarray) -> Path:
    """Write (N, 4, 4) poses as a KITTI poses file (12 floats a line), atomically."""
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses: expected shape (N, 4, 4), got {poses.shape}")
    from dynlcd._io import atomic_write

    path = Path(path)
    atomic_write(path, writer=lambda fh: np.savetxt(fh, poses[:, :3, :4].reshape(len(poses), 12), fmt="%.9e"))
    return path


def every_metres(poses_cam: np.ndarray, step: float) -> np.ndarray:
    """Indices of the poses one every ``step`` m of driven distance.

    Distance is measured along the path in KITTI's ground plane (camera x
    and z); index ``i`` is the first pose at or beyond ``k * step`` metres,
    for every ``k * step`` shorter than the whole path.

    Parameters
    ----------
    poses_cam : ndarray, shape (N, 4, 4)
        KITTI camera poses (:func:`read_kitti_poses`).
    step : float
        Metres, > 0.

    Returns
    -------
    ndarray, shape (M,), int64
        Increasing indices, starting with 0.
    """
    poses_cam = np.asarray(poses_cam, dtype=np.float64)
    if poses_cam.ndim != 3 or poses_cam.shape[1:] != (4, 4) or len(poses_cam) == 0:
        raise ValueError(f"poses_cam: expected shape (N, 4, 4) with N >= 1, got {poses_cam.shape}")
    if not step > 0:
        raise ValueError(f"step: expected metres > 0, got {step}")
    xz = poses_cam[:, [0, 2], 3]
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xz, axis=0), axis=1))]
    return np.unique(np.searchsorted(s, np.arange(0.0, max(s[-1], 1e-12), float(step)))).astype(np.int64)


def track_from_kitti(poses_cam: np.ndarray, frame_rate: float, cam_height: float) -> EgoTrack:
    """An ego track that reproduces KITTI camera poses exactly.

    KITTI poses are camera-0 frames relative to the first camera (x right,
    y down, z forward). The world here has z up: world = A @ kitti with A
    mapping the first camera to a vehicle standing at the origin facing +x.
    """
    A = vehicle_pose(0.0, 0.0, cam_height, 0.0)
    T = A[None] @ poses_cam
    xy = T[:, :2, 3]
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    ground = T[:, 2, 3] - cam_height
    return EgoTrack(t=np.arange(len(T)) / frame_rate, s=s, T_w_cam=T, ground_z=ground)
