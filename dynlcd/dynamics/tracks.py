"""Seed 001, practitioner reading of persistence: evidence smoothed along a feature's track.

Eq. 3-7 keep the persistence state per world-fixed 0.4 m cell; a BEV keypoint
that lands in a cell no frame has updated reads the prior. Here the state
lives on the *feature track* instead:

1. **association** (:func:`associate`): each keypoint of frame t is linked to
   the nearest keypoint of frame t-1, both placed in the world with the known
   poses, when it lies within ``radius`` metres (one to one, nearest first);
   a keypoint without a partner starts a new track. A static keypoint is
   re-detected where it was; a keypoint on a car moving more than ``radius``
   per frame is not, so its tracks stay short;
2. **evidence** (supplied by the caller, one value per keypoint and frame, NaN
   when there is none): e.g. the ray-cast occupied-evidence persistence of
   the most persistent cell around the keypoint, read before this frame's update
   (:meth:`dynlcd.dynamics.DynamicSuppressor.evidence_at`);
3. **smoothing** (:class:`TrackPersistence`): the track's score is the
   forgetting-weighted mean of its evidence with ``prior_weight``
   pseudo-observations at ``prior``,

   ``S2_track = (prior_weight * prior + sum_k lam^k e_{t-k}) / (prior_weight + sum_k lam^k)``,

   the sums over the frames of the track that had evidence. The information
   strength is the filled share of the cue's memory,
   ``R_o = (1 - lam) * sum_k lam^k`` (1 for a track with evidence in every
   frame since long, ``1 - lam`` after one frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynlcd._presets import Presets

__all__ = ["TRACK_PRESETS", "TrackConfig", "TrackPersistence", "associate"]


def associate(prev_xy, cur_xy, radius: float) -> np.ndarray:
    """One-to-one nearest-neighbour association of two keypoint sets in world metres.

    Candidate pairs closer than ``radius`` are taken nearest first; each
    previous and each current keypoint is used at most once (ties: lower
    current index, then lower previous index first).

    Parameters
    ----------
    prev_xy : array_like, shape (M, 2), float
        Previous frame's keypoints (world x, y in metres).
    cur_xy : array_like, shape (N, 2), float
        This frame's keypoints, same frame of reference.
    radius : float, > 0
        Largest distance (m) of a link (inclusive).

    Returns
    -------
    ndarray, shape (N,), int64
        Index into ``prev_xy`` of each current keypoint's partner, -1 if none.
    """
    if not (np.isfinite(radius) and radius > 0):
        raise ValueError(f"radius: expected a finite value > 0, got {radius}")
    prev = np.asarray(prev_xy, dtype=np.float64).reshape(-1, 2)
    cur = np.asarray(cur_xy, dtype=np.float64).reshape(-1, 2)
    out = np.full(len(cur), -1, dtype=np.int64)
    if len(prev) == 0 or len(cur) == 0:
        return out
    from scipy.spatial import cKDTree

    pairs = cKDTree(cur).query_ball_tree(cKDTree(prev), r=radius)
    ci = np.repeat(np.arange(len(cur)), [len(p) for p in pairs])
    pj = np.fromiter((j for p in pairs for j in p), dtype=np.int64, count=len(ci))
    if len(ci) == 0:
        return out
    d = np.linalg.norm(cur[ci] - prev[pj], axis=1)
    used = np.zeros(len(prev), bool)
    for k in np.lexsort((pj, ci, d)):  # nearest first
        i, j = ci[k], pj[k]
        if out[i] < 0 and not used[j]:
            out[i], used[j] = j, True
    return out


@dataclass(frozen=True)
class TrackConfig:
    """Settings of :class:`TrackPersistence`.

    Attributes
    ----------
    radius : float
        Association radius (m): 1.5 BEV cells of 0.4 m, fixed before any run
        (a keypoint re-detected within a cell and a half is the same feature;
        a car at 10 m/s moves 1 m per 0.1 s frame).
    forgetting : float
        lam, in (0, 1) (0.9, as Eq. 4).
    prior, prior_weight : float
        Value and weight (pseudo-observations) of the track's prior; a new
        track reads ``prior``.
    """

    radius: float = 0.6
    forgetting: float = 0.9
    prior: float = 0.5
    prior_weight: float = 1.0

    def __post_init__(self):
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"radius: expected > 0, got {self.radius}")
        if not (0 < self.forgetting < 1):
            raise ValueError(f"forgetting: expected (0, 1), got {self.forgetting}")
        if not (0 <= self.prior <= 1):
            raise ValueError(f"prior: expected [0, 1], got {self.prior}")
        if not self.prior_weight > 0:
            raise ValueError(f"prior_weight: expected > 0, got {self.prior_weight}")


#: Named presets (one for now: the settings above, fixed before any experiment).
TRACK_PRESETS: Presets[TrackConfig] = Presets("track", {"default": TrackConfig()})


class TrackPersistence:
    """Persistence evidence smoothed along feature tracks (stateful, one sequence).

    Parameters
    ----------
    config : TrackConfig or str, optional
        Settings or a :data:`TRACK_PRESETS` name (default ``"default"``).

    Examples
    --------
    >>> tp = TrackPersistence()
    >>> s2, ro, ids = tp.step([[0.0, 0.0]], [1.0])
    >>> round(float(s2[0]), 6), round(float(ro[0]), 6)   # (1 * 0.5 + 1.0) / (1 + 1); one frame of evidence
    (0.75, 0.1)
    """

    def __init__(self, config: TrackConfig | str | None = None):
        self.config = TRACK_PRESETS.resolve("default" if config is None else config)
        self.reset()

    def reset(self) -> None:
        """Forget every track."""
        self._xy: np.ndarray = np.zeros((0, 2))
        self._sum = np.zeros(0)   # forgetting-weighted sum of the evidence, per previous keypoint
        self._w = np.zeros(0)     # forgetting-weighted count of frames with evidence
        self._id = np.zeros(0, dtype=np.int64)
        self._next = 0
        self.lengths = np.zeros(0, dtype=np.int64)  # frames each current keypoint's track has lasted

    def step(self, world_xy, evidence) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Link this frame's keypoints to the tracks and fold in their evidence.

        Parameters
        ----------
        world_xy : array_like, shape (N, 2), float
            Keypoints in world metres (placed with the frame's pose).
        evidence : array_like, shape (N,), float
            Per-keypoint evidence in [0, 1] (NaN: none this frame).

        Returns
        -------
        s2 : ndarray, shape (N,), float64
            Track score after this frame's evidence.
        ro : ndarray, shape (N,), float64
            Filled share of the track's memory, ``(1 - lam) * sum_k lam^k``.
        track_id : ndarray, shape (N,), int64
            Track of each keypoint (new tracks get fresh ids).
        """
        cfg = self.config
        xy = np.asarray(world_xy, dtype=np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"world_xy: expected shape (N, 2), got {xy.shape}")
        e = np.asarray(evidence, dtype=np.float64).reshape(-1)
        if len(e) != len(xy):
            raise ValueError(f"evidence: expected {len(xy)} values (one per keypoint), got {len(e)}")
        ok = np.isfinite(e)
        if ((e[ok] < 0) | (e[ok] > 1)).any():
            raise ValueError("evidence: expected values in [0, 1] or NaN")
        link = associate(self._xy, xy, cfg.radius)
        has = link >= 0
        lam = cfg.forgetting
        s = np.zeros(len(xy))
        w = np.zeros(len(xy))
        ids = np.empty(len(xy), dtype=np.int64)
        lengths = np.ones(len(xy), dtype=np.int64)
        s[has], w[has] = lam * self._sum[link[has]], lam * self._w[link[has]]
        ids[has] = self._id[link[has]]
        lengths[has] += self.lengths[link[has]] if len(self.lengths) else 0
        n_new = int((~has).sum())
        ids[~has] = np.arange(self._next, self._next + n_new)
        self._next += n_new
        s[ok] += e[ok]
        w[ok] += 1.0
        s2 = (cfg.prior_weight * cfg.prior + s) / (cfg.prior_weight + w)
        ro = (1.0 - lam) * w
        self._xy, self._sum, self._w, self._id, self.lengths = xy, s, w, ids, lengths
        return s2, ro, ids
