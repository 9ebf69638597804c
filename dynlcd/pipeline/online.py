"""The seed 001 detector frame by frame: :class:`OnlineDetector` (every stage of frame t before frame t + 1).

A frame's retrieval never waits for later frames: frame ``t`` is extracted,
weighted (the suppressor's step), described with fixed NetVLAD centres,
retrieved against frames ``< t - exclusion`` and verified as it arrives. With
the same centres this is the batch :meth:`LoopPipeline.run`, one row at a
time (tested): both call the same public per-frame methods of
:class:`LoopPipeline` (``frame_features``, ``camera_input``,
``rotated_features``, ``query_rotations``, ``query_rotation_at``,
``odometry_angle``, ``verify_query``), and nothing private of it. The camera and BEV paths of a frame can run on two threads,
each with one torch intra-op thread (``parallel=True``), and the next frame's
features can be made on a worker thread while this frame is verified
(``pipelined=True``: a bounded queue of one frame; every result is the serial
one, only earlier).
"""

from __future__ import annotations

import time
from concurrent.futures import Future, ThreadPoolExecutor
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
        Wall-clock seconds of this frame per stage of ``STAGES`` (measured in
        the thread that did the stage).
    cpu : dict
        CPU seconds per stage of ``STAGES`` (``time.thread_time`` of the
        thread(s) that did it; the camera includes its encoder thread).
    wait : float
        Wall seconds ``OnlineDetector.step`` waited for this frame's
        features made ahead (``pipelined=True``; 0 otherwise).
    """

    frame: int
    best: int
    score: float
    closure: dict | None
    seconds: dict = field(default_factory=dict)
    cpu: dict = field(default_factory=dict)
    wait: float = 0.0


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
    pipelined : bool
        Make the next frame's features (BEV and camera paths) on a worker
        thread with one torch intra-op thread while this frame is suppressed,
        retrieved and verified on the calling thread (also one torch thread):
        ``step(frame, pose, next_frame=...)``. At most one frame is made
        ahead; the features, and so every result, are the serial ones.
    """

    def __init__(self, pipeline, netvlad, *, calib: dict | None = None, config=None, parallel: bool = False,
                 pipelined: bool = False):
        from dynlcd.bev import BevConfig
        from dynlcd.dynamics import DynamicSuppressor, SuppressorConfig

        cfg = pipeline.resolve(config)
        if not cfg.causal:
            raise ValueError("config.causal: an online detector searches earlier frames only; got causal=False")
        if netvlad is None:
            raise ValueError("netvlad: an online detector needs fixed NetVLAD centres (fit or load a layer first)")
        from dynlcd.netvlad import check_layer_for

        check_layer_for(netvlad, pipeline.extractor)  # before the first frame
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
        angles = pipeline.rotation_angles(cfg)
        self.feats = SequenceFeatures([], angles=angles, poses_lidar=np.zeros((0, 4, 4)),
                                      extraction={k: getattr(cfg, k) for k in SequenceFeatures.EXTRACTION_FIELDS})
        self._poses: list[np.ndarray] = []
        self._desc = np.zeros((0, self.layer.output_dim), np.float32)
        self._rows: list[dict | None] = []
        self._sims: list[tuple[np.ndarray, np.ndarray]] = []
        self._history: list[tuple[int, np.ndarray]] = []
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self._pool = ThreadPoolExecutor(max_workers=1) if self.parallel else None
        self.pipelined = bool(pipelined)
        self._ahead = ThreadPoolExecutor(max_workers=1) if self.pipelined else None
        self._pending: tuple[object, Future] | None = None

    def __len__(self) -> int:
        return len(self.feats)

    @property
    def n_closures(self) -> int:
        """Verified, temporally consistent closures so far."""
        return sum(r is not None and r["closure"] is not None for r in self._rows)

    def close(self) -> None:
        """Stop the camera and feature threads (if any); a frame made ahead and never stepped is dropped."""
        if self._ahead is not None:
            self._ahead.shutdown()
            self._ahead = None
            self._pending = None
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------
    def _features(self, frame) -> tuple[FrameFeatures, np.ndarray, dict, dict]:
        """Frame features, BEV image, wall and CPU seconds of ``bev``/``camera`` (camera overlapped when parallel)."""
        pipe = self.pipe
        sec: dict[str, float] = {}
        cpu: dict[str, float] = {}
        fut = None
        if self._pool is not None:
            cam_in = pipe.camera_input(frame, self.calib)
            ex = pipe.extractor
            if cam_in is not None and callable(getattr(ex, "prefetch", None)):
                # the network for this image on the worker thread, while the BEV stage runs here
                fut = self._pool.submit(_one_thread, ex.prefetch, cam_in[1])
        ff, bev_img = _timed_frame_features(pipe, frame, self.calib, sec, cpu, fut)
        return ff, bev_img, sec, cpu

    def _features_ahead(self, frame):
        """``_features`` on the worker thread, with one torch intra-op thread there (a callable is read there first)."""
        return _one_thread(lambda: self._features(frame() if callable(frame) else frame))[0]

    def step(self, frame, pose_lidar: np.ndarray, next_frame=None) -> StreamStep:
        """Process the next frame.

        Parameters
        ----------
        frame : dynlcd.datasets.base.Frame
            Needs ``.scan``; ``.image_2`` / ``.image_0`` are used when present.
        pose_lidar : ndarray, shape (4, 4)
            Its LiDAR → world pose (odometry).
        next_frame : Frame or callable, optional
            With ``pipelined=True``: the frame the next call will get; its
            features are started on the worker thread as soon as this frame's
            are ready. The next call must pass this same object as ``frame``.
            A callable (no arguments) returning the frame is called on the
            worker thread, so reading it from disk is made ahead too.

        Returns
        -------
        StreamStep
        """
        if next_frame is not None and self._ahead is None:
            raise ValueError("next_frame: features are made ahead only by a detector made with pipelined=True")
        if self._pending is not None and self._pending[0] is not frame:
            raise ValueError("frame: not the next_frame given to the previous step (frames are made ahead in order)")
        from dynlcd._threads import policy

        with policy():  # the thread policy's counts on every path (the worker threads enter it too)
            return self._step(frame, pose_lidar, next_frame)

    def _step(self, frame, pose_lidar, next_frame=None) -> StreamStep:
        cfg, pipe = self.cfg, self.pipe
        T = np.asarray(pose_lidar, float)
        if T.shape != (4, 4):
            raise ValueError(f"pose_lidar: expected shape (4, 4), got {T.shape}")
        t = len(self.feats)
        wait = 0.0
        if self._pending is not None:  # made ahead (step checked that it is this frame)
            t0 = time.perf_counter()
            fut = self._pending[1]
            self._pending = None
            ff, bev_img, sec, cpu = fut.result()
            wait = time.perf_counter() - t0
        else:
            ff, bev_img, sec, cpu = self._features(frame)
        if next_frame is not None:
            assert self._ahead is not None  # checked in step
            self._pending = (next_frame, self._ahead.submit(self._features_ahead, next_frame))
        s = {"bev": sec["bev"], "camera": sec["camera"]}
        c = {"bev": cpu["bev"], "camera": cpu["camera"]}
        self.feats.frames.append(ff)
        self._poses.append(T)
        self.feats.poses_lidar = np.stack(self._poses)
        clock = _Clock(s, c)
        w: np.ndarray = np.ones(len(ff))
        if self.sup is not None and len(ff):
            w = np.asarray(self.sup.step(ff.pix, ff.desc, ff.img_desc, ff.valid, T).w, float)
        clock.lap("suppress")
        g = np.zeros((1, self.layer.output_dim), np.float32)
        if len(ff):
            g[0] = self.layer.describe(ff.desc, w)
        self._desc = np.vstack([self._desc, g])
        clock.lap("netvlad")
        from dynlcd.retrieval import search

        cands = search(self._desc, k=cfg.k, exclusion=cfg.exclusion, causal=True, queries=np.array([t]))
        self._sims.append((cands.indices[0], cands.scores[0]))
        clock.lap("retrieve")
        # the query's BEV image, for rotations made only if it reaches verification
        top = cands.indices[0, :cfg.verify_top]
        if cfg.rotations > 1 and (top >= 0).any():
            # the rotated copies this frame's verification uses (made here so that they are timed apart)
            if cfg.rotation_search == "all":
                self.feats.rotated[t] = [ff] + [pipe.rotated_features(bev_img, a) for a in pipe.rotation_angles(cfg)[1:]]
            elif cfg.rotation_search == "lazy":
                self.feats.bev_images[t] = bev_img
                pipe.query_rotations(self.feats, t, cfg)
            else:
                self.feats.bev_images[t] = bev_img
                for a in sorted({pipe.odometry_angle(self.feats.poses_lidar, t, int(j), cfg) for j in top[top >= 0]}):
                    pipe.query_rotation_at(self.feats, t, a, cfg)
            clock.lap("rotations")
        row = pipe.verify_query(self.feats, t, top, cands.scores[0, :cfg.verify_top], cfg, self._history)
        clock.lap("verify")
        # the BEV image is not needed once the frame is verified (later frames never query it)
        self.feats.bev_images.pop(t, None)
        self.feats.rotated.pop(t, None)
        self.feats.pairs.clear()  # every cached check is this frame's
        for key in [key for key in self.feats.rotated_at if key[0] == t]:
            del self.feats.rotated_at[key]
        self._rows.append(row)
        s = {k: s.get(k, 0.0) for k in STAGES}
        c = {k: c.get(k, 0.0) for k in STAGES}
        for k, v in s.items():
            self.seconds[k] += v
        if row is None:
            return StreamStep(t, -1, -np.inf, None, s, c, wait)
        return StreamStep(t, row["best"], row["score"], row["closure"], s, c, wait)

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


class _Clock:
    """Wall (``perf_counter``) and this thread's CPU (``thread_time``) seconds between laps, into two dicts."""

    def __init__(self, wall: dict, cpu: dict):
        self.wall, self.cpu = wall, cpu
        self.t, self.c = time.perf_counter(), time.thread_time()

    def lap(self, name: str) -> None:
        t, c = time.perf_counter(), time.thread_time()
        self.wall[name] = self.wall.get(name, 0.0) + t - self.t
        self.cpu[name] = self.cpu.get(name, 0.0) + c - self.c
        self.t, self.c = t, c


def _one_thread(fn, *args):
    """``(fn(*args), CPU seconds of this thread)`` under the thread policy in this (worker) thread."""
    from dynlcd._threads import policy

    with policy():
        c0 = time.thread_time()
        out = fn(*args)
        return out, time.thread_time() - c0


def _timed_frame_features(pipe, frame, calib, sec: dict, cpu: dict, camera_future):
    """:meth:`LoopPipeline.frame_features` with the BEV and camera parts timed into ``sec`` (wall) and ``cpu``.

    With ``camera_future`` (the camera encoder running on another thread) the
    camera's wall time is the wait for it plus the head at the points, and
    its CPU time that thread's plus the head's. The extractor's
    ``describe_at`` is wrapped on the instance for the call, so two threads
    must not run this with one extractor at once (one feature thread does).
    """
    t0, c0 = time.perf_counter(), time.thread_time()
    ex = pipe.extractor
    calls = {"camera": 0.0, "camera_cpu": 0.0}
    real = ex.describe_at

    def describe_at(image, points):
        t1, c1 = time.perf_counter(), time.thread_time()
        if camera_future is not None:
            camera_future.result()
        out = real(image, points)
        calls["camera"] += time.perf_counter() - t1
        calls["camera_cpu"] += time.thread_time() - c1
        return out

    ex.describe_at = describe_at
    try:
        out = pipe.frame_features(frame, calib)
        cam_thread = camera_future.result()[1] if camera_future is not None else 0.0  # none projected: still wait
    finally:
        del ex.describe_at
    total, total_cpu = time.perf_counter() - t0, time.thread_time() - c0
    sec["camera"] = calls["camera"]
    sec["bev"] = total - calls["camera"]
    cpu["camera"] = calls["camera_cpu"] + cam_thread
    cpu["bev"] = total_cpu - calls["camera_cpu"]
    return out
