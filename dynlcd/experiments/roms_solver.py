"""Eq. 8, Algorithm 1 and Theorem 1 of ROMS (seed 002) checked against cvxpy on random problems.

For several shapes (``m < n``: Woodbury systems; ``n <= m``: Gram systems; a
rank-deficient D) and each version of the regulariser, Algorithm 1 (IRLS),
the active-set solver and the fast ADMM solver (:func:`dynlcd.roms.solve_roms_fast`)
run to the same certified relative gap ``gap_tol`` and are compared with
cvxpy/Clarabel's optimum. Each row reports the gap to cvxpy, the certified
gap, whether the smoothed objective never increased (Theorem 1),
iterations and CPU times. A second table runs every solver across λ from
0.01 to 0.5 λ_max on one problem per version (``fractions``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import Table, cached, resolve_conf

__all__ = ["Conf", "confs", "main", "random_problem"]


def random_problem(m: int, n: int, s: int, seed: int, rank: int | None = None):
    """Unit-norm templates in groups of s, and a query that is one template group plus noise.

    Returns
    -------
    D : ndarray, shape (m, n)
    B : ndarray, shape (m, s), unit columns
    groups : ndarray, shape (n,), int64
    """
    from dynlcd import roms

    rng = np.random.default_rng(seed)
    D = rng.standard_normal((m, n)) if rank is None else rng.standard_normal((m, rank)) @ rng.standard_normal((rank, n))
    D /= np.linalg.norm(D, axis=0)
    j0 = (n // 3 // s) * s
    B = D[:, j0:j0 + s] + 0.3 * rng.standard_normal((m, s)) / np.sqrt(m)
    return D, B / np.linalg.norm(B, axis=0), roms.contiguous_groups(n, s)


@dataclass(frozen=True)
class Conf:
    """Sizes of the random problems.

    Attributes
    ----------
    m, n, s : int
        Features, templates, query frames (groups of s templates).
    trials : int
        Random problems per shape and version.
    gap_tol : float
        Certified relative gap every solver runs to.
    fractions : tuple of float
        λ / λ_max of the λ sweep (λ1 = f λ1_max, λ2 = f λ2_max of the problem).
    seed : int
    """

    m: int = 128
    n: int = 300
    s: int = 10
    trials: int = 2
    gap_tol: float = 1e-5
    fractions: tuple = (0.01, 0.05, 0.2, 0.5)
    seed: int = 0


confs = Presets("roms_solver experiment", {"full": Conf(trials=1), "smoke": Conf(m=40, n=80, trials=1, gap_tol=1e-4)})

#: Regulariser versions checked (λ1, λ2).
VERSIONS = {"l21": (0.2, 0.0), "g1": (0.0, 0.2), "full": (0.1, 0.2)}


def _cpu(fn, *a, **kw):
    """CPU seconds of ``fn(*a, **kw)`` (``time.process_time``) and its result."""
    t0 = time.process_time()
    out = fn(*a, **kw)
    return time.process_time() - t0, out


def _run(conf: Conf) -> dict:
    from dynlcd import roms

    m, n, s = conf.m, conf.n, conf.s
    shapes = [(m, n, None), (2 * n, n // 2, None), (m, n, m // 4)]
    rows = []
    for mm, nn, rank in shapes:
        for name, (l1, l2) in VERSIONS.items():
            for trial in range(conf.trials):
                D, B, g = random_problem(mm, nn, s, conf.seed + 1000 * trial + mm + nn, rank)
                t_cvx, (_, f_ref) = _cpu(roms.solve_roms_cvxpy, D, B, g, l1, l2)
                t_irls, r = _cpu(roms.solve_roms, D, B, g, l1, l2, tol=1e-9, gap_tol=conf.gap_tol, max_iter=5000,
                                 prune=0)
                t_act, a = _cpu(roms.solve_roms_active, D, B, g, l1, l2, tol=conf.gap_tol, max_iter=20000)
                t_fast, fa = _cpu(roms.solve_roms_fast, D, B, g, l1, l2, gap_tol=conf.gap_tol)
                mono = bool(np.all(np.diff(r.smoothed) <= 1e-12 * r.smoothed[:-1]))
                rows.append(dict(m=mm, n=nn, rank=rank, version=name, trial=trial, f_cvxpy=f_ref,
                                 irls_gap=(r.final_objective - f_ref) / f_ref, irls_certified=r.gap,
                                 irls_converged=r.converged, monotone=mono, irls_iters=r.iterations,
                                 active_gap=(a.final_objective - f_ref) / f_ref, active_certified=a.gap,
                                 active_converged=a.converged, active_iters=a.iterations,
                                 fast_gap=(fa.final_objective - f_ref) / f_ref, fast_certified=fa.gap,
                                 fast_converged=fa.converged, fast_iters=fa.iterations,
                                 t_cvxpy=t_cvx, t_irls=t_irls, t_active=t_act, t_fast=t_fast))
    # every solver across λ = 0.01 ... 0.5 λ_max, one problem per version
    sweep = []
    D, B, g = random_problem(m, n, s, conf.seed + 11)
    l1m, l2m = roms.lambda_max(D, B, g)
    for name in VERSIONS:
        for frac in conf.fractions:
            l1, l2 = roms.variant_lambdas(name, frac * l1m, frac * l2m)
            t_cvx, (_, f_ref) = _cpu(roms.solve_roms_cvxpy, D, B, g, l1, l2)
            row = dict(version=name, fraction=frac, lam1=l1, lam2=l2, f_cvxpy=f_ref, t_cvxpy=t_cvx)
            for key, fn, kw in (("irls", roms.solve_roms, dict(gap_tol=conf.gap_tol, tol=1e-9, max_iter=5000)),
                                ("active", roms.solve_roms_active, dict(tol=conf.gap_tol, max_iter=20000)),
                                ("fast", roms.solve_roms_fast, dict(gap_tol=conf.gap_tol))):
                t, res = _cpu(fn, D, B, g, l1, l2, warn=False, **kw)
                row.update({f"{key}_gap": (res.final_objective - f_ref) / f_ref, f"{key}_certified": res.gap,
                            f"{key}_converged": res.converged, f"{key}_iters": res.iterations, f"t_{key}": t})
            sweep.append(row)
    # one convergence trace
    D, B, g = random_problem(m, n, s, conf.seed)
    _, f_ref = roms.solve_roms_cvxpy(D, B, g, 0.1, 0.2)
    r = roms.solve_roms(D, B, g, 0.1, 0.2, tol=1e-9, gap_tol=conf.gap_tol, max_iter=5000)
    # lambda = 0 leaves the absolute-loss fit; lambda above lambda_max gives A = 0
    Dl, Bl, gl = random_problem(2 * n, n // 2, s, conf.seed + 7)
    r0 = roms.solve_roms(Dl, Bl, gl, 0.0, 0.0)
    ls = np.linalg.lstsq(Dl, Bl, rcond=None)[0]
    lad = float(np.linalg.norm(Dl @ ls - Bl, axis=0).sum())
    l1max, _ = roms.lambda_max(D, B, g)
    rz = roms.solve_roms(D, B, g, 1.5 * l1max, 0.0)
    return {"rows": rows, "sweep": sweep, "trace": {"objective": r.objective.tolist(), "smoothed": r.smoothed.tolist(),
                                    "f_cvxpy": f_ref, "gap": r.gap, "iterations": r.iterations},
            "lambda0": {"eq8": r0.final_objective, "lad": lad}, "lambda_max": {"lam1": l1max,
                                                                               "max_abs_A": float(np.abs(rz.A).max())},
            "shapes": [list(x) for x in shapes], "versions": {k: list(v) for k, v in VERSIONS.items()}}


def main(conf: Conf | str = "full", *, cache_dir=None, progress: bool = False, use_cache: bool = True, **overrides):
    """Run the checks; ``rows`` (one row per problem and version) and ``sweep`` (per version and λ) are :class:`Table` s."""
    conf = resolve_conf(conf, confs, **overrides)
    out = cached("roms_solver", conf, lambda: _run(conf), inputs=[], cache_dir=cache_dir, use_cache=use_cache)
    out["rows"] = Table(out["rows"])
    out["sweep"] = Table(out["sweep"])
    return out
