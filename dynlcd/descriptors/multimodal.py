"""Concatenated multimodal descriptors, the ROMS template vectors ``d_i = [d_i^1; …; d_i^r]``."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dynlcd.descriptors.base import as_images, l2_rows

__all__ = ["Multimodal"]


@dataclass
class Multimodal:
    """Concatenate several modalities into one vector per image.

    Each modality is centred (the mean learnt in :meth:`fit`), scaled to unit
    norm per image and by ``1/sqrt(r)`` so that r modalities weigh equally
    and the concatenation has unit norm. An optional PCA (learnt in
    :meth:`fit`, whitening off) keeps ``pca`` dimensions; the result is again
    scaled to unit norm.

    Parameters
    ----------
    modalities : list of Descriptor
    pca : int, optional
        Output dimension (None: keep the concatenation).
    """

    modalities: list
    pca: int | None = None
    name: str = "multimodal"
    means: list = field(default_factory=list, repr=False)
    components: np.ndarray | None = field(default=None, repr=False)
    centre: np.ndarray | None = field(default=None, repr=False)

    @property
    def dim(self) -> int:
        return int(self.pca) if self.pca else int(sum(m.dim for m in self.modalities))

    def raw(self, images) -> list[np.ndarray]:
        """Each modality's (N, dim_j) rows, before centring."""
        ims = as_images(images)
        return [m.describe(ims) for m in self.modalities]

    def fit(self, images=None, *, raw=None, seed: int | np.random.Generator = 0) -> Multimodal:
        """Learn the modality means (and the PCA) from training images (the map part only).

        Pass ``raw`` (the output of :meth:`raw`) to avoid describing twice.
        Learned modalities (with a ``fit`` method and no vocabulary yet) are
        fitted on the same images first.
        """
        if raw is None:
            ims = as_images(images)
            for m in self.modalities:
                if hasattr(m, "fit") and getattr(m, "centres", 1) is None:
                    m.fit(ims, seed=seed)
            raw = self.raw(ims)
        self.means = [r.mean(axis=0) for r in raw]
        if self.pca:
            X = self._concat(raw)
            if self.pca > min(X.shape):
                raise ValueError(f"pca: {self.pca} exceeds min(samples, dim) = {min(X.shape)}")
            self.centre = X.mean(axis=0)
            _, _, vt = np.linalg.svd(X - self.centre, full_matrices=False)
            self.components = vt[: self.pca]
        return self

    def _concat(self, raw):
        if len(raw) != len(self.modalities):
            raise ValueError(f"raw: expected {len(self.modalities)} modality arrays, got {len(raw)}")
        r = len(raw)
        return np.hstack([l2_rows(x - mu) / np.sqrt(r) for x, mu in zip(raw, self.means, strict=True)])

    def transform(self, raw) -> np.ndarray:
        """(N, dim) unit rows from per-modality raw arrays (see :meth:`raw`)."""
        if not self.means:
            raise RuntimeError("Multimodal: call fit() before transform/describe")
        X = self._concat(raw)
        if self.components is not None:
            X = l2_rows((X - self.centre) @ self.components.T)
        return X

    def describe(self, images) -> np.ndarray:
        """(N, dim) float64 unit rows."""
        return self.transform(self.raw(images))
