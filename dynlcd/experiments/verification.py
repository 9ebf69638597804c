"""Page 27: geometric verification — our 2-D rigid RANSAC against OpenCV, and the real reverse loop of KITTI 08.

``main`` measures (a) yaw and translation errors of :func:`dynlcd.verify.ransac_rigid_2d`
and ``cv2.estimateAffinePartial2D`` on random scenes with 0–70 % outliers,
(b) the relative pose the pipeline's verification recovers for 08/1500 →
08/720 (a reverse loop) against ground truth, and that unrelated 00 scans are
never verified against either frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynlcd.experiments._base import kitti_inputs, resolve_conf, weights_inputs
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "ransac_vs_opencv", "OUTLIERS", "NAME"]

NAME = "verification"
#: Column headers of the tables.
LABELS = {"median_yaw_deg": "median yaw err [deg]", "median_t": "median |t| err", "max_yaw_deg": "max yaw err [deg]"}
#: Outlier ratios of the OpenCV comparison.
OUTLIERS = (0.0, 0.3, 0.5, 0.7)


@dataclass(frozen=True)
class Conf:
    """Settings of page 27.

    Attributes
    ----------
    data_root : str or None
        Real-data folder (KITTI 00 and 08 scans, ALIKE weights).
    trials : int
        Random scenes per outlier ratio.
    seed : int
        Scenes and RANSAC.
    """

    data_root: str | None = None
    trials: int = 20
    seed: int = 0


confs = {"smoke": Conf(trials=5), "full": Conf(trials=20)}


def ransac_vs_opencv(trials: int = 20, seed: int = 0) -> list[dict]:
    """Median / max errors of our RANSAC and OpenCV's on 200-point scenes (0.3 noise, 1.5 threshold).

    Returns
    -------
    list of dict
        Per outlier ratio and method: ``median_yaw_deg``, ``median_t``, ``max_yaw_deg``.
    """
    import cv2

    from dynlcd.verify import RansacConfig, ransac_rigid_2d

    rng = np.random.default_rng(seed)
    rows = []
    for outliers in OUTLIERS:
        errs: dict[str, list] = {"ours": [], "opencv": []}
        for trial in range(trials):
            n = 200
            src = rng.uniform(0, 200, (n, 2))
            angle = rng.uniform(-np.pi, np.pi)
            R = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
            t = rng.uniform(-30, 30, 2)
            dst = src @ R.T + t + 0.3 * rng.normal(size=(n, 2))
            bad = rng.random(n) < outliers
            dst[bad] = rng.uniform(0, 200, (bad.sum(), 2))
            ours = ransac_rigid_2d(src, dst, RansacConfig(threshold=1.5, iterations=1000, min_inliers=10), seed=seed + trial)
            M, _ = cv2.estimateAffinePartial2D(src.astype(np.float32), dst.astype(np.float32), method=cv2.RANSAC,
                                               ransacReprojThreshold=1.5, maxIters=2000, confidence=0.999)
            errs["ours"].append((abs(np.angle(np.exp(1j * (ours.angle - angle)))), np.linalg.norm(ours.t - t)))
            a_cv = np.arctan2(M[1, 0], M[0, 0])
            errs["opencv"].append((abs(np.angle(np.exp(1j * (a_cv - angle)))), np.linalg.norm(M[:, 2] - t)))
        for name, err in errs.items():
            e = np.array(err)
            rows.append(dict(outliers=outliers, method=name, median_yaw_deg=float(np.degrees(np.median(e[:, 0]))),
                             median_t=float(np.median(e[:, 1])), max_yaw_deg=float(np.degrees(e[:, 0].max()))))
    return rows


def _kitti(conf: Conf, root):
    from dynlcd.datasets.kitti import KittiOdometry
    from dynlcd.features import alike_available
    from dynlcd.pipeline import LoopPipeline, verify_pair

    kroot = root / "kitti" / "odometry" / "dataset"
    weights = root / "weights" / "alike"
    if not (kroot / "sequences" / "08" / "velodyne" / "001500.bin").is_file():
        return None, {}
    preset = "fused" if alike_available("alike-t", weights) else "fast"
    pipe = LoopPipeline(preset, weights=weights if preset == "fused" else None)
    cfg = pipe.config
    ds8, ds0 = KittiOdometry(kroot, "08", strict=False), KittiOdometry(kroot, "00", strict=False)
    f720, bev720, _ = pipe.query_features(ds8[720])
    f1500, bev1500, rot1500 = pipe.query_features(ds8[1500])
    chk = verify_pair(rot1500, f720, cfg.ransac, angles=pipe.angles, seed=conf.seed)
    poses = np.asarray(ds8.poses_lidar)
    T = np.linalg.inv(poses[720]) @ poses[1500]
    yaw_gt = float(np.arctan2(T[1, 0], T[0, 0]))
    loop = dict(verified=bool(chk.verified), n_inliers=int(chk.n_inliers), n_matches=int(chk.n_matches),
                rotation_tried=float(chk.rotation_tried), t=chk.t.tolist(), yaw_deg=float(np.degrees(chk.angle)),
                t_gt=T[:2, 3].tolist(), yaw_gt_deg=float(np.degrees(yaw_gt)),
                t_err=float(np.hypot(*(chk.t - T[:2, 3]))),
                yaw_err_deg=float(np.degrees(abs(np.angle(np.exp(1j * (chk.angle - yaw_gt)))))),
                translation_norm=float(chk.translation_norm))
    rejections = []
    for i in (0, 1, 5, 15):
        _, _, rot0 = pipe.query_features(ds0[i])
        for name, target in (("08/720", f720), ("08/1500", f1500)):
            c = verify_pair(rot0, target, cfg.ransac, angles=pipe.angles, seed=conf.seed)
            rejections.append(dict(query=f"00/{i:06d}", candidate=name, inliers=int(c.n_inliers),
                                   matches=int(c.n_matches), verified=bool(c.verified)))
    settings = (f"preset {cfg.name}: {pipe.extractor.name} top {cfg.top_k} on BEV {cfg.bev} (0.4 m/px), "
                f"{cfg.rotations} rotations, min range {cfg.min_range} m, mutual NN, RANSAC thr {cfg.ransac.threshold} m, "
                f">= {cfg.ransac.min_inliers} inliers, seed {conf.seed}")
    out = dict(loop=loop, rejections=rejections, settings=settings, min_inliers=int(cfg.ransac.min_inliers))
    return out, dict(bev_query=bev1500, bev_cand=bev720, pix_query=chk.pix_query, pix_cand=chk.pix_cand,
                     inliers=chk.inliers)


def _compute(conf: Conf, keep: bool):
    from dynlcd.paths import data_root

    root = data_root(conf.data_root)
    out: dict = dict(ransac=ransac_vs_opencv(conf.trials, conf.seed), kitti=None)
    figs: dict = {}
    if root is not None:
        out["kitti"], figs = _kitti(conf, root)
    return out, (figs if keep else {})


def main(conf: Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         figures: bool = False) -> dict:
    """Run page 27's measurements.

    Returns
    -------
    dict
        ``ransac`` (rows of :func:`ransac_vs_opencv`), ``kitti`` (``loop``: the
        08 reverse loop's recovered vs true pose; ``rejections``: 00 scans vs
        the 08 pair; None without the data); ``figures`` (the matched BEV pair) with ``figures=True``.
    """

    conf = resolve_conf(conf, confs)
    return run_page(NAME, conf, lambda keep: _compute(conf, keep), cache_dir=cache_dir, use_cache=use_cache,
                    figures=figures, inputs=[*weights_inputs(conf.data_root), *kitti_inputs(conf.data_root, "08", [720, 1500]),
                                            *kitti_inputs(conf.data_root, "00", [0, 1, 5, 15])])
