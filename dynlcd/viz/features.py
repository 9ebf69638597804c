"""Plots for local features (ALIKE, built-in extractor, matches)."""

from __future__ import annotations

import numpy as np

from dynlcd.viz._base import axes

__all__ = ["plot_feature_keypoints", "plot_feature_matches", "plot_method_bars"]


def _axes(ax=None, figsize=(10, 3.5)):
    return axes(ax, figsize)


def _show(ax, image):
    image = np.asarray(image)
    if image.ndim == 2:
        ax.imshow(image, cmap="gray", interpolation="nearest")
    else:
        ax.imshow(np.clip(image, 0, 255 if image.dtype == np.uint8 else 1), interpolation="nearest")
    ax.set_xticks([])
    ax.set_yticks([])


def plot_feature_keypoints(image: np.ndarray, keypoints: np.ndarray, scores: np.ndarray | None = None, *, ax=None,
                   title: str | None = None, size: float = 4.0, cmap: str = "autumn"):
    """Draw keypoints on an image, coloured by score when given.

    Parameters
    ----------
    image : ndarray, (H, W) or (H, W, 3)
    keypoints : ndarray, shape (N, 2), pixel x, y
    scores : ndarray, shape (N,), optional
    """
    kp = np.asarray(keypoints, dtype=float).reshape(-1, 2)
    ax = _axes(ax)
    _show(ax, image)
    if scores is not None:
        scores = np.asarray(scores, dtype=float)
        if scores.shape != (len(kp),):
            raise ValueError(f"scores: expected shape ({len(kp)},), got {scores.shape}")
    ax.scatter(kp[:, 0], kp[:, 1], s=size, c=scores if scores is not None else "yellow", cmap=cmap,
               linewidths=0)
    ax.set_title(title if title else f"{len(kp)} keypoints", fontsize="medium")
    return ax


def plot_feature_matches(image1: np.ndarray, image2: np.ndarray, kp1: np.ndarray, kp2: np.ndarray, matches: np.ndarray,
                 inliers: np.ndarray | None = None, *, ax=None, title: str | None = None, max_lines: int = 400,
                 stack: str = "auto", seed: int = 0):
    """Draw matches between two images placed one above the other (or side by side).

    Parameters
    ----------
    image1, image2 : ndarray, (H, W) or (H, W, 3), same dtype
    kp1 : ndarray, shape (N1, 2); kp2 : ndarray, shape (N2, 2)
    matches : ndarray, shape (M, 2), int
        Index pairs into kp1, kp2.
    inliers : ndarray, shape (M,), bool, optional
        Inliers green, outliers red.
    max_lines : int
        Draw at most this many (a fixed random subset, ``seed``).
    stack : {"auto", "vertical", "horizontal"}
        ``auto``: vertical for wide images.
    """
    kp1 = np.asarray(kp1, float).reshape(-1, 2)
    kp2 = np.asarray(kp2, float).reshape(-1, 2)
    matches = np.asarray(matches, dtype=np.int64).reshape(-1, 2)
    if inliers is not None:
        inliers = np.asarray(inliers, dtype=bool)
        if inliers.shape != (len(matches),):
            raise ValueError(f"inliers: expected shape ({len(matches)},), got {inliers.shape}")
    im1, im2 = np.asarray(image1), np.asarray(image2)
    if im1.ndim != im2.ndim:
        raise ValueError(f"image1, image2: expected the same number of channels, got {im1.shape} and {im2.shape}")
    vertical = stack == "vertical" or (stack == "auto" and im1.shape[1] > 1.5 * im1.shape[0])
    h, w = max(im1.shape[0], im2.shape[0]), max(im1.shape[1], im2.shape[1])
    if vertical:
        canvas = np.zeros((im1.shape[0] + im2.shape[0], w) + im1.shape[2:], im1.dtype)
        canvas[: im1.shape[0], : im1.shape[1]] = im1
        canvas[im1.shape[0] :, : im2.shape[1]] = im2
        off = np.array([0.0, im1.shape[0]])
    else:
        canvas = np.zeros((h, im1.shape[1] + im2.shape[1]) + im1.shape[2:], im1.dtype)
        canvas[: im1.shape[0], : im1.shape[1]] = im1
        canvas[: im2.shape[0], im1.shape[1] :] = im2
        off = np.array([im1.shape[1], 0.0])
    ax = _axes(ax, figsize=(10, 6) if vertical else (10, 4))
    _show(ax, canvas)
    sel: np.ndarray = np.arange(len(matches))
    if len(sel) > max_lines:
        sel = np.sort(np.random.default_rng(seed).choice(len(sel), max_lines, replace=False))
    from matplotlib.collections import LineCollection

    p = kp1[matches[sel, 0]]
    q = kp2[matches[sel, 1]] + off
    colours = ["lime" if inliers is None or inliers[i] else "red" for i in sel]
    ax.add_collection(LineCollection(list(np.stack([p, q], axis=1)), colors=colours, linewidths=0.5, alpha=0.7))
    ax.scatter(*p.T, s=2, c=colours, linewidths=0)
    ax.scatter(*q.T, s=2, c=colours, linewidths=0)
    if title is None:
        title = f"{len(matches)} matches"
        if inliers is not None:
            title += f", {inliers.mean() if len(inliers) else 0:.0%} inliers (green)"
    ax.set_title(title, fontsize="medium")
    return ax


def plot_method_bars(labels, values, *, ax=None, title: str | None = None, ylabel: str = "", fmt: str = "{:.2f}",
              colors=None):
    """Bar chart of one number per method, values written on the bars.

    Parameters
    ----------
    labels : sequence of str, length K
    values : sequence of float, length K
    """
    labels = list(labels)
    values = np.asarray(values, dtype=float)
    if values.shape != (len(labels),):
        raise ValueError(f"values: expected shape ({len(labels)},), got {values.shape}")
    ax = _axes(ax, figsize=(6, 3))
    bars = ax.bar(labels, values, color=colors if colors is not None else "tab:blue")
    for b, v in zip(bars, values, strict=True):
        ax.text(b.get_x() + b.get_width() / 2, b.get_height(), fmt.format(v), ha="center", va="bottom",
                fontsize="small")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize="medium")
    return ax
