"""SURF on integral images: Fast-Hessian detector and the 64/128-D descriptor.

OpenCV's pip wheels ship no SURF, so this is our own implementation of
{Bay et al. 2008}, vectorised in numpy (loops only over octaves, scale layers
and keypoint batches, never over pixels).

Units
    The same as OpenCV's ``cv2.xfeatures2d.SURF_create(hessianThreshold)``
    and RTAB-Map's ``SURF/HessianThreshold``. The image is 8-bit:
    intensities are integers 0..255 (a float image in [0, 1] is scaled and
    rounded). Each box of a filter is divided by its own
    area, so ``D`` is a difference of mean intensities: the 9x9 ``Dyy`` is
    (top - 2 middle + bottom) of three 5-wide, 3-tall boxes over 15 pixels
    each, ``Dxy`` is four 3x3 boxes over 9 pixels each. The response is
    ``det(H) = Dxx Dyy - (0.9 Dxy)^2`` of these means, and the Hessian
    threshold is compared with it. (Dividing the whole filter by its square
    area instead gives a det(H) 23-29 times smaller at the same image.)

Detector (Fast-Hessian)
    The second derivatives of a Gaussian are approximated by box filters on
    the integral image. A filter of size ``L`` (9, 15, 21, 27 in the first
    octave) stands for a Gaussian of scale ``s = 1.2 L / 9``. Octave ``o``
    (0-based) uses sizes ``3 (2^(o+1) (i+1) + 1)`` for interval ``i`` (Bay et
    al.'s sizes; OpenCV doubles the first octave's instead) and samples the
    image every ``2^o * init_sample`` pixels. Extrema are local maxima over
    the 3x3x3 (scale, y, x) neighbourhood above the Hessian threshold, refined
    to sub-pixel / sub-scale by fitting a 3-D quadratic. (On a Gaussian blob
    of standard deviation b these box filters peak at the nominal scale
    s ~ 0.7 b, not at b as exact Gaussian derivatives do; the ratio is the
    same at every size, so detection stays scale-covariant.)

Orientation
    Haar-wavelet responses of side ``4s`` at the 109 sample points of spacing
    ``s`` inside a circle of radius ``6s``, Gaussian weighted (sigma ``2s``); a
    window of angle pi/3 slides around the circle (step 5 degrees) and the
    longest summed vector gives the orientation. A response belongs to the
    12 windows whose start lies in the 60 degrees before its angle (angles
    binned in 5-degree steps).

Descriptor
    A ``20s`` square oriented along the keypoint, 4x4 sub-regions of 5x5 samples
    (spacing ``s``), Haar responses of side ``2s`` rotated into the keypoint
    frame and Gaussian weighted (sigma ``3.3s``); per sub-region
    ``(sum dx, sum dy, sum |dx|, sum |dy|)`` (64-D) or, extended, the sums split
    by the sign of the other response (128-D); L2-normalised.

Two paths, one output
    Every box sum is a sum of integers (exact in float64), so the order in
    which it is formed cannot change a result. The default path forms the
    first octave's boxes with OpenCV's running-sum ``boxFilter`` and each Haar
    response from eight shared integral-image corners; ``SurfConfig(fast=False)``
    forms every box from its own four corners (the reference). The two give
    the same bytes (tested).

References: H. Bay, A. Ess, T. Tuytelaars, L. Van Gool, "Speeded-Up Robust
Features (SURF)", CVIU 110(3), 2008.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from dynlcd._checks import check_int, check_positive
from dynlcd._presets import Presets
from dynlcd.features.base import Features, check_image, check_points

# the homography evaluation protocol lives in dynlcd.features.evaluation; re-exported here
from dynlcd.features.evaluation import matching_score, repeatability, warp_homography

__all__ = [
    "SurfConfig",
    "Surf",
    "integral_image",
    "box_sum",
    "haar_responses",
    "hessian_responses",
    "filter_size",
    "detect",
    "orientations",
    "describe",
    "window_contrast",
    "gray255",
    "PRESETS",
    "warp_homography",
    "repeatability",
    "matching_score",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SurfConfig:
    """Settings of :class:`Surf`.

    Attributes
    ----------
    hessian_threshold : float
        Minimum det(H) of an extremum, in OpenCV's units (8-bit image, each box
        divided by its own area; see the module docstring). OpenCV's default
        is 100; RTAB-Map's ``SURF/HessianThreshold`` default is 500.
    n_octaves : int
        Octaves of the scale space (Bay et al. and OpenCV: 4).
    n_intervals : int
        Filter sizes per octave (Bay et al.: 4, OpenCV ``nOctaveLayers`` + 2);
        ``n_intervals - 2`` of them can hold an extremum.
    init_sample : int
        Sampling step of the first octave in pixels (doubles per octave).
    upright : bool
        U-SURF: skip the orientation (angle 0).
    extended : bool
        128-D descriptor instead of 64-D.
    max_features : int
        Keep the strongest this many keypoints (0: all). RTAB-Map's
        ``Kp/MaxFeatures`` default is 500.
    describe_scale : float
        Scale ``s`` (pixels) used by :meth:`Surf.describe_at`.
    batch : int
        Keypoints described per vectorised batch (memory bound).
    fast : bool
        Running-sum box filters and shared Haar corners (default); False: the
        reference path, one integral-image lookup per box corner. Same output.
    """

    hessian_threshold: float = 100.0
    n_octaves: int = 4
    n_intervals: int = 4
    init_sample: int = 1
    upright: bool = False
    extended: bool = False
    max_features: int = 0
    describe_scale: float = 2.0
    batch: int = 512
    fast: bool = True

    def __post_init__(self):
        check_positive(self.hessian_threshold, "hessian_threshold", allow_zero=True)
        check_int(self.n_octaves, "n_octaves", minimum=1)
        check_int(self.n_intervals, "n_intervals", minimum=3)
        check_int(self.init_sample, "init_sample", minimum=1)
        check_positive(self.describe_scale, "describe_scale")
        check_int(self.max_features, "max_features", minimum=0)
        check_int(self.batch, "batch", minimum=1)


#: Named settings: ``"surf"`` (OpenCV's defaults: threshold 100, 4 octaves,
#: 2 layers), ``"usurf"`` (upright), ``"surf128"`` (extended), ``"rtabmap"``
#: (RTAB-Map's defaults: ``SURF/HessianThreshold`` 500, ``Kp/MaxFeatures`` 500).
PRESETS: Presets[SurfConfig] = Presets("SURF", {
    "surf": SurfConfig(),
    "usurf": SurfConfig(upright=True),
    "surf128": SurfConfig(extended=True),
    "rtabmap": SurfConfig(hessian_threshold=500.0, max_features=500),
})


# ----------------------------------------------------------------------------
# integral image and box sums


def gray255(image: np.ndarray, name: str = "image") -> np.ndarray:
    """An image as 8-bit intensities in float64 (integers 0..255), as OpenCV's SURF sees it.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3), uint8 or float in [0, 1]

    Returns
    -------
    ndarray, shape (H, W), float64, integer values
    """
    g = check_image(image, name, channels=1)
    return np.rint(np.clip(g.astype(np.float64), 0.0, 1.0) * 255.0)


def integral_image(gray: np.ndarray) -> np.ndarray:
    """Summed-area table with a zero first row and column.

    Parameters
    ----------
    gray : ndarray, shape (H, W), float

    Returns
    -------
    ndarray, shape (H + 1, W + 1), float64
        ``ii[r, c]`` is the sum of ``gray[:r, :c]``.
    """
    gray = np.asarray(gray, dtype=np.float64)
    if gray.ndim != 2:
        raise ValueError(f"gray: expected shape (H, W), got {gray.shape}")
    ii = np.zeros((gray.shape[0] + 1, gray.shape[1] + 1), dtype=np.float64)
    np.cumsum(np.cumsum(gray, axis=0), axis=1, out=ii[1:, 1:])
    return ii


def box_sum(ii: np.ndarray, r0, c0, r1, c1) -> np.ndarray:
    """Sum of pixels in rows ``[r0, r1)`` and columns ``[c0, c1)`` (arrays broadcast).

    Indices are clipped to the image, so pixels outside count as zero.
    """
    h, w = ii.shape[0] - 1, ii.shape[1] - 1
    r0 = np.clip(r0, 0, h)
    r1 = np.clip(r1, 0, h)
    c0 = np.clip(c0, 0, w)
    c1 = np.clip(c1, 0, w)
    return ii[r1, c1] - ii[r0, c1] - ii[r1, c0] + ii[r0, c0]


class _PaddedIntegral:
    """An integral image padded by edge replication so that regular grids of
    box sums are strided slices (views), with the same clipping as :func:`box_sum`."""

    def __init__(self, ii: np.ndarray, pad: int):
        self.pad = pad
        self.h, self.w = ii.shape[0] - 1, ii.shape[1] - 1
        self.p = np.pad(ii, pad, mode="edge")

    def corner(self, rows: slice, cols: slice, dr: int, dc: int) -> np.ndarray:
        p = self.pad
        return self.p[rows.start + p + dr : rows.stop + p + dr : rows.step,
                      cols.start + p + dc : cols.stop + p + dc : cols.step]

    def box(self, rows: slice, cols: slice, r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
        """Box sums for pixel rows ``[r + r0, r + r1)``, columns ``[c + c0, c + c1)`` on a grid."""
        return (self.corner(rows, cols, r1, c1) - self.corner(rows, cols, r0, c1)
                - self.corner(rows, cols, r1, c0) + self.corner(rows, cols, r0, c0))


class _RunningBoxes:
    """Box sums at every pixel by OpenCV's running-sum ``boxFilter`` on a zero-padded image
    (step-1 grids only); the same numbers as :class:`_PaddedIntegral` for integer images."""

    def __init__(self, gray: np.ndarray, pad: int):
        self.pad = pad
        self.h, self.w = gray.shape
        self.p = np.pad(np.asarray(gray, np.float64), pad)
        self._cache: dict[tuple[int, int], np.ndarray] = {}

    def box(self, rows: slice, cols: slice, r0: int, c0: int, r1: int, c1: int) -> np.ndarray:
        import cv2

        kh, kw = r1 - r0, c1 - c0
        key = (kh, kw)
        if key not in self._cache:  # box of kh x kw starting at each pixel of the padded image
            self._cache[key] = cv2.boxFilter(self.p, cv2.CV_64F, (kw, kh), anchor=(0, 0), normalize=False,
                                             borderType=cv2.BORDER_CONSTANT)
        out = self._cache[key]
        p = self.pad
        return out[p + r0 : p + r0 + self.h, p + c0 : p + c0 + self.w]


def filter_size(octave: int, interval: int) -> int:
    """Box-filter side ``3 (2^(octave+1) (interval+1) + 1)``: 9, 15, 21, 27, then 15, 27, 39, 51, ..."""
    return 3 * ((2 ** (octave + 1)) * (interval + 1) + 1)


def _hessian_grid(boxes, size: int, rows: slice, cols: slice, out: np.ndarray) -> None:
    """det(H) (OpenCV units) of a filter of side ``size`` on a pixel grid, written into ``out``."""
    lobe = size // 3
    b = (size - 1) // 2  # half side
    half = (lobe - 1) // 2
    inv_long = 1.0 / (lobe * (2 * lobe - 1))  # area of one lobe of Dxx / Dyy
    inv_sq = 1.0 / (lobe * lobe)  # area of one lobe of Dxy
    # Dyy: top + bottom - 2 middle = full box (size tall, 2 lobe - 1 wide) - 3 middle
    dyy = boxes.box(rows, cols, -half, -lobe + 1, half + 1, lobe) * -3.0
    dyy += boxes.box(rows, cols, -b, -lobe + 1, b + 1, lobe)
    dyy *= inv_long
    dxx = boxes.box(rows, cols, -lobe + 1, -half, lobe, half + 1) * -3.0
    dxx += boxes.box(rows, cols, -lobe + 1, -b, lobe, b + 1)
    dxx *= inv_long
    # Dxy: four lobe x lobe boxes around the centre, one-pixel gap
    dxy = boxes.box(rows, cols, -lobe, -lobe, 0, 0) + boxes.box(rows, cols, 1, 1, lobe + 1, lobe + 1)
    dxy -= boxes.box(rows, cols, -lobe, 1, 0, lobe + 1)
    dxy -= boxes.box(rows, cols, 1, -lobe, lobe + 1, 0)
    dxy *= 0.9 * inv_sq
    np.multiply(dxx, dyy, out=out)
    dxy *= dxy
    out -= dxy


def _trace_sign(ii: np.ndarray, size: int, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Sign of Dxx + Dyy (the Laplacian) of a filter of side ``size`` at pixels (r, c): int8."""
    lobe = size // 3
    b = (size - 1) // 2
    half = (lobe - 1) // 2
    dyy = box_sum(ii, r - b, c - lobe + 1, r + b + 1, c + lobe) - 3.0 * box_sum(
        ii, r - half, c - lobe + 1, r + half + 1, c + lobe)
    dxx = box_sum(ii, r - lobe + 1, c - b, r + lobe, c + b + 1) - 3.0 * box_sum(
        ii, r - lobe + 1, c - half, r + lobe, c + half + 1)
    return np.sign(dxx + dyy).astype(np.int8)


def hessian_responses(gray255: np.ndarray, config: SurfConfig = SurfConfig()):
    """Fast-Hessian responses of every octave.

    Parameters
    ----------
    gray255 : ndarray, shape (H, W), float
        Grey image in 0..255 (integers for the two paths to agree bit for bit).

    Returns
    -------
    list of dict
        One per octave: ``"det"`` (n_intervals, Hg, Wg) float64 in OpenCV's
        units, ``"sizes"`` (n_intervals,) int, ``"step"`` int (grid spacing
        in pixels).
    """
    gray255 = np.asarray(gray255, dtype=np.float64)
    if gray255.ndim != 2:
        raise ValueError(f"gray255: expected shape (H, W), got {gray255.shape}")
    ii = integral_image(gray255)
    h, w = gray255.shape
    top = filter_size(config.n_octaves - 1, config.n_intervals - 1)
    pii = _PaddedIntegral(ii, top // 2 + 2)
    run = None
    out = []
    for o in range(config.n_octaves):
        step = config.init_sample * 2 ** o
        sizes = [filter_size(o, i) for i in range(config.n_intervals)]
        if sizes[-1] > min(h, w):
            break
        rows, cols = slice(0, h, step), slice(0, w, step)
        boxes: _PaddedIntegral | _RunningBoxes = pii
        if config.fast and step == 1:
            run = run or _RunningBoxes(gray255, sizes[-1] // 2 + 2)
            boxes = run
        det = np.empty((len(sizes), len(range(0, h, step)), len(range(0, w, step))))
        for i, s in enumerate(sizes):
            _hessian_grid(boxes, s, rows, cols, det[i])
        out.append({"det": det, "sizes": np.array(sizes), "step": step})
    return out


# ----------------------------------------------------------------------------
# detection


_NEIGHBOURS = [(dk, dr, dc) for dk in (-1, 0, 1) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dk, dr, dc) != (0, 0, 0)]


def _local_maxima(det: np.ndarray, threshold: float, border: np.ndarray) -> tuple:
    """(layer, row, col) of strict 3x3x3 maxima above ``threshold`` in layers 1..n-2.

    ``border[k]`` is the grid margin that layer ``k``'s neighbourhood needs.
    Only the cells above the threshold are compared with their 26 neighbours.
    """
    n, hg, wg = det.shape
    found = []
    for k in range(1, n - 1):
        m = int(border[k])
        if hg - 2 * m < 1 or wg - 2 * m < 1:
            continue
        r, c = np.nonzero(det[k, m:hg - m, m:wg - m] > threshold)
        r, c = r + m, c + m
        if len(r):
            v = det[k, r, c]
            ok = np.ones(len(r), bool)
            for dk, dr, dc in _NEIGHBOURS:
                ok &= v > det[k + dk, r + dr, c + dc]
            r, c = r[ok], c[ok]
        found.append((np.full(len(r), k), r, c))
    if not found:
        return (np.zeros(0, int),) * 3
    return tuple(np.concatenate(x) for x in zip(*found, strict=True))


def _interpolate(det: np.ndarray, k, r, c):
    """Fit a 3-D quadratic at (k, r, c); returns offsets (K, 3) as (dlayer, drow, dcol) and value."""
    d = lambda dk, dr, dc: det[k + dk, r + dr, c + dc]  # noqa: E731
    v = d(0, 0, 0)
    g = np.stack([(d(1, 0, 0) - d(-1, 0, 0)) / 2, (d(0, 1, 0) - d(0, -1, 0)) / 2,
                  (d(0, 0, 1) - d(0, 0, -1)) / 2], axis=1)
    hkk = d(1, 0, 0) + d(-1, 0, 0) - 2 * v
    hrr = d(0, 1, 0) + d(0, -1, 0) - 2 * v
    hcc = d(0, 0, 1) + d(0, 0, -1) - 2 * v
    hkr = (d(1, 1, 0) - d(1, -1, 0) - d(-1, 1, 0) + d(-1, -1, 0)) / 4
    hkc = (d(1, 0, 1) - d(1, 0, -1) - d(-1, 0, 1) + d(-1, 0, -1)) / 4
    hrc = (d(0, 1, 1) - d(0, 1, -1) - d(0, -1, 1) + d(0, -1, -1)) / 4
    H = np.stack([np.stack([hkk, hkr, hkc], -1), np.stack([hkr, hrr, hrc], -1),
                  np.stack([hkc, hrc, hcc], -1)], axis=1)
    ok = np.abs(np.linalg.det(H)) > 1e-12
    off = np.zeros_like(g)
    if ok.any():
        off[ok] = -np.linalg.solve(H[ok], g[ok][..., None])[..., 0]
    off[~ok] = np.inf
    value = v + 0.5 * np.einsum("ki,ki->k", g, off * np.isfinite(off))
    return off, value


def detect(gray255: np.ndarray, config: SurfConfig = SurfConfig()):
    """Fast-Hessian keypoints.

    Parameters
    ----------
    gray255 : ndarray, shape (H, W), float
        Grey image in 0..255.
    config : SurfConfig
        ``hessian_threshold`` in OpenCV's units.

    Returns
    -------
    xy : ndarray, shape (N, 2), float64
        Sub-pixel ``(x, y)``.
    scale : ndarray, shape (N,), float64
        SURF scale ``s = 1.2 L / 9`` of the interpolated filter side ``L``.
    response : ndarray, shape (N,), float64
        Interpolated det(H) (OpenCV units).
    laplacian : ndarray, shape (N,), int8
        Sign of the trace of H (bright blob -1 / dark blob +1).
    """
    xs, ss, vs, ls = [], [], [], []
    ii = None
    for oct_ in hessian_responses(gray255, config):
        det, sizes, step = oct_["det"], oct_["sizes"], oct_["step"]
        # grid margin so the filter one layer up fits in the image
        border = np.r_[sizes[1:], sizes[-1]] // 2 // step + 1
        k, r, c = _local_maxima(det, config.hessian_threshold, border)
        if len(k) == 0:
            continue
        off, value = _interpolate(det, k, r, c)
        keep = np.all(np.abs(off) < 0.5, axis=1)
        k, r, c, off, value = k[keep], r[keep], c[keep], off[keep], value[keep]
        size_step = sizes[1] - sizes[0]
        xs.append(np.c_[(c + off[:, 2]) * step, (r + off[:, 1]) * step])
        ss.append(1.2 * (sizes[k] + off[:, 0] * size_step) / 9.0)
        vs.append(value)
        if ii is None:
            ii = integral_image(gray255)
        lap: np.ndarray = np.zeros(len(k), np.int8)
        for kk in np.unique(k):
            sel = k == kk
            lap[sel] = _trace_sign(ii, int(sizes[kk]), r[sel] * step, c[sel] * step)
        ls.append(lap)
    if not xs:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, np.int8)
    xy, scale, resp, lap = np.concatenate(xs), np.concatenate(ss), np.concatenate(vs), np.concatenate(ls)
    order = np.lexsort((xy[:, 1], xy[:, 0], -resp))  # strongest first; ties by position
    if config.max_features:
        order = order[: config.max_features]
    return xy[order], scale[order], resp[order], lap[order]


# ----------------------------------------------------------------------------
# Haar wavelets, orientation, descriptor


def haar_responses(ii: np.ndarray, x: np.ndarray, y: np.ndarray, side: np.ndarray, *, fast: bool = True):
    """Haar responses (dx, dy) of square side ``side`` centred at (x, y); arrays broadcast.

    ``dx`` = right half - left half, ``dy`` = bottom half - top half, sums of
    intensities (not divided by the area). ``fast`` reads the eight distinct
    corners once; otherwise each of the four boxes reads its own four (the
    reference). Both are exact for an integer image.

    Parameters
    ----------
    ii : ndarray, shape (H + 1, W + 1), float64
        Integral image.
    x, y : ndarray, float
        Centres (rounded to the nearest pixel).
    side : ndarray, int
        Side of the square (even; at least 2).

    Returns
    -------
    dx, dy : ndarray, float64, the broadcast shape
    """
    half = np.maximum(side // 2, 1)
    r = np.rint(y).astype(np.int64)
    c = np.rint(x).astype(np.int64)
    r0, c0 = r - half, c - half
    r1, c1 = r + half, c + half
    if not fast:
        dx = box_sum(ii, r0, c, r1, c1) - box_sum(ii, r0, c0, r1, c)
        dy = box_sum(ii, r, c0, r1, c1) - box_sum(ii, r0, c0, r, c1)
        return dx, dy
    h, w = ii.shape[0] - 1, ii.shape[1] - 1
    w1 = w + 1
    flat = ii.ravel()
    R0, R, R1 = (np.clip(v, 0, h) * w1 for v in (r0, r, r1))
    C0, C, C1 = (np.clip(v, 0, w) for v in (c0, c, c1))
    a11, a01, a10, a00 = flat[R1 + C1], flat[R0 + C1], flat[R1 + C0], flat[R0 + C0]
    a1c, a0c, ar1, ar0 = flat[R1 + C], flat[R0 + C], flat[R + C1], flat[R + C0]
    # the same expressions as box_sum, so the same numbers
    dx = (a11 - a01 - a1c + a0c) - (a1c - a0c - a10 + a00)
    dy = (a11 - ar1 - a10 + ar0) - (ar1 - a01 - ar0 + a00)
    return dx, dy


def _gauss(d2, sigma):
    return np.exp(-d2 / (2.0 * sigma * sigma))


# 109 sample offsets of the orientation circle (radius 6, spacing 1, in units of s)
_oi, _oj = np.mgrid[-6:7, -6:7]
_ORI_MASK = _oi ** 2 + _oj ** 2 < 36
_ORI_U = _oj[_ORI_MASK].astype(np.float64)  # x offsets
_ORI_V = _oi[_ORI_MASK].astype(np.float64)  # y offsets
_ORI_W = _gauss(_ORI_U ** 2 + _ORI_V ** 2, 2.0)  # sigma = 2s
_ORI_BINS = 72  # window starts every 5 degrees
_ORI_SPAN = 12  # a pi/3 window covers 12 of them


def orientations(ii: np.ndarray, xy: np.ndarray, scale: np.ndarray, batch: int = 512, *,
                 fast: bool = True) -> np.ndarray:
    """Dominant orientation (radians, in [-pi, pi]) of each keypoint.

    Parameters
    ----------
    ii : ndarray, shape (H + 1, W + 1)
        Integral image.
    xy : ndarray, shape (N, 2)
    scale : ndarray, shape (N,)
    batch : int
        Keypoints per vectorised batch.
    fast : bool
        Haar path (see :func:`haar_responses`).

    Returns
    -------
    ndarray, shape (N,), float64
    """
    out = np.zeros(len(xy))
    step = 2 * np.pi / _ORI_BINS
    for s0 in range(0, len(xy), batch):
        p, s = xy[s0:s0 + batch], scale[s0:s0 + batch]
        nb = len(p)
        px = p[:, :1] + _ORI_U[None] * s[:, None]
        py = p[:, 1:] + _ORI_V[None] * s[:, None]
        side = np.maximum(2 * np.rint(2 * s), 2).astype(np.int64)[:, None]  # 4s
        dx, dy = haar_responses(ii, px, py, side, fast=fast)
        dx, dy = dx * _ORI_W, dy * _ORI_W
        # 5-degree bin of each response's angle in [0, 2 pi)
        b = np.minimum((np.mod(np.arctan2(dy, dx), 2 * np.pi) / step).astype(np.int64), _ORI_BINS - 1)
        flat = (b + _ORI_BINS * np.arange(nb)[:, None]).ravel()
        hx = np.bincount(flat, dx.ravel(), nb * _ORI_BINS).reshape(nb, _ORI_BINS)
        hy = np.bincount(flat, dy.ravel(), nb * _ORI_BINS).reshape(nb, _ORI_BINS)
        # window starting at bin w sums bins w .. w + 11 (circular)
        cx = np.concatenate([np.zeros((nb, 1)), np.cumsum(np.concatenate([hx, hx[:, :_ORI_SPAN]], 1), 1)], 1)
        cy = np.concatenate([np.zeros((nb, 1)), np.cumsum(np.concatenate([hy, hy[:, :_ORI_SPAN]], 1), 1)], 1)
        sx = cx[:, _ORI_SPAN:_ORI_SPAN + _ORI_BINS] - cx[:, :_ORI_BINS]
        sy = cy[:, _ORI_SPAN:_ORI_SPAN + _ORI_BINS] - cy[:, :_ORI_BINS]
        best = np.argmax(sx * sx + sy * sy, axis=1)
        idx = np.arange(nb)
        out[s0:s0 + batch] = np.arctan2(sy[idx, best], sx[idx, best])
    return out


# 20 x 20 samples of the descriptor window, spacing 1, centred (units of s), row-major (v, u)
_DK = np.arange(20) - 9.5
_DV, _DU = np.meshgrid(_DK, _DK, indexing="ij")  # row (v) and column (u) offsets
_DU, _DV = _DU.ravel(), _DV.ravel()
_D_W = _gauss(_DU ** 2 + _DV ** 2, 3.3)  # sigma = 3.3 s


_D_ONEHOT = np.eye(16)[((_DV + 10) // 5).astype(int) * 4 + ((_DU + 10) // 5).astype(int)]  # (400, 16)


def _region_sums(parts) -> np.ndarray:
    """Per-sample features, each (B, 400) -> (B, 16 * F) sums over the 4x4 sub-regions of 5x5 samples,
    ordered region-major (region * F + feature)."""
    return np.stack([f @ _D_ONEHOT for f in parts], axis=-1).reshape(len(parts[0]), -1)


def describe(ii: np.ndarray, xy: np.ndarray, scale: np.ndarray, angle: np.ndarray,
             extended: bool = False, batch: int = 512, *, fast: bool = True, return_contrast: bool = False):
    """SURF descriptors at given keypoints.

    Parameters
    ----------
    ii : ndarray, shape (H + 1, W + 1)
        Integral image.
    xy : ndarray, shape (N, 2)
    scale : ndarray, shape (N,)
        SURF scale ``s`` (pixels).
    angle : ndarray, shape (N,)
        Orientation in radians (0 for U-SURF).
    extended : bool
        128-D instead of 64-D.
    batch : int
        Keypoints per vectorised batch.
    fast : bool
        Haar path (see :func:`haar_responses`).
    return_contrast : bool
        Also return :func:`window_contrast` of each window (for upright
        descriptors; the same numbers, without a second pass).

    Returns
    -------
    ndarray, shape (N, 64) or (N, 128), float32, L2-normalised rows
        Order per sub-region (row-major over the 4x4 grid in the keypoint
        frame): ``(sum dx, sum dy, sum |dx|, sum |dy|)``; extended:
        ``(sum dx, sum |dx|)`` for dy < 0 and dy >= 0, then ``(sum dy, sum |dy|)`` for
        dx < 0 and dx >= 0.
    """
    n = len(xy)
    dim = 128 if extended else 64
    out = np.zeros((n, dim), dtype=np.float32)
    contrast = np.zeros(n)
    for s0 in range(0, n, batch):
        p, s, a = xy[s0:s0 + batch], scale[s0:s0 + batch], angle[s0:s0 + batch]
        co, si = np.cos(a)[:, None], np.sin(a)[:, None]
        u, v = _DU[None] * s[:, None], _DV[None] * s[:, None]
        px = p[:, :1] + co * u - si * v
        py = p[:, 1:] + si * u + co * v
        side = np.maximum(2 * np.rint(s), 2).astype(np.int64)[:, None]  # 2s
        hx, hy = haar_responses(ii, px, py, side, fast=fast)
        # rotate responses into the keypoint frame, weight
        dx = (co * hx + si * hy) * _D_W
        dy = (-si * hx + co * hy) * _D_W
        adx, ady = np.abs(dx), np.abs(dy)
        parts: tuple[np.ndarray, ...]
        if not extended:
            parts = (dx, dy, adx, ady)
        else:
            neg_y, neg_x = dy < 0, dx < 0
            parts = (dx * neg_y, adx * neg_y, dx * ~neg_y, adx * ~neg_y,
                     dy * neg_x, ady * neg_x, dy * ~neg_x, ady * ~neg_x)
        d = _region_sums(parts)
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        out[s0:s0 + batch] = d / np.where(norm > 0, norm, 1.0)
        if return_contrast:
            contrast[s0:s0 + batch] = ((np.abs(hx) + np.abs(hy)) * _D_W).sum(1) / (side[:, 0] ** 2)
    return (out, contrast) if return_contrast else out


def window_contrast(ii: np.ndarray, xy: np.ndarray, scale: np.ndarray, batch: int = 512) -> np.ndarray:
    """Mean ``|Haar|`` response over the upright descriptor window (0 for a flat window).

    Parameters
    ----------
    ii : ndarray, shape (H + 1, W + 1)
    xy : ndarray, shape (P, 2)
    scale : ndarray, shape (P,)

    Returns
    -------
    ndarray, shape (P,), float64
        Gaussian-weighted sum of ``|dx| + |dy|`` over the 400 samples, divided
        by the Haar box area (intensity units).
    """
    total = np.zeros(len(xy))
    for s0 in range(0, len(xy), batch):
        p, s = xy[s0:s0 + batch], scale[s0:s0 + batch]
        px = p[:, :1] + _DU[None] * s[:, None]
        py = p[:, 1:] + _DV[None] * s[:, None]
        side = np.maximum(2 * np.rint(s), 2).astype(np.int64)[:, None]
        hx, hy = haar_responses(ii, px, py, side)
        total[s0:s0 + batch] = ((np.abs(hx) + np.abs(hy)) * _D_W).sum(1) / (side[:, 0] ** 2)
    return total


# ----------------------------------------------------------------------------
# the extractor


class Surf:
    """SURF detector and descriptor behind the :class:`~dynlcd.features.base.Extractor` protocol.

    Parameters
    ----------
    config : SurfConfig or str, optional
        Settings, or the name of a preset in :data:`PRESETS`.
    **overrides
        Fields of :class:`SurfConfig` to change (``hessian_threshold`` in
        OpenCV's units).

    Examples
    --------
    >>> import numpy as np
    >>> img = np.zeros((64, 64), np.uint8); img[20:40, 20:40] = 255
    >>> f = Surf(hessian_threshold=100).extract(img)
    >>> f.descriptors.shape[1]
    64
    """

    def __init__(self, config: SurfConfig | str = "surf", **overrides):
        self.config = PRESETS.resolve(config, **overrides)
        self.name = ("usurf" if self.config.upright else "surf") + ("128" if self.config.extended else "")
        self.dim = 128 if self.config.extended else 64

    def __repr__(self) -> str:
        return f"Surf({self.config})"

    def extract(self, image: np.ndarray) -> Features:
        """Detect and describe.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3), uint8 or float in [0, 1]
            Used as 8-bit intensities (see :func:`gray255`).

        Returns
        -------
        Features
            ``keypoints`` (N, 2), ``descriptors`` (N, dim), ``scores`` = det(H)
            in OpenCV's units, ``scales`` = SURF scale ``s``;
            ``dense["angle"]`` (N,) radians and ``dense["laplacian"]`` (N,) int8.
        """
        cfg = self.config
        gray = gray255(image)
        ii = integral_image(gray)
        xy, scale, resp, lap = detect(gray, cfg)
        ang = np.zeros(len(xy)) if cfg.upright else orientations(ii, xy, scale, cfg.batch, fast=cfg.fast)
        desc = describe(ii, xy, scale, ang, cfg.extended, cfg.batch, fast=cfg.fast)
        log.debug("surf: %d keypoints on %s image", len(xy), gray.shape)
        return Features(
            keypoints=xy.astype(np.float32), descriptors=desc, scores=resp.astype(np.float32),
            scales=scale.astype(np.float32), dense={"angle": ang.astype(np.float32), "laplacian": lap},
        )

    def describe_at(self, image: np.ndarray, points: np.ndarray, scales=None, angles=None) -> np.ndarray:
        """Describe given pixel locations.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3)
        points : ndarray, shape (P, 2), float ``(x, y)``
        scales : float or ndarray (P,), optional
            SURF scale ``s``; default ``config.describe_scale``.
        angles : float or ndarray (P,), optional
            Orientation in radians; default: estimated (0 when upright).

        Returns
        -------
        ndarray, shape (P, dim), float32
        """
        cfg = self.config
        gray = gray255(image)
        pts = check_points(points).astype(np.float64)
        ii = integral_image(gray)
        s = np.broadcast_to(np.asarray(cfg.describe_scale if scales is None else scales, float),
                            (len(pts),)).copy()
        if np.any(s <= 0):
            raise ValueError("scales: expected > 0")
        if angles is not None:
            a = np.broadcast_to(np.asarray(angles, float), (len(pts),)).copy()
        elif cfg.upright:
            a = np.zeros(len(pts))
        else:
            a = orientations(ii, pts, s, cfg.batch, fast=cfg.fast)
        return describe(ii, pts, s, a, cfg.extended, cfg.batch, fast=cfg.fast)
