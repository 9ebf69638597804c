"""RTAB-Map-style detector speed: scoring Working Memory, word lookup, the filter update and the whole update.

    .venv/bin/python benchmarks/bow_speed.py [--sizes 1000 5000 20000] [--wm 1000 5000] [--desc 64]
                                             [--locations 5000] [--links 500] [--quick]

1. Scoring WM: the incremental inverted index (``dynlcd.bow.InvertedIndex``:
   add the location entering WM, score the query) against the rebuild over
   all of WM that ``dynlcd.bow.similarity`` does, per frame, at each WM size;
   same scores (checked).
2. Word lookup: 2-NN of one image's descriptors, exact brute force against
   the FLANN trees, at growing vocabularies.
3. The Bayes filter update (``dynlcd.bayes_filter.BayesFilter.update``:
   prediction, likelihood, posterior) at ``--locations`` locations with
   ``--links`` loop links, RTAB-Map's incremental prediction
   (``Bayes/FullPredictionUpdate = false``, the default) against the whole
   prediction rebuilt every frame (today's path before, ``= true``), CPU
   time per frame, same posteriors (checked). The route: the last
   ``--links`` locations revisit the first ones, each closing a loop with
   its twin (a revisit, as loops come in a real run); a second row puts the
   links between random pairs instead (every column is then near a link).
   Each row prints how many entries the kept prediction holds and how many
   columns the last frame recomputed: with random links a loop link's zero
   margin joins far parts of the route, every column reaches most of WM, and
   the prediction is dense (RTAB-Map's would be too: its columns are the same).
4. The whole update of ``RtabmapDetector`` (quantise + score + filter +
   memory) per frame at each WM size, on a route whose descriptors come from
   a fixed set of 20k "true" words plus noise (so the vocabulary saturates
   as on real data).

Synthetic data; all numbers from the same process, in CPU time
(``time.process_time``), with the load average printed.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from _timing import parse_args  # benchmarks/_timing.py (scripts run from this folder)

from dynlcd.bayes_filter import BayesFilter, TransitionModel
from dynlcd.bow import InvertedIndex, Signature, Vocabulary, similarity
from dynlcd.rtabmap import RtabmapDetector


def signatures(rng, n, kind, words=100_000, per=64):
    """Bags of ``per`` words: "uniform" over ``words`` (short posting lists, as an NNDR vocabulary
    that keeps growing), or "zipf" (a few stop words in almost every location)."""
    if kind == "zipf":
        return [Signature.from_ids((rng.zipf(1.3, size=per) - 1) % words) for _ in range(n)]
    return [Signature.from_ids(rng.integers(words, size=per)) for _ in range(n)]


def bench_scoring(rng, sizes, frames):
    for kind in ("uniform", "zipf"):
        _bench_scoring(rng, sizes, frames, kind)


def _bench_scoring(rng, sizes, frames, kind):
    print(f"1. scoring WM per frame ({kind} words): incremental inverted index vs rebuild over WM")
    sigs = signatures(rng, max(sizes) + frames, kind)
    idx = InvertedIndex()
    held = 0
    for n in sorted(sizes):
        while held < n:
            idx.add(held, sigs[held])
            held += 1
        t_inc, t_reb, diff = [], [], 0.0
        for f in range(frames):
            q = sigs[held + f]
            t0 = time.process_time()
            idx.add(held, q)  # the location entering WM ...
            ids1 = np.arange(held + 1)
            a = idx.scores(q, ids1)  # ... and the query scored against WM
            t_inc.append(time.process_time() - t0)
            idx.remove(held)
            t0 = time.process_time()
            b = similarity(q, sigs[:held] + [q], "tfidf")
            t_reb.append(time.process_time() - t0)
            diff = max(diff, float(np.abs(a - b).max()))
            assert diff < 1e-9, "incremental and rebuilt scores differ"
        inc, reb = 1e3 * np.median(t_inc), 1e3 * np.median(t_reb)
        print(f"  WM {n:6d}: incremental {inc:7.3f} ms, rebuild {reb:8.2f} ms, ratio {reb / inc:7.1f}, max |diff| {diff:.1e}")


def bench_lookup(rng, sizes, desc):
    print(f"2. word lookup: 2-NN of {desc} descriptors, brute force vs FLANN trees")
    for n in sizes:
        words = rng.normal(size=(n, 64)).astype(np.float32)
        q = words[:desc] + 0.05 * rng.normal(size=(desc, 64)).astype(np.float32)
        out = {}
        for index in ("brute", "flann"):
            v = Vocabulary(64, index=index, compare_new_together=False)
            v.quantize(words)
            v.knn2(q[:2])  # builds the trees outside the timing
            t0 = time.process_time()
            for _ in range(5):
                _, ids = v.knn2(q)
            out[index] = ((time.process_time() - t0) / 5, ids)
        agree = float(np.mean(out["brute"][1][:, 0] == out["flann"][1][:, 0]))
        print(f"  {n:7d} words: brute {1e3 * out['brute'][0]:7.2f} ms, flann {1e3 * out['flann'][0]:6.2f} ms, "
              f"ratio {out['brute'][0] / out['flann'][0]:5.1f}, same nearest word {100 * agree:.0f} %")


def _route_links(rng, n, n_links, layout):
    """Loop links of a route of n locations: the last n_links revisit the first ones, or random pairs."""
    if layout == "revisit":
        pairs = [(t, t - (n - n_links)) for t in range(n - n_links, n)]
    else:
        a = rng.choice(np.arange(n // 2, n), size=n_links, replace=False)
        pairs = [(int(t), int(rng.integers(0, t - 60))) for t in a]
    return pairs


def bench_filter(rng, n, n_links, frames, stm=10):
    print(f"3. Bayes filter update per frame at {n} locations ({n - stm} in WM) and {n_links} loop links: "
          "incremental prediction vs the whole prediction rebuilt (CPU time)")
    for layout in ("revisit", "random"):
        pairs = _route_links(rng, n + frames, n_links, layout)
        filters = {"incremental": BayesFilter(TransitionModel()),
                   "full": BayesFilter(TransitionModel(), full_prediction_update=True)}
        cpu = {k: [] for k in filters}
        diff = 0.0
        for step, t in enumerate(range(n - 2, n + frames)):  # warm up on two frames, then time
            links: dict[int, set[int]] = {}
            for a, b in pairs:
                if a < t:
                    links.setdefault(a, set()).add(b)
                    links.setdefault(b, set()).add(a)
            ids, mem = np.arange(t - stm), np.arange(t)
            scores = rng.random(len(ids)) ** 8
            out = {}
            for name, f in filters.items():
                if layout == "random" and name == "full" and step > 3:
                    continue  # the rebuild is slow here; three frames are enough to time it
                t0 = time.process_time()
                out[name] = f.update(ids, scores, memory=mem, links=links)
                if step >= 2:
                    cpu[name].append(time.process_time() - t0)
            if len(out) == 2:
                diff = max(diff, abs(out["incremental"][0] - out["full"][0]),
                           float(np.abs(out["incremental"][1] - out["full"][1]).max()))
        assert diff < 1e-9, "incremental and full posteriors differ"
        inc, full = 1e3 * np.median(cpu["incremental"]), 1e3 * np.median(cpu["full"])
        n_l = sum(len(v) for v in links.values()) // 2
        kept = filters["incremental"]._incremental
        assert kept is not None
        nnz = int(np.count_nonzero(kept._vals[:kept._end]))  # how dense the kept prediction is
        print(f"  {layout:7s} links ({n_l}): incremental {inc:7.2f} ms, full {full:8.1f} ms, ratio {full / inc:7.1f}, "
              f"max |diff| {diff:.1e}; prediction {nnz} entries ({nnz / len(kept._slot):.0f} per column), "
              f"{kept.recomputed} of {len(kept._slot)} columns recomputed on the last frame")


def bench_detector(rng, sizes, desc, n_words=20_000):
    print(f"4. whole update per frame ({desc} descriptors, vocabulary from {n_words} true words), against WM size")
    protos = rng.normal(size=(n_words, 64)).astype(np.float32)
    det = RtabmapDetector(64, "paper")  # RTAB-Map's Kp/MaxFeatures 500 would make every 64-descriptor image bad
    t = 0
    for n in sorted(sizes):
        while len(det.wm) < n:
            d = protos[rng.integers(n_words, size=desc)] + 0.02 * rng.normal(size=(desc, 64)).astype(np.float32)
            det.process(d)
            t += 1
        times = []
        for _ in range(20):
            d = protos[rng.integers(n_words, size=desc)] + 0.02 * rng.normal(size=(desc, 64)).astype(np.float32)
            t0 = time.process_time()
            det.process(d)
            times.append(time.process_time() - t0)
        print(f"  WM {len(det.wm):6d}, {len(det.vocabulary):6d} words: update {1e3 * np.median(times):7.2f} ms per frame")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 5000, 20000], help="WM sizes (scoring)")
    ap.add_argument("--wm", type=int, nargs="+", default=[1000, 5000], help="WM sizes (whole update; slow to build)")
    ap.add_argument("--words", type=int, nargs="+", default=[10_000, 50_000, 200_000], help="vocabulary sizes")
    ap.add_argument("--desc", type=int, default=64, help="descriptors per frame (an 8x8 grid)")
    ap.add_argument("--frames", type=int, default=20, help="frames timed per WM size")
    ap.add_argument("--locations", type=int, default=5000, help="locations of the filter benchmark")
    ap.add_argument("--links", type=int, default=500, help="loop links of the filter benchmark")
    ap.add_argument("--seed", type=int, default=0)
    args = parse_args(ap, argv, quick=dict(sizes=[100, 300], wm=[100, 300], words=[2000, 5000], frames=3,
                                           locations=400, links=40))
    rng = np.random.default_rng(args.seed)
    print(f"load average {os.getloadavg()[0]:.1f} (1 min) on {os.cpu_count()} cores")
    bench_scoring(rng, args.sizes, args.frames)
    bench_lookup(rng, args.words, args.desc)
    bench_filter(rng, args.locations, args.links, max(args.frames, 5))
    bench_detector(rng, args.wm, args.desc)


if __name__ == "__main__":
    main()
