"""Per-stage speed of the seed 001 pipeline on one KITTI-size frame, and our RANSAC vs OpenCV.

Stages: BEV rasterisation, ALIKE on the BEV image, ALIKE on the camera image
(describe_at the projected BEV keypoints), dynamic suppression (one step),
NetVLAD aggregation, retrieval against a 1,000-frame map, and geometric
verification of the top candidates. Prints seconds per frame and frames per
second per stage, the end-to-end rate against the 10 Hz LiDAR goal, and the
ratio of our 2-point RANSAC to ``cv2.estimateAffinePartial2D`` on the same
matches (same process, same data).

Usage::

    python benchmarks/pipeline_speed.py --data-root DATA_DIR [--repeat 5] [--threads 1]

Without the real data (or the ALIKE weights) it uses a synthetic scan and the
built-in extractor and says so.
"""

from __future__ import annotations

import argparse

import numpy as np
from _timing import median_time, parse_args  # benchmarks/_timing.py (scripts run from this folder)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", default=None, help="shared data folder (default: dynlcd.paths.data_root())")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--map-size", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    ap.add_argument("--synthetic", action="store_true",
                    help="ignore the real data and the ALIKE weights (synthetic scan, built-in extractor)")
    args = parse_args(ap, argv, quick=dict(repeat=1, map_size=100, synthetic=True))
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)

    import cv2

    from dynlcd.bev import align_to_camera, point_cloud_to_bev
    from dynlcd.datasets.kitti import read_kitti_calib
    from dynlcd.dynamics import DynamicSuppressor
    from dynlcd.features import alike_available
    from dynlcd.features.matching import mutual_nn
    from dynlcd.paths import data_root
    from dynlcd.pipeline import PIPELINE_PRESETS, LoopPipeline
    from dynlcd.retrieval import search
    from dynlcd.verify import RansacConfig, ransac_rigid_2d

    try:
        root = None if args.synthetic else data_root(args.data_root)
    except FileNotFoundError:
        root = None
    rng = np.random.default_rng(0)
    scan = image = calib = None
    weights = None
    if root is not None:
        seq = root / "kitti" / "odometry" / "dataset" / "sequences" / "00"
        p = seq / "velodyne" / "000000.bin"
        if p.is_file():
            scan = np.fromfile(p, np.float32).reshape(-1, 4)
            image = cv2.imread(str(seq / "image_0" / "000000.png"), cv2.IMREAD_GRAYSCALE)
            calib = read_kitti_calib(seq / "calib.txt")
        if alike_available("alike-t", root / "weights" / "alike"):
            weights = root / "weights" / "alike"
    if scan is None:
        why = "--synthetic" if args.synthetic else "real KITTI scan not found"
        print(f"{why}: using a synthetic 120k-point scan and a blank 1241x376 image")
        scan = np.c_[rng.uniform(-60, 60, (120000, 2)), rng.uniform(-1.7, 2, 120000), rng.random(120000)].astype(np.float32)
        image = np.zeros((376, 1241), np.uint8)
        calib = None
    cfg = PIPELINE_PRESETS["fused"] if weights is not None else PIPELINE_PRESETS["fast"]
    if weights is None:
        print("ALIKE weights not found: timing the built-in extractor instead")
    pipe = LoopPipeline(cfg, weights=weights)
    ex = pipe.extractor
    print(f"scan {scan.shape[0]} points, image {image.shape}, extractor {ex.name}, top_k {cfg.top_k}, "
          f"rotations {cfg.rotations}, map {args.map_size} frames")

    rows = []
    bev = point_cloud_to_bev(scan, pipe.bev_config)
    rows.append(("BEV rasterisation", median_time(lambda: point_cloud_to_bev(scan, pipe.bev_config), args.repeat)))
    def bev_once():
        if hasattr(ex, "_cache"):
            ex._cache = None  # force the network to run (ALIKE caches the last image)
        pipe._bev_features(bev.image)

    rows.append(("ALIKE on BEV (1 rotation)", median_time(bev_once, args.repeat)))
    xy, pix, desc = pipe._bev_features(bev.image)
    if calib is not None:
        al = align_to_camera(bev, calib["P0"], calib["Tr"], image.shape, bev_xy=pix)
        uv = al.uv[al.valid].astype(np.float32)

        def img_branch():
            if hasattr(ex, "_cache"):
                ex._cache = None  # force the network to run on the image
            ex.describe_at(image, uv)

        rows.append(("ALIKE on image + describe_at", median_time(img_branch, args.repeat)))
        valid = np.asarray(al.valid, bool)
        f_img = np.zeros_like(desc)
        f_img[valid] = ex.describe_at(image, uv)
    else:
        valid = np.zeros(len(desc), bool)
        f_img = np.zeros_like(desc)
    sup = DynamicSuppressor("default", bev=pipe.bev_config)
    T = np.eye(4)

    def suppress():
        T[0, 3] += 0.5
        sup.step(pix, desc, f_img, valid, T)

    rows.append(("suppression step", median_time(suppress, args.repeat)))
    from dynlcd.pipeline import FrameFeatures, verify_pair

    pipe.fit_vocabulary([FrameFeatures(xy, pix, desc, f_img, valid)])
    w = np.ones(len(desc))
    rows.append(("NetVLAD", median_time(lambda: pipe.netvlad.describe(desc, w), args.repeat)))
    g = pipe.netvlad.describe(desc, w)
    db = rng.normal(size=(args.map_size, g.size)).astype(np.float32)
    db = np.vstack([db, g[None]])
    rows.append((f"retrieval vs {args.map_size} frames", median_time(
        lambda: search(db, k=cfg.k, exclusion=cfg.exclusion, queries=[len(db) - 1]), args.repeat)))
    # verification: the query at every rotation vs verify_top candidates (here: itself, shifted)
    rotated = [pipe._rotated_features(bev.image, a) for a in pipe.angles[1:]]
    rows.append((f"ALIKE on BEV ({cfg.rotations - 1} more rotations)",
                 median_time(lambda: [pipe._rotated_features(bev.image, a) for a in pipe.angles[1:]], max(1, args.repeat // 2))))
    qf = [FrameFeatures(xy, pix, desc, f_img, valid)] + rotated
    cand = FrameFeatures(xy + [3.0, 0.5], pix, desc, f_img, valid)
    rows.append((f"verify {cfg.verify_top} candidates", median_time(
        lambda: [verify_pair(qf, cand, cfg.ransac, angles=pipe.angles) for _ in range(cfg.verify_top)], args.repeat)))

    total = sum(t for _, t in rows)
    print(f"\n{'stage':40s} {'s/frame':>9s} {'fps':>8s} {'share':>6s}")
    for name, t in rows:
        print(f"{name:40s} {t:9.4f} {1 / t:8.1f} {100 * t / total:5.1f}%")
    print(f"{'end to end':40s} {total:9.4f} {1 / total:8.1f}   (goal: 10 Hz LiDAR -> 0.1 s/frame: "
          f"{'met' if total <= 0.1 else f'{total / 0.1:.1f}x too slow'})")

    # our RANSAC vs OpenCV on the same matches
    m = mutual_nn(qf[0].desc, cand.desc)
    src, dst = qf[0].xy[m[:, 0]], cand.xy[m[:, 1]]
    noisy = dst + 0.05 * rng.normal(size=dst.shape)
    out = rng.random(len(noisy)) < 0.4
    noisy[out] = rng.uniform(-40, 40, (out.sum(), 2))
    rc = RansacConfig(threshold=0.8, iterations=500, min_inliers=10)
    t_ours = median_time(lambda: ransac_rigid_2d(src, noisy, rc, seed=0), 20)
    s32, d32 = src.astype(np.float32), noisy.astype(np.float32)
    t_cv = median_time(lambda: cv2.estimateAffinePartial2D(s32, d32, method=cv2.RANSAC, ransacReprojThreshold=0.8,
                                                       maxIters=500, confidence=0.999), 20)
    ours = ransac_rigid_2d(src, noisy, rc, seed=0)
    M, inl = cv2.estimateAffinePartial2D(s32, d32, method=cv2.RANSAC, ransacReprojThreshold=0.8, maxIters=500)
    print(f"\nRANSAC on {len(src)} matches (40 % outliers): ours {1e3 * t_ours:.2f} ms, "
          f"OpenCV estimateAffinePartial2D {1e3 * t_cv:.2f} ms, ratio ours/OpenCV {t_ours / t_cv:.2f}; "
          f"inliers ours {ours.n_inliers}, OpenCV {int(inl.sum()) if inl is not None else 0}, "
          f"t ours {np.round(ours.t, 2)}, OpenCV {np.round(M[:, 2], 2) if M is not None else None}")


if __name__ == "__main__":
    main()
