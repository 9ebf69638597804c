"""Plots for ground truth and metrics."""

from __future__ import annotations

import numpy as np

from dynlcd.viz.core import _axes

__all__ = ["plot_revisits", "plot_pr_curves", "plot_score_ranking", "plot_ap_vs_trapezoid", "plot_recall_at_k"]


def plot_revisits(xy: np.ndarray, truth, *, ax=None, title: str | None = None, s: float = 6,
                  axis_labels=("x [m]", "y [m]")):
    """Trajectory with the frames that revisit a place coloured.

    Parameters
    ----------
    xy : ndarray, shape (N, 2)
        Ground-plane positions in metres (for KITTI camera-frame poses: x, z).
    truth : LoopTruth
        ``(N, N)`` ground truth of the same frames. Queries with a loop are
        red; when ``truth.reverse`` is set, queries whose matches are all
        traversed in the opposite direction are blue.
    axis_labels : (str, str)
        Axis names (``("x [m]", "z [m]")`` for KITTI camera-frame poses).
    """
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy: expected shape (N, 2), got {xy.shape}")
    if truth.shape[0] != len(xy):
        raise ValueError(f"truth: expected {len(xy)} queries, got {truth.shape[0]}")
    ax = _axes(ax)
    ax.plot(xy[:, 0], xy[:, 1], color="0.7", lw=1, zorder=1, label="trajectory")
    has = truth.has_loop
    rev_q = truth.reverse_only if truth.reverse is not None else np.zeros(len(xy), bool)
    same = has & ~rev_q
    ax.scatter(*xy[same].T, s=s, color="tab:red", zorder=2, label=f"revisit ({int(same.sum())})")
    if rev_q.any():
        ax.scatter(*xy[rev_q].T, s=s, color="tab:blue", zorder=2, label=f"reverse revisit ({int(rev_q.sum())})")
    ax.scatter(*xy[0], marker="o", color="k", zorder=3, label="start")
    ax.set_aspect("equal")
    ax.set_xlabel(axis_labels[0])
    ax.set_ylabel(axis_labels[1])
    ax.legend(loc="best", fontsize="x-small")
    if title:
        ax.set_title(title, fontsize="small")
    return ax


def plot_pr_curves(curves: dict, *, ax=None, title: str | None = None, mark: bool = True):
    """Step-wise precision–recall curves, with F1max and recall at 100 % precision marked.

    Parameters
    ----------
    curves : dict
        Label → :class:`dynlcd.metrics.PRCurve`.
    """
    ax = _axes(ax)
    for label, c in curves.items():
        r = np.r_[0.0, c.recall]
        p = np.r_[c.precision[0] if len(c.precision) else 1.0, c.precision]
        (line,) = ax.step(r, p, where="pre", label=label)
        if mark and len(c.recall):
            k = int(np.argmax(c.f1))
            ax.plot(c.recall[k], c.precision[k], "o", color=line.get_color(), ms=5)
            ok = np.flatnonzero(c.fp == 0)
            if len(ok):
                ax.plot(c.recall[ok[-1]], 1.0, "s", color=line.get_color(), ms=5)
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("recall (over queries with a loop)")
    ax.set_ylabel("precision")
    if mark:
        ax.plot([], [], "ko", ms=5, label="F1max")
        ax.plot([], [], "ks", ms=5, label="recall @ 100 % precision")
    ax.legend(loc="lower left", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_score_ranking(scores, correct, has_loop, *, threshold: float | None = None, ax=None,
                       title: str | None = None):
    """Queries sorted by their best candidate's score, coloured by outcome.

    Green: correct candidate; orange: wrong candidate on a query that has a
    loop; grey: a query without any loop (every claim on it is a false
    positive). A dashed line marks ``threshold``.
    """
    s = np.asarray(scores, float)
    c = np.asarray(correct, bool)
    h = np.asarray(has_loop, bool)
    order = np.argsort(-s, kind="mergesort")
    colours = np.where(c, "tab:green", np.where(h, "tab:orange", "0.6"))[order]
    ax = _axes(ax, figsize=(7, 3))
    ax.bar(np.arange(len(s)), s[order], color=colours, width=0.85)
    if threshold is not None:
        ax.axhline(threshold, ls="--", color="k", lw=1)
    ax.set_xlabel("queries, by decreasing score")
    ax.set_ylabel("best-candidate score")
    from matplotlib.patches import Patch

    handles = [Patch(color=col, label=lab) for col, lab in (
        ("tab:green", "correct candidate"), ("tab:orange", "wrong candidate, loop exists"), ("0.6", "no loop exists"))]
    ax.legend(handles=handles, loc="upper right", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_ap_vs_trapezoid(curve, *, ax=None, title: str | None = None):
    """Step-wise AP area (filled) against the trapezoidal interpolation (dashed)."""
    ax = _axes(ax)
    r = np.r_[0.0, curve.recall]
    p_step = np.r_[curve.precision[0] if len(curve.precision) else 0.0, curve.precision]
    ax.fill_between(r, p_step, step="pre", alpha=0.3, color="tab:blue", label="AP (step-wise)")
    ax.step(r, p_step, where="pre", color="tab:blue")
    ax.plot(curve.recall, curve.precision, "--", color="tab:red", label="trapezoidal")
    ax.plot(curve.recall, curve.precision, "o", color="k", ms=3)
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.legend(loc="lower left", fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_recall_at_k(ks, recalls: dict, *, ax=None, title: str | None = None, full_precision: dict | None = None):
    """Recall@k against k, optionally with recall at 100 % precision as horizontal lines.

    Parameters
    ----------
    ks : array_like of int
    recalls : dict
        Label → recall at each ``k``.
    full_precision : dict, optional
        Label → recall at 100 % precision (drawn dotted in the same colour).
    """
    ax = _axes(ax)
    for label, r in recalls.items():
        (line,) = ax.plot(ks, r, marker=".", label=f"{label}: recall@k")
        if full_precision and label in full_precision:
            ax.axhline(full_precision[label], ls=":", color=line.get_color(),
                       label=f"{label}: recall @ 100 % precision")
    ax.set_xscale("log")
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("k (candidates per query)")
    ax.set_ylabel("recall")
    ax.legend(loc="lower right", fontsize="small")
    if title:
        ax.set_title(title)
    return ax
