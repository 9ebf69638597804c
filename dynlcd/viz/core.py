"""Generic plotting helpers: trajectories and matrices."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_trajectory", "plot_matrix"]


def _axes(ax=None, figsize=(5, 4)):
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=figsize, constrained_layout=True)
    return ax


def plot_trajectory(xy: np.ndarray, revisit: np.ndarray | None = None, *, ax=None, title: str | None = None):
    """Plot a 2-D trajectory, optionally marking frames that revisit a place.

    Parameters
    ----------
    xy : ndarray, shape (N, 2), float
        Positions in metres.
    revisit : ndarray, shape (N,), bool, optional
        Frames drawn in a second colour (e.g. queries with a true loop).
    """
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy: expected shape (N, 2), got {xy.shape}")
    ax = _axes(ax)
    ax.plot(xy[:, 0], xy[:, 1], color="0.6", lw=1, zorder=1, label="trajectory")
    if revisit is not None:
        revisit = np.asarray(revisit, dtype=bool)
        if revisit.shape != (len(xy),):
            raise ValueError(f"revisit: expected shape ({len(xy)},), got {revisit.shape}")
        ax.scatter(*xy[revisit].T, s=6, color="tab:red", zorder=2, label="revisit")
    ax.scatter(*xy[0], marker="o", color="k", zorder=3, label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_matrix(m: np.ndarray, *, ax=None, title: str | None = None, cmap: str = "viridis",
                xlabel: str = "frame j", ylabel: str = "frame i", colorbar: str | None = None):
    """Show a 2-D array (distance, similarity or weight matrix) as an image.

    Parameters
    ----------
    m : ndarray, shape (H, W)
    """
    m = np.asarray(m)
    if m.ndim != 2:
        raise ValueError(f"m: expected a 2-D array, got shape {m.shape}")
    ax = _axes(ax)
    im = ax.imshow(m, cmap=cmap, interpolation="nearest", origin="upper")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    cb = ax.figure.colorbar(im, ax=ax, shrink=0.85)
    if colorbar:
        cb.set_label(colorbar)
    return ax
