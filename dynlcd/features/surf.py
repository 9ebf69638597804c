"""SURF on integral images: Fast-Hessian detector and the 64/128-D descriptor.

OpenCV's pip wheels ship no SURF, so this is our own implementation of
{Bay et al. 2008}, vectorised in numpy (loops only over octaves, scale layers
and keypoint batches, never over pixels).

Detector (Fast-Hessian)
    The second derivatives of a Gaussian are approximated by box filters on
    the integral image. A filter of size ``L`` (9, 15, 21, 27 in the first
    octave) stands for a Gaussian of scale ``s = 1.2 L / 9``. Octave ``o``
    (0-based) uses sizes ``3 (2^(o+1) (i+1) + 1)`` for interval ``i`` and samples
    the image every ``2^o * init_sample`` pixels. The response is
    ``det(H) = Dxx Dyy - (0.9 Dxy)^2`` with each ``D`` divided by the filter area
    (image intensities in 0..255, as OpenCV's ``hessianThreshold``). Extrema are
    local maxima over the 3x3x3 (scale, y, x) neighbourhood above the Hessian
    threshold, refined to sub-pixel / sub-scale by fitting a 3-D quadratic.
    (On a Gaussian blob of standard deviation b these box filters peak at the
    nominal scale s ~ 0.7 b, not at b as exact Gaussian derivatives do; the
    ratio is the same at every size, so detection stays scale-covariant.)

Orientation
    Haar-wavelet responses of side ``4s`` at the 109 sample points of spacing
    ``s`` inside a circle of radius ``6s``, Gaussian weighted (sigma ``2s``); a
    window of angle pi/3 slides around the circle (step 5 degrees) and the
    longest summed vector gives the orientation.

Descriptor
    A ``20s`` square oriented along the keypoint, 4x4 sub-regions of 5x5 samples
    (spacing ``s``), Haar responses of side ``2s`` rotated into the keypoint
    frame and Gaussian weighted (sigma ``3.3s``); per sub-region
    ``(sum dx, sum dy, sum |dx|, sum |dy|)`` (64-D) or, extended, the sums split
    by the sign of the other response (128-D); L2-normalised.

References: H. Bay, A. Ess, T. Tuytelaars, L. Van Gool, "Speeded-Up Robust
Features (SURF)", CVIU 110(3), 2008.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np

from dynlcd.features.base import Features, check_image, check_points
from dynlcd.features.matching import mutual_nn

__all__ = [
    "SurfConfig",
    "Surf",
    "integral_image",
    "box_sum",
    "hessian_responses",
    "filter_size",
    "detect",
    "orientations",
    "describe",
    "PRESETS",
    "warp_homography",
    "apply_homography",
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
        Minimum det(H) of an extremum, image in 0..255 (OpenCV's default is
        100; RTAB-Map's ``SURF/HessianThreshold`` default is 500).
    n_octaves : int
        Octaves of the scale space (Bay et al.: 4).
    n_intervals : int
        Filter sizes per octave (Bay et al.: 4); ``n_intervals - 2`` of them
        can hold an extremum.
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

    def __post_init__(self):
        if self.n_octaves < 1:
            raise ValueError(f"n_octaves: expected >= 1, got {self.n_octaves}")
        if self.n_intervals < 3:
            raise ValueError(f"n_intervals: expected >= 3, got {self.n_intervals}")
        if self.init_sample < 1:
            raise ValueError(f"init_sample: expected >= 1, got {self.init_sample}")
        if self.describe_scale <= 0:
            raise ValueError(f"describe_scale: expected > 0, got {self.describe_scale}")
        if self.max_features < 0:
            raise ValueError(f"max_features: expected >= 0, got {self.max_features}")


#: Named settings: ``"surf"`` (OpenCV-like defaults), ``"usurf"`` (upright),
#: ``"surf128"`` (extended), ``"rtabmap"`` (RTAB-Map's SURF defaults: threshold
#: 500, at most 500 features).
PRESETS = {
    "surf": SurfConfig(),
    "usurf": SurfConfig(upright=True),
    "surf128": SurfConfig(extended=True),
    "rtabmap": SurfConfig(hessian_threshold=500.0, max_features=500),
}


# ----------------------------------------------------------------------------
# integral image and box sums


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


def filter_size(octave: int, interval: int) -> int:
    """Box-filter side ``3 (2^(octave+1) (interval+1) + 1)``: 9, 15, 21, 27, then 15, 27, 39, 51, ..."""
    return 3 * ((2 ** (octave + 1)) * (interval + 1) + 1)


def _hessian_grid(pii: _PaddedIntegral, size: int, rows: slice, cols: slice):
    """det(H) and the Laplacian sign of a filter of side ``size`` on a pixel grid."""
    lobe = size // 3
    b = (size - 1) // 2  # half side
    half = (lobe - 1) // 2
    inv_area = 1.0 / (size * size)
    # Dyy: full box (size tall, 2 lobe - 1 wide) minus three times the middle lobe
    dyy = (pii.box(rows, cols, -b, -lobe + 1, b + 1, lobe)
           - 3.0 * pii.box(rows, cols, -half, -lobe + 1, half + 1, lobe)) * inv_area
    dxx = (pii.box(rows, cols, -lobe + 1, -b, lobe, b + 1)
           - 3.0 * pii.box(rows, cols, -lobe + 1, -half, lobe, half + 1)) * inv_area
    # Dxy: four lobe x lobe boxes around the centre, one-pixel gap
    dxy = (pii.box(rows, cols, -lobe, -lobe, 0, 0) + pii.box(rows, cols, 1, 1, lobe + 1, lobe + 1)
           - pii.box(rows, cols, -lobe, 1, 0, lobe + 1) - pii.box(rows, cols, 1, -lobe, lobe + 1, 0)) * inv_area
    det = dxx * dyy - (0.9 * dxy) ** 2
    return det, np.sign(dxx + dyy)


def hessian_responses(gray255: np.ndarray, config: SurfConfig = SurfConfig()):
    """Fast-Hessian responses of every octave.

    Parameters
    ----------
    gray255 : ndarray, shape (H, W), float
        Grey image in 0..255.

    Returns
    -------
    list of dict
        One per octave: ``"det"`` (n_intervals, Hg, Wg) float64, ``"sign"``
        (same) Laplacian sign, ``"sizes"`` (n_intervals,) int, ``"step"`` int
        (grid spacing in pixels).
    """
    ii = integral_image(gray255)
    h, w = gray255.shape
    top = filter_size(config.n_octaves - 1, config.n_intervals - 1)
    pii = _PaddedIntegral(ii, top // 2 + 2)
    out = []
    for o in range(config.n_octaves):
        step = config.init_sample * 2 ** o
        sizes = [filter_size(o, i) for i in range(config.n_intervals)]
        if sizes[-1] > min(h, w):
            break
        rows, cols = slice(0, h, step), slice(0, w, step)
        dets, signs = zip(*(_hessian_grid(pii, s, rows, cols) for s in sizes), strict=True)
        out.append({"det": np.stack(dets), "sign": np.stack(signs), "sizes": np.array(sizes), "step": step})
    return out


# ----------------------------------------------------------------------------
# detection


def _local_maxima(det: np.ndarray, threshold: float, border: np.ndarray) -> tuple:
    """(layer, row, col) of strict 3x3x3 maxima above ``threshold`` in layers 1..n-2.

    ``border[k]`` is the grid margin that layer ``k``'s neighbourhood needs.
    """
    n, hg, wg = det.shape
    found = []
    for k in range(1, n - 1):
        m = int(border[k])
        if hg - 2 * m < 1 or wg - 2 * m < 1:
            continue
        centre = det[k, m:hg - m, m:wg - m]
        ok = centre > threshold
        # compare with the 26 neighbours
        for dk in (-1, 0, 1):
            for dr in (-1, 0, 1):
                for dc in (-1, 0, 1):
                    if dk == 0 and dr == 0 and dc == 0:
                        continue
                    nb = det[k + dk, m + dr:hg - m + dr, m + dc:wg - m + dc]
                    ok &= centre > nb
        r, c = np.nonzero(ok)
        found.append((np.full(len(r), k), r + m, c + m))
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

    Returns
    -------
    xy : ndarray, shape (N, 2), float64
        Sub-pixel ``(x, y)``.
    scale : ndarray, shape (N,), float64
        SURF scale ``s = 1.2 L / 9`` of the interpolated filter side ``L``.
    response : ndarray, shape (N,), float64
        Interpolated det(H).
    laplacian : ndarray, shape (N,), int8
        Sign of the trace of H (bright blob -1 / dark blob +1).
    """
    xs, ss, vs, ls = [], [], [], []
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
        ls.append(oct_["sign"][k, r, c].astype(np.int8))
    if not xs:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, np.int8)
    xy, scale, resp, lap = np.concatenate(xs), np.concatenate(ss), np.concatenate(vs), np.concatenate(ls)
    order = np.argsort(-resp, kind="stable")
    if config.max_features:
        order = order[: config.max_features]
    return xy[order], scale[order], resp[order], lap[order]


# ----------------------------------------------------------------------------
# Haar wavelets, orientation, descriptor


def _haar(ii: np.ndarray, x: np.ndarray, y: np.ndarray, side: np.ndarray):
    """Haar responses (dx, dy) of square side ``side`` centred at (x, y); arrays broadcast.

    dx = right half - left half, dy = bottom half - top half (unnormalised).
    """
    half = np.maximum(side // 2, 1)
    r = np.rint(y).astype(np.int64)
    c = np.rint(x).astype(np.int64)
    r0, c0 = r - half, c - half
    r1, c1 = r + half, c + half
    dx = box_sum(ii, r0, c, r1, c1) - box_sum(ii, r0, c0, r1, c)
    dy = box_sum(ii, r, c0, r1, c1) - box_sum(ii, r0, c0, r, c1)
    return dx, dy


def _gauss(d2, sigma):
    return np.exp(-d2 / (2.0 * sigma * sigma))


# 109 sample offsets of the orientation circle (radius 6, spacing 1, in units of s)
_oi, _oj = np.mgrid[-6:7, -6:7]
_ORI_MASK = _oi ** 2 + _oj ** 2 < 36
_ORI_U = _oj[_ORI_MASK].astype(np.float64)  # x offsets
_ORI_V = _oi[_ORI_MASK].astype(np.float64)  # y offsets
_ORI_W = _gauss(_ORI_U ** 2 + _ORI_V ** 2, 2.0)  # sigma = 2s
_ORI_STARTS = np.deg2rad(np.arange(0, 360, 5.0))  # window start angles


def orientations(ii: np.ndarray, xy: np.ndarray, scale: np.ndarray, batch: int = 512) -> np.ndarray:
    """Dominant orientation (radians, in [-pi, pi]) of each keypoint.

    Parameters
    ----------
    ii : ndarray, shape (H + 1, W + 1)
        Integral image.
    xy : ndarray, shape (N, 2)
    scale : ndarray, shape (N,)
    """
    out = np.zeros(len(xy))
    window = np.pi / 3
    for s0 in range(0, len(xy), batch):
        p, s = xy[s0:s0 + batch], scale[s0:s0 + batch]
        px = p[:, :1] + _ORI_U[None] * s[:, None]
        py = p[:, 1:] + _ORI_V[None] * s[:, None]
        side = np.maximum(2 * np.rint(2 * s), 2).astype(np.int64)[:, None]  # 4s
        dx, dy = _haar(ii, px, py, side)
        dx, dy = dx * _ORI_W, dy * _ORI_W
        ang = np.arctan2(dy, dx)  # (B, 109)
        # angle of each response relative to each window start, in [0, 2 pi)
        rel = np.mod(ang[:, None, :] - _ORI_STARTS[None, :, None], 2 * np.pi)
        inside = rel < window  # (B, 72, 109)
        sx = np.einsum("bwk,bk->bw", inside, dx)
        sy = np.einsum("bwk,bk->bw", inside, dy)
        best = np.argmax(sx * sx + sy * sy, axis=1)
        idx = np.arange(len(p))
        out[s0:s0 + batch] = np.arctan2(sy[idx, best], sx[idx, best])
    return out


# 20 x 20 samples of the descriptor window, spacing 1, centred (units of s)
_DK = np.arange(20) - 9.5
_DV, _DU = np.meshgrid(_DK, _DK, indexing="ij")  # row (v) and column (u) offsets
_DU, _DV = _DU.ravel(), _DV.ravel()
_D_W = _gauss(_DU ** 2 + _DV ** 2, 3.3)  # sigma = 3.3 s
_D_BIN = ((_DV + 10) // 5).astype(int) * 4 + ((_DU + 10) // 5).astype(int)  # sub-region 0..15


def describe(ii: np.ndarray, xy: np.ndarray, scale: np.ndarray, angle: np.ndarray,
             extended: bool = False, batch: int = 512) -> np.ndarray:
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
    onehot = np.eye(16)[_D_BIN]  # (400, 16)
    for s0 in range(0, n, batch):
        p, s, a = xy[s0:s0 + batch], scale[s0:s0 + batch], angle[s0:s0 + batch]
        co, si = np.cos(a)[:, None], np.sin(a)[:, None]
        u, v = _DU[None] * s[:, None], _DV[None] * s[:, None]
        px = p[:, :1] + co * u - si * v
        py = p[:, 1:] + si * u + co * v
        side = np.maximum(2 * np.rint(s), 2).astype(np.int64)[:, None]  # 2s
        hx, hy = _haar(ii, px, py, side)
        # rotate responses into the keypoint frame, weight
        dx = (co * hx + si * hy) * _D_W
        dy = (-si * hx + co * hy) * _D_W
        if not extended:
            feats = np.stack([dx, dy, np.abs(dx), np.abs(dy)], axis=-1)  # (B, 400, 4)
        else:
            neg_y, neg_x = dy < 0, dx < 0
            feats = np.stack([dx * neg_y, np.abs(dx) * neg_y, dx * ~neg_y, np.abs(dx) * ~neg_y,
                              dy * neg_x, np.abs(dy) * neg_x, dy * ~neg_x, np.abs(dy) * ~neg_x], axis=-1)
        d = np.einsum("bkf,kr->brf", feats, onehot).reshape(len(p), -1)
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        out[s0:s0 + batch] = d / np.where(norm > 0, norm, 1.0)
    return out


# ----------------------------------------------------------------------------
# the extractor


class Surf:
    """SURF detector and descriptor behind the :class:`~dynlcd.features.base.Extractor` protocol.

    Parameters
    ----------
    config : SurfConfig or str, optional
        Settings, or the name of a preset in :data:`PRESETS`.
    **overrides
        Fields of :class:`SurfConfig` to change.

    Examples
    --------
    >>> import numpy as np
    >>> img = np.zeros((64, 64), np.uint8); img[20:40, 20:40] = 255
    >>> f = Surf(hessian_threshold=10).extract(img)
    >>> f.descriptors.shape[1]
    64
    """

    def __init__(self, config: SurfConfig | str = "surf", **overrides):
        if isinstance(config, str):
            if config not in PRESETS:
                raise ValueError(f"config: expected one of {sorted(PRESETS)}, got {config!r}")
            config = PRESETS[config]
        self.config = replace(config, **overrides) if overrides else config
        self.name = ("usurf" if self.config.upright else "surf") + ("128" if self.config.extended else "")
        self.dim = 128 if self.config.extended else 64

    def __repr__(self) -> str:
        return f"Surf({self.config})"

    @staticmethod
    def _gray255(image: np.ndarray) -> np.ndarray:
        return check_image(image, "image", channels=1).astype(np.float64) * 255.0

    def extract(self, image: np.ndarray) -> Features:
        """Detect and describe.

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, 3), uint8 or float in [0, 1]

        Returns
        -------
        Features
            ``keypoints`` (N, 2), ``descriptors`` (N, dim), ``scores`` = det(H),
            ``scales`` = SURF scale ``s``; ``dense["angle"]`` (N,) radians and
            ``dense["laplacian"]`` (N,) int8.
        """
        gray = self._gray255(image)
        ii = integral_image(gray)
        xy, scale, resp, lap = detect(gray, self.config)
        ang = np.zeros(len(xy)) if self.config.upright else orientations(ii, xy, scale, self.config.batch)
        desc = describe(ii, xy, scale, ang, self.config.extended, self.config.batch)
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
        gray = self._gray255(image)
        pts = check_points(points).astype(np.float64)
        ii = integral_image(gray)
        s = np.broadcast_to(np.asarray(self.config.describe_scale if scales is None else scales, float),
                            (len(pts),)).copy()
        if np.any(s <= 0):
            raise ValueError("scales: expected > 0")
        if angles is not None:
            a = np.broadcast_to(np.asarray(angles, float), (len(pts),)).copy()
        elif self.config.upright:
            a = np.zeros(len(pts))
        else:
            a = orientations(ii, pts, s, self.config.batch)
        return describe(ii, pts, s, a, self.config.extended, self.config.batch)


# ----------------------------------------------------------------------------
# evaluation of a detector / descriptor under a known homography


def warp_homography(kind: str, value: float, shape: tuple[int, int]) -> np.ndarray:
    """A 3x3 homography about the image centre for a named change.

    Parameters
    ----------
    kind : {"rotation", "scale", "viewpoint", "identity"}
        ``value`` is degrees for "rotation", a zoom factor for "scale", and for
        "viewpoint" the perspective strength (fraction of the width by which
        the top edge shrinks, e.g. 0.2).
    shape : (H, W)

    Returns
    -------
    ndarray, shape (3, 3), float64
        Maps ``(x, y, 1)`` of the original to the warped image.
    """
    h, w = shape[:2]
    cx, cy = (w - 1) / 2, (h - 1) / 2
    T = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]])
    Ti = np.array([[1, 0, cx], [0, 1, cy], [0, 0, 1.0]])
    if kind == "identity":
        M = np.eye(3)
    elif kind == "rotation":
        a = np.deg2rad(value)
        M = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    elif kind == "scale":
        if value <= 0:
            raise ValueError(f"value: a scale factor must be > 0, got {value}")
        M = np.diag([value, value, 1.0])
    elif kind == "viewpoint":
        # shrink the top edge by `value` of the width: a camera turning about a horizontal axis
        import cv2

        src = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float32)
        d = value * w / 2
        dst = np.array([[d, 0], [w - 1 - d, 0], [w - 1, h - 1], [0, h - 1]], np.float32)
        return cv2.getPerspectiveTransform(src, dst).astype(np.float64)
    else:
        raise ValueError(f"kind: expected 'rotation', 'scale', 'viewpoint' or 'identity', got {kind!r}")
    return Ti @ M @ T


def apply_homography(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Map points ``(N, 2)`` by a 3x3 homography; returns ``(N, 2)`` float64."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    p = np.c_[xy, np.ones(len(xy))] @ np.asarray(H, float).T
    return p[:, :2] / p[:, 2:3]


def repeatability(kp1: np.ndarray, kp2: np.ndarray, H: np.ndarray, shape1, shape2, tol: float = 2.5) -> float:
    """Fraction of keypoints re-detected under a known homography.

    Keypoints of image 1 are mapped by ``H`` into image 2; only points whose
    image lies inside the other image are counted (the common region). The
    score is the number of points of image 1 with a point of image 2 within
    ``tol`` pixels, over ``min(n1, n2)`` in the common region (a simplified
    version of Mikolajczyk et al.'s criterion, position only). NaN if either
    image has no keypoint in the common region.
    """
    in1, in2 = _common(kp1, kp2, H, shape1, shape2)
    n = min(len(in1), len(in2))
    if n == 0:
        return float("nan")
    m = apply_homography(H, in1)
    d = np.sqrt(((m[:, None] - in2[None]) ** 2).sum(-1))
    return float(min((d.min(1) <= tol).sum(), n) / n)


def matching_score(f1: Features, f2: Features, H: np.ndarray, shape1, shape2, tol: float = 2.5) -> float:
    """Fraction of keypoints whose mutual-nearest descriptor match is geometrically correct.

    Mutual nearest neighbours in descriptor space between the keypoints of
    the common region; a match is correct when the mapped position of the
    first lies within ``tol`` pixels of the second. Score = correct matches
    over ``min(n1, n2)`` in the common region (NaN if empty).
    """
    k1, k2 = f1.keypoints.astype(np.float64), f2.keypoints.astype(np.float64)
    s1 = _inside(apply_homography(H, k1), shape2)
    s2 = _inside(apply_homography(np.linalg.inv(H), k2), shape1)
    n = min(s1.sum(), s2.sum())
    if n == 0:
        return float("nan")
    d1, d2 = f1.descriptors[s1], f2.descriptors[s2]
    if d1.shape[1] != d2.shape[1]:
        raise ValueError("f1, f2: descriptors of different sizes")
    pairs = mutual_nn(d1, d2)
    m = apply_homography(H, k1[s1][pairs[:, 0]])
    ok = np.linalg.norm(m - k2[s2][pairs[:, 1]], axis=1) <= tol
    return float(ok.sum() / n)


def _inside(xy, shape):
    h, w = shape[:2]
    return (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)


def _common(kp1, kp2, H, shape1, shape2):
    kp1, kp2 = np.asarray(kp1, np.float64), np.asarray(kp2, np.float64)
    a = kp1[_inside(apply_homography(H, kp1), shape2)]
    b = kp2[_inside(apply_homography(np.linalg.inv(H), kp2), shape1)]
    return a, b
