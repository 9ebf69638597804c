"""Seed 001, Eq. 1-10: the equations of the dynamic probability, usable on their own.

Input checks, cross-path consistency (Eq. 1-2), BEV persistence (Eq. 3-5),
rank-ECDF (Eq. 6), EMA (Eq. 7), Beta-Bernoulli fusion and soft weights
(Eq. 8-10). See :mod:`dynlcd.dynamics`.
"""

from __future__ import annotations

import logging

import numpy as np

from dynlcd._checks import as_1d, as_array, check_positive
from dynlcd._checks import check_rigid as _check_rigid

log = logging.getLogger(__name__)

__all__ = ["VARIANTS", "CrossModalProjection", "Ema", "PersistenceGrid", "beta_fusion", "check_rigid",
           "cross_path_score", "l2_normalize", "rank_ecdf", "s2_from_counts", "soft_weight"]

#: The four cue combinations of the paper's Table 3 ablation.
VARIANTS = ("none", "cross-path", "persistence", "fused")


# --------------------------------------------------------------------------
# input checks
# --------------------------------------------------------------------------

def _as_2d(f, name: str) -> np.ndarray:
    """A finite numeric ``(N, D)`` array (:func:`dynlcd._checks.as_array`)."""
    return as_array(f, name, shape=(None, None), kinds="fiu")


def _as_1d(x, name: str, n: int | None = None, dtype=None) -> np.ndarray:
    """A 1-D array, of length ``n`` when given (:func:`dynlcd._checks.as_1d`)."""
    return as_1d(x, name, n=n, dtype=dtype)


def _check_c(c: float) -> float:
    return check_positive(c, "c")


def check_rigid(pose, name: str = "pose", tol: float = 1e-5) -> np.ndarray:
    """Validate a 4x4 rigid transform (rotation with det +1, last row 0 0 0 1): :func:`dynlcd._checks.check_rigid`.

    Parameters
    ----------
    pose : array_like, shape (4, 4) or (3, 4)
        A ``(3, 4)`` pose gets the row ``[0, 0, 0, 1]`` appended.
    tol : float
        Tolerance on ``R^T R = I`` and the last row.

    Returns
    -------
    ndarray, shape (4, 4), float64
    """
    return _check_rigid(pose, name, tol=tol)


# --------------------------------------------------------------------------
# Eq. 1-2: normalisation and cross-path consistency
# --------------------------------------------------------------------------

def l2_normalize(f, c: float = 1e-8) -> np.ndarray:
    """Eq. 1: divide each row by its Euclidean norm plus ``c``.

    Parameters
    ----------
    f : array_like, shape (N, D), float
        One descriptor per row.
    c : float
        Small positive constant (paper: 1e-8); a zero row stays zero.

    Returns
    -------
    ndarray, shape (N, D), float32 for float32 input, else float64
    """
    c = _check_c(c)
    f = _as_2d(f, "f")
    if f.dtype != np.float32:
        f = f.astype(np.float64)
    norm = np.sqrt(np.einsum("ij,ij->i", f, f))
    return f / (norm[:, None] + np.asarray(c, dtype=f.dtype))


def cross_path_score(f_bev, f_img, c: float = 1e-8) -> np.ndarray:
    """Eq. 2: ``S1 = (1 - U) / 2`` from the cosine ``U`` of aligned descriptor pairs.

    Parameters
    ----------
    f_bev, f_img : array_like, shape (N, D), float
        Row ``i`` of each is the descriptor of BEV cell ``i`` and of the image
        location it projects to.
    c : float
        Constant of Eq. 1.

    Returns
    -------
    ndarray, shape (N,), float64, in [0, 1]
        0 for aligned pairs (static-looking), 1 for opposite ones. A pair
        where either row is zero has no direction: ``U = 0``, ``S1 = 0.5``.
    """
    f_bev = _as_2d(f_bev, "f_bev")
    f_img = _as_2d(f_img, "f_img")
    if f_bev.shape != f_img.shape:
        raise ValueError(f"f_img: expected the shape of f_bev {f_bev.shape}, got {f_img.shape}")
    _check_c(c)
    # With a_hat = a / (|a| + c), Eq. 2's a_hat . b_hat / (|a_hat| |b_hat|)
    # equals a . b / (|a| |b|) exactly (the (|a| + c) factors cancel), so one
    # pass of three row-wise dot products computes Eq. 1 and Eq. 2 together.
    dt = np.float32 if (f_bev.dtype == np.float32 and f_img.dtype == np.float32) else np.float64
    a = f_bev.astype(dt, copy=False)
    b = f_img.astype(dt, copy=False)
    num = np.einsum("ij,ij->i", a, b).astype(np.float64)
    den = np.sqrt(np.einsum("ij,ij->i", a, a).astype(np.float64) * np.einsum("ij,ij->i", b, b))
    u = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
    u = np.clip(u, -1.0, 1.0)
    return (1.0 - u) / 2.0


class CrossModalProjection:
    """A linear map from BEV descriptors to image descriptors, fitted on static pairs.

    Raw descriptors of a camera patch and of a BEV patch of the same surface
    need not point the same way (the two patches look nothing alike), which
    makes Eq. 2 uninformative. This ridge regression ``f_img ~ f_bev @ W``,
    fitted on static pairs of *training* sequences, maps the BEV descriptor
    into the image descriptor space before Eq. 2. It is our addition, not the
    paper's; the identity (no projection) is the literal baseline.

    Parameters
    ----------
    ridge : float
        Tikhonov weight (relative to the mean eigenvalue of ``X^T X``).
    """

    def __init__(self, ridge: float = 1e-2):
        if ridge < 0:
            raise ValueError(f"ridge: expected >= 0, got {ridge}")
        self.ridge = float(ridge)
        self.W: np.ndarray | None = None

    def fit(self, f_bev, f_img) -> CrossModalProjection:
        """Fit ``W`` (D_bev, D_img) on aligned static pairs, rows L2-normalised first."""
        X = l2_normalize(_as_2d(f_bev, "f_bev")).astype(np.float64)
        Y = l2_normalize(_as_2d(f_img, "f_img")).astype(np.float64)
        if len(X) != len(Y):
            raise ValueError(f"f_img: expected {len(X)} rows like f_bev, got {len(Y)}")
        if len(X) < 2:
            raise ValueError(f"f_bev: need at least 2 pairs to fit, got {len(X)}")
        G = X.T @ X
        lam = self.ridge * np.trace(G) / G.shape[0]
        self.W = np.linalg.solve(G + lam * np.eye(G.shape[0]), X.T @ Y)
        return self

    def transform(self, f_bev) -> np.ndarray:
        """Map BEV descriptors ``(N, D_bev)`` into the image space ``(N, D_img)``."""
        if self.W is None:
            raise RuntimeError("CrossModalProjection: call fit() before transform()")
        X = _as_2d(f_bev, "f_bev")
        if X.shape[1] != self.W.shape[0]:
            raise ValueError(f"f_bev: expected {self.W.shape[0]} columns, got {X.shape[1]}")
        return (l2_normalize(X).astype(np.float64) @ self.W).astype(np.float32)


# --------------------------------------------------------------------------
# Eq. 3-5: BEV persistence
# --------------------------------------------------------------------------

def s2_from_counts(H, M, c: float):
    """Eq. 5: the persistence score ``1 - H / (M + c)`` of hit and exposure counts, clipped to [0, 1]."""
    return np.clip(1.0 - np.asarray(H, float) / (np.asarray(M, float) + c), 0.0, 1.0)


class PersistenceGrid:
    """Eq. 3-5 on a fixed grid: decayed hit and exposure counts per cell.

    Parameters
    ----------
    shape : tuple of int
        Grid shape, e.g. ``(H, W)``.
    forgetting : float
        The forgetting factor lambda of Eq. 4, in (0, 1] (paper: 0.9).
    init : float
        Initial hit count ``H_0`` (paper: 0.5).
    c : float
        Constant of Eq. 5 (paper: 1e-8).
    init_exposure : float, optional
        Initial exposure count ``M_0``; default ``init`` (as the paper).

    Attributes
    ----------
    H, M : ndarray of ``shape``, float64
        Current hit and exposure counts.
    """

    def __init__(self, shape, forgetting: float = 0.9, init: float = 0.5, c: float = 1e-8,
                 init_exposure: float | None = None):
        shape = tuple(int(s) for s in np.atleast_1d(shape))
        if not shape or min(shape) < 1:
            raise ValueError(f"shape: expected positive sizes, got {shape}")
        if not (0 < forgetting <= 1):
            raise ValueError(f"forgetting: expected a value in (0, 1], got {forgetting}")
        m0 = init if init_exposure is None else init_exposure
        if init < 0 or m0 <= 0 or init > m0:
            raise ValueError(f"init, init_exposure: expected 0 <= init <= init_exposure, 0 < init_exposure; got {init}, {m0}")
        self.shape = shape
        self.forgetting = float(forgetting)
        self.init = float(init)
        self.init_exposure = float(m0)
        self.c = _check_c(c)
        self.H = np.full(shape, self.init)
        self.M = np.full(shape, self.init_exposure)

    def s2(self) -> np.ndarray:
        """Eq. 5 on the current counts: ``1 - H / (M + c)``, clipped to [0, 1]."""
        return s2_from_counts(self.H, self.M, self.c)

    def update(self, hit, exposed) -> np.ndarray:
        """One time step: read S2, then apply Eq. 4 where ``exposed``.

        Parameters
        ----------
        hit : array_like of ``shape``, bool
            Eq. 3, ``Z_t(g)``: the cell is hit (e.g. the BEV score map above
            its threshold, or a feature falls in it). A hit cell must be exposed.
        exposed : array_like of ``shape``, bool
            The cell is inside the sensor's field of view this frame.

        Returns
        -------
        ndarray of ``shape``, float64
            S2 of every cell, from the counts *before* this update.
        """
        hit = np.asarray(hit)
        exposed = np.asarray(exposed)
        for name, a in (("hit", hit), ("exposed", exposed)):
            if a.shape != self.shape:
                raise ValueError(f"{name}: expected shape {self.shape}, got {a.shape}")
            if a.dtype != bool:
                raise TypeError(f"{name}: expected a bool array, got {a.dtype}")
        if (hit & ~exposed).any():
            raise ValueError(f"hit: {(hit & ~exposed).sum()} cells are hit but not exposed")
        out = self.s2()
        lam = self.forgetting
        self.H[exposed] = lam * self.H[exposed] + hit[exposed]
        self.M[exposed] = lam * self.M[exposed] + 1.0
        return out

    def update_at(self, cells, hit) -> np.ndarray:
        """Sparse form of :meth:`update`: only the listed exposed cells.

        Parameters
        ----------
        cells : array_like, shape (K,), int
            Flat indices (``numpy.ravel_multi_index``) of the exposed cells, unique.
        hit : array_like, shape (K,), bool
            Whether each of these cells is hit.

        Returns
        -------
        ndarray, shape (K,), float64
            S2 of these cells before the update.
        """
        cells = _as_1d(cells, "cells").astype(np.intp, copy=False)
        hit = _as_1d(hit, "hit", len(cells))
        if hit.dtype != bool:
            raise TypeError(f"hit: expected a bool array, got {hit.dtype}")
        H, M = self.H.reshape(-1), self.M.reshape(-1)
        h, m = H[cells], M[cells]
        out = s2_from_counts(h, m, self.c)
        H[cells] = self.forgetting * h + hit
        M[cells] = self.forgetting * m + 1.0
        return out


# --------------------------------------------------------------------------
# Eq. 6-7: rank-ECDF calibration and temporal smoothing
# --------------------------------------------------------------------------

def rank_ecdf(s) -> np.ndarray:
    """Eq. 6: ``(rank(s) + 1) / N`` with 0-based ascending ranks, ties by average rank.

    Parameters
    ----------
    s : array_like, shape (N,), float
        Raw scores of one frame's valid features.

    Returns
    -------
    ndarray, shape (N,), float64, in (0, 1]
        The largest score maps to 1; ``N = 0`` gives an empty array.
    """
    s = _as_1d(s, "s")
    n = len(s)
    if n == 0:
        return np.zeros(0)
    order = np.argsort(s, kind="stable")
    ss = s[order]
    # tie groups of the sorted values: average of their 1-based positions
    starts = np.flatnonzero(np.r_[True, ss[1:] != ss[:-1]])
    ends = np.r_[starts[1:], n]
    avg = (starts + ends + 1) / 2.0  # mean of starts+1 .. ends
    ranks1 = np.empty(n)
    ranks1[order] = np.repeat(avg, ends - starts)
    return ranks1 / n


class Ema:
    """Eq. 7: ``p_t = gamma * p_{t-1} + (1 - gamma) * x_t``, kept per persistent key.

    Parameters
    ----------
    gamma : float
        Smoothing factor in [0, 1] (paper: 0.9; larger is smoother).
    init : float
        Value of a key never seen before (paper: 0.5, neutral).

    Notes
    -----
    With ``keys=None`` the state is one array updated in place (the same
    shape every call). With keys (e.g. world-cell ids), each key keeps its own
    state; several values with the same key in one call are averaged first.
    """

    def __init__(self, gamma: float = 0.9, init: float = 0.5):
        if not (0 <= gamma <= 1):
            raise ValueError(f"gamma: expected a value in [0, 1], got {gamma}")
        self.gamma = float(gamma)
        self.init = float(init)
        self._state: np.ndarray | None = None
        self._slot: dict[int, int] = {}
        self._values = np.zeros(0)

    def __len__(self) -> int:
        return len(self._slot)

    def update(self, values, keys=None) -> np.ndarray:
        """Fold in one frame's values; return the smoothed values, shape of ``values``.

        Parameters
        ----------
        values : array_like, float
            ``x_t``; with keys, shape (N,).
        keys : array_like, shape (N,), int, optional
            Persistent key of each value.
        """
        g = self.gamma
        if keys is None:
            x = np.asarray(values, dtype=float)
            if not np.isfinite(x).all():
                raise ValueError("values: contains NaN or infinite values")
            if self._state is None:
                self._state = np.full(x.shape, self.init)
            elif self._state.shape != x.shape:
                raise ValueError(f"values: expected shape {self._state.shape} (as before), got {x.shape}")
            self._state = g * self._state + (1 - g) * x
            return self._state.copy()
        x = _as_1d(values, "values", dtype=float)
        keys = _as_1d(keys, "keys", len(x))
        if len(x) == 0:
            return np.zeros(0)
        if keys.dtype.kind not in "iu":
            raise TypeError(f"keys: expected integer keys, got {keys.dtype}")
        uniq, inv = np.unique(keys, return_inverse=True)
        mean = np.bincount(inv, weights=x) / np.bincount(inv)
        slots = np.fromiter((self._slot.get(k, -1) for k in uniq.tolist()), dtype=np.intp, count=len(uniq))
        new = slots < 0
        if new.any():
            start = len(self._slot)
            slots[new] = np.arange(start, start + new.sum())
            self._slot.update(zip(uniq[new].tolist(), slots[new].tolist(), strict=True))
            if len(self._slot) > len(self._values):
                grown = np.full(max(2 * len(self._values), len(self._slot), 1024), self.init)
                grown[: len(self._values)] = self._values
                self._values = grown
        smoothed = g * self._values[slots] + (1 - g) * mean
        self._values[slots] = smoothed
        return smoothed[inv]

    def get(self, keys) -> np.ndarray:
        """Current smoothed values of ``keys`` (``init`` for unseen keys)."""
        keys = _as_1d(keys, "keys")
        slots = np.fromiter((self._slot.get(k, -1) for k in keys.tolist()), dtype=np.intp, count=len(keys))
        return np.where(slots >= 0, self._values[np.maximum(slots, 0)] if len(self._values) else self.init, self.init)


# --------------------------------------------------------------------------
# Eq. 8-10: Beta-Bernoulli fusion
# --------------------------------------------------------------------------

def beta_fusion(px, po, rx, ro, alpha0: float = 1.0, beta0: float = 1.0, c: float = 1e-8) -> np.ndarray:
    """Eq. 8-10: posterior mean of a Beta prior updated with pseudo-counts.

    ``alpha = alpha0 + px * rx + po * ro``;
    ``beta = beta0 + (1 - px) * rx + (1 - po) * ro``;
    ``q = alpha / (alpha + beta + c)``.

    Parameters
    ----------
    px, po : array_like, float, in [0, 1]
        Smoothed calibrated cue probabilities (broadcastable to each other).
    rx, ro : array_like, float, >= 0
        Information strengths (pseudo sample sizes) of the two cues.
    alpha0, beta0 : float, > 0
        Prior pseudo-counts (paper: 1 and 1).
    c : float
        Constant of Eq. 10.

    Returns
    -------
    ndarray, float64, in [0, 1]
        The dynamic probability ``q``; the soft weight is ``1 - q``.
    """
    c = _check_c(c)
    if not (alpha0 > 0 and beta0 > 0):
        raise ValueError(f"alpha0, beta0: expected > 0, got {alpha0}, {beta0}")
    arrs = {}
    for name, a in (("px", px), ("po", po), ("rx", rx), ("ro", ro)):
        a = np.asarray(a, dtype=float)
        if not np.isfinite(a).all():
            raise ValueError(f"{name}: contains NaN or infinite values")
        arrs[name] = a
    for name in ("px", "po"):
        a = arrs[name]
        if a.size and (a.min() < 0 or a.max() > 1):
            raise ValueError(f"{name}: expected values in [0, 1], got range [{a.min()}, {a.max()}]")
    for name in ("rx", "ro"):
        a = arrs[name]
        if a.size and a.min() < 0:
            raise ValueError(f"{name}: expected values >= 0, got minimum {a.min()}")
    try:
        np.broadcast_shapes(*(a.shape for a in arrs.values()))
    except ValueError:
        raise ValueError(
            "px, po, rx, ro: shapes do not broadcast: " + ", ".join(f"{k} {v.shape}" for k, v in arrs.items())
        ) from None
    px, po, rx, ro = arrs["px"], arrs["po"], arrs["rx"], arrs["ro"]
    alpha = alpha0 + px * rx + po * ro
    beta = beta0 + (1 - px) * rx + (1 - po) * ro
    return alpha / (alpha + beta + c)


def soft_weight(q) -> np.ndarray:
    """The soft suppression weight ``w = 1 - q`` (Section 2.3)."""
    return 1.0 - np.asarray(q, dtype=float)


