"""Bird's-eye-view (BEV) images of LiDAR scans and their alignment with a camera.

Conventions (sensor = LiDAR frame, x forward, y left, z up, metres):

- the BEV image has ``H = (x_max - x_min) / resolution`` rows and
  ``W = (y_max - y_min) / resolution`` columns; forward is *up* (row 0 is
  ``x_max``) and left is *left* (column 0 is ``y_max``), so the image looks
  like a map seen from above with the car driving up;
- BEV pixel coordinates are ``(x, y) = (column, row)`` with the origin at the
  centre of the top-left pixel, as for camera keypoints
  (:class:`dynlcd.features.base.Features`).

The BEV-to-camera alignment lifts each BEV cell to a 3-D point (cell centre,
mean height of its points), maps it with ``Tr`` (velodyne → rectified
camera 0, as in KITTI odometry ``calib.txt``) and projects it with a 3x4
``P`` (``P0`` for ``image_0``, ``P2`` for ``image_2``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynlcd._checks import as_2d
from dynlcd._presets import Presets

__all__ = [
    "BevConfig",
    "BEV_PRESETS",
    "BevImage",
    "point_cloud_to_bev",
    "project_points",
    "Alignment",
    "align_to_camera",
    "edge_alignment_ratio",
]


@dataclass(frozen=True)
class BevConfig:
    """Geometry and channel scaling of a BEV image.

    Attributes
    ----------
    x_range, y_range : (float, float)
        Metric extent in the sensor frame (default +-40 m).
    resolution : float
        Metres per pixel (default 0.4).
    z_range : (float, float)
        Heights kept, in the sensor frame; also the scale of the max-height
        channel (KITTI's Velodyne is 1.73 m above the road).
    density_cap : int
        Point count that saturates the density channel (log scale).
    """

    x_range: tuple[float, float] = (-40.0, 40.0)
    y_range: tuple[float, float] = (-40.0, 40.0)
    resolution: float = 0.4
    z_range: tuple[float, float] = (-2.5, 1.5)
    density_cap: int = 16

    def __post_init__(self):
        for name in ("x_range", "y_range", "z_range"):
            lo, hi = getattr(self, name)
            if not hi > lo:
                raise ValueError(f"{name}: expected (low, high) with high > low, got {(lo, hi)}")
        if self.resolution <= 0:
            raise ValueError(f"resolution: expected > 0, got {self.resolution}")
        if self.density_cap < 1:
            raise ValueError(f"density_cap: expected >= 1, got {self.density_cap}")

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the BEV image."""
        h = int(round((self.x_range[1] - self.x_range[0]) / self.resolution))
        w = int(round((self.y_range[1] - self.y_range[0]) / self.resolution))
        return h, w

    def metric_to_pixel(self, xy) -> np.ndarray:
        """Sensor ``(x, y)`` metres ``(P, 2)`` → BEV pixel ``(col, row)`` floats ``(P, 2)``."""
        xy = _points(xy, "xy", 2)
        r = self.resolution
        col = (self.y_range[1] - xy[:, 1]) / r - 0.5
        row = (self.x_range[1] - xy[:, 0]) / r - 0.5
        return np.c_[col, row]

    def pixel_to_metric(self, pix) -> np.ndarray:
        """BEV pixel ``(col, row)`` ``(P, 2)`` → sensor ``(x, y)`` metres ``(P, 2)``."""
        pix = _points(pix, "pix", 2)
        r = self.resolution
        x = self.x_range[1] - (pix[:, 1] + 0.5) * r
        y = self.y_range[1] - (pix[:, 0] + 0.5) * r
        return np.c_[x, y]

    def cell_centres(self) -> np.ndarray:
        """Metric ``(x, y)`` of every cell centre, shape ``(H, W, 2)``."""
        h, w = self.shape
        rows, cols = np.mgrid[0:h, 0:w]
        return self.pixel_to_metric(np.c_[cols.ravel(), rows.ravel()]).reshape(h, w, 2)

    def extent_corners(self) -> np.ndarray:
        """The four metric corners ``(4, 2)`` of the BEV extent."""
        (x0, x1), (y0, y1) = self.x_range, self.y_range
        return np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]], dtype=float)

    @classmethod
    def preset(cls, name: str, **overrides) -> BevConfig:
        """A named preset of :data:`BEV_PRESETS`, with field overrides."""
        return BEV_PRESETS.get_conf(name, **overrides)


#: ``"default"``: +-40 m at 0.4 m (200 x 200). ``"fine"``: +-40 m at 0.2 m.
#: ``"front"``: 0-50 m ahead, +-25 m sideways, 0.25 m (the camera's view).
BEV_PRESETS: Presets[BevConfig] = Presets("BEV", {
    "default": BevConfig(),
    "fine": BevConfig(resolution=0.2),
    "front": BevConfig(x_range=(0.0, 50.0), y_range=(-25.0, 25.0), resolution=0.25),
})


def _points(p, name: str, dim: int) -> np.ndarray:
    return as_2d(p, name, cols=dim, dtype=float)


@dataclass
class BevImage:
    """A BEV rasterisation of one scan.

    Attributes
    ----------
    image : ndarray, shape (H, W, 3), float32 in [0, 1]
        Channels: density (log count / log(1 + cap)), max height (scaled to
        ``z_range``), mean reflectance; 0 in empty cells.
    count : ndarray, shape (H, W), int64
        Points per cell.
    max_height, mean_height : ndarray, shape (H, W), float32
        Metric heights in the sensor frame; NaN in empty cells.
    cell_of_point : ndarray, shape (N,), int64
        Flat cell index of each input point, -1 for points outside the extent.
    config : BevConfig
    """

    image: np.ndarray
    count: np.ndarray
    max_height: np.ndarray
    mean_height: np.ndarray
    cell_of_point: np.ndarray
    config: BevConfig

    @property
    def occupied(self) -> np.ndarray:
        """``(H, W)`` bool: cells holding at least one point."""
        return self.count > 0

    def cell_points(self, pix=None, search: int = 0) -> np.ndarray:
        """3-D sensor point of BEV cells: centre ``(x, y)`` and mean height.

        Parameters
        ----------
        pix : array_like, shape (P, 2), optional
            BEV pixels ``(col, row)`` (rounded to their cell); default every cell
            in row-major order.
        search : int
            An empty cell takes the mean height of the occupied cells within
            this many cells (a keypoint often sits just beside the points
            that made it); 0 keeps empty cells empty.

        Returns
        -------
        ndarray, shape (P, 3), float64
            NaN height for cells with no points within ``search``.
        """
        h, w = self.config.shape
        if pix is None:
            rows, cols = np.mgrid[0:h, 0:w]
            pix = np.c_[cols.ravel(), rows.ravel()].astype(float)
        pix = _points(pix, "pix", 2)
        col = np.clip(np.round(pix[:, 0]).astype(np.int64), 0, w - 1)
        row = np.clip(np.round(pix[:, 1]).astype(np.int64), 0, h - 1)
        xy = self.config.pixel_to_metric(np.c_[col, row])
        z = self.mean_height[row, col].astype(np.float64)
        if search > 0:
            from scipy import ndimage

            occ = self.occupied.astype(np.float64)
            k = np.ones((2 * search + 1,) * 2)
            zsum = ndimage.convolve(np.nan_to_num(self.mean_height.astype(np.float64)) * occ, k, mode="constant")
            cnt = ndimage.convolve(occ, k, mode="constant")
            near = np.divide(zsum, cnt, out=np.full_like(zsum, np.nan), where=cnt > 0)
            empty = ~np.isfinite(z)
            z[empty] = near[row[empty], col[empty]]
        return np.c_[xy, z]

    def labels_per_cell(self, point_mask) -> np.ndarray:
        """``(H, W)`` bool: cells holding at least one point where ``point_mask`` is True."""
        point_mask = np.asarray(point_mask, dtype=bool)
        if point_mask.shape != self.cell_of_point.shape:
            raise ValueError(f"point_mask: expected shape {self.cell_of_point.shape}, got {point_mask.shape}")
        h, w = self.config.shape
        sel = point_mask & (self.cell_of_point >= 0)
        out = np.zeros(h * w, dtype=bool)
        out[self.cell_of_point[sel]] = True
        return out.reshape(h, w)


def point_cloud_to_bev(points, config: BevConfig | None = None) -> BevImage:
    """Rasterise a scan into a density / max-height / reflectance BEV image.

    Parameters
    ----------
    points : array_like, shape (N, 3) or (N, 4), float
        ``x y z`` (and reflectance in [0, 1]) in the sensor frame.
    config : BevConfig, optional

    Returns
    -------
    BevImage
    """
    cfg = BevConfig() if config is None else config
    p = np.asarray(points)
    if p.ndim != 2 or p.shape[1] not in (3, 4):
        raise ValueError(f"points: expected shape (N, 3) or (N, 4), got {p.shape}")
    p = p.astype(np.float64)
    if not np.isfinite(p).all():
        raise ValueError("points: contains NaN or infinite values")
    h, w = cfg.shape
    r = cfg.resolution
    row = np.floor((cfg.x_range[1] - p[:, 0]) / r).astype(np.int64)
    col = np.floor((cfg.y_range[1] - p[:, 1]) / r).astype(np.int64)
    z = p[:, 2]
    keep = (row >= 0) & (row < h) & (col >= 0) & (col < w) & (z >= cfg.z_range[0]) & (z <= cfg.z_range[1])
    flat = np.where(keep, row * w + col, -1)
    idx = flat[keep]
    count = np.bincount(idx, minlength=h * w)
    zsum = np.bincount(idx, weights=z[keep], minlength=h * w)
    zmax: np.ndarray = np.full(h * w, -np.inf)
    np.maximum.at(zmax, idx, z[keep])
    refl = p[keep, 3] if p.shape[1] == 4 else np.zeros(int(keep.sum()))
    rsum = np.bincount(idx, weights=refl, minlength=h * w)
    occ = count > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        zmean = np.where(occ, zsum / count, np.nan)
        rmean = np.where(occ, rsum / count, 0.0)
    zmax = np.where(occ, zmax, np.nan)
    dens = np.minimum(1.0, np.log1p(count) / np.log1p(cfg.density_cap))
    height = np.where(occ, (zmax - cfg.z_range[0]) / (cfg.z_range[1] - cfg.z_range[0]), 0.0)
    image = np.stack([dens, np.clip(height, 0, 1), np.clip(rmean, 0, 1)], axis=-1).reshape(h, w, 3)
    return BevImage(
        image=image.astype(np.float32),
        count=count.reshape(h, w),
        max_height=zmax.reshape(h, w).astype(np.float32),
        mean_height=zmean.reshape(h, w).astype(np.float32),
        cell_of_point=flat,
        config=cfg,
    )


def _as_h(T, name: str) -> np.ndarray:
    """A finite ``(4, 4)`` transform from a ``(3, 4)`` or ``(4, 4)`` one (:func:`dynlcd._checks.as_transform`)."""
    from dynlcd._checks import as_transform

    return as_transform(T, name)


def project_points(xyz, P, Tr, image_shape, min_depth: float = 0.5):
    """Project sensor points into a camera image.

    Parameters
    ----------
    xyz : array_like, shape (N, 3)
        Points in the LiDAR frame (NaN rows are returned invalid).
    P : array_like, shape (3, 4)
        Camera projection matrix (rectified), e.g. KITTI ``P0`` or ``P2``.
    Tr : array_like, shape (3, 4) or (4, 4)
        LiDAR → (rectified) camera-0 transform.
    image_shape : tuple
        ``(H, W)`` (or ``(H, W, C)``) of the image.
    min_depth : float
        Points closer than this along the optical axis are invalid.

    Returns
    -------
    uv : ndarray, shape (N, 2), float64
        Pixel ``(x, y)``, origin at the centre of the top-left pixel (NaN if behind).
    depth : ndarray, shape (N,), float64
    valid : ndarray, shape (N,), bool
        In front of the camera and inside the image.
    """
    xyz = np.asarray(xyz, dtype=float)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise ValueError(f"xyz: expected shape (N, 3), got {xyz.shape}")
    P = np.asarray(P, dtype=float)
    if P.shape != (3, 4):
        raise ValueError(f"P: expected shape (3, 4), got {P.shape}")
    Tr = _as_h(Tr, "Tr")
    if len(image_shape) < 2:
        raise ValueError(f"image_shape: expected (H, W[, C]), got {image_shape}")
    h, w = int(image_shape[0]), int(image_shape[1])
    X = np.c_[xyz, np.ones(len(xyz))] @ Tr.T
    hom = X @ P.T
    depth = hom[:, 2]
    finite = np.isfinite(hom).all(axis=1)
    front = finite & (depth > min_depth)
    uv = np.full((len(xyz), 2), np.nan)
    uv[front] = hom[front, :2] / depth[front, None]
    u, v = uv[:, 0], uv[:, 1]
    with np.errstate(invalid="ignore"):
        valid = front & (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)
    return uv, depth, valid


@dataclass
class Alignment:
    """Where BEV cells land in a camera image.

    Attributes
    ----------
    bev_xy : ndarray, shape (P, 2)
        BEV pixels ``(col, row)`` that were aligned.
    xyz : ndarray, shape (P, 3)
        Their 3-D sensor points.
    uv : ndarray, shape (P, 2)
        Image pixels ``(x, y)``.
    depth : ndarray, shape (P,)
    valid : ndarray, shape (P,), bool
        Occupied cell, in front of the camera and inside the image.
    """

    bev_xy: np.ndarray
    xyz: np.ndarray
    uv: np.ndarray
    depth: np.ndarray
    valid: np.ndarray


def align_to_camera(bev: BevImage, P, Tr, image_shape, bev_xy=None, min_depth: float = 0.5,
                    search: int = 1) -> Alignment:
    """BEV-to-camera alignment of (selected) BEV cells.

    Parameters
    ----------
    bev : BevImage
    P, Tr, image_shape, min_depth
        As :func:`project_points`.
    bev_xy : array_like, shape (P, 2), optional
        BEV pixels ``(col, row)`` to align (e.g. keypoints); default all
        occupied cells.
    search : int
        See :meth:`BevImage.cell_points`: an empty cell borrows the mean height
        of occupied cells within this many cells (default 1, the 3 x 3 block).

    Returns
    -------
    Alignment
        Cells with no points within ``search`` (no height) are invalid.
    """
    if bev_xy is None:
        rows, cols = np.nonzero(bev.occupied)
        bev_xy = np.c_[cols, rows].astype(float)
    bev_xy = _points(bev_xy, "bev_xy", 2) if len(np.asarray(bev_xy)) else np.zeros((0, 2))
    xyz = bev.cell_points(bev_xy, search=search) if len(bev_xy) else np.zeros((0, 3))
    empty = ~np.isfinite(xyz[:, 2])
    xyz_safe = np.where(empty[:, None], np.nan, xyz)
    uv, depth, valid = project_points(np.nan_to_num(xyz_safe, nan=0.0), P, Tr, image_shape, min_depth)
    valid &= ~empty
    uv[empty] = np.nan
    return Alignment(bev_xy=bev_xy, xyz=xyz, uv=uv, depth=depth, valid=valid)


def edge_alignment_ratio(points, image, P, Tr, jump: float = 1.0, sigma: float = 1.0) -> float:
    """How well projected LiDAR depth edges fall on image edges (a calibration check).

    Points where the range jumps by more than ``jump`` metres against a scan
    neighbour (the foreground side of an object boundary) are projected with
    ``P`` and ``Tr``; the ratio of the mean image-gradient magnitude (Sobel,
    Gaussian-blurred by ``sigma`` pixels) at those points to the mean at the
    other projected points is returned. A correct calibration gives a ratio
    well above 1 and higher than any perturbed one (in the spirit of
    Levinson and Thrun's calibration score).

    Parameters
    ----------
    points : array_like, shape (N, 3+), float
        One scan in the order the sensor produced it (scan neighbours adjacent).
    image : ndarray, shape (H, W) or (H, W, 3)
    P, Tr
        As :func:`project_points`.

    Returns
    -------
    float
    """
    import cv2

    from dynlcd.features.base import check_image, to_gray

    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"points: expected shape (N, 3+), got {pts.shape}")
    img = to_gray(check_image(image, "image"))
    g = np.hypot(cv2.Sobel(img, cv2.CV_32F, 1, 0), cv2.Sobel(img, cv2.CV_32F, 0, 1))
    g = cv2.GaussianBlur(g, (0, 0), sigma)
    r = np.linalg.norm(pts[:, :3], axis=1)
    step = np.zeros(len(r))
    step[1:-1] = np.maximum(r[:-2] - r[1:-1], r[2:] - r[1:-1])
    edge = step > jump
    uv, _, valid = project_points(pts[:, :3], P, Tr, img.shape)
    ui = np.round(np.nan_to_num(uv)).astype(np.int64)
    on, off = valid & edge, valid & ~edge
    if on.sum() == 0 or off.sum() == 0:
        raise ValueError("points: no depth edges (or no other points) project into the image")
    return float(g[ui[on, 1], ui[on, 0]].mean() / g[ui[off, 1], ui[off, 0]].mean())
