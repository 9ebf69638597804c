"""Seed 001: :class:`DynamicSuppressor`, the stateful per-sequence pipeline of Eq. 1-10.

See :mod:`dynlcd.dynamics` for the interpretation choices.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from dynlcd._presets import Presets
from dynlcd.dynamics.equations import (
    VARIANTS,
    CrossModalProjection,
    Ema,
    PersistenceGrid,
    _as_1d,
    _as_2d,
    beta_fusion,
    check_rigid,
    cross_path_score,
    rank_ecdf,
    s2_from_counts,
)

__all__ = ["SUPPRESSOR_PRESETS", "DynamicSuppressor", "SuppressorConfig", "SuppressorOutput"]

log = logging.getLogger(__name__)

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
        return SUPPRESSOR_PRESETS.get_conf(name, **overrides)


#: Named presets. ``"literal"``: the paper as written (R_x, R_o used directly
#: as pseudo-counts). ``"default"``: pseudo-counts scaled by 10 (about the
#: 1 / (1 - gamma) = 10 frames that Eq. 7 averages over), fixed before any
#: experiment. ``"neutral-prior"``: ``default`` with M_0 = 1 so an unseen cell
#: reads p_enduring = 0.5 instead of 1.
SUPPRESSOR_PRESETS: Presets[SuppressorConfig] = Presets("suppressor", {
    "literal": SuppressorConfig(strength_scale=1.0),
    "default": SuppressorConfig(strength_scale=10.0),
    "neutral-prior": SuppressorConfig(strength_scale=10.0, init_exposure=1.0),
})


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

        self.config = SUPPRESSOR_PRESETS.resolve("default" if config is None else config)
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

    def evidence_at(self, cells, radius: int = 1) -> np.ndarray:
        """Persistence of the most persistent cell around world cells, as they read now (before the next step).

        The least ``S2 = 1 - H / (M + c)`` over the ``(2 radius + 1)^2``
        world cells around each cell that some frame has exposed (a keypoint
        next to a cell that was occupied whenever seen is static); NaN where
        none was exposed (no evidence, rather than the prior).

        Parameters
        ----------
        cells : array_like, shape (K, 2), int
            World-cell indices (``SuppressorOutput.cells`` rows).
        radius : int, >= 0
            Chebyshev radius in cells.

        Returns
        -------
        ndarray, shape (K,), float64, in [0, 1] or NaN
        """
        cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
        if int(radius) != radius or radius < 0:
            raise ValueError(f"radius: expected an integer >= 0, got {radius}")
        out = np.full(len(cells), np.nan)
        w = self.world
        if w.grid is None or len(cells) == 0:
            return out
        assert w.lo is not None and w.obs is not None
        r = int(radius)
        s2 = s2_from_counts(w.grid.H, w.grid.M, self.config.c).reshape(-1)
        seen = w.obs.reshape(-1) > 0
        size = np.array(w.grid.shape)
        for dx in range(-r, r + 1):
            for dy in range(-r, r + 1):
                c = cells + (dx, dy)
                rel = c - w.lo
                idx = np.flatnonzero(((rel >= 0) & (rel < size)).all(axis=1))
                f = w.flat(c[idx])
                idx, f = idx[seen[f]], f[seen[f]]
                out[idx] = np.fmin(out[idx], s2[f])
        return out

    def world_cells(self, bev_xy, pose) -> np.ndarray:
        """World-cell indices ``(K, 2)`` of BEV keypoints ``(K, 2)`` (col, row) seen from ``pose`` (4, 4)."""
        T = check_rigid(pose)
        return self._world_cells(self.bev.pixel_to_metric(_as_2d(bev_xy, "bev_xy")), T)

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


