"""Plots for dynamic-object suppression (seed 001 Eq. 1-10, BEV)."""

from __future__ import annotations

import numpy as np

from dynlcd.viz._base import axes

__all__ = [
    "plot_bev",
    "plot_bev_scores",
    "plot_image_scores",
    "plot_projection",
    "plot_series",
    "plot_roc_curves",
    "plot_dose_response",
]


def _axes(ax=None, figsize=(5, 4)):
    return axes(ax, figsize)


def _rgb(image):
    image = np.asarray(image, dtype=float)
    if image.ndim == 2:
        return image, "gray"
    if image.ndim == 3 and image.shape[2] == 3:
        return np.clip(image, 0, 1) if image.max() <= 1 else image / 255.0, None
    raise ValueError(f"image: expected shape (H, W) or (H, W, 3), got {image.shape}")


def plot_bev(bev_image, *, ax=None, title: str | None = None, channel: int | None = None):
    """Show a BEV image (``(H, W, 3)`` density / height / reflectance) or one channel.

    Forward is up and left is left (see :mod:`dynlcd.bev`).
    """
    ax = _axes(ax)
    img = np.asarray(bev_image)
    if channel is not None:
        img = img[..., channel]
    img, cmap = _rgb(img)
    ax.imshow(img, cmap=cmap, interpolation="nearest")
    ax.set_xlabel("BEV column (left ← → right)")
    ax.set_ylabel("BEV row (forward ↑)")
    if title:
        ax.set_title(title)
    return ax


def _scores_on(ax, background, xy, values, moving, vmin, vmax, cmap, size, colorbar):
    bg, bcmap = _rgb(background)
    if bg.ndim == 3:
        # a BEV image (black = empty): occupied cells in grey on white, so scores stand out
        bg = 1.0 - 0.45 * np.clip(bg.mean(axis=2) * 3, 0, 1)
        ax.imshow(bg, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    else:
        ax.imshow(bg, cmap=bcmap, interpolation="nearest", alpha=0.7)
    xy = np.asarray(xy, dtype=float)
    values = np.asarray(values, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(values) != len(xy):
        raise ValueError(f"xy, values: expected (N, 2) and (N,), got {xy.shape} and {values.shape}")
    sc = ax.scatter(xy[:, 0], xy[:, 1], c=values, s=size, cmap=cmap, vmin=vmin, vmax=vmax, linewidths=0)
    if moving is not None:
        moving = np.asarray(moving, dtype=bool)
        if moving.shape != (len(xy),):
            raise ValueError(f"moving: expected shape ({len(xy)},), got {moving.shape}")
        ax.scatter(xy[moving, 0], xy[moving, 1], s=size * 4, facecolors="none", edgecolors="red",
                   linewidths=0.8, label="truly moving")
        if moving.any():
            ax.legend(loc="lower right", fontsize="small")
    if colorbar:
        ax.figure.colorbar(sc, ax=ax, shrink=0.8).set_label(colorbar)
    ax.set_xlim(-0.5, bg.shape[1] - 0.5)
    ax.set_ylim(bg.shape[0] - 0.5, -0.5)
    return sc


def plot_bev_scores(bev_image, xy, values, moving=None, *, ax=None, title: str | None = None,
                    vmin: float = 0.0, vmax: float = 1.0, cmap: str = "magma", size: float = 14,
                    colorbar: str | None = "score"):
    """Per-feature scores (S1, S2, q, ...) over a BEV image, truly moving features circled red.

    Parameters
    ----------
    bev_image : ndarray, shape (H, W) or (H, W, 3)
    xy : ndarray, shape (N, 2)
        BEV pixels ``(col, row)``.
    values : ndarray, shape (N,)
    moving : ndarray, shape (N,), bool, optional
    """
    ax = _axes(ax)
    _scores_on(ax, bev_image, xy, values, moving, vmin, vmax, cmap, size, colorbar)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title)
    return ax


def plot_image_scores(image, uv, values, moving=None, *, ax=None, title: str | None = None,
                      vmin: float = 0.0, vmax: float = 1.0, cmap: str = "magma", size: float = 16,
                      colorbar: str | None = "score"):
    """Per-feature scores at their camera-image projections ``uv`` ``(N, 2)``."""
    ax = _axes(ax, figsize=(9, 3))
    _scores_on(ax, image, uv, values, moving, vmin, vmax, cmap, size, colorbar)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title)
    return ax


def plot_projection(image, uv, depth, *, ax=None, title: str | None = None, size: float = 1.5,
                    max_depth: float = 50.0):
    """LiDAR points projected into a camera image, coloured by depth (near = yellow)."""
    ax = _axes(ax, figsize=(10, 3.2))
    bg, cmap = _rgb(image)
    ax.imshow(bg, cmap=cmap or None)
    uv = np.asarray(uv, dtype=float)
    depth = np.asarray(depth, dtype=float)
    sc = ax.scatter(uv[:, 0], uv[:, 1], c=np.minimum(depth, max_depth), s=size, cmap="viridis_r",
                    vmin=0, vmax=max_depth, linewidths=0)
    ax.figure.colorbar(sc, ax=ax, shrink=0.8, pad=0.01).set_label("depth [m]")
    ax.set_xlim(-0.5, bg.shape[1] - 0.5)
    ax.set_ylim(bg.shape[0] - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title)
    return ax


def plot_series(x, series: dict, *, ax=None, title: str | None = None, xlabel: str = "frame",
                ylabel: str = "", ylim=None, styles: dict | None = None, shade=None):
    """Several named curves over a common x (e.g. S2 of cells over time, or a parameter sweep).

    Parameters
    ----------
    x : ndarray, shape (T,)
    series : dict of str to ndarray (T,)
    shade : ndarray, shape (T,), bool, optional
        x ranges to shade (e.g. when a car occupies the cell).
    """
    ax = _axes(ax)
    x = np.asarray(x)
    if shade is not None:
        shade = np.asarray(shade, dtype=bool)
        ax.fill_between(x, 0, 1, where=shade, color="0.85", step="mid", transform=ax.get_xaxis_transform(),
                        label="object present")
    for name, y in series.items():
        y = np.asarray(y)
        if y.shape != x.shape:
            raise ValueError(f"series[{name!r}]: expected shape {x.shape}, got {y.shape}")
        ax.plot(x, y, label=name, **((styles or {}).get(name, {})))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_roc_curves(scores: dict, moving, *, ax=None, title: str | None = None):
    """ROC curves of several scores for separating moving (True) from static features.

    Parameters
    ----------
    scores : dict of str to ndarray (N,)
        Larger = more likely moving. NaN entries are dropped per score.
    moving : ndarray, shape (N,), bool
    """
    from sklearn.metrics import roc_auc_score, roc_curve

    ax = _axes(ax, figsize=(4.5, 4))
    moving = np.asarray(moving, dtype=bool)
    for name, s in scores.items():
        s = np.asarray(s, dtype=float)
        ok = np.isfinite(s)
        if ok.sum() < 2 or len(np.unique(moving[ok])) < 2:
            continue
        fpr, tpr, _ = roc_curve(moving[ok], s[ok])
        ax.plot(fpr, tpr, label=f"{name} (AUC {roc_auc_score(moving[ok], s[ok]):.2f})")
    ax.plot([0, 1], [0, 1], color="0.7", ls="--", lw=1)
    ax.set_xlabel("false-positive rate (static called moving)")
    ax.set_ylabel("true-positive rate")
    ax.legend(loc="lower right", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_dose_response(points, metric: str, *, ax=None, title: str | None = None, every_vehicle: bool = True):
    """Fig. 7 as a dose-response curve: gains over the baseline against the share of keypoints on dynamic objects.

    Parameters
    ----------
    points : list of dict
        Rows of ``dynlcd.experiments.fig7.main(...)["points"]``: ``point``,
        ``dynamic keypoints`` (share in [0, 1]) and, for ``metric``, the
        ``oracle``/``fused`` (and ``oracle-all``) ``gain``/``low``/``high`` columns.
    metric : str
        A Table 3 metric name, e.g. ``"AP (verified, 25 inliers)"``.
    every_vehicle : bool
        Also draw the oracle that removes every vehicle and person (dashed).
    """
    ax = _axes(ax, (7.0, 4.2))
    pts = sorted(points, key=lambda r: float(r["dynamic keypoints"]))
    x = 100 * np.array([float(r["dynamic keypoints"]) for r in pts])
    span = max(float(np.ptp(x)), 1.0)
    series = [("oracle", "tab:green", "-", "oracle: moving + churned parked w = 0"),
              ("fused", "tab:blue", "-", "fused suppression (the paper's)")]
    if every_vehicle and all(f"oracle-all gain, {metric}" in r for r in pts):
        series.append(("oracle-all", "0.45", "--", "oracle: every vehicle and person w = 0"))
    for k, (who, color, ls, label) in enumerate(series):
        g = np.array([float(r[f"{who} gain, {metric}"]) for r in pts])
        lo = np.array([float(r[f"{who} low, {metric}"]) for r in pts])
        hi = np.array([float(r[f"{who} high, {metric}"]) for r in pts])
        ax.errorbar(x + (k - 1) * 0.006 * span, g, yerr=[g - lo, hi - g], fmt="o", ls=ls, color=color, capsize=3,
                    label=label)
    ax.axhline(0.0, color="k", lw=0.8)
    for xi, r in zip(x, pts, strict=True):
        ax.annotate(str(r["point"]), (xi, 0.0), xytext=(0, -14), textcoords="offset points", rotation=25,
                    ha="right", fontsize=6, color="0.35")
    ax.set_xlabel("keypoints on dynamic objects (moving or churned parked, 3 x 3 BEV cells), %")
    ax.set_ylabel(f"{metric} − baseline")
    ax.legend(fontsize=7, loc="upper left")
    if title:
        ax.set_title(title)
    return ax
