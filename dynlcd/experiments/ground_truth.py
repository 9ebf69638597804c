"""Page 11: the ground truth of every experiment — loop queries, pairs and reverse revisits per KITTI sequence.

``main`` applies :func:`dynlcd.groundtruth.loop_pairs` to the official poses
of the KITTI odometry sequences (or, without them, to a synthetic
figure-eight, :func:`figure_eight`) at each radius, and counts loop queries,
true pairs and reverse-only queries, plus the loop queries when distance is
measured in the ground plane only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import KITTI, data_inputs, resolve_conf
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "figure_eight", "NAME"]

NAME = "ground_truth"


@dataclass(frozen=True)
class Conf:
    """Settings of page 11.

    Attributes
    ----------
    data_root : str or None
        Real-data folder with ``kitti/odometry/dataset/poses``.
    sequences : tuple of str
    radii : tuple of float
        Loop radii (m).
    min_gap : int
        Minimum frame gap (strict).
    reverse_angle : float
        Heading difference (deg) above which a revisit counts as reverse.
    synth_frames : int
        Frames of the synthetic fallback trajectory.
    """

    data_root: str | None = None
    sequences: tuple[str, ...] = ("00", "01", "02", "03", "04", "05", "06", "07", "08", "09", "10")
    radii: tuple[float, ...] = (4.0, 5.0)
    min_gap: int = 50
    reverse_angle: float = 90.0
    synth_frames: int = 3000


confs = Presets("ground_truth experiment", {"smoke": Conf(), "full": Conf()})


def figure_eight(n: int) -> np.ndarray:
    """Camera poses ``(n, 4, 4)`` (x right, z forward) driving a figure-eight 2.5 times, heading along the motion."""
    s = np.linspace(0, 2.5, n)
    a = 2 * np.pi * s
    x, z = 150 * np.sin(a), 80 * np.sin(a) * np.cos(a)
    heading = np.arctan2(np.gradient(x), np.gradient(z))  # camera z along the direction of motion
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3], poses[:, 2, 3] = x, z
    poses[:, 0, 0], poses[:, 0, 2] = np.cos(heading), np.sin(heading)
    poses[:, 2, 0], poses[:, 2, 2] = -np.sin(heading), np.cos(heading)
    return poses


def _compute(conf: Conf, keep: bool):
    from dynlcd.datasets import KittiOdometry
    from dynlcd.groundtruth import loop_pairs
    from dynlcd.paths import data_root

    root = data_root(conf.data_root)
    kitti = None if root is None else root / "kitti" / "odometry" / "dataset"
    trajectories: dict[str, np.ndarray] = {}
    missing: list[str] = []
    if kitti is not None and (kitti / "poses").is_dir():
        for seq in conf.sequences:
            poses = None
            if (kitti / "poses" / f"{seq}.txt").is_file():
                poses = KittiOdometry(kitti, seq, modalities=(), strict=False).poses
            if poses is None:
                missing.append(seq)
                continue
            trajectories[f"KITTI {seq}"] = np.asarray(poses)
    synthetic = not trajectories
    if synthetic:
        trajectories["synthetic figure-eight"] = figure_eight(conf.synth_frames)
    rows, truths = [], {}
    for name, poses in trajectories.items():
        row = {"sequence": name, "frames": len(poses),
               "length [km]": f"{np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1).sum() / 1e3:.2f}"}
        for r in conf.radii:
            gt = loop_pairs(poses, radius=r, min_gap=conf.min_gap, reverse_angle=conf.reverse_angle)
            st = gt.stats()
            row[f"loop queries, {r:g} m"] = st["n_loop_queries"]
            row[f"pairs, {r:g} m"] = st["n_pairs"]
            row[f"reverse-only, {r:g} m"] = st["n_reverse_only_queries"]
            truths[(name, r)] = gt
        row[f"loop queries, {conf.radii[0]:g} m in (x, z)"] = loop_pairs(
            poses, radius=conf.radii[0], min_gap=conf.min_gap, axes=(0, 2)).n_loop_queries
        rows.append(row)
    convention = truths[(next(iter(trajectories)), conf.radii[0])].convention
    out = dict(synthetic=synthetic, missing=missing, rows=rows, convention=convention)
    return out, (dict(trajectories=trajectories, truths=truths) if keep else {})


def main(conf: Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         figures: bool = False) -> dict:
    """Run page 11's counts.

    Returns
    -------
    dict
        ``rows`` (one per sequence), ``convention`` of the truth, ``synthetic``
        (True when no KITTI poses were found), ``missing`` sequences;
        ``figures`` (trajectories and :class:`~dynlcd.groundtruth.LoopTruth` per
        (sequence, radius)) with ``figures=True``.
    """

    conf = resolve_conf(conf, confs)
    return run_page(NAME, conf, lambda keep: _compute(conf, keep), cache_dir=cache_dir, use_cache=use_cache,
                    figures=figures, inputs=data_inputs(conf.data_root, *(f"{KITTI}/{p}" for s in conf.sequences for p in
                                                                   (f"poses/{s}.txt", f"sequences/{s}/times.txt",
                                                                    f"sequences/{s}/calib.txt"))))
