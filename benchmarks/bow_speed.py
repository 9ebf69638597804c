"""RTAB-Map-style detector speed: Bayes-filter update per frame against Working-Memory size,
the vectorised transition model against a dense K x K transition matrix, and the vocabulary search.

    .venv/bin/python benchmarks/bow_speed.py [--sizes 100 500 1000 2000] [--desc 64]

Synthetic descriptors (a route of distinct places); all numbers from the same process.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _timing import parse_args  # benchmarks/_timing.py (scripts run from this folder)

from dynlcd.bayes_filter import BayesFilter, RtabmapDetector, TransitionModel
from dynlcd.bow import Vocabulary


def dense_predict(tm: TransitionModel, p_new, ids, post):
    """Naive reference: build the full (K+1) x (K+1) transition matrix and multiply."""
    k = len(ids)
    p0 = tm.prediction[0]
    w = np.asarray(tm.prediction[1:])
    T = np.zeros((k + 1, k + 1))
    T[0, 0] = tm.virtual_prior
    T[1:, 0] = (1 - tm.virtual_prior) / k
    d = np.abs(ids[:, None] - ids[None, :])
    W = np.where(d < len(w), w[np.minimum(d, len(w) - 1)], 0.0)
    T[1:, 1:] = (1 - p0) * W / W.sum(0, keepdims=True)
    T[0, 1:] = p0
    out = T @ np.r_[p_new, post]
    return out[0], out[1:]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 500, 1000, 2000])
    ap.add_argument("--desc", type=int, default=64, help="descriptors per frame (an 8x8 grid)")
    ap.add_argument("--seed", type=int, default=0)
    args = parse_args(ap, argv, quick=dict(sizes=[50, 100], desc=16))
    rng = np.random.default_rng(args.seed)
    tm = TransitionModel()
    print("transition model (prediction step), vectorised vs dense matrix:")
    for k in args.sizes:
        ids = np.arange(k)
        post = rng.random(k)
        post /= 2 * post.sum()
        t0 = time.perf_counter()
        for _ in range(20):
            a = tm.predict(0.5, ids, post)
        t_vec = (time.perf_counter() - t0) / 20
        t0 = time.perf_counter()
        b = dense_predict(tm, 0.5, ids, post)
        t_dense = time.perf_counter() - t0
        err = max(abs(a[0] - b[0]), np.abs(a[1] - b[1]).max())
        print(f"  WM {k:5d}: vectorised {1e3 * t_vec:7.3f} ms, dense {1e3 * t_dense:8.2f} ms, "
              f"ratio {t_dense / t_vec:6.1f}, max |diff| {err:.1e}")
    print(f"full update per frame ({args.desc} descriptors of 64-D) against WM size:")
    places = rng.normal(size=(max(args.sizes) + 20, args.desc, 64)).astype(np.float32)
    det = RtabmapDetector(64, stm_size=10)
    done = 0
    for k in sorted(args.sizes):
        while len(det.wm) < k:
            det.process(places[done])
            done += 1
        times = [det.process(places[done + i] + 0.01)["seconds"] for i in range(5)]
        done += 5
        bf = BayesFilter()
        ids = np.asarray(det.wm)
        s = rng.random(len(ids))
        t0 = time.perf_counter()
        for _ in range(20):
            bf.update(ids, s)
        t_bf = (time.perf_counter() - t0) / 20
        print(f"  WM {len(det.wm):5d}, {len(det.vocabulary):7d} words: update {1e3 * np.median(times):7.1f} ms "
              f"(of which the Bayes filter {1e3 * t_bf:6.2f} ms)")
    q = places[0] + 0.01
    for index in ("brute", "kdtree"):
        voc = Vocabulary(64, index=index, compare_new_together=False)  # one batch, one tree build
        voc.quantize(det.vocabulary.words[:20000], add=True)
        t0 = time.perf_counter()
        voc.knn2(q)
        print(f"  2-NN of {len(q)} descriptors among {len(voc)} words, {index:6s}: {1e3 * (time.perf_counter() - t0):7.1f} ms")


if __name__ == "__main__":
    main()
