"""The claims of the ROMS solver page (page 30), computed from :func:`dynlcd.experiments.roms_solver.main`.

Each rule is a function of the result and the conf it ran with, its bar a
named constant; the page only records what :func:`verdicts` returns and
shows :func:`fast_solver_note`. (Kept beside ``roms_solver`` rather than in
it while that module is being changed on another branch; it reads only the
result's documented keys.)
"""

from __future__ import annotations

import statistics
from typing import Any

from dynlcd.experiments import roms_solver

__all__ = ["OPTIMUM_GAP", "LAMBDA0_RTOL", "ZERO_A", "settings", "verdicts", "fast_solver_note"]

#: A solver "reaches the global optimum" when its relative gap to cvxpy/Clarabel is at most this.
OPTIMUM_GAP = 1e-4
#: λ = 0 "leaves the absolute-loss fit" when Eq. 8's optimum equals the sum of least-squares residual
#: norms to this relative tolerance ...
LAMBDA0_RTOL = 1e-9
#: ... and λ above λ_max gives A = 0 when every weight is below this.
ZERO_A = 1e-5


def _conf(conf: roms_solver.Conf | str) -> roms_solver.Conf:
    return roms_solver.confs.resolve(conf)


def settings(result: dict, conf: roms_solver.Conf | str = "full") -> str:
    """The settings every claim of the page ran with."""
    c = _conf(conf)
    return (f"shapes (m, n, rank) {result['shapes']}, versions {result['versions']}, {c.trials} seeds each, "
            f"s={c.s}, zeta = 1e-14 mean||b||^2, certified gap <= {c.gap_tol:g}")


def _median_ratio(rows, key: str) -> float:
    return float(statistics.median(r["t_cvxpy"] / r[key] for r in rows))


def verdicts(result: dict, conf: roms_solver.Conf | str = "full") -> list[dict[str, Any]]:
    """The page's claims as keyword arguments of :func:`dynlcd.scorecard.claim`, one rule each.

    - Theorem 1 is *reproduced* when the smoothed objective never increased
      in any run (``monotone``), else it *differs*;
    - "Algorithm 1 converges to the global optimum" is *reproduced* when the
      IRLS and active-set runs are all within :data:`OPTIMUM_GAP` of
      cvxpy/Clarabel and every one is certified, else it *differs*;
    - "an efficient algorithm" is *reproduced* when the median CPU-time
      ratio cvxpy / Algorithm 1 is above 1 (Algorithm 1 faster), else it
      *differs*;
    - "λ = 0 leaves the absolute-loss fit" is *reproduced* when Eq. 8 at
      λ = 0 equals the sum of least-squares residual norms within
      :data:`LAMBDA0_RTOL` and λ above λ_max gives every weight below
      :data:`ZERO_A`, else it *differs*.

    Parameters
    ----------
    result : dict
        What :func:`dynlcd.experiments.roms_solver.main` returned.
    conf : Conf or str
        The conf (or preset name) it ran with, for the settings column.
    """
    from dynlcd import scorecard

    c = _conf(conf)
    rows = list(result["rows"])
    where = settings(result, c)
    out: list[dict[str, Any]] = []

    mono = all(r["monotone"] for r in rows)
    out.append(dict(paper="002", item="Theorem 1 (monotone decrease of the objective)",
                    paper_value=scorecard.paper_value("002", "Theorem 1"),
                    ours=f"non-increasing in all {len(rows)} runs" if mono
                    else f"increase observed in {sum(not r['monotone'] for r in rows)}/{len(rows)} runs",
                    data="random problems", settings=where, status="reproduced" if mono else "differs",
                    why="" if mono else "see the table below"))

    worst = max(max(abs(r["irls_gap"]), abs(r["active_gap"])) for r in rows)
    n_cert = sum(bool(r["irls_converged"] and r["active_converged"]) for r in rows)
    optimum = worst <= OPTIMUM_GAP and n_cert == len(rows)
    out.append(dict(paper="002", item="Sec. III-C, Algorithm 1 converges to the global optimum",
                    paper_value=scorecard.paper_value("002", "Eq. 8 and Algorithm 1"),
                    ours=f"max relative gap to cvxpy/Clarabel {worst:.1e}; runs certified (duality gap <= "
                         f"{c.gap_tol:g}, both solvers): {n_cert}/{len(rows)}",
                    data="random problems", settings=where, status="reproduced" if optimum else "differs",
                    why="" if optimum else f"gap above {OPTIMUM_GAP:g} or not certified"))

    r_irls, r_act = _median_ratio(rows, "t_irls"), _median_ratio(rows, "t_active")
    faster = r_irls > 1
    out.append(dict(paper="002", item="Sec. III-C, an efficient algorithm (speed against a generic solver)",
                    paper_value=scorecard.paper_value("002", "Sec. III-C, an efficient algorithm"),
                    ours=f"median CPU-time ratio cvxpy/Algorithm 1 {r_irls:.1f}x, cvxpy/active set {r_act:.1f}x at a "
                         f"certified gap <= {c.gap_tol:g} (this page's random problems; Nordland in "
                         "benchmarks/roms_vs_cvxpy.py)",
                    data="random problems", settings=where, status="reproduced" if faster else "differs",
                    why="" if faster else "Algorithm 1 is not faster than cvxpy/Clarabel here"))

    l0, lm = result["lambda0"], result["lambda_max"]
    diff = abs(l0["eq8"] - l0["lad"])
    reduces = diff <= LAMBDA0_RTOL * l0["lad"] and lm["max_abs_A"] < ZERO_A
    out.append(dict(paper="002", item="Sec. III-B, variants: lambda = 0 leaves the absolute-loss fit",
                    paper_value="loss only (similar to similarity scores)",
                    ours=f"optimum = sum of LS residual norms (diff {diff:.1e}); lambda1 = 1.5 lambda1_max: "
                         f"max |A| = {lm['max_abs_A']:.1e}",
                    data="random problem", settings=f"m={2 * c.n}, n={c.n // 2}, s={c.s}",
                    status="reproduced" if reduces else "differs", why="" if reduces else "mismatch"))
    return out


def fast_solver_note(result: dict, conf: roms_solver.Conf | str = "full") -> str:
    """One Markdown sentence on ``solve_roms_fast``: solves certified, gap to cvxpy, speed; flagged when a solve fails.

    A solve fails the note when it is not certified at the conf's gap or is
    more than :data:`OPTIMUM_GAP` from cvxpy's optimum.
    """
    c = _conf(conf)
    runs = list(result["rows"]) + list(result["sweep"])
    ok = sum(bool(r["fast_converged"]) for r in runs)
    worst = max(abs(r["fast_gap"]) for r in runs)
    good = ok == len(runs) and worst <= OPTIMUM_GAP
    return (f"**The fast solver** (`solve_roms_fast`, what the experiments call): {ok}/{len(runs)} solves "
            f"certified at gap <= {c.gap_tol:g}, max relative gap to cvxpy {worst:.1e}, median CPU-time ratio "
            f"cvxpy/fast {_median_ratio(result['rows'], 't_fast'):.0f}x on this page's problems"
            + ("." if good else f" -- **not every solve certified or within {OPTIMUM_GAP:g} of cvxpy**."))
