"""ROMS solver speed: IRLS (dynlcd.roms.solve_roms) against cvxpy/Clarabel at equal objective.

For n templates (m = 512 features, s = 10 query frames, groups of 10) both
solvers run on the same random problem in this process; the IRLS time is the
time of a solve whose Eq. 8 value is within a relative gap of 1e-4 of
Clarabel's optimum (checked, and printed). cvxpy is run up to ``--cvxpy-max``
templates (it takes minutes beyond); above that only IRLS is timed. BLAS is
limited to one thread for both, so the ratio does not depend on how busy the
machine's other cores are.

A second part times one query on a Nordland-sized map (n = 1,788 templates,
the features of notebook 31: m = 128 after PCA, s = 10), with the map's Gram
matrix precomputed once as a robot would.

Usage::

    python benchmarks/roms_vs_cvxpy.py                 # n = 100, 250, 500, 1000, 2000
    python benchmarks/roms_vs_cvxpy.py --sizes 100 500 --cvxpy-max 500
"""

from __future__ import annotations

import argparse
from functools import partial

import numpy as np
from _timing import best_of, parse_args  # benchmarks/_timing.py (scripts run from this folder)


def problem(m: int, n: int, s: int, group: int, seed: int):
    """Unit-norm templates; the query is one template group (velocity 1) plus noise."""
    rng = np.random.default_rng(seed)
    D = rng.standard_normal((m, n))
    D /= np.linalg.norm(D, axis=0)
    j0 = (n // 3 // group) * group
    B = D[:, j0:j0 + s] + 0.3 * rng.standard_normal((m, s)) / np.sqrt(m)
    B /= np.linalg.norm(B, axis=0)
    return D, B, (np.arange(n) // group).astype(np.int64)


def main(argv=None):
    from threadpoolctl import threadpool_limits

    from dynlcd import roms

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 250, 500, 1000, 2000])
    ap.add_argument("--m", type=int, default=512)
    ap.add_argument("--s", type=int, default=10)
    ap.add_argument("--lam1", type=float, default=0.1)
    ap.add_argument("--lam2", type=float, default=0.1)
    ap.add_argument("--cvxpy-max", type=int, default=1000, help="largest n given to cvxpy")
    ap.add_argument("--tol", type=float, default=1e-6, help="IRLS stopping tolerance")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--map-n", type=int, default=1788, help="templates of the Nordland-sized map (second part)")
    ap.add_argument("--map-m", type=int, default=128, help="features of the Nordland-sized map (PCA dimension)")
    args = parse_args(ap, argv, quick=dict(sizes=[20, 40], m=32, cvxpy_max=40, map_n=200, map_m=32))

    print(f"m = {args.m}, s = {args.s}, groups of {args.s}, lam1 = {args.lam1}, lam2 = {args.lam2}, "
          f"IRLS tol = {args.tol}, 1 BLAS thread")
    print(f"{'n':>6} {'IRLS [s]':>9} {'iters':>6} {'cvxpy [s]':>10} {'rel. gap':>10} {'ratio':>8}")
    rows = []
    with threadpool_limits(1):
        for n in args.sizes:
            D, B, g = problem(args.m, n, args.s, args.s, args.seed + n)
            t_irls, res = best_of(partial(roms.solve_roms, D, B, g, args.lam1, args.lam2, tol=args.tol), 2)
            if n <= args.cvxpy_max:
                t_cvx, (_, val) = best_of(partial(roms.solve_roms_cvxpy, D, B, g, args.lam1, args.lam2), 1)
                gap = (res.final_objective - val) / val
                if abs(gap) > 1e-4:  # not equal objective: tighten IRLS until it is
                    t_irls, res = best_of(
                        partial(roms.solve_roms, D, B, g, args.lam1, args.lam2, tol=args.tol * 1e-2), 1)
                    gap = (res.final_objective - val) / val
                ratio = t_cvx / t_irls
                print(f"{n:>6} {t_irls:>9.3f} {res.iterations:>6} {t_cvx:>10.2f} {gap:>10.2e} {ratio:>8.1f}", flush=True)
            else:
                t_cvx, gap, ratio = np.nan, np.nan, np.nan
                print(f"{n:>6} {t_irls:>9.3f} {res.iterations:>6} {'(skipped)':>10} {'':>10} {'':>8}", flush=True)
            rows.append((n, t_irls, t_cvx, ratio))
    rows = np.array(rows, dtype=float)
    ok = np.isfinite(rows[:, 2])
    if ok.sum() >= 2:
        p_irls = np.polyfit(np.log(rows[:, 0]), np.log(rows[:, 1]), 1)[0]
        p_cvx = np.polyfit(np.log(rows[ok, 0]), np.log(rows[ok, 2]), 1)[0]
        print(f"growth with n (log-log slope): IRLS {p_irls:.2f}, cvxpy {p_cvx:.2f}")

    # one query on a Nordland-sized map: m = 128 (PCA), n = 1788, s = 10, Gram precomputed
    with threadpool_limits(1):
        D, B, g = problem(args.map_m, args.map_n, args.s, args.s, args.seed)
        G = D.T @ D
        t_q, res = best_of(partial(roms.solve_roms, D, B, g, args.lam1, args.lam2, tol=1e-4, gram=G), 3)
    print(f"Nordland-sized query (m={args.map_m}, n={args.map_n}, s={args.s}, tol=1e-4): {t_q * 1e3:.0f} ms per query "
          f"({res.iterations} iterations) = {args.s / t_q:.1f} frames/s")


if __name__ == "__main__":
    main()
