"""Page 10 (the synthetic world): image statistics, the LiDAR-to-camera check, the dynamic share.

What the page measures about ``data_synth``'s output, as functions of
rendered folders and frames. ``data_synth`` itself is imported only inside
:func:`dynamic_share`, which renders (``dynlcd`` never imports it at import
time).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from dynlcd.experiments._base import Table

__all__ = ["image_stats", "image_stats_table", "lidar_in_image", "dynamic_share"]


def image_stats(image: np.ndarray) -> dict:
    """Mean, standard deviation, mean Sobel gradient, ORB and FAST keypoint counts of one grey image.

    Parameters
    ----------
    image : ndarray, shape (H, W), uint8
    """
    import cv2

    gx = cv2.Sobel(image, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(image, cv2.CV_32F, 0, 1)
    orb = cv2.ORB.create(nfeatures=1000)
    fast = cv2.FastFeatureDetector.create()
    return {"mean": float(image.mean()), "std": float(image.std()), "gradient": float(np.hypot(gx, gy).mean()),
            "ORB": len(orb.detect(image, None)), "FAST": len(fast.detect(image, None))}


def image_stats_table(groups: dict[str, Sequence[np.ndarray]]) -> Table:
    """:func:`image_stats` averaged per group of images (e.g. ``{"synthetic": [...], "KITTI 00": [...]}``)."""
    rows = []
    for name, images in groups.items():
        stats = [image_stats(im) for im in images]
        if not stats:
            continue
        rows.append({"images": name, "n": len(stats), **{k: float(np.mean([s[k] for s in stats])) for k in stats[0]}})
    return Table(rows)


def lidar_in_image(scan: np.ndarray, P: np.ndarray, Tr: np.ndarray, image_shape: tuple[int, int],
                   min_depth: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Pixels and depths of the scan points in front of the camera and inside the image.

    Parameters
    ----------
    scan : ndarray, shape (N, 4) or (N, 3)
        Velodyne points.
    P : ndarray, shape (3, 4)
        Camera projection matrix.
    Tr : ndarray, shape (3, 4) or (4, 4)
        Velodyne to camera-0 transform.
    image_shape : (int, int)
        ``(H, W)``.
    min_depth : float
        Points closer than this in front of the camera (m) are dropped.

    Returns
    -------
    uv : ndarray, shape (M, 2), float64
    depth : ndarray, shape (M,), float64
    """
    X = np.c_[np.asarray(scan)[:, :3], np.ones(len(scan))] @ np.asarray(Tr)[:3].T
    X = X[X[:, 2] > min_depth]
    uvw = np.c_[X, np.ones(len(X))] @ np.asarray(P).T
    uv = uvw[:, :2] / uvw[:, 2:]
    h, w = image_shape
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    return uv[inside], X[inside, 2]


def dynamic_share(presets: Iterable[str], ratios: Iterable[float], *, frames: int, seed: int,
                  poses_00: str | Path | None = None) -> Table:
    """Requested ``dynamic_ratio`` against the measured share of moving LiDAR points, per preset and sequence.

    Renders (or reads from the data_synth cache) each preset at each ratio
    without images. ``kitti-trajectory`` needs the real KITTI 00 poses
    (``poses_00``) and is skipped without them.

    Returns
    -------
    Table
        Columns ``preset``, ``sequence``, ``requested``, ``measured``,
        ``median per frame``, ``moving agents``.
    """
    import json

    import data_synth

    rows = []
    for preset in presets:
        extra: dict = {}
        if preset == "kitti-trajectory":
            if poses_00 is None or not Path(poses_00).is_file():
                continue
            extra["poses_path"] = str(poses_00)
        if preset == "multi-traversal":
            extra["traversals"] = 2
        for r in ratios:
            c = data_synth.presets.get(preset, seed=seed, frames=frames, dynamic_ratio=r, write_images=False, **extra)
            meta = json.loads((data_synth.generate(c) / "meta.json").read_text())
            for seq, s in sorted(meta["sequences"].items()):
                rows.append({"preset": preset, "sequence": seq, "requested": float(r),
                             "measured": float(s["dynamic_share_measured"]),
                             "median per frame": float(s["dynamic_share_per_frame_quartiles"][1]),
                             "moving agents": int(s["agents"]["moving"])})
    return Table(rows)
