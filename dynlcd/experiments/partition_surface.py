"""Seed 004: the partition heuristic as a grid x window surface, on validation and test.

Every fixed-partition setting (grid size x descriptor window) and every
salient-point setting (SURF Hessian threshold, OpenCV's units) runs through
the RTAB-Map-style detector on

- the real corridor (VPR-Bench, Milford 2013): the reference traversal is
  mapped, the query traversal localised against it (RTAB-Map's localisation
  mode); validation = query frames ``0 .. val_frames - 1``, test = the rest
  (every query has a true match, so both parts hold loops);
- the synthetic corridor (optional, a KITTI-layout folder made by
  ``data_synth``): one sequence in SLAM mode, truth from the poses; the
  frames alternate between validation and test in blocks of
  ``block_frames``, so both parts hold loops of the second lap.

:func:`choose` applies :func:`dynlcd.features.grid.partition_search`'s rule
to the validation rows (at least ``min_true_loops`` accepted true loops, then
the best ``key``). Each row keeps the test part's per-frame outcome, so
:mod:`dynlcd.experiments.table1` can compute precision at matched recall.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from dynlcd import cache
from dynlcd.experiments._base import Table, cached, data_inputs, resolve_conf

__all__ = ["Conf", "confs", "main", "choose", "grid_configs", "inputs", "load_corridor", "load_synthetic"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Conf:
    """Settings of the surface experiment.

    Attributes
    ----------
    data_root : str, optional
        Real-data folder (default :func:`dynlcd.paths.data_root`); without the
        corridor the real rows are skipped.
    corridor_truth : str
        VPR-Bench ground truth, relative to ``data_root`` (parsed, never unpickled).
    counts : tuple of int
        Square grids tried (partitions per side).
    cells : tuple of int
        Pixel-sized square partitions tried (the other reading of "20 x 20").
    coverages : tuple of float
        Descriptor windows tried: the SURF window (20 s) over the cell's shorter side.
    surf_thresholds : tuple of float
        Salient-point settings tried (Hessian threshold, OpenCV's units; 100 is
        OpenCV's default, 500 RTAB-Map's with at most 500 features).
    val_frames : int
        Real corridor: query frames ``0 .. val_frames - 1`` validate.
    synthetic : str, optional
        KITTI-layout folder of a synthetic corridor sequence (``00``); None skips it.
    synth_scale : float
        Resize factor of the synthetic images.
    synth_radius, synth_min_gap : float
        Synthetic truth: within ``radius`` metres, more than ``min_gap`` frames apart.
    block_frames : int
        Synthetic corridor: validation / test blocks of this many frames.
    min_true_loops : int
        Accepted true loops a setting needs on validation to be ranked.
    key : str
        Validation metric the choice maximises.
    detector : tuple of (str, value)
        Overrides of :class:`dynlcd.bayes_filter.RtabmapConfig` (default: RTAB-Map's rules).
    """

    data_root: str | None = None
    corridor_truth: str = "corridor/ground_truth_new.npy"
    counts: tuple = (4, 6, 8, 10, 14, 20)
    cells: tuple = (20,)
    coverages: tuple = (1.0, 2.0, 3.0)
    surf_thresholds: tuple = (100.0, 500.0)
    val_frames: int = 55
    synthetic: str | None = None
    synth_scale: float = 0.5
    synth_radius: float = 4.0
    synth_min_gap: float = 50
    block_frames: int = 25
    min_true_loops: int = 3
    key: str = "average_precision"
    detector: tuple = field(default=())


confs = {
    "smoke": Conf(counts=(4, 8), cells=(), coverages=(1.0, 2.0), surf_thresholds=(100.0,)),
    "full": Conf(counts=(4, 8, 20), cells=(20,), coverages=(1.0, 2.0, 3.0)),
}


def grid_configs(conf: Conf):
    """The fixed-partition candidates: every grid (counts, then pixel cells) x every window."""
    from dynlcd.features.grid import GridConfig

    grids = [GridConfig(rows=r, cols=r) for r in conf.counts] + [GridConfig(cell=(c, c)) for c in conf.cells]
    return [replace(g, coverage=float(cv)) for g in grids for cv in conf.coverages]


def _extractors(conf: Conf, shape):
    """(method, setting label, extractor) for every candidate that fits ``shape``."""
    from dynlcd.features.grid import GridSurf, setting_label
    from dynlcd.features.surf import Surf

    out: list[tuple[str, str, Any]] = []
    for t in conf.surf_thresholds:
        ex = Surf("rtabmap") if t == 500.0 else Surf(hessian_threshold=float(t))
        out.append(("salient", f"SURF {t:g}" + (" (RTAB-Map, <= 500)" if t == 500.0 else ""), ex))
    for g in grid_configs(conf):
        try:
            g.counts(shape)
        except ValueError:
            continue
        out.append(("fixed", setting_label(g), GridSurf(g)))
    return out


def load_corridor(conf: Conf):
    """(reference images, query images, truth) of the real corridor, or None."""
    from dynlcd import paths
    from dynlcd.datasets.vprbench import VprBench

    root = paths.data_root(conf.data_root)
    if root is None or not (root / "corridor").is_dir():
        return None
    tp = Path(conf.corridor_truth)
    c = VprBench(root / "corridor", ground_truth=tp if tp.is_absolute() else root / tp, gray=True)
    ref = [c.ref.image(i) for i in range(len(c.ref))]
    qry = [c.query.image(i) for i in range(len(c.query))]
    return ref, qry, c.truth


def load_synthetic(conf: Conf):
    """(images, truth) of the synthetic corridor sequence, or None."""
    if conf.synthetic is None:
        return None
    import cv2

    from dynlcd.datasets import KittiOdometry
    from dynlcd.groundtruth import loop_pairs

    root = Path(conf.synthetic).expanduser()
    if not root.is_dir():
        raise ValueError(f"synthetic: expected a KITTI-layout folder, got {str(root)!r} (not a folder)")
    seq = KittiOdometry(root, "00")
    imgs = [cv2.resize(np.asarray(seq[i].image_0), None, fx=conf.synth_scale, fy=conf.synth_scale, interpolation=cv2.INTER_AREA)
            for i in range(len(seq))]
    truth = loop_pairs(seq.poses, radius=conf.synth_radius, min_gap=conf.synth_min_gap, causal=True)
    return imgs, truth


def _row(res, truth, frames, **info):
    e = res.evaluate(truth, frames)
    s, c, h = res.outcome(truth, frames)
    return dict(info, tp=e["tp"], n_accepted=e["n_accepted"], precision=e["precision"],
                recall=e["recall"], average_precision=e["average_precision"],
                recall_at_full_precision=e["recall_at_full_precision"], n_frames=e["n_frames"],
                n_loops=e["n_loops"], scores=s, correct=c, has_loop=h)


def inputs(conf: Conf) -> list:
    """What the surface reads, resolved (its cache keys' inputs): the corridor, its truth file, the synthetic folder."""
    truth = Path(conf.corridor_truth)
    return [*data_inputs(conf.data_root, "corridor"), *(data_inputs(conf.data_root, str(truth)) if not truth.is_absolute()
                                                       else [truth]), conf.synthetic]


def _data(conf: Conf):
    """Both datasets of ``conf``, loaded once per process and inputs (every setting of a sweep reads them)."""
    return cache.memo("partition_surface_data", conf, lambda: (load_corridor(conf), load_synthetic(conf)),
                      inputs=inputs(conf), maxsize=2)


def _jobs(conf: Conf) -> list[tuple[str, int]]:
    """One job per (dataset, setting): the points of the surface."""
    corridor, synth = _data(conf)
    jobs: list[tuple[str, int]] = []
    if corridor is not None:
        jobs += [("real corridor", k) for k in range(len(_extractors(conf, corridor[0][0].shape)))]
    if synth is not None:
        jobs += [("synthetic corridor", k) for k in range(len(_extractors(conf, synth[0][0].shape)))]
    return jobs


def _setting(job: tuple[str, int], *, conf: Conf, progress: bool = False) -> list[dict]:
    """The validation and test rows of one setting on one dataset."""
    from dynlcd.bayes_filter import RtabmapConfig, RtabmapDetector

    dataset, k = job
    # no time budget: RTAB-Map's 700 ms moves locations to LTM by wall-clock time, so a cached row would
    # depend on how busy the machine was (the replay galleries run without one for the same reason)
    det_cfg = RtabmapConfig(**{"time_budget_ms": None, **dict(conf.detector)})
    if det_cfg.time_budget_ms:
        raise ValueError(f"detector: time_budget_ms={det_cfg.time_budget_ms} makes the surface depend on the "
                         "machine's speed; expected None")
    corridor, synth = _data(conf)
    rows = []
    if dataset == "real corridor":
        ref, qry, truth = corridor
        method, label, ex = _extractors(conf, ref[0].shape)[k]
        det = RtabmapDetector(ex.dim, det_cfg)
        det.run(ref, extractor=ex)
        res = det.run(qry, extractor=ex, localize=True)
        n_desc = float(np.mean([len(ex.extract(im)) for im in ref[::10]]))
        splits = (("val", np.arange(conf.val_frames)), ("test", np.arange(conf.val_frames, len(qry))))
    else:
        imgs, truth = synth
        method, label, ex = _extractors(conf, imgs[0].shape)[k]
        res = RtabmapDetector(ex.dim, det_cfg).run(imgs, extractor=ex, progress=progress)
        n_desc = float(np.mean([len(ex.extract(im)) for im in imgs[::20]]))
        idx = np.arange(len(imgs))
        block = (idx // conf.block_frames) % 2
        splits = (("val", idx[block == 0]), ("test", idx[block == 1]))
    for split, frames in splits:
        rows.append(_row(res, truth, frames, dataset=dataset, method=method, setting=label,
                         coverage=getattr(getattr(ex, "config", None), "coverage", float("nan")),
                         split=split, descriptors=n_desc))
    log.info("surface: %s %s done", dataset, label)
    return rows


def _cached_setting(job: tuple[str, int], *, conf: Conf, extra: list, cache_dir, use_cache: bool,
                    progress: bool = False) -> list[dict]:
    """:func:`_setting` cached per point, so an interrupted surface resumes where it stopped."""
    return cached("seed004_partition_surface_points", conf, lambda: _setting(job, conf=conf, progress=progress),
                  inputs=inputs(conf), cache_dir=cache_dir, use_cache=use_cache, extra=[*extra, list(job)])


def main(conf: Conf | str = "smoke", *, cache_dir: str | os.PathLike | None = None, progress: bool = False,
         use_cache: bool = True, client=None, **overrides) -> Table:
    """Run every setting on every dataset; one row per (dataset, setting, split).

    Each (dataset, setting) is one job, cached on its own; with a Dask
    ``client`` (:func:`dynlcd.parallel.client`) the jobs run as tasks, with
    the same rows in the same order as the serial run.

    Returns
    -------
    Table
        Columns ``dataset``, ``method`` ("salient" / "fixed"), ``setting``,
        ``coverage``, ``split`` ("val" / "test"), ``tp``, ``n_accepted``,
        ``precision``, ``recall``, ``average_precision``,
        ``recall_at_full_precision``, ``n_frames``, ``n_loops``,
        ``descriptors`` (per image), and the per-frame ``scores``,
        ``correct``, ``has_loop`` of that split.
    """
    conf = resolve_conf(conf, confs, **overrides)
    from dynlcd import paths

    if conf.synthetic is not None and not Path(conf.synthetic).expanduser().is_dir():
        raise ValueError(f"synthetic: expected a KITTI-layout folder, got {conf.synthetic!r} (not a folder)")
    if conf.min_true_loops < 1 or conf.val_frames < 1 or conf.block_frames < 1:
        raise ValueError(f"min_true_loops, val_frames, block_frames: expected >= 1, got "
                         f"{conf.min_true_loops}, {conf.val_frames}, {conf.block_frames}")

    root = paths.data_root(conf.data_root)
    extra = [str(root) if root is not None else None]
    from dynlcd.parallel import map_ordered

    parts = map_ordered(_cached_setting, _jobs(conf), client=client, progress=progress and client is not None,
                        desc="surface", shared=dict(conf=conf, extra=extra, cache_dir=cache_dir,
                                                    use_cache=use_cache, progress=progress and client is None))
    return Table(_revive(r) for part in parts for r in part)


_FLOATS = ("precision", "recall", "average_precision", "recall_at_full_precision", "coverage", "descriptors")


def _revive(row: dict) -> dict:
    """Numbers back from the JSON cache ("nan" strings, lists)."""
    r = dict(row)
    for k in _FLOATS:
        if k in r:
            r[k] = float(r[k])
    r["scores"] = np.asarray(r["scores"], dtype=np.float64)
    r["correct"] = np.asarray(r["correct"], dtype=bool)
    r["has_loop"] = np.asarray(r["has_loop"], dtype=bool)
    return r


def choose(rows: Table, dataset: str, method: str, *, key: str = "average_precision",
           min_true_loops: int = 3) -> dict | None:
    """The validation row the heuristic picks for one dataset and method, or None (no signal).

    Ranked as :func:`dynlcd.features.grid.partition_search` ranks: only rows
    with ``tp >= min_true_loops`` on validation, by ``key``, then recall at
    100 % precision, then fewer descriptors.
    """
    cand = [r for r in rows if r["dataset"] == dataset and r["method"] == method and r["split"] == "val"]

    def num(v):
        v = float(v) if v is not None else float("nan")
        return v if np.isfinite(v) else -np.inf

    ok = [r for r in cand if r["tp"] >= min_true_loops]
    if not ok:
        return None
    return max(ok, key=lambda r: (num(r[key]), num(r["recall_at_full_precision"]), -r["descriptors"]))
