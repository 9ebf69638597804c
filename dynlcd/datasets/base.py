"""Shared pieces of the dataset loaders: the frame record (the file readers are in
:mod:`dynlcd.datasets.formats`, re-exported here).

Every reader checks what it reads and raises :class:`DatasetFormatError`
naming the file and what was wrong, so a bad file fails where it is read,
not as a shape mismatch three functions later.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynlcd.datasets.formats import (  # noqa: F401  (the readers live in formats; re-exported)
    DatasetFormatError,
    read_image,
    read_key_values,
    read_labels,
    read_mask,
    read_pose_rows,
    read_scan,
    to_homogeneous,
)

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


def poses_loop_truth(poses, times, radius: float, min_gap: float, causal: bool, **kw):
    """:func:`dynlcd.groundtruth.loop_pairs` on a dataset's poses; ``gap_unit="seconds"`` takes its ``times``."""
    from dynlcd.groundtruth import loop_pairs

    if kw.get("gap_unit") == "seconds" and kw.get("times") is None:
        kw["times"] = times
    return loop_pairs(poses, radius, min_gap, causal, **kw)
