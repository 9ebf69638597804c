"""Per-feature dynamic probability: seed 001, Eq. 1-10 (Sections 2.2-2.3).

Two cues say whether a local feature lies on a moving object:

- **cross-path consistency** (Eq. 1-2): the descriptor of a BEV cell and the
  descriptor of the image location it projects to should point the same way
  on static structure; ``S1 = (1 - U) / 2`` with ``U`` their cosine;
- **BEV persistence** (Eq. 3-5): a world-fixed grid cell that is hit every
  time it is in view is static; ``S2 = 1 - H / (M + c)`` with decayed hit and
  exposure counts ``H``, ``M`` read *before* this frame's update.

Each cue is mapped to a per-frame rank probability (Eq. 6), smoothed over time
per world cell (Eq. 7), and the two are fused as pseudo-counts in a
Beta-Bernoulli posterior (Eq. 8-10) whose mean ``q`` is the dynamic
probability; ``w = 1 - q`` is the soft weight on the descriptor.

:class:`DynamicSuppressor` is the stateful per-sequence pipeline; the
functions and small classes above it are the equations, usable on their own.

Interpretation choices (see the book's page "Conventions and choices",
``book/conventions.md``):

- the persistence grid is world-fixed (features are placed with the frame's
  pose), and a cell's exposure count only grows in frames where the cell is
  inside the sensor's field of view;
- the information strengths ``R_x`` and ``R_o`` are proportions; the paper
  uses them as pseudo sample sizes directly (``strength_scale = 1``, preset
  ``"literal"``), which moves a Beta(1, 1) prior very little, so the scale is a
  parameter;
- initialising both ``H`` and ``M`` to 0.5 (as written) makes the first
  reading ``p_enduring = 1``, i.e. *static*, not neutral; ``init_exposure``
  lets ``M`` start elsewhere (1.0 gives a neutral 0.5).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

__all__ = [
    "l2_normalize",
    "cross_path_score",
    "PersistenceGrid",
    "s2_from_counts",
    "rank_ecdf",
    "Ema",
    "beta_fusion",
    "soft_weight",
    "CrossModalProjection",
    "VARIANTS",
    "SuppressorConfig",
    "SuppressorOutput",
    "DynamicSuppressor",
    "check_rigid",
    "CrossPathSample",
    "sample_cross_path",
    "moving_features",
    "FrameResult",
    "run_sequence",
    "replay",
    "auc_table",
]

#: The four cue combinations of the paper's Table 3 ablation.
VARIANTS = ("none", "cross-path", "persistence", "fused")


# --------------------------------------------------------------------------
# input checks
# --------------------------------------------------------------------------

def _as_2d(f, name: str) -> np.ndarray:
    f = np.asarray(f)
    if f.ndim != 2:
        raise ValueError(f"{name}: expected shape (N, D), got {f.shape}")
    if f.dtype.kind not in "fiu":
        raise TypeError(f"{name}: expected a numeric dtype, got {f.dtype}")
    if not np.isfinite(f).all():
        raise ValueError(f"{name}: contains NaN or infinite values")
    return f


def _as_1d(x, name: str, n: int | None = None, dtype=None) -> np.ndarray:
    x = np.asarray(x) if dtype is None else np.asarray(x, dtype=dtype)
    if x.ndim != 1:
        raise ValueError(f"{name}: expected shape (N,), got {x.shape}")
    if n is not None and len(x) != n:
        raise ValueError(f"{name}: expected length {n}, got {len(x)}")
    if x.dtype.kind == "f" and not np.isfinite(x).all():
        raise ValueError(f"{name}: contains NaN or infinite values")
    return x


def _check_c(c: float) -> float:
    if not (c > 0):
        raise ValueError(f"c: expected a small positive constant, got {c}")
    return float(c)


def check_rigid(pose, name: str = "pose", tol: float = 1e-5) -> np.ndarray:
    """Validate a 4x4 rigid transform (rotation with det +1, last row 0 0 0 1).

    Parameters
    ----------
    pose : array_like, shape (4, 4) or (3, 4)
        A ``(3, 4)`` pose gets the row ``[0, 0, 0, 1]`` appended.
    tol : float
        Tolerance on ``R^T R = I``, ``det R = 1`` and the last row.

    Returns
    -------
    ndarray, shape (4, 4), float64
    """
    T = np.asarray(pose, dtype=float)
    if T.shape == (3, 4):
        T = np.vstack([T, [0.0, 0.0, 0.0, 1.0]])
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected shape (4, 4) or (3, 4), got {T.shape}")
    if not np.isfinite(T).all():
        raise ValueError(f"{name}: contains NaN or infinite values")
    if np.abs(T[3] - [0, 0, 0, 1]).max() > tol:
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    err = np.abs(R.T @ R - np.eye(3)).max()
    det = np.linalg.det(R)
    if err > tol or abs(det - 1.0) > tol:
        raise ValueError(
            f"{name}: not a rigid transform (max |R^T R - I| = {err:.2e}, det R = {det:.6f}; expected 0 and 1)"
        )
    return T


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


# --------------------------------------------------------------------------
# the stateful pipeline
# --------------------------------------------------------------------------

@dataclass(frozen=True)
class SuppressorConfig:
    """Settings of :class:`DynamicSuppressor`.

    Attributes
    ----------
    variant : str
        Which cues feed ``q``: ``"none"`` (q = 0, w = 1), ``"cross-path"``,
        ``"persistence"`` or ``"fused"`` (the four rows of Table 3).
    forgetting : float
        lambda of Eq. 4.
    init_hit, init_exposure : float
        ``H_0`` and ``M_0`` of Eq. 4 (paper: both 0.5).
    gamma, ema_init : float
        Eq. 7 smoothing factor and initial value.
    alpha0, beta0 : float
        Eq. 8-9 prior.
    strength_scale : float
        Pseudo-count scale multiplying ``R_x`` and ``R_o`` (paper: 1, the
        proportions used directly).
    observed_forgetting : float
        Forgetting of the history over which ``R_o`` (the share of frames in
        which a cell was observed) is counted; 1.0 is the whole history.
    hit_threshold : float
        Eq. 3: a cell is hit when its BEV score exceeds this (paper: 0).
    cell_size : float
        Side of a world-fixed persistence cell in metres.
    ema_key : str
        What Eq. 7 smooths over: ``"world"`` (the feature's world cell, the
        default) or ``"ego"`` (its BEV pixel, fixed to the vehicle).
    c : float
        The small constant of Eq. 1, 5 and 10.
    """

    variant: str = "fused"
    forgetting: float = 0.9
    init_hit: float = 0.5
    init_exposure: float = 0.5
    gamma: float = 0.9
    ema_init: float = 0.5
    alpha0: float = 1.0
    beta0: float = 1.0
    strength_scale: float = 10.0
    observed_forgetting: float = 1.0
    hit_threshold: float = 0.0
    cell_size: float = 0.4
    ema_key: str = "world"
    c: float = 1e-8

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"variant: expected one of {VARIANTS}, got {self.variant!r}")
        if not (0 < self.forgetting <= 1):
            raise ValueError(f"forgetting: expected (0, 1], got {self.forgetting}")
        if not (0 < self.observed_forgetting <= 1):
            raise ValueError(f"observed_forgetting: expected (0, 1], got {self.observed_forgetting}")
        if self.strength_scale < 0:
            raise ValueError(f"strength_scale: expected >= 0, got {self.strength_scale}")
        if self.ema_key not in ("world", "ego"):
            raise ValueError(f"ema_key: expected 'world' or 'ego', got {self.ema_key!r}")
        if self.cell_size <= 0:
            raise ValueError(f"cell_size: expected > 0, got {self.cell_size}")

    @property
    def use_cross_path(self) -> bool:
        return self.variant in ("cross-path", "fused")

    @property
    def use_persistence(self) -> bool:
        return self.variant in ("persistence", "fused")

    def with_variant(self, variant: str) -> SuppressorConfig:
        """The same settings with another cue combination."""
        return replace(self, variant=variant)

    @classmethod
    def preset(cls, name: str, **overrides) -> SuppressorConfig:
        """A named preset (see :data:`SUPPRESSOR_PRESETS`), with field overrides."""
        if name not in SUPPRESSOR_PRESETS:
            raise KeyError(f"preset: expected one of {sorted(SUPPRESSOR_PRESETS)}, got {name!r}")
        return replace(SUPPRESSOR_PRESETS[name], **overrides)


#: Named presets. ``"literal"``: the paper as written (R_x, R_o used directly
#: as pseudo-counts). ``"default"``: pseudo-counts scaled by 10 (about the
#: 1 / (1 - gamma) = 10 frames that Eq. 7 averages over), fixed before any
#: experiment. ``"neutral-prior"``: ``default`` with M_0 = 1 so an unseen cell
#: reads p_enduring = 0.5 instead of 1.
SUPPRESSOR_PRESETS: dict[str, SuppressorConfig] = {
    "literal": SuppressorConfig(strength_scale=1.0),
    "default": SuppressorConfig(strength_scale=10.0),
    "neutral-prior": SuppressorConfig(strength_scale=10.0, init_exposure=1.0),
}
__all__.append("SUPPRESSOR_PRESETS")


@dataclass
class SuppressorOutput:
    """What :meth:`DynamicSuppressor.step` returns for one frame (all shape (N,)).

    Attributes
    ----------
    q : float64
        Dynamic probability per feature (Eq. 10); 0 everywhere for variant ``"none"``.
    w : float64
        Soft weight ``1 - q``.
    s1 : float64
        Cross-path score (Eq. 2); NaN where the image sample is invalid.
    s2 : float64
        Persistence score of the feature's world cell (Eq. 5, before update).
    px, po : float64
        Smoothed rank probabilities (Eq. 6-7); ``px`` is ``ema_init`` where invalid.
    rx, ro : float64
        Information strengths after the pseudo-count scale.
    cells : int64, shape (N, 2)
        World-cell indices ``(ix, iy)`` of the features.
    extra : dict
        Room for callers' per-frame annotations (empty from :meth:`DynamicSuppressor.step`).
    """

    q: np.ndarray
    w: np.ndarray
    s1: np.ndarray
    s2: np.ndarray
    px: np.ndarray
    po: np.ndarray
    rx: np.ndarray
    ro: np.ndarray
    cells: np.ndarray
    extra: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.q)


class _WorldGrid:
    """A world-fixed persistence grid that grows as the sensor moves.

    Holds a :class:`PersistenceGrid` over a rectangle of world cells plus, for
    ``R_o``, a decayed count of the frames in which each cell was observed.
    """

    def __init__(self, cfg: SuppressorConfig, margin: int = 256):
        self.cfg = cfg
        self.margin = margin
        self.lo: np.ndarray | None = None  # (ix0, iy0) of cell [0, 0]
        self.grid: PersistenceGrid | None = None
        self.obs: np.ndarray | None = None  # decayed observed count, lazily decayed via last-seen frame
        self.last: np.ndarray | None = None
        self.frames = 0  # frames so far
        self.total = 0.0  # decayed frame count (denominator of R_o)
        self.ema: dict[str, np.ndarray] = {}  # Eq. 7 state per world cell: name -> array of the grid's shape

    def _ensure(self, cells: np.ndarray):
        lo = cells.min(axis=0)
        hi = cells.max(axis=0)
        if self.grid is not None:
            assert self.lo is not None
            g_hi = self.lo + np.array(self.grid.shape) - 1
            if (lo >= self.lo).all() and (hi <= g_hi).all():
                return
            lo = np.minimum(lo, self.lo)
            hi = np.maximum(hi, g_hi)
        new_lo = lo - self.margin
        shape = tuple(int(s) for s in (hi - lo + 1 + 2 * self.margin))
        cfg = self.cfg
        grid = PersistenceGrid(shape, cfg.forgetting, cfg.init_hit, cfg.c, init_exposure=cfg.init_exposure)
        obs = np.zeros(shape)
        last = np.zeros(shape, dtype=np.int64)
        ema = {k: np.full(shape, cfg.ema_init) for k in ("x", "o")}
        self.stamp = np.full(int(np.prod(shape)), -1, dtype=np.int64)  # scratch for O(K) set operations
        if self.grid is not None:
            assert self.lo is not None and self.obs is not None and self.last is not None
            o = self.lo - new_lo
            sl = (slice(o[0], o[0] + self.grid.shape[0]), slice(o[1], o[1] + self.grid.shape[1]))
            grid.H[sl], grid.M[sl] = self.grid.H, self.grid.M
            obs[sl], last[sl] = self.obs, self.last
            for k in ema:
                ema[k][sl] = self.ema[k]
            log.debug("world grid grown to %s cells", shape)
        self.lo, self.grid, self.obs, self.last, self.ema = new_lo, grid, obs, last, ema

    def smooth(self, name: str, flat: np.ndarray, values: np.ndarray) -> np.ndarray:
        """Eq. 7 per world cell (same result as :class:`Ema` keyed by cell, on dense arrays)."""
        if len(flat) == 0:
            return np.zeros(0)
        g = self.cfg.gamma
        uniq, inv = np.unique(flat, return_inverse=True)
        mean = np.bincount(inv, weights=values) / np.bincount(inv)
        state = self.ema[name].reshape(-1)
        new = g * state[uniq] + (1 - g) * mean
        state[uniq] = new
        return new[inv]

    def flat(self, cells: np.ndarray) -> np.ndarray:
        assert self.grid is not None and self.lo is not None, "flat() before _ensure()"
        rel = cells - self.lo
        return rel[:, 0] * self.grid.shape[1] + rel[:, 1]

    def step(self, exposed: np.ndarray, hit: np.ndarray, query: np.ndarray):
        """Exposed and hit world cells (K, 2) → S2 and R_o (before update) of ``query`` cells."""
        self._ensure(np.vstack([exposed, query]))
        assert self.grid is not None and self.obs is not None and self.last is not None
        # S2 and R_o of the query cells read from the previous frame's values
        qf = self.flat(query)
        s2 = s2_from_counts(self.grid.H.reshape(-1)[qf], self.grid.M.reshape(-1)[qf], self.cfg.c)
        lam_o = self.cfg.observed_forgetting
        obs_now = self.obs.reshape(-1)[qf] * lam_o ** (self.frames - self.last.reshape(-1)[qf])
        ro = obs_now / self.total if self.total > 0 else np.zeros(len(qf))
        # Eq. 4 on the exposed cells: distinct exposed cells and which are hit,
        # with a scratch array instead of sorting (unique / isin)
        ea = self.flat(exposed)
        stamp = self.stamp
        stamp[ea] = np.arange(len(ea))
        ef = ea[stamp[ea] == np.arange(len(ea))]  # one entry per distinct cell
        stamp[ea] = -1
        hflat = self.flat(hit) if len(hit) else np.zeros(0, dtype=np.int64)
        stamp[hflat] = 1
        is_hit = stamp[ef] == 1
        stamp[hflat] = -1
        self.grid.update_at(ef, is_hit)
        # observed history for R_o (lazy decay: value * lam^(frames since last touch))
        o, last = self.obs.reshape(-1), self.last.reshape(-1)
        o[ef] = o[ef] * lam_o ** (self.frames - last[ef]) * lam_o + 1.0
        last[ef] = self.frames + 1
        self.frames += 1
        self.total = lam_o * self.total + 1.0
        return s2, ro, qf


class DynamicSuppressor:
    """Per-feature dynamic probability over one sequence (Eq. 1-10), stateful.

    Call :meth:`step` once per frame, in order; :meth:`reset` between sequences.

    Parameters
    ----------
    config : SuppressorConfig or str, optional
        Settings or a preset name (default ``"default"``).
    bev : dynlcd.bev.BevConfig, optional
        Geometry of the BEV image the features live in (to turn BEV pixels
        into metric sensor coordinates); default ``BevConfig()``.
    projection : CrossModalProjection, optional
        Applied to the BEV descriptors before Eq. 2 (None = literal).

    Examples
    --------
    >>> sup = DynamicSuppressor("default")                    # doctest: +SKIP
    >>> out = sup.step(bev_xy, f_bev, f_img, valid, pose)     # doctest: +SKIP
    >>> weighted = out.w[:, None] * f_bev                     # doctest: +SKIP
    """

    def __init__(self, config: SuppressorConfig | str | None = None, bev=None,
                 projection: CrossModalProjection | None = None):
        from dynlcd.bev import BevConfig

        if config is None:
            config = "default"
        if isinstance(config, str):
            config = SuppressorConfig.preset(config)
        if not isinstance(config, SuppressorConfig):
            raise TypeError(f"config: expected a SuppressorConfig or a preset name, got {type(config).__name__}")
        self.config = config
        self.bev = BevConfig() if bev is None else bev
        self.projection = projection
        # every cell centre of the BEV image in sensor metres (for hit maps)
        self._cell_xy = self.bev.cell_centres().reshape(-1, 2)
        self.reset()

    def reset(self) -> None:
        """Forget the sequence: empty grid, EMAs back to their initial value."""
        cfg = self.config
        self.world = _WorldGrid(cfg)
        self.ema_x = Ema(cfg.gamma, cfg.ema_init)
        self.ema_o = Ema(cfg.gamma, cfg.ema_init)
        self.frame = 0

    def persistence_at(self, cells) -> np.ndarray:
        """S2 that world cells ``(K, 2)`` (``SuppressorOutput.cells`` rows) would read now.

        Cells never in view read the prior ``1 - init_hit / (init_exposure + c)``.
        """
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        cfg = self.config
        out = np.full(len(cells), s2_from_counts(cfg.init_hit, cfg.init_exposure, cfg.c))
        w = self.world
        if w.grid is None:
            return out
        rel = cells - w.lo
        inside = ((rel >= 0) & (rel < np.array(w.grid.shape))).all(axis=1)
        f = w.flat(cells[inside])
        out[inside] = s2_from_counts(w.grid.H.reshape(-1)[f], w.grid.M.reshape(-1)[f], cfg.c)
        return out

    def _world_cells(self, xy: np.ndarray, T: np.ndarray) -> np.ndarray:
        # sensor-frame (x, y) on the ground plane → world-fixed (ix, iy) cell indices
        p = xy @ T[:2, :2].T + T[:2, 3]
        return np.floor(p / self.config.cell_size).astype(np.int64)

    def _exposed_cells(self, T: np.ndarray, exposed_map) -> np.ndarray:
        # every world cell whose centre lies in the field of view (the BEV
        # image, or its exposed_map cells): enumerate the cells of the view's
        # world bounding box and map their centres back into the sensor frame
        cs = self.config.cell_size
        corners = self.bev.extent_corners() @ T[:2, :2].T + T[:2, 3]
        lo = np.floor(corners.min(axis=0) / cs).astype(np.int64)
        hi = np.floor(corners.max(axis=0) / cs).astype(np.int64)
        ix, iy = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
        wc = np.c_[ix.ravel(), iy.ravel()]
        sensor = ((wc + 0.5) * cs - T[:2, 3]) @ T[:2, :2]  # R^T (p - t), row form
        pix = self.bev.metric_to_pixel(sensor)
        col, row = np.round(pix[:, 0]).astype(np.int64), np.round(pix[:, 1]).astype(np.int64)
        h, w = self.bev.shape
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        if exposed_map is not None:
            inside[inside] = exposed_map[row[inside], col[inside]]
        return wc[inside]

    def step(self, bev_xy, f_bev, f_img, valid, pose, *, hit_map=None, exposed_map=None) -> SuppressorOutput:
        """Score one frame's features.

        Parameters
        ----------
        bev_xy : array_like, shape (N, 2), float
            Feature positions in BEV pixels ``(x, y)`` (column, row) of the
            BEV image described by ``bev``.
        f_bev : array_like, shape (N, D), float
            BEV-branch descriptor of each feature.
        f_img : array_like, shape (N, D'), float
            Image-branch descriptor at each feature's projection (rows where
            ``valid`` is False are ignored). ``D' = D`` unless a projection is set.
        valid : array_like, shape (N,), bool
            The projection lies in front of the camera and inside the image.
        pose : array_like, shape (4, 4)
            Sensor (BEV / LiDAR) frame → world, a rigid transform, with the
            world's z axis up (the grid lies in the world x-y plane). For KITTI
            camera-frame poses use ``Tr^-1 @ T_cam @ Tr``
            (``KittiOdometry.poses_lidar``); ground truth or LiDAR odometry.
        hit_map : array_like, shape (H, W), bool or float, optional
            Eq. 3 over the BEV image: a float map is thresholded at
            ``config.hit_threshold`` (``Z = S > threshold``), a bool map used
            as is. Default: the cells that hold one of this frame's features.
        exposed_map : array_like, shape (H, W), bool, optional
            BEV cells inside the sensor's field of view; default all of them.
            Hit cells always count as exposed.

        Returns
        -------
        SuppressorOutput
        """
        cfg = self.config
        bev_xy = _as_2d(bev_xy, "bev_xy")
        n = len(bev_xy)
        if bev_xy.shape[1] != 2:
            raise ValueError(f"bev_xy: expected shape (N, 2), got {bev_xy.shape}")
        f_bev = _as_2d(f_bev, "f_bev")
        if len(f_bev) != n:
            raise ValueError(f"f_bev: expected {n} rows (one per bev_xy), got {len(f_bev)}")
        f_img = np.asarray(f_img)
        if f_img.ndim != 2 or len(f_img) != n:
            raise ValueError(f"f_img: expected shape ({n}, D), got {f_img.shape}")
        valid = _as_1d(valid, "valid", n)
        if valid.dtype != bool:
            raise TypeError(f"valid: expected a bool array, got {valid.dtype}")
        T = check_rigid(pose)
        shape = self.bev.shape
        if n == 0:
            raise ValueError("bev_xy: empty frame (0 features); skip the frame instead")

        # world-fixed cells: features, hits and field of view
        xy = self.bev.pixel_to_metric(bev_xy)
        cells = self._world_cells(xy, T)
        if hit_map is None:
            hit_xy = xy
        else:
            hit_map = np.asarray(hit_map)
            if hit_map.shape != shape:
                raise ValueError(f"hit_map: expected shape {shape}, got {hit_map.shape}")
            hm = hit_map if hit_map.dtype == bool else hit_map > cfg.hit_threshold
            hit_xy = self._cell_xy[hm.reshape(-1)]
        if exposed_map is not None:
            exposed_map = np.asarray(exposed_map)
            if exposed_map.shape != shape or exposed_map.dtype != bool:
                raise ValueError(f"exposed_map: expected a bool array of shape {shape}, got {exposed_map.dtype} {exposed_map.shape}")
        hit_cells = self._world_cells(hit_xy, T)
        exp_cells = np.vstack([self._exposed_cells(T, exposed_map), hit_cells, cells])

        # Eq. 3-5 (and R_o) before this frame's update
        s2, ro, qflat = self.world.step(exp_cells, hit_cells, cells)

        # Eq. 1-2 on the valid pairs
        s1 = np.full(n, np.nan)
        nv = int(valid.sum())
        if nv:
            fb = f_bev[valid]
            if self.projection is not None:
                fb = self.projection.transform(fb)
            fi = _as_2d(f_img[valid], "f_img")
            s1[valid] = cross_path_score(fb, fi, cfg.c)

        # Eq. 6-7: per-frame ranks, smoothed per world cell
        px = np.full(n, cfg.ema_init)
        if cfg.ema_key == "world":
            # dense per-world-cell state (the same numbers as Ema keyed by cell, faster)
            if nv:
                px[valid] = self.world.smooth("x", qflat[valid], rank_ecdf(s1[valid]))
            po = self.world.smooth("o", qflat, rank_ecdf(s2))
        else:
            pix = np.round(bev_xy).astype(np.int64)
            key = pix[:, 1] * shape[1] + pix[:, 0]
            if nv:
                px[valid] = self.ema_x.update(rank_ecdf(s1[valid]), key[valid])
            po = self.ema_o.update(rank_ecdf(s2), key)

        # Eq. 8-10 with the information strengths
        rx = np.where(valid, cfg.strength_scale * nv / n, 0.0)
        ro = cfg.strength_scale * ro
        if not cfg.use_cross_path:
            rx = np.zeros(n)
        if not cfg.use_persistence:
            ro = np.zeros(n)
        if cfg.variant == "none":
            q = np.zeros(n)
        else:
            q = beta_fusion(px, po, rx, ro, cfg.alpha0, cfg.beta0, cfg.c)
        self.frame += 1
        return SuppressorOutput(q=q, w=1.0 - q, s1=s1, s2=s2, px=px, po=po, rx=rx, ro=ro, cells=cells)


# --------------------------------------------------------------------------
# building one frame's inputs from a scan and an image
# --------------------------------------------------------------------------

@dataclass
class CrossPathSample:
    """One frame's inputs to :meth:`DynamicSuppressor.step`, built by :func:`sample_cross_path`.

    Attributes
    ----------
    bev : dynlcd.bev.BevImage
        The scan's BEV image.
    bev_xy : ndarray, shape (N, 2), float32
        BEV keypoints ``(col, row)`` detected on the BEV image.
    f_bev : ndarray, shape (N, D), float32
        Their BEV descriptors.
    f_img : ndarray, shape (N, D), float32
        Image descriptors at their projections (zero rows where invalid).
    valid : ndarray, shape (N,), bool
        The keypoint's cell projects in front of the camera, inside the image.
    uv : ndarray, shape (N, 2), float64
        Image pixels of the projections (NaN where behind the camera).
    scores : ndarray, shape (N,), float32
        Detector scores on the BEV image.
    """

    bev: Any
    bev_xy: np.ndarray
    f_bev: np.ndarray
    f_img: np.ndarray
    valid: np.ndarray
    uv: np.ndarray
    scores: np.ndarray

    def __len__(self) -> int:
        return len(self.bev_xy)


def sample_cross_path(scan, image, P, Tr, extractor, bev_config=None, *, image_extractor=None,
                      min_depth: float = 0.5) -> CrossPathSample:
    """Detect BEV features of a scan and describe them in both paths.

    The scan is rasterised (:func:`dynlcd.bev.point_cloud_to_bev`), the
    extractor detects keypoints on the BEV image and describes them there;
    each keypoint's cell is lifted to 3-D, projected into the camera, and the
    (image) extractor describes the image at the projection.

    Parameters
    ----------
    scan : ndarray, shape (N, 3) or (N, 4)
    image : ndarray, shape (H, W) or (H, W, 3)
    P, Tr : ndarray
        Projection (3, 4) of this camera and LiDAR → camera-0 transform.
    extractor : dynlcd.features.base.Extractor
        Used on the BEV image (and on the camera image unless ``image_extractor``).
    bev_config : dynlcd.bev.BevConfig, optional

    Returns
    -------
    CrossPathSample
    """
    from dynlcd.bev import align_to_camera, point_cloud_to_bev

    bev = point_cloud_to_bev(scan, bev_config)
    feats = extractor.extract(bev.image)
    al = align_to_camera(bev, P, Tr, np.asarray(image).shape, bev_xy=feats.keypoints, min_depth=min_depth)
    img_ex = extractor if image_extractor is None else image_extractor
    f_img = np.zeros((len(feats), img_ex.dim), dtype=np.float32)
    if al.valid.any():
        f_img[al.valid] = img_ex.describe_at(image, al.uv[al.valid])
    return CrossPathSample(bev=bev, bev_xy=feats.keypoints.astype(np.float32), f_bev=feats.descriptors,
                           f_img=f_img, valid=al.valid, uv=al.uv, scores=feats.scores)


def moving_features(bev, labels, bev_xy, radius: int = 1) -> np.ndarray:
    """Ground truth per feature: a moving point lies in its BEV cell or within ``radius`` cells.

    Parameters
    ----------
    bev : dynlcd.bev.BevImage
        The BEV image of the scan the labels belong to.
    labels : ndarray, shape (N_points,), uint32
        SemanticKITTI labels (low 16 bits: class; 252-259 are moving).
    bev_xy : ndarray, shape (N, 2)
        Feature positions in BEV pixels.
    radius : int
        Chebyshev radius in cells (1: the 3 x 3 neighbourhood).

    Returns
    -------
    ndarray, shape (N,), bool
    """
    from scipy import ndimage

    from dynlcd.datasets.kitti import is_moving

    cells = bev.labels_per_cell(is_moving(labels))
    if radius > 0:
        cells = ndimage.binary_dilation(cells, np.ones((2 * radius + 1,) * 2, bool))
    h, w = cells.shape
    pix = np.round(np.asarray(bev_xy, dtype=float)).astype(np.int64)
    col, row = np.clip(pix[:, 0], 0, w - 1), np.clip(pix[:, 1], 0, h - 1)
    return cells[row, col]


@dataclass
class FrameResult:
    """One frame of :func:`run_sequence`: the inputs, the suppressor's output and the truth."""

    index: int
    sample: CrossPathSample
    out: SuppressorOutput
    moving: np.ndarray | None


#: What counts as a hit (Eq. 3) in :func:`run_sequence`: ``"features"``, the
#: cells holding a detected BEV keypoint (the local maxima of the BEV score
#: the detector keeps); ``"structure"``, cells holding points more than
#: ``STRUCTURE_HEIGHT`` m above the road.
HITS = ("features", "structure")
#: What counts as exposed: ``"fov"``, every cell of the BEV extent;
#: ``"returns"``, cells holding any LiDAR return (observed, not occluded).
EXPOSURES = ("fov", "returns")
#: Height above the road (m) for ``hit="structure"``, with the road at
#: ``GROUND_Z`` m in the sensor frame (KITTI's Velodyne is 1.73 m up).
STRUCTURE_HEIGHT, GROUND_Z = 0.5, -1.73
__all__ += ["HITS", "EXPOSURES"]


def _frame_maps(bev, hit: str, exposure: str):
    if hit not in HITS:
        raise ValueError(f"hit: expected one of {HITS}, got {hit!r}")
    if exposure not in EXPOSURES:
        raise ValueError(f"exposure: expected one of {EXPOSURES}, got {exposure!r}")
    hit_map = None
    if hit == "structure":
        hit_map = np.nan_to_num(bev.max_height, nan=-np.inf) > GROUND_Z + STRUCTURE_HEIGHT
    exposed = None if exposure == "fov" else bev.occupied
    return hit_map, exposed


def run_sequence(dataset, extractor, config: SuppressorConfig | str = "default", *, bev_config=None,
                 cam: int = 0, frames=None, projection: CrossModalProjection | None = None,
                 image_extractor=None, label_radius: int = 1, keep_bev: bool = True,
                 hit: str = "features", exposure: str = "fov") -> list[FrameResult]:
    """Run :class:`DynamicSuppressor` over a KITTI-layout sequence.

    Parameters
    ----------
    dataset : dynlcd.datasets.KittiOdometry
        Anything with ``len``, ``ds[i]`` frame records (``.scan``,
        ``.image_0``/``.image_2``, optional ``.labels``), ``.calib``
        (``P0``/``P2``, ``Tr``) and ``.poses_lidar`` ``(N, 4, 4)``.
    extractor : dynlcd.features.base.Extractor
    config : SuppressorConfig or preset name
    cam : {0, 2}
        Which camera the image path uses.
    frames : iterable of int, optional
        Frame indices in order (default all).
    projection : CrossModalProjection, optional
        Applied to BEV descriptors before Eq. 2.
    label_radius : int
        See :func:`moving_features`.
    keep_bev : bool
        Keep each frame's BEV image in the result (set False to save memory;
        :func:`replay` then only supports ``hit="features"``, ``exposure="fov"``).
    hit, exposure : str
        See :data:`HITS` and :data:`EXPOSURES`.

    Returns
    -------
    list of FrameResult
        Frames without features are skipped (with a log message).
    """
    from dynlcd.bev import BevConfig

    bev_config = BevConfig() if bev_config is None else bev_config
    sup = DynamicSuppressor(config, bev=bev_config, projection=projection)
    P = dataset.calib[f"P{cam}"]
    Tr = dataset.calib["Tr"]
    poses = dataset.poses_lidar
    if poses is None:
        raise ValueError("dataset: has no poses; the world-fixed persistence grid needs them")
    results = []
    for i in range(len(dataset)) if frames is None else frames:
        fr = dataset[i]
        image = getattr(fr, f"image_{cam}")
        if fr.scan is None or image is None:
            raise ValueError(f"dataset[{i}]: needs a scan and image_{cam}")
        smp = sample_cross_path(fr.scan, image, P, Tr, extractor, bev_config, image_extractor=image_extractor)
        if len(smp) == 0:
            log.info("frame %d: no BEV features, skipped", i)
            continue
        hit_map, exposed = _frame_maps(smp.bev, hit, exposure)
        # step() counts the hit cells as exposed itself
        out = sup.step(smp.bev_xy, smp.f_bev, smp.f_img, smp.valid, poses[i], hit_map=hit_map, exposed_map=exposed)
        moving = None if fr.labels is None else moving_features(smp.bev, fr.labels, smp.bev_xy, label_radius)
        if not keep_bev:
            smp.bev = None
        results.append(FrameResult(index=int(i), sample=smp, out=out, moving=moving))
    return results


def replay(results: list[FrameResult], poses, config: SuppressorConfig | str = "default", *, bev_config=None,
           projection: CrossModalProjection | None = None, hit: str = "features",
           exposure: str = "fov") -> list[FrameResult]:
    """Re-run only the suppressor on the samples of a previous :func:`run_sequence`.

    Feature extraction dominates the cost of a run; a parameter sweep (lambda,
    gamma, pseudo-count scale, variants) reuses the samples.

    Parameters
    ----------
    results : list of FrameResult
    poses : ndarray, shape (N, 4, 4)
        LiDAR-frame poses of the dataset (indexed by ``FrameResult.index``).
    hit, exposure : str
        As :func:`run_sequence` (other than the defaults need the BEV kept).
    """
    from dynlcd.bev import BevConfig

    sup = DynamicSuppressor(config, bev=BevConfig() if bev_config is None else bev_config, projection=projection)
    out = []
    for r in results:
        smp = r.sample
        hit_map = exposed = None
        if (hit, exposure) != ("features", "fov"):
            if smp.bev is None:
                raise ValueError("results: BEV images were not kept (keep_bev=False); needed for this hit/exposure")
            hit_map, exposed = _frame_maps(smp.bev, hit, exposure)
        o = sup.step(smp.bev_xy, smp.f_bev, smp.f_img, smp.valid, poses[r.index], hit_map=hit_map, exposed_map=exposed)
        out.append(FrameResult(index=r.index, sample=smp, out=o, moving=r.moving))
    return out


def auc_table(results: list[FrameResult], names=("s1", "s2", "q"), skip: int = 0) -> dict[str, float]:
    """ROC AUC of per-feature scores for moving vs static features, pooled over frames.

    ``s1`` is scored on features with a valid image sample only; NaN when a
    score has only one class. ``skip`` drops the first frames (warm-up).
    Also returns the counts under ``"n_moving"``, ``"n_static"``.
    """
    from sklearn.metrics import roc_auc_score

    res = [r for r in results[skip:] if r.moving is not None]
    if not res:
        raise ValueError("results: no frame has labels")
    mov = np.concatenate([r.moving for r in res])
    out: dict[str, float] = {"n_moving": int(mov.sum()), "n_static": int((~mov).sum())}
    for name in names:
        s = np.concatenate([getattr(r.out, name) for r in res])
        ok = np.isfinite(s)
        y = mov[ok]
        out[name] = float(roc_auc_score(y, s[ok])) if 0 < y.sum() < len(y) else float("nan")
    return out
