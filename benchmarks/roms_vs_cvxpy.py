"""ROMS solver speed at equal objective: cvxpy/Clarabel, Algorithm 1 (IRLS) and the active-set solver.

For n templates of real Nordland features (summer map, a winter query of
s = 10 frames, groups of 10; the four-modality mix of the Table II chapter
after PCA) all three solvers run in this process on the same problem:

* cvxpy/Clarabel gives the reference optimum f*;
* IRLS (``dynlcd.roms.solve_roms``) is timed at the loosest stopping
  tolerance whose objective is within a relative 1e-4 of f* (tolerances
  1e-4, 1e-5, … are tried; the time of that one run is reported);
* the active-set solver (``dynlcd.roms.solve_roms_active``) is timed at a
  *certified* relative duality gap of 1e-4, which bounds its distance to
  the optimum without looking at f*; its measured gap to f* is printed.

Ratios are cvxpy time / solver time. BLAS runs on one thread. A second part
times one query against the whole 1,788-frame map. Without the Nordland data
(or with ``--random``) the problems are random unit-norm templates.

Usage::

    python benchmarks/roms_vs_cvxpy.py                     # n = 250, 500, 1000
    python benchmarks/roms_vs_cvxpy.py --quick             # tiny random sizes, a smoke run (the tests)
    python benchmarks/roms_vs_cvxpy.py --sizes 1000 --lam1 0.1 --lam2 0.2
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _timing import parse_args  # benchmarks/_timing.py (scripts run from this folder)


def random_features(n_map: int, m: int, seed: int):
    """Unit-norm random templates and queries that follow them (noisy), aligned by index."""
    rng = np.random.default_rng(seed)
    Xs = rng.standard_normal((n_map, m))
    Xs /= np.linalg.norm(Xs, axis=1, keepdims=True)
    Xw = Xs + 0.5 * rng.standard_normal((n_map, m)) / np.sqrt(m)
    return Xs, Xw / np.linalg.norm(Xw, axis=1, keepdims=True)


def nordland_features(modalities, pca: int):
    """Summer / winter features of the shared Nordland subset (cached by dynlcd.experiments.roms_table2)."""
    from dynlcd.experiments import roms_table2

    conf = roms_table2.confs["full"]
    maps, queries = roms_table2.load_images(conf)
    raw = {k: roms_table2.raw_features(conf, k, maps, queries) for k in modalities}
    n_val = int(round(conf.val_fraction * len(maps)))
    return roms_table2._features(raw, modalities, pca, n_val)


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main(argv=None):
    from threadpoolctl import threadpool_limits

    from dynlcd import roms

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[250, 500, 1000])
    ap.add_argument("--s", type=int, default=10)
    ap.add_argument("--lam1", type=float, default=0.1)
    ap.add_argument("--lam2", type=float, default=0.2)
    ap.add_argument("--gap", type=float, default=1e-4, help="relative gap defining 'equal objective'")
    ap.add_argument("--modalities", nargs="+", default=["intensity", "ldb", "gist", "hog"])
    ap.add_argument("--pca", type=int, default=128)
    ap.add_argument("--query", type=int, default=1200, help="first winter frame of the query")
    ap.add_argument("--random", action="store_true", help="random features instead of Nordland")
    ap.add_argument("--map-n", type=int, default=1788, help="templates of the whole-map query (second part)")
    ap.add_argument("--seed", type=int, default=0)
    args = parse_args(ap, argv, quick=dict(sizes=[20, 40], random=True, pca=16, map_n=60))

    n_map = args.map_n
    if args.random:
        Xs, Xw = random_features(max(max(args.sizes), n_map), args.pca, args.seed)
        what = f"random unit-norm features, m = {args.pca}"
    else:
        try:
            Xs, Xw = nordland_features(args.modalities, args.pca)
            what = f"Nordland summer map / winter query, {'+'.join(args.modalities)} PCA {args.pca}"
        except FileNotFoundError as e:
            print(f"({e}; using random features)")
            Xs, Xw = random_features(max(max(args.sizes), n_map), args.pca, args.seed)
            what = f"random unit-norm features, m = {args.pca}"
    s, lam1, lam2 = args.s, args.lam1, args.lam2
    print(f"{what}; s = {s}, groups of {s}, lam1 = {lam1}, lam2 = {lam2}; equal objective = relative gap "
          f"<= {args.gap:g}; 1 BLAS thread")
    print(f"{'n':>5} {'cvxpy [s]':>9} {'IRLS [s]':>9} {'IRLS tol':>8} {'IRLS gap':>9} {'active [s]':>10} "
          f"{'cert. gap':>9} {'true gap':>9} {'cvx/IRLS':>8} {'cvx/active':>10} {'IRLS/active':>11}")
    with threadpool_limits(1):
        for n in args.sizes:
            q = min(args.query, len(Xw) - s)
            D = np.ascontiguousarray(Xs[:n].T)
            B = np.ascontiguousarray(Xw[q:q + s].T)
            g = roms.contiguous_groups(n, s)
            t_cvx, (_, f_star) = timed(lambda D=D, B=B, g=g: roms.solve_roms_cvxpy(D, B, g, lam1, lam2))
            t_irls, tol_irls, gap_irls = np.nan, np.nan, np.nan
            for tol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9):
                t, r = timed(lambda D=D, B=B, g=g, tol=tol: roms.solve_roms(D, B, g, lam1, lam2, tol=tol, max_iter=5000,
                                                                            gap_tol=1.0))
                gap = (r.final_objective - f_star) / f_star
                if gap <= args.gap:
                    t_irls, tol_irls, gap_irls = t, tol, gap
                    break
            t_act, a = timed(lambda D=D, B=B, g=g: roms.solve_roms_active(D, B, g, lam1, lam2, tol=args.gap,
                                                                          max_iter=20000))
            true_gap = (a.final_objective - f_star) / f_star
            print(f"{n:>5} {t_cvx:>9.2f} {t_irls:>9.3f} {tol_irls:>8.0e} {gap_irls:>9.1e} {t_act:>10.3f} "
                  f"{a.gap:>9.1e} {true_gap:>9.1e} {t_cvx / t_irls:>8.1f} {t_cvx / t_act:>10.1f} "
                  f"{t_irls / t_act:>11.2f}", flush=True)

        # one query against the whole map
        n = min(n_map, len(Xs))
        D = np.ascontiguousarray(Xs[:n].T)
        g = roms.contiguous_groups(n, s)
        G = D.T @ D
        times, gaps, prev = [], [], None
        for q in range(min(args.query, len(Xw) - s - 5), min(args.query, len(Xw) - s - 5) + 5):
            B = np.ascontiguousarray(Xw[q:q + s].T)
            t, a = timed(lambda B=B, prev=prev: roms.solve_roms_active(D, B, g, lam1, lam2, tol=args.gap, gram=G,
                                                                       active=prev, max_iter=20000))
            prev = a.active
            times.append(t)
            gaps.append(a.gap)
    print(f"whole map (n = {n}), 5 consecutive queries, warm-started active set, certified gap <= {args.gap:g}: "
          f"median {1e3 * np.median(times):.0f} ms per query (max {1e3 * max(times):.0f} ms; max gap {max(gaps):.1e})")


if __name__ == "__main__":
    main()
