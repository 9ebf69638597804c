"""Helpers that run one sequence several ways (suppression variants, a baseline's candidates)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from dynlcd.pipeline.config import PipelineConfig
from dynlcd.pipeline.detector import LoopPipeline
from dynlcd.pipeline.features import FrameFeatures, SequenceFeatures
from dynlcd.retrieval import Candidates

__all__ = ["candidates_metrics", "run_variants", "variant_descriptors"]


def candidates_metrics(cands: Candidates, truth, *, k: int = 100) -> dict:
    """Metrics of a plain retrieval output (a baseline): best candidate and its score per query.

    Same protocol as :meth:`~dynlcd.pipeline.detector.RunResult.metrics`: AP, F1max, recall at 100 %
    precision from the first column, ``recall_at_top_k`` over the first k.
    """
    from dynlcd.metrics import evaluate

    best, score = cands.best
    return evaluate(best, score, cands.indices, truth, k=k, queries=cands.queries)


def run_variants(pipe: LoopPipeline, dataset, variants=("none", "cross-path", "persistence", "fused"), *,
                 poses_lidar: np.ndarray | None = None, feats: SequenceFeatures | None = None,
                 config: PipelineConfig | Mapping | str | None = None) -> dict:
    """Run several suppression variants on one sequence, sharing features and geometric checks.

    ``dataset`` may be a :class:`~dynlcd.pipeline.features.SequenceFeatures` (then ``feats`` is not needed).

    Returns
    -------
    dict of str to RunResult
    """
    if feats is None:
        feats = dataset if isinstance(dataset, SequenceFeatures) else pipe.extract(dataset)
    return {v: pipe.run(dataset, poses_lidar=poses_lidar, feats=feats, variant=v, config=config) for v in variants}


def variant_descriptors(pipe: LoopPipeline, feats: list[FrameFeatures], poses_lidar: np.ndarray,
                        variants=("none", "cross-path", "persistence", "fused")) -> dict:
    """Global descriptors ``(F, K*D)`` of each suppression variant (stages 2–3 only).

    Pass one to :meth:`~dynlcd.pipeline.detector.LoopPipeline.run` as ``descriptors=`` to compare
    verification settings without recomputing the suppression.
    """
    return {v: pipe.describe(feats, pipe.suppress(feats, poses_lidar, v)) for v in variants}
