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

from dynlcd._presets import Presets
from dynlcd.experiments._base import kitti_inputs, resolve_conf, weights_inputs
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "ransac_vs_opencv", "false_verifications", "verdicts", "OUTLIERS", "LOOP_TOLERANCE", "NAME"]

NAME = "verification"
#: Column headers of the tables.
LABELS = {"median_yaw_deg": "median yaw err [deg]", "median_t": "median |t| err", "max_yaw_deg": "max yaw err [deg]"}
#: Outlier ratios of the OpenCV comparison.
OUTLIERS = (0.0, 0.3, 0.5, 0.7)
#: The true loop counts as recovered when verified within these errors of the
#: ground-truth relative pose: (metres, degrees).
LOOP_TOLERANCE = (1.0, 5.0)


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


confs = Presets("verification experiment", {"smoke": Conf(trials=5), "full": Conf(trials=20)})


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


def false_verifications(kitti: dict) -> tuple[int, int]:
    """``(verified, most inliers)`` over the unrelated 00-vs-08 pairs of ``main(...)["kitti"]``."""
    rej = kitti["rejections"]
    return sum(bool(r["verified"]) for r in rej), max((int(r["inliers"]) for r in rej), default=0)


def verdicts(page: dict) -> list[dict]:
    """The page's claims as keyword arguments of :func:`dynlcd.scorecard.claim`, one rule each.

    - The true reverse loop (KITTI 08, 1500 -> 720) is *reproduced* when it
      is verified with a pose within :data:`LOOP_TOLERANCE` (1 m, 5 deg) of
      the ground truth, else it *differs*.
    - "RANSAC rejects unrelated places" is *reproduced* when none of the
      00-vs-08 pairs is verified, else it *differs*.

    Without the real KITTI scans (``page["kitti"]`` None) there is no claim.

    Examples
    --------
    >>> loop = dict(verified=True, n_inliers=40, t_err=0.3, yaw_err_deg=1.0)
    >>> page = dict(kitti=dict(loop=loop, rejections=[dict(verified=False, inliers=4)], settings="s"))
    >>> [v["status"] for v in verdicts(page)]
    ['reproduced', 'reproduced']
    """
    from dynlcd import scorecard

    kit = page.get("kitti")
    if kit is None:
        return []
    lp, rej = kit["loop"], kit["rejections"]
    t_tol, yaw_tol = LOOP_TOLERANCE
    ok = bool(lp["verified"]) and lp["t_err"] < t_tol and lp["yaw_err_deg"] < yaw_tol
    n_false, max_neg = false_verifications(kit)
    return [
        dict(paper="001", item="Sec. 2.4: 2-D rigid RANSAC verifies a true loop (KITTI 08 720/1500, reverse)",
             paper_value=scorecard.paper_value("001", "Sec. 2.4, geometric verification"),
             ours=f"{'verified' if lp['verified'] else 'not verified'}, {lp['n_inliers']} inliers; "
                  f"pose error {lp['t_err']:.2f} m, {lp['yaw_err_deg']:.2f} deg",
             data="KITTI odometry 08 frames 720, 1500 (real scans)", settings=kit["settings"],
             status="reproduced" if ok else "differs",
             why="" if ok else f"the true reverse loop was not verified within {t_tol:g} m / {yaw_tol:g} deg"),
        dict(paper="001", item="Sec. 2.4: RANSAC rejects unrelated places (KITTI 00 vs 08)",
             paper_value="geometric verification suppresses false positives",
             ours=f"{n_false} of {len(rej)} unrelated pairs verified (max {max_neg} inliers)",
             data="KITTI odometry 00 frames 0, 1, 5, 15 against 08 frames 720, 1500", settings=kit["settings"],
             status="reproduced" if n_false == 0 else "differs",
             why="" if n_false == 0 else "some unrelated pairs passed the inlier threshold"),
    ]
