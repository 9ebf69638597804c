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

Detector (Fast-Hessian), at OpenCV's geometry
    The second derivatives of a Gaussian are approximated by box filters on
    the integral image, laid out as OpenCV's ``SURF_create`` lays them out
    (``modules/xfeatures2d/src/surf.cpp``, read for the facts): octave ``o``
    (0-based) holds ``n_octave_layers + 2`` filters of side
    ``(9 + 6 l) << o`` (9, 15, 21, 27, 33, then 18, 30, ...; OpenCV's
    ``SURF_HAAR_SIZE0`` and ``SURF_HAAR_SIZE_INC``), sampled every ``2^o``
    pixels; the boxes of a side-``L`` filter are OpenCV's 9 x 9 patterns
    scaled by ``L / 9`` and rounded (:func:`filter_boxes`: the 21 x 21 ``Dyy``
    has lobes 7 tall and 11 wide, not Bay et al.'s 13, and its ``Dxy`` lobes
    are 7 x 7 with a gap of 3). A response is stored where the filter's
    top-left corner sits on the sampling grid (``L // 2 // step`` samples in)
    and stands for the filter's centre. Extrema are strict maxima over the
    3 x 3 x 3 (layer, row, column) neighbourhood of the ``n_octave_layers``
    middle layers, searched where the layer above fits, above the Hessian
    threshold, then refined by one Newton step of a 3-D quadratic (Brown &
    Lowe): kept when every offset is within one sample; the position moves by
    the offset, the filter side is rounded to a whole pixel, the response is
    the sample's own; ``s = 1.2 L / 9``. Keypoints are ordered as OpenCV
    orders them (response, then size, octave, row from the bottom, column).
    OpenCV's default is 3 layers (``"surf"``); RTAB-Map's ``SURF/OctaveLayers``
    is 2 (``"rtabmap"``). (On a Gaussian blob of standard deviation b these
    box filters peak at the nominal scale s ~ 0.7 b, not at b as exact
    Gaussian derivatives do; the ratio is the same at every size, so
    detection stays scale-covariant.)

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

Orientation and descriptor are Bay et al.'s (Haar wavelets on the integral
image); OpenCV resamples a patch instead, with an orientation Gaussian of
2.5 s, so its descriptors are not these bytes.

Two paths, one output
    Every box sum is a sum of integers, exact in the 32-bit integral image
    OpenCV uses too (its wrap-around cancels in a box sum), so the order in
    which it is formed cannot change a result; the filter responses are then
    formed in float32 as OpenCV forms them. The default path reads the boxes
    of a whole layer as strided slices of the integral image, finds maxima by
    dilation and takes each Haar response from eight shared corners of an
    edge-padded integral image; ``SurfConfig(fast=False)`` forms every lobe
    and every box from its own four clipped corners and compares each sample
    with its 26 neighbours (the reference). The two give the same bytes (tested).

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
    "filter_boxes",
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
        Octaves of the scale space (OpenCV ``nOctaves`` and RTAB-Map ``SURF/Octaves``: 4).
    n_octave_layers : int
        Layers per octave that can hold an extremum (OpenCV ``nOctaveLayers``:
        3; RTAB-Map ``SURF/OctaveLayers``: 2); an octave holds
        ``n_octave_layers + 2`` filters.
    init_sample : int
        Sampling step of the first octave in pixels (doubles per octave;
        OpenCV's ``SAMPLE_STEP0`` = 1).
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
        Keypoints described per vectorised batch (memory bound; 256 keeps a
        batch's samples in cache).
    fast : bool
        Strided layer boxes, maxima by dilation and shared Haar corners
        (default); False: the reference path, one integral-image lookup per
        box corner. Same output.
    """

    hessian_threshold: float = 100.0
    n_octaves: int = 4
    n_octave_layers: int = 3
    init_sample: int = 1
    upright: bool = False
    extended: bool = False
    max_features: int = 0
    describe_scale: float = 2.0
    batch: int = 256
    fast: bool = True

    def __post_init__(self):
        check_positive(self.hessian_threshold, "hessian_threshold", allow_zero=True)
        check_int(self.n_octaves, "n_octaves", minimum=1)
        check_int(self.n_octave_layers, "n_octave_layers", minimum=1)
        check_int(self.init_sample, "init_sample", minimum=1)
        check_positive(self.describe_scale, "describe_scale")
        check_int(self.max_features, "max_features", minimum=0)
        check_int(self.batch, "batch", minimum=1)

    @property
    def n_intervals(self) -> int:
        """Filters per octave (``n_octave_layers + 2``)."""
        return self.n_octave_layers + 2


#: Named settings: ``"surf"`` (OpenCV's ``SURF_create`` defaults: threshold
#: 100, 4 octaves, 3 layers), ``"usurf"`` (upright), ``"surf128"`` (extended),
#: ``"rtabmap"`` (RTAB-Map's defaults: ``SURF/HessianThreshold`` 500,
#: ``SURF/Octaves`` 4, ``SURF/OctaveLayers`` 2, ``Kp/MaxFeatures`` 500).
PRESETS: Presets[SurfConfig] = Presets("SURF", {
    "surf": SurfConfig(),
    "usurf": SurfConfig(upright=True),
    "surf128": SurfConfig(extended=True),
    "rtabmap": SurfConfig(hessian_threshold=500.0, n_octave_layers=2, max_features=500),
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


#: OpenCV's ``SURF_HAAR_SIZE0`` and ``SURF_HAAR_SIZE_INC``: the first filter's side and the step between layers.
HAAR_SIZE0, HAAR_SIZE_INC = 9, 6


def filter_size(octave: int, layer: int) -> int:
    """Box-filter side ``(9 + 6 layer) << octave`` (OpenCV): 9, 15, 21, 27, 33, then 18, 30, 42, ..."""
    return (HAAR_SIZE0 + HAAR_SIZE_INC * int(layer)) << int(octave)


def _scaled(size: int, x: int) -> int:
    """OpenCV's ``cvRound(size / 9 * x)``: ``size * x / 9`` is never half an integer for SURF's sides."""
    return (2 * size * x + 9) // 18


def filter_boxes(size: int) -> dict:
    """The boxes of a side-``size`` filter: OpenCV's 9 x 9 patterns scaled by ``size / 9`` and rounded.

    Returns
    -------
    dict
        ``third`` (the lobe length along the derivative, ``size / 3``),
        ``band`` ``(a, b)``: the lobes' extent across it, ``[a, b)``;
        ``xy`` ``(p, q, u, v)``: the Dxy lobes span ``[p, q)`` and ``[u, v)``
        on both axes. Coordinates from the filter's top-left corner.

    Examples
    --------
    >>> filter_boxes(9)
    {'third': 3, 'band': (2, 7), 'xy': (1, 4, 5, 8)}
    >>> filter_boxes(21)  # Bay et al. would have a band of 13 and a Dxy gap of 1
    {'third': 7, 'band': (5, 16), 'xy': (2, 9, 12, 19)}
    """
    size = int(size)
    if size % 3:
        raise ValueError(f"size: expected a multiple of 3 (a SURF filter side), got {size}")
    return dict(third=size // 3, band=(_scaled(size, 2), _scaled(size, 7)),
                xy=(_scaled(size, 1), _scaled(size, 4), _scaled(size, 5), _scaled(size, 8)))


def _every(start: int, step: int, n: int) -> slice:
    """``start, start + step, ...`` (n of them) as a slice."""
    return slice(start, start + step * (n - 1) + 1, step)


def _layer(ii: np.ndarray, size: int, step: int, ni: int, nj: int, fast: bool):
    """Dxx, Dyy, Dxy (float32, OpenCV's units) of one filter at every top-left corner of the sampling grid.

    ``fast``: ``ii`` is a 32-bit integral image and the lobes share their row
    (column) differences; else ``ii`` is the float64 integral image and every
    lobe is its own clipped box (the reference). The integer sums are equal,
    and so are the float32 results.
    """
    b = filter_boxes(size)
    t, (a, e), (p, q, u, v) = b["third"], b["band"], b["xy"]
    w_long = 1.0 / (t * (e - a))  # each lobe divided by its own area, as OpenCV's weights
    w_xy = 1.0 / ((q - p) * (q - p))
    if fast:
        cs = lambda X, x0, x1: X[:, _every(x1, step, nj)] - X[:, _every(x0, step, nj)]  # noqa: E731
        rs = lambda X, y0, y1: X[_every(y1, step, ni)] - X[_every(y0, step, ni)]  # noqa: E731
        rows = ii[_every(e, step, ni)] - ii[_every(a, step, ni)]  # the band's rows, every column
        sxx = cs(rows, 0, size) - 3 * cs(rows, t, 2 * t)  # top + bottom - 2 middle = whole - 3 middle
        cols = ii[:, _every(e, step, nj)] - ii[:, _every(a, step, nj)]
        syy = rs(cols, 0, size) - 3 * rs(cols, t, 2 * t)
        d = (ii[_every(q, step, ni)] - ii[_every(p, step, ni)]) - (ii[_every(v, step, ni)] - ii[_every(u, step, ni)])
        sxy = cs(d, p, q) - cs(d, u, v)  # top-left - top-right - bottom-left + bottom-right
    else:
        r = (step * np.arange(ni))[:, None]
        c = (step * np.arange(nj))[None, :]
        box = lambda y0, x0, y1, x1: box_sum(ii, r + y0, c + x0, r + y1, c + x1)  # noqa: E731
        sxx = box(a, 0, e, t) - 2 * box(a, t, e, 2 * t) + box(a, 2 * t, e, size)
        syy = box(0, a, t, e) - 2 * box(t, a, 2 * t, e) + box(2 * t, a, size, e)
        sxy = box(p, p, q, q) - box(p, u, q, v) - box(u, p, v, q) + box(u, u, v, v)
    if 255 * size * size < 2 ** 24:  # the integer sums are exact in float32: one rounding, as in float64
        cast = lambda x, w: x.astype(np.float32) * np.float32(w)  # noqa: E731
    else:
        cast = lambda x, w: (x.astype(np.float64) * float(np.float32(w))).astype(np.float32)  # noqa: E731
    return cast(sxx, w_long), cast(syy, w_long), cast(sxy, w_xy)


def hessian_responses(gray255: np.ndarray, config: SurfConfig = SurfConfig()):
    """Fast-Hessian responses of every octave, laid out as OpenCV's.

    Parameters
    ----------
    gray255 : ndarray, shape (H, W), float
        Grey image in 0..255 (integers for the two paths to agree bit for bit).

    Returns
    -------
    list of dict
        One per octave with at least one filter that fits: ``"det"``
        (n_octave_layers + 2, H // step, W // step) float32 in OpenCV's units,
        ``"trace"`` (same) Dxx + Dyy, ``"sizes"`` int, ``"step"`` int,
        ``"fits"`` bool per layer (a filter larger than the image is not
        computed; its responses are 0). Entry ``(i, j)`` of a layer of side
        ``L`` is the filter whose top-left corner is at pixel
        ``step (i - L // 2 // step)``, ``step (j - ...)``; only those fully
        inside the image are computed, the rest are 0.
    """
    gray255 = np.asarray(gray255, dtype=np.float64)
    if gray255.ndim != 2:
        raise ValueError(f"gray255: expected shape (H, W), got {gray255.shape}")
    h, w = gray255.shape
    ii = integral_image(gray255)
    if config.fast and np.array_equal(gray255, np.rint(gray255)):
        ii = ii.astype(np.int64).astype(np.int32)  # 32 bits as OpenCV: a wrap-around cancels in a box sum
    fast = config.fast and ii.dtype == np.int32
    out = []
    for o in range(config.n_octaves):
        step = config.init_sample << o
        sizes = [filter_size(o, layer) for layer in range(config.n_intervals)]
        if sizes[0] > min(h, w):
            break
        rows, cols = h // step, w // step
        det = np.zeros((len(sizes), rows, cols), np.float32)
        trace = np.zeros_like(det)
        fits = np.zeros(len(sizes), bool)
        for k, L in enumerate(sizes):
            if L > h or L > w:
                continue
            fits[k] = True
            ni, nj, m = 1 + (h - L) // step, 1 + (w - L) // step, (L // 2) // step
            dxx, dyy, dxy = _layer(ii, L, step, ni, nj, fast)
            det[k, m:m + ni, m:m + nj] = dxx * dyy - np.float32(0.81) * dxy * dxy
            trace[k, m:m + ni, m:m + nj] = dxx + dyy
        out.append({"det": det, "trace": trace, "sizes": np.array(sizes), "step": step, "fits": fits})
    return out


# ----------------------------------------------------------------------------
# detection


_RING = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], np.uint8)
_SQUARE = np.ones((3, 3), np.uint8)


def _local_maxima(det: np.ndarray, threshold, k: int, margin: int, fast: bool = True,
                  dilated: dict | None = None) -> tuple:
    """(row, col) of strict 3x3x3 maxima of layer ``k`` above ``threshold``, ``margin`` samples from the edges.

    ``fast``: compare with the dilation of the neighbouring layers (the
    largest of the 8 in-layer and of the 2 x 9 neighbours; ``dilated`` caches
    them per layer); else each sample above the threshold with its 26
    neighbours (the reference).
    """
    n, hg, wg = det.shape
    if hg - 2 * margin < 1 or wg - 2 * margin < 1:
        return np.zeros(0, int), np.zeros(0, int)
    win = (slice(margin, hg - margin), slice(margin, wg - margin))
    v = det[k][win]
    if fast:
        import cv2

        cache = {} if dilated is None else dilated

        def dil(j, kernel):
            key = (j, kernel is _RING)
            if key not in cache:
                cache[key] = cv2.dilate(det[j], kernel)
            return cache[key]

        around = np.maximum(dil(k, _RING), np.maximum(dil(k - 1, _SQUARE), dil(k + 1, _SQUARE)))
        r, c = np.nonzero((v > threshold) & (v > around[win]))
        return r + margin, c + margin
    r, c = np.nonzero(v > threshold)
    r, c = r + margin, c + margin
    val = det[k, r, c]
    ok = np.ones(len(r), bool)
    for dk in (-1, 0, 1):
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if (dk, dr, dc) != (0, 0, 0):
                    ok &= val > det[k + dk, r + dr, c + dc]
    return r[ok], c[ok]


def _interpolate(det: np.ndarray, k: int, r, c):
    """One Newton step of a 3-D quadratic at (k, r, c) (Brown & Lowe, as OpenCV):
    offsets (K, 3) as (dcol, drow, dlayer) and whether each is kept."""
    d = lambda dk, dr, dc: det[k + dk, r + dr, c + dc].astype(np.float64)  # noqa: E731
    v = d(0, 0, 0)
    b = -np.stack([(d(0, 0, 1) - d(0, 0, -1)) / 2, (d(0, 1, 0) - d(0, -1, 0)) / 2,
                   (d(1, 0, 0) - d(-1, 0, 0)) / 2], axis=1)
    hxx = d(0, 0, -1) - 2 * v + d(0, 0, 1)
    hyy = d(0, -1, 0) - 2 * v + d(0, 1, 0)
    hss = d(-1, 0, 0) - 2 * v + d(1, 0, 0)
    hxy = (d(0, 1, 1) - d(0, 1, -1) - d(0, -1, 1) + d(0, -1, -1)) / 4
    hxs = (d(1, 0, 1) - d(1, 0, -1) - d(-1, 0, 1) + d(-1, 0, -1)) / 4
    hys = (d(1, 1, 0) - d(1, -1, 0) - d(-1, 1, 0) + d(-1, -1, 0)) / 4
    A = np.stack([np.stack([hxx, hxy, hxs], -1), np.stack([hxy, hyy, hys], -1),
                  np.stack([hxs, hys, hss], -1)], axis=1)
    solvable = np.abs(np.linalg.det(A)) > 1e-12
    x = np.zeros_like(b)
    if solvable.any():
        x[solvable] = np.linalg.solve(A[solvable], b[solvable][..., None])[..., 0]
    keep = solvable & np.any(x != 0, axis=1) & np.all(np.abs(x) <= 1, axis=1)
    return x, keep


def detect(gray255: np.ndarray, config: SurfConfig = SurfConfig()):
    """Fast-Hessian keypoints (OpenCV's layout, search and refinement; see the module docstring).

    Parameters
    ----------
    gray255 : ndarray, shape (H, W), float
        Grey image in 0..255.
    config : SurfConfig
        ``hessian_threshold`` in OpenCV's units.

    Returns
    -------
    xy : ndarray, shape (N, 2), float64
        Sub-pixel ``(x, y)`` (pixel centres at integers).
    scale : ndarray, shape (N,), float64
        SURF scale ``s = 1.2 L / 9`` of the refined filter side ``L`` (a whole number of pixels).
    response : ndarray, shape (N,), float64
        det(H) of the maximum (OpenCV units).
    laplacian : ndarray, shape (N,), int8
        Sign of the trace of H (bright blob -1 / dark blob +1).
    """
    xs, sizes_out, vs, ls, octs = [], [], [], [], []
    thr = np.float32(config.hessian_threshold)
    for o, oct_ in enumerate(hessian_responses(gray255, config)):
        det, trace, sizes, step = oct_["det"], oct_["trace"], oct_["sizes"], oct_["step"]
        dilated: dict = {}
        for k in range(1, len(sizes) - 1):
            margin = int(sizes[k + 1]) // 2 // step + 1  # the layer above must fit around the sample
            if not oct_["fits"][k + 1]:
                continue
            r, c = _local_maxima(det, thr, k, margin, config.fast, dilated)
            if len(r) == 0:
                continue
            x, keep = _interpolate(det, k, r, c)
            r, c, x = r[keep], c[keep], x[keep]
            L = int(sizes[k])
            top = step * (np.r_[r] - L // 2 // step)  # the filter's top-left corner, then its centre
            left = step * (np.r_[c] - L // 2 // step)
            cx = (left + (L - 1) * 0.5).astype(np.float32) + (x[:, 0] * step).astype(np.float32)
            cy = (top + (L - 1) * 0.5).astype(np.float32) + (x[:, 1] * step).astype(np.float32)
            xs.append(np.c_[cx, cy].astype(np.float64))
            sizes_out.append(np.rint(L + x[:, 2] * (L - int(sizes[k - 1]))))
            vs.append(det[k, r, c].astype(np.float64))
            ls.append(np.sign(trace[k, r, c]).astype(np.int8))
            octs.append(np.full(len(r), o))
    if not xs:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, np.int8)
    xy, size, resp, lap, octave = (np.concatenate(v) for v in (xs, sizes_out, vs, ls, octs))
    # OpenCV's order: response, size, octave (descending), then y descending, x ascending
    order = np.lexsort((xy[:, 0], -xy[:, 1], -octave, -size, -resp))
    if config.max_features:
        order = order[: config.max_features]
    return xy[order], 1.2 * size[order] / 9.0, resp[order], lap[order]


# ----------------------------------------------------------------------------
# Haar wavelets, orientation, descriptor


class _Lookup:
    """An integral image padded by edge replication (so ``pad`` pixels beyond the image read as
    :func:`box_sum`'s clipping does), flattened for Haar lookups; 32-bit for integer images."""

    def __init__(self, ii: np.ndarray, pad: int = 64):
        self.ii = ii
        self.h, self.w = ii.shape[0] - 1, ii.shape[1] - 1
        self.pad = int(pad)
        integer = np.array_equal(ii, np.rint(ii)) and np.abs(ii).max(initial=0) < 2 ** 62
        padded = np.pad(ii.astype(np.int64).astype(np.int32) if integer else ii, self.pad, mode="edge")
        self.w1 = padded.shape[1]
        self.flat = padded.ravel()


def haar_responses(ii, x: np.ndarray, y: np.ndarray, side: np.ndarray, *, fast: bool = True, reach=None):
    """Haar responses (dx, dy) of square side ``side`` centred at (x, y); arrays broadcast.

    ``dx`` = right half - left half, ``dy`` = bottom half - top half, sums of
    intensities (not divided by the area). ``fast`` reads the eight distinct
    corners once from an edge-padded integral image; otherwise each of the
    four boxes reads its own four clipped corners (the reference). Both are
    exact for an integer image.

    Parameters
    ----------
    ii : ndarray, shape (H + 1, W + 1), float64
        Integral image.
    x, y : ndarray, shape (B, S), float
        Centres (rounded to the nearest pixel), one row per keypoint.
    side : ndarray, shape (B, 1), int
        Side of the square of each row (even; at least 2).
    reach : tuple of ndarray (B,), optional
        ``(x0, y0, r)``: every centre of a row lies within ``r`` pixels of
        ``(x0, y0)`` (saves a pass over the centres to find the rows inside
        the padding).

    Returns
    -------
    dx, dy : ndarray, float64, the broadcast shape
    """
    look = ii if isinstance(ii, _Lookup) else None
    iim = look.ii if look is not None else ii
    half = np.maximum(side // 2, 1)
    r = np.rint(y).astype(np.int64)
    c = np.rint(x).astype(np.int64)
    if not fast:
        r0, c0, r1, c1 = r - half, c - half, r + half, c + half
        dx = box_sum(iim, r0, c, r1, c1) - box_sum(iim, r0, c0, r1, c)
        dy = box_sum(iim, r, c0, r1, c1) - box_sum(iim, r0, c0, r, c1)
        return dx, dy
    if look is None:
        look = _Lookup(iim)
    r, c = np.broadcast_arrays(r, c)
    r, c = np.atleast_2d(r), np.atleast_2d(c)
    h1 = np.broadcast_to(np.atleast_2d(half), (r.shape[0], 1))[:, 0]
    P = look.pad
    if reach is not None:
        x0, y0, rad = (np.asarray(v, np.float64) for v in reach)
        m = rad + h1 + 1
        inside = (y0 - m >= -P) & (y0 + m <= look.h + P) & (x0 - m >= -P) & (x0 + m <= look.w + P)
    else:
        inside = ((r.min(1) - h1 >= -P) & (r.max(1) + h1 <= look.h + P)
                  & (c.min(1) - h1 >= -P) & (c.max(1) + h1 <= look.w + P))
    if inside.all():
        return _haar_padded(look, r, c, h1[:, None])
    dx = np.empty(r.shape)
    dy = np.empty(r.shape)
    o = ~inside  # windows reaching beyond the padding: clipped corners (the same numbers)
    dx[o], dy[o] = haar_responses(iim, c[o], r[o], 2 * h1[o, None], fast=False)
    if inside.any():
        dx[inside], dy[inside] = _haar_padded(look, r[inside], c[inside], h1[inside, None])
    return dx, dy


def _haar_padded(look: _Lookup, r: np.ndarray, c: np.ndarray, half: np.ndarray):
    """Haar responses at integer centres whose boxes lie inside ``look``'s padding (eight shared corners)."""
    P, w1, flat = look.pad, look.w1, look.flat
    base = (r + P) * w1 + (c + P)
    dr = half * w1
    a11, a00 = flat[base + (dr + half)], flat[base - (dr + half)]
    a01, a10 = flat[base - (dr - half)], flat[base + (dr - half)]
    a1c, a0c = flat[base + dr], flat[base - dr]
    ar1, ar0 = flat[base + half], flat[base - half]
    # the same sums as box_sum, so the same numbers
    dx = (a11 - a01 - a1c + a0c) - (a1c - a0c - a10 + a00)
    dy = (a11 - ar1 - a10 + ar0) - (ar1 - a01 - ar0 + a00)
    return dx.astype(np.float64), dy.astype(np.float64)


def _gauss(d2, sigma):
    return np.exp(-d2 / (2.0 * sigma * sigma))


# 109 sample offsets of the orientation circle (radius 6, spacing 1, in units of s)
_oi, _oj = np.mgrid[-6:7, -6:7]
_ORI_MASK = _oi ** 2 + _oj ** 2 < 36
_ORI_U = _oj[_ORI_MASK].astype(np.float64)  # x offsets
_ORI_V = _oi[_ORI_MASK].astype(np.float64)  # y offsets
_ORI_W = _gauss(_ORI_U ** 2 + _ORI_V ** 2, 2.0)  # sigma = 2s
_ORI_REACH = float(np.hypot(_ORI_U, _ORI_V).max())  # farthest sample, in units of s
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
    look = _Lookup(ii) if fast and len(xy) else ii
    for s0 in range(0, len(xy), batch):
        p, s = xy[s0:s0 + batch], scale[s0:s0 + batch]
        nb = len(p)
        px = p[:, :1] + _ORI_U[None] * s[:, None]
        py = p[:, 1:] + _ORI_V[None] * s[:, None]
        side = np.maximum(2 * np.rint(2 * s), 2).astype(np.int64)[:, None]  # 4s
        dx, dy = haar_responses(look, px, py, side, fast=fast, reach=(p[:, 0], p[:, 1], _ORI_REACH * s + 1))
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


# 20 x 20 samples of the descriptor window, spacing 1, centred (units of s), region-major: the 25
# samples of each 5 x 5 sub-region in a row, the 4 x 4 sub-regions row-major in the keypoint frame
_RY, _RX, _SY, _SX = np.meshgrid(np.arange(4), np.arange(4), np.arange(5), np.arange(5), indexing="ij")
_DV = (5 * _RY + _SY).ravel() - 9.5  # row (v) offsets
_DU = (5 * _RX + _SX).ravel() - 9.5  # column (u) offsets
_D_W = _gauss(_DU ** 2 + _DV ** 2, 3.3)  # sigma = 3.3 s
_D_W32 = _D_W.astype(np.float32)
_D_REACH = float(np.hypot(_DU, _DV).max())  # farthest sample at any rotation, in units of s


def _region_sums(parts) -> np.ndarray:
    """Per-sample features, each (B, 400) region-major -> (B, 16 * F) sums over the 4x4 sub-regions of 5x5
    samples, ordered region-major (region * F + feature)."""
    st = np.stack(parts, axis=-1)  # (B, 400, F)
    return st.reshape(len(st), 16, 25, -1).sum(2).reshape(len(st), -1)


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
    look = _Lookup(ii) if fast and n else ii
    for s0 in range(0, n, batch):
        p, s, a = xy[s0:s0 + batch], scale[s0:s0 + batch], angle[s0:s0 + batch]
        co, si = np.cos(a)[:, None], np.sin(a)[:, None]
        u, v = _DU[None] * s[:, None], _DV[None] * s[:, None]
        px = p[:, :1] + co * u - si * v
        py = p[:, 1:] + si * u + co * v
        side = np.maximum(2 * np.rint(s), 2).astype(np.int64)[:, None]  # 2s
        hx, hy = haar_responses(look, px, py, side, fast=fast, reach=(p[:, 0], p[:, 1], _D_REACH * s + 1))
        hx, hy = hx.astype(np.float32), hy.astype(np.float32)  # exact: integer sums below 2^24
        # rotate responses into the keypoint frame, weight (float32)
        c32, s32 = co.astype(np.float32), si.astype(np.float32)
        dx = (c32 * hx + s32 * hy) * _D_W32
        dy = (c32 * hy - s32 * hx) * _D_W32
        adx, ady = np.abs(dx), np.abs(dy)
        parts: tuple[np.ndarray, ...]
        if not extended:
            parts = (dx, dy, adx, ady)
        else:
            neg_y, neg_x = dy < 0, dx < 0
            parts = (dx * neg_y, adx * neg_y, dx * ~neg_y, adx * ~neg_y,
                     dy * neg_x, ady * neg_x, dy * ~neg_x, ady * ~neg_x)
        d = _region_sums(parts).astype(np.float64)
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        out[s0:s0 + batch] = d / np.where(norm > 0, norm, 1.0)
        if return_contrast:
            contrast[s0:s0 + batch] = _contrast(hx, hy, side)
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
    look = _Lookup(ii) if len(xy) else ii
    for s0 in range(0, len(xy), batch):
        p, s = xy[s0:s0 + batch], scale[s0:s0 + batch]
        px = p[:, :1] + _DU[None] * s[:, None]
        py = p[:, 1:] + _DV[None] * s[:, None]
        side = np.maximum(2 * np.rint(s), 2).astype(np.int64)[:, None]
        hx, hy = haar_responses(look, px, py, side, reach=(p[:, 0], p[:, 1], _D_REACH * s + 1))
        total[s0:s0 + batch] = _contrast(hx.astype(np.float32), hy.astype(np.float32), side)
    return total


def _contrast(hx: np.ndarray, hy: np.ndarray, side: np.ndarray) -> np.ndarray:
    """Gaussian-weighted mean |Haar| of each window (rows of float32 responses)."""
    return ((np.abs(hx) + np.abs(hy)) * _D_W32).sum(1, dtype=np.float64) / (side[:, 0] ** 2)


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
