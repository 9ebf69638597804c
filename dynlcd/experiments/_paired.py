"""Paired bootstrap over queries and Holm's step-down rule: what the seed-001 tables' statistics share.

Two rows of a table answered the same queries, so a difference between them
is judged against the spread the choice of queries alone produces: the
queries are resampled with replacement, the *same* resample for both rows
(:func:`resamples`), and the difference is recomputed on each resample
(:func:`paired`). The interval is the percentile interval; the two-sided
p-value is the bootstrap's share of resamples on the other side of 0
(:func:`bootstrap_p`). Several related tests (one metric at several inlier
thresholds) are corrected together by Holm's step-down rule (:func:`holm`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["bootstrap_p", "holm", "paired", "ratio", "resamples"]


def resamples(n: int, n_boot: int, seed: int = 0) -> list[np.ndarray]:
    """``n_boot`` index vectors ``(n,)`` int64 drawn with replacement from ``range(n)`` (same seed, same draws)."""
    if n < 0 or n_boot < 0:
        raise ValueError(f"n, n_boot: expected non-negative integers, got {n}, {n_boot}")
    rng = np.random.default_rng(seed)
    return [rng.integers(0, n, n) for _ in range(int(n_boot))]


def bootstrap_p(boot: np.ndarray) -> float:
    """Two-sided bootstrap p-value of "the difference is 0" from its resampled values.

    ``min(1, 2 min(P(d <= 0), P(d >= 0)))`` with the add-one correction
    ``(1 + count) / (1 + B)``, so it is never 0 for finitely many resamples.
    NaN when no resample is finite.
    """
    b = np.asarray(boot, float)
    b = b[np.isfinite(b)]
    if not len(b):
        return float("nan")
    lo = (1 + int((b <= 0).sum())) / (1 + len(b))
    hi = (1 + int((b >= 0).sum())) / (1 + len(b))
    return float(min(1.0, 2 * min(lo, hi)))


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values ``(m,)`` float64 (reject where ``<= alpha``).

    The k-th smallest of m p-values is multiplied by ``m - k + 1`` (k from
    1), the running maximum taken and clipped at 1. NaN p-values stay NaN
    and do not count in m.
    """
    p = np.asarray(pvalues, float)
    if p.ndim != 1:
        raise ValueError(f"pvalues: expected a 1-D sequence, got shape {p.shape}")
    out = np.full(len(p), np.nan)
    ok = np.flatnonzero(np.isfinite(p))
    if not len(ok):
        return out
    if ((p[ok] < 0) | (p[ok] > 1)).any():
        raise ValueError("pvalues: expected values in [0, 1]")
    m = len(ok)
    order = ok[np.argsort(p[ok], kind="stable")]
    adj = np.maximum.accumulate(np.array([(m - k) * p[i] for k, i in enumerate(order)]))
    out[order] = np.minimum(adj, 1.0)
    return out


def paired(fa: Callable[[np.ndarray], float], fb: Callable[[np.ndarray], float], n: int,
           samples: Sequence[np.ndarray], level: float = 0.95) -> dict:
    """``fb - fa`` on all ``n`` queries and on each resample: the difference, its interval and p-value.

    Parameters
    ----------
    fa, fb : callable
        A metric of the rows compared, on an index vector of the queries.
    n : int
        Number of queries (``fa(np.arange(n))`` is the full-sample value).
    samples : sequence of ndarray
        From :func:`resamples`, the same for every comparison of a table.
    level : float
        Two-sided level of the percentile interval.

    Returns
    -------
    dict
        ``a``, ``b`` (full-sample values), ``diff``, ``low``, ``high``, ``p``
        (:func:`bootstrap_p`) and ``boot`` (the resampled differences, one
        per sample in order, NaN where a metric is undefined).
    """
    full = np.arange(n)
    a, b = float(fa(full)), float(fb(full))
    boot = np.array([fb(ix) - fa(ix) for ix in samples], float)
    fin = boot[np.isfinite(boot)]
    q = [(1 - level) / 2, (1 + level) / 2]
    lo, hi = (np.percentile(fin, [100 * q[0], 100 * q[1]]) if len(fin) else (np.nan, np.nan))
    return {"a": a, "b": b, "diff": b - a, "low": float(lo), "high": float(hi), "p": bootstrap_p(fin), "boot": boot}


def ratio(num: np.ndarray, den: np.ndarray, num_full: float, den_full: float, level: float = 0.95) -> dict:
    """``num / den`` with a percentile interval from paired resampled values (e.g. the share of a gain recovered).

    Resamples where ``den <= 0`` are dropped (the ratio of a gain to no gain
    has no meaning); ``kept`` says how many remained.
    """
    num, den = np.asarray(num, float), np.asarray(den, float)
    if num.shape != den.shape:
        raise ValueError(f"num, den: expected equal shapes, got {num.shape} and {den.shape}")
    ok = np.isfinite(num) & np.isfinite(den) & (den > 0)
    r = num[ok] / den[ok]
    q = [(1 - level) / 2, (1 + level) / 2]
    lo, hi = (np.percentile(r, [100 * q[0], 100 * q[1]]) if len(r) else (np.nan, np.nan))
    value = num_full / den_full if den_full > 0 else float("nan")
    return {"ratio": float(value), "low": float(lo), "high": float(hi), "kept": int(ok.sum())}
