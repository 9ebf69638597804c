"""SURF speed: detection + description of one 640x480 image against OpenCV SIFT, same process.

    .venv/bin/python benchmarks/surf_speed.py [--data-root DIR] [--repeat N] [--quick]

Uses a KITTI 00 frame resized to 640x480 when the real data is found (else a
smooth synthetic texture). Our SURF runs at OpenCV's default threshold (100,
OpenCV's units), on the fast path and on the reference path, whose outputs
are checked to be the same bytes. Prints times and ratios to OpenCV SIFT.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np
from _timing import best_of, parse_args  # benchmarks/_timing.py (scripts run from this folder)

from dynlcd.features.grid import GridSurf
from dynlcd.features.surf import Surf
from dynlcd.paths import data_root


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--repeat", type=int, default=5)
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
    print(f"image: {src}; best of {repeat}")
    t_sift, (kp, _) = best_of(lambda: cv2.SIFT_create().detectAndCompute(img, None), repeat)
    t_orb, (kpo, _) = best_of(lambda: cv2.ORB_create(1000).detectAndCompute(img, None), repeat)
    print(f"  OpenCV SIFT             {1e3 * t_sift:8.1f} ms  {len(kp):5d} keypoints  (reference)")
    print(f"  OpenCV ORB              {1e3 * t_orb:8.1f} ms  {len(kpo):5d} keypoints  ratio {t_orb / t_sift:5.2f}")
    for name, ex, ref in (("ours SURF", Surf(), Surf(fast=False)), ("ours U-SURF", Surf("usurf"), Surf("usurf", fast=False)),
                          ("ours SURF (RTAB-Map)", Surf("rtabmap"), Surf("rtabmap", fast=False))):
        t, f = best_of(lambda ex=ex: ex.extract(img), repeat)
        t_ref, g = best_of(lambda ref=ref: ref.extract(img), 1)
        same = all(getattr(f, k).tobytes() == getattr(g, k).tobytes() for k in ("keypoints", "descriptors", "scores"))
        print(f"  {name:23s} {1e3 * t:8.1f} ms  {len(f):5d} keypoints  ratio {t / t_sift:5.2f}  "
              f"({1e3 * t / max(len(f), 1):.3f} ms / keypoint; reference path {1e3 * t_ref:.0f} ms, "
              f"{'same bytes' if same else 'OUTPUTS DIFFER'})")
    for rows in (4, 10, 20):
        g = GridSurf(rows=rows, cols=rows)
        t, f = best_of(lambda g=g: g.extract(img), repeat)
        print(f"  grid {rows:2d}x{rows:<2d} SURF          {1e3 * t:8.1f} ms  {len(f):5d} descriptors ratio {t / t_sift:5.2f}")


if __name__ == "__main__":
    main()
