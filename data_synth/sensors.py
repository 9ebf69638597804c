"""Sensor models: pinhole camera and spinning LiDAR as grids of rays.

Each sensor gives its rays in its own frame and, for a set of primitives,
the window of its ray grid that each primitive can cover (its screen
bounding box), which is what makes ray casting fast.

Frames follow KITTI: camera x right, y down, z forward; LiDAR (velodyne)
x forward, y left, z up.
"""

from __future__ import annotations

import numpy as np

from data_synth.config import CameraConfig, LidarConfig
from data_synth.scene import BOX, Prims

# The 8 corners of a unit box and its 12 edges.
_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], np.float64)
_EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8)
                   if np.abs(_SIGNS[a] - _SIGNS[b]).sum() == 2], np.int64)

#: velodyne -> camera 0 rotation (KITTI axes).
R_VELO_TO_CAM = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]], np.float64)


def velo_to_cam(cam_height: float, lidar_height: float, lidar_back: float = 0.27) -> np.ndarray:
    """Tr (4x4): a point in the velodyne frame -> camera 0 frame.

    The LiDAR sits ``lidar_back`` metres behind the camera and
    ``lidar_height - cam_height`` above it, axes as on the KITTI rig.
    """
    T = np.eye(4)
    T[:3, :3] = R_VELO_TO_CAM
    # Velodyne origin expressed in camera coordinates (y down, z forward).
    T[:3, 3] = [0.0, -(lidar_height - cam_height), -lidar_back]
    return T


def prim_corners(prims: Prims, origin) -> np.ndarray:
    """Corners of each primitive's bounding box relative to ``origin``, shape (P, 8, 3)."""
    c = prims.center - np.asarray(origin)[None]
    yaw = np.where(prims.kind == BOX, prims.yaw, 0.0)
    cy, sy = np.cos(yaw), np.sin(yaw)
    loc = _SIGNS[None] * prims.half[:, None, :]
    x = cy[:, None] * loc[..., 0] - sy[:, None] * loc[..., 1]
    y = sy[:, None] * loc[..., 0] + cy[:, None] * loc[..., 1]
    return np.stack([x, y, loc[..., 2]], -1) + c[:, None, :]


class Camera:
    """Pinhole camera with KITTI conventions (pixel (i, j) centre at u = j, v = i)."""

    def __init__(self, cfg: CameraConfig):
        self.cfg = cfg
        self.W, self.H = cfg.width, cfg.height
        self.K = np.array([[cfg.fx, 0, cfg.cx], [0, cfg.fy, cfg.cy], [0, 0, 1]], np.float64)
        j, i = np.meshgrid(np.arange(self.W), np.arange(self.H))
        d = np.stack([(j - cfg.cx) / cfg.fx, (i - cfg.cy) / cfg.fy, np.ones_like(j, float)], -1)
        self.z_of_ray = (1.0 / np.linalg.norm(d, axis=-1)).astype(np.float32)   # depth per unit range
        self.rays = (d * self.z_of_ray[..., None]).astype(np.float64)            # (H, W, 3) unit, camera frame

    def windows(self, corners_cam: np.ndarray, near: float = 0.05) -> np.ndarray:
        """Pixel windows (P, 4) = (r0, r1, c0, c1) of boxes given by corners in the camera frame.

        Edges crossing the near plane are clipped, so boxes around the camera
        get a correct window. Empty windows have r0 >= r1 or c0 >= c1.
        """
        P = len(corners_cam)
        if P == 0:
            return np.zeros((0, 4), np.int64)
        z = corners_cam[..., 2]
        a = corners_cam[:, _EDGES[:, 0]]
        b = corners_cam[:, _EDGES[:, 1]]
        za, zb = a[..., 2], b[..., 2]
        cross = (za - near) * (zb - near) < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (near - za) / (zb - za)
            pc = a + s[..., None] * (b - a)
        pts = np.concatenate([corners_cam, pc], 1)
        ok = np.concatenate([z >= near, cross], 1)
        zz = np.where(ok, pts[..., 2], 1.0)
        u = self.K[0, 0] * pts[..., 0] / zz + self.K[0, 2]
        v = self.K[1, 1] * pts[..., 1] / zz + self.K[1, 2]
        big = 1e9
        umin = np.where(ok, u, big).min(1)
        umax = np.where(ok, u, -big).max(1)
        vmin = np.where(ok, v, big).min(1)
        vmax = np.where(ok, v, -big).max(1)
        any_ok = ok.any(1)
        c0 = np.clip(np.floor(umin), 0, self.W).astype(np.int64)
        c1 = np.clip(np.floor(umax) + 2, 0, self.W).astype(np.int64)
        r0 = np.clip(np.floor(vmin), 0, self.H).astype(np.int64)
        r1 = np.clip(np.floor(vmax) + 2, 0, self.H).astype(np.int64)
        r1[~any_ok] = 0
        r0[~any_ok] = 0
        return np.stack([r0, r1, c0, c1], 1)

    def projection(self, baseline: float = 0.0) -> np.ndarray:
        """KITTI P matrix (3x4) of a camera ``baseline`` metres to the right of camera 0."""
        P = np.zeros((3, 4))
        P[:, :3] = self.K
        P[0, 3] = -self.K[0, 0] * baseline
        return P


#: HDL-64E: the upper block's lowest beam and the lower block's highest beam, degrees.
HDL64E_SPLIT = (-8.33, -8.83)


def beam_elevations(cfg: LidarConfig) -> np.ndarray:
    """Beam elevations in degrees, top first, shape (beams,).

    ``uniform`` spaces them evenly from ``fov_up`` to ``fov_down``;
    ``hdl64e`` uses the Velodyne HDL-64E's two blocks (KITTI's sensor): the
    upper half of the beams from ``fov_up`` to -8.33 deg (about 1/3 deg apart),
    the lower half from -8.83 deg to ``fov_down`` (about 1/2 deg apart).
    """
    if cfg.beam_layout == "uniform" or not cfg.fov_down < HDL64E_SPLIT[1] < HDL64E_SPLIT[0] < cfg.fov_up:
        return np.linspace(cfg.fov_up, cfg.fov_down, cfg.beams)
    up = cfg.beams // 2
    return np.r_[np.linspace(cfg.fov_up, HDL64E_SPLIT[0], up), np.linspace(HDL64E_SPLIT[1], cfg.fov_down, cfg.beams - up)]


class Lidar:
    """Spinning LiDAR: rows = beams (top first), columns = azimuth (sweep order).

    Column c looks at azimuth ``pi - 2 pi (c + 0.5) / C`` (clockwise from the
    back) and fires at ``((c + 0.5) / C - 0.5) / rate`` seconds from the frame
    time, so the forward-looking column fires at the frame time.
    """

    def __init__(self, cfg: LidarConfig):
        self.cfg = cfg
        self.B = cfg.beams
        self.C = int(round(360.0 / cfg.azimuth_resolution))
        self.elev = np.radians(beam_elevations(cfg))
        c = np.arange(self.C)
        self.az = np.pi - 2 * np.pi * (c + 0.5) / self.C
        self.col_time = ((c + 0.5) / self.C - 0.5) / cfg.rate_hz
        ce = np.cos(self.elev)[:, None]
        self.rays = np.stack([ce * np.cos(self.az)[None], ce * np.sin(self.az)[None],
                              np.repeat(np.sin(self.elev)[:, None], self.C, 1)], -1)  # (B, C, 3) velodyne frame

    def windows(self, prims: Prims, origin, heading: float, tilt: float) -> list[tuple[int, int, int, int, int]]:
        """Ray-grid windows (prim, r0, r1, c0, c1) of each primitive (wrapping columns split in two).

        Parameters
        ----------
        prims : Prims                 primitives in world coordinates
        origin : (3,)                 sensor position (world)
        heading : float               yaw of the sensor x axis (world)
        tilt : float                  angle between the sensor z axis and world up (radians), used as margin
        """
        P = len(prims)
        if P == 0:
            return []
        corners = prim_corners(prims, origin)
        ch, sh = np.cos(heading), np.sin(heading)
        cx = ch * corners[..., 0] + sh * corners[..., 1]
        cy = -sh * corners[..., 0] + ch * corners[..., 1]
        rel = prims.center - np.asarray(origin)[None]
        ccx = ch * rel[:, 0] + sh * rel[:, 1]
        ccy = -sh * rel[:, 0] + ch * rel[:, 1]
        a_c = np.arctan2(ccy, ccx)
        d = np.angle(np.exp(1j * (np.arctan2(cy, cx) - a_c[:, None])))
        a_lo = a_c + d.min(1)
        a_hi = a_c + d.max(1)
        # Horizontal distance from the sensor to the footprint (box frame).
        yaw = np.where(prims.kind == BOX, prims.yaw, 0.0)
        qx = -(np.cos(yaw) * rel[:, 0] + np.sin(yaw) * rel[:, 1])
        qy = -(-np.sin(yaw) * rel[:, 0] + np.cos(yaw) * rel[:, 1])
        rho_min = np.hypot(np.maximum(np.abs(qx) - prims.half[:, 0], 0), np.maximum(np.abs(qy) - prims.half[:, 1], 0))
        rho_max = np.hypot(cx, cy).max(1)
        inside = rho_min < 0.3
        zmax = rel[:, 2] + prims.half[:, 2]
        zmin = rel[:, 2] - prims.half[:, 2]
        rmin = np.maximum(rho_min, 1e-3)
        e_hi = np.where(zmax > 0, np.arctan2(zmax, rmin), np.arctan2(zmax, rho_max))
        e_lo = np.where(zmin < 0, np.arctan2(zmin, rmin), np.arctan2(zmin, rho_max))
        m_e = tilt + np.radians(0.3)
        m_a = tilt * 2 + np.radians(0.4)
        e_hi, e_lo = e_hi + m_e, e_lo - m_e
        a_lo, a_hi = a_lo - m_a, a_hi + m_a
        neg = -self.elev
        r0 = np.searchsorted(neg, -e_hi, "left")
        r1 = np.searchsorted(neg, -e_lo, "right")
        k = self.C / (2 * np.pi)
        c0 = np.floor((np.pi - a_hi) * k - 0.5).astype(np.int64)
        c1 = np.ceil((np.pi - a_lo) * k - 0.5).astype(np.int64) + 1
        out = []
        C = self.C
        for p in np.flatnonzero(r1 > r0):
            if inside[p] or c1[p] - c0[p] >= C:
                out.append((p, r0[p], r1[p], 0, C))
                continue
            a, b = c0[p] % C, c0[p] % C + (c1[p] - c0[p])
            if b <= C:
                out.append((p, r0[p], r1[p], a, b))
            else:
                out.append((p, r0[p], r1[p], a, C))
                out.append((p, r0[p], r1[p], 0, b - C))
        return out
