"""Table 3 on the real KITTI odometry trajectory: a synthetic town built around real poses.

The ego drives the exact camera poses of a KITTI poses file (subsampled to
one frame every ``step`` m of driven distance, the frame rate scaled so the
time between frames matches the real 10 Hz drive), through a ``data_synth``
town built around the driven road (preset ``kitti-trajectory``) with the
traffic of a chosen dynamic level. The rows, metrics, intervals and verdict
rule are those of :mod:`dynlcd.experiments.table3` (one "town": the
trajectory).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dynlcd import cache
from dynlcd._presets import Presets
from dynlcd.experiments import table3
from dynlcd.experiments._base import resolve_conf

__all__ = ["KittiTrajectoryConf", "confs", "main", "real_revisits", "town_dataset"]

#: traffic of the high-dynamic level (see ``data_synth.presets``), applied to the town around the real poses
HIGH_DYNAMIC = (("dynamic_ratio", 0.12), ("parked_share", 0.95), ("parked_change", 0.5),
                ("traffic.cars", 2.0), ("traffic.pedestrians", 2.0), ("traffic.heavy", 0.4),
                ("traffic.crowds", 1.0), ("traffic.parked_heavy", 0.1),
                ("lidar.azimuth_resolution", 0.18), ("lidar.beam_layout", "hdl64e"), ("lidar.foliage_porosity", 0.5))


@dataclass(frozen=True)
class KittiTrajectoryConf:
    """Settings of the trajectory run.

    Attributes
    ----------
    sequence : str
        KITTI odometry sequence whose poses are driven.
    start, frames : int
        First real pose and number of real poses used.
    step : float
        Metres of driven distance between rendered frames.
    seed : int
        Town seed.
    pipeline : str
        ``LoopPipeline`` preset (see :class:`table3.Table3Conf`).
    traffic : tuple of (str, value)
        ``data_synth`` overrides that set the dynamic level.
    no_traffic : bool
        Also run the no-traffic row.
    n_boot : int
    data_root : str or None
        Real-data folder with ``kitti/odometry/dataset/poses``.
    """

    sequence: str = "00"
    start: int = 0
    frames: int = 1700
    step: float = 8.0
    seed: int = 11
    pipeline: str = "town"
    traffic: tuple[tuple[str, object], ...] = field(default_factory=lambda: HIGH_DYNAMIC)
    no_traffic: bool = False
    n_boot: int = 1000
    data_root: str | None = None


confs: Presets[KittiTrajectoryConf] = Presets("kitti_trajectory experiment", {
    "smoke": KittiTrajectoryConf(frames=1700, step=12.0, pipeline="fast", n_boot=200,
                                 traffic=HIGH_DYNAMIC[:-3] + table3.QUICK),
    "full": KittiTrajectoryConf(frames=1700, step=8.0),
})


def _poses_file(conf: KittiTrajectoryConf, root: Path, cache_dir) -> tuple[Path, int, float, np.ndarray]:
    """The subsampled poses written once to the cache (stable name, atomic write); (path, frames, rate, real indices)."""
    from data_synth.trajectory import every_metres, read_kitti_poses, write_kitti_poses

    src = root / "kitti" / "odometry" / "dataset" / "poses" / f"{conf.sequence}.txt"
    if not src.is_file():
        raise FileNotFoundError(f"data_root: {src} not found (the KITTI poses of sequence {conf.sequence})")
    real = read_kitti_poses(src)
    seg = real[conf.start:min(conf.start + conf.frames, len(real))]
    pick = every_metres(seg, conf.step)
    # keyed by the source poses' content and the fields that make the file (its name, which data_synth's
    # dataset hash reads with the content, stays the same)
    made = {"sequence": conf.sequence, "start": conf.start, "frames": conf.frames, "step": conf.step}
    out = cache.cached_file("kitti_trajectory", made, lambda tmp: write_kitti_poses(tmp, seg[pick]),
                            f"{conf.sequence}_from{conf.start}_n{conf.frames}_every{conf.step:g}m.txt",
                            inputs=[src], cache_dir=cache_dir)
    rate = 10.0 * (len(pick) - 1) / max(int(pick[-1]), 1)   # KITTI is recorded at 10 Hz
    return out, len(pick), round(rate, 4), conf.start + pick


def _root(conf: KittiTrajectoryConf) -> Path:
    from dynlcd.paths import data_root

    root = data_root(conf.data_root, required=True)
    if root is None:  # required=True raises first; kept for the type checker
        raise FileNotFoundError("data_root: the real-data folder was not found")
    return root


def real_revisits(conf: KittiTrajectoryConf | str = "full") -> dict:
    """The real sequence's revisits (4 m, 50 frames, causal): ``{"xy", "truth", "segments"}``."""
    from data_synth.trajectory import read_kitti_poses
    from dynlcd.groundtruth import loop_pairs

    conf = resolve_conf(conf, confs)
    root = _root(conf)
    real = read_kitti_poses(root / "kitti" / "odometry" / "dataset" / "poses" / f"{conf.sequence}.txt")
    truth = loop_pairs(real, radius=4.0, min_gap=50, causal=True)
    idx = np.flatnonzero(truth.has_loop)
    cuts = np.flatnonzero(np.diff(idx) > 1)
    seg = [(int(a), int(b), int(truth.matches(int(a)).min())) for a, b in
           zip(np.r_[idx[0], idx[cuts + 1]], np.r_[idx[cuts], idx[-1]], strict=True)] if len(idx) else []
    end = conf.start + conf.frames
    segments = [{"frames": f"{a}-{b}", "revisit from": m, "inside the driven range": conf.start <= m and b < end}
                for a, b, m in seg]
    return {"xy": real[:, [0, 2], 3], "truth": truth, "segments": segments}


def _table3_conf(conf: KittiTrajectoryConf, cache_dir) -> tuple[table3.Table3Conf, float, np.ndarray]:
    """Table 3's conf for the town driven along the real poses, its frame rate and the real frame numbers."""
    path, n, rate, real_idx = _poses_file(conf, _root(conf), cache_dir)
    t3 = table3.Table3Conf(preset="kitti-trajectory", test_seeds=(conf.seed,), frames=n, step=conf.step,
                           pipeline=conf.pipeline, n_boot=conf.n_boot, data_root=conf.data_root,
                           rows=tuple(r for r in table3.ROWS if r not in ("constant", *table3.RANSAC_OF)
                                      and (conf.no_traffic or r != "no-traffic")),
                           overrides=(("poses_path", str(path)), ("poses_start", 0), ("frame_rate", rate),
                                      *conf.traffic))
    return t3, rate, real_idx


def town_dataset(conf: KittiTrajectoryConf | str = "smoke", *, cache_dir=None):
    """The KITTI-layout dataset of the town driven along the real poses (what :func:`main` evaluates)."""
    conf = resolve_conf(conf, confs)
    t3, _, _ = _table3_conf(conf, cache_dir)
    return table3.town_dataset(t3, conf.seed)


def main(conf: KittiTrajectoryConf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         **overrides) -> dict:
    """Run Table 3's rows on the trajectory; the :func:`table3.main` result plus ``"real_frames"``."""

    conf = resolve_conf(conf, confs, **overrides)
    t3, rate, real_idx = _table3_conf(conf, cache_dir)
    out = table3.main(t3, cache_dir=cache_dir, progress=progress, use_cache=use_cache)
    return {**out, "real_frames": [int(real_idx[0]), int(real_idx[-1])], "frame_rate": rate,
            "conf_trajectory": dataclasses.asdict(conf)}
