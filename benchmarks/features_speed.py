"""Speed of the local-feature extractors beside OpenCV SIFT on the same image.

Images: a KITTI grey frame (1241 x 376) and a 200 x 200 three-channel BEV
image of a KITTI scan (``dynlcd.bev`` default: +-40 m at 0.4 m), both from
the real-data folder; without it, a smoothed-noise image of the same size
stands in (said in the output). Each extractor runs ``--repeat`` times after
one warm-up; the median time is reported as frames per second, and the
ratio to SIFT (``cv2.SIFT_create()``, default settings) measured in the same
process on the same image.

    .venv/bin/python benchmarks/features_speed.py [--data-root DIR] [--weights DIR] [--repeat 5] [--threads N]

The CPU may be shared with other jobs: compare the ratios, not the absolute
numbers, across runs. With other jobs running, ``--threads 1`` can be faster
than two threads that wait on each other.
"""

from __future__ import annotations

import argparse
from functools import partial
from pathlib import Path

import numpy as np
from _timing import median_time, parse_args  # benchmarks/_timing.py (scripts run from this folder)


def _images(root: Path | None):
    import cv2

    seq = None if root is None else root / "kitti/odometry/dataset/sequences/00"
    if seq is not None and (seq / "image_0/000000.png").is_file() and (seq / "velodyne/000000.bin").is_file():
        cam = cv2.imread(str(seq / "image_0/000000.png"), cv2.IMREAD_GRAYSCALE)
        scan = np.fromfile(seq / "velodyne/000000.bin", dtype=np.float32).reshape(-1, 4)
        from dynlcd.bev import point_cloud_to_bev

        bev = point_cloud_to_bev(scan).image
        return {"camera 1241x376 (KITTI 00/000000)": cam, "BEV 200x200x3 (KITTI 00 scan 0)": bev}
    from scipy import ndimage

    rng = np.random.default_rng(0)
    cam = ndimage.gaussian_filter(rng.random((376, 1241)), 2).astype(np.float32)
    cam = (cam - cam.min()) / np.ptp(cam)
    bev = np.repeat((rng.random((200, 200, 1)) < 0.1).astype(np.float32), 3, axis=2)
    print("real data not found: synthetic stand-in images of the same sizes")
    return {"camera 1241x376 (synthetic)": cam, "BEV 200x200x3 (synthetic)": bev}


def main(argv=None) -> int:
    from dynlcd.features import alike_available, get_extractor
    from dynlcd.paths import data_root

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-root", default=None)
    ap.add_argument("--weights", default=None, help="ALIKE weights folder (default: <data-root>/weights/alike)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--variants", default="alike-t", help="comma-separated, e.g. alike-t,alike-n")
    ap.add_argument("--threads", type=int, default=None,
                    help="torch and OpenCV threads (default: their own); on a loaded machine 1 can be faster")
    ap.add_argument("--images", choices=("both", "camera", "bev"), default="both", help="which images to time")
    args = parse_args(ap, argv, quick=dict(repeat=1, images="bev"))

    import cv2
    import torch

    if args.threads:
        torch.set_num_threads(args.threads)
        cv2.setNumThreads(args.threads)

    root = data_root(args.data_root)
    weights = args.weights or (root / "weights" / "alike" if root else None)
    print(f"torch threads: {torch.get_num_threads()}, OpenCV threads: {cv2.getNumThreads()}, repeat {args.repeat}")
    extractors = [get_extractor(v, weights=weights) for v in args.variants.split(",") if alike_available(v, weights)]
    if not extractors:
        print("ALIKE weights not found: timing the builtin extractor only")
    extractors.append(get_extractor("builtin"))
    sift = cv2.SIFT_create()

    for label, img in _images(root).items():
        if args.images != "both" and not label.lower().startswith(args.images):
            continue
        u8 = (np.clip(img, 0, 1) * 255).astype(np.uint8) if img.dtype != np.uint8 else img
        grey8 = u8 if u8.ndim == 2 else cv2.cvtColor(u8, cv2.COLOR_RGB2GRAY)
        t_sift = median_time(partial(sift.detectAndCompute, grey8, None), args.repeat)
        n_sift = len(sift.detect(grey8, None))
        print(f"\n{label}")
        print(f"  {'OpenCV SIFT':<12} {1 / t_sift:7.1f} fps  ({n_sift} keypoints)   reference")
        for ex in extractors:
            def run(ex=ex, img=img):
                ex.clear_cache()  # time the full pipeline, not the dense-map cache
                return ex.extract(img)

            t = median_time(run, args.repeat)
            print(f"  {ex.name:<12} {1 / t:7.1f} fps  ({len(run())} keypoints)   {t_sift / t:5.2f} x SIFT speed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
