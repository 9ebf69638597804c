"""The seed 001 loop-closure pipeline, end to end, on one sequence.

Stages (each a method, so experiments can share the expensive ones):

1. :meth:`LoopPipeline.extract` — per frame: LiDAR scan → BEV image
   (:mod:`dynlcd.bev`), local features on the BEV image, the same features'
   descriptors in the camera image at their projections (when the frame has
   an image and calibration). Shared by every suppression variant.
2. :meth:`LoopPipeline.suppress` — soft weights ``w = 1 - q`` per feature from
   :class:`dynlcd.dynamics.DynamicSuppressor` (variant ``none`` gives w = 1).
3. :meth:`LoopPipeline.describe` — NetVLAD global descriptors of the weighted
   local descriptors (:mod:`dynlcd.netvlad`).
4. :meth:`LoopPipeline.retrieve` — cosine top-k, causal, with the temporal
   exclusion window (:mod:`dynlcd.retrieval`).
5. :meth:`LoopPipeline.verify` — 2-D rigid RANSAC on matched BEV keypoints
   (metric sensor coordinates, so the translation is in metres), temporal
   consistency and the "time-consistency-first, geometry-dominated" ranking
   (:mod:`dynlcd.verify`).

:meth:`LoopPipeline.run` chains them; :func:`write_run` / :func:`read_run`
store a run folder (what ``dynlcd run`` writes and ``dynlcd eval`` reads).

The pipeline keeps no per-sequence state: :meth:`LoopPipeline.extract`
returns a :class:`SequenceFeatures` value that carries the rotated query
features and the caches of that sequence (geometric checks, self-fitted
vocabulary), and every stage takes per-call ``config=`` overrides::

    pipe = LoopPipeline("town")
    feats = pipe.extract(dataset)
    base = pipe.run(feats, variant="none")
    strict = pipe.run(feats, config={"ransac": RansacConfig(min_inliers=40)})
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from dynlcd.retrieval import Candidates
from dynlcd.verify import RansacConfig, TemporalConfig

__all__ = [
    "PipelineConfig",
    "PIPELINE_PRESETS",
    "FrameFeatures",
    "SequenceFeatures",
    "PairCheck",
    "RunResult",
    "LoopPipeline",
    "verify_pair",
    "write_run",
    "read_run",
    "RunFolderError",
    "RUN_FILES",
    "candidates_metrics",
    "run_variants",
    "variant_descriptors",
    "paired_bootstrap",
    "train_netvlad",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PipelineConfig:
    """Every setting of a run (stored in the run folder).

    Attributes
    ----------
    name : str
        Preset name (what ``--config`` selects).
    extractor : str
        :func:`dynlcd.features.get_extractor` name (``"alike-t"``, ``"builtin"``).
    top_k : int
        Keypoints per BEV image.
    bev : str
        :data:`dynlcd.bev.BEV_PRESETS` name.
    min_range : float
        Features closer than this to the sensor (m) are dropped: the ego
        vehicle's blind spot looks the same in every scan and would
        "verify" any pair with a zero translation.
    camera : int
        Camera for the image branch (2: colour, 0: grey); falls back to the other.
    suppressor : str
        :data:`dynlcd.dynamics.SUPPRESSOR_PRESETS` name.
    variant : str
        ``"none"``, ``"cross-path"``, ``"persistence"`` or ``"fused"``.
    n_clusters : int
        NetVLAD K.
    weighting : str
        ``"scale"`` (the paper's f~ = w f) or ``"contribution"``.
    vocab_frames : int
        Frames sampled to fit the NetVLAD centres when no vocabulary is given.
    k : int
        Retrieval candidates per query (also the list ``recall_at_top_k`` uses).
    exclusion : int
        Temporal exclusion window (frames).
    causal : bool
        Search only earlier frames.
    verify_top : int
        Candidates per query that get geometric verification.
    rotations : int
        Query BEV rotations tried when matching (360/rotations degree steps);
        BEV descriptors are not rotation invariant, and reverse loops need this.
    ransac : RansacConfig
        Thresholds in metres (BEV features are matched in sensor coordinates).
    temporal : TemporalConfig
    temporal_window : int
        Pool verified offsets of this many previous queries for the mode
        (0 = each query alone, the paper's literal reading).
    score : str
        Within-tier query score: ``"geometry"`` (the paper's: smaller
        translation = better, ``1 / (1 + ||t|| / geometry_scale)``),
        ``"inliers"`` or ``"similarity"``.
    geometry_scale : float
        Metres in the geometry score.
    seed : int
        RANSAC and vocabulary sampling.
    """

    name: str = "fused"
    extractor: str = "alike-t"
    top_k: int = 500
    bev: str = "default"
    min_range: float = 4.0
    camera: int = 2
    suppressor: str = "default"
    variant: str = "fused"
    n_clusters: int = 16
    weighting: str = "scale"
    vocab_frames: int = 100
    k: int = 100
    exclusion: int = 50
    causal: bool = True
    verify_top: int = 5
    rotations: int = 8
    ransac: RansacConfig = field(default_factory=lambda: RansacConfig(threshold=0.8, min_inliers=25))
    temporal: TemporalConfig = field(default_factory=TemporalConfig)
    temporal_window: int = 0
    score: str = "geometry"
    geometry_scale: float = 4.0
    seed: int = 0

    def __post_init__(self):
        if self.variant not in ("none", "cross-path", "persistence", "fused"):
            raise ValueError(f"variant: expected none, cross-path, persistence or fused, got {self.variant!r}")
        if self.score not in ("geometry", "inliers", "similarity"):
            raise ValueError(f"score: expected geometry, inliers or similarity, got {self.score!r}")
        if self.rotations < 1 or self.verify_top < 0 or self.k < 1:
            raise ValueError("rotations >= 1, verify_top >= 0 and k >= 1 are required")
        if self.verify_top > self.k:
            raise ValueError(f"verify_top ({self.verify_top}) cannot exceed k ({self.k})")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> PipelineConfig:
        d = dict(d)
        d["ransac"] = RansacConfig(**d["ransac"])
        d["temporal"] = TemporalConfig(**d["temporal"])
        return cls(**d)

    @classmethod
    def preset(cls, name: str, **overrides) -> PipelineConfig:
        """A named preset of :data:`PIPELINE_PRESETS`, with field overrides."""
        if name not in PIPELINE_PRESETS:
            raise KeyError(f"config: expected one of {sorted(PIPELINE_PRESETS)}, got {name!r}")
        return replace(PIPELINE_PRESETS[name], **overrides)


def _presets() -> dict[str, PipelineConfig]:
    base = PipelineConfig()
    out = {
        # the four rows of Table 3 (same everything but the cues)
        "baseline": replace(base, name="baseline", variant="none"),
        "cross-path": replace(base, name="cross-path", variant="cross-path"),
        "persistence": replace(base, name="persistence", variant="persistence"),
        "fused": base,
        # the other reading of the soft weights
        "fused-contribution": replace(base, name="fused-contribution", weighting="contribution"),
        # the synthetic town's revisits are same-direction or reverse: 0 and 180 degrees only
        "town": replace(base, name="town", rotations=2),
        "town-baseline": replace(base, name="town-baseline", rotations=2, variant="none"),
        # no weights needed (the built-in extractor), fewer rotations: quick runs
        "fast": replace(base, name="fast", extractor="builtin", rotations=4, top_k=300),
    }
    return out


#: Named configurations for ``dynlcd run --config NAME``.
PIPELINE_PRESETS: dict[str, PipelineConfig] = _presets()


# --------------------------------------------------------------------------- features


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
    """

    xy: np.ndarray
    pix: np.ndarray
    desc: np.ndarray
    img_desc: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)


@dataclass
class PairCheck:
    """Geometric verification of one (query, candidate) pair.

    ``R``, ``t`` take query LiDAR-frame points to the candidate's frame
    (metres); ``angle`` in radians. ``pix_query``/``pix_cand`` ``(M, 2)``
    are the matched BEV pixels of the best rotation (query pixels in its
    unrotated image) and ``inliers`` ``(M,)`` their RANSAC inliers.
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

    @property
    def translation_norm(self) -> float:
        return float(np.linalg.norm(self.t))


@dataclass(eq=False)
class SequenceFeatures(Sequence):
    """Stage-1 output for one sequence: what :meth:`LoopPipeline.run` needs besides the config.

    A read-only sequence of :class:`FrameFeatures` (``sf[i]``, ``len(sf)``,
    iteration), so code written for the former list keeps working. It owns
    every cache that depends on the sequence: the geometric checks of
    (query, candidate) pairs and the NetVLAD vocabulary fitted on it, so two
    sequences never share a cached result.

    Attributes
    ----------
    frames : list of FrameFeatures
        One per frame, in dataset order (``frames=`` of :meth:`LoopPipeline.extract`
        re-indexed from 0).
    rotated : dict of int to list of FrameFeatures
        Per query frame: its features at every rotation of ``angles`` (the
        first the unrotated ones), positions mapped back to the unrotated frame.
    angles : ndarray, shape (R,), float64
        Rotation angles (degrees) of ``rotated``.
    extraction : dict or None
        The :class:`PipelineConfig` fields that shaped the features
        (extractor, top_k, bev, min_range, camera, rotations); a run with other
        values is refused. ``None`` for features built from a plain list.
    poses_lidar : ndarray, shape (F, 4, 4), float64, or None
        LiDAR → world poses of the frames when the dataset had them.
    pairs : dict
        Cache of :class:`PairCheck` per (query, candidate, RANSAC key).
    vocabularies : dict
        NetVLAD layers k-means-fitted on these features, per (K, vocab_frames, seed).
    """

    frames: list[FrameFeatures]
    rotated: dict[int, list[FrameFeatures]] = field(default_factory=dict)
    angles: np.ndarray = field(default_factory=lambda: np.zeros(1))
    extraction: dict | None = None
    poses_lidar: np.ndarray | None = None
    pairs: dict[tuple, PairCheck] = field(default_factory=dict, repr=False)
    vocabularies: dict[tuple, Any] = field(default_factory=dict, repr=False)

    #: PipelineConfig fields that the features depend on.
    EXTRACTION_FIELDS = ("extractor", "top_k", "bev", "min_range", "camera", "rotations")

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i):
        return self.frames[i]

    def __iter__(self):
        return iter(self.frames)

    @classmethod
    def from_frames(cls, frames, *, poses_lidar: np.ndarray | None = None) -> SequenceFeatures:
        """Wrap a plain list of :class:`FrameFeatures` (no rotated copies, fresh caches)."""
        if isinstance(frames, SequenceFeatures):
            return frames
        return cls(list(frames), poses_lidar=poses_lidar)

    def check(self, config: PipelineConfig) -> None:
        """Refuse a run config whose extraction settings differ from the ones these features were made with."""
        if self.extraction is None:
            return
        for name in self.EXTRACTION_FIELDS:
            have, want = self.extraction[name], getattr(config, name)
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
        The rotation with the most inliers.
    """
    from dynlcd.features.matching import mutual_nn
    from dynlcd.verify import ransac_rigid_2d

    best = None
    for qf, ang in zip(query_feats, angles, strict=False):
        if len(qf) < 2 or len(cand) < 2:
            continue
        m = mutual_nn(qf.desc, cand.desc)
        if len(m) < 2:
            continue
        res = ransac_rigid_2d(qf.xy[m[:, 0]], cand.xy[m[:, 1]], ransac, seed=seed)
        key = (res.n_inliers, -res.rmse if np.isfinite(res.rmse) else -np.inf)
        if best is None or key > best[0]:
            best = (key, res, m, ang, qf)
    if best is None:
        return PairCheck(False, 0, 0, np.eye(2), np.zeros(2), 0.0, 0.0)
    _, res, m, ang, qf = best
    return PairCheck(res.verified, res.n_inliers, len(m), res.R, res.t, res.angle, float(ang),
                     qf.pix[m[:, 0]], cand.pix[m[:, 1]], res.inliers)


# --------------------------------------------------------------------------- results


@dataclass
class RunResult:
    """Everything one run produced.

    Attributes
    ----------
    candidates : Candidates
        Retrieval output (similarity order), ``(Q, k)``.
    ranked : ndarray, shape (Q, verify_top), int64
        Verified candidates re-ranked (time first, geometry second).
    tiers : ndarray, shape (Q, verify_top), int8
        2 consistent, 1 verified only, 0 unverified, -1 padding.
    translation : ndarray, shape (Q, verify_top), float64
        ``||t||`` (m) per ranked candidate (NaN if unverified).
    inliers : ndarray, shape (Q, verify_top), int64
    best : ndarray, shape (Q,), int64
        Final loop candidate per query (``-1``: none).
    score : ndarray, shape (Q,), float64
        Its score: tier + a within-tier value in (0, 1) (larger = more confident).
    closures : list of dict
        Best candidates in tier 2: query, match, dx, dy, dyaw, inliers.
    stage_seconds : dict
    """

    candidates: Candidates
    ranked: np.ndarray
    tiers: np.ndarray
    translation: np.ndarray
    inliers: np.ndarray
    best: np.ndarray
    score: np.ndarray
    closures: list[dict]
    stage_seconds: dict = field(default_factory=dict)
    descriptors: np.ndarray | None = None

    def metrics(self, truth, *, k: int = 100) -> dict:
        """AP, F1max, recall at 100 % precision and recall within the top k retrieved.

        Parameters
        ----------
        truth : dynlcd.groundtruth.LoopTruth
        k : int
        """
        from dynlcd.metrics import evaluate

        return evaluate(self.best, self.score, self.candidates.indices, truth, k=k, queries=self.candidates.queries)


def _query_score(tier: int, translation: float, inliers: int, similarity: float, cfg: PipelineConfig) -> float:
    if tier <= 0:
        return float(tier) + 0.5 * (1.0 + float(similarity)) * 0.999
    if cfg.score == "geometry":
        inner = 1.0 / (1.0 + translation / cfg.geometry_scale)
    elif cfg.score == "inliers":
        inner = inliers / (inliers + cfg.ransac.min_inliers)
    else:
        inner = 0.5 * (1.0 + similarity) * 0.999
    return float(tier) + float(inner)


# --------------------------------------------------------------------------- the pipeline


class LoopPipeline:
    """Seed 001's loop-closure detector.

    The pipeline holds settings only (config, extractor, an optional NetVLAD
    layer): everything that depends on a sequence lives in the
    :class:`SequenceFeatures` that :meth:`extract` returns, so one pipeline
    runs any number of sequences, in any order, with the same results.

    Parameters
    ----------
    config : PipelineConfig or str
        Default settings or a preset name (each stage and :meth:`run` take
        per-call overrides, ``config=``).
    extractor : Extractor, optional
        Built from ``config.extractor`` (and ``weights``) when not given.
    weights : path, optional
        ALIKE weights (file or folder); default ``$DYNLCD_ALIKE_WEIGHTS``.
    netvlad : dynlcd.netvlad.NetVLADLayer, optional
        A fitted/trained layer (never modified); otherwise centres are fitted
        on ``vocab_frames`` frames of each sequence itself (unsupervised) and
        kept with that sequence's features.
    progress : bool
        Show tqdm progress bars.
    """

    def __init__(self, config: PipelineConfig | str = "fused", *, extractor=None, weights=None,
                 netvlad=None, progress: bool = False):
        from dynlcd.bev import BevConfig

        self.config = PipelineConfig.preset(config) if isinstance(config, str) else config
        if extractor is None:
            from dynlcd.features import get_extractor

            if self.config.extractor.startswith("alike"):
                kw = {"top_k": self.config.top_k, "weights": weights}
            else:
                kw = {"max_keypoints": self.config.top_k}
            extractor = get_extractor(self.config.extractor, **kw)
        self.extractor = extractor
        self.bev_config = BevConfig.preset(self.config.bev)
        self.netvlad = netvlad
        self.progress = progress

    # -- helpers ----------------------------------------------------------
    def _bar(self, it, total, desc):
        if not self.progress:
            return it
        from tqdm.auto import tqdm

        return tqdm(it, total=total, desc=desc, unit="frame", leave=False)

    def resolve(self, config: PipelineConfig | Mapping | str | None = None) -> PipelineConfig:
        """The settings of one call: the pipeline's config with ``config`` applied.

        Parameters
        ----------
        config : PipelineConfig, mapping, str or None
            ``None``: :attr:`config`; a :class:`PipelineConfig`: used as is; a
            preset name; a mapping of field overrides, e.g.
            ``{"score": "inliers", "temporal_window": 10}``.
        """
        if config is None:
            return self.config
        if isinstance(config, PipelineConfig):
            return config
        if isinstance(config, str):
            return PipelineConfig.preset(config)
        if isinstance(config, Mapping):
            unknown = sorted(set(config) - set(PipelineConfig.__dataclass_fields__))
            if unknown:
                raise ValueError(f"config: unknown PipelineConfig field(s) {unknown}")
            return replace(self.config, **config)
        raise TypeError(f"config: expected PipelineConfig, preset name or mapping of overrides, got {type(config).__name__}")

    @staticmethod
    def _angles(cfg: PipelineConfig) -> np.ndarray:
        return np.arange(cfg.rotations) * (360.0 / cfg.rotations)

    @property
    def angles(self) -> np.ndarray:
        """Query BEV rotations (degrees) of :attr:`config`."""
        return self._angles(self.config)

    def _bev_features(self, bev_image: np.ndarray, degrees: float = 0.0):
        img = bev_image
        back = None
        if degrees:
            img, back = _rotate_image(bev_image, degrees)
        f = self.extractor.extract(img)
        pix = f.keypoints.astype(np.float64)
        if back is not None:
            pix = pix @ back[:, :2].T + back[:, 2]
        xy = self.bev_config.pixel_to_metric(pix) if len(pix) else np.zeros((0, 2))
        keep = np.linalg.norm(xy, axis=1) > self.config.min_range
        return xy[keep], pix[keep].astype(np.float32), f.descriptors[keep]

    def frame_features(self, frame, calib: dict | None = None) -> tuple[FrameFeatures, np.ndarray]:
        """Features of one dataset frame (and its BEV image ``(H, W, 3)`` float32).

        Parameters
        ----------
        frame : dynlcd.datasets.base.Frame
            Needs ``.scan``; ``.image_2`` / ``.image_0`` are used when present.
        calib : dict, optional
            ``P0``/``P2`` and ``Tr`` for the image branch.
        """
        from dynlcd.bev import align_to_camera, point_cloud_to_bev

        if frame.scan is None:
            raise ValueError(f"frame {getattr(frame, 'index', '?')}: has no LiDAR scan")
        bev = point_cloud_to_bev(frame.scan, self.bev_config)
        xy, pix, desc = self._bev_features(bev.image)
        n = len(xy)
        img_desc = np.zeros_like(desc)
        valid = np.zeros(n, bool)
        cams = (self.config.camera, 2 if self.config.camera == 0 else 0)
        for cam in cams:
            image = getattr(frame, f"image_{cam}", None)
            if image is None or calib is None or f"P{cam}" not in calib or n == 0:
                continue
            al = align_to_camera(bev, calib[f"P{cam}"], calib["Tr"], image.shape[:2], bev_xy=pix)
            valid = np.asarray(al.valid, bool)
            if valid.any():
                img_desc[valid] = self.extractor.describe_at(image, al.uv[valid].astype(np.float32))
            break
        return FrameFeatures(xy, pix, desc.astype(np.float32), img_desc.astype(np.float32), valid), bev.image

    # -- stage 1 ----------------------------------------------------------
    def extract(self, dataset, frames: np.ndarray | None = None, *, rotated: bool = True) -> SequenceFeatures:
        """Stage 1 over a dataset (``len``, ``ds[i]``, ``.calib``, optional ``.poses_lidar``).

        Parameters
        ----------
        dataset
        frames : ndarray (F,) of int, optional
            Dataset indices to use (re-indexed from 0 in the result).
        rotated : bool
            Also extract the rotated query copies; ``False`` skips them
            (training sequences are never queried, so they need none).

        Returns
        -------
        SequenceFeatures
            Frame features, rotated query features and this sequence's caches.
        """
        cfg = self.config
        idx = np.arange(len(dataset)) if frames is None else np.asarray(frames, dtype=np.int64)
        calib = getattr(dataset, "calib", None)
        poses = getattr(dataset, "poses_lidar", None)
        if poses is not None:
            poses = np.asarray(poses, float)[idx]
        angles = self._angles(cfg)
        out = SequenceFeatures([], angles=angles, poses_lidar=poses,
                               extraction={k: getattr(cfg, k) for k in SequenceFeatures.EXTRACTION_FIELDS})
        for n, i in enumerate(self._bar(idx, len(idx), "features")):
            ff, bev_img = self.frame_features(dataset[int(i)], calib)
            out.frames.append(ff)
            # rotated copies of frames that will be queries with candidates (causal: only after the exclusion)
            if rotated and cfg.rotations > 1 and (not cfg.causal or n > cfg.exclusion):
                out.rotated[n] = [ff] + [self._rotated_features(bev_img, a) for a in angles[1:]]
        return out

    def query_features(self, frame, calib: dict | None = None) -> tuple[FrameFeatures, np.ndarray, list[FrameFeatures]]:
        """A frame's features, its BEV image, and its features at every rotation of :attr:`angles`.

        The list's first element is the unrotated features; the others come
        from the BEV image rotated about its centre, positions mapped back to
        the unrotated frame. This is what :func:`verify_pair` takes as the query.
        """
        f, bev = self.frame_features(frame, calib)
        return f, bev, [f] + [self._rotated_features(bev, a) for a in self.angles[1:]]

    def _rotated_features(self, bev_img, degrees) -> FrameFeatures:
        xy, pix, desc = self._bev_features(bev_img, degrees)
        z = np.zeros_like(desc)
        return FrameFeatures(xy, pix, desc, z, np.zeros(len(xy), bool))

    # -- stage 2 ----------------------------------------------------------
    def suppress(self, feats: Sequence[FrameFeatures], poses_lidar: np.ndarray | None = None,
                 variant: str | None = None, *, config: PipelineConfig | Mapping | str | None = None) -> list[np.ndarray]:
        """Soft weights per frame (``(N_i,)`` float64), in frame order.

        Parameters
        ----------
        feats : SequenceFeatures or list of FrameFeatures
        poses_lidar : ndarray, shape (F, 4, 4), optional
            LiDAR → world poses (ground truth or odometry); default the poses
            kept in ``feats``.
        variant : str, optional
            Override ``config.variant``.
        config : optional
            Per-call settings (:meth:`resolve`).
        """
        from dynlcd.bev import BevConfig
        from dynlcd.dynamics import DynamicSuppressor, SuppressorConfig

        cfg = self.resolve(config)
        variant = cfg.variant if variant is None else variant
        if poses_lidar is None:
            poses_lidar = getattr(feats, "poses_lidar", None)
            if poses_lidar is None:
                raise ValueError("poses_lidar: the features have no poses; pass poses_lidar= (odometry)")
        poses = np.asarray(poses_lidar, float)
        if poses.shape != (len(feats), 4, 4):
            raise ValueError(f"poses_lidar: expected shape ({len(feats)}, 4, 4), got {poses.shape}")
        if variant == "none":
            return [np.ones(len(f)) for f in feats]
        bev = self.bev_config if cfg.bev == self.config.bev else BevConfig.preset(cfg.bev)
        sup = DynamicSuppressor(SuppressorConfig.preset(cfg.suppressor, variant=variant), bev=bev)
        out = []
        for f, T in zip(feats, poses, strict=True):
            if len(f) == 0:
                out.append(np.ones(0))
                continue
            res = sup.step(f.pix, f.desc, f.img_desc, f.valid, T)
            out.append(np.asarray(res.w, float))
        return out

    # -- stage 3 ----------------------------------------------------------
    def fit_vocabulary(self, feats: Sequence[FrameFeatures], *, config: PipelineConfig | Mapping | str | None = None):
        """Fit NetVLAD centres by k-means on up to ``vocab_frames`` evenly spaced frames.

        The layer becomes this pipeline's :attr:`netvlad` (an explicit choice
        of the caller, used for every later sequence) and is returned.
        """
        self.netvlad = self._fitted_layer(feats, self.resolve(config))
        return self.netvlad

    def _fitted_layer(self, feats: Sequence[FrameFeatures], cfg: PipelineConfig):
        """The k-means layer of ``feats`` for ``cfg``, cached with the features when they are a SequenceFeatures."""
        key = (cfg.n_clusters, cfg.vocab_frames, cfg.seed)  # the reading does not change the centres
        cache = feats.vocabularies if isinstance(feats, SequenceFeatures) else {}
        if key not in cache:
            cache[key] = _kmeans_layer(feats, cfg, cfg.seed)
        return cache[key]

    def _kmeans_layer(self, feats: Sequence[FrameFeatures], seed: int):
        """A NetVLAD layer (this config's K and reading) with k-means centres on ``vocab_frames`` of ``feats``."""
        return _kmeans_layer(feats, self.config, seed)

    def describe(self, feats: Sequence[FrameFeatures], weights: list[np.ndarray] | None = None, *,
                 config: PipelineConfig | Mapping | str | None = None, netvlad=None) -> np.ndarray:
        """NetVLAD descriptor of every frame: ``(F, K*D)`` float32 (zero rows for empty frames).

        Parameters
        ----------
        feats : SequenceFeatures or list of FrameFeatures
        weights : list of ndarray (N_i,), optional
        config : optional
            Per-call settings (:meth:`resolve`); its ``weighting`` is the reading used.
        netvlad : NetVLADLayer, optional
            Layer to use (default :attr:`netvlad`; when neither is set, the
            k-means vocabulary of ``feats``). Never modified: a layer with
            another reading is used through a view that shares its weights.
        """
        cfg = self.resolve(config)
        layer = netvlad if netvlad is not None else self.netvlad
        if layer is None:
            layer = self._fitted_layer(feats, cfg)
        layer = layer.with_weighting(cfg.weighting)
        out = np.zeros((len(feats), layer.output_dim), np.float32)
        for i, f in enumerate(feats):
            if len(f):
                out[i] = layer.describe(f.desc, None if weights is None else weights[i])
        return out

    # -- stage 4 ----------------------------------------------------------
    def retrieve(self, descriptors: np.ndarray, *, config: PipelineConfig | Mapping | str | None = None) -> Candidates:
        """Causal top-k cosine retrieval with the exclusion window."""
        from dynlcd.retrieval import search

        cfg = self.resolve(config)
        return search(descriptors, k=cfg.k, exclusion=cfg.exclusion, causal=cfg.causal)

    # -- stage 5 ----------------------------------------------------------
    def _query_feats(self, feats: SequenceFeatures, q: int, cfg: PipelineConfig | None = None) -> list[FrameFeatures]:
        """Frame ``q``'s query features (every rotation) from the features given."""
        return feats.query(q, self.config if cfg is None else cfg)

    def verify(self, feats: Sequence[FrameFeatures], cands: Candidates, *,
               config: PipelineConfig | Mapping | str | None = None) -> RunResult:
        """Geometric + temporal verification of the top ``verify_top`` candidates of every query.

        Parameters
        ----------
        feats : SequenceFeatures
            From :meth:`extract` (its rotated query features and pair cache are
            used); a plain list works for ``rotations == 1`` (no cache kept).
        cands : Candidates
        config : optional
            Per-call settings (:meth:`resolve`).
        """
        from dynlcd.verify import TIER_CONSISTENT, rank_candidates, temporal_consistency

        cfg = self.resolve(config)
        sf = SequenceFeatures.from_frames(feats)
        sf.check(cfg)
        Q, V = len(cands), cfg.verify_top
        ranked = np.full((Q, V), -1, np.int64)
        tiers = np.full((Q, V), -1, np.int8)
        trans = np.full((Q, V), np.nan)
        inl = np.zeros((Q, V), np.int64)
        best = np.full(Q, -1, np.int64)
        score = np.full(Q, -np.inf)
        closures = []
        history: list[tuple[int, np.ndarray]] = []
        angles = self._angles(cfg)
        # a check depends on every RANSAC setting but the acceptance rule, applied below
        rk = (replace(cfg.ransac, min_inliers=0, min_inlier_ratio=0.0), cfg.rotations, cfg.seed)
        for r in self._bar(range(Q), Q, "verify"):
            q = int(cands.queries[r])
            top = cands.indices[r, :V]
            ok = top >= 0
            if not ok.any():
                continue
            top = top[ok]
            sims = cands.scores[r, :V][ok]
            qf = self._query_feats(sf, q, cfg)
            checks = []
            for j in top:
                key = (q, int(j), rk)
                if key not in sf.pairs:
                    sf.pairs[key] = verify_pair(qf, sf[int(j)], cfg.ransac, angles=angles, seed=cfg.seed)
                checks.append(sf.pairs[key])
            # the decision from the inlier counts, so a cached check serves any min_inliers
            ver = np.array([cfg.ransac.accepts(c.n_inliers, c.n_matches) for c in checks])
            tn = np.array([c.translation_norm if v else np.nan for c, v in zip(checks, ver, strict=True)])
            hist = None
            if cfg.temporal_window > 0:
                recent = [h for (qq, h) in history if q - qq <= cfg.temporal_window]
                hist = np.concatenate(recent) if recent else np.zeros(0)
            tc = temporal_consistency(q, top, ver, cfg.temporal, history=hist)
            if cfg.temporal_window > 0 and ver.any():
                history.append((q, (top[ver] - q).astype(float)))
            order = rank_candidates(sims, ver, tc.consistent, tn)
            t = np.where(tc.consistent & ver, 2, np.where(ver, 1, 0))
            n = len(order)
            ranked[r, :n] = top[order]
            tiers[r, :n] = t[order]
            trans[r, :n] = tn[order]
            inl[r, :n] = [checks[o].n_inliers for o in order]
            b = int(order[0])
            best[r] = top[b]
            score[r] = _query_score(int(t[b]), float(tn[b]) if ver[b] else np.inf, checks[b].n_inliers, float(sims[b]), cfg)
            if t[b] == TIER_CONSISTENT:
                c = checks[b]
                closures.append(dict(query=q, match=int(top[b]), dx=float(c.t[0]), dy=float(c.t[1]),
                                     dyaw=float(c.angle), inliers=int(c.n_inliers), score=float(score[r])))
        return RunResult(cands, ranked, tiers, trans, inl, best, score, closures)

    # -- all stages -------------------------------------------------------
    def run(self, data, *, config: PipelineConfig | Mapping | str | None = None,
            poses_lidar: np.ndarray | None = None, feats: Sequence[FrameFeatures] | None = None,
            variant: str | None = None, descriptors: np.ndarray | None = None, netvlad=None) -> RunResult:
        """Run every stage on one sequence.

        Parameters
        ----------
        data : SequenceFeatures or dataset
            Features from :meth:`extract` (stage 1 is skipped; the poses kept
            in them are used), or a dataset (extracted here).
        config : PipelineConfig, mapping of overrides, str or None
            This run's settings (:meth:`resolve`); the pipeline is not changed.
            Extraction settings must match the features'.
        poses_lidar : ndarray, shape (F, 4, 4), optional
            Default: the dataset's / features' poses.
        feats : SequenceFeatures, optional
            The former way to pass features with a dataset (still accepted).
        variant : str, optional
            Suppression variant (default ``config.variant``).
        descriptors : ndarray, shape (F, K*D), optional
            Global descriptors of this variant: skips stages 2–3, e.g. to
            compare verification settings.
        netvlad : NetVLADLayer, optional
            Layer for this run (default :attr:`netvlad`).

        Returns
        -------
        RunResult
        """
        cfg = self.resolve(config)
        t = {}
        t0 = time.perf_counter()
        if feats is None and isinstance(data, SequenceFeatures):
            feats = data
        if feats is None:
            feats = self.extract(data)
        elif not isinstance(feats, SequenceFeatures):
            feats = SequenceFeatures.from_frames(feats)
        feats.check(cfg)
        t["extract"] = time.perf_counter() - t0
        if descriptors is None:
            if poses_lidar is None and not isinstance(data, SequenceFeatures):
                poses_lidar = getattr(data, "poses_lidar", None)
            if poses_lidar is None:
                poses_lidar = feats.poses_lidar
            if poses_lidar is None:
                raise ValueError("poses_lidar: the dataset has no poses; pass poses_lidar= (odometry)")
            t0 = time.perf_counter()
            w = self.suppress(feats, poses_lidar, variant, config=cfg)
            t["suppress"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            g = self.describe(feats, w, config=cfg, netvlad=netvlad)
            t["netvlad"] = time.perf_counter() - t0
        else:
            g = np.asarray(descriptors)
            if len(g) != len(feats):
                raise ValueError(f"descriptors: expected {len(feats)} rows, got {len(g)}")
        t0 = time.perf_counter()
        cands = self.retrieve(g, config=cfg)
        t["retrieve"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = self.verify(feats, cands, config=cfg)
        t["verify"] = time.perf_counter() - t0
        res.stage_seconds = t
        res.descriptors = g
        return res


def _kmeans_layer(feats: Sequence[FrameFeatures], cfg: PipelineConfig, seed: int):
    """A NetVLAD layer (``cfg``'s K and reading) with k-means centres on ``cfg.vocab_frames`` of ``feats``."""
    from dynlcd.netvlad import NetVLADLayer

    if not len(feats):
        raise ValueError("feats: no frames to fit the vocabulary on")
    dim = next((f.desc.shape[1] for f in feats if len(f)), None)
    if dim is None:
        raise ValueError("feats: every frame is empty; cannot fit the vocabulary")
    pick = np.unique(np.linspace(0, len(feats) - 1, min(cfg.vocab_frames, len(feats))).astype(int))
    pool = np.concatenate([feats[i].desc for i in pick if len(feats[i])])
    return NetVLADLayer(dim=dim, n_clusters=cfg.n_clusters, weighting=cfg.weighting).init_from_descriptors(pool, seed=seed)


def candidates_metrics(cands: Candidates, truth, *, k: int = 100) -> dict:
    """Metrics of a plain retrieval output (a baseline): best candidate and its score per query.

    Same protocol as :meth:`RunResult.metrics`: AP, F1max, recall at 100 %
    precision from the first column, ``recall_at_top_k`` over the first k.
    """
    from dynlcd.metrics import evaluate

    best, score = cands.best
    return evaluate(best, score, cands.indices, truth, k=k, queries=cands.queries)


def run_variants(pipe: LoopPipeline, dataset, variants=("none", "cross-path", "persistence", "fused"), *,
                 poses_lidar: np.ndarray | None = None, feats: SequenceFeatures | None = None,
                 config: PipelineConfig | Mapping | str | None = None) -> dict:
    """Run several suppression variants on one sequence, sharing features and geometric checks.

    ``dataset`` may be a :class:`SequenceFeatures` (then ``feats`` is not needed).

    Returns
    -------
    dict of str to RunResult
    """
    if feats is None:
        feats = dataset if isinstance(dataset, SequenceFeatures) else pipe.extract(dataset)
    return {v: pipe.run(dataset, poses_lidar=poses_lidar, feats=feats, variant=v, config=config) for v in variants}


def train_netvlad(pipe: LoopPipeline, sequences, *, variant: str | None = None, triplet=None,
                  seed: int | None = None):
    """NetVLAD for one suppression variant, trained on other sequences than the test ones.

    The paper trains on KITTI sequences and tests on others. Here: k-means
    centres on up to ``pipe.config.vocab_frames`` frames pooled evenly from
    all training sequences, then triplet fine-tuning
    (:func:`dynlcd.netvlad.train_triplet`) on every training frame, with this
    variant's soft weights applied as at test time. Sequences are kept apart:
    a positive is always a revisit within the same sequence.

    Parameters
    ----------
    pipe : LoopPipeline
        Its config gives K, the weighting reading and the suppressor;
        ``pipe.netvlad`` is not changed.
    sequences : list of (SequenceFeatures, ndarray (F, 4, 4))
        Per training sequence: its features (:meth:`LoopPipeline.extract`)
        and LiDAR → world poses.
    variant : str, optional
        Suppression variant (default ``pipe.config.variant``).
    triplet : dynlcd.netvlad.TripletConfig, optional
    seed : int, optional
        k-means and training seed (default ``pipe.config.seed``).

    Returns
    -------
    layer : dynlcd.netvlad.NetVLADLayer
    history : list of float
        Mean triplet loss per epoch.
    """
    from dynlcd.netvlad import TripletConfig, train_triplet

    if not sequences:
        raise ValueError("sequences: need at least one training sequence")
    cfg = pipe.config
    seed = cfg.seed if seed is None else int(seed)
    triplet = TripletConfig() if triplet is None else triplet
    feats, weights, positions = [], [], []
    offset = 0.0
    for k, (f, poses) in enumerate(sequences):
        poses = np.asarray(poses, float)
        if poses.shape != (len(f), 4, 4):
            raise ValueError(f"sequences[{k}]: poses expected shape ({len(f)}, 4, 4), got {poses.shape}")
        feats += list(f)
        weights += pipe.suppress(list(f), poses, variant)
        xyz = poses[:, :3, 3].copy()
        xyz[:, 0] += offset - xyz[:, 0].min()
        offset = xyz[:, 0].max() + 10.0 * triplet.neg_radius + 1.0  # no cross-sequence positives
        positions.append(xyz)
    layer = pipe._kmeans_layer(feats, seed)
    history = train_triplet(layer, [x.desc for x in feats], np.concatenate(positions), weights=weights,
                            config=triplet, seed=seed)
    return layer, history


def paired_bootstrap(a: RunResult, b: RunResult, truth, *, metric: str = "average_precision",
                     n_boot: int = 1000, seed: int = 0, level: float = 0.95) -> dict:
    """Paired bootstrap over queries of ``metric(b) - metric(a)`` for two runs on the same sequence.

    Queries are resampled with replacement (the same sample for both runs),
    so the interval says whether a difference is larger than what the
    choice of queries alone produces.

    Parameters
    ----------
    a, b : RunResult
        Same queries (e.g. baseline and fused).
    truth : dynlcd.groundtruth.LoopTruth
    metric : {"average_precision", "f1_max", "recall_at_full_precision"}
    n_boot : int
    seed : int
    level : float
        Two-sided confidence level of the interval.

    Returns
    -------
    dict
        ``diff`` (on all queries), ``low``, ``high`` (percentile interval),
        ``n_boot``, ``level``, ``metric``.
    """
    from dynlcd import metrics as M

    fn = {"average_precision": M.average_precision, "f1_max": M.f1_max,
          "recall_at_full_precision": M.recall_at_full_precision}
    if metric not in fn:
        raise ValueError(f"metric: expected one of {sorted(fn)}, got {metric!r}")
    if not np.array_equal(a.candidates.queries, b.candidates.queries):
        raise ValueError("a, b: the two runs must have the same queries")
    q = a.candidates.queries
    sa, ca, ha = M.per_query(a.best, a.score, truth, queries=q)
    sb, cb, hb = M.per_query(b.best, b.score, truth, queries=q)
    f = fn[metric]
    diff = float(f(sb, cb, hb) - f(sa, ca, ha))
    rng = np.random.default_rng(seed)
    d = np.empty(n_boot)
    for k in range(n_boot):
        i = rng.integers(0, len(q), len(q))
        d[k] = f(sb[i], cb[i], hb[i]) - f(sa[i], ca[i], ha[i])
    d = d[np.isfinite(d)]
    lo, hi = (np.quantile(d, [(1 - level) / 2, (1 + level) / 2]) if len(d) else (np.nan, np.nan))
    return dict(diff=diff, low=float(lo), high=float(hi), n_boot=int(n_boot), level=float(level), metric=metric)


def variant_descriptors(pipe: LoopPipeline, feats: list[FrameFeatures], poses_lidar: np.ndarray,
                        variants=("none", "cross-path", "persistence", "fused")) -> dict:
    """Global descriptors ``(F, K*D)`` of each suppression variant (stages 2–3 only).

    Pass one to :meth:`LoopPipeline.run` as ``descriptors=`` to compare
    verification settings without recomputing the suppression.
    """
    return {v: pipe.describe(feats, pipe.suppress(feats, poses_lidar, v)) for v in variants}


# --------------------------------------------------------------------------- run folders

#: Files of a complete run folder (``run.json`` lists them with their hashes).
RUN_FILES = ("candidates.npz", "candidates.csv", "closures.csv", "closures.g2o", "closures_tum.txt", "metrics.json")


class RunFolderError(ValueError):
    """A run folder is incomplete, corrupted or from another configuration."""


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    tmp.replace(path)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return 0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))


def write_run(out: str | Path, result: RunResult, config: PipelineConfig, *, metrics: dict,
              positions: np.ndarray, meta: dict[str, Any], frame_ids: np.ndarray | None = None) -> Path:
    """Write a run folder: candidates (NPZ + CSV), closures (CSV, g2o, TUM-style), metrics, ``run.json``.

    ``run.json`` is written last and lists every file with its SHA-256, so a
    folder without it (or with a file that changed) is incomplete.

    Parameters
    ----------
    out : path
    result : RunResult
    config : PipelineConfig
    metrics : dict
    positions : ndarray, shape (F, 2|3)
        Ground-truth positions (m) used for the truth, kept so ``eval`` needs no dataset.
    meta : dict
        Dataset, root, sequence, convention ...
    frame_ids : ndarray, shape (F,), int, optional
        Raw frame numbers when they have gaps (KITTI-360); kept so ``eval``
        counts the frame gap of the truth the same way.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    stale = out / "run.json"
    if stale.exists():
        stale.unlink()  # an interrupted rewrite must not look complete
    c = result.candidates

    def npz(tmp):
        with open(tmp, "wb") as fh:
            np.savez(fh, queries=c.queries, indices=c.indices, similarity=c.scores, ranked=result.ranked,
                     tiers=result.tiers, translation=result.translation, inliers=result.inliers,
                     best=result.best, score=result.score, positions=np.asarray(positions, float),
                     **({} if frame_ids is None else {"frame_ids": np.asarray(frame_ids, np.int64)}))

    _atomic_write(out / "candidates.npz", npz)

    def cand_csv(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["query", "rank", "candidate", "tier", "translation_m", "inliers", "best", "score"])
            for r, q in enumerate(c.queries):
                for k in range(result.ranked.shape[1]):
                    if result.ranked[r, k] < 0:
                        continue
                    w.writerow([int(q), k, int(result.ranked[r, k]), int(result.tiers[r, k]),
                                f"{result.translation[r, k]:.4f}", int(result.inliers[r, k]),
                                int(result.best[r]), f"{result.score[r]:.6f}"])

    _atomic_write(out / "candidates.csv", cand_csv)

    def clo_csv(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["query", "match", "dx_m", "dy_m", "dyaw_rad", "inliers", "score"])
            for e in result.closures:
                w.writerow([e["query"], e["match"], f"{e['dx']:.4f}", f"{e['dy']:.4f}", f"{e['dyaw']:.6f}",
                            e["inliers"], f"{e['score']:.6f}"])

    _atomic_write(out / "closures.csv", clo_csv)

    def g2o(tmp):
        # EDGE_SE2 from the match to the query frame; information from the inlier count
        with open(tmp, "w") as fh:
            fh.write("# loop edges: EDGE_SE2 match query dx dy dyaw I11 I12 I13 I22 I23 I33 (query LiDAR frame -> match)\n")
            for e in result.closures:
                info = float(e["inliers"])
                fh.write(f"EDGE_SE2 {e['match']} {e['query']} {e['dx']:.6f} {e['dy']:.6f} {e['dyaw']:.6f} "
                         f"{info:.1f} 0 0 {info:.1f} 0 {info * 10:.1f}\n")

    _atomic_write(out / "closures.g2o", g2o)

    def tum(tmp):
        with open(tmp, "w") as fh:
            fh.write("# query match tx ty tz qx qy qz qw  (TUM pose fields; relative pose query -> match)\n")
            for e in result.closures:
                qx, qy, qz, qw = _yaw_quat(e["dyaw"])
                fh.write(f"{e['query']} {e['match']} {e['dx']:.6f} {e['dy']:.6f} 0.0 {qx:.6f} {qy:.6f} {qz:.6f} {qw:.6f}\n")

    _atomic_write(out / "closures_tum.txt", tum)
    _atomic_write(out / "metrics.json", lambda tmp: tmp.write_text(json.dumps(_jsonable(metrics), indent=2)))
    from dynlcd._version import __version__

    record = dict(status="complete", config=config.to_dict(), meta=_jsonable(meta), version=__version__,
                  n_queries=int(len(c)), stage_seconds=result.stage_seconds,
                  files={name: _sha256(out / name) for name in RUN_FILES})
    _atomic_write(out / "run.json", lambda tmp: tmp.write_text(json.dumps(_jsonable(record), indent=2)))
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, Path):
        return str(x)
    return x


def read_run(run_dir: str | Path, *, config: str | None = None) -> tuple[dict, dict]:
    """Check a run folder and load it.

    Parameters
    ----------
    run_dir : path
    config : str, optional
        Expected preset name; a run from another config is refused. The
        stored settings must also equal the current preset of that name.

    Returns
    -------
    record : dict
        ``run.json``.
    arrays : dict of ndarray
        ``candidates.npz``.

    Raises
    ------
    RunFolderError
        With the reason: missing ``run.json`` (incomplete run), a missing or
        changed file, or a config mismatch.
    """
    d = Path(run_dir)
    if not d.is_dir():
        raise RunFolderError(f"{d}: not a folder")
    rj = d / "run.json"
    if not rj.is_file():
        raise RunFolderError(f"{d}: incomplete run (no run.json; the run did not finish)")
    try:
        record = json.loads(rj.read_text())
    except json.JSONDecodeError as exc:
        raise RunFolderError(f"{rj}: not valid JSON ({exc})") from exc
    if record.get("status") != "complete":
        raise RunFolderError(f"{rj}: status is {record.get('status')!r}, not 'complete'")
    for name in RUN_FILES:
        p = d / name
        if not p.is_file():
            raise RunFolderError(f"{d}: incomplete run ({name} is missing)")
        want = record.get("files", {}).get(name)
        if want is None or _sha256(p) != want:
            raise RunFolderError(f"{p}: changed since the run wrote it (SHA-256 differs from run.json)")
    name = record.get("config", {}).get("name")
    if config is not None:
        if name != config:
            raise RunFolderError(f"{d}: run used config {name!r}, not {config!r}")
        if config in PIPELINE_PRESETS and PIPELINE_PRESETS[config].to_dict() != record["config"]:
            raise RunFolderError(f"{d}: run's {config!r} settings differ from the current preset {config!r}")
    with np.load(d / "candidates.npz") as z:
        arrays = {k: z[k] for k in z.files}
    return record, arrays
