"""A built-in local-feature extractor that needs no weights.

So that a fresh machine runs the whole book without the ALIKE weights:

- detector: Shi-Tomasi corners (smallest eigenvalue of the Gaussian-smoothed
  structure tensor), non-maximum suppression in a ``(2r + 1)`` window, a
  threshold relative to the strongest response, the ``max_keypoints``
  strongest kept, sub-pixel refinement by a parabola through the 3 x 3
  neighbourhood;
- descriptor: a dense, SIFT-like gradient-orientation histogram computed by
  convolution. Gradient magnitudes are split linearly between the two
  nearest of ``n_bins`` orientation bins (one image per bin); each bin image
  is box-filtered over a ``cell x cell`` window, giving a cell histogram
  centred on every pixel. The descriptor at ``(x, y)`` concatenates the
  histograms of a ``grid x grid`` layout of cells around it (bilinear
  samples of the filtered bin images, Gaussian-weighted by distance to the
  centre), then L2-normalises, clips at 0.2 and normalises again (Lowe).

Because the descriptor is a dense map, ``describe_at`` works at any pixel.
It is not rotation- or scale-invariant (one scale, upright), like ALIKE.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from dynlcd._presets import Presets
from dynlcd.features.base import Features, check_image, check_points

__all__ = ["BuiltinConfig", "PRESETS", "Builtin", "shi_tomasi", "orientation_maps"]


@dataclass(frozen=True)
class BuiltinConfig:
    """Settings of :class:`Builtin`.

    Attributes
    ----------
    sigma_d : float
        Gaussian smoothing (px) of the image before taking gradients.
    sigma_i : float
        Integration scale (px) of the structure tensor.
    nms_radius : int
        Non-maximum suppression radius (window ``2r + 1``).
    max_keypoints : int
        Keep at most this many, strongest first.
    rel_threshold : float
        Keep corners whose response exceeds this fraction of the strongest.
    border : int
        No keypoints closer than this to the image edge.
    n_bins : int
        Orientation bins over 360 degrees.
    cell : int
        Cell width in pixels.
    grid : int
        Cells per side; the descriptor size is ``grid**2 * n_bins``.
    clip : float
        Lowe's clipping of the normalised descriptor.
    """

    sigma_d: float = 1.0
    sigma_i: float = 2.0
    nms_radius: int = 3
    max_keypoints: int = 2000
    rel_threshold: float = 0.01
    border: int = 8
    n_bins: int = 8
    cell: int = 5
    grid: int = 4
    clip: float = 0.2

    def __post_init__(self):
        for name in ("nms_radius", "max_keypoints", "n_bins", "cell", "grid"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: expected >= 1, got {getattr(self, name)}")
        if not 0 <= self.rel_threshold < 1:
            raise ValueError(f"rel_threshold: expected a value in [0, 1), got {self.rel_threshold}")

    @property
    def dim(self) -> int:
        return self.grid * self.grid * self.n_bins


#: Named presets: ``default`` for camera images (20 px patch), ``bev`` for
#: small bird's-eye-view rasters (12 px patch, finer NMS).
PRESETS: Presets[BuiltinConfig] = Presets("built-in extractor", {
    "default": BuiltinConfig(),
    "bev": BuiltinConfig(sigma_d=0.7, sigma_i=1.5, nms_radius=2, cell=3, border=4),
})


def shi_tomasi(gray: np.ndarray, sigma_d: float = 1.0, sigma_i: float = 2.0) -> np.ndarray:
    """Smallest eigenvalue of the structure tensor, per pixel.

    Parameters
    ----------
    gray : ndarray, shape (H, W), float32 in [0, 1]

    Returns
    -------
    ndarray, shape (H, W), float32, >= 0
    """
    g = ndimage.gaussian_filter(gray, sigma_d, mode="nearest")
    gy, gx = np.gradient(g)
    a = ndimage.gaussian_filter(gx * gx, sigma_i, mode="nearest")
    b = ndimage.gaussian_filter(gx * gy, sigma_i, mode="nearest")
    c = ndimage.gaussian_filter(gy * gy, sigma_i, mode="nearest")
    lam = 0.5 * (a + c) - np.sqrt(0.25 * (a - c) ** 2 + b * b)
    return np.maximum(lam, 0).astype(np.float32)


def orientation_maps(gray: np.ndarray, n_bins: int = 8, sigma_d: float = 1.0, cell: int = 5) -> np.ndarray:
    """Cell histograms of gradient orientation centred on every pixel.

    Parameters
    ----------
    gray : ndarray, shape (H, W), float32

    Returns
    -------
    ndarray, shape (n_bins, H, W), float32
        Bin k holds the gradient magnitude (split linearly between the two
        nearest bins) summed over the ``cell x cell`` window around the pixel.
    """
    g = ndimage.gaussian_filter(gray, sigma_d, mode="nearest")
    gy, gx = np.gradient(g)
    mag = np.hypot(gx, gy)
    pos = (np.arctan2(gy, gx) % (2 * np.pi)) / (2 * np.pi) * n_bins  # in [0, n_bins)
    lo = np.floor(pos).astype(np.int64) % n_bins
    frac = (pos - np.floor(pos)).astype(np.float32)
    maps = np.zeros((n_bins,) + gray.shape, np.float32)
    for k in range(n_bins):
        maps[k] = np.where(lo == k, mag * (1 - frac), 0) + np.where((lo + 1) % n_bins == k, mag * frac, 0)
    # box filter: the sum over a cell becomes a per-pixel map
    return ndimage.uniform_filter(maps, size=(1, cell, cell), mode="nearest") * float(cell * cell)


class Builtin:
    """Corner detector + dense gradient-histogram descriptor; needs no weights.

    Parameters
    ----------
    config : BuiltinConfig or str, optional
        A config or a preset name (:data:`PRESETS`); default ``"default"``.
    **overrides
        Fields of :class:`BuiltinConfig` to change, e.g. ``max_keypoints=500``.

    Notes
    -----
    Implements :class:`dynlcd.features.base.Extractor`: ``name == "builtin"``,
    ``dim == grid**2 * n_bins`` (128 by default). The dense maps of the last
    image are cached, so ``describe_at`` after ``extract`` on the same image
    is cheap.
    """

    name = "builtin"

    def __init__(self, config: BuiltinConfig | str | None = None, **overrides):
        if config is None:
            config = "default"
        self.config = PRESETS.resolve(config, **overrides)
        self.dim = self.config.dim
        self._cache: tuple | None = None

    def __repr__(self) -> str:
        return f"Builtin({self.config})"

    def clear_cache(self) -> None:
        """Forget the dense maps of the last image."""
        self._cache = None

    def _maps(self, image: np.ndarray):
        gray = check_image(image, "image", channels=1)
        key = hashlib.blake2b(gray.tobytes(), digest_size=16).digest() + bytes(str(gray.shape), "ascii")
        hit = self._cache  # read once: another thread may replace the cache (one assignment, never mutated)
        if hit is None or hit[0] != key:
            c = self.config
            hit = (key, gray, shi_tomasi(gray, c.sigma_d, c.sigma_i), orientation_maps(gray, c.n_bins, c.sigma_d, c.cell))
            self._cache = hit
        return hit[1:]

    def detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Corners: ``keypoints (N, 2)`` float32 x, y and ``scores (N,)`` float32, strongest first."""
        _, resp, _ = self._maps(image)
        c = self.config
        h, w = resp.shape
        peak = resp == ndimage.maximum_filter(resp, size=2 * c.nms_radius + 1, mode="constant")
        top = float(resp.max())
        peak &= resp > max(c.rel_threshold * top, 1e-12)
        b = c.border
        peak[:b, :] = False
        peak[h - b :, :] = False
        peak[:, :b] = False
        peak[:, w - b :] = False
        ys, xs = np.nonzero(peak)
        s = resp[ys, xs]
        order = np.lexsort((xs, ys, -s))[: c.max_keypoints]  # strongest first, ties by position
        ys, xs, s = ys[order], xs[order], s[order]
        kp = np.stack([xs, ys], axis=1).astype(np.float32)
        if len(kp):
            # parabola through the 3x3 neighbourhood, separately in x and y
            yc, xc = np.clip(ys, 1, h - 2), np.clip(xs, 1, w - 2)
            for axis, (m, p) in enumerate(
                [(resp[yc, xc - 1], resp[yc, xc + 1]), (resp[yc - 1, xc], resp[yc + 1, xc])]
            ):
                den = m - 2 * resp[yc, xc] + p
                off = np.where(den < 0, 0.5 * (m - p) / np.where(den < 0, den, -1), 0.0)
                kp[:, axis] += np.clip(off, -0.5, 0.5).astype(np.float32)
        return kp, s.astype(np.float32)

    def _describe(self, maps: np.ndarray, pts: np.ndarray) -> np.ndarray:
        c = self.config
        if len(pts) == 0:
            return np.zeros((0, self.dim), np.float32)
        nb, h, w = maps.shape
        centres = (np.arange(c.grid) - (c.grid - 1) / 2) * c.cell  # cell centre offsets
        oy, ox = np.meshgrid(centres, centres, indexing="ij")
        oy, ox = oy.ravel(), ox.ravel()  # (G,), row-major cells
        sigma = 0.5 * c.grid * c.cell  # Gaussian window: half the patch width
        wgt = np.exp(-(ox**2 + oy**2) / (2 * sigma**2)).astype(np.float32)
        px = pts[:, 0, None] + ox[None]  # (P, G)
        py = pts[:, 1, None] + oy[None]
        g = len(ox)
        # one bilinear lookup for every (point, cell, bin)
        coords = np.stack(
            [
                np.broadcast_to(np.arange(nb)[None, None, :], (len(pts), g, nb)),
                np.broadcast_to(py[:, :, None], (len(pts), g, nb)),
                np.broadcast_to(px[:, :, None], (len(pts), g, nb)),
            ]
        ).reshape(3, -1)
        v = ndimage.map_coordinates(maps, coords, order=1, mode="nearest").reshape(len(pts), g, nb)
        v = (v * wgt[None, :, None]).reshape(len(pts), -1) + 1e-8  # a flat patch gives the uniform vector
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        np.minimum(v, c.clip, out=v)
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        return v.astype(np.float32)

    def extract(self, image: np.ndarray) -> Features:
        """Detect corners and describe them.

        Parameters
        ----------
        image : ndarray, (H, W) or (H, W, 3), uint8 or float in [0, 1]

        Returns
        -------
        Features
            keypoints (N, 2), descriptors (N, dim) unit rows, scores (N,).
        """
        kp, s = self.detect(image)
        _, _, maps = self._maps(image)
        return Features(keypoints=kp, descriptors=self._describe(maps, kp), scores=s)

    def describe_at(self, image: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Descriptors at pixel locations ``points (P, 2)`` x, y: ``(P, dim)`` float32 unit rows."""
        pts = check_points(points)
        _, _, maps = self._maps(image)
        if len(pts) == 0:
            return np.zeros((0, self.dim), np.float32)
        return self._describe(maps, pts)
