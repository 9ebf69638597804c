"""ROMS solvers at equal certified gap: the fast ADMM solver against cvxpy/Clarabel, Algorithm 1 and the active set.

Protocol (issue 25), all tolerances fixed here before anything runs:

* **features**: the shared Nordland route, summer frames are the map, winter
  frames the queries, each frame downsampled to 16×8 pixels and
  patch-normalised (``dynlcd.descriptors.Intensity(size=(16, 8))``, m = 128);
  groups of s = 10 consecutive templates;
* **part 1**: the first ``--n`` (1,000) map frames are the templates; ``--queries``
  (5) query windows start at random offsets inside them (seeded). Per query,
  in this process and on one BLAS thread: cvxpy/Clarabel (its default
  tolerances), the fast solver (``dynlcd.roms.solve_roms_fast``),
  Algorithm 1 (``solve_roms``) and the active-set IRLS (``solve_roms_active``),
  the last three stopped at a certified relative gap of ``--gap`` (1e-4).
  Clarabel's answer is certified too: its relative distance to the fast
  solver's dual lower bound (``cvx cert``) bounds its own gap;
* **part 2**: the whole map (1,788 frames) against ``--queries`` random s = 10
  windows for each regulariser version and λ fraction (λ1 = f λ1_max,
  λ2 = f λ2_max of that query, ``dynlcd.roms.lambda_max``), cold starts;
  then the same windows solved as a sliding sequence (warm starts). Each
  query is solved twice in this process: as the experiments call it (the
  second-order finish on: :mod:`dynlcd.roms.newton` for ℓ2,1 and G1,
  :mod:`dynlcd.roms.polish` for full ROMS) and
  with ``newton=False`` (the ADMM alone), at the same ``--gap``.

Times are CPU seconds of this process (``time.process_time``), one BLAS
thread; the CPU model, BLAS and load average are printed first. Ratios are
cvxpy (or the other solver) time / fast solver time, per query.

Usage::

    python benchmarks/roms_vs_cvxpy.py                  # the protocol above (about 15 min on 2 busy cores)
    python benchmarks/roms_vs_cvxpy.py --skip-slow      # without Algorithm 1 and the active set in part 1
    python benchmarks/roms_vs_cvxpy.py --quick          # tiny random problems, a smoke run (the tests)
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from _timing import parse_args  # benchmarks/_timing.py (scripts run from this folder)

FRACS = (0.01, 0.05, 0.2, 0.5)


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def blas_info() -> str:
    from threadpoolctl import threadpool_info

    libs = [f"{d.get('internal_api')} {d.get('version')} ({d.get('num_threads')} threads)" for d in threadpool_info()
            if d.get("user_api") == "blas"]
    return ", ".join(libs) or "unknown BLAS"


def random_features(n_map: int, m: int, seed: int):
    """Random unit templates, correlated along the route, and noisy queries aligned by index."""
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.standard_normal((n_map, m)), axis=0) * 0.3 + rng.standard_normal((n_map, m))
    Xs = walk / np.linalg.norm(walk, axis=1, keepdims=True)
    Xw = Xs + 0.5 * rng.standard_normal((n_map, m)) / np.sqrt(m)
    return Xs, Xw / np.linalg.norm(Xw, axis=1, keepdims=True)


def nordland_features(size=(16, 8)):
    """Summer (map) and winter (query) rows of the shared Nordland subset, 16×8 patch-normalised intensities."""
    from dynlcd import descriptors as dd
    from dynlcd.datasets import get_dataset
    from dynlcd.paths import data_root

    root = data_root(None)
    if root is None or not (os.path.isdir(os.path.join(root, "nordland", "summer"))):
        raise FileNotFoundError(f"no nordland/summer under the data root {root!r}")
    ds = get_dataset("nordland", os.path.join(root, "nordland"))
    d = dd.Intensity(size=size)
    n = len(ds)
    return (d.describe([ds["summer"].image(i) for i in range(n)]),
            d.describe([ds["winter"].image(i) for i in range(n)]))


def cpu(fn, *a, **kw):
    """CPU seconds of ``fn(*a, **kw)`` in this process, and its result."""
    t0 = time.process_time()
    out = fn(*a, **kw)
    return time.process_time() - t0, out


def main(argv=None):
    from threadpoolctl import threadpool_limits

    from dynlcd import roms

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000, help="templates of part 1 (first n map frames)")
    ap.add_argument("--s", type=int, default=10, help="query frames = templates per group")
    ap.add_argument("--queries", type=int, default=5, help="random query windows per setting")
    ap.add_argument("--variant", default="full", choices=roms.VARIANTS, help="regulariser version of part 1")
    ap.add_argument("--frac", type=float, default=0.1, help="λ / λ_max of part 1")
    ap.add_argument("--fracs", type=float, nargs="+", default=list(FRACS), help="λ / λ_max grid of part 2")
    ap.add_argument("--gap", type=float, default=1e-4, help="certified relative duality gap every solver stops at")
    ap.add_argument("--variants", nargs="+", default=list(roms.VARIANTS), choices=roms.VARIANTS,
                    help="regulariser versions of part 2")
    ap.add_argument("--map-n", type=int, default=1788, help="templates of part 2 (the whole map)")
    ap.add_argument("--random", action="store_true", help="random features instead of Nordland")
    ap.add_argument("--pca", type=int, default=128, help="feature dimension of --random")
    ap.add_argument("--skip-slow", action="store_true", help="part 1 without Algorithm 1 and the active set")
    ap.add_argument("--part", choices=("1", "2", "both"), default="both", help="run part 1, part 2 or both")
    ap.add_argument("--seed", type=int, default=0)
    args = parse_args(ap, argv, quick=dict(n=40, map_n=60, queries=2, random=True, pca=16, fracs=[0.05, 0.3]))

    if args.random:
        Xs, Xw = random_features(max(args.n, args.map_n), args.pca, args.seed)
        what = f"random features, m = {args.pca}"
    else:
        Xs, Xw = nordland_features()
        what = "Nordland summer map / winter queries, 16x8 patch-normalised intensities, m = 128"
    s, gap_tol = args.s, args.gap
    print(f"CPU: {cpu_model()} ({os.cpu_count()} logical); {blas_info()}; timed with 1 BLAS thread; "
          f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{what}; s = {s}, groups of {s}; every solver stops at certified relative gap <= {gap_tol:g}; "
          f"CPU seconds per query (time.process_time)")
    rng = np.random.default_rng(args.seed)
    with threadpool_limits(1):
        # ---------------------------------------------------------- part 1: n templates, all solvers
        if args.part in ("1", "both"):
            _part1(args, roms, Xs, Xw, rng)
        else:
            rng.choice(2, size=1)  # keep part 2's offsets those of a full run
        if args.part in ("2", "both"):
            _part2(args, roms, Xs, Xw, rng)


def _map(roms, Xs, n, s, queries, rng):
    """The first ``n`` map frames as D (m, n), its groups of ``s``, the prepared map (and its CPU seconds) and the
    sorted random query offsets inside it."""
    n = min(n, len(Xs))
    D = np.ascontiguousarray(Xs[:n].T)
    g = roms.contiguous_groups(n, s)
    t_prep, M = cpu(roms.RomsMap, D, g)
    offsets = np.sort(rng.choice(n - s + 1, size=min(queries, n - s + 1), replace=False))
    return n, D, g, t_prep, M, offsets


def _part1(args, roms, Xs, Xw, rng):
    s, gap_tol = args.s, args.gap
    n, D, g, t_prep, M, offsets = _map(roms, Xs, args.n, s, args.queries, rng)
    print(f"\npart 1: n = {n} templates, {args.variant} at lambda = {args.frac:g} lambda_max, queries at "
          f"{offsets.tolist()}; map preparation (D D^T and its eigendecomposition) {1e3 * t_prep:.1f} ms, once")
    ratios = {"cvxpy": [], "irls": [], "active": []}
    for q in offsets:
        B = np.ascontiguousarray(Xw[q:q + s].T)
        l1m, l2m = roms.lambda_max(D, B, g)
        lam1, lam2 = roms.variant_lambdas(args.variant, args.frac * l1m, args.frac * l2m)
        t_cvx, (_, f_cvx) = cpu(roms.solve_roms_cvxpy, D, B, g, lam1, lam2)
        t_fast, r = cpu(M.solve, B, lam1, lam2, gap_tol=gap_tol, warn=False)  # as the experiments call it
        dual = r.final_objective * (1 - r.gap)  # the fast solver's certified lower bound on the optimum
        cvx_cert = (f_cvx - dual) / f_cvx
        line = (f"q {q:>5}  cvxpy {t_cvx:7.2f} s (cvx cert {cvx_cert:8.1e})  fast {t_fast:7.3f} s "
                f"({r.iterations} it, gap {r.gap:.1e}) {r.method:<11}")
        ratios["cvxpy"].append(t_cvx / t_fast)
        if not args.skip_slow:
            t_irls, ri = cpu(roms.solve_roms, D, B, g, lam1, lam2, gap_tol=gap_tol, max_iter=20000, warn=False)
            t_act, ra = cpu(roms.solve_roms_active, D, B, g, lam1, lam2, tol=gap_tol, max_iter=20000,
                              warn=False)
            line += (f"  irls {t_irls:7.2f} s ({ri.iterations} it, gap {ri.gap:.1e})  active {t_act:7.2f} s "
                     f"({ra.iterations} it, gap {ra.gap:.1e})")
            ratios["irls"].append(t_irls / t_fast)
            ratios["active"].append(t_act / t_fast)
        print(line + f"  ratio cvxpy/fast {t_cvx / t_fast:.1f}", flush=True)
    for k, v in ratios.items():
        if v:
            print(f"ratio {k}/fast over {len(v)} queries: median {np.median(v):.1f}, worst {min(v):.1f}")



def _part2(args, roms, Xs, Xw, rng):
    s, gap_tol = args.s, args.gap
    n, D, g, t_prep, M, offsets = _map(roms, Xs, args.map_n, s, args.queries, rng)
    print(f"\npart 2: the whole map, n = {n} templates, queries at {offsets.tolist()}, cold starts; "
          f"map preparation {1e3 * t_prep:.1f} ms, once")
    print("default = solve_roms_fast as the experiments call it (its second-order finish on: dynlcd.roms.newton for "
          "l21 and g1, dynlcd.roms.polish for full); "
          "admm = the same with newton=False, in this process; newton = solves certified by the finish")
    print(f"{'version':>7} {'lam/max':>7} {'median ms':>9} {'worst ms':>8} {'it med':>6} {'it max':>6} "
          f"{'worst gap':>9} {'certified':>9} {'newton':>6} | {'admm med':>8} {'admm worst':>10} {'it med':>6} "
          f"{'it max':>6} {'certified':>9} {'speed-up med/worst':>18}")
    worst_all = []
    for variant in args.variants:
        for frac in args.fracs:
            out: dict = {True: ([], [], [], []), False: ([], [], [], [])}
            for q in offsets:
                B = np.ascontiguousarray(Xw[q:q + s].T)
                l1m, l2m = roms.lambda_max(D, B, g)
                lam1, lam2 = roms.variant_lambdas(variant, frac * l1m, frac * l2m)
                for default in (True, False):
                    kw = {} if default else dict(newton=False)
                    t, r = cpu(M.solve, B, lam1, lam2, gap_tol=gap_tol, warn=False, **kw)
                    for lst, v in zip(out[default], (t, r.iterations, r.gap, r.method == "admm+newton"), strict=True):
                        lst.append(v)
            (times, its, gaps, fin), (t0, its0, gaps0, _) = out[True], out[False]
            worst_all.append(max(times))
            ok, ok0 = sum(x <= gap_tol for x in gaps), sum(x <= gap_tol for x in gaps0)
            ratio = np.asarray(t0) / np.asarray(times)
            print(f"{variant:>7} {frac:>7.2f} {1e3 * np.median(times):>9.1f} {1e3 * max(times):>8.1f} "
                  f"{int(np.median(its)):>6} {max(its):>6} {max(gaps):>9.1e} {ok:>5}/{len(gaps)} {sum(fin):>4}/"
                  f"{len(fin)} | {1e3 * np.median(t0):>8.1f} {1e3 * max(t0):>10.1f} {int(np.median(its0)):>6} "
                  f"{max(its0):>6} {ok0:>5}/{len(gaps0)} {np.median(ratio):>10.1f} / {min(ratio):.1f}", flush=True)
    print(f"whole map, s = {s}: worst query over every setting {1e3 * max(worst_all):.1f} ms CPU (target 100 ms)")

    # sliding sequence: consecutive windows, each warm-started from the previous one shifted by a frame
    start = int(offsets[0])
    seq = np.arange(start, min(start + 4 * args.queries, n - s + 1))
    for variant, frac in (("full", 0.05), ("l21", 0.2)):
        t, res = cpu(_sliding, roms, M, Xw, seq, s, variant, frac, gap_tol)
        print(f"sliding sequence of {len(seq)} windows, {variant} at {frac:g} lambda_max (lambda fixed at the first "
              f"window's): {1e3 * t / len(seq):.1f} ms per query, iterations median {int(np.median(res[0]))}, "
              f"worst gap {max(res[1]):.1e}")


def _sliding(roms, M, Xw, seq, s, variant, frac, gap_tol):
    B0 = np.ascontiguousarray(Xw[seq[0]:seq[0] + s].T)
    l1m, l2m = roms.lambda_max(M.D, B0, M.groups)
    lam1, lam2 = roms.variant_lambdas(variant, frac * l1m, frac * l2m)
    its, gaps, prev = [], [], None
    for t in seq:
        B = np.ascontiguousarray(Xw[t:t + s].T)
        kw = {}
        if prev is not None:
            kw = dict(A0=np.concatenate([prev.A[:, 1:], prev.A[:, -1:]], axis=1),
                      theta0=np.concatenate([prev.theta[:, 1:], prev.theta[:, -1:]], axis=1))
        prev = M.solve(B, lam1, lam2, gap_tol=gap_tol, warn=False, **kw)
        its.append(prev.iterations)
        gaps.append(prev.gap)
    return its, gaps


if __name__ == "__main__":
    main()
