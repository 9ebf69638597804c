"""Plots for NetVLAD retrieval, verification and seed 001 tables."""

from __future__ import annotations

import numpy as np

from dynlcd.viz._base import axes

__all__ = [
    "plot_bev_pair",
    "plot_gain_vs_dynamic",
    "plot_grouped_bars",
    "plot_loop_gallery",
    "plot_offsets",
]


def _axes(ax=None, figsize=(6, 4)):
    return axes(ax, figsize)


def _rgb(img):
    img = np.asarray(img, dtype=float)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=-1)
    return np.clip(img / (img.max() if img.max() > 1 else 1.0), 0, 1)


def plot_bev_pair(bev_a, bev_b, pix_a=None, pix_b=None, inliers=None, *, ax=None, title: str | None = None,
                  max_lines: int = 80):
    """Two BEV images side by side with matched keypoints (inliers in colour).

    Parameters
    ----------
    bev_a, bev_b : ndarray, shape (H, W, 3) or (H, W)
    pix_a, pix_b : ndarray, shape (M, 2), optional
        Matched BEV pixels ``(col, row)`` in each image.
    inliers : ndarray, shape (M,), bool, optional
    """
    a, b = _rgb(bev_a), _rgb(bev_b)
    if a.shape != b.shape:
        raise ValueError(f"bev_b: expected the shape of bev_a {a.shape}, got {b.shape}")
    ax = _axes(ax, figsize=(9, 4.5))
    w = a.shape[1]
    ax.imshow(np.concatenate([a, b], axis=1), interpolation="nearest")
    if pix_a is not None and pix_b is not None:
        pa, pb = np.asarray(pix_a, float), np.asarray(pix_b, float)
        if pa.shape != pb.shape or pa.ndim != 2 or pa.shape[1] != 2:
            raise ValueError(f"pix_a/pix_b: expected equal (M, 2) shapes, got {pa.shape}, {pb.shape}")
        inl = np.zeros(len(pa), bool) if inliers is None else np.asarray(inliers, bool)
        sel = np.flatnonzero(inl)[:max_lines]
        for k in sel:
            ax.plot([pa[k, 0], pb[k, 0] + w], [pa[k, 1], pb[k, 1]], color="lime", lw=0.6, alpha=0.8)
        out = ~inl
        ax.scatter(pa[out, 0], pa[out, 1], s=3, color="tab:red")
        ax.scatter(pb[out, 0] + w, pb[out, 1], s=3, color="tab:red")
    ax.set_axis_off()
    if title:
        ax.set_title(title)
    return ax


def plot_gain_vs_dynamic(ratios, gains: dict, *, ax=None, title: str | None = None, ylabel: str = "AP gain"):
    """Gain of each method over the baseline against the sequences' dynamic share (Fig. 7).

    Parameters
    ----------
    ratios : array_like, shape (S,)
        Measured dynamic share of each test sequence.
    gains : dict of str to array_like (S,)
        Metric difference (method - baseline) per sequence.
    """
    r = np.asarray(ratios, float)
    ax = _axes(ax)
    for name, g in gains.items():
        g = np.asarray(g, float)
        if g.shape != r.shape:
            raise ValueError(f"gains[{name!r}]: expected shape {r.shape}, got {g.shape}")
        order = np.argsort(r)
        ax.plot(r[order], g[order], marker="o", label=name)
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("dynamic share of LiDAR points")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_grouped_bars(table: dict, *, ax=None, title: str | None = None, ylabel: str = "", fmt: str = "{:.2f}"):
    """Grouped bars: ``table[group][series] = value`` (e.g. F1 per sequence, baseline vs ours; Fig. 6)."""
    groups = list(table)
    series = list(dict.fromkeys(s for g in groups for s in table[g]))
    ax = _axes(ax, figsize=(max(5, 1.4 * len(groups) + 2), 3.8))
    width = 0.8 / max(1, len(series))
    x = np.arange(len(groups))
    for k, s in enumerate(series):
        vals = np.array([table[g].get(s, np.nan) for g in groups], float)
        bars = ax.bar(x + (k - (len(series) - 1) / 2) * width, np.nan_to_num(vals), width, label=s)
        for bar, v in zip(bars, vals, strict=True):
            if np.isfinite(v):
                ax.annotate(fmt.format(v), (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                            ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, groups)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_loop_gallery(items: list, *, ncols: int = 4, title: str | None = None):
    """A gallery of query / candidate BEV pairs with a caption each.

    Parameters
    ----------
    items : list of dict
        ``{"query": (H, W, 3), "candidate": (H, W, 3), "caption": str}``.

    Returns
    -------
    matplotlib.figure.Figure (None if ``items`` is empty)
    """
    import matplotlib.pyplot as plt

    if not items:
        return None
    n = len(items)
    ncols = min(ncols, n)
    nrows = int(np.ceil(n / ncols))
    fig, axs = plt.subplots(nrows, ncols, figsize=(3.2 * ncols, 1.9 * nrows), constrained_layout=True, squeeze=False)
    for ax in axs.ravel():
        ax.set_axis_off()
    for ax, it in zip(axs.ravel(), items, strict=False):
        ax.imshow(np.concatenate([_rgb(it["query"]), _rgb(it["candidate"])], axis=1), interpolation="nearest")
        ax.set_title(it.get("caption", ""), fontsize=7)
    if title:
        fig.suptitle(title)
    return fig


def plot_offsets(offsets, delta_star: float, tolerance: float, consistent=None, *, ax=None, title: str | None = None):
    """Offsets ``j - i`` of verified candidates, the mode and the tolerance band (temporal consistency)."""
    o = np.asarray(offsets, float)
    ax = _axes(ax, figsize=(6, 2.6))
    c = np.ones(len(o), bool) if consistent is None else np.asarray(consistent, bool)
    ax.scatter(o[c], np.zeros(c.sum()), color="tab:green", label="kept", zorder=3)
    ax.scatter(o[~c], np.zeros((~c).sum()), color="tab:red", marker="x", label="rejected", zorder=3)
    if np.isfinite(delta_star):
        ax.axvline(delta_star, color="k", lw=1, label=r"$\Delta^*$")
        ax.axvspan(delta_star - tolerance, delta_star + tolerance, color="tab:green", alpha=0.15,
                   label=r"$\pm\delta_\Delta$")
    ax.set_yticks([])
    ax.set_xlabel(r"offset $\Delta j = j - i$ (frames)")
    ax.legend(fontsize="small", loc="upper left")
    if title:
        ax.set_title(title)
    return ax
