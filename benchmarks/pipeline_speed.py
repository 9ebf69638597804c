"""Per-stage speed of the seed 001 pipeline on KITTI-size frames: today's path vs the real-time one.

Both run frame by frame (:meth:`dynlcd.pipeline.LoopPipeline.stream`, which
gives the batch run's result with fixed NetVLAD centres) on the same frames in
this process:

- today: the ``fused`` preset (the book's tables): ALIKE's dense head on the
  full-resolution camera image, every BEV rotation of every frame; torch with
  1 or 2 intra-op threads;
- real time: ``fused-realtime``: the sparse head on the half-resolution
  camera image, one rotation per verified pair from the odometry yaw; at 2
  threads the camera encoder runs on a second thread beside the BEV path
  (one torch thread each).

Frames: a synthetic KITTI-size frame (1241x376 textured camera image, a
120k-point scan) and the real KITTI 00 frames when ``--data-root`` has them.
Every timed frame retrieves among the earlier ones and verifies
``verify_top`` candidates; the odometry yaw alternates 0 / 180 degrees every
two frames, so about half of the pairs need the reverse rotation. Prints the
median seconds per stage and per frame, the ratios today / real time, and
our 2-point RANSAC vs ``cv2.estimateAffinePartial2D`` on the same matches.
On a loaded machine the wall times are inflated; the CPU seconds per frame
(this process, all threads) are what a quiet machine's one-thread run would
take, roughly.

Usage::

    python benchmarks/pipeline_speed.py [--data-root DATA_DIR] [--frames 10] [--threads 1 2]

Without the ALIKE weights it times the built-in extractor (``fast``, the
real-time side only changes the rotation search) and says so.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import dataclass, replace

import numpy as np
from _timing import median_time, parse_args  # benchmarks/_timing.py (scripts run from this folder)


@dataclass
class _Frame:
    index: int
    scan: np.ndarray
    image_0: np.ndarray | None = None
    image_2: np.ndarray | None = None


def _synthetic(rng) -> tuple[_Frame, dict]:
    import cv2

    scan = np.c_[rng.uniform(-60, 60, (120000, 2)), rng.uniform(-1.7, 2, 120000), rng.random(120000)].astype(np.float32)
    img = cv2.GaussianBlur((rng.random((376, 1241, 3)) * 255).astype(np.uint8), (0, 0), 2.0)
    P = np.array([[718.856, 0, 607.19, 0], [0, 718.856, 185.22, 0], [0, 0, 1, 0]])
    # LiDAR x forward, y left, z up -> camera x right, y down, z forward
    Tr = np.array([[0, -1, 0, 0], [0, 0, -1, -0.08], [1, 0, 0, -0.27], [0, 0, 0, 1.0]])
    return _Frame(0, scan, image_2=img), {"P2": P, "P0": P, "Tr": Tr}


def _kitti(root) -> tuple[list[_Frame], dict] | None:
    import cv2

    from dynlcd.datasets.kitti import read_kitti_calib

    seq = root / "kitti" / "odometry" / "dataset" / "sequences" / "00"
    frames = []
    for i in range(5):
        p, q = seq / "velodyne" / f"{i:06d}.bin", seq / "image_0" / f"{i:06d}.png"
        if p.is_file() and q.is_file():
            frames.append(_Frame(i, np.fromfile(p, np.float32).reshape(-1, 4), image_0=cv2.imread(str(q), cv2.IMREAD_GRAYSCALE)))
    return (frames, read_kitti_calib(seq / "calib.txt")) if frames else None


def _poses(n: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    flip = (np.arange(n) // 2) % 2 == 1
    T[flip, 0, 0] = T[flip, 1, 1] = -1.0  # 180 degrees of yaw
    T[:, 0, 3] = 0.3 * np.arange(n)
    return T


def _stream(pipe, cfg, layer, frames, calib, n: int, threads: int, parallel: bool) -> list[dict]:
    """Per-frame stage seconds of ``n`` frames (cycling ``frames``), the first ``verify_top`` not kept."""
    import torch

    torch.set_num_threads(threads)
    poses = _poses(n)
    out = []
    with pipe.online(layer, calib=calib, config=cfg, parallel=parallel) as det:
        for i in range(n):
            f = frames[i % len(frames)]
            if hasattr(pipe.extractor, "clear_cache"):
                pipe.extractor.clear_cache()  # a stream never sees the same image twice: no cached maps
            c0 = time.process_time()
            step = det.step(f, poses[i])
            cpu = time.process_time() - c0  # CPU seconds of this process (both threads)
            if i > cfg.verify_top:  # every candidate slot filled
                out.append(dict(step.seconds, cpu=cpu))
    return out


def _wall(s: dict) -> float:
    return sum(v for k, v in s.items() if k != "cpu")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", default=None, help="shared data folder (default: dynlcd.paths.data_root())")
    ap.add_argument("--frames", type=int, default=10, help="frames streamed per setting (the first few not timed)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch thread counts to time")
    ap.add_argument("--synthetic", action="store_true",
                    help="ignore the real data and the ALIKE weights (synthetic frame, built-in extractor)")
    args = parse_args(ap, argv, quick=dict(frames=8, synthetic=True, threads=[1, 2]))

    import cv2
    import torch

    from dynlcd.features import alike_available
    from dynlcd.features.matching import mutual_nn
    from dynlcd.paths import data_root
    from dynlcd.pipeline import PIPELINE_PRESETS, LoopPipeline
    from dynlcd.pipeline.online import STAGES
    from dynlcd.verify import RansacConfig, ransac_rigid_2d

    try:
        root = None if args.synthetic else data_root(args.data_root)
    except FileNotFoundError:
        root = None
    weights = root / "weights" / "alike" if root is not None and alike_available("alike-t", root / "weights" / "alike") else None
    rng = np.random.default_rng(0)
    if weights is not None:
        today, fast = PIPELINE_PRESETS["fused"], PIPELINE_PRESETS["fused-realtime"]
    else:
        print("ALIKE weights not found: timing the built-in extractor (fast) instead")
        today = PIPELINE_PRESETS["fast"]
        fast = replace(today, name="fast-realtime", rotation_search="odometry")
    # every frame after the first verify_top has verify_top earlier candidates
    today, fast = (replace(c, exclusion=0, vocab_frames=1) for c in (today, fast))
    load = os.getloadavg()
    print(f"load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} on {os.cpu_count()} CPUs; presets "
          f"{today.name} vs {fast.name}; {args.frames} frames per setting")
    sets = [("synthetic KITTI-size", *(lambda fc: ([fc[0]], fc[1]))(_synthetic(rng)))]
    real = _kitti(root) if root is not None and not args.synthetic else None
    if real is not None:
        sets.append((f"real KITTI 00 ({len(real[0])} frames)", *real))
    pipes = {c.name: LoopPipeline(c, weights=weights) for c in (today, fast)}
    keep = None
    for label, frames, calib in sets:
        f0 = frames[0]
        scan = f0.scan
        img = f0.image_0 if f0.image_0 is not None else f0.image_2
        print(f"\n== {label}: scan {scan.shape[0]} points, camera {img.shape[1]}x{img.shape[0]}, "
              f"extractor {pipes[today.name].extractor.name}, top_k {today.top_k}, rotations {today.rotations}")
        feats = pipes[today.name].frame_features(f0, calib)[0]
        layer = pipes[today.name].fit_vocabulary([feats])
        keep = keep or feats
        res: dict[tuple[str, int], list[dict]] = {}
        for threads in args.threads:
            for c in (today, fast):
                parallel = c is fast and threads >= 2
                res[c.name, threads] = _stream(pipes[c.name], c, layer, frames, calib, args.frames, threads, parallel)
        cols = [(c.name, t) for t in args.threads for c in (today, fast)]
        head = " ".join(f"{n[:14]}@{t}".rjust(17) for n, t in cols)
        print(f"{'stage (median s/frame)':24s} {head} " + " ".join(f"{'ratio@' + str(t):>9s}" for t in args.threads))
        for stage in (*STAGES, "frame"):
            med = {}
            for key in cols:
                vals = [_wall(s) if stage == "frame" else s[stage] for s in res[key]]
                med[key] = statistics.median(vals)
            ratios = " ".join(f"{med[today.name, t] / med[fast.name, t]:9.2f}" if med[fast.name, t] > 1e-6 else f"{'-':>9s}"
                              for t in args.threads)
            print(f"{stage:24s} " + " ".join(f"{med[k]:17.4f}" for k in cols) + " " + ratios)
        for t in args.threads:
            a = statistics.median(_wall(s) for s in res[today.name, t])
            b = statistics.median(_wall(s) for s in res[fast.name, t])
            ca = statistics.median(s["cpu"] for s in res[today.name, t])
            cb = statistics.median(s["cpu"] for s in res[fast.name, t])
            print(f"{label}, {t} thread(s): median per frame {today.name} {1e3 * a:.1f} ms, {fast.name} {1e3 * b:.1f} ms, "
                  f"ratio today/real-time {a / b:.2f}; {fast.name} {'meets' if b <= 0.1 else 'misses'} 100 ms "
                  f"(load average {os.getloadavg()[0]:.1f}); CPU per frame {1e3 * ca:.1f} ms, {1e3 * cb:.1f} ms")
    torch.set_num_threads(1)

    # our RANSAC vs OpenCV on the same matches
    cand_xy = keep.xy + [3.0, 0.5]
    m = mutual_nn(keep.desc, keep.desc)
    src, dst = keep.xy[m[:, 0]], cand_xy[m[:, 1]]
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
