"""The seed 001 loop-closure pipeline, end to end, on one sequence.

Stages (each a method, so experiments can share the expensive ones):

1. :meth:`~dynlcd.pipeline.detector.LoopPipeline.extract` — per frame: LiDAR scan → BEV image
   (:mod:`dynlcd.bev`), local features on the BEV image, the same features'
   descriptors in the camera image at their projections (when the frame has
   an image and calibration). Shared by every suppression variant.
2. :meth:`~dynlcd.pipeline.detector.LoopPipeline.suppress` — soft weights ``w = 1 - q`` per feature from
   :class:`dynlcd.dynamics.DynamicSuppressor` (variant ``none`` gives w = 1).
3. :meth:`~dynlcd.pipeline.detector.LoopPipeline.describe` — NetVLAD global descriptors of the weighted
   local descriptors (:mod:`dynlcd.netvlad`).
4. :meth:`~dynlcd.pipeline.detector.LoopPipeline.retrieve` — cosine top-k, causal, with the temporal
   exclusion window (:mod:`dynlcd.retrieval`).
5. :meth:`~dynlcd.pipeline.detector.LoopPipeline.verify` — 2-D rigid RANSAC on matched BEV keypoints
   (metric sensor coordinates, so the translation is in metres), temporal
   consistency and the "time-consistency-first, geometry-dominated" ranking
   (:mod:`dynlcd.verify`).

:meth:`~dynlcd.pipeline.detector.LoopPipeline.run` chains them; :func:`~dynlcd.runs.write_run` / :func:`~dynlcd.runs.read_run`
store a run folder (what ``dynlcd run`` writes and ``dynlcd eval`` reads).
:meth:`LoopPipeline.stream` / :class:`OnlineDetector` run the same stages
frame by frame (fixed NetVLAD centres), for real time.

The pipeline keeps no per-sequence state: :meth:`~dynlcd.pipeline.detector.LoopPipeline.extract`
returns a :class:`~dynlcd.pipeline.features.SequenceFeatures` value that carries the rotated query
features and the caches of that sequence (geometric checks, self-fitted
vocabulary), and every stage takes per-call ``config=`` overrides::

    pipe = LoopPipeline("town")
    feats = pipe.extract(dataset)
    base = pipe.run(feats, variant="none")
    strict = pipe.run(feats, config={"ransac": RansacConfig(min_inliers=40)})
"""

from __future__ import annotations

from dynlcd.metrics import paired_bootstrap
from dynlcd.pipeline.ablation import candidates_metrics, run_variants, variant_descriptors
from dynlcd.pipeline.config import PIPELINE_PRESETS, PipelineConfig
from dynlcd.pipeline.detector import LoopPipeline, RunResult
from dynlcd.pipeline.features import FrameFeatures, PairCheck, SequenceFeatures, verify_pair
from dynlcd.pipeline.online import OnlineDetector, StreamStep
from dynlcd.pipeline.training import train_netvlad
from dynlcd.runs import RUN_FILES, RunFolderError, read_run, write_run

__all__ = [
    "PipelineConfig",
    "PIPELINE_PRESETS",
    "FrameFeatures",
    "SequenceFeatures",
    "PairCheck",
    "RunResult",
    "LoopPipeline",
    "OnlineDetector",
    "StreamStep",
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
