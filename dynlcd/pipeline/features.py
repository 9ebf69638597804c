"""Stage-1 values of the pipeline: per-frame features, a sequence's features, one pair's geometric check."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynlcd.pipeline.config import PipelineConfig
from dynlcd.verify import RansacConfig

__all__ = ["FrameFeatures", "SequenceFeatures", "PairCheck", "verify_pair"]


@dataclass
class FrameFeatures:
    """Local features of one frame.

    Attributes
    ----------
    xy : ndarray, shape (N, 2), float64
        Feature positions in the LiDAR frame (m).
    pix : ndarray, shape (N, 2), float32
        The same in BEV pixels ``(col, row)``.
    desc : ndarray, shape (N, D), float32
        BEV-branch descriptors.
    img_desc : ndarray, shape (N, D), float32
        Image-branch descriptors at the projections (zeros where invalid).
    valid : ndarray, shape (N,), bool
        The projection lands in the image.
    weight : ndarray, shape (N,), float64, or None
        Per-keypoint weights in [0, 1] that geometric verification uses
        (:func:`verify_pair`: keypoints of weight 0 are not matched, each
        match counts with the product of its two weights); None: every
        keypoint counts 1, as in the paper's verification.
    """

    xy: np.ndarray
    pix: np.ndarray
    desc: np.ndarray
    img_desc: np.ndarray
    valid: np.ndarray
    weight: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.xy)


@dataclass
class PairCheck:
    """Geometric verification of one (query, candidate) pair.

    ``R``, ``t`` take query LiDAR-frame points to the candidate's frame
    (metres); ``angle`` in radians. ``pix_query``/``pix_cand`` ``(M, 2)``
    are the matched BEV pixels of the best rotation (query pixels in its
    unrotated image) and ``inliers`` ``(M,)`` their RANSAC inliers.
    ``support`` is what the acceptance rule counts: ``n_inliers``, or the
    weighted inlier sum when the features carried weights.
    """

    verified: bool
    n_inliers: int
    n_matches: int
    R: np.ndarray
    t: np.ndarray
    angle: float
    rotation_tried: float
    pix_query: np.ndarray | None = None
    pix_cand: np.ndarray | None = None
    inliers: np.ndarray | None = None
    support: float | None = None

    def __post_init__(self):
        if self.support is None:
            self.support = float(self.n_inliers)

    @property
    def translation_norm(self) -> float:
        return float(np.linalg.norm(self.t))


@dataclass(eq=False)
class SequenceFeatures(Sequence):
    """Stage-1 output for one sequence: what :meth:`~dynlcd.pipeline.detector.LoopPipeline.run` needs besides the config.

    A read-only sequence of :class:`~dynlcd.pipeline.features.FrameFeatures` (``sf[i]``, ``len(sf)``,
    iteration), so code written for the former list keeps working. It owns
    every cache that depends on the sequence: the geometric checks of
    (query, candidate) pairs and the NetVLAD vocabulary fitted on it, so two
    sequences never share a cached result.

    Attributes
    ----------
    frames : list of FrameFeatures
        One per frame, in dataset order (``frames=`` of :meth:`~dynlcd.pipeline.detector.LoopPipeline.extract`
        re-indexed from 0).
    rotated : dict of int to list of FrameFeatures
        Per query frame: its features at every rotation of ``angles`` (the
        first the unrotated ones), positions mapped back to the unrotated frame.
    angles : ndarray, shape (R,), float64
        Rotation angles (degrees) of ``rotated``.
    extraction : dict or None
        The :class:`~dynlcd.pipeline.config.PipelineConfig` fields that shaped the features
        (extractor, top_k, bev, min_range, camera, rotations); a run with other
        values is refused. ``None`` for features built from a plain list.
    poses_lidar : ndarray, shape (F, 4, 4), float64, or None
        LiDAR → world poses of the frames when the dataset had them.
    pairs : dict
        Cache of :class:`~dynlcd.pipeline.features.PairCheck` per (query, candidate, RANSAC key).
    vocabularies : dict
        NetVLAD layers k-means-fitted on these features, per (K, vocab_frames, seed).
    bev_images : dict of int to ndarray (H, W, 3) float32
        BEV images of query frames kept for rotations made on demand
        (``rotation_search`` ``"lazy"``/``"odometry"``); empty otherwise.
    rotated_at : dict of (int, float) to FrameFeatures
        Single rotations made on demand (``"odometry"``), per (frame, degrees).
    """

    frames: list[FrameFeatures]
    rotated: dict[int, list[FrameFeatures]] = field(default_factory=dict)
    angles: np.ndarray = field(default_factory=lambda: np.zeros(1))
    extraction: dict | None = None
    poses_lidar: np.ndarray | None = None
    pairs: dict[tuple, PairCheck] = field(default_factory=dict, repr=False)
    vocabularies: dict[tuple, Any] = field(default_factory=dict, repr=False)
    bev_images: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    rotated_at: dict[tuple[int, float], FrameFeatures] = field(default_factory=dict, repr=False)

    #: PipelineConfig fields that the features depend on.
    EXTRACTION_FIELDS = ("extractor", "top_k", "bev", "min_range", "camera", "rotations", "camera_scale", "alike_head")

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i):
        return self.frames[i]

    def __iter__(self):
        return iter(self.frames)

    @classmethod
    def from_frames(cls, frames, *, poses_lidar: np.ndarray | None = None) -> SequenceFeatures:
        """Wrap a plain list of :class:`~dynlcd.pipeline.features.FrameFeatures` (no rotated copies, fresh caches)."""
        if isinstance(frames, SequenceFeatures):
            return frames
        return cls(list(frames), poses_lidar=poses_lidar)

    def check(self, config: PipelineConfig) -> None:
        """Refuse a run config whose extraction settings differ from the ones these features were made with."""
        if self.extraction is None:
            return
        for name in self.EXTRACTION_FIELDS:
            # features made before a field existed were made with its default
            have = self.extraction.get(name, PipelineConfig.__dataclass_fields__[name].default)
            want = getattr(config, name)
            if have != want:
                raise ValueError(f"config.{name}: the features were extracted with {have!r}, the run asks for "
                                 f"{want!r}; extract() again with that setting")

    def query(self, q: int, config: PipelineConfig) -> list[FrameFeatures]:
        """Query features of frame ``q`` at every rotation of ``config``."""
        if config.rotations == 1:
            return [self.frames[q]]
        if q not in self.rotated:
            raise RuntimeError(f"frame {q}: rotated features missing (extract() with rotated=False, or the "
                               "frame is inside the exclusion window it was extracted for)")
        return self.rotated[q]


def _rotate_image(img: np.ndarray, degrees: float):
    """Rotate an image about its centre; return it and the pixel map back to the original."""
    import cv2

    h, w = img.shape[:2]
    M = cv2.getRotationMatrix2D(((w - 1) / 2.0, (h - 1) / 2.0), degrees, 1.0)
    out = cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_LINEAR, borderValue=0)
    return out, cv2.invertAffineTransform(M)


def verify_pair(query_feats: list[FrameFeatures], cand: FrameFeatures, ransac: RansacConfig, *,
                angles: np.ndarray, seed: int = 0) -> PairCheck:
    """Match a query (at several BEV rotations) with a candidate; keep the best RANSAC model.

    Parameters
    ----------
    query_feats : list of FrameFeatures
        The query's features extracted from its BEV image rotated by each of
        ``angles`` (positions already mapped back to the unrotated frame).
    cand : FrameFeatures
        The candidate's features (unrotated).
    ransac : RansacConfig
    angles : ndarray (R,)
        Degrees, for the record.
    seed : int

    Returns
    -------
    PairCheck
        The rotation with the most inliers (with weights: the largest weighted support).

    Notes
    -----
    When the features carry weights (``FrameFeatures.weight``), keypoints
    of weight 0 are removed before matching and each remaining match counts
    with the product of its two keypoints' weights
    (:func:`dynlcd.verify.ransac_rigid_2d` ``weights=``).
    """
    from dynlcd.features.matching import mutual_nn
    from dynlcd.verify import ransac_rigid_2d

    weighted = cand.weight is not None or any(qf.weight is not None for qf in query_feats)
    cand = _kept(cand) if weighted else cand
    best = None
    for qf, ang in zip(query_feats, angles, strict=False):
        qf = _kept(qf) if weighted else qf
        if len(qf) < 2 or len(cand) < 2:
            continue
        m = mutual_nn(qf.desc, cand.desc)
        if len(m) < 2:
            continue
        w = None
        if weighted:
            w = _weights_of(qf)[m[:, 0]] * _weights_of(cand)[m[:, 1]]
        res = ransac_rigid_2d(qf.xy[m[:, 0]], cand.xy[m[:, 1]], ransac, seed=seed, weights=w)
        key = (res.support, -res.rmse if np.isfinite(res.rmse) else -np.inf)
        if best is None or key > best[0]:
            best = (key, res, m, ang, qf)
    if best is None:
        return PairCheck(False, 0, 0, np.eye(2), np.zeros(2), 0.0, 0.0)
    _, res, m, ang, qf = best
    return PairCheck(res.verified, res.n_inliers, len(m), res.R, res.t, res.angle, float(ang),
                     qf.pix[m[:, 0]], cand.pix[m[:, 1]], res.inliers, support=res.support)


def _weights_of(f: FrameFeatures) -> np.ndarray:
    """``f.weight``, or ones."""
    return np.ones(len(f)) if f.weight is None else np.asarray(f.weight, float)


def _kept(f: FrameFeatures) -> FrameFeatures:
    """``f`` without its keypoints of weight 0 (unchanged when it has no weights)."""
    if f.weight is None:
        return f
    w = np.asarray(f.weight, float)
    if w.shape != (len(f),):
        raise ValueError(f"weight: expected shape ({len(f)},) (one per keypoint), got {w.shape}")
    k = w > 0
    if k.all():
        return f
    return FrameFeatures(f.xy[k], f.pix[k], f.desc[k], f.img_desc[k] if len(f.img_desc) == len(f) else f.img_desc,
                         f.valid[k] if len(f.valid) == len(f) else f.valid, w[k])
