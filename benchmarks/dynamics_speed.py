"""Speed of seed 001 Eq. 1-10 (dynlcd.dynamics) against naive per-feature loops.

Run: ``python benchmarks/dynamics_speed.py [--features 5000] [--frames 1000]``.

Prints, for 5,000 features per frame, the time of each vectorised equation
group, the time of a plain-Python loop computing the same numbers (checked
equal), their ratio, and the frames per second of the whole
:class:`~dynlcd.dynamics.DynamicSuppressor` over a synthetic sequence.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from _timing import best_of, parse_args  # benchmarks/_timing.py (scripts run from this folder)

from dynlcd.bev import BevConfig
from dynlcd.dynamics import (
    DynamicSuppressor,
    Ema,
    PersistenceGrid,
    beta_fusion,
    cross_path_score,
    rank_ecdf,
)

# --- naive references: one feature (or cell) at a time, as the equations read


def naive_cross_path(fb, fi, c=1e-8):
    out = []
    for a, b in zip(fb.tolist(), fi.tolist(), strict=True):
        na = math.sqrt(sum(x * x for x in a)) + c
        nb = math.sqrt(sum(x * x for x in b)) + c
        a = [x / na for x in a]
        b = [x / nb for x in b]
        num = sum(x * y for x, y in zip(a, b, strict=True))
        den = math.sqrt(sum(x * x for x in a)) * math.sqrt(sum(x * x for x in b))
        u = num / den if den > 0 else 0.0
        out.append((1 - max(-1.0, min(1.0, u))) / 2)
    return np.array(out)


def naive_persistence(H, M, cells, hit, lam=0.9, c=1e-8):
    H, M = H.copy(), M.copy()
    s2 = []
    for k, h in zip(cells.tolist(), hit.tolist(), strict=True):
        s2.append(min(1.0, max(0.0, 1 - H[k] / (M[k] + c))))
        H[k] = lam * H[k] + h
        M[k] = lam * M[k] + 1
    return np.array(s2)


def naive_rank(s):
    n = len(s)
    order = sorted(range(n), key=lambda i: s[i])
    out = [0.0] * n
    i = 0
    while i < n:
        j = i
        while j + 1 < n and s[order[j + 1]] == s[order[i]]:
            j += 1
        r = (i + j) / 2 + 1  # average 1-based rank of the tie group
        for k in range(i, j + 1):
            out[order[k]] = r / n
        i = j + 1
    return np.array(out)


def naive_ema(state, keys, values, gamma=0.9, init=0.5):
    sums, counts = {}, {}
    for k, v in zip(keys.tolist(), values.tolist(), strict=True):
        sums[k] = sums.get(k, 0.0) + v
        counts[k] = counts.get(k, 0) + 1
    new = {k: gamma * state.get(k, init) + (1 - gamma) * sums[k] / counts[k] for k in sums}
    return np.array([new[k] for k in keys.tolist()])


def naive_fusion(px, po, rx, ro, a0=1.0, b0=1.0, c=1e-8):
    out = []
    for a, b, r1, r2 in zip(px.tolist(), po.tolist(), rx.tolist(), ro.tolist(), strict=True):
        al = a0 + a * r1 + b * r2
        be = b0 + (1 - a) * r1 + (1 - b) * r2
        out.append(al / (al + be + c))
    return np.array(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--features", type=int, default=5000)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--dim", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    args = parse_args(ap, argv, quick=dict(features=300, frames=20))
    rng = np.random.default_rng(args.seed)
    n, d = args.features, args.dim

    fb = rng.normal(size=(n, d)).astype(np.float32)
    fi = rng.normal(size=(n, d)).astype(np.float32)
    grid_shape = (400, 400)
    cells = rng.choice(np.prod(grid_shape), size=n, replace=False)
    hit = rng.random(n) < 0.5
    keys = rng.integers(0, 20000, size=n)
    vals = rng.random(n)
    s_ties = np.round(rng.random(n), 2)  # many ties
    px, po = rng.random(n), rng.random(n)
    rx, ro = np.full(n, 10 * 0.7), 10 * rng.random(n)

    print(f"Eq. 1-10 on {n} features per frame (D = {d}), best of 7 runs")
    print(f"{'group':<28}{'vectorised':>14}{'naive loop':>14}{'speed-up':>10}")
    rows = []

    t_vec, s1 = best_of(lambda: cross_path_score(fb, fi))
    t_ref, s1_ref = best_of(lambda: naive_cross_path(fb, fi), repeat=2)
    np.testing.assert_allclose(s1, s1_ref, atol=1e-5)
    rows.append(("Eq. 1-2 cross-path", t_vec, t_ref))

    def persist():
        g = PersistenceGrid(grid_shape)
        return g.update_at(cells, hit)

    base = PersistenceGrid(grid_shape)
    t_vec, s2 = best_of(persist)
    t_ref, s2_ref = best_of(lambda: naive_persistence(base.H.reshape(-1), base.M.reshape(-1), cells, hit), repeat=2)
    np.testing.assert_allclose(s2, s2_ref)
    # the allocation of a fresh grid is not part of a step: time the update alone
    g = PersistenceGrid(grid_shape)
    t_vec, _ = best_of(lambda: g.update_at(cells, hit))
    rows.append(("Eq. 3-5 persistence", t_vec, t_ref))

    t_vec, r = best_of(lambda: rank_ecdf(s_ties))
    t_ref, r_ref = best_of(lambda: naive_rank(s_ties.tolist()), repeat=2)
    np.testing.assert_allclose(r, r_ref)
    rows.append(("Eq. 6 rank-ECDF", t_vec, t_ref))

    e = Ema()
    e.update(vals, keys)  # keys already known: a steady-state step
    state = {int(k): float(v) for k, v in zip(np.unique(keys), e.get(np.unique(keys)), strict=True)}
    t_ref, m_ref = best_of(lambda: naive_ema(state, keys, vals), repeat=2)
    e2 = Ema()
    e2.update(vals, keys)
    m = e2.update(vals, keys)
    np.testing.assert_allclose(m, m_ref)
    t_vec, _ = best_of(lambda: e.update(vals, keys))
    rows.append(("Eq. 7 EMA (per world cell)", t_vec, t_ref))

    t_vec, q = best_of(lambda: beta_fusion(px, po, rx, ro))
    t_ref, q_ref = best_of(lambda: naive_fusion(px, po, rx, ro), repeat=2)
    np.testing.assert_allclose(q, q_ref)
    rows.append(("Eq. 8-10 Beta fusion", t_vec, t_ref))

    for name, tv, tr in rows:
        print(f"{name:<28}{tv * 1e3:>11.3f} ms{tr * 1e3:>11.1f} ms{tr / tv:>9.0f}x")

    # the whole suppressor over a sequence: a car drives 1 m per frame among
    # static points; N features per frame in the default 200 x 200 BEV
    bev = BevConfig()
    sup = DynamicSuppressor("default", bev=bev)
    world = np.c_[rng.uniform(-50, args.frames + 50, 20 * n), rng.uniform(-40, 40, 20 * n)]
    t0 = time.perf_counter()
    per_step, cpu = [], []
    for t in range(args.frames):
        pose = np.eye(4)
        pose[0, 3] = float(t)
        local = world[np.abs(world[:, 0] - t) < 39.9]
        local = local[rng.choice(len(local), size=min(n, len(local)), replace=False)] - [t, 0]
        pix = bev.metric_to_pixel(local)
        valid = local[:, 0] > 0
        ts, cs = time.perf_counter(), time.process_time()
        sup.step(pix, fb[: len(pix)], fi[: len(pix)], valid, pose)
        per_step.append(time.perf_counter() - ts)
        cpu.append(time.process_time() - cs)
    total = time.perf_counter() - t0
    steps = np.array(per_step)
    print(f"DynamicSuppressor, {args.frames} frames x {n} features: step median {np.median(steps) * 1e3:.1f} ms wall "
          f"({np.median(cpu) * 1e3:.1f} ms CPU), {1 / steps.mean():.0f} frames/s wall, {1 / np.mean(cpu):.0f} frames/s CPU "
          f"(suppressor only); {args.frames / total:.0f} frames/s with scene generation")
    print("(wall-clock numbers depend on machine load; on a shared machine the CPU figures are the steadier ones)")


if __name__ == "__main__":
    main()
