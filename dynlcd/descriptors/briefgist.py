"""BRIEF-GIST: one BRIEF descriptor of the whole (downsampled) image, after Sünderhauf & Protzel (2011).

The image is converted to grey, downsampled to ``size`` and smoothed; it is
cut into ``tiles = (columns, rows)`` tiles (``(1, 1)``: the whole image) and
each tile gets one BRIEF bit string: ``bits`` intensity comparisons
``I(p) < I(q)`` of point pairs drawn once, from a seeded isotropic Gaussian
around the tile centre (standard deviation a fifth of the tile side, clipped
to the tile; Calonder et al.'s second sampling strategy). The tiles' strings
are concatenated; two images are compared by the Hamming distance of their
strings.

Our own sampling pattern (not the published BRIEF one): the same ``seed``
gives the same pattern, so two descriptors are comparable only when they
share ``seed``, ``size``, ``tiles`` and ``bits``.

:meth:`BriefGist.codes` returns the packed strings ``(N, n_bytes) uint8``;
:func:`hamming` is the vectorised all-pairs Hamming distance;
:meth:`BriefGist.describe` returns the bits as ±1 floats (the
:class:`~dynlcd.descriptors.base.Descriptor` protocol), for which
``hamming = (dim - x·y) / 2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dynlcd.descriptors.base import as_images, gray_float

__all__ = ["BriefGist", "hamming", "hamming_naive", "nearest"]


def _pattern(bits: int, w: int, h: int, seed: int) -> np.ndarray:
    """Pairs of pixel positions inside a ``w × h`` tile: ``(bits, 4)`` int (x1, y1, x2, y2)."""
    rng = np.random.default_rng(seed)
    centre = np.array([(w - 1) / 2.0, (h - 1) / 2.0])
    sigma = np.array([w, h]) / 5.0
    p = rng.normal(0.0, 1.0, size=(bits, 2, 2)) * sigma + centre
    p = np.rint(p)
    p[..., 0] = np.clip(p[..., 0], 0, w - 1)
    p[..., 1] = np.clip(p[..., 1], 0, h - 1)
    return p.reshape(bits, 4).astype(np.int64)


@dataclass
class BriefGist:
    """BRIEF-GIST whole-image descriptor.

    Parameters
    ----------
    size : (int, int)
        (width, height) the grey image is area-downsampled to.
    tiles : (int, int)
        (columns, rows) of tiles, one BRIEF string each (``(1, 1)``: the
        original single-descriptor BRIEF-GIST).
    bits : int
        Comparisons per tile (a multiple of 8; BRIEF's usual 256).
    blur : float
        Standard deviation (pixels) of the Gaussian smoothing before the
        comparisons (BRIEF smooths to make single-pixel tests stable).
    seed : int
        Seed of the sampling pattern.
    """

    size: tuple[int, int] = (64, 32)
    tiles: tuple[int, int] = (1, 1)
    bits: int = 256
    blur: float = 1.0
    seed: int = 0
    name: str = "brief-gist"
    _pairs: np.ndarray | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        if self.bits < 8 or self.bits % 8:
            raise ValueError(f"bits: expected a positive multiple of 8, got {self.bits}")
        if min(self.tiles) < 1 or min(self.size) < 2:
            raise ValueError(f"tiles, size: expected tiles >= 1 and size >= 2, got {self.tiles}, {self.size}")
        if self.size[0] % self.tiles[0] or self.size[1] % self.tiles[1]:
            raise ValueError(f"size: expected (width, height) divisible by tiles {self.tiles}, got {self.size}")
        if self.blur < 0:
            raise ValueError(f"blur: expected >= 0, got {self.blur}")

    @property
    def dim(self) -> int:
        """Bits per image."""
        return int(self.bits * self.tiles[0] * self.tiles[1])

    @property
    def tile_shape(self) -> tuple[int, int]:
        """(width, height) of one tile in pixels."""
        return self.size[0] // self.tiles[0], self.size[1] // self.tiles[1]

    @property
    def pairs(self) -> np.ndarray:
        """The sampling pattern: ``(bits, 4)`` int64 ``(x1, y1, x2, y2)`` within a tile."""
        if self._pairs is None:
            self._pairs = _pattern(self.bits, *self.tile_shape, self.seed)
        return self._pairs

    def _prepare(self, im) -> np.ndarray:
        import cv2

        g = gray_float(im)
        w, h = int(self.size[0]), int(self.size[1])
        if g.shape != (h, w):
            interp = cv2.INTER_AREA if (g.shape[0] >= h and g.shape[1] >= w) else cv2.INTER_LINEAR
            g = cv2.resize(g, (w, h), interpolation=interp)
        if self.blur > 0:
            g = cv2.GaussianBlur(g, (0, 0), self.blur, borderType=cv2.BORDER_REFLECT)
        return g

    def bit_matrix(self, images) -> np.ndarray:
        """The comparison results, ``(N, dim)`` bool (tile-major: tile 0's ``bits`` first, row by row)."""
        ims = as_images(images)
        tw, th = self.tile_shape
        pr = self.pairs
        out = np.zeros((len(ims), self.dim), bool)
        for k, im in enumerate(ims):
            g = self._prepare(im)
            # tiles as a (rows, cols, th, tw) view, then every tile's tests at once
            t = g.reshape(self.tiles[1], th, self.tiles[0], tw).transpose(0, 2, 1, 3)
            a = t[:, :, pr[:, 1], pr[:, 0]]
            b = t[:, :, pr[:, 3], pr[:, 2]]
            out[k] = (a < b).reshape(-1)
        return out

    def codes(self, images) -> np.ndarray:
        """Packed bit strings, ``(N, dim // 8)`` uint8."""
        return np.packbits(self.bit_matrix(images), axis=1)

    def describe(self, images) -> np.ndarray:
        """Bits as ±1, ``(N, dim)`` float64 (Euclidean² = 4 × Hamming)."""
        return np.where(self.bit_matrix(images), 1.0, -1.0)


_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], np.uint8)


def _check_codes(a, name) -> np.ndarray:
    """Packed bit strings: an ``(N, n_bytes)`` uint8 array (:func:`dynlcd._checks.as_array`)."""
    from dynlcd._checks import as_array

    a = as_array(a, name, shape=(None, None))
    if a.dtype != np.uint8:
        raise TypeError(f"{name}: expected uint8 packed bits, got {a.dtype}")
    return a


def hamming(a, b, *, chunk: int = 256) -> np.ndarray:
    """All-pairs Hamming distances of packed bit strings.

    Parameters
    ----------
    a : ndarray, shape (N, n_bytes), uint8
    b : ndarray, shape (M, n_bytes), uint8
    chunk : int
        Rows of ``a`` per step (bounds the ``chunk × M × n_bytes`` temporary).

    Returns
    -------
    ndarray, shape (N, M), int64
    """
    a, b = _check_codes(a, "a"), _check_codes(b, "b")
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"a, b: expected the same number of bytes, got {a.shape[1]} and {b.shape[1]}")
    out = np.empty((len(a), len(b)), np.int64)
    for s in range(0, len(a), max(int(chunk), 1)):
        x = np.bitwise_xor(a[s:s + chunk, None, :], b[None, :, :])
        out[s:s + chunk] = _POPCOUNT[x].sum(axis=2, dtype=np.int64)
    return out


def hamming_naive(a, b) -> np.ndarray:
    """The same distances with Python loops (the test reference; slow)."""
    a, b = _check_codes(a, "a"), _check_codes(b, "b")
    out = np.zeros((len(a), len(b)), np.int64)
    for i in range(len(a)):
        for j in range(len(b)):
            out[i, j] = sum(bin(int(x) ^ int(y)).count("1") for x, y in zip(a[i], b[j], strict=True))
    return out


def nearest(map_codes, query_codes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Single-image nearest neighbour by Hamming distance.

    Parameters
    ----------
    map_codes : ndarray, shape (N, n_bytes), uint8
    query_codes : ndarray, shape (Q, n_bytes), uint8

    Returns
    -------
    match : ndarray, shape (Q,), int64
        Nearest map image (lowest index on ties).
    distance : ndarray, shape (Q,), int64
    score : ndarray, shape (Q,), float64
        ``1 - distance / bits`` (higher = more confident), for the PR curve.
    """
    D = hamming(query_codes, map_codes)
    match = np.argmin(D, axis=1)
    d = D[np.arange(len(D)), match]
    bits = 8 * np.asarray(map_codes).shape[1]
    return match.astype(np.int64), d, 1.0 - d / bits
