"""SURF speed: detection + description of one 640x480 image against OpenCV SIFT,
and fixed-partition description of one image.

    .venv/bin/python benchmarks/surf_speed.py [--data-root DIR] [--repeat N]

Uses a KITTI 00 frame resized to 640x480 when the real data is found (else a
smooth synthetic texture). Prints times and ratios from the same process.
"""

from __future__ import annotations

import argparse
from functools import partial

import cv2
import numpy as np
from _timing import best_of, parse_args  # benchmarks/_timing.py (scripts run from this folder)

from dynlcd.features.grid import GridSurf
from dynlcd.features.surf import Surf
from dynlcd.paths import data_root


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--repeat", type=int, default=3)
    args = parse_args(ap, argv, quick=dict(repeat=1))
    root = data_root(args.data_root)
    path = root / "kitti/odometry/dataset/sequences/00/image_0/000000.png" if root is not None else None
    if path is not None and path.is_file():
        img = cv2.resize(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), (640, 480), interpolation=cv2.INTER_AREA)
        src = "KITTI 00 frame 0 resized to 640x480"
    else:
        rng = np.random.default_rng(0)
        tex = cv2.GaussianBlur(rng.random((480, 640)).astype(np.float32), (0, 0), 2.0)
        img = np.uint8(255 * (tex - tex.min()) / (tex.max() - tex.min()))
        src = "synthetic texture 640x480"
    print(f"image: {src}; best of {args.repeat}")
    t_sift, (kp, _) = best_of(lambda: cv2.SIFT_create().detectAndCompute(img, None), args.repeat)
    t_orb, (kpo, _) = best_of(lambda: cv2.ORB_create(1000).detectAndCompute(img, None), args.repeat)
    print(f"  OpenCV SIFT          {1e3 * t_sift:8.1f} ms  {len(kp):5d} keypoints  (reference)")
    print(f"  OpenCV ORB           {1e3 * t_orb:8.1f} ms  {len(kpo):5d} keypoints  ratio {t_orb / t_sift:5.2f}")
    for name, ex in (("ours SURF", Surf()), ("ours U-SURF", Surf("usurf")), ("ours SURF-128", Surf("surf128")),
                     ("ours SURF (RTAB-Map)", Surf("rtabmap"))):
        t, f = best_of(partial(ex.extract, img), args.repeat)
        print(f"  {name:20s} {1e3 * t:8.1f} ms  {len(f):5d} keypoints  ratio {t / t_sift:5.2f}  "
              f"({1e3 * t / max(len(f), 1):.3f} ms / keypoint)")
    for rows in (4, 10, 20, 40):
        g = GridSurf(rows=rows, cols=rows)
        t, f = best_of(partial(g.extract, img), args.repeat)
        print(f"  grid {rows:2d}x{rows:<2d} SURF       {1e3 * t:8.1f} ms  {len(f):5d} descriptors ratio {t / t_sift:5.2f}")


if __name__ == "__main__":
    main()
