"""Plots for the synthetic world (data_synth chapter).

These take plain arrays (the notebook reads them from the KITTI-layout
files or from ``data_synth.maps``), so :mod:`dynlcd` never imports
``data_synth``.
"""

from __future__ import annotations

import numpy as np

from dynlcd.viz._base import axes

__all__ = ["plot_town_map", "plot_image_grid", "plot_mask_overlay", "plot_scan_bev", "plot_lidar_on_image",
           "plot_dynamic_share", "plot_calibration", "semantic_colors"]

# Colours of SemanticKITTI classes (a few groups), RGB in [0, 1].
_CLASS_COLORS = {
    0: (0.0, 0.0, 0.0), 10: (0.25, 0.45, 1.0), 11: (0.3, 0.6, 1.0), 30: (1.0, 0.6, 0.2), 31: (1.0, 0.4, 0.8),
    40: (0.55, 0.55, 0.55), 44: (0.65, 0.5, 0.65), 48: (0.75, 0.65, 0.5), 49: (0.5, 0.4, 0.3), 50: (0.85, 0.75, 0.2),
    51: (0.8, 0.5, 0.3), 60: (1.0, 1.0, 1.0), 70: (0.1, 0.7, 0.1), 71: (0.45, 0.3, 0.1), 72: (0.5, 0.8, 0.3),
    80: (0.9, 0.9, 0.6), 81: (1.0, 0.1, 0.1), 252: (1.0, 0.0, 0.0), 253: (1.0, 0.0, 0.6), 254: (1.0, 0.3, 0.0),
}
_GROUND_CODES = [(0.2, 0.2, 0.22), (0.9, 0.9, 0.9), (0.72, 0.7, 0.66), (0.55, 0.75, 0.45), (0.3, 0.3, 0.32),
                 (0.7, 0.65, 0.6), (0.6, 0.6, 0.58)]


def _axes(ax=None, figsize=(6, 5)):
    return axes(ax, figsize)


def semantic_colors(labels: np.ndarray) -> np.ndarray:
    """RGB colour (N, 3) float of SemanticKITTI labels (uint32 with instance in the high 16 bits, or classes)."""
    sem = np.asarray(labels).astype(np.int64) & 0xFFFF
    out = np.full((len(sem), 3), 0.5)
    for k, c in _CLASS_COLORS.items():
        out[sem == k] = c
    return out


def plot_town_map(xy: np.ndarray, *, ground: np.ndarray | None = None, extent=None, buildings=None, trees=None,
                  loop: np.ndarray | None = None, reverse: np.ndarray | None = None, ax=None, title: str | None = None):
    """Map of a synthetic town with the route; revisiting frames highlighted.

    Parameters
    ----------
    xy : ndarray (N, 2)            route positions, metres (world x, y)
    ground : ndarray (H, W) uint8  ground raster codes (road, marking, sidewalk, grass, parking, floor, kerb)
    extent : (x0, x1, y0, y1)      world extent of ``ground``
    buildings : ndarray (B, 4, 2)  building footprint corners
    trees : ndarray (T, 3)         tree x, y, crown radius
    loop : ndarray (N,) bool       frames that revisit a place (same direction or not)
    reverse : ndarray (N,) bool    frames that revisit a place in the opposite direction
    """
    from matplotlib.collections import PatchCollection
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Circle, Polygon

    xy = np.asarray(xy, float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy: expected shape (N, 2), got {xy.shape}")
    ax = _axes(ax, figsize=(7, 6))
    if ground is not None:
        ax.imshow(ground, origin="lower", extent=extent, cmap=ListedColormap(_GROUND_CODES), vmin=-0.5,
                  vmax=len(_GROUND_CODES) - 0.5, interpolation="nearest")
    if buildings is not None and len(buildings):
        ax.add_collection(PatchCollection([Polygon(b) for b in buildings], facecolor=(0.8, 0.55, 0.35),
                                          edgecolor=(0.4, 0.25, 0.15), lw=0.3))
    if trees is not None and len(trees):
        ax.add_collection(PatchCollection([Circle((t[0], t[1]), t[2]) for t in trees], facecolor=(0.15, 0.5, 0.15),
                                          edgecolor="none", alpha=0.8))
    ax.plot(xy[:, 0], xy[:, 1], color="k", lw=1.0, label="route")
    if loop is not None:
        loop = np.asarray(loop, bool)
        same = loop & ~(np.asarray(reverse, bool) if reverse is not None else np.zeros_like(loop))
        ax.scatter(*xy[same].T, s=5, color="tab:blue", zorder=3, label="revisit, same direction")
    if reverse is not None:
        ax.scatter(*xy[np.asarray(reverse, bool)].T, s=5, color="tab:red", zorder=3, label="revisit, reverse")
    ax.scatter(*xy[0], marker="*", s=120, color="gold", edgecolor="k", zorder=4, label="start")
    ax.set_aspect("equal")
    pad = 25
    ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
    ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper right", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_image_grid(images, titles=None, *, ncols: int = 2, width: float = 12.0, cmap: str = "gray"):
    """Images in a grid (grey or RGB uint8), each with an optional title; returns the figure."""
    import matplotlib.pyplot as plt

    images = list(images)
    if not images:
        raise ValueError("images: expected at least one image")
    nrows = int(np.ceil(len(images) / ncols))
    h, w = images[0].shape[:2]
    fig, axs = plt.subplots(nrows, ncols, figsize=(width, width / ncols * h / w * nrows * 1.15), squeeze=False,
                            constrained_layout=True)
    for k, ax in enumerate(axs.ravel()):
        ax.axis("off")
        if k < len(images):
            im = images[k]
            ax.imshow(im, cmap=cmap if im.ndim == 2 else None, vmin=0, vmax=255)
            if titles is not None:
                ax.set_title(titles[k], fontsize="small")
    return fig


def plot_mask_overlay(image: np.ndarray, mask: np.ndarray, *, ax=None, color=(1.0, 0.0, 0.0), alpha: float = 0.5,
                      title: str | None = None):
    """An image with a boolean (or 0/255) mask tinted in ``color``."""
    image = np.asarray(image)
    mask = np.asarray(mask) > 0
    if mask.shape != image.shape[:2]:
        raise ValueError(f"mask: expected shape {image.shape[:2]}, got {mask.shape}")
    rgb = np.repeat(image[..., None], 3, -1) if image.ndim == 2 else image[..., :3]
    rgb = rgb.astype(float) / 255.0
    rgb[mask] = (1 - alpha) * rgb[mask] + alpha * np.asarray(color)
    ax = _axes(ax, figsize=(8, 3))
    ax.imshow(rgb)
    ax.axis("off")
    if title:
        ax.set_title(title, fontsize="small")
    return ax


def plot_scan_bev(points: np.ndarray, labels: np.ndarray | None = None, *, ax=None, extent: float = 40.0,
                  size: float = 0.3, title: str | None = None):
    """Bird's-eye view of a scan (velodyne frame, x forward up), coloured by class or reflectance.

    Parameters
    ----------
    points : ndarray (N, >=3) float   x, y, z (, reflectance)
    labels : ndarray (N,) uint32      SemanticKITTI labels; moving classes drawn on top in red
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 3:
        raise ValueError(f"points: expected shape (N, >=3), got {points.shape}")
    ax = _axes(ax, figsize=(5, 5))
    keep = (np.abs(points[:, 0]) < extent) & (np.abs(points[:, 1]) < extent)
    p = points[keep]
    if labels is not None:
        lab = np.asarray(labels)[keep]
        col = semantic_colors(lab)
        moving = (lab.astype(np.int64) & 0xFFFF) >= 252
        ax.scatter(-p[~moving, 1], p[~moving, 0], s=size, c=col[~moving], linewidths=0)
        ax.scatter(-p[moving, 1], p[moving, 0], s=size * 6, c=col[moving], linewidths=0)
    else:
        c = p[:, 3] if p.shape[1] > 3 else p[:, 2]
        ax.scatter(-p[:, 1], p[:, 0], s=size, c=c, cmap="viridis", linewidths=0)
    ax.set_facecolor("black")
    ax.set_aspect("equal")
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_xlabel("-y (right) [m]")
    ax.set_ylabel("x (forward) [m]")
    if title:
        ax.set_title(title, fontsize="small")
    return ax


def plot_lidar_on_image(image: np.ndarray, uv: np.ndarray, depth: np.ndarray, *, ax=None, max_depth: float = 40.0,
                        title: str | None = None):
    """LiDAR points projected into an image (pixel coordinates ``uv`` (N, 2)), coloured by depth."""
    ax = _axes(ax, figsize=(8, 3))
    ax.imshow(image, cmap="gray" if np.asarray(image).ndim == 2 else None)
    ax.scatter(uv[:, 0], uv[:, 1], s=1.5, c=np.clip(depth, 0, max_depth), cmap="turbo", linewidths=0, alpha=0.8)
    ax.set_xlim(0, image.shape[1])
    ax.set_ylim(image.shape[0], 0)
    ax.axis("off")
    if title:
        ax.set_title(title, fontsize="small")
    return ax


def plot_dynamic_share(requested, measured, *, names=None, ax=None, title: str | None = None):
    """Measured share of moving LiDAR points against the requested ``dynamic_ratio``.

    ``names`` (optional) groups the points (one marker per preset).
    """
    requested = np.asarray(requested, float)
    measured = np.asarray(measured, float)
    if requested.shape != measured.shape:
        raise ValueError(f"measured: expected shape {requested.shape}, got {measured.shape}")
    ax = _axes(ax, figsize=(5, 4))
    top = max(0.35, float(np.nanmax(np.r_[requested, measured])) * 1.1)
    ax.plot([0, top], [0, top], color="0.6", ls="--", lw=1, label="measured = requested")
    names = np.asarray(names if names is not None else ["data"] * len(requested))
    for k, n in enumerate(dict.fromkeys(names)):
        sel = names == n
        ax.plot(requested[sel], measured[sel], marker="os^Dv"[k % 5], ls="-" if sel.sum() > 1 else "none", label=n)
    ax.set_xlim(0, top)
    ax.set_ylim(0, top)
    ax.set_xlabel("requested dynamic_ratio")
    ax.set_ylabel("measured share of moving LiDAR points")
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_calibration(rows, *, ax=None, title: str | None = None):
    """Synthetic / real ratio of each calibration statistic against its band.

    Parameters
    ----------
    rows : list of dict
        Rows of ``dynlcd.experiments.calibration.compare`` (``statistic``,
        ``ratio``, ``band``); rows without a ratio (absolute bands) are skipped.
    """
    import re

    ax = _axes(ax, (6.5, 3.2))
    rows = [r for r in rows if np.isfinite(float(r["ratio"]))]
    for k, r in enumerate(rows):
        lo, hi = (float(v) for v in re.findall(r"[\d.]+", r["band"])[:2])
        ax.plot([lo, hi], [k, k], color="0.75", lw=8, solid_capstyle="butt")
        ok = lo <= float(r["ratio"]) <= hi
        ax.plot(float(r["ratio"]), k, "o", color="tab:green" if ok else "tab:red", ms=8)
    ax.axvline(1.0, color="k", lw=0.8, ls=":")
    ax.set_yticks(range(len(rows)), [r["statistic"] for r in rows])
    ax.set_xlabel("synthetic / real KITTI (median); grey: band")
    ax.set_ylim(-0.6, len(rows) - 0.4)
    if title:
        ax.set_title(title)
    return ax
