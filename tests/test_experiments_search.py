"""dynlcd.experiments._search: picks that say how they were decided, axes that grow at their edges."""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd.experiments._search import Axis, pick, round_sig, search


def test_round_sig_keeps_four_digits():
    assert round_sig(0.0094868329805) == 0.009487 and round_sig(2.0) == 2.0


def _s(r100, ap=0.5):
    return {"r100": r100, "ap": ap}


def test_pick_by_recall_then_ap_then_plateau_middle():
    assert pick([("a", _s(0.1)), ("b", _s(0.3)), ("c", _s(0.2))]) == ("b", "recall", 1)
    assert pick([("a", _s(0.3, 0.4)), ("b", _s(0.3, 0.6)), ("c", _s(0.1, 0.9))]) == ("b", "AP (recall tied)", 2)
    key, how, tied = pick([(k, _s(0.0, 0.2)) for k in "abcde"])
    assert key == "c" and how.startswith("plateau middle") and "5" in how and tied == 5


def test_axis_extends_by_a_log_step_within_floor_cap_and_budget():
    ax = Axis([0.01, 0.1], floor=1e-3, cap=1.0, kind="lambda", budget=2)
    assert ax.extend("low") and ax.values[0] == pytest.approx(1e-3)
    assert not ax.extend("low")  # the next step, 1e-4, is below the floor
    assert ax.extend("high") and ax.values[-1] == pytest.approx(1.0)
    assert not ax.extend("high") and ax.at_limit("high")  # λ_max: nothing beyond
    assert ax.log == ["low +0.001", "high +1"]
    assert ax.describe(1.0) == (0, "at the upper edge (the limit)")
    assert ax.describe(0.1) == (1, "1 step inside")
    s = Axis([5, 10], floor=2, cap=40, kind="s", budget=1)
    assert s.extend("high") and s.values == [5, 10, 20]
    assert not s.extend("high") and s.describe(20) == (0, "at the upper edge (extension budget used)")


def test_search_extends_the_grid_until_the_choice_is_inside():
    """Recall peaks at 0.004: the grid [0.01, 0.03, 0.1] must grow downwards twice to bracket it."""
    calls = []

    def evaluate(keys):
        calls.append(list(keys))
        return {k: {"paper": _s(1 - abs(np.log(k[0] / 0.004)) / 10)} for k in keys}

    axes = {"f1": Axis([0.01, 0.03, 0.1], floor=1e-4, cap=1.0, kind="lambda", budget=3)}
    key, how, *_ = search(axes, evaluate, ["paper"])["paper"]
    assert key[0] == pytest.approx(0.003333, rel=1e-3) and how == "recall"
    assert axes["f1"].values[0] < key[0] < axes["f1"].values[-1]
    assert len(axes["f1"].log) == 2 and all(x.startswith("low") for x in axes["f1"].log)
    # budget 0: the edge choice stays, and says so
    axes = {"f1": Axis([0.01, 0.03, 0.1], floor=1e-4, cap=1.0, kind="lambda", budget=0)}
    key, *_ = search(axes, evaluate, ["paper"])["paper"]
    assert key == (0.01,) and axes["f1"].describe(0.01)[1] == "at the lower edge (extension budget used)"
