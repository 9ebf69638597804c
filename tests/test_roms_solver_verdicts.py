"""dynlcd.experiments.roms_solver_verdicts: page 30's claim rules, each on a case that passes and one that fails."""

from __future__ import annotations

import pytest

from dynlcd.experiments import roms_solver
from dynlcd.experiments import roms_solver_verdicts as rv


def _row(**kw):
    r = dict(monotone=True, irls_gap=1e-6, active_gap=-1e-7, irls_converged=True, active_converged=True,
             fast_gap=1e-6, fast_converged=True, t_cvxpy=2.0, t_irls=1.0, t_active=0.5, t_fast=0.1)
    return {**r, **kw}


def _result(rows=None, sweep=None, eq8=3.0, lad=3.0, max_abs_a=0.0):
    return {"rows": rows if rows is not None else [_row(), _row()], "sweep": sweep if sweep is not None else [_row()],
            "lambda0": {"eq8": eq8, "lad": lad}, "lambda_max": {"lam1": 1.0, "max_abs_A": max_abs_a},
            "shapes": [[40, 80, None]], "versions": {"l21": [0.2, 0.0]}}


def _status(result, item):
    return next(v["status"] for v in rv.verdicts(result, "smoke") if v["item"].startswith(item))


def test_theorem_1_monotone_decrease():
    assert _status(_result(), "Theorem 1") == "reproduced"
    v = next(v for v in rv.verdicts(_result([_row(), _row(monotone=False)]), "smoke") if v["item"].startswith("Theorem"))
    assert v["status"] == "differs" and "1/2 runs" in v["ours"]


@pytest.mark.parametrize("row, status", [
    (_row(), "reproduced"),
    (_row(irls_gap=2 * rv.OPTIMUM_GAP), "differs"),
    (_row(active_gap=-2 * rv.OPTIMUM_GAP), "differs"),
    (_row(active_converged=False), "differs"),   # within the gap but not certified
])
def test_global_optimum_needs_the_gap_and_the_certificate(row, status):
    assert _status(_result([_row(), row]), "Sec. III-C, Algorithm 1 converges") == status


def test_speed_claim_is_the_median_cpu_ratio_above_one():
    assert _status(_result([_row(t_irls=1.0), _row(t_irls=1.5)]), "Sec. III-C, an efficient") == "reproduced"
    assert _status(_result([_row(t_irls=1.0), _row(t_irls=3.0), _row(t_irls=2.5)]),
                   "Sec. III-C, an efficient") == "differs"  # median ratio 2/2.5 < 1


def test_lambda_zero_reduction():
    assert _status(_result(eq8=3.0, lad=3.0 * (1 + 1e-10)), "Sec. III-B") == "reproduced"
    assert _status(_result(eq8=3.0, lad=3.0 * (1 + 1e-8)), "Sec. III-B") == "differs"
    assert _status(_result(max_abs_a=2 * rv.ZERO_A), "Sec. III-B") == "differs"


def test_fast_solver_note_flags_an_uncertified_or_far_solve():
    assert rv.fast_solver_note(_result(), "smoke").endswith("problems.")
    assert "2/3 solves" in rv.fast_solver_note(_result(sweep=[_row(fast_converged=False)]), "smoke")
    assert "not every solve" in rv.fast_solver_note(_result(sweep=[_row(fast_gap=2 * rv.OPTIMUM_GAP)]), "smoke")


def test_settings_name_the_conf_that_ran():
    c = roms_solver.confs["smoke"]
    assert f"certified gap <= {c.gap_tol:g}" in rv.settings(_result(), "smoke") and f"s={c.s}" in rv.settings(_result(), c)
    from dynlcd import scorecard

    assert all(scorecard.claim(**v).status in scorecard.STATUSES for v in rv.verdicts(_result(), "smoke"))
