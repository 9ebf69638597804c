"""Issue 17's accuracy check: the seed-001 detector's book preset vs its real-time preset on the same data.

Both presets share everything but the speed choices (camera scale, ALIKE
head, rotation search): the same frames, the same k-means NetVLAD centres
(fitted on the training town's BEV descriptors, which the speed choices do
not change), the same RANSAC and temporal settings. Reported per test town:
AP, F1max, verified closures (correct / all, Wilson interval), the paired
bootstrap of the AP difference over queries and the median seconds per frame
of the stream. ``dynlcd`` does not import ``data_synth``: the caller passes
the rendered towns' roots (KITTI layout).
"""

from __future__ import annotations

import logging
import statistics
from dataclasses import dataclass

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import Table, resolve_conf

__all__ = ["Conf", "confs", "main", "NAME"]

NAME = "realtime"
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Conf:
    """Settings of the comparison.

    Attributes
    ----------
    base, fast : str
        ``dynlcd.pipeline.PIPELINE_PRESETS`` names (the book's, the real-time one).
    radius, min_gap : float, int
        Ground truth: poses within ``radius`` m, more than ``min_gap`` frames apart (causal).
    n_boot : int
        Paired bootstrap resamples.
    seed : int
    weights : str or None
        ALIKE weights (file or folder; None: ``$DYNLCD_ALIKE_WEIGHTS``).
    """

    base: str = "town"
    fast: str = "town-realtime"
    radius: float = 4.0
    min_gap: int = 50
    n_boot: int = 1000
    seed: int = 0
    weights: str | None = None


confs = Presets("realtime experiment", {"smoke": Conf(n_boot=200), "full": Conf()})


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """:func:`dynlcd.metrics.wilson_interval` at normal quantile ``z``."""
    from dynlcd import metrics

    return metrics.wilson_interval(k, n, metrics.z_to_level(z))


def main(conf: Conf | str = "smoke", *, train_root, test_roots, progress: bool = False, **overrides) -> Table:
    """Run both presets on every test town.

    Parameters
    ----------
    conf : Conf or str
    train_root : path
        KITTI-layout root of the training town (its frames fit the NetVLAD centres).
    test_roots : sequence of path
        KITTI-layout roots of the test towns (sequence ``00`` each).
    progress : bool

    Returns
    -------
    Table
        One row per (town, preset): ``town``, ``preset``, ``queries`` (loop
        queries), ``ap``, ``f1_max``, ``closures``, ``correct``,
        ``precision_low``/``high``, ``ap_diff``/``low``/``high`` (fast - base,
        paired bootstrap), ``s_per_frame`` (median, stream), ``camera_scale``,
        ``alike_head``, ``rotation_search``.
    """
    from dynlcd.datasets.kitti import KittiOdometry
    from dynlcd.groundtruth import loop_pairs
    from dynlcd.metrics import paired_bootstrap
    from dynlcd.pipeline import LoopPipeline, PipelineConfig

    conf = resolve_conf(conf, confs, **overrides)
    cfgs = [PipelineConfig.preset(conf.base), PipelineConfig.preset(conf.fast)]
    pipes = [LoopPipeline(c, weights=conf.weights, progress=progress) for c in cfgs]
    train = KittiOdometry(train_root, 0, modalities=("velodyne", "image_2"))
    vocab = pipes[0].fit_vocabulary(pipes[0].extract(train, rotated=False))
    rows = []
    for root in test_roots:
        ds = KittiOdometry(root, 0, modalities=("velodyne", "image_2"))
        if ds.poses is None:
            raise ValueError(f"{root}: no poses (needed for the ground truth)")
        truth = loop_pairs(ds.poses, radius=conf.radius, min_gap=conf.min_gap, causal=True)
        runs, secs = [], []
        for pipe in pipes:
            det = pipe.online(vocab, calib=ds.calib)
            per_frame = []
            with det:
                for step in pipe.stream(ds, detector=det):
                    per_frame.append(sum(step.seconds.values()))
                runs.append(det.result())
            secs.append(statistics.median(per_frame))
        boot = paired_bootstrap(runs[0], runs[1], truth, n_boot=conf.n_boot, seed=conf.seed)
        pos = ds.poses[:, :3, 3]
        for cfg, res, s in zip(cfgs, runs, secs, strict=True):
            m = res.metrics(truth, k=min(100, cfg.k))
            ok = sum(np.linalg.norm(pos[c["query"]] - pos[c["match"]]) <= conf.radius for c in res.closures)
            lo, hi = _wilson(int(ok), len(res.closures))
            fast = cfg is cfgs[1]
            rows.append(dict(town=str(root), preset=cfg.name, queries=int(truth.n_loop_queries),
                             ap=float(m["average_precision"]), f1_max=float(m["f1_max"]), closures=len(res.closures),
                             correct=int(ok), precision_low=lo, precision_high=hi,
                             ap_diff=float(boot["diff"]) if fast else 0.0,
                             ap_diff_low=float(boot["low"]) if fast else 0.0,
                             ap_diff_high=float(boot["high"]) if fast else 0.0,
                             s_per_frame=float(s), camera_scale=cfg.camera_scale, alike_head=cfg.alike_head,
                             rotation_search=cfg.rotation_search))
            log.info("%s %s: AP %.3f, %d/%d closures", root, cfg.name, m["average_precision"], ok, len(res.closures))
    return Table(rows)
