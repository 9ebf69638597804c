"""Plots for SURF, fixed partitions and the RTAB-Map-style detector (seed 004)."""

from __future__ import annotations

import numpy as np

from dynlcd.viz._base import axes

__all__ = [
    "plot_keypoints",
    "plot_partitions",
    "plot_curves",
    "plot_search_curve",
    "plot_lcd_timeline",
    "plot_memory",
    "plot_partition_surface",
    "plot_filter_step",
]


def _axes(ax=None, figsize=(6, 4)):
    return axes(ax, figsize)


def plot_keypoints(image: np.ndarray, features, *, ax=None, title: str | None = None, max_n: int = 300,
                   color: str = "tab:orange"):
    """Image with keypoints as circles of radius ``2.5 s`` and their orientation.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, 3)
    features : Features
        ``keypoints`` (N, 2); ``scales`` and ``dense["angle"]`` when present.
    max_n : int
        Draw the strongest this many.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle

    ax = _axes(ax, figsize=(8, 3))
    ax.imshow(image, cmap="gray")
    kp = np.asarray(features.keypoints)
    order = np.argsort(-np.asarray(features.scores))[:max_n]
    s = np.asarray(features.scales)[order] if features.scales is not None else np.full(len(order), 2.0)
    for (x, y), r in zip(kp[order], s, strict=True):
        ax.add_patch(Circle((x, y), 2.5 * r, fill=False, lw=0.7, color=color))
    ang = features.dense.get("angle") if hasattr(features, "dense") else None
    if ang is not None:
        a = np.asarray(ang)[order]
        seg = np.stack([kp[order], kp[order] + 2.5 * s[:, None] * np.c_[np.cos(a), np.sin(a)]], axis=1)
        ax.add_collection(LineCollection(list(seg), colors=color, linewidths=0.7))
    ax.set_axis_off()
    ax.set_title(title or f"{len(kp)} keypoints (strongest {len(order)} drawn)")
    return ax


def plot_partitions(image: np.ndarray, features, rows: int, cols: int, *, ax=None, title: str | None = None):
    """Image with the fixed partition grid and each descriptor's centre and window (20 s)."""
    from matplotlib.patches import Rectangle

    ax = _axes(ax, figsize=(5, 4))
    ax.imshow(image, cmap="gray")
    h, w = np.asarray(image).shape[:2]
    for y in np.linspace(0, h, rows + 1) - 0.5:
        ax.axhline(y, color="tab:cyan", lw=0.6)
    for x in np.linspace(0, w, cols + 1) - 0.5:
        ax.axvline(x, color="tab:cyan", lw=0.6)
    kp, s = np.asarray(features.keypoints), np.asarray(features.scales)
    ax.scatter(kp[:, 0], kp[:, 1], s=4, color="tab:red")
    for (x, y), r in zip(kp[:: max(1, len(kp) // 50)], s[:: max(1, len(kp) // 50)], strict=True):
        ax.add_patch(Rectangle((x - 10 * r, y - 10 * r), 20 * r, 20 * r, fill=False, lw=0.5, color="tab:red", ls="--"))
    ax.set_axis_off()
    ax.set_title(title or f"{rows} x {cols} partitions, {len(kp)} descriptors")
    return ax


def plot_curves(x, curves: dict, *, ax=None, xlabel: str = "", ylabel: str = "", title: str | None = None,
                marker: str = "o", ylim=None, logy: bool = False):
    """Several named curves over the same x (e.g. repeatability per method vs rotation).

    Parameters
    ----------
    x : array_like, shape (K,)
    curves : dict of str to array_like (K,)
    """
    ax = _axes(ax)
    x = np.asarray(x)
    for name, y in curves.items():
        y = np.asarray(y, dtype=float)
        if y.shape != x.shape:
            raise ValueError(f"curves[{name!r}]: expected shape {x.shape}, got {y.shape}")
        ax.plot(x, y, marker=marker, label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if logy:
        ax.set_yscale("log")
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_search_curve(curve, *, ax=None, baseline: dict | None = None, chosen: str | None = None,
                      title: str | None = None):
    """The partition heuristic: precision and recall at 100 % precision vs partition setting.

    Parameters
    ----------
    curve : list of PartitionResult
    baseline : dict, optional
        ``{"precision": p, "recall_at_full_precision": r}`` of the keypoint
        detector, drawn as horizontal lines.
    chosen : str, optional
        Label of the setting the heuristic picked (marked).
    """
    ax = _axes(ax, figsize=(7, 4))
    labels = [r.label for r in curve]
    x = np.arange(len(curve))
    prec = np.array([r.precision for r in curve]) * 100
    rec = np.array([r.recall_at_full_precision for r in curve]) * 100
    ax.plot(x, prec, "o-", label="precision at the acceptance threshold")
    ax.plot(x, rec, "s--", label="recall at 100 % precision")
    if baseline:
        ax.axhline(100 * baseline.get("precision", np.nan), color="tab:blue", lw=0.8, ls=":",
                   label="SURF keypoints: precision")
        ax.axhline(100 * baseline.get("recall_at_full_precision", np.nan), color="tab:orange", lw=0.8, ls=":",
                   label="SURF keypoints: recall at 100 % P")
    if chosen is not None and chosen in labels:
        k = labels.index(chosen)
        ax.scatter([k], [prec[k]], s=150, facecolors="none", edgecolors="k", zorder=3, label="chosen")
    ax.set_xticks(x, [f"{r.label}\n({r.n_descriptors})" for r in curve], fontsize="small",
                  rotation=30 if len(curve) > 6 else 0, ha="right" if len(curve) > 6 else "center")
    ax.set_xlabel("partitions (descriptors per image)")
    ax.set_ylabel("%")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize="x-small")
    ax.set_title(title or "partition search on the validation part")
    return ax


def plot_lcd_timeline(result, correct: np.ndarray, has_loop: np.ndarray, *, ax=None, title: str | None = None,
                      threshold: float | None = None):
    """Posterior of the best WM hypothesis per frame; accepted loops marked right / wrong.

    Parameters
    ----------
    result : LcdResult
    correct, has_loop : ndarray (T,), bool
        Per frame (from :meth:`dynlcd.bayes_filter.LcdResult.outcome` over all frames).
    """
    ax = _axes(ax, figsize=(9, 3))
    t = np.arange(len(result.score))
    correct, has_loop = np.asarray(correct, bool), np.asarray(has_loop, bool)
    ax.fill_between(t, 0, 1, where=has_loop, color="0.9", step="mid", label="frame has a true loop")
    ax.plot(t, result.score, color="k", lw=0.8, label="acceptance score (1 - p(new) under RTAB-Map's rule)")
    ax.plot(t, result.p_new, color="tab:purple", lw=0.6, alpha=0.6, label="p(new location)")
    acc = result.accepted
    ax.scatter(t[acc & correct], result.score[acc & correct], color="tab:green", s=12, zorder=3, label="accepted, right")
    ax.scatter(t[acc & ~correct], result.score[acc & ~correct], color="tab:red", s=12, marker="x", zorder=3,
               label="accepted, wrong")
    thr = result.config.loop_threshold if threshold is None else threshold
    ax.axhline(thr, color="tab:red", lw=0.6, ls="--")
    ax.set_xlabel("frame")
    ax.set_ylabel("probability")
    ax.set_ylim(0, 1)
    ax.legend(fontsize="x-small", ncol=3, loc="upper left")
    if title:
        ax.set_title(title)
    return ax


def plot_memory(results: dict, *, axs=None, title: str | None = None):
    """WM size and update time per frame for several runs (e.g. with and without a time budget).

    Parameters
    ----------
    results : dict of str to LcdResult
    """
    import matplotlib.pyplot as plt

    if axs is None:
        _, axs = plt.subplots(1, 2, figsize=(10, 3.2), constrained_layout=True)
    for name, r in results.items():
        axs[0].plot(r.wm_size, label=name)
        axs[1].plot(1e3 * r.seconds, label=name, lw=0.8)
    axs[0].set_xlabel("frame")
    axs[0].set_ylabel("locations in WM")
    axs[1].set_xlabel("frame")
    axs[1].set_ylabel("update time [ms]")
    for a in axs:
        a.grid(alpha=0.3)
        a.legend(fontsize="small")
    if title:
        axs[0].figure.suptitle(title)
    return axs


def plot_partition_surface(rows, dataset: str, *, split: str = "val", metric: str = "average_precision", ax=None,
                           chosen: str | None = None, title: str | None = None):
    """The heuristic's surface: grid (rows) x descriptor window (columns), coloured by ``metric``.

    Each cell is annotated with its ``TP / accepted`` count; cells with too
    few accepted true loops to be ranked are hatched by the caller's reading
    (the count is shown either way).

    Parameters
    ----------
    rows : Table
        :func:`dynlcd.experiments.partition_surface.main` rows.
    dataset, split : str
        Which rows to draw (``"val"`` or ``"test"``).
    metric : str
        Column to colour by (e.g. ``"average_precision"``).
    chosen : str, optional
        ``setting`` label of the chosen setting (outlined).
    """
    from matplotlib.patches import Rectangle

    sel = [r for r in rows if r["dataset"] == dataset and r["split"] == split and r["method"] == "fixed"]
    ax = _axes(ax, figsize=(5.5, 4))
    if not sel:
        ax.set_axis_off()
        ax.set_title(f"{dataset}: no rows")
        return ax
    grids = list(dict.fromkeys(r["setting"].split(", window")[0] for r in sel))
    windows = sorted({float(r["coverage"]) for r in sel})
    val = np.full((len(grids), len(windows)), np.nan)
    txt = {}
    for r in sel:
        i, j = grids.index(r["setting"].split(", window")[0]), windows.index(float(r["coverage"]))
        val[i, j] = r[metric]
        txt[i, j] = (f"{r['tp']}/{r['n_accepted']}", r["setting"] == chosen)
    im = ax.imshow(val, cmap="viridis", vmin=0, vmax=max(np.nanmax(val), 1e-9) if np.isfinite(val).any() else 1,
                   aspect="auto")
    for (i, j), (t, ch) in txt.items():
        ax.text(j, i, t, ha="center", va="center", fontsize="small",
                color="w" if not np.isfinite(val[i, j]) or val[i, j] < 0.6 * np.nanmax(val) else "k")
        if ch:
            ax.add_patch(Rectangle(
                (j - 0.5, i - 0.5), 1, 1, fill=False, lw=2, ec="tab:red"))
    ax.set_xticks(range(len(windows)), [f"{w:g}x" for w in windows])
    ax.set_yticks(range(len(grids)), grids)
    ax.set_xlabel("descriptor window (20 s) / cell side")
    ax.set_ylabel("partitions")
    ax.figure.colorbar(im, ax=ax, label=metric.replace("_", " "))
    ax.set_title(title or f"{dataset}, {split}: {metric.replace('_', ' ')} (TP / accepted)")
    return ax


def plot_filter_step(step: dict, *, axs=None):
    """One step of the Bayes filter: similarities to WM (with the mean and mean + std of the non-zero ones),
    the likelihood and the posterior of every WM location.

    Parameters
    ----------
    step : dict
        ``t``, ``ids``, ``scores``, ``likelihood``, ``l_new``, ``posterior``, ``p_new``
        (the ``step`` of :class:`dynlcd.experiments.bayes_memory.Result`).
    """
    import matplotlib.pyplot as plt

    if axs is None:
        _, axs = plt.subplots(1, 3, figsize=(15, 3.4), constrained_layout=True)
    s = np.asarray(step["scores"], float)
    v = s[s > 0]
    mu, sd = (v.mean(), v.std(ddof=1)) if len(v) > 1 else (0.0, 0.0)
    axs[0].plot(step["ids"], s, ".", ms=4)
    axs[0].axhline(mu, color="k", lw=0.8, label="mean of non-zero")
    axs[0].axhline(mu + sd, color="tab:red", lw=0.8, label="mean + std")
    axs[0].legend(fontsize="small")
    axs[0].set_title(f"frame {step['t']}: tf-idf similarity to WM")
    axs[0].set_xlabel("location (first frame)")
    axs[1].plot(step["ids"], step["likelihood"], ".", ms=4)
    axs[1].set_title(f"likelihood (new place: {step['l_new']:.2f})")
    axs[2].plot(step["ids"], step["posterior"], ".-", ms=3)
    axs[2].set_title(f"posterior (new place: {step['p_new']:.2f})")
    return axs
