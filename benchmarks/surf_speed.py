"""SURF speed: detection + description of one 640x480 image against OpenCV SIFT, same process, CPU time.

    .venv/bin/python benchmarks/surf_speed.py [--data-root DIR] [--repeat N] [--quick]

Uses a KITTI 00 frame resized to 640x480 when the real data is found (else a
smooth synthetic texture). Our SURF runs at OpenCV's defaults (threshold 100
in OpenCV's units, 4 octaves, 3 layers) and at RTAB-Map's (500, 2 layers, at
most 500 keypoints), on the fast path and on the reference path, whose
outputs are checked to be the same bytes. Times are CPU seconds of one
thread (``time.process_time``; OpenCV set to one thread), the best of
``--repeat`` runs taken in turns with SIFT's so that a change of load hits
both; the load average is printed. Prints times and ratios to OpenCV SIFT.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np
from _timing import parse_args  # benchmarks/_timing.py (scripts run from this folder)

from dynlcd.features.grid import GridSurf
from dynlcd.features.surf import Surf
from dynlcd.paths import data_root


def cpu_best(fns: dict, repeat: int) -> tuple[dict, dict]:
    """Best CPU time of each function over ``repeat`` rounds (the functions take turns), and each last result."""
    best = {k: np.inf for k in fns}
    out = {}
    for _ in range(max(1, repeat)):
        for k, fn in fns.items():
            t0 = time.process_time()
            out[k] = fn()
            best[k] = min(best[k], time.process_time() - t0)
    return best, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--size", type=int, nargs=2, default=[640, 480], metavar=("W", "H"))
    args = parse_args(ap, argv, quick=dict(repeat=1, size=[160, 120]))
    size, repeat = tuple(args.size), args.repeat
    root = data_root(args.data_root)
    path = root / "kitti/odometry/dataset/sequences/00/image_0/000000.png" if root is not None else None
    if path is not None and path.is_file():
        img = cv2.resize(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), size, interpolation=cv2.INTER_AREA)
        src = f"KITTI 00 frame 0 resized to {size[0]}x{size[1]}"
    else:
        rng = np.random.default_rng(0)
        tex = cv2.GaussianBlur(rng.random(size[::-1]).astype(np.float32), (0, 0), 2.0)
        img = np.uint8(255 * (tex - tex.min()) / (tex.max() - tex.min()))
        src = f"synthetic texture {size[0]}x{size[1]}"
    cv2.setNumThreads(1)
    print(f"image: {src}; CPU time of one thread, best of {repeat}; load average {os.getloadavg()[0]:.1f} "
          f"(1 min) on {os.cpu_count()} cores")
    sift, orb = cv2.SIFT_create(), cv2.ORB_create(1000)
    ours = {"ours SURF": Surf(), "ours U-SURF": Surf("usurf"), "ours SURF (RTAB-Map)": Surf("rtabmap")}
    fns = {"sift": lambda: sift.detectAndCompute(img, None), "orb": lambda: orb.detectAndCompute(img, None)}
    fns.update({name: (lambda ex=ex: ex.extract(img)) for name, ex in ours.items()})
    t, out = cpu_best(fns, repeat)
    t_sift = t["sift"]
    print(f"  OpenCV SIFT             {1e3 * t_sift:8.1f} ms  {len(out['sift'][0]):5d} keypoints  (reference)")
    print(f"  OpenCV ORB              {1e3 * t['orb']:8.1f} ms  {len(out['orb'][0]):5d} keypoints  ratio {t['orb'] / t_sift:5.2f}")
    for name, ex in ours.items():
        f = out[name]
        ref = Surf(ex.config, fast=False)
        t0 = time.process_time()
        g = ref.extract(img)
        t_ref = time.process_time() - t0
        same = all(getattr(f, k).tobytes() == getattr(g, k).tobytes() for k in ("keypoints", "descriptors", "scores"))
        print(f"  {name:23s} {1e3 * t[name]:8.1f} ms  {len(f):5d} keypoints  ratio {t[name] / t_sift:5.2f}  "
              f"({1e3 * t[name] / max(len(f), 1):.3f} ms / keypoint; reference path {1e3 * t_ref:.0f} ms, "
              f"{'same bytes' if same else 'OUTPUTS DIFFER'})")
    grids = {rows: GridSurf(rows=rows, cols=rows) for rows in (4, 10, 20)}
    tg, og = cpu_best({rows: (lambda g=g: g.extract(img)) for rows, g in grids.items()}, max(1, repeat // 2))
    for rows in grids:
        print(f"  grid {rows:2d}x{rows:<2d} SURF          {1e3 * tg[rows]:8.1f} ms  {len(og[rows]):5d} descriptors "
              f"ratio {tg[rows] / t_sift:5.2f}")


if __name__ == "__main__":
    main()
