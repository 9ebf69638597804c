"""The extractor protocol shared by every local-feature extractor.

An extractor is any object with

- ``extract(image) -> Features``: detect keypoints and describe them;
- ``describe_at(image, points) -> ndarray (P, D) float32``: describe given
  pixel locations (cross-path consistency needs descriptors at projected
  LiDAR points, not only at detected keypoints);
- a ``name`` string and a descriptor size ``dim``.

Images are numpy arrays: grey ``(H, W)`` or colour ``(H, W, 3)``, ``uint8``
in [0, 255] or floating point in [0, 1]. :func:`check_image` converts them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from dynlcd._checks import as_array

__all__ = ["Features", "Extractor", "check_image", "check_points", "to_gray"]


@dataclass
class Features:
    """Local features of one image.

    Attributes
    ----------
    keypoints : ndarray, shape (N, 2), float32
        Pixel coordinates ``(x, y)``: x to the right, y down, origin at the
        centre of the top-left pixel.
    descriptors : ndarray, shape (N, D), float32
        One L2-normalised row per keypoint.
    scores : ndarray, shape (N,), float32
        Detector response per keypoint (larger is stronger).
    scales : ndarray, shape (N,), float32, optional
        Keypoint scale in pixels, where the detector has one.
    dense : dict of str to ndarray, optional
        Dense maps when the extractor has them, e.g. ``"descriptors"``
        ``(D, H, W)`` and ``"scores"`` ``(H, W)``.
    """

    keypoints: np.ndarray
    descriptors: np.ndarray
    scores: np.ndarray
    scales: np.ndarray | None = None
    dense: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        n = len(self.keypoints)
        if self.keypoints.ndim != 2 or self.keypoints.shape[1] != 2:
            raise ValueError(f"keypoints: expected shape (N, 2), got {self.keypoints.shape}")
        if self.descriptors.ndim != 2 or len(self.descriptors) != n:
            raise ValueError(f"descriptors: expected shape ({n}, D), got {self.descriptors.shape}")
        if self.scores.shape != (n,):
            raise ValueError(f"scores: expected shape ({n},), got {self.scores.shape}")
        if self.scales is not None and self.scales.shape != (n,):
            raise ValueError(f"scales: expected shape ({n},), got {self.scales.shape}")

    def __len__(self) -> int:
        return len(self.keypoints)

    @property
    def dim(self) -> int:
        return self.descriptors.shape[1]


@runtime_checkable
class Extractor(Protocol):
    """What every extractor provides (duck-typed)."""

    name: str
    dim: int

    def extract(self, image: np.ndarray) -> Features: ...

    def describe_at(self, image: np.ndarray, points: np.ndarray) -> np.ndarray: ...


def check_image(image: np.ndarray, name: str = "image", *, channels: int | None = None) -> np.ndarray:
    """Validate an image and return it as float32 in [0, 1].

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3), uint8 or float
    channels : {1, 3}, optional
        Convert to this many channels (grey is replicated; colour is averaged
        with ITU-R 601 weights). Default: keep.

    Returns
    -------
    ndarray, float32, shape (H, W) or (H, W, 3)

    Raises
    ------
    TypeError, ValueError
        With the expected shape or dtype and what was given.
    """
    if not isinstance(image, np.ndarray):
        raise TypeError(f"{name}: expected a numpy array, got {type(image).__name__}")
    if image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] not in (1, 3)):
        raise ValueError(f"{name}: expected shape (H, W) or (H, W, 3), got {image.shape}")
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise ValueError(f"{name}: empty image of shape {image.shape}")
    if image.dtype == np.uint8:
        out = image.astype(np.float32) / 255.0
    elif image.dtype.kind == "f":
        if not np.isfinite(image).all():
            raise ValueError(f"{name}: contains NaN or infinite values")
        out = image.astype(np.float32, copy=False)
    else:
        raise TypeError(f"{name}: expected dtype uint8 or float, got {image.dtype}")
    if out.ndim == 3 and out.shape[2] == 1:
        out = out[:, :, 0]
    if channels == 1 and out.ndim == 3:
        out = to_gray(out)
    elif channels == 3 and out.ndim == 2:
        out = np.repeat(out[:, :, None], 3, axis=2)
    elif channels not in (None, 1, 3):
        raise ValueError(f"channels: expected 1, 3 or None, got {channels}")
    return out


# OpenCV's fixed-point RGB -> grey weights for 8-bit images (ITU-R 601 scaled by 2**15, rounded)
_GRAY_SHIFT = 15
_GRAY_WEIGHTS = (9798, 19235, 3735)  # R, G, B; they sum to 2**15


def to_gray(image: np.ndarray) -> np.ndarray:
    """ITU-R 601 luma of an ``(H, W, 3)`` RGB image, as ``cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)``.

    ``(H, W)`` passes through. A ``uint8`` image is converted with OpenCV's
    fixed-point rule, ``(9798 R + 19235 G + 3735 B + 2**14) >> 15``: rounded
    to the nearest grey level, the same bytes as OpenCV (truncating the
    float sum would put 65 of the 256 greys ``(v, v, v)`` one level low).
    Other integer images are rounded to the nearest level; a float image
    gets ``0.299 R + 0.587 G + 0.114 B`` in its own dtype.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3) or (H, W), uint8 or float

    Returns
    -------
    ndarray, shape (H, W), the input's dtype

    Examples
    --------
    >>> to_gray(np.full((1, 1, 3), 77, np.uint8)).tolist()
    [[77]]
    """
    if image.ndim == 2:
        return image
    if image.dtype == np.uint8:
        r, g, b = (image[..., c].astype(np.int32) for c in range(3))
        wr, wg, wb = _GRAY_WEIGHTS
        y = (r * wr + g * wg + b * wb + (1 << (_GRAY_SHIFT - 1))) >> _GRAY_SHIFT
        return y.astype(np.uint8)
    if image.dtype.kind in "iu":  # other integers: rounded too, never truncated
        x = image.astype(np.float64)
        return np.rint(x[..., 0] * 0.299 + x[..., 1] * 0.587 + x[..., 2] * 0.114).astype(image.dtype)
    return (image[..., 0] * 0.299 + image[..., 1] * 0.587 + image[..., 2] * 0.114).astype(image.dtype)


def check_points(points: np.ndarray, name: str = "points") -> np.ndarray:
    """Validate pixel locations: ``(P, 2)`` finite floats ``(x, y)``; returns float32."""
    return as_array(points, name, shape=(None, 2), kinds="fiu", dtype=np.float32, letters="P")
