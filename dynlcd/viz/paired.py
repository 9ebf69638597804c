"""Paired differences with their intervals (one experiment's rows under two settings)."""

from __future__ import annotations

import numpy as np

from dynlcd.viz._base import axes

__all__ = ["plot_paired_differences"]


def plot_paired_differences(diffs, metrics=None, *, ax=None, title: str | None = None, xlabel: str = "difference"):
    """Per row, the difference of each metric with its 95 % interval, 0 marked.

    Parameters
    ----------
    diffs : list of dict
        Rows with ``row``, ``metric``, ``diff``, ``low``, ``high`` (e.g.
        ``dynlcd.experiments.table3_realtime.paired_differences``).
    metrics : sequence of str, optional
        Metrics drawn (default: all, in order of appearance).
    """
    rows = list(dict.fromkeys(r["row"] for r in diffs))
    metrics = list(metrics) if metrics is not None else list(dict.fromkeys(r["metric"] for r in diffs))
    ax = axes(ax, (7.0, 0.45 * len(rows) * max(1, len(metrics)) ** 0.5 + 1.5))
    y = np.arange(len(rows))[::-1].astype(float)
    width = 0.7 / max(1, len(metrics))
    for k, m in enumerate(metrics):
        sel = {r["row"]: r for r in diffs if r["metric"] == m}
        d = np.array([float(sel[n]["diff"]) if n in sel else np.nan for n in rows])
        lo = np.array([float(sel[n]["low"]) if n in sel else np.nan for n in rows])
        hi = np.array([float(sel[n]["high"]) if n in sel else np.nan for n in rows])
        off = (k - (len(metrics) - 1) / 2) * width
        ax.errorbar(d, y + off, xerr=[np.nan_to_num(d - lo), np.nan_to_num(hi - d)], fmt="o", capsize=3, label=m)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(y, rows)
    ax.set_xlabel(xlabel)
    ax.legend(fontsize=7, loc="best")
    if title:
        ax.set_title(title)
    return ax
