"""The baseline diagnosis (issue 29): where retrieval finds the true place, and how verification scores pairs."""

from __future__ import annotations

import numpy as np

from dynlcd.viz._base import axes

__all__ = ["plot_inlier_groups", "plot_topk"]


def plot_topk(rows, *, ks=(1, 5, 25), label=("spacing (m)", "vocabulary", "descriptor"), ax=None,
              title: str | None = None):
    """Per variant, the share of loop queries with the true place among the first k candidates (95 % Wilson bars).

    Parameters
    ----------
    rows : list of dict
        ``dynlcd.experiments.baseline_diagnosis.retrieval_table`` rows (``top<k>_value``, ``top<k>_low``,
        ``top<k>_high`` and the ``label`` columns).
    ks : sequence of int
    label : sequence of str
        Columns joined into each variant's tick label.
    """
    rows = list(rows)
    ax = axes(ax, (7.5, 0.42 * len(rows) + 1.6))
    y = np.arange(len(rows))[::-1].astype(float)
    width = 0.8 / max(1, len(ks))
    for n, k in enumerate(ks):
        v = np.array([float(r[f"top{k}_value"]) for r in rows])
        lo = np.array([float(r[f"top{k}_low"]) for r in rows])
        hi = np.array([float(r[f"top{k}_high"]) for r in rows])
        off = (n - (len(ks) - 1) / 2) * width
        err = np.clip(np.nan_to_num([v - lo, hi - v]), 0.0, None)   # Wilson's bound at k = n is 1 - 1e-16
        ax.barh(y + off, v, height=width, xerr=err, capsize=2, label=f"top {k}")
    ax.set_yticks(y, [" · ".join(str(r[c]) for c in label if c in r) for r in rows], fontsize=8)
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of loop queries with the true place among the first k")
    ax.legend(fontsize=7, loc="lower right")
    if title:
        ax.set_title(title)
    return ax


def plot_inlier_groups(groups: dict, *, thresholds=(25, 40, 60), ax=None, title: str | None = None):
    """RANSAC inliers per group of pairs: every pair as a dot over a box of its group, log scale, thresholds marked.

    Parameters
    ----------
    groups : dict of str to sequence of float
        E.g. ``dynlcd.experiments.baseline_diagnosis.inlier_groups``.
    thresholds : sequence of int
        Minimum-inlier rules drawn as vertical lines.
    """
    names = [k for k, v in groups.items() if len(v)]
    ax = axes(ax, (8.0, 0.5 * len(names) + 1.6))
    rng = np.random.default_rng(0)
    for i, k in enumerate(names):
        v = np.maximum(np.asarray(groups[k], float), 0.8)
        y = len(names) - 1 - i
        ax.boxplot(v, positions=[y], vert=False, widths=0.6, showfliers=False)
        ax.scatter(v, y + rng.uniform(-0.22, 0.22, len(v)), s=4, alpha=0.35)
    for t in thresholds:
        ax.axvline(t, color="k", lw=0.7, ls="--")
    ax.set_xscale("log")
    ticks = [t for t in (1, 2, 5, 10, 20, 50, 100, 200, 500) if t <= max(max(groups[k]) for k in names) * 2]
    ax.set_xticks(ticks, [str(t) for t in ticks])
    ax.minorticks_off()
    ax.set_yticks(np.arange(len(names))[::-1], [f"{k} (n={len(groups[k])})" for k in names], fontsize=8)
    ax.set_xlabel("RANSAC inliers (dashed: the minimum-inlier rules)")
    if title:
        ax.set_title(title)
    return ax
