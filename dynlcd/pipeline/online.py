"""The seed 001 detector frame by frame: :class:`OnlineDetector` (every stage of frame t before frame t + 1).

A frame's retrieval never waits for later frames: frame ``t`` is extracted,
weighted (the suppressor's step), described with fixed NetVLAD centres,
retrieved against frames ``< t - exclusion`` and verified as it arrives. With
the same centres this is the batch :meth:`LoopPipeline.run`, one row at a
time (tested). The camera and BEV paths of a frame can run on two threads,
each with one torch intra-op thread (``parallel=True``).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from dynlcd.pipeline.features import FrameFeatures, SequenceFeatures

__all__ = ["OnlineDetector", "StreamStep", "STAGES"]

#: Stages timed per frame (seconds): BEV rasterisation + ALIKE, camera branch, suppression, NetVLAD,
#: retrieval, rotated BEV copies (made when the frame is verified) and geometric + temporal verification.
STAGES = ("bev", "camera", "suppress", "netvlad", "retrieve", "rotations", "verify")


@dataclass
class StreamStep:
    """One frame's result as soon as it is processed.

    Attributes
    ----------
    frame : int
        Index in the stream (from 0).
    best : int
        Final loop candidate (``-1``: none).
    score : float
    closure : dict or None
        The verified, temporally consistent closure (as in ``RunResult.closures``).
    seconds : dict
        Wall-clock seconds of this frame per stage of ``STAGES``.
    """

    frame: int
    best: int
    score: float
    closure: dict | None
    seconds: dict = field(default_factory=dict)


class OnlineDetector:
    """Seed 001's detector over a stream of frames.

    Parameters
    ----------
    pipeline : LoopPipeline
        Extractor and settings (its ``config`` unless ``config`` is given).
    netvlad : NetVLADLayer
        Fixed centres (a vocabulary fitted or trained beforehand); an online
        detector cannot fit them on frames it has not seen.
    calib : dict, optional
        Camera projections for the image branch.
    config : PipelineConfig, mapping or str, optional
        Must be causal; its extraction settings must be the pipeline's.
    parallel : bool
        Run a frame's camera encoder on a second thread while the BEV path
        runs, each path with one torch intra-op thread (two cores); the
        features are the serial ones.
    """

    def __init__(self, pipeline, netvlad, *, calib: dict | None = None, config=None, parallel: bool = False):
        from dynlcd.bev import BevConfig
        from dynlcd.dynamics import DynamicSuppressor, SuppressorConfig

        cfg = pipeline.resolve(config)
        if not cfg.causal:
            raise ValueError("config.causal: an online detector searches earlier frames only; got causal=False")
        if netvlad is None:
            raise ValueError("netvlad: an online detector needs fixed NetVLAD centres (fit or load a layer first)")
        for name in SequenceFeatures.EXTRACTION_FIELDS:
            if getattr(cfg, name) != getattr(pipeline.config, name):
                raise ValueError(f"config.{name}: the pipeline extracts with {getattr(pipeline.config, name)!r}, "
                                 f"the stream asks for {getattr(cfg, name)!r}")
        self.pipe, self.cfg, self.calib, self.parallel = pipeline, cfg, calib, bool(parallel)
        self.layer = netvlad.with_weighting(cfg.weighting)
        self.sup = None
        if cfg.variant != "none":
            bev = pipeline.bev_config if cfg.bev == pipeline.config.bev else BevConfig.preset(cfg.bev)
            self.sup = DynamicSuppressor(SuppressorConfig.preset(cfg.suppressor, variant=cfg.variant), bev=bev)
        angles = pipeline._angles(cfg)
        self.feats = SequenceFeatures([], angles=angles, poses_lidar=np.zeros((0, 4, 4)),
                                      extraction={k: getattr(cfg, k) for k in SequenceFeatures.EXTRACTION_FIELDS})
        self._poses: list[np.ndarray] = []
        self._desc = np.zeros((0, self.layer.output_dim), np.float32)
        self._rows: list[dict | None] = []
        self._sims: list[tuple[np.ndarray, np.ndarray]] = []
        self._history: list[tuple[int, np.ndarray]] = []
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self._pool = ThreadPoolExecutor(max_workers=1) if self.parallel else None

    def __len__(self) -> int:
        return len(self.feats)

    def close(self) -> None:
        """Stop the camera thread (if any)."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------
    def _features(self, frame) -> tuple[FrameFeatures, np.ndarray, dict]:
        """Frame features and BEV image, with the camera encoder overlapped when parallel."""
        pipe = self.pipe
        sec: dict[str, float] = {}
        t0 = time.perf_counter()
        fut = None
        if self._pool is not None:
            cam_in = pipe._camera_input(frame, self.calib)
            ex = pipe.extractor
            if cam_in is not None and hasattr(ex, "_encoded"):
                from dynlcd.features.base import check_image

                img = check_image(cam_in[1], "image", channels=3)
                warm = ex._encoded if getattr(ex, "head", "dense") == "sparse" else ex._dense
                fut = self._pool.submit(_one_thread, warm, img)
        ff, bev_img = _timed_frame_features(pipe, frame, self.calib, sec, fut)
        sec["total_features"] = time.perf_counter() - t0
        return ff, bev_img, sec

    def step(self, frame, pose_lidar: np.ndarray) -> StreamStep:
        """Process the next frame.

        Parameters
        ----------
        frame : dynlcd.datasets.base.Frame
            Needs ``.scan``; ``.image_2`` / ``.image_0`` are used when present.
        pose_lidar : ndarray, shape (4, 4)
            Its LiDAR → world pose (odometry).

        Returns
        -------
        StreamStep
        """
        if not self.parallel:
            return self._step(frame, pose_lidar)
        import torch

        n = torch.get_num_threads()
        torch.set_num_threads(1)  # one intra-op thread per path (the camera thread sets its own)
        try:
            return self._step(frame, pose_lidar)
        finally:
            torch.set_num_threads(n)

    def _step(self, frame, pose_lidar) -> StreamStep:
        cfg, pipe = self.cfg, self.pipe
        T = np.asarray(pose_lidar, float)
        if T.shape != (4, 4):
            raise ValueError(f"pose_lidar: expected shape (4, 4), got {T.shape}")
        t = len(self.feats)
        ff, bev_img, sec = self._features(frame)
        s = {"bev": sec["bev"], "camera": sec["camera"]}
        self.feats.frames.append(ff)
        self._poses.append(T)
        self.feats.poses_lidar = np.stack(self._poses)
        t0 = time.perf_counter()
        w: np.ndarray = np.ones(len(ff))
        if self.sup is not None and len(ff):
            w = np.asarray(self.sup.step(ff.pix, ff.desc, ff.img_desc, ff.valid, T).w, float)
        s["suppress"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        g = np.zeros((1, self.layer.output_dim), np.float32)
        if len(ff):
            g[0] = self.layer.describe(ff.desc, w)
        self._desc = np.vstack([self._desc, g])
        s["netvlad"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        from dynlcd.retrieval import search

        c = search(self._desc, k=cfg.k, exclusion=cfg.exclusion, causal=True, queries=np.array([t]))
        self._sims.append((c.indices[0], c.scores[0]))
        s["retrieve"] = time.perf_counter() - t0
        # the query's BEV image, for rotations made only if it reaches verification
        top = c.indices[0, :cfg.verify_top]
        if cfg.rotations > 1 and (top >= 0).any():
            # the rotated copies this frame's verification uses (made here so that they are timed apart)
            t0 = time.perf_counter()
            if cfg.rotation_search == "all":
                self.feats.rotated[t] = [ff] + [pipe._rotated_features(bev_img, a) for a in pipe._angles(cfg)[1:]]
            elif cfg.rotation_search == "lazy":
                self.feats.bev_images[t] = bev_img
                pipe._query_feats(self.feats, t, cfg)
            else:
                self.feats.bev_images[t] = bev_img
                for a in sorted({pipe._odometry_angle(self.feats.poses_lidar, t, int(j), cfg) for j in top[top >= 0]}):
                    pipe._query_feats_at(self.feats, t, a, cfg)
            s["rotations"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        row = pipe._verify_query(self.feats, t, top, c.scores[0, :cfg.verify_top], cfg, self._history)
        s["verify"] = time.perf_counter() - t0
        # the BEV image is not needed once the frame is verified (later frames never query it)
        self.feats.bev_images.pop(t, None)
        self.feats.rotated.pop(t, None)
        self.feats.pairs.clear()  # every cached check is this frame's
        for key in [key for key in self.feats.rotated_at if key[0] == t]:
            del self.feats.rotated_at[key]
        self._rows.append(row)
        s = {k: s.get(k, 0.0) for k in STAGES}
        for k, v in s.items():
            self.seconds[k] += v
        if row is None:
            return StreamStep(t, -1, -np.inf, None, s)
        return StreamStep(t, row["best"], row["score"], row["closure"], s)

    def result(self):
        """Everything so far as a :class:`RunResult` (the batch run's layout)."""
        from dynlcd.pipeline.detector import RunResult
        from dynlcd.retrieval import Candidates

        cfg = self.cfg
        Q, V = len(self._rows), cfg.verify_top
        idx = np.stack([i for i, _ in self._sims]) if Q else np.zeros((0, cfg.k), np.int64)
        sc = np.stack([s for _, s in self._sims]) if Q else np.zeros((0, cfg.k))
        cands = Candidates(idx, sc, np.arange(Q))
        res = RunResult.from_rows(cands, self._rows, V, descriptors=self._desc.copy())
        res.stage_seconds = dict(self.seconds)
        return res


def _one_thread(fn, *args):
    """``fn(*args)`` with one torch intra-op thread in this (worker) thread."""
    import torch

    torch.set_num_threads(1)
    return fn(*args)


def _timed_frame_features(pipe, frame, calib, sec: dict, camera_future):
    """:meth:`LoopPipeline.frame_features` with the BEV and camera parts timed into ``sec``.

    With ``camera_future`` (the camera encoder running on another thread) the
    camera time is the wait for it plus the head at the points.
    """
    t0 = time.perf_counter()
    ex = pipe.extractor
    calls = {"camera": 0.0}
    real = ex.describe_at

    def describe_at(image, points):
        t1 = time.perf_counter()
        if camera_future is not None:
            camera_future.result()
        out = real(image, points)
        calls["camera"] += time.perf_counter() - t1
        return out

    ex.describe_at = describe_at
    try:
        out = pipe.frame_features(frame, calib)
        if camera_future is not None:
            camera_future.result()  # no point projected: still wait for the thread
    finally:
        del ex.describe_at
    total = time.perf_counter() - t0
    sec["camera"] = calls["camera"]
    sec["bev"] = total - calls["camera"]
    return out
