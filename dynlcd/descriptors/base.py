"""The descriptor protocol and small shared helpers."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Descriptor", "as_images", "l2_rows", "gray_float"]


@runtime_checkable
class Descriptor(Protocol):
    """A global image descriptor: one vector per image.

    Attributes
    ----------
    name : str
    dim : int
        Length of each descriptor (known after ``fit`` for learned ones).
    """

    name: str

    @property
    def dim(self) -> int: ...

    def describe(self, images) -> np.ndarray:
        """``images`` (a sequence of (H, W) or (H, W, 3) arrays) -> (N, dim) float64."""


def as_images(images) -> list[np.ndarray]:
    """Validate a batch of images: a list/tuple of 2-D or (H, W, 3) arrays, or one (N, H, W[, 3]) array."""
    if isinstance(images, np.ndarray):
        if images.ndim not in (3, 4):
            raise ValueError(f"images: expected an (N, H, W) or (N, H, W, 3) array, got shape {images.shape}")
        images = list(images)
    out = []
    for k, im in enumerate(images):
        im = np.asarray(im)
        if im.ndim not in (2, 3) or (im.ndim == 3 and im.shape[2] != 3):
            raise ValueError(f"images[{k}]: expected (H, W) or (H, W, 3), got shape {im.shape}")
        if im.dtype.kind == "f" and not np.all(np.isfinite(im)):
            raise ValueError(f"images[{k}]: contains non-finite values")
        out.append(im)
    return out


def gray_float(image: np.ndarray) -> np.ndarray:
    """Grey float32 image in [0, 1] (uint8 scaled by 1/255; floats kept)."""
    from dynlcd.features.base import to_gray

    image = np.asarray(image)
    scale = 1.0 / 255.0 if image.dtype == np.uint8 else 1.0
    return to_gray(image.astype(np.float32)) * np.float32(scale)


def l2_rows(x: np.ndarray) -> np.ndarray:
    """Scale each row to unit Euclidean norm (zero rows stay zero)."""
    x = np.asarray(x, dtype=np.float64)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return np.where(n > 1e-12, x / np.where(n > 1e-12, n, 1.0), 0.0)
