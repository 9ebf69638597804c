"""k-means: ``dynlcd.clustering.kmeans_centroids`` (scikit-learn) against the former hand-written k-means.

    .venv/bin/python benchmarks/kmeans_speed.py [--samples 20000] [--repeat 3] [--quick]

Two workloads of the library, each on the same sampled data for both:

* NetVLAD centres: unit-normalised 128-D descriptors from a 40-component
  Gaussian mixture, K = 16 and K = 64 (``max_samples = 20000``);
* an ORB vocabulary: 256-bit 0/1 descriptors (noisy copies of 400 binary
  prototypes), K = 256.

The reference is the hand-written k-means++ seeding + Lloyd loop (50
iterations, stop when the assignment no longer changes) the library used
before, kept here as written. Printed per workload: CPU seconds of each (the
process's, all threads: ``time.process_time``), their ratio, and the final
inertia (sum of squared distances to the nearest centre) of each, so the
speed is quoted with the quality it reaches.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from _timing import parse_args  # benchmarks/_timing.py (scripts run from this folder)

from dynlcd.clustering import kmeans_centroids


def former_kmeans(x: np.ndarray, k: int, seed: int, iterations: int = 50) -> np.ndarray:
    """The library's k-means before it called scikit-learn (k-means++ then Lloyd), the reference."""
    x = np.asarray(x, dtype=np.float64)
    rng = np.random.default_rng(seed)
    centres = np.empty((k, x.shape[1]))
    centres[0] = x[rng.integers(len(x))]
    d2 = ((x - centres[0]) ** 2).sum(1)
    for j in range(1, k):
        total = d2.sum()
        idx = rng.integers(len(x)) if total <= 0 else rng.choice(len(x), p=d2 / total)
        centres[j] = x[idx]
        d2 = np.minimum(d2, ((x - centres[j]) ** 2).sum(1))
    labels = None
    for _ in range(iterations):
        dist = (x**2).sum(1)[:, None] - 2 * x @ centres.T + (centres**2).sum(1)[None]
        new = dist.argmin(1)
        if labels is not None and np.array_equal(new, labels):
            break
        labels = new
        for j in range(k):
            members = x[labels == j]
            if len(members):
                centres[j] = members.mean(0)
    return centres.astype(np.float32)


def inertia(x: np.ndarray, c: np.ndarray) -> float:
    x = np.asarray(x, np.float64)
    c = np.asarray(c, np.float64)
    d = (x**2).sum(1)[:, None] - 2 * x @ c.T + (c**2).sum(1)[None]
    return float(np.maximum(d.min(1), 0).sum())


def cpu(fn, repeat: int):
    best, out = float("inf"), None
    for _ in range(max(1, repeat)):
        t = time.process_time()
        out = fn()
        best = min(best, time.process_time() - t)
    return best, out


def workloads(rng, samples: int):
    means = rng.standard_normal((40, 128))
    lab = rng.integers(0, 40, samples)
    x = means[lab] + 0.6 * rng.standard_normal((samples, 128))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    proto = rng.random((400, 256)) < 0.5
    lab = rng.integers(0, 400, samples // 2)
    bits = (proto[lab] ^ (rng.random((samples // 2, 256)) < 0.1)).astype(np.float32)
    return [("NetVLAD centres, K=16", x, 16), ("NetVLAD centres, K=64", x, 64), ("ORB vocabulary, K=256", bits, 256)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    args = parse_args(ap, argv, quick=dict(samples=1200, repeat=1))
    print(f"load average {os.getloadavg()[0]:.2f}; CPU seconds (all threads), best of {args.repeat}")
    rng = np.random.default_rng(args.seed)
    kmeans_centroids(rng.random((50, 4)), 2)  # warm-up: scikit-learn's import is not part of a fit
    for name, x, k in workloads(rng, args.samples):
        t_new, c_new = cpu(lambda x=x, k=k: kmeans_centroids(x, k, seed=args.seed, max_samples=len(x)), args.repeat)
        t_old, c_old = cpu(lambda x=x, k=k: former_kmeans(x, k, args.seed), args.repeat)
        i_new, i_old = inertia(x, c_new), inertia(x, c_old)
        print(f"{name} ({len(x)} x {x.shape[1]}): scikit-learn {t_new:.2f} s, former {t_old:.2f} s, "
              f"ratio former/scikit-learn {t_old / max(t_new, 1e-9):.2f}; inertia {i_new:.6g} vs {i_old:.6g} "
              f"({100 * (i_new - i_old) / i_old:+.2f} %)")


if __name__ == "__main__":
    main()
