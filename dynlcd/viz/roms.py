"""Plots for ROMS and SeqSLAM (seed 002)."""

from __future__ import annotations

import numpy as np

from dynlcd.viz._base import axes

__all__ = [
    "plot_roms_convergence",
    "plot_roms_weights",
    "plot_lambda_grid",
    "plot_speed",
    "plot_sequence_match",
    "plot_pr_dicts",
    "plot_recall_rows",
    "plot_lambda_table",
]


def _axes(ax=None, figsize=(5, 3.6)):
    return axes(ax, figsize)


def plot_roms_convergence(objective, reference: float | None = None, *, smoothed=None, ax=None,
                          title: str | None = None):
    """Eq. 8 against IRLS iterations, optionally with the cvxpy optimum.

    Parameters
    ----------
    objective : array_like, shape (T,)
        Eq. 8 after each iteration (``RomsResult.objective``).
    reference : float, optional
        The reference optimum (cvxpy/Clarabel); the y axis then shows the
        relative gap ``(f - f*) / f*`` on a log scale.
    smoothed : array_like, shape (T,), optional
        The ζ-smoothed objective (``RomsResult.smoothed``).
    """
    f = np.asarray(objective, dtype=float)
    ax = _axes(ax)
    it = np.arange(len(f))
    if reference is not None:
        gap = np.maximum((f - reference) / abs(reference), 1e-16)
        ax.semilogy(it, gap, "-o", ms=3, label="IRLS, Eq. 8")
        if smoothed is not None:
            gs = np.maximum((np.asarray(smoothed) - reference) / abs(reference), 1e-16)
            ax.semilogy(it, gs, "--", label="IRLS, ζ-smoothed")
        ax.axhline(1e-4, color="0.5", ls=":", label="gap 1e-4")
        ax.set_ylabel("relative gap to cvxpy optimum")
    else:
        ax.plot(it, f, "-o", ms=3, label="Eq. 8")
        if smoothed is not None:
            ax.plot(it, smoothed, "--", label="ζ-smoothed")
        ax.set_ylabel("objective")
    ax.set_xlabel("iteration")
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_roms_weights(A, groups=None, *, ax=None, title: str | None = None, true_rows=None):
    """The weight matrix A (templates × query frames) as an image, group borders marked.

    Parameters
    ----------
    A : array_like, shape (n, s)
    groups : array_like, shape (n,), int, optional
    true_rows : (int, int), optional
        First and last template row of the true match, outlined.
    """
    A = np.abs(np.asarray(A, dtype=float))
    ax = _axes(ax, figsize=(3.2, 4.5))
    im = ax.imshow(A, aspect="auto", cmap="magma", interpolation="nearest")
    if groups is not None:
        g = np.asarray(groups)
        for b in np.flatnonzero(g[1:] != g[:-1]) + 0.5:
            ax.axhline(b, color="0.4", lw=0.3)
    if true_rows is not None:
        ax.axhspan(true_rows[0] - 0.5, true_rows[1] + 0.5, fill=False, ec="cyan", lw=1.2)
    ax.set_xlabel("query frame i")
    ax.set_ylabel("template j")
    ax.figure.colorbar(im, ax=ax, shrink=0.8, label="|a_ij|")
    if title:
        ax.set_title(title, fontsize="small")
    return ax


def plot_lambda_grid(values, lam1s, lam2s, *, ax=None, title: str | None = None, label="recall at 100 % precision",
                     axis_labels=("λ1 (ℓ2,1)", "λ2 (G1)")):
    """A metric over a λ1 × λ2 grid (Fig. 5a) as an annotated image.

    Parameters
    ----------
    values : array_like, shape (len(lam1s), len(lam2s))
    axis_labels : (str, str)
        Labels of the λ1 (rows) and λ2 (columns) axes.
    """
    v = np.asarray(values, dtype=float)
    ax = _axes(ax, figsize=(4.6, 3.8))
    im = ax.imshow(v, cmap="viridis", origin="lower", vmin=0, vmax=max(1e-9, np.nanmax(v)))
    for a in range(v.shape[0]):
        for b in range(v.shape[1]):
            ax.text(b, a, f"{v[a, b]:.2f}", ha="center", va="center", fontsize=7,
                    color="w" if v[a, b] < 0.6 * np.nanmax(v) else "k")
    ax.set_xticks(range(len(lam2s)), [f"{x:g}" for x in lam2s])
    ax.set_yticks(range(len(lam1s)), [f"{x:g}" for x in lam1s])
    ax.set_xlabel(axis_labels[1])
    ax.set_ylabel(axis_labels[0])
    ax.figure.colorbar(im, ax=ax, shrink=0.85, label=label)
    if title:
        ax.set_title(title)
    return ax


def plot_speed(n, t_irls, t_cvx, *, ax=None, title: str | None = None):
    """Solve time against the number of templates for IRLS and cvxpy (log-log)."""
    ax = _axes(ax)
    n = np.asarray(n, dtype=float)
    ax.loglog(n, t_irls, "-o", label="IRLS (ours)")
    t_cvx = np.asarray(t_cvx, dtype=float)
    ok = np.isfinite(t_cvx)
    ax.loglog(n[ok], t_cvx[ok], "-s", label="cvxpy / Clarabel")
    ax.set_xlabel("templates n")
    ax.set_ylabel("time [s]")
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title)
    return ax


def plot_sequence_match(template_images, query_images, *, titles=("template", "query"), max_rows: int = 5):
    """Matched template and query frames side by side (Fig. 2a/3a/4a style)."""
    import matplotlib.pyplot as plt

    k = min(len(template_images), len(query_images), max_rows)
    fig, axes = plt.subplots(k, 2, figsize=(4.2, 1.2 * k + 0.4), constrained_layout=True, squeeze=False)
    for r in range(k):
        for c, ims in enumerate((template_images, query_images)):
            im = np.asarray(ims[r])
            axes[r, c].imshow(im, cmap="gray" if im.ndim == 2 else None)
            axes[r, c].set_xticks([])
            axes[r, c].set_yticks([])
    axes[0, 0].set_title(titles[0], fontsize="small")
    axes[0, 1].set_title(titles[1], fontsize="small")
    return fig


def plot_pr_dicts(curves: dict, *, rows=None, ax=None, title: str | None = None):
    """Step-wise precision–recall curves stored as ``{"precision": [...], "recall": [...]}`` (experiment results).

    Parameters
    ----------
    curves : dict
        Label → dict with lists ``precision`` and ``recall`` (highest threshold first).
    rows : sequence of str, optional
        Labels to draw (default all).
    """
    ax = _axes(ax, (6, 4))
    for label in rows if rows is not None else curves:
        c = curves[label]
        r = np.r_[0.0, c["recall"]]
        p = np.r_[c["precision"][0] if len(c["precision"]) else 1.0, c["precision"]]
        ax.step(r, p, where="pre", label=label)
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.05)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.legend(fontsize=7, loc="lower left")
    if title:
        ax.set_title(title)
    return ax


def plot_recall_rows(rows, *, paper: dict | None = None, ax=None, title: str | None = None):
    """Recall at 100 % precision per row with its Wilson 95 % interval, and the paper's values as marks.

    Parameters
    ----------
    rows : sequence of dict
        Test rows with ``row``, ``r100``, ``ci_lo``, ``ci_hi`` (fractions).
    paper : dict, optional
        Row label → paper value in percent.
    """
    rows = list(rows)
    ax = _axes(ax, (6, 0.32 * len(rows) + 1.2))
    y = np.arange(len(rows))[::-1]
    r = np.array([100 * x["r100"] for x in rows])
    lo = np.array([100 * x["ci_lo"] for x in rows])
    hi = np.array([100 * x["ci_hi"] for x in rows])
    ax.errorbar(r, y, xerr=[r - lo, hi - r], fmt="o", color="C0", capsize=2, label="ours (95 % Wilson)")
    if paper:
        for yy, x in zip(y, rows, strict=True):
            if x["row"] in paper:
                ax.plot(paper[x["row"]], yy, "x", color="C3", ms=7)
        ax.plot([], [], "x", color="C3", label="paper")
    ax.set_yticks(y)
    ax.set_yticklabels([x["row"] for x in rows], fontsize=7)
    ax.set_xlim(-2, 102)
    ax.set_xlabel("recall at 100 % precision (%)")
    ax.legend(fontsize=7, loc="lower right")
    if title:
        ax.set_title(title)
    return ax


def plot_lambda_table(rows, score: str, *, ax=None, title: str | None = None, keys=("lam1", "lam2")):
    """Fig. 5a from tidy rows (``score``, ``keys``, ``r100``): recall over the λ1 × λ2 grid of one score.

    ``keys=("f1", "f2")`` draws the grid in fractions of λ_max (rows of
    :mod:`dynlcd.experiments.roms_fig5`).
    """
    sel = [r for r in rows if r["score"] == score]
    k1, k2 = keys
    l1 = sorted({r[k1] for r in sel})
    l2 = sorted({r[k2] for r in sel})
    V = np.full((len(l1), len(l2)), np.nan)
    for r in sel:
        V[l1.index(r[k1]), l2.index(r[k2])] = r["r100"]
    labels = ("λ1 / λ1_max (ℓ2,1)", "λ2 / λ2_max (G1)") if keys == ("f1", "f2") else ("λ1 (ℓ2,1)", "λ2 (G1)")
    return plot_lambda_grid(V, l1, l2, ax=ax, title=title or score, axis_labels=labels)
