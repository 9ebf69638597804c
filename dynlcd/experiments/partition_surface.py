"""Seed 004: every partition setting and every salient setting run once through the RTAB-Map-style detector.

Each fixed-partition setting (grid size x descriptor window) and each
salient-point setting (SURF Hessian threshold, OpenCV's units) runs, with
the detector preset ``detector`` (:data:`dynlcd.rtabmap.PRESETS`), on

- the real corridor (VPR-Bench, Milford 2013): the reference traversal is
  mapped, the query traversal localised against it (RTAB-Map's localisation
  mode); every query is evaluated;
- the synthetic corridor, a ``data_synth`` "corridor" sequence (rendered
  here from ``synth_frames``, ``synth_step``, ``synth_seed``, or read from the
  folder ``synthetic``): one sequence in SLAM mode, truth from the poses;
  every frame is evaluated.

One job per (dataset, setting), cached on its own. A row keeps the per-frame
outcome of every evaluated frame (score, correct, has a loop, accepted, bad
signature), so any split of the frames can be scored afterwards
(:mod:`dynlcd.experiments.place_cv`, :mod:`dynlcd.experiments.table1`).
:func:`places` gives, per dataset, what the folds need: the places each
evaluated frame touches and the chance that a random hypothesis is right.

"20 x 20" is read as the paper reads it: a grid of 20 x 20 partitions (its
Sec. 3.4 calls "4 x 4, 8 x 8" partitioning schemes). ``cells`` (partitions of
a size in pixels, the other reading) stays available and is off by default.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dynlcd import cache
from dynlcd._presets import Presets
from dynlcd.experiments._base import Table, cached, data_inputs, resolve_conf

__all__ = ["Conf", "confs", "main", "extractors", "grid_configs", "inputs", "load_corridor", "load_synthetic", "places",
           "DATASETS"]

log = logging.getLogger(__name__)

#: Dataset names of the rows.
DATASETS = ("real corridor", "synthetic corridor")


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
        Square grids tried (partitions per side; the paper's reading of "20 x 20").
    cells : tuple of int
        Pixel-sized square partitions tried (the other reading; none by default).
    coverages : tuple of float
        Descriptor windows tried: the SURF window (20 s) over the cell's shorter side.
    surf_thresholds : tuple of float
        Salient-point settings tried (Hessian threshold, OpenCV's units; 100 is
        OpenCV's default, 500 RTAB-Map's ``SURF/HessianThreshold``, which runs
        with RTAB-Map's SURF: 2 octave layers, at most 500 keypoints).
    synth_frames : int
        Frames of the synthetic corridor rendered by ``data_synth`` (0: none).
    synth_step, synth_seed : float, int
        Metres between its frames; its seed.
    synthetic : str, optional
        A KITTI-layout folder of a synthetic corridor sequence (``00``) to use
        instead of rendering one.
    synth_scale : float
        Resize factor of the synthetic images.
    synth_radius, synth_min_gap : float
        Synthetic truth: within ``radius`` metres, more than ``min_gap`` frames apart.
    detector : str
        Preset of :data:`dynlcd.rtabmap.PRESETS` (``"rtabmap"``: RTAB-Map's defaults).
    """

    data_root: str | None = None
    corridor_truth: str = "corridor/ground_truth_new.npy"
    counts: tuple = (4, 6, 8, 10, 14, 20)
    cells: tuple = ()
    coverages: tuple = (1.0, 2.0, 3.0)
    surf_thresholds: tuple = (100.0, 500.0)
    synth_frames: int = 260
    synth_step: float = 1.4
    synth_seed: int = 0
    synthetic: str | None = None
    synth_scale: float = 0.5
    synth_radius: float = 4.0
    synth_min_gap: float = 50
    detector: str = "rtabmap"


confs = Presets("partition_surface experiment", {
    "smoke": Conf(counts=(4, 8), coverages=(1.0, 2.0), surf_thresholds=(100.0,), synth_frames=130, synth_step=2.0),
    "full": Conf(counts=(4, 8, 20), coverages=(1.0, 2.0, 3.0)),
})


def grid_configs(conf: Conf):
    """The fixed-partition candidates: every grid (counts, then pixel cells) x every window."""
    from dataclasses import replace

    from dynlcd.features.grid import GridConfig

    grids = [GridConfig(rows=r, cols=r) for r in conf.counts] + [GridConfig(cell=(c, c)) for c in conf.cells]
    return [replace(g, coverage=float(cv)) for g in grids for cv in conf.coverages]


def extractors(conf: Conf, shape):
    """``(method, setting label, extractor)`` for every candidate of ``conf`` that fits an image of ``shape``.

    The surface's candidates in its order (SURF thresholds, then the grids);
    the Table I gallery rebuilds the chosen one from its label.
    """
    from dynlcd.features.grid import GridSurf, setting_label
    from dynlcd.features.surf import Surf

    out: list[tuple[str, str, Any]] = []
    for t in conf.surf_thresholds:
        ex = Surf("rtabmap") if t == 500.0 else Surf(hessian_threshold=float(t))
        out.append(("salient", f"SURF {t:g}" + (" (RTAB-Map's SURF)" if t == 500.0 else ""), ex))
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


def _synthetic_root(conf: Conf) -> Path | None:
    """The synthetic corridor's folder: ``synthetic``, or rendered by ``data_synth`` (cached by its config)."""
    if conf.synthetic is not None:
        root = Path(conf.synthetic).expanduser()
        if not root.is_dir():
            raise ValueError(f"synthetic: expected a KITTI-layout folder, got {str(root)!r} (not a folder)")
        return root
    if not conf.synth_frames:
        return None
    import data_synth

    cfg = data_synth.presets.get("corridor", seed=conf.synth_seed, frames=conf.synth_frames, step=conf.synth_step,
                                 write_lidar=False)
    return Path(data_synth.generate(cfg))


def load_synthetic(conf: Conf):
    """(images, truth, poses) of the synthetic corridor sequence, or None."""
    root = _synthetic_root(conf)
    if root is None:
        return None
    import cv2

    from dynlcd.datasets import KittiOdometry
    from dynlcd.groundtruth import loop_pairs

    seq = KittiOdometry(root, "00")
    imgs = [cv2.resize(np.asarray(seq[i].image_0), None, fx=conf.synth_scale, fy=conf.synth_scale,
                       interpolation=cv2.INTER_AREA) for i in range(len(seq))]
    truth = loop_pairs(seq.poses, radius=conf.synth_radius, min_gap=conf.synth_min_gap, causal=True)
    return imgs, truth, np.asarray(seq.poses)


def inputs(conf: Conf) -> list:
    """What the surface reads, resolved (its cache keys' inputs): the corridor, its truth file, the synthetic
    corridor's folder (rendered first when the conf describes one)."""
    truth = Path(conf.corridor_truth)
    return [*data_inputs(conf.data_root, "corridor"), *(data_inputs(conf.data_root, str(truth)) if not truth.is_absolute()
                                                       else [truth]), _synthetic_root(conf)]


def _data(conf: Conf):
    """Both datasets of ``conf``, loaded once per process and inputs (every setting of a sweep reads them)."""
    return cache.memo("partition_surface_data", conf, lambda: (load_corridor(conf), load_synthetic(conf)),
                      inputs=inputs(conf), maxsize=2)


def places(conf: Conf, stm_size: int = 10) -> dict:
    """Per dataset: the evaluated frames, the places each touches, the chance of a random hypothesis.

    Returns
    -------
    dict
        ``{dataset: dict(frames (F,), places (list of F frozensets), order (F,), chance (F,), n_map, describe)}``.
        Real corridor: a query's places are its true reference frames, its
        position along the route its index; its chance is the places' share of
        the map. Synthetic corridor: a frame's places are the frames within
        ``synth_radius`` of it (itself included), its position the earliest of
        them (so both laps of a place sort together); its chance is the share
        of true matches among the frames a search sees (more than
        ``stm_size`` frames earlier).
    """
    corridor, synth = _data(conf)
    out = {}
    if corridor is not None:
        ref, qry, truth = corridor
        pl = [frozenset(int(j) for j in truth.matches(i)) for i in range(len(qry))]
        out["real corridor"] = dict(
            frames=np.arange(len(qry)), places=pl, order=np.arange(len(qry)),
            chance=np.array([len(p) / len(ref) for p in pl]), n_map=len(ref),
            describe=(f"VPR-Bench corridor: {len(ref)} reference frames mapped, {len(qry)} query frames localised, "
                      f"{ref[0].shape[1]}x{ref[0].shape[0]} px"))
    if synth is not None:
        imgs, truth, poses = synth
        from dynlcd.groundtruth import positions_of

        p = positions_of(poses)
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)
        near = d <= conf.synth_radius
        n = len(imgs)
        searched = np.maximum(np.arange(n) - stm_size, 0)
        chance = np.array([len(truth.matches(t)) / searched[t] if searched[t] else 0.0 for t in range(n)])
        pl = [frozenset(np.flatnonzero(near[t]).tolist()) for t in range(n)]
        out["synthetic corridor"] = dict(
            frames=np.arange(n), places=pl, order=np.array([min(p) for p in pl]), chance=chance, n_map=n,
            describe=(f"data_synth corridor: {n} frames ({int(truth.has_loop.sum())} with a true loop), "
                      f"{imgs[0].shape[1]}x{imgs[0].shape[0]} px, one SLAM sequence"))
    return out


def _jobs(conf: Conf) -> list[tuple[str, int]]:
    """One job per (dataset, setting): the points of the surface."""
    corridor, synth = _data(conf)
    jobs: list[tuple[str, int]] = []
    if corridor is not None:
        jobs += [("real corridor", k) for k in range(len(extractors(conf, corridor[0][0].shape)))]
    if synth is not None:
        jobs += [("synthetic corridor", k) for k in range(len(extractors(conf, synth[0][0].shape)))]
    return jobs


def _setting(job: tuple[str, int], *, conf: Conf, progress: bool = False) -> dict:
    """The per-frame outcome of one setting on one dataset."""
    from dynlcd.rtabmap import RtabmapDetector

    dataset, k = job
    corridor, synth = _data(conf)
    arr = lambda x: np.asarray(x if x is not None else [])  # noqa: E731  (run() fills every column)
    if dataset == "real corridor":
        ref, qry, truth = corridor
        method, label, ex = extractors(conf, ref[0].shape)[k]
        det = RtabmapDetector(ex.dim, conf.detector)
        m = det.run(ref, extractor=ex)
        mapping = dict(map_bad=int(arr(m.bad).sum()), map_merged=int(arr(m.merged).sum()), map_frames=len(ref),
                       map_locations=len(det.signatures))
        res = det.run(qry, extractor=ex, localize=True)
    else:
        imgs, truth, _ = synth
        method, label, ex = extractors(conf, imgs[0].shape)[k]
        res = RtabmapDetector(ex.dim, conf.detector).run(imgs, extractor=ex, progress=progress)
        mapping = dict(map_bad=int(arr(res.bad).sum()), map_merged=int(arr(res.merged).sum()), map_frames=len(imgs),
                       map_locations=int(len(np.unique(arr(res.location)))))
    s, c, h = res.outcome(truth)
    log.info("surface: %s %s (%s) done", dataset, label, conf.detector)
    return dict(dataset=dataset, method=method, setting=label, detector=conf.detector,
                coverage=getattr(getattr(ex, "config", None), "coverage", float("nan")),
                descriptors=float(np.mean(arr(res.n_descriptors))), scores=s, correct=c, has_loop=h,
                accepted=res.accepted, bad=arr(res.bad), **mapping)


def _cached_setting(job: tuple[str, int], *, conf: Conf, extra: list, cache_dir, use_cache: bool,
                    progress: bool = False) -> dict:
    """:func:`_setting` cached per point, so an interrupted surface resumes where it stopped."""
    return cached("seed004_partition_surface_points", conf, lambda: _setting(job, conf=conf, progress=progress),
                  inputs=inputs(conf), cache_dir=cache_dir, use_cache=use_cache, extra=[*extra, list(job)])


def main(conf: Conf | str = "smoke", *, cache_dir: str | os.PathLike | None = None, progress: bool = False,
         use_cache: bool = True, client=None, **overrides) -> Table:
    """Run every setting on every dataset; one row per (dataset, setting).

    Each (dataset, setting) is one job, cached on its own; with a Dask
    ``client`` (:func:`dynlcd.parallel.client`) the jobs run as tasks, with
    the same rows in the same order as the serial run.

    Returns
    -------
    Table
        Columns ``dataset``, ``method`` ("salient" / "fixed"), ``setting``,
        ``detector``, ``coverage``, ``descriptors`` (mean per image after
        ``Kp/MaxFeatures``), ``map_bad``, ``map_merged``, ``map_frames``,
        ``map_locations`` (the mapping run: bad signatures, rehearsed frames,
        frames, locations), and per evaluated frame ``scores``, ``correct``,
        ``has_loop``, ``accepted``, ``bad``.
    """
    conf = resolve_conf(conf, confs, **overrides)
    from dynlcd import paths
    from dynlcd.rtabmap import PRESETS

    if conf.detector not in PRESETS:
        raise ValueError(f"detector: expected a preset of dynlcd.rtabmap.PRESETS {sorted(PRESETS)}, got {conf.detector!r}")
    if PRESETS[conf.detector].time_budget_ms:  # a budget moves locations by wall-clock time: rows would depend on load
        raise ValueError(f"detector: preset {conf.detector!r} has time_budget_ms={PRESETS[conf.detector].time_budget_ms}, "
                         "which makes the surface depend on the machine's speed; expected None")
    if conf.synthetic is not None and not Path(conf.synthetic).expanduser().is_dir():
        raise ValueError(f"synthetic: expected a KITTI-layout folder, got {conf.synthetic!r} (not a folder)")
    if conf.synth_frames < 0 or not conf.synth_step > 0:
        raise ValueError(f"synth_frames, synth_step: expected >= 0 and > 0, got {conf.synth_frames}, {conf.synth_step}")
    root = paths.data_root(conf.data_root)
    extra: list[Any] = [str(root) if root is not None else None]
    from dynlcd.parallel import map_ordered

    parts = map_ordered(_cached_setting, _jobs(conf), client=client, progress=progress and client is not None,
                        desc="surface", shared=dict(conf=conf, extra=extra, cache_dir=cache_dir,
                                                    use_cache=use_cache, progress=progress and client is None))
    return Table(_revive(r) for r in parts)


_FLOATS = ("coverage", "descriptors")


def _revive(row: dict) -> dict:
    """Numbers back from the JSON cache ("nan" strings, lists); keys in the cache's (sorted) order on every path."""
    r = dict(sorted(row.items()))
    for k in _FLOATS:
        if k in r:
            r[k] = float(r[k])
    r["scores"] = np.asarray([float(x) for x in r["scores"]], dtype=np.float64)
    for k in ("correct", "has_loop", "accepted", "bad"):
        r[k] = np.asarray(r[k], dtype=bool)
    return r
