"""Hand-crafted global descriptors: intensities, LDB-like, GIST-like, HOG."""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from dynlcd.descriptors.base import as_images, gray_float

__all__ = ["Intensity", "Ldb", "Gist", "Hog"]


def _resize(g: np.ndarray, size) -> np.ndarray:
    import cv2

    w, h = int(size[0]), int(size[1])
    if g.shape == (h, w):
        return g
    interp = cv2.INTER_AREA if (g.shape[0] >= h and g.shape[1] >= w) else cv2.INTER_LINEAR
    return cv2.resize(g, (w, h), interpolation=interp)


@dataclass
class Intensity:
    """Downsampled, patch-normalised intensities (SeqSLAM's image representation).

    Parameters
    ----------
    size : (int, int)
        (width, height) after area downsampling.
    patch : int
        Patch side for the normalisation (see :func:`dynlcd.seqslam.patch_normalize`).
    """

    size: tuple[int, int] = (32, 16)
    patch: int = 8
    name: str = "intensity"

    @property
    def dim(self) -> int:
        return int(self.size[0] * self.size[1])

    def describe(self, images) -> np.ndarray:
        """(N, width * height) float64 rows."""
        from dynlcd.seqslam import patch_normalize

        ims = as_images(images)
        out = np.empty((len(ims), self.dim))
        for k, im in enumerate(ims):
            out[k] = patch_normalize(_resize(gray_float(im), self.size), self.patch).ravel()
        return out


def _cell_stats(g: np.ndarray, n: int) -> np.ndarray:
    """Mean intensity, mean d/dx, mean d/dy of each cell of an n×n grid: (n*n, 3)."""
    gy, gx = np.gradient(g.astype(np.float64))
    h, w = g.shape
    ys = np.linspace(0, h, n + 1).round().astype(int)
    xs = np.linspace(0, w, n + 1).round().astype(int)
    out = np.empty((n * n, 3))
    k = 0
    for a in range(n):
        for b in range(n):
            sl = (slice(ys[a], ys[a + 1]), slice(xs[b], xs[b + 1]))
            out[k] = g[sl].mean(), gx[sl].mean(), gy[sl].mean()
            k += 1
    return out


@dataclass
class Ldb:
    """LDB-like binary descriptor (after Arroyo et al.'s whole-image LDB).

    The image is divided into n×n grids for each level n; for every pair of
    cells of a level and each of three cell statistics (mean intensity, mean
    horizontal and vertical gradient) one bit says which cell is larger.
    Bits are returned as ±1 so that Euclidean distance is a scaled Hamming
    distance.

    Parameters
    ----------
    size : (int, int)
        Image (width, height) the grid is laid on (the paper: 64×64).
    levels : tuple of int
    """

    size: tuple[int, int] = (64, 32)
    levels: tuple[int, ...] = (2, 3, 4, 5)
    name: str = "ldb"

    @property
    def dim(self) -> int:
        return int(sum(3 * (n * n) * (n * n - 1) // 2 for n in self.levels))

    def describe(self, images) -> np.ndarray:
        """(N, dim) float64 rows of ±1."""
        ims = as_images(images)
        pairs = {n: np.array(list(combinations(range(n * n), 2))) for n in self.levels}
        out = np.empty((len(ims), self.dim))
        for k, im in enumerate(ims):
            g = _resize(gray_float(im), self.size)
            bits = []
            for n in self.levels:
                st = _cell_stats(g, n)
                p = pairs[n]
                bits.append((st[p[:, 0]] > st[p[:, 1]]).ravel())
            out[k] = np.where(np.concatenate(bits), 1.0, -1.0)
        return out


@dataclass
class Gist:
    """GIST-like descriptor: Gabor energy averaged over a grid of cells.

    The image is resized, normalised to zero mean and unit variance, filtered
    by a quadrature pair of Gabor kernels per scale and orientation; the
    energy sqrt(even² + odd²) is averaged in each cell of a ``grid`` × ``grid``
    layout.

    Parameters
    ----------
    size : (int, int)
        Working (width, height).
    wavelengths : tuple of float
        Gabor wavelengths in pixels (one scale each).
    orientations : int
    grid : int
    """

    size: tuple[int, int] = (128, 64)
    wavelengths: tuple[float, ...] = (4.0, 8.0, 16.0)
    orientations: int = 4
    grid: int = 4
    name: str = "gist"

    @property
    def dim(self) -> int:
        return len(self.wavelengths) * self.orientations * self.grid * self.grid

    def _bank(self):
        import cv2

        bank = []
        for lam in self.wavelengths:
            sigma = 0.56 * lam
            ks = int(2 * round(2.5 * sigma) + 1)
            for o in range(self.orientations):
                th = np.pi * o / self.orientations
                even = cv2.getGaborKernel((ks, ks), sigma, th, lam, 1.0, 0.0, ktype=cv2.CV_32F)
                odd = cv2.getGaborKernel((ks, ks), sigma, th, lam, 1.0, np.pi / 2, ktype=cv2.CV_32F)
                even = even - even.mean()  # zero-mean even part (float32, as the kernel)
                bank.append((even / np.abs(even).sum(), odd / np.abs(odd).sum()))
        return bank

    def describe(self, images) -> np.ndarray:
        """(N, dim) float64 rows of non-negative energies."""
        import cv2

        ims = as_images(images)
        bank = self._bank()
        out = np.empty((len(ims), self.dim))
        gs = self.grid
        for k, im in enumerate(ims):
            g = _resize(gray_float(im), self.size).astype(np.float32)
            g = (g - g.mean()) / max(float(g.std()), 1e-6)
            feats = []
            for even, odd in bank:
                e = cv2.filter2D(g, cv2.CV_32F, even, borderType=cv2.BORDER_REFLECT)
                o = cv2.filter2D(g, cv2.CV_32F, odd, borderType=cv2.BORDER_REFLECT)
                energy = np.sqrt(e * e + o * o)
                pooled = cv2.resize(energy, (gs, gs), interpolation=cv2.INTER_AREA)
                feats.append(pooled.ravel())
            out[k] = np.concatenate(feats)
        return out


@dataclass
class Hog:
    """Histogram of oriented gradients over the whole (resized) image (Dalal & Triggs layout).

    Unsigned gradient orientations in ``bins`` bins (votes split linearly
    between the two nearest bins, weighted by gradient magnitude) per
    ``cell``×``cell`` cell; blocks of ``block``×``block`` cells with a
    one-cell stride, each L2-Hys normalised (L2, clip at 0.2, L2 again).
    (OpenCV 5 no longer ships ``HOGDescriptor``, so this is ours.)

    Parameters
    ----------
    size : (int, int)
        (width, height); multiples of ``cell``, at least one block.
    cell : int
    block : int
        Block side in cells.
    bins : int
    """

    size: tuple[int, int] = (64, 32)
    cell: int = 8
    block: int = 2
    bins: int = 9
    name: str = "hog"

    def _layout(self):
        w, h = int(self.size[0]), int(self.size[1])
        if w % self.cell or h % self.cell or w < self.block * self.cell or h < self.block * self.cell:
            raise ValueError(f"size: {w}x{h} must be a multiple of cell={self.cell} and hold one block "
                             f"({self.block * self.cell} px)")
        cw, ch = w // self.cell, h // self.cell
        return cw, ch, cw - self.block + 1, ch - self.block + 1

    @property
    def dim(self) -> int:
        _, _, bw, bh = self._layout()
        return int(bw * bh * self.block * self.block * self.bins)

    def histograms(self, gray: np.ndarray) -> np.ndarray:
        """Cell histograms of one grey image already at ``size``: (cells_y, cells_x, bins)."""
        cw, ch, _, _ = self._layout()
        g = gray.astype(np.float64)
        gx = np.zeros_like(g)
        gy = np.zeros_like(g)
        gx[:, 1:-1] = g[:, 2:] - g[:, :-2]
        gy[1:-1, :] = g[2:, :] - g[:-2, :]
        mag = np.hypot(gx, gy)
        ang = np.mod(np.degrees(np.arctan2(gy, gx)), 180.0)
        pos = ang / (180.0 / self.bins) - 0.5
        lo = np.floor(pos).astype(int)
        frac = pos - lo
        lo_bin, hi_bin = np.mod(lo, self.bins), np.mod(lo + 1, self.bins)
        cy = np.arange(g.shape[0]) // self.cell
        cx = np.arange(g.shape[1]) // self.cell
        cell_id = (cy[:, None] * cw + cx[None, :]).ravel()
        hist = np.zeros(ch * cw * self.bins)
        np.add.at(hist, cell_id * self.bins + lo_bin.ravel(), (mag * (1 - frac)).ravel())
        np.add.at(hist, cell_id * self.bins + hi_bin.ravel(), (mag * frac).ravel())
        return hist.reshape(ch, cw, self.bins)

    def describe(self, images) -> np.ndarray:
        """(N, dim) float64 rows."""
        ims = as_images(images)
        _, _, bw, bh = self._layout()
        b = self.block
        out = np.empty((len(ims), self.dim))
        for k, im in enumerate(ims):
            H = self.histograms(_resize(gray_float(im), self.size))
            blocks = []
            for y in range(bh):
                for x in range(bw):
                    v = H[y:y + b, x:x + b].ravel()
                    v = v / np.sqrt((v * v).sum() + 1e-12)
                    v = np.minimum(v, 0.2)
                    blocks.append(v / np.sqrt((v * v).sum() + 1e-12))
            out[k] = np.concatenate(blocks)
        return out
