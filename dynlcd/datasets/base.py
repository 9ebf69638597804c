"""Shared pieces of the dataset loaders: the frame record and file readers.

Every reader checks what it reads and raises :class:`DatasetFormatError`
naming the file and what was wrong, so a bad file fails where it is read,
not as a shape mismatch three functions later.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "Frame",
    "DatasetFormatError",
    "poses_loop_truth",
    "read_scan",
    "read_labels",
    "read_image",
    "read_mask",
    "read_pose_rows",
    "read_key_values",
    "natural_key",
    "to_homogeneous",
]

log = logging.getLogger(__name__)


class DatasetFormatError(ValueError):
    """A dataset file is missing, malformed or inconsistent with another file."""


@dataclass
class Frame:
    """One frame of a dataset, with whatever the dataset has (others are None).

    Attributes
    ----------
    index : int
        Position in the dataset (``ds[index]``).
    frame_id : int or None
        The dataset's own frame number (e.g. the KITTI-360 raw frame), when
        it differs from ``index``.
    name : str or None
        File stem of the frame (e.g. ``"000720"``, ``"images-00010"``).
    timestamp : float or None
        Seconds (relative to the sequence start where the dataset says so).
    pose : ndarray (4, 4) float64 or None
        Pose of the frame (the dataset's documented pose frame).
    scan : ndarray (N, 4) float32 or None
        LiDAR points x, y, z, reflectance in the sensor frame.
    labels : ndarray (N,) uint32 or None
        Per-point labels (SemanticKITTI: low 16 bits class, high 16 instance).
    image_0, image_2 : ndarray or None
        KITTI left grey ``(H, W) uint8`` and left colour ``(H, W, 3) uint8`` RGB.
        For KITTI-360, ``image_0`` is the rectified left perspective image (RGB).
    dynamic_0, dynamic_2 : ndarray (H, W) bool or None
        Per-pixel dynamic-object masks for image_0 / image_2 (synthetic world).
    image : ndarray or None
        The image of an image-sequence dataset (grey ``(H, W)`` or RGB ``(H, W, 3)``, uint8).
    extra : dict
        Anything else a loader provides (documented by that loader).
    """

    index: int
    frame_id: int | None = None
    name: str | None = None
    timestamp: float | None = None
    pose: np.ndarray | None = None
    scan: np.ndarray | None = None
    labels: np.ndarray | None = None
    image_0: np.ndarray | None = None
    image_2: np.ndarray | None = None
    dynamic_0: np.ndarray | None = None
    dynamic_2: np.ndarray | None = None
    image: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def natural_key(s: str):
    """Sort key that orders ``img2`` before ``img10``."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", str(s))]


def read_scan(path, *, check_nan: bool = True) -> np.ndarray:
    """Read a KITTI ``.bin`` scan: float32 x, y, z, reflectance.

    Parameters
    ----------
    path : path-like
    check_nan : bool
        Refuse scans with NaN or inf values.

    Returns
    -------
    ndarray, shape (N, 4), float32

    Raises
    ------
    DatasetFormatError
        Byte size not a multiple of 16 (4 float32 per point), or NaN points.
    FileNotFoundError
        The file does not exist.
    """
    path = Path(path)
    raw = np.fromfile(path, dtype=np.float32)
    if raw.size % 4:
        raise DatasetFormatError(
            f"{path}: corrupted scan, {raw.size * 4} bytes is not a multiple of 16 (4 float32 per point)")
    pts = raw.reshape(-1, 4)
    # fast screen: the dot product is finite when every value is (NaN/inf propagate);
    # an overflow to inf on huge values falls through to the exact test
    if check_nan and not np.isfinite(np.dot(raw, raw)) and not np.isfinite(raw).all():
        bad = int((~np.isfinite(pts)).any(axis=1).sum())
        raise DatasetFormatError(f"{path}: {bad} of {len(pts)} points contain NaN or inf")
    return pts


def read_labels(path, n_points: int | None = None) -> np.ndarray:
    """Read a SemanticKITTI ``.label`` file: one uint32 per point.

    Raises
    ------
    DatasetFormatError
        Size not a multiple of 4 bytes, or a point count different from ``n_points``.
    """
    path = Path(path)
    size = path.stat().st_size
    if size % 4:
        raise DatasetFormatError(f"{path}: {size} bytes is not a multiple of 4 (one uint32 per point)")
    lab = np.fromfile(path, dtype=np.uint32)
    if n_points is not None and len(lab) != n_points:
        raise DatasetFormatError(f"{path}: {len(lab)} labels but the scan has {n_points} points")
    return lab


def read_image(path, *, gray: bool | None = None) -> np.ndarray:
    """Read an image file with OpenCV.

    Parameters
    ----------
    gray : bool or None
        True: ``(H, W) uint8``; False: ``(H, W, 3) uint8`` RGB; None: as stored
        (grey files stay ``(H, W)``, colour files become RGB).
    """
    import cv2

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: image not found")
    flag = cv2.IMREAD_GRAYSCALE if gray else (cv2.IMREAD_COLOR if gray is False else cv2.IMREAD_UNCHANGED)
    img = cv2.imread(str(path), flag)
    if img is None:
        raise DatasetFormatError(f"{path}: OpenCV could not decode the image")
    if img.dtype != np.uint8:
        img = img.astype(np.float32)
        img = np.clip(img / max(float(img.max()), 1.0) * 255.0, 0, 255).astype(np.uint8)
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = img[:, :, :3]
        img = np.ascontiguousarray(img[:, :, ::-1])  # BGR -> RGB
    return img


def read_mask(path) -> np.ndarray:
    """Read a per-pixel mask (``.png``: nonzero = True; ``.npy``: bool/0-1 array, no pickle)."""
    path = Path(path)
    if path.suffix == ".npy":
        m = np.load(path, allow_pickle=False)
    else:
        m = read_image(path, gray=True)
    if m.ndim != 2:
        raise DatasetFormatError(f"{path}: expected a 2-D mask, got shape {m.shape}")
    return m != 0


def read_pose_rows(path, n_values: int | tuple[int, ...], *, first_is_index: bool = False):
    """Read a text file of poses, one per line, checking the column count.

    Parameters
    ----------
    path : path-like
    n_values : int or tuple of int
        Accepted numbers of matrix values per line (12 for 3×4, 16 for 4×4).
    first_is_index : bool
        The first column is an integer frame number (KITTI-360 ``data_poses``).

    Returns
    -------
    poses : ndarray, shape (N, 4, 4), float64
    index : ndarray, shape (N,), int64 (only when ``first_is_index``)

    Raises
    ------
    DatasetFormatError
        A line with the wrong number of columns or a non-number (names the line).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: pose file not found")
    accepted = (n_values,) if isinstance(n_values, int) else tuple(n_values)
    rows, idx = [], []
    with open(path) as f:
        for ln, line in enumerate(f, 1):
            parts = line.split()
            if not parts:
                continue
            if first_is_index:
                head, parts = parts[0], parts[1:]
                try:
                    idx.append(int(head))
                except ValueError:
                    raise DatasetFormatError(f"{path}, line {ln}: frame number {head!r} is not an integer") from None
            if len(parts) not in accepted:
                want = " or ".join(str(a) for a in accepted)
                raise DatasetFormatError(
                    f"{path}, line {ln}: expected {want} pose values{' after the frame number' if first_is_index else ''}, "
                    f"got {len(parts)}")
            try:
                rows.append(np.array(parts, dtype=np.float64))
            except ValueError:
                raise DatasetFormatError(f"{path}, line {ln}: not a number in {line.strip()[:60]!r}") from None
    poses = np.stack([to_homogeneous(r) for r in rows]) if rows else np.zeros((0, 4, 4))
    if not np.isfinite(poses).all():
        raise DatasetFormatError(f"{path}: poses contain NaN or inf")
    if first_is_index:
        index = np.asarray(idx, dtype=np.int64)
        if len(index) > 1 and np.any(np.diff(index) <= 0):
            raise DatasetFormatError(f"{path}: frame numbers are not strictly increasing")
        return poses, index
    return poses


def to_homogeneous(values) -> np.ndarray:
    """12 values (row-major 3×4) or 16 values (4×4) → ``(4, 4)`` float64."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 12:
        return np.vstack([v.reshape(3, 4), [0.0, 0.0, 0.0, 1.0]])
    if v.size == 16:
        return v.reshape(4, 4)
    raise ValueError(f"values: expected 12 or 16 numbers, got {v.size}")


def read_key_values(path, expected: dict[str, int | tuple[int, ...]] | None = None, *,
                    required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Read ``key: v1 v2 ...`` lines (KITTI calib files) into float64 arrays.

    Parameters
    ----------
    expected : dict, optional
        Accepted value counts per key; a key with another count is an error.
    required : tuple of str
        Keys that must be present.

    Raises
    ------
    FileNotFoundError, DatasetFormatError
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: calibration file not found")
    out: dict[str, np.ndarray] = {}
    with open(path) as f:
        for ln, line in enumerate(f, 1):
            if not line.strip():
                continue
            if ":" not in line:
                raise DatasetFormatError(f"{path}, line {ln}: expected 'key: values', got {line.strip()[:60]!r}")
            key, rest = line.split(":", 1)
            key = key.strip()
            try:
                vals = np.array(rest.split(), dtype=np.float64)
            except ValueError:
                # non-numeric entries (e.g. calib_time in KITTI raw) are skipped unless expected
                if expected and key in expected:
                    raise DatasetFormatError(f"{path}, line {ln}: {key} has non-numeric values") from None
                continue
            if expected and key in expected:
                acc = expected[key]
                acc = (acc,) if isinstance(acc, int) else tuple(acc)
                if vals.size not in acc:
                    raise DatasetFormatError(
                        f"{path}, line {ln}: {key} expected {' or '.join(map(str, acc))} values, got {vals.size}")
            out[key] = vals
    missing = [k for k in required if k not in out]
    if missing:
        raise DatasetFormatError(f"{path}: missing {', '.join(missing)}")
    return out


def poses_loop_truth(poses, times, radius: float, min_gap: float, causal: bool, **kw):
    """:func:`dynlcd.groundtruth.loop_pairs` on a dataset's poses; ``gap_unit="seconds"`` takes its ``times``."""
    from dynlcd.groundtruth import loop_pairs

    if kw.get("gap_unit") == "seconds" and kw.get("times") is None:
        kw["times"] = times
    return loop_pairs(poses, radius, min_gap, causal, **kw)
