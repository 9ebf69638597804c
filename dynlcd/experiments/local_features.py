"""Page 20: local features (ALIKE, the built-in extractor, OpenCV ORB/SIFT) on KITTI camera and BEV pairs.

Measured per method on consecutive pairs: mutual-NN matches, the RANSAC
fundamental-matrix inlier ratio (:func:`dynlcd.features.matching.fundamental_inliers`,
1 px) and the share of matches within 2 px of the ground-truth epipolar
lines; on the BEV of the matching scans, the share of matches within 1.5 px
of the ground-truth motion, and whether the pipeline's 2-D RANSAC verifies
the pair with the right motion (the paper's "one network for image and BEV").
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import kitti_inputs, resolve_conf, weights_inputs
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "opencv_features", "opencv_mutual", "verdicts", "REALTIME_S_PER_FRAME", "NAME"]

NAME = "local_features"
#: Column headers of the tables.
LABELS = {"method": "method", "keypoints": "keypoints", "matches": "mutual-NN matches",
          "ransac_inlier_ratio": "RANSAC-F inlier ratio", "gt_epipolar_2px": "within 2 px of GT epipolar line",
          "s_per_frame": "s / frame", "within_1_5px": "within 1.5 px of GT motion",
          "median_error_px": "median error [px]", "wrong_but_zero_motion": "wrong, but fit zero motion"}


@dataclass(frozen=True)
class Conf:
    """Settings of page 20.

    Attributes
    ----------
    data_root : str or None
        Real-data folder (None: :func:`dynlcd.paths.data_root`).
    alike_weights : str or None
        ALIKE weights; None: ``$DYNLCD_ALIKE_WEIGHTS``, else ``<data_root>/weights/alike``.
    variants : tuple of str
        ALIKE variants run when their weights are found.
    kitti_frames : int
        Consecutive KITTI 00 frames (2..5).
    synth_root : str or None
        A KITTI-layout synthetic sequence (e.g. ``data_synth.generate`` of the
        ``town-loop`` preset; ``dynlcd`` does not import ``data_synth``);
        None skips the synthetic section.
    synth_frames : int
        Its first frames used.
    seed : int
        RANSAC seed.
    """

    data_root: str | None = None
    alike_weights: str | None = None
    variants: tuple[str, ...] = ("alike-t", "alike-n")
    kitti_frames: int = 2
    synth_root: str | None = None
    synth_frames: int = 4
    seed: int = 0


confs = Presets("local_features experiment", {"smoke": Conf(kitti_frames=2, synth_frames=2), "full": Conf(kitti_frames=5, synth_frames=6)})
#: "Suitable for online operation": ALIKE-t keeps up with KITTI's 10 Hz camera
#: (seconds per frame at most this).
REALTIME_S_PER_FRAME = 0.1


def _image(frame) -> np.ndarray:
    if frame.image_0 is None:
        raise ValueError(f"frame {frame.index}: no image_0 (the camera measurements need grey frames)")
    return frame.image_0


def _pose(frame) -> np.ndarray:
    if frame.pose is None:
        raise ValueError(f"frame {frame.index}: no pose (the camera measurements need ground-truth poses)")
    return frame.pose


def _p0(ds) -> np.ndarray:
    if ds.calib is None:
        raise ValueError(f"{ds.root}: no calib.txt (the camera measurements need P0)")
    return ds.calib["P0"][:, :3]


def opencv_features(kind: str, image: np.ndarray):
    """OpenCV ORB (2000 keypoints) or SIFT (defaults): keypoints ``(N, 2)``, descriptors, responses."""
    import cv2

    det = cv2.ORB.create(2000) if kind == "orb" else cv2.SIFT.create()
    kps, desc = det.detectAndCompute(image, None)
    xy = np.array([k.pt for k in kps], np.float32).reshape(-1, 2)
    return xy, desc, np.array([k.response for k in kps], np.float32)


def opencv_mutual(kind: str, d1, d2) -> np.ndarray:
    """OpenCV's cross-checked brute-force matcher (Hamming for ORB, L2 for SIFT): ``(M, 2)`` int64."""
    import cv2

    norm = cv2.NORM_HAMMING if kind == "orb" else cv2.NORM_L2
    m = cv2.BFMatcher(norm, crossCheck=True).match(d1, d2)
    return np.array([(x.queryIdx, x.trainIdx) for x in m], np.int64).reshape(-1, 2)


def _extractors(conf: Conf, root):
    import os

    from dynlcd.features import alike_available, get_extractor

    if conf.alike_weights is not None:
        weights = conf.alike_weights
    elif os.environ.get("DYNLCD_ALIKE_WEIGHTS"):
        weights = None  # the extractor reads the environment variable
    else:
        weights = root / "weights" / "alike" if root is not None else None
    ex = {v: get_extractor(v, weights=weights) for v in conf.variants if alike_available(v, weights)}
    missing = [v for v in conf.variants if v not in ex]
    ex["builtin"] = get_extractor("builtin")
    return ex, missing


def _methods(extractors):
    from dynlcd.features.matching import mutual_nn

    def alike_like(ex):
        return lambda im: (lambda f: (f.keypoints, f.descriptors, f.scores))(ex.extract(im))

    out = {name: {"extract": alike_like(ex), "match": mutual_nn} for name, ex in extractors.items()}
    for kind in ("orb", "sift"):
        out[f"OpenCV {kind.upper()}"] = {"extract": (lambda im, k=kind: opencv_features(k, im)),
                                         "match": (lambda a, b, k=kind: opencv_mutual(k, a, b))}
    return out


def camera_pairs(images, poses, K, methods, seed: int):
    """Per method: mean keypoints, matches, RANSAC-F inlier ratio, GT-epipolar share, s/frame; and pair 0's matches."""
    from dynlcd.features.matching import (
        epipolar_distances,
        fundamental_from_motion,
        fundamental_inliers,
    )

    rows, shown = [], {}
    for name, run in methods.items():
        feats, secs = [], []
        for im in images:
            t = time.perf_counter()
            feats.append(run["extract"](im))
            secs.append(time.perf_counter() - t)
        per = []
        for i in range(len(images) - 1):
            (k1, d1, _), (k2, d2, _) = feats[i], feats[i + 1]
            m = run["match"](d1, d2)
            p1, p2 = k1[m[:, 0]], k2[m[:, 1]]
            inl = fundamental_inliers(p1, p2, threshold=1.0, confidence=0.999, seed=seed)
            rel = np.linalg.inv(poses[i + 1]) @ poses[i]
            F = fundamental_from_motion(K, rel[:3, :3], rel[:3, 3])
            gt = epipolar_distances(p1, p2, F) < 2.0
            per.append((len(k1), len(m), inl.mean(), gt.mean()))
            if i == 0:
                shown[name] = (k1, k2, m, inl, feats[0][2])
        r = np.array(per)
        rows.append(dict(method=name, keypoints=round(float(r[:, 0].mean())), matches=round(float(r[:, 1].mean())),
                         ransac_inlier_ratio=float(r[:, 2].mean()), gt_epipolar_2px=float(r[:, 3].mean()),
                         # the first frame warms up (allocations), not timed
                         s_per_frame=float(np.median(secs[1:]))))
    return rows, shown


def _bev(frames, ds, extractors, seed: int):
    from dynlcd import bev
    from dynlcd.features import get_extractor
    from dynlcd.features.matching import mutual_nn, transfer_errors
    from dynlcd.pipeline import PipelineConfig
    from dynlcd.verify import ransac_rigid_2d

    cfg = bev.BevConfig()
    bevs = [bev.point_cloud_to_bev(f.scan, cfg) for f in frames[:2]]
    rel = np.linalg.inv(ds.poses_lidar[1]) @ ds.poses_lidar[0]  # LiDAR 0 -> LiDAR 1 coordinates
    # the same motion as a 3x3 map of BEV pixels (z is dropped: the motion is nearly planar)
    o, ex_, ey_ = cfg.pixel_to_metric(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
    P2M = np.array([[*(ex_ - o), 0], [*(ey_ - o), 0], [*o, 1]]).T
    T2 = np.array([[rel[0, 0], rel[0, 1], rel[0, 3]], [rel[1, 0], rel[1, 1], rel[1, 3]], [0, 0, 1]])
    A = np.linalg.inv(P2M) @ T2 @ P2M
    bev_ex = {name: ex for name, ex in extractors.items() if name != "builtin"}
    bev_ex["builtin"] = get_extractor("builtin", config="bev")
    rows, shown = [], {}
    for name, ex in bev_ex.items():
        f0, f1 = (ex.extract(b.image) for b in bevs)
        m = mutual_nn(f0.descriptors, f1.descriptors)
        err = transfer_errors(f0.keypoints[m[:, 0]], f1.keypoints[m[:, 1]], A)
        still = transfer_errors(f0.keypoints[m[:, 0]], f1.keypoints[m[:, 1]], np.eye(3))  # as if nothing moved
        rows.append(dict(extractor=name, keypoints=len(f0), matches=len(m), within_1_5px=float((err < 1.5).mean()),
                         median_error_px=float(np.median(err)) if len(err) else float("nan"),
                         wrong_but_zero_motion=float(((still < 1.5) & (err >= 1.5)).mean())))
        shown[name] = (f0, f1, m, err < 1.5)
    check = None
    alike = [k for k in bev_ex if k.startswith("alike")]
    if alike:
        k = alike[0]
        f0, f1, m, _ = shown[k]
        rc = PipelineConfig().ransac
        src, dst = cfg.pixel_to_metric(f0.keypoints[m[:, 0]]), cfg.pixel_to_metric(f1.keypoints[m[:, 1]])
        fit = ransac_rigid_2d(src, dst, rc, seed=seed)
        gt_xy = src @ T2[:2, :2].T + T2[:2, 2]
        worst = float(np.max(np.linalg.norm(fit.apply(src) - gt_xy, axis=1)))
        check = dict(extractor=k, n_inliers=int(fit.n_inliers), n_matches=len(m), verified=bool(fit.verified),
                     angle_deg=float(np.degrees(fit.angle)), t_norm=float(fit.translation_norm),
                     gt_angle_deg=float(np.degrees(np.arctan2(T2[1, 0], T2[0, 0]))),
                     gt_t_norm=float(np.linalg.norm(T2[:2, 2])), worst_m=worst, threshold=float(rc.threshold),
                     min_inliers=int(rc.min_inliers), ok=bool(fit.verified and worst <= rc.threshold))
    return rows, shown, check, [b.image for b in bevs]


def _compute(conf: Conf, keep: bool):
    from dynlcd.datasets import KittiOdometry
    from dynlcd.paths import data_root

    root = data_root(conf.data_root)
    extractors, missing = _extractors(conf, root)
    methods = _methods(extractors)
    out: dict = dict(extractors={n: dict(dim=int(e.dim), repr=repr(e)) for n, e in extractors.items()},
                     missing=missing, kitti=None, bev=None, bev_check=None, synth=None)
    figs: dict = {}
    kitti_dir = root / "kitti" / "odometry" / "dataset" if root is not None else None
    if kitti_dir is not None and (kitti_dir / "sequences" / "00" / "image_0" / "000001.png").is_file():
        ds = KittiOdometry(kitti_dir, "00", strict=False)
        n = max(2, min(conf.kitti_frames, 5))
        frames = [ds[i] for i in range(n)]
        images = [_image(f) for f in frames]
        poses = np.stack([_pose(f) for f in frames])
        rows, shown = camera_pairs(images, poses, _p0(ds), methods, conf.seed)
        out["kitti"] = dict(n_frames=n, shape=list(images[0].shape), rows=rows)
        figs["kitti"] = dict(images=images[:2], shown=shown)
        if all(f.scan is not None for f in frames[:2]):
            brows, bshown, check, bev_images = _bev(frames, ds, extractors, conf.seed)
            out["bev"], out["bev_check"] = brows, check
            figs["bev"] = dict(images=bev_images, shown=bshown)
    if conf.synth_root is None:
        return out, (figs if keep else {})
    sds = KittiOdometry(conf.synth_root, "00", strict=False)
    sframes = [sds[i] for i in range(min(conf.synth_frames, len(sds)))]
    simages = [_image(f) for f in sframes]
    srows, sshown = camera_pairs(simages, np.stack([_pose(f) for f in sframes]), _p0(sds), methods, conf.seed)
    out["synth"] = dict(n_frames=len(simages), shape=list(simages[0].shape), rows=srows)
    figs["synth"] = dict(images=simages[:2], shown=sshown)
    return out, (figs if keep else {})


def main(conf: Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         figures: bool = False) -> dict:
    """Run page 20's measurements.

    Returns
    -------
    dict
        ``extractors``, ``missing`` (ALIKE variants without weights),
        ``kitti`` / ``synth`` (``rows``: one per method), ``bev`` (rows),
        ``bev_check`` (the ALIKE BEV pair through the pipeline's RANSAC);
        ``figures`` (arrays for the plots) when ``figures=True``.
    """
    conf = resolve_conf(conf, confs)
    return run_page(NAME, conf, lambda keep: _compute(conf, keep), cache_dir=cache_dir, use_cache=use_cache,
                    figures=figures, inputs=[*weights_inputs(conf.data_root, conf.alike_weights),
                                            *kitti_inputs(conf.data_root, "00", range(max(2, min(conf.kitti_frames, 5)))),
                                            conf.synth_root])


def verdicts(result: dict, conf: Conf) -> list[dict]:
    """Page 20's claims as keyword arguments of :func:`dynlcd.scorecard.claim`, one rule each.

    - "ALIKE is lightweight, suitable for online operation" is *reproduced*
      when ALIKE-t takes at most :data:`REALTIME_S_PER_FRAME` (10 Hz) per
      KITTI frame on this machine's CPU, else it *differs*;
    - "one ALIKE network for image and BEV" is *reproduced* when the BEV
      matches of two consecutive KITTI scans verify and give the motion
      within the RANSAC threshold (``bev_check["ok"]``), else it *differs*.

    No claim without the real KITTI frames.

    Examples
    --------
    >>> rows = [dict(method="alike-t", s_per_frame=0.5), dict(method="OpenCV SIFT", s_per_frame=0.2)]
    >>> [v["status"] for v in verdicts(dict(kitti=dict(rows=rows, n_frames=2), bev_check=None), Conf())]
    ['differs']
    """
    import os

    import torch

    kit, chk = result.get("kitti"), result.get("bev_check")
    cam = {r["method"]: r for r in kit["rows"]} if kit else {}
    out = []
    cores = os.cpu_count()
    if kit and "alike-t" in cam:
        t = cam["alike-t"]["s_per_frame"]
        ok = t <= REALTIME_S_PER_FRAME
        out.append(dict(
            paper="001", item="Sec. 1: ALIKE is lightweight, suitable for online operation",
            paper_value="lightweight, minimises inference delay, suitable for online operation",
            ours=f"ALIKE-t {1 / t:.1f} frames/s on 1241x376 (SIFT {1 / cam['OpenCV SIFT']['s_per_frame']:.1f})",
            data=f"KITTI 00 frames 0..{kit['n_frames'] - 1} (grey 1241x376)",
            settings=f"dynlcd ALIKE-t, threshold 0.2, n_limit 5000, {cores} CPU cores "
                     f"(torch {torch.get_num_threads()} threads), no GPU; bar: <= {REALTIME_S_PER_FRAME} s a frame",
            status="reproduced" if ok else "differs",
            why="" if ok else f"slower than the 10 Hz camera rate on {cores} CPU cores; the paper's hardware "
                              "(likely a GPU) is not available here"))
    if chk:
        k = chk["extractor"]
        bev_row = {r["extractor"]: r for r in result["bev"]}[k]
        why = "" if chk["ok"] else ("too few BEV matches survive RANSAC to verify a pair of consecutive scans"
                                    if not chk["verified"] else
                                    "the BEV matches verify, but the motion they give is off by more than the RANSAC threshold")
        out.append(dict(
            paper="001", item="Sec. 2.1 / Fig. 2: one ALIKE network for image and BEV features",
            paper_value="same feature extraction network on image and BEV",
            ours=(f"{k} on BEV: {chk['n_inliers']}/{chk['n_matches']} RANSAC inliers, recovered motion within "
                  f"{chk['worst_m']:.2f} m of GT ({bev_row['within_1_5px']:.0%} of mutual-NN matches within 1.5 px of "
                  f"GT motion; image pair: {cam[k]['gt_epipolar_2px']:.0%} within 2 px of GT epipolar lines)"),
            data="KITTI 00 scans 0 -> 1, BEV +-40 m at 0.4 m (200x200x3)",
            settings=f"dynlcd.bev default config, {k} threshold 0.2, mutual NN, 2-point RANSAC {chk['threshold']} m / "
                     f">= {chk['min_inliers']} inliers (pipeline default), seed {conf.seed}",
            status="reproduced" if chk["ok"] else "differs", why=why))
    return out
