"""The seed 001 detector: :class:`~dynlcd.pipeline.detector.LoopPipeline` (stages 1–5) and its :class:`~dynlcd.pipeline.detector.RunResult`."""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from dynlcd._threads import computes
from dynlcd.pipeline.config import PipelineConfig
from dynlcd.pipeline.features import (
    FrameFeatures,
    PairCheck,
    SequenceFeatures,
    _rotate_image,
    verify_pair,
)
from dynlcd.retrieval import Candidates

__all__ = ["RunResult", "LoopPipeline"]

log = logging.getLogger(__name__)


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

    @classmethod
    def from_rows(cls, cands, rows: list[dict | None], verify_top: int, **kw) -> RunResult:
        """A result from per-query verification rows (``None``: a query with no candidate checked)."""
        Q, V = len(rows), verify_top
        ranked = np.full((Q, V), -1, np.int64)
        tiers = np.full((Q, V), -1, np.int8)
        trans = np.full((Q, V), np.nan)
        inl = np.zeros((Q, V), np.int64)
        best = np.full(Q, -1, np.int64)
        score = np.full(Q, -np.inf)
        closures: list[dict] = []
        for r, row in enumerate(rows):
            if row is None:
                continue
            n = len(row["ranked"])
            ranked[r, :n], tiers[r, :n], trans[r, :n], inl[r, :n] = row["ranked"], row["tiers"], row["trans"], row["inliers"]
            best[r], score[r] = row["best"], row["score"]
            if row["closure"] is not None:
                closures.append(row["closure"])
        return cls(cands, ranked, tiers, trans, inl, best, score, closures, **kw)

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
    :class:`~dynlcd.pipeline.features.SequenceFeatures` that :meth:`extract` returns, so one pipeline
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
                kw = {"top_k": self.config.top_k, "weights": weights, "head": self.config.alike_head}
            elif weights is not None:
                raise ValueError(f"weights: the {self.config.extractor!r} extractor of config {self.config.name!r} "
                                 "reads no weights; drop them or choose a config with ALIKE features")
            else:
                kw = {"max_keypoints": self.config.top_k}
            extractor = get_extractor(self.config.extractor, **kw)
        self.extractor = extractor
        self.bev_config = BevConfig.preset(self.config.bev)
        if netvlad is not None:
            from dynlcd.netvlad import check_layer_for

            check_layer_for(netvlad, extractor)  # a wrong vocabulary fails here, not after every frame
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
            ``None``: ``config``; a :class:`~dynlcd.pipeline.config.PipelineConfig`: used as is; a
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
    def rotation_angles(cfg: PipelineConfig) -> np.ndarray:
        """Query BEV rotations (degrees) of ``cfg``: ``(cfg.rotations,)`` float64, from 0 in equal steps."""
        return np.arange(cfg.rotations) * (360.0 / cfg.rotations)

    @property
    def angles(self) -> np.ndarray:
        """Query BEV rotations (degrees) of ``config``."""
        return self.rotation_angles(self.config)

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

    @computes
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
        valid: np.ndarray = np.zeros(n, bool)
        cam_in = self.camera_input(frame, calib) if n else None
        if cam_in is not None and calib is not None:
            cam, image, shape = cam_in
            al = align_to_camera(bev, calib[f"P{cam}"], calib["Tr"], shape, bev_xy=pix)
            valid = np.asarray(al.valid, bool)
            if valid.any():
                uv = al.uv[valid].astype(np.float32)
                if image.shape[:2] != shape:  # pixel centres of the resized image
                    s = np.array([image.shape[1] / shape[1], image.shape[0] / shape[0]], np.float32)
                    uv = (uv + 0.5) * s - 0.5
                img_desc[valid] = self.extractor.describe_at(image, uv)
        return FrameFeatures(xy, pix, desc.astype(np.float32), img_desc.astype(np.float32), valid), bev.image

    def camera_input(self, frame, calib: dict | None):
        """``(camera, image at config.camera_scale, recorded (H, W))`` of the image branch, or None.

        The first of ``config.camera`` and the other camera that has an image and a projection.
        """
        from dynlcd.pipeline.config import CAMERA_SCALES

        for cam in (self.config.camera, 2 if self.config.camera == 0 else 0):
            image = getattr(frame, f"image_{cam}", None)
            if image is None or calib is None or f"P{cam}" not in calib:
                continue
            shape = tuple(image.shape[:2])
            scale = CAMERA_SCALES[self.config.camera_scale]
            if scale != 1.0:
                import cv2

                size = (max(1, int(round(shape[1] * scale))), max(1, int(round(shape[0] * scale))))
                image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
            return cam, image, shape
        return None

    # -- stage 1 ----------------------------------------------------------
    @computes
    def extract(self, dataset, frames: np.ndarray | None = None, *, rotated: bool = True, client=None,
                batch: int = 64) -> SequenceFeatures:
        """Stage 1 over a dataset (``len``, ``ds[i]``, ``.calib``, optional ``.poses_lidar``).

        Parameters
        ----------
        dataset
        frames : ndarray (F,) of int, optional
            Dataset indices to use (re-indexed from 0 in the result).
        rotated : bool
            Also extract the rotated query copies; ``False`` skips them
            (training sequences are never queried, so they need none).
        client : distributed.Client, optional
            Extract frames as Dask tasks (:func:`dynlcd.parallel.client`);
            the pipeline and the dataset are sent to the workers once, and the
            frames come back in order. The features equal the serial ones when
            every process uses the same number of torch threads.
        batch : int
            Frames submitted at a time with a client (bounds memory).

        Returns
        -------
        SequenceFeatures
            Frame features, rotated query features and this sequence's caches.
        """
        from dynlcd.parallel import map_ordered

        cfg = self.config
        idx = np.arange(len(dataset)) if frames is None else np.asarray(frames, dtype=np.int64)
        calib = getattr(dataset, "calib", None)
        poses = getattr(dataset, "poses_lidar", None)
        if poses is not None:
            poses = np.asarray(poses, float)[idx]
        angles = self.rotation_angles(cfg)
        out = SequenceFeatures([], angles=angles, poses_lidar=poses,
                               extraction={k: getattr(cfg, k) for k in SequenceFeatures.EXTRACTION_FIELDS})
        # rotated copies of frames that will be queries with candidates (causal: only after the exclusion);
        # with an on-demand rotation search their BEV images are kept instead
        query = [rotated and cfg.rotations > 1 and (not cfg.causal or n > cfg.exclusion) for n in range(len(idx))]
        eager = cfg.rotation_search == "all"
        jobs = [(int(i), q and eager, q and not eager) for i, q in zip(idx, query, strict=True)]
        done = map_ordered(_extract_job, jobs, client=client, progress=self.progress, desc="features", unit="frame",
                           batch=batch if client is not None else None,
                           shared={"pipe": self, "dataset": dataset, "calib": calib})
        for n, (ff, rot, bev_img) in enumerate(done):
            out.frames.append(ff)
            if rot is not None:
                out.rotated[n] = rot
            if bev_img is not None:
                out.bev_images[n] = bev_img
        return out

    @computes
    def query_features(self, frame, calib: dict | None = None) -> tuple[FrameFeatures, np.ndarray, list[FrameFeatures]]:
        """A frame's features, its BEV image, and its features at every rotation of :attr:`angles`.

        The list's first element is the unrotated features; the others come
        from the BEV image rotated about its centre, positions mapped back to
        the unrotated frame. This is what :func:`~dynlcd.pipeline.features.verify_pair` takes as the query.
        """
        f, bev = self.frame_features(frame, calib)
        return f, bev, [f] + [self.rotated_features(bev, a) for a in self.angles[1:]]

    def rotated_features(self, bev_img, degrees) -> FrameFeatures:
        """BEV-only features of a BEV image rotated by ``degrees`` (no camera part: zero image descriptors)."""
        xy, pix, desc = self._bev_features(bev_img, degrees)
        z = np.zeros_like(desc)
        return FrameFeatures(xy, pix, desc, z, np.zeros(len(xy), bool))

    # -- stage 2 ----------------------------------------------------------
    @computes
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
        out: list[np.ndarray] = []
        for f, T in zip(feats, poses, strict=True):
            if len(f) == 0:
                out.append(np.ones(0))
                continue
            res = sup.step(f.pix, f.desc, f.img_desc, f.valid, T)
            out.append(np.asarray(res.w, float))
        return out

    # -- stage 3 ----------------------------------------------------------
    @computes
    def fit_vocabulary(self, feats: Sequence[FrameFeatures], *, config: PipelineConfig | Mapping | str | None = None):
        """Fit NetVLAD centres by k-means on up to ``vocab_frames`` evenly spaced frames.

        The layer becomes this pipeline's ``netvlad`` (an explicit choice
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

    def kmeans_layer(self, feats: Sequence[FrameFeatures], seed: int):
        """A NetVLAD layer (this config's K and reading) with k-means centres on ``vocab_frames`` of ``feats``.

        The starting point of :func:`dynlcd.pipeline.train_netvlad`; not cached (see the run's own vocabulary).
        """
        return _kmeans_layer(feats, self.config, seed)

    @computes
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
            Layer to use (default ``netvlad``; when neither is set, the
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
    @computes
    def retrieve(self, descriptors: np.ndarray, *, config: PipelineConfig | Mapping | str | None = None) -> Candidates:
        """Causal top-k cosine retrieval with the exclusion window."""
        from dynlcd.retrieval import search

        cfg = self.resolve(config)
        return search(descriptors, k=cfg.k, exclusion=cfg.exclusion, causal=cfg.causal)

    # -- stage 5 ----------------------------------------------------------
    def query_rotations(self, feats: SequenceFeatures, q: int, cfg: PipelineConfig | None = None) -> list[FrameFeatures]:
        """Frame ``q``'s query features (every rotation) from the features given.

        Made now from the kept BEV image when the features have none yet
        (``rotation_search`` ``"lazy"``), and kept with the features.
        """
        cfg = self.config if cfg is None else cfg
        if cfg.rotations > 1 and q not in feats.rotated and q in feats.bev_images:
            img = feats.bev_images[q]
            feats.rotated[q] = [feats[q]] + [self.rotated_features(img, a) for a in self.rotation_angles(cfg)[1:]]
        return feats.query(q, cfg)

    def query_rotation_at(self, feats: SequenceFeatures, q: int, degrees: float, cfg: PipelineConfig) -> FrameFeatures:
        """Frame ``q``'s features from its BEV image rotated by ``degrees`` (made once, kept with the features)."""
        if degrees == 0.0 or cfg.rotations == 1:
            return feats[q]
        if q in feats.rotated:
            return feats.rotated[q][int(np.argmin(np.abs(self.rotation_angles(cfg) - degrees)))]
        key = (q, float(degrees))
        if key not in feats.rotated_at:
            if q not in feats.bev_images:
                raise RuntimeError(f"frame {q}: neither rotated features nor its BEV image were kept")
            feats.rotated_at[key] = self.rotated_features(feats.bev_images[q], degrees)
        return feats.rotated_at[key]

    def odometry_angle(self, poses: np.ndarray, q: int, j: int, cfg: PipelineConfig) -> float:
        """The rotation of the grid nearest to the odometry's yaw of frame ``q`` relative to ``j`` (degrees).

        Rotating the query's BEV image by the relative yaw ``R_j^T R_q`` makes
        it look like the candidate's (pixel ``(col, row)`` = sensor ``(-y, -x)``,
        so the image's counter-clockwise rotation is the sensor's).
        """
        R = poses[j, :3, :3].T @ poses[q, :3, :3]
        yaw = np.degrees(np.arctan2(R[1, 0], R[0, 0])) % 360.0
        grid = self.rotation_angles(cfg)
        d = np.abs((grid - yaw + 180.0) % 360.0 - 180.0)
        return float(grid[int(np.argmin(d))])

    @computes
    def verify(self, feats: Sequence[FrameFeatures], cands: Candidates, *,
               config: PipelineConfig | Mapping | str | None = None, client=None, batch: int = 128) -> RunResult:
        """Geometric + temporal verification of the top ``verify_top`` candidates of every query.

        Two steps: the geometric checks (RANSAC over the query's rotations
        against each candidate), which depend on the features only and run
        per query, as Dask tasks with a client; then the decisions (temporal
        consistency, ranking, score) in query order in this process, each
        reading the checks made. Both paths run the same code on the same
        inputs, so their results are equal.

        Parameters
        ----------
        feats : SequenceFeatures
            From :meth:`extract` (its rotated query features and pair cache are
            used); a plain list works for ``rotations == 1`` (no cache kept).
        cands : Candidates
        config : optional
            Per-call settings (:meth:`resolve`).
        client : distributed.Client, optional
            Run the geometric checks as Dask tasks (:func:`dynlcd.parallel.client`);
            each task gets only the query's and its candidates' features.
        batch : int
            Queries submitted at a time with a client (bounds memory).
        """
        cfg = self.resolve(config)
        sf = SequenceFeatures.from_frames(feats)
        sf.check(cfg)
        Q, V = len(cands), cfg.verify_top
        self._check_queries(sf, cands, cfg, client=client, batch=batch)
        history: list[tuple[int, np.ndarray]] = []
        rows = [self.verify_query(sf, int(cands.queries[r]), cands.indices[r, :V], cands.scores[r, :V], cfg, history)
                for r in range(Q)]
        return RunResult.from_rows(cands, rows, V)

    @staticmethod
    def uses_odometry(sf: SequenceFeatures, cfg: PipelineConfig) -> bool:
        """Whether ``cfg``'s rotation search reads the odometry of ``sf`` (odometry search, several rotations, poses)."""
        return cfg.rotation_search == "odometry" and cfg.rotations > 1 and sf.poses_lidar is not None

    def pair_keys(self, sf: SequenceFeatures, q: int, top: np.ndarray, cfg: PipelineConfig) -> list[tuple]:
        """Cache keys of ``sf.pairs`` for query ``q`` against each of ``top`` (valid indices only)."""
        # a check depends on every RANSAC setting but the acceptance rule, applied in verify_query
        rk = (replace(cfg.ransac, min_inliers=0, min_inlier_ratio=0.0), cfg.rotations, cfg.seed) + (
            ("odometry",) if self.uses_odometry(sf, cfg) else ())
        return [(q, int(j), rk) for j in top]

    def _check_query(self, sf: SequenceFeatures, q: int, top: np.ndarray, cfg: PipelineConfig) -> list[PairCheck]:
        """The geometric checks of query ``q`` against each of ``top`` (valid indices), made once, kept in ``sf.pairs``."""
        odometry = self.uses_odometry(sf, cfg)
        keys = self.pair_keys(sf, q, top, cfg)
        if any(key not in sf.pairs for key in keys):
            angles = self.rotation_angles(cfg)
            qf = None if odometry else self.query_rotations(sf, q, cfg)
            for key in keys:
                if key in sf.pairs:
                    continue
                j = key[1]
                if odometry:
                    assert sf.poses_lidar is not None  # checked by uses_odometry
                    a = self.odometry_angle(sf.poses_lidar, q, j, cfg)
                    sf.pairs[key] = verify_pair([self.query_rotation_at(sf, q, a, cfg)], sf[j], cfg.ransac,
                                                angles=np.array([a]), seed=cfg.seed)
                else:
                    assert qf is not None
                    sf.pairs[key] = verify_pair(qf, sf[j], cfg.ransac, angles=angles, seed=cfg.seed)
        return [sf.pairs[key] for key in keys]

    def _check_queries(self, sf: SequenceFeatures, cands: Candidates, cfg: PipelineConfig, *, client=None,
                       batch: int = 128) -> None:
        """Make every query's missing geometric checks (``_check_query``) and keep them in ``sf``.

        Each query with a missing check is one job on a small view of ``sf``
        (the query's features, rotations, BEV image and its candidates'
        features, without the image-branch descriptors the checks do not
        read; :func:`_check_view`), run by :func:`dynlcd.parallel.map_ordered`:
        here without a client, as Dask tasks with one. What a job made (the
        checks, rotations made on demand) is merged back into ``sf``.
        """
        from dynlcd.parallel import map_ordered

        V = cfg.verify_top
        at: dict[int, dict] = {}  # single rotations made on demand, per frame
        for key, f in sf.rotated_at.items():
            at.setdefault(key[0], {})[key] = f
        jobs = []
        for r in range(len(cands)):
            q, top = int(cands.queries[r]), cands.indices[r, :V]
            top = top[top >= 0]
            keys = self.pair_keys(sf, q, top, cfg)
            if any(key not in sf.pairs for key in keys):
                jobs.append((q, top, _check_view(sf, q, top, cfg, keys, at.get(q, {}))))
        # the views (a few MB each with every rotation) go to the workers directly, not through the scheduler
        done = map_ordered(_check_job, jobs, client=client, progress=self.progress, desc="verify", unit="query",
                           batch=batch if client is not None else None, shared={"pipe": self, "cfg": cfg},
                           scatter=True)
        for pairs, rotated, rotated_at in done:
            sf.pairs.update(pairs)
            # a frame's rotations start with the frame itself: the full one, not the view's copy
            sf.rotated.update({q: [sf[q], *rot[1:]] for q, rot in rotated.items()})
            sf.rotated_at.update(rotated_at)

    def verify_query(self, sf: SequenceFeatures, q: int, top: np.ndarray, sims: np.ndarray, cfg: PipelineConfig,
                      history: list[tuple[int, np.ndarray]]) -> dict | None:
        """Verification of one query's top candidates (``-1`` = none); ``history`` is updated in place.

        The geometric checks come from ``_check_query`` (made here if
        not made yet); the decision (temporal consistency, ranking, score)
        reads them and the earlier queries' ``history``.

        Returns None without candidates, else the row of :class:`RunResult`:
        ``ranked``, ``tiers``, ``trans``, ``inliers`` (each ``(n,)``), ``best``,
        ``score`` and ``closure`` (a dict, or None).
        """
        from dynlcd.verify import TIER_CONSISTENT, rank_candidates, temporal_consistency

        ok = top >= 0
        if not ok.any():
            return None
        top = top[ok]
        sims = sims[ok]
        checks = self._check_query(sf, q, top, cfg)
        # the decision from the inlier counts, so a cached check serves any min_inliers
        ver = np.array([cfg.ransac.accepts(c.support if c.support is not None else c.n_inliers, c.n_matches)
                        for c in checks])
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
        b = int(order[0])
        sc = _query_score(int(t[b]), float(tn[b]) if ver[b] else np.inf, checks[b].n_inliers, float(sims[b]), cfg)
        closure = None
        if t[b] == TIER_CONSISTENT:
            c = checks[b]
            closure = dict(query=q, match=int(top[b]), dx=float(c.t[0]), dy=float(c.t[1]),
                           dyaw=float(c.angle), inliers=int(c.n_inliers), score=float(sc))
        return dict(ranked=top[order], tiers=t[order], trans=tn[order],
                    inliers=np.array([checks[o].n_inliers for o in order], np.int64),
                    best=int(top[b]), score=sc, closure=closure)

    # -- frame by frame ---------------------------------------------------
    def online(self, netvlad=None, *, calib: dict | None = None, config: PipelineConfig | Mapping | str | None = None,
               parallel: bool = False, pipelined: bool = False):
        """An :class:`dynlcd.pipeline.online.OnlineDetector` (fixed centres: ``netvlad`` or :attr:`netvlad`)."""
        from dynlcd.pipeline.online import OnlineDetector

        return OnlineDetector(self, netvlad if netvlad is not None else self.netvlad, calib=calib, config=config,
                              parallel=parallel, pipelined=pipelined)

    def stream(self, dataset, frames: np.ndarray | None = None, *, netvlad=None,
               config: PipelineConfig | Mapping | str | None = None, poses_lidar: np.ndarray | None = None,
               parallel: bool = False, pipelined: bool = False, detector=None):
        """Process a dataset's frames one at a time, yielding each frame's :class:`StreamStep` as it is done.

        Frame ``t`` is extracted, retrieved against frames ``< t - exclusion``
        and verified before frame ``t + 1`` is read. With the same NetVLAD
        centres the steps are the rows of :meth:`run`'s result.

        Parameters
        ----------
        dataset
            ``len``, ``ds[i]``, ``.calib``, ``.poses_lidar`` (or ``poses_lidar=``).
        frames : ndarray (F,) of int, optional
        netvlad : NetVLADLayer, optional
            Fixed centres (default :attr:`netvlad`; one is required).
        config : optional
            Per-call settings (:meth:`resolve`).
        poses_lidar : ndarray, shape (F, 4, 4), optional
            Odometry of the frames (default the dataset's).
        parallel : bool
            Camera and BEV paths on two threads (see :class:`OnlineDetector`).
        pipelined : bool
            Frame ``t + 1``'s features made on a worker thread while frame
            ``t`` is verified (see :class:`OnlineDetector`; the same steps).
        detector : OnlineDetector, optional
            Continue this detector (e.g. to read :meth:`OnlineDetector.result` afterwards).
        """
        idx = np.arange(len(dataset)) if frames is None else np.asarray(frames, dtype=np.int64)
        poses = getattr(dataset, "poses_lidar", None) if poses_lidar is None else poses_lidar
        if poses is None:
            raise ValueError("poses_lidar: the dataset has no poses; pass poses_lidar= (odometry)")
        poses = np.asarray(poses, float)
        if poses_lidar is None:
            poses = poses[idx]
        if poses.shape != (len(idx), 4, 4):
            raise ValueError(f"poses_lidar: expected shape ({len(idx)}, 4, 4), got {poses.shape}")
        det = detector if detector is not None else self.online(netvlad, calib=getattr(dataset, "calib", None),
                                                                config=config, parallel=parallel, pipelined=pipelined)
        ahead = det.pipelined
        bar = self._bar(range(len(idx)), len(idx), "stream")
        frame = dataset[int(idx[0])] if ahead and len(idx) else None
        for n in bar:
            # pipelined: frame n + 1 is read and extracted on the worker thread while frame n is verified
            nxt = functools.partial(dataset.__getitem__, int(idx[n + 1])) if ahead and n + 1 < len(idx) else None
            step = det.step(frame if ahead else dataset[int(idx[n])], poses[n], next_frame=nxt)
            frame = nxt
            if self.progress and step.closure is not None and hasattr(bar, "set_postfix"):
                bar.set_postfix(closures=det.n_closures)
            yield step

    def run_stream(self, dataset, frames: np.ndarray | None = None, **kw) -> RunResult:
        """:meth:`stream` to the end; the :class:`RunResult` (``stage_seconds``: per stage, summed over frames)."""
        det = self.online(kw.pop("netvlad", None), calib=getattr(dataset, "calib", None), config=kw.pop("config", None),
                          parallel=kw.pop("parallel", False), pipelined=kw.pop("pipelined", False))
        with det:
            for _ in self.stream(dataset, frames, detector=det, **kw):
                pass
            return det.result()

    # -- all stages -------------------------------------------------------
    @computes
    def run(self, data, *, config: PipelineConfig | Mapping | str | None = None,
            poses_lidar: np.ndarray | None = None, feats: Sequence[FrameFeatures] | None = None,
            variant: str | None = None, descriptors: np.ndarray | None = None, netvlad=None,
            client=None) -> RunResult:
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
            Layer for this run (default ``netvlad``).
        client : distributed.Client, optional
            Extract a dataset's frames (see :meth:`extract`) and make the
            geometric checks (see :meth:`verify`) as Dask tasks.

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
            feats = self.extract(data, client=client)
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
        res = self.verify(feats, cands, config=cfg, client=client)
        t["verify"] = time.perf_counter() - t0
        res.stage_seconds = t
        res.descriptors = g
        return res


def _extract_job(job: tuple[int, bool, bool], *, pipe: LoopPipeline, dataset, calib):
    """Stage 1 of one frame (a Dask task): its features, if asked its rotated copies, and if asked its BEV image."""
    i, rotate, keep_bev = job
    ff, bev_img = pipe.frame_features(dataset[i], calib)
    rot = [ff] + [pipe.rotated_features(bev_img, a) for a in pipe.angles[1:]] if rotate else None
    return ff, rot, (bev_img if keep_bev else None)


def _check_view(sf: SequenceFeatures, q: int, top: np.ndarray, cfg: PipelineConfig, keys: list[tuple],
                rotated_at: dict) -> SequenceFeatures:
    """What :meth:`LoopPipeline._check_query` reads for query ``q``: a :class:`SequenceFeatures` holding only it.

    ``frames`` is a dict of the query's and the candidates' features
    (indexed by frame number like the full list, and small to send to a
    worker; :func:`_geometry_only`); the query's rotations, BEV image and
    single rotations, the poses when the rotation comes from odometry, and
    the checks already made.
    """
    frames = {q: _geometry_only(sf[q]), **{int(j): _geometry_only(sf[int(j)]) for j in top}}
    odometry = cfg.rotation_search == "odometry" and cfg.rotations > 1
    return SequenceFeatures(
        frames,  # type: ignore[arg-type]  # indexed like the list; nothing else is read
        rotated={q: [_geometry_only(f) for f in sf.rotated[q]]} if q in sf.rotated else {}, angles=sf.angles,
        poses_lidar=sf.poses_lidar if odometry else None,
        pairs={k: sf.pairs[k] for k in keys if k in sf.pairs},
        bev_images={q: sf.bev_images[q]} if q in sf.bev_images else {}, rotated_at=dict(rotated_at))


def _geometry_only(f: FrameFeatures) -> FrameFeatures:
    """``f`` without its image-branch descriptors (a geometric check reads positions and BEV descriptors only)."""
    return FrameFeatures(f.xy, f.pix, f.desc, np.zeros((len(f), 0), np.float32), np.zeros(0, bool), f.weight)


def _check_job(job: tuple[int, np.ndarray, SequenceFeatures], *, pipe: LoopPipeline, cfg: PipelineConfig):
    """One query's geometric checks on its view (a Dask task): the new checks, rotations and single rotations."""
    q, top, view = job
    pairs, rotated, rotated_at = set(view.pairs), set(view.rotated), set(view.rotated_at)
    pipe._check_query(view, q, top, cfg)
    return ({k: v for k, v in view.pairs.items() if k not in pairs},
            {k: v for k, v in view.rotated.items() if k not in rotated},
            {k: v for k, v in view.rotated_at.items() if k not in rotated_at})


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
