"""Page 12: the metrics protocol on a retrieval example, and the two readings of "Recall@100".

A trajectory drives a loop one and a half times; each frame's similarity to
every frame more than 50 frames older falls off with distance, plus Gaussian
noise (perceptual aliasing). ``main`` scores the best candidate per query
with :mod:`dynlcd.metrics`: AP (and its relation to scikit-learn's), F1max,
recall at 100 % precision, recall@k of the ranking, and the same metrics
when only the queries with a loop are scored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import resolve_conf
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "retrieval_example", "NAME"]

NAME = "metric_readings"
#: Column headers of the tables.
LABELS = {"queries_scored": "queries scored", "average_precision": "AP", "f1_max": "F1max",
          "recall_at_full_precision": "recall at 100 % precision"}


@dataclass(frozen=True)
class Conf:
    """Settings of page 12.

    Attributes
    ----------
    frames : int
        Frames of the example trajectory.
    noise : float
        Standard deviation of the similarity noise.
    k_max : int
        Largest k of recall@k (the "top 100" reading).
    seed : int
    """

    frames: int = 1500
    noise: float = 0.25
    k_max: int = 100
    seed: int = 0


confs = Presets("metric_readings experiment", {"smoke": Conf(frames=1000), "full": Conf(frames=3000)})


def retrieval_example(frames: int = 1500, noise: float = 0.25, k_max: int = 100, seed: int = 0):
    """The example: truth, queries, the top-``k_max`` ranking and the per-query metric inputs.

    Returns
    -------
    truth : LoopTruth
    queries : ndarray (Q,) int
    ranked : ndarray (Q, k_max) int
    scores, correct, has_loop : ndarray (Q,)
    """
    from dynlcd import metrics
    from dynlcd.groundtruth import loop_pairs

    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1.5, frames)
    xy = np.c_[120 * np.cos(2 * np.pi * t), 70 * np.sin(2 * np.pi * t)] + rng.normal(scale=0.7, size=(frames, 2))
    truth = loop_pairs(xy, radius=4.0, min_gap=50)
    dist = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    sim = np.exp(-dist / 10.0) + rng.normal(scale=noise, size=dist.shape)
    idx = np.arange(frames)
    sim[~(idx[:, None] - idx[None, :] > 50)] = -np.inf         # causal: only frames more than 50 older
    queries = np.flatnonzero(idx > 50)                           # queries that have any candidate at all
    ranked = np.argsort(-sim[queries], axis=1, kind="stable")[:, :k_max]
    best = ranked[:, 0]
    scores, correct, has_loop = metrics.per_query(best, sim[queries, best], truth, queries=queries)
    return truth, queries, ranked, scores, correct, has_loop


def _compute(conf: Conf, keep: bool):
    from sklearn.metrics import auc, average_precision_score

    from dynlcd import metrics

    truth, queries, ranked, scores, correct, has_loop = retrieval_example(conf.frames, conf.noise, conf.k_max, conf.seed)
    curve = metrics.pr_curve(scores, correct, has_loop)
    ap = metrics.average_precision(scores, correct, has_loop)
    f1, f1_t = metrics.f1_max(scores, correct, has_loop, return_threshold=True)
    r100p, r100p_t = metrics.recall_at_full_precision(scores, correct, has_loop, return_threshold=True)
    ks = np.unique(np.r_[1, 2, 5, 10, 20, 50, conf.k_max])
    rk = [float(metrics.recall_at_top_k(ranked, truth, k, queries=queries)) for k in ks]
    sk = average_precision_score(correct, scores) * correct.sum() / has_loop.sum()
    rows = [("average precision (step-wise)", ap),
            ("scikit-learn AP × reachable recall", sk),
            ("trapezoidal AUC of the same curve", auc(curve.recall, curve.precision)),
            (f"F1max (threshold {f1_t:.3f})", f1),
            (f"recall at 100 % precision (threshold {r100p_t:.3f})", r100p),
            ("recall@1", rk[0]),
            (f"recall@{conf.k_max}", rk[-1]),
            ("reachable recall (best candidate correct / loop queries)", correct.sum() / has_loop.sum())]
    only = has_loop
    subsets = [dict(queries_scored=n, **{k: d[k] for k in ("average_precision", "f1_max", "recall_at_full_precision")})
               for n, d in (("all queries", metrics.summary(scores, correct, has_loop)),
                            ("only queries with a loop", metrics.summary(scores[only], correct[only], has_loop[only])))]
    out = dict(n_queries=len(queries), n_loops=int(has_loop.sum()), n_correct=int(correct.sum()),
               convention=truth.convention, rows=[dict(metric=n, value=float(v)) for n, v in rows],
               ks=ks.tolist(), recall_at_k=rk, recall_at_full_precision=float(r100p),
               threshold_full_precision=float(r100p_t), subsets=subsets)
    figs = dict(curve=curve, scores=scores, correct=correct, has_loop=has_loop) if keep else {}
    return out, figs


def main(conf: Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         figures: bool = False) -> dict:
    """Run page 12's example.

    Returns
    -------
    dict
        ``rows`` (metric, value), ``ks`` / ``recall_at_k``, ``recall_at_full_precision``,
        ``subsets`` (all queries vs only loop queries); ``figures`` with ``figures=True``.
    """
    conf = resolve_conf(conf, confs)
    return run_page(NAME, conf, lambda keep: _compute(conf, keep), cache_dir=cache_dir, use_cache=use_cache,
                    figures=figures, inputs=[])
