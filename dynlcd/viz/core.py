"""Generic plotting helpers: trajectories and matrices."""

from __future__ import annotations

import numpy as np

from dynlcd.viz._base import axes

__all__ = ["plot_trajectory", "plot_matrix", "plot_loop_detections"]


def _axes(ax=None, figsize=(5, 4)):
    return axes(ax, figsize)


def _finish_map(ax, xy: np.ndarray, title: str | None):
    """Start marker, equal metric axes, legend and title of a trajectory map."""
    ax.scatter(*xy[0], marker="o", color="k", zorder=4, label="start")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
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
    return _finish_map(ax, xy, title)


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


def plot_loop_detections(xy: np.ndarray, query: np.ndarray, match: np.ndarray, correct: np.ndarray,
                         has_loop: np.ndarray | None = None, *, ax=None, title: str | None = None):
    """Trajectory with accepted loop closures drawn as segments query → match.

    Green segments are true loops, red ones false positives; with
    ``has_loop``, queries that had a true loop but were not accepted are
    circled (missed loops).

    Parameters
    ----------
    xy : ndarray, shape (N, 2), float
        Positions in metres.
    query, match : ndarray, shape (A,), int
        Accepted closures.
    correct : ndarray, shape (A,), bool
        Whether each accepted closure is a true loop.
    has_loop : ndarray, shape (N,), bool, optional
    """
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy: expected shape (N, 2), got {xy.shape}")
    query, match = np.asarray(query, dtype=int), np.asarray(match, dtype=int)
    correct = np.asarray(correct, dtype=bool)
    if not (query.shape == match.shape == correct.shape) or query.ndim != 1:
        raise ValueError(f"query, match, correct: expected equal shapes (A,), got {query.shape}, {match.shape}, {correct.shape}")
    ax = _axes(ax)
    ax.plot(xy[:, 0], xy[:, 1], color="0.7", lw=1, zorder=1)
    for ok, color, label in ((True, "tab:green", "true loop accepted"), (False, "tab:red", "false positive")):
        sel = correct == ok
        for k, (q, m) in enumerate(zip(query[sel], match[sel], strict=True)):
            ax.plot(*xy[[q, m]].T, color=color, lw=1.5, zorder=3, label=label if k == 0 else None)
    if has_loop is not None:
        has_loop = np.asarray(has_loop, dtype=bool)
        if has_loop.shape != (len(xy),):
            raise ValueError(f"has_loop: expected shape ({len(xy)},), got {has_loop.shape}")
        missed = np.setdiff1d(np.flatnonzero(has_loop), query[correct])
        if missed.size:
            ax.scatter(*xy[missed].T, s=18, facecolors="none", edgecolors="tab:orange", zorder=2, label="missed loop")
    return _finish_map(ax, xy, title)
