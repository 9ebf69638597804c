"""Descriptors that need a fitted vocabulary or network weights: ORB bag of words, pooled ALIKE."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from dynlcd.descriptors.base import as_images, gray_float

__all__ = ["OrbBow", "AlikePooled"]

log = logging.getLogger(__name__)


@dataclass
class OrbBow:
    """ORB keypoints quantised to a k-means vocabulary; a tf-idf weighted word histogram.

    The image is upscaled to ``size`` (ORB needs ~31-pixel patches), ORB
    descriptors (256 bits) are unpacked to 0/1 vectors, assigned to the
    nearest of ``words`` k-means centres, and the word counts are weighted by
    the inverse document frequency learnt in :meth:`fit`.

    Parameters
    ----------
    words : int
        Vocabulary size.
    size : (int, int)
        (width, height) ORB runs on.
    n_features : int
        ORB keypoints per image.
    """

    words: int = 64
    size: tuple[int, int] = (256, 128)
    n_features: int = 300
    name: str = "orb-bow"
    centres: np.ndarray | None = field(default=None, repr=False)
    idf: np.ndarray | None = field(default=None, repr=False)

    @property
    def dim(self) -> int:
        return int(self.words)

    def _orb(self, im):
        import cv2

        g = gray_float(im)
        g = cv2.resize(g, (int(self.size[0]), int(self.size[1])), interpolation=cv2.INTER_LINEAR)
        g8 = np.clip(np.rint(g * 255.0), 0, 255).astype(np.uint8)  # rounded to the nearest level, never truncated
        orb = cv2.ORB_create(nfeatures=self.n_features, edgeThreshold=15, patchSize=15, fastThreshold=5)  # type: ignore[attr-defined]  # not in the stubs
        _, d = orb.detectAndCompute(g8, None)
        if d is None:
            return np.zeros((0, 256), dtype=np.float32)
        return np.unpackbits(d, axis=1).astype(np.float32)

    def fit(self, images, *, seed: int | np.random.Generator = 0, max_descriptors: int = 5000) -> OrbBow:
        """Learn the vocabulary (k-means on unpacked ORB bits) and the idf weights.

        Parameters
        ----------
        images : sequence of images (the training / map part only)
        seed : int or numpy.random.Generator
        max_descriptors : int
            Random subset of descriptors used for k-means.
        """
        from dynlcd.clustering import kmeans_centroids

        rng = np.random.default_rng(seed)
        per = [self._orb(im) for im in as_images(images)]
        allx = np.concatenate(per) if per else np.zeros((0, 256), np.float32)
        if len(allx) < self.words:
            raise ValueError(f"images: {len(allx)} ORB descriptors found, fewer than words={self.words}")
        if len(allx) > max_descriptors:
            allx = allx[rng.choice(len(allx), max_descriptors, replace=False)]
        self.centres = kmeans_centroids(allx, self.words, seed=rng, max_samples=max_descriptors, iterations=50)
        df = np.zeros(self.words)
        for x in per:
            if len(x):
                df[np.unique(self._assign(x))] += 1
        self.idf = np.log((1.0 + len(per)) / (1.0 + df))
        return self

    def _assign(self, x):
        c = self.centres
        if c is None:
            raise RuntimeError("OrbBow: call fit() before describing images")
        d2 = (x * x).sum(1)[:, None] - 2 * x @ c.T + (c * c).sum(1)[None, :]
        return np.argmin(d2, axis=1)

    def keypoint_descriptors(self, images) -> list[np.ndarray]:
        """ORB descriptors of every image, unpacked to 0/1: a list of ``(K_i, 256)`` float32 arrays."""
        return [self._orb(im) for im in as_images(images)]

    def word_ids(self, images=None, *, descriptors=None) -> list[np.ndarray]:
        """The vocabulary word of every ORB keypoint, per image: a list of ``(K_i,)`` int64 arrays.

        Give ``images``, or ``descriptors`` from :meth:`keypoint_descriptors`
        (to quantise the same keypoints with several vocabularies).
        """
        if self.centres is None:
            raise RuntimeError("OrbBow: call fit(images) before word_ids")
        if (images is None) == (descriptors is None):
            raise ValueError("word_ids: give images or descriptors, not both")
        per = self.keypoint_descriptors(images) if descriptors is None else descriptors
        return [self._assign(x).astype(np.int64) if len(x) else np.zeros(0, np.int64) for x in per]

    def describe(self, images) -> np.ndarray:
        """(N, words) float64 tf-idf histograms (zero rows for images without keypoints)."""
        if self.centres is None or self.idf is None:
            raise RuntimeError("OrbBow: call fit(images) before describe")
        ims = as_images(images)
        out = np.zeros((len(ims), self.words))
        for k, im in enumerate(ims):
            x = self._orb(im)
            if len(x):
                out[k] = np.bincount(self._assign(x), minlength=self.words) / len(x)
        return out * self.idf[None, :]


@dataclass
class AlikePooled:
    """The dense ALIKE descriptor map, average-pooled over a grid: a CNN-based global descriptor.

    Uses ``dynlcd.features.get_extractor(variant, weights=..., keep_dense=True)``;
    each pooled cell is renormalised, so dim = D × grid_h × grid_w.

    Parameters
    ----------
    variant : str
    weights : path, optional
        ALIKE weights (file or folder); default ``$DYNLCD_ALIKE_WEIGHTS``.
    size : (int, int)
        (width, height) the network runs on (the image is resized first).
    grid : (int, int)
        Pooling cells (columns, rows).
    threads : int
        torch threads while describing (restored after): on these small
        images one thread is ~40x faster than the default on a busy machine.
    """

    variant: str = "alike-t"
    weights: str | None = None
    size: tuple[int, int] = (128, 64)
    grid: tuple[int, int] = (4, 2)
    threads: int = 1
    name: str = "alike"
    _ex: object = field(default=None, repr=False)

    def _extractor(self):
        if self._ex is None:
            from dynlcd.features import get_extractor

            self._ex = get_extractor(self.variant, weights=self.weights, keep_dense=True, top_k=1)
        return self._ex

    @property
    def dim(self) -> int:
        return int(self._extractor().dim * self.grid[0] * self.grid[1])

    def describe(self, images) -> np.ndarray:
        """(N, dim) float64 rows."""
        import torch

        ex = self._extractor()
        ims = as_images(images)
        gw, gh = int(self.grid[0]), int(self.grid[1])
        out = np.empty((len(ims), self.dim))
        before = torch.get_num_threads()
        torch.set_num_threads(int(self.threads))
        try:
            self._describe_into(ex, ims, out, gw, gh)
        finally:
            torch.set_num_threads(before)
        return out

    def _describe_into(self, ex, ims, out, gw, gh):
        import cv2

        for k, im in enumerate(ims):
            g = gray_float(im)
            g = cv2.resize(g, (int(self.size[0]), int(self.size[1])), interpolation=cv2.INTER_LINEAR)
            dmap = np.asarray(ex.extract(np.clip(g, 0, 1)).dense["descriptors"], dtype=np.float32)  # (D, H, W)
            D = dmap.shape[0]
            pooled = cv2.resize(np.moveaxis(dmap, 0, -1), (gw, gh), interpolation=cv2.INTER_AREA)
            pooled = pooled.reshape(gh * gw, D)
            pooled = pooled / np.maximum(np.linalg.norm(pooled, axis=1, keepdims=True), 1e-12)
            out[k] = pooled.ravel()
