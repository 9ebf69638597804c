"""Table 3 on a KITTI-style trajectory: a synthetic town built around a poses file.

The ego drives the exact camera poses of a KITTI poses file (subsampled to
one frame every ``step`` m of driven distance, the frame rate scaled so the
time between frames matches the recorded drive), through a ``data_synth``
town built around the driven road (preset ``kitti-trajectory``) with the
traffic of a chosen dynamic level. The rows, metrics, intervals and verdict
rule are those of :mod:`dynlcd.experiments.table3` (one "town": the
trajectory).

The poses (``poses``) are the real KITTI odometry sequence's (``"kitti"``,
read from the real-data folder), or synthetic (``"synthetic"``, no data
needed): the ego track of ``data_synth``'s ``kitti-loops`` route (KITTI's
same-direction revisits after a few hundred metres, 1 m between poses),
written as a KITTI poses file; ``"auto"`` takes the real ones when the
real-data folder holds them (:func:`poses_source`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dynlcd import cache
from dynlcd._presets import Presets
from dynlcd.experiments import table3
from dynlcd.experiments._base import resolve_conf

__all__ = ["KittiTrajectoryConf", "POSES", "SYNTHETIC_ROUTE", "claim", "confs", "describe_source", "main",
           "poses_source", "real_revisits", "town_dataset"]

#: traffic of the high-dynamic level (see ``data_synth.presets``), applied to the town around the real poses
HIGH_DYNAMIC = (("dynamic_ratio", 0.12), ("parked_share", 0.95), ("parked_change", 0.5),
                ("traffic.cars", 2.0), ("traffic.pedestrians", 2.0), ("traffic.heavy", 0.4),
                ("traffic.crowds", 1.0), ("traffic.parked_heavy", 0.1),
                ("lidar.azimuth_resolution", 0.18), ("lidar.beam_layout", "hdl64e"), ("lidar.foliage_porosity", 0.5))

#: Where the poses come from: the real KITTI file, a synthetic one, or the real one when the data folder has it.
POSES = ("kitti", "synthetic", "auto")
#: ``data_synth`` preset whose ego track is the synthetic poses (its route: KITTI 00's same-direction revisits).
SYNTHETIC_ROUTE = "kitti-loops"


@dataclass(frozen=True)
class KittiTrajectoryConf:
    """Settings of the trajectory run.

    Attributes
    ----------
    sequence : str
        KITTI odometry sequence whose poses are driven (``poses="kitti"``).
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
    poses : str
        One of :data:`POSES`: ``"kitti"`` (the real poses of ``sequence``;
        the real-data folder is required), ``"synthetic"`` (the ego track of
        the :data:`SYNTHETIC_ROUTE` route with seed ``seed``, whole route,
        1 m apart) or ``"auto"`` (``"kitti"`` when the poses file is found,
        else ``"synthetic"``; see :func:`poses_source`).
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
    poses: str = "kitti"


confs: Presets[KittiTrajectoryConf] = Presets("kitti_trajectory experiment", {
    "smoke": KittiTrajectoryConf(frames=1700, step=12.0, pipeline="fast", n_boot=200,
                                 traffic=HIGH_DYNAMIC[:-3] + table3.QUICK),
    "full": KittiTrajectoryConf(frames=1700, step=8.0),
})


def _kitti_poses_path(conf: KittiTrajectoryConf, root: Path) -> Path:
    return root / "kitti" / "odometry" / "dataset" / "poses" / f"{conf.sequence}.txt"


def poses_source(conf: KittiTrajectoryConf | str = "full") -> str:
    """``"kitti"`` or ``"synthetic"``: where ``conf``'s poses come from (``"auto"`` resolved against the data folder)."""
    from dynlcd.paths import data_root

    conf = resolve_conf(conf, confs)
    if conf.poses not in POSES:
        raise ValueError(f"poses: expected one of {POSES}, got {conf.poses!r}")
    if conf.poses != "auto":
        return conf.poses
    root = data_root(conf.data_root)
    return "kitti" if root is not None and _kitti_poses_path(conf, root).is_file() else "synthetic"


def _synthetic_track(conf: KittiTrajectoryConf):
    """The ego track of the :data:`SYNTHETIC_ROUTE` route (seed ``conf.seed``), whole route."""
    import data_synth
    from data_synth.build import plan

    return plan(data_synth.presets.get(SYNTHETIC_ROUTE, seed=conf.seed, frames=None, dynamic_ratio=0.0))[0].track


def _source_poses(conf: KittiTrajectoryConf) -> tuple[np.ndarray, np.ndarray, list[Path]]:
    """Every pose of the source (N, 4, 4), their times (N,) and the files read."""
    from data_synth.trajectory import read_kitti_poses

    if poses_source(conf) == "synthetic":
        track = _synthetic_track(conf)
        return track.kitti_poses(), np.asarray(track.t, dtype=np.float64), []
    src = _kitti_poses_path(conf, _root(conf))
    if not src.is_file():
        raise FileNotFoundError(f"data_root: {src} not found (the KITTI poses of sequence {conf.sequence})")
    real = read_kitti_poses(src)
    return real, np.arange(len(real)) / 10.0, [src]   # KITTI odometry is recorded at 10 Hz


def _poses_file(conf: KittiTrajectoryConf, cache_dir) -> tuple[Path, int, float, np.ndarray]:
    """The subsampled poses written once to the cache (stable name, atomic write); (path, frames, rate, source indices)."""
    import data_synth
    from data_synth.build import code_version
    from data_synth.trajectory import every_metres, write_kitti_poses

    source = poses_source(conf)
    poses, t, inputs = _source_poses(conf)
    seg = poses[conf.start:min(conf.start + conf.frames, len(poses))]
    pick = every_metres(seg, conf.step)
    # keyed by the source poses' content (the real file) or the generator's code (synthetic) and the fields that
    # make the file (its name, which data_synth's dataset hash reads with the content, stays the same)
    made = {"sequence": conf.sequence, "start": conf.start, "frames": conf.frames, "step": conf.step}
    extra: tuple = ()
    name = f"{conf.sequence}_from{conf.start}_n{conf.frames}_every{conf.step:g}m.txt"
    if source == "synthetic":
        made = {**made, "sequence": None, "source": SYNTHETIC_ROUTE, "seed": conf.seed}
        extra = (data_synth.__version__, code_version())
        name = f"{SYNTHETIC_ROUTE}-seed{conf.seed}_from{conf.start}_n{conf.frames}_every{conf.step:g}m.txt"
    out = cache.cached_file("kitti_trajectory", made, lambda tmp: write_kitti_poses(tmp, seg[pick]), name,
                            inputs=inputs, extra=extra, cache_dir=cache_dir)
    ts = t[conf.start + pick]
    rate = (len(pick) - 1) / max(float(ts[-1] - ts[0]), 1e-9) if len(pick) > 1 else 10.0
    return out, len(pick), round(rate, 4), conf.start + pick


def _root(conf: KittiTrajectoryConf) -> Path:
    from dynlcd.paths import data_root

    root = data_root(conf.data_root, required=True)
    if root is None:  # required=True raises first; kept for the type checker
        raise FileNotFoundError("data_root: the real-data folder was not found")
    return root


def real_revisits(conf: KittiTrajectoryConf | str = "full") -> dict:
    """The source trajectory's revisits (4 m, 50 frames, causal): ``{"xy", "truth", "segments", "source"}``.

    On the real poses (``poses_source(conf) == "kitti"``) these are the
    real sequence's; on the synthetic ones, the synthetic route's.
    """
    from dynlcd.groundtruth import loop_pairs

    conf = resolve_conf(conf, confs)
    poses, _, _ = _source_poses(conf)
    truth = loop_pairs(poses, radius=4.0, min_gap=50, causal=True)
    idx = np.flatnonzero(truth.has_loop)
    cuts = np.flatnonzero(np.diff(idx) > 1)
    seg = [(int(a), int(b), int(truth.matches(int(a)).min())) for a, b in
           zip(np.r_[idx[0], idx[cuts + 1]], np.r_[idx[cuts], idx[-1]], strict=True)] if len(idx) else []
    end = conf.start + conf.frames
    segments = [{"frames": f"{a}-{b}", "revisit from": m, "inside the driven range": conf.start <= m and b < end}
                for a, b, m in seg]
    return {"xy": poses[:, [0, 2], 3], "truth": truth, "segments": segments, "source": poses_source(conf)}


def _table3_conf(conf: KittiTrajectoryConf, cache_dir) -> tuple[table3.Table3Conf, float, np.ndarray]:
    """Table 3's conf for the town driven along the real poses, its frame rate and the real frame numbers."""
    path, n, rate, real_idx = _poses_file(conf, cache_dir)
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
    """Run Table 3's rows on the trajectory; the :func:`table3.main` result plus ``"real_frames"`` and ``"poses"``.

    ``"real_frames"`` are the first and last source poses driven; ``"poses"``
    says which source (``"kitti"`` or ``"synthetic"``, see :func:`poses_source`).
    """

    conf = resolve_conf(conf, confs, **overrides)
    t3, rate, real_idx = _table3_conf(conf, cache_dir)
    out = table3.main(t3, cache_dir=cache_dir, progress=progress, use_cache=use_cache)
    return {**out, "real_frames": [int(real_idx[0]), int(real_idx[-1])], "frame_rate": rate,
            "poses": poses_source(conf), "conf_trajectory": dataclasses.asdict(conf)}


# --------------------------------------------------------------------------- claims

#: The claim the page records, and the paper's values it is read against (``book/claims.yml`` items).
CLAIM_ITEM = "Sec. 3: suppression on the KITTI 00 trajectory (synthetic town)"
PAPER_ITEMS = ("Table 3, baseline AP (KITTI-360-00)", "Table 3, fused AP (KITTI-360-00)")


def describe_source(result: dict) -> str:
    """Which poses a :func:`main` result drove: the real sequence's, or the synthetic route's (never called KITTI's)."""
    conf = result["conf_trajectory"]
    if result["poses"] == "kitti":
        return f"real KITTI {conf['sequence']} poses"
    return f"synthetic poses ({SYNTHETIC_ROUTE} route, seed {conf['seed']}; not KITTI's)"


def claim(result: dict, *, paper: Mapping[str, str] | None = None) -> dict:
    """The page's scorecard entry for a :func:`main` result.

    The status is :func:`table3.family_verdict` over every verified-AP
    inlier threshold (Holm), as on Table 3's scorecard rows, mapped by
    ``table3.STATUS``; ``why`` is that rule's reason.

    Returns
    -------
    dict
        ``item``, ``paper_value``, ``ours``, ``data``, ``settings``,
        ``status`` (a scorecard status) and ``why``: the keyword arguments
        of :func:`dynlcd.scorecard.claim` after the paper id.
    """
    conf, town = result["conf_trajectory"], result["towns"][0]
    thr = [int(t) for t in result["conf"]["thresholds"]]
    fam = table3.family_verdict(result["differences"], thr)
    if paper is None:
        from dynlcd.scorecard import paper_value

        base, fused = (paper_value("001", item) for item in PAPER_ITEMS)
    else:
        base, fused = (str(paper[item]) for item in PAPER_ITEMS)
    source = describe_source(result)
    gains = "; ".join(f"{t['threshold']} inliers: fused {t['fused']} (Holm p {t['fused p (Holm)']:.3f}), "
                      f"oracle {t['oracle']} (Holm p {t['oracle p (Holm)']:.3f})" for t in fam["tests"])
    settings = (f"{source} {result['real_frames'][0]}..{result['real_frames'][1]} every {conf['step']} m "
                f"({town['frames']} frames, {town['loop_queries']} loop queries), town seed {conf['seed']}, "
                f"high-dynamic traffic, pipeline {conf['pipeline']} ({town['extractor']}), k-means vocabulary on "
                f"the sequence, GT 4 m / 50 frames causal, bootstrap {conf['n_boot']}")
    return dict(item=CLAIM_ITEM, paper_value=f"suppression raises AP on dynamic sequences (KITTI-360-00: {base} -> "
                                             f"{fused})",
                ours=gains, data=f"{source}, synthetic town and traffic", settings=settings,
                status=table3.STATUS[fam["status"]], why=fam["why"])
