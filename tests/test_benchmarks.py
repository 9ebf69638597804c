"""The benchmark scripts parse, and their shared timing helpers measure what they say."""

from __future__ import annotations

import importlib.util
import py_compile
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def timing():
    spec = importlib.util.spec_from_file_location("_timing", BENCH / "_timing.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("script", sorted(p.name for p in BENCH.glob("*.py")))
def test_script_compiles(script):
    py_compile.compile(str(BENCH / script), doraise=True)


def test_best_of_returns_the_fastest_call_and_the_result(timing, monkeypatch):
    clock = iter([0.0, 3.0, 10.0, 11.0, 20.0, 22.0])  # calls of 3 s, 1 s, 2 s
    monkeypatch.setattr(timing.time, "perf_counter", lambda: next(clock))
    calls = []
    seconds, out = timing.best_of(lambda: calls.append(1) or len(calls), repeat=3)
    assert seconds == 1.0 and out == 3 and len(calls) == 3


def test_median_time_warms_up_once_untimed(timing, monkeypatch):
    clock = iter([0.0, 5.0, 10.0, 11.0, 20.0, 29.0])  # timed calls of 5 s, 1 s, 9 s
    monkeypatch.setattr(timing.time, "perf_counter", lambda: next(clock))
    calls = []
    assert timing.median_time(lambda: calls.append(1), repeat=3) == 5.0
    assert len(calls) == 4


def test_scripts_import_the_helpers_from_their_own_folder():
    uses = [p.name for p in BENCH.glob("*.py") if "from _timing import" in p.read_text()]
    assert len(uses) >= 5
    for p in BENCH.glob("*.py"):
        text = p.read_text()
        assert "def best_of(" not in text or p.name == "_timing.py", f"{p.name}: use benchmarks/_timing.py"
