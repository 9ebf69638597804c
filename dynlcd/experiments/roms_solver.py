"""Eq. 8, Algorithm 1 and Theorem 1 of ROMS (seed 002) checked against cvxpy on random problems.

For several shapes (``m < n``: Woodbury systems; ``n <= m``: Gram systems; a
rank-deficient D) and each version of the regulariser, Algorithm 1 (IRLS)
and the active-set solver run to a certified relative gap of ``gap_tol``
and are compared with cvxpy/Clarabel's optimum. Each row reports the gap to
cvxpy, the certified gap, whether the smoothed objective never increased
(Theorem 1), iterations and times.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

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
        Certified relative gap both solvers run to.
    seed : int
    """

    m: int = 128
    n: int = 300
    s: int = 10
    trials: int = 2
    gap_tol: float = 1e-5
    seed: int = 0


confs = {"full": Conf(), "smoke": Conf(m=40, n=80, trials=1)}

#: Regulariser versions checked (λ1, λ2).
VERSIONS = {"l21": (0.2, 0.0), "g1": (0.0, 0.2), "full": (0.1, 0.2)}


def _run(conf: Conf) -> dict:
    from dynlcd import roms

    m, n, s = conf.m, conf.n, conf.s
    shapes = [(m, n, None), (2 * n, n // 2, None), (m, n, m // 4)]
    rows = []
    for mm, nn, rank in shapes:
        for name, (l1, l2) in VERSIONS.items():
            for trial in range(conf.trials):
                D, B, g = random_problem(mm, nn, s, conf.seed + 1000 * trial + mm + nn, rank)
                t0 = time.perf_counter()
                _, f_ref = roms.solve_roms_cvxpy(D, B, g, l1, l2)
                t_cvx = time.perf_counter() - t0
                t0 = time.perf_counter()
                r = roms.solve_roms(D, B, g, l1, l2, tol=1e-9, gap_tol=conf.gap_tol, max_iter=5000, prune=0)
                t_irls = time.perf_counter() - t0
                t0 = time.perf_counter()
                a = roms.solve_roms_active(D, B, g, l1, l2, tol=conf.gap_tol, max_iter=20000)
                t_act = time.perf_counter() - t0
                mono = bool(np.all(np.diff(r.smoothed) <= 1e-12 * r.smoothed[:-1]))
                rows.append(dict(m=mm, n=nn, rank=rank, version=name, trial=trial, f_cvxpy=f_ref,
                                 irls_gap=(r.final_objective - f_ref) / f_ref, irls_certified=r.gap,
                                 irls_converged=r.converged, monotone=mono, irls_iters=r.iterations,
                                 active_gap=(a.final_objective - f_ref) / f_ref, active_certified=a.gap,
                                 active_converged=a.converged, active_iters=a.iterations,
                                 t_cvxpy=t_cvx, t_irls=t_irls, t_active=t_act))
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
    return {"rows": rows, "trace": {"objective": r.objective.tolist(), "smoothed": r.smoothed.tolist(),
                                    "f_cvxpy": f_ref, "gap": r.gap, "iterations": r.iterations},
            "lambda0": {"eq8": r0.final_objective, "lad": lad}, "lambda_max": {"lam1": l1max,
                                                                               "max_abs_A": float(np.abs(rz.A).max())},
            "shapes": [list(x) for x in shapes], "versions": {k: list(v) for k, v in VERSIONS.items()}}


def main(conf: Conf | str = "full", *, cache_dir=None, progress: bool = False, use_cache: bool = True, **overrides):
    """Run the checks; ``rows`` is a :class:`Table` (one row per problem and version)."""
    conf = resolve_conf(conf, confs, **overrides)
    out = cached("roms_solver", conf, lambda: _run(conf), inputs=[], cache_dir=cache_dir, use_cache=use_cache)
    out["rows"] = Table(out["rows"])
    return out
