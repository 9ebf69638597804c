"""Speed of the evaluation core's I/O and ground truth against plain references.

Run: ``python benchmarks/datasets_speed.py [--frames 5000] [--points 120000]``.

Prints

* reading a KITTI scan through :class:`~dynlcd.datasets.KittiOdometry` (with
  its size and NaN checks) against a bare ``np.fromfile(...).reshape(-1, 4)``
  on the same file, and their ratio;
* :func:`dynlcd.groundtruth.loop_pairs` on a synthetic ``--frames``-frame
  trajectory (three laps of a town loop, 4 m / 50 frames) against a naive
  O(N²) version (one distance row per query), checked equal, and the ratio.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from _timing import best_of, parse_args  # benchmarks/_timing.py (scripts run from this folder)

from dynlcd.datasets import KittiOdometry
from dynlcd.groundtruth import loop_pairs


def naive_loop_pairs(x, radius, min_gap):
    """O(N²): for each query, distances to every earlier frame."""
    pairs = []
    for i in range(len(x)):
        j_max = i - int(min_gap)  # j < i - min_gap  <=>  j <= i - min_gap - 1
        if j_max <= 0:
            continue
        d = np.linalg.norm(x[:j_max] - x[i], axis=1)
        for j in np.flatnonzero(d <= radius):
            pairs.append((i, j))
    return np.asarray(pairs, dtype=np.int64).reshape(-1, 2)


def town_trajectory(n, laps=3.0, seed=0):
    """A closed 400 m × 250 m loop driven ``laps`` times, with lateral noise."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0, laps, n) % 1.0
    a = 2 * np.pi * s
    x = np.c_[200 * np.cos(a), 125 * np.sin(a), np.zeros(n)]
    return x + rng.normal(scale=0.5, size=x.shape) * [1, 1, 0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=5000)
    ap.add_argument("--points", type=int, default=120_000)
    args = parse_args(ap, argv, quick=dict(frames=600, points=5000))

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        seq = root / "sequences" / "00"
        (seq / "velodyne").mkdir(parents=True)
        (seq / "times.txt").write_text("0.0\n")
        path = seq / "velodyne" / "000000.bin"
        np.random.default_rng(0).normal(size=(args.points, 4)).astype(np.float32).tofile(path)
        ds = KittiOdometry(root, 0)
        t_ours, a = best_of(lambda: ds.scan(0), 21)
        t_ref, b = best_of(lambda: np.fromfile(path, dtype=np.float32).reshape(-1, 4), 21)
        assert np.array_equal(a, b)
        print(f"scan read ({args.points} points): KittiOdometry.scan {t_ours * 1e3:.3f} ms, "
              f"np.fromfile {t_ref * 1e3:.3f} ms, ratio {t_ours / t_ref:.2f}")

    x = town_trajectory(args.frames)
    loop_pairs(x[:100])  # import scipy once, outside the timing
    t_kd, gt = best_of(lambda: loop_pairs(x, 4.0, 50), 5)
    t_naive, ref = best_of(lambda: naive_loop_pairs(x, 4.0, 50), 1)
    assert np.array_equal(gt.pairs, ref[np.lexsort((ref[:, 1], ref[:, 0]))])
    print(f"loop_pairs ({args.frames} frames, 4 m / 50 frames, {gt.n_loop_queries} loop queries, "
          f"{len(gt.indices)} pairs): KD-tree {t_kd * 1e3:.1f} ms, naive O(N^2) {t_naive * 1e3:.1f} ms, "
          f"ratio {t_naive / t_kd:.1f}x; under 1 s: {t_kd < 1.0}")


if __name__ == "__main__":
    main()
