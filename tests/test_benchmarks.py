"""The benchmark scripts run (``--quick``, tiny sizes) and print their ratios; the timing helpers measure what they say."""

from __future__ import annotations

import importlib.util
import os
import py_compile
import re
import subprocess
import sys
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


#: What each script's ``--quick`` run must print: a regular expression with one
#: group (a positive ratio) and how many lines must match it.
RATIO_LINES = {
    "bow_speed.py": (r"ratio\s+([\d.]+), max \|diff\|", 6),
    "dask_run.py": (r"ratio serial/dask ([\d.]+); identical results: yes", 1),
    "datasets_speed.py": (r"ratio ([\d.]+)", 2),
    "dynamics_speed.py": (r"^Eq\. .* ms\s+([\d.]+)x$", 5),
    "features_speed.py": (r"([\d.]+) x SIFT speed", 1),
    "kmeans_speed.py": (r"ratio former/scikit-learn ([\d.]+); inertia", 3),
    "page28_cost.py": (r"^ratio extraction/all ([\d.]+)$", 1),
    "pipeline_speed.py": (r"ratio (?:today/real-time|ours/OpenCV) ([\d.]+)", 3),
    "roms_vs_cvxpy.py": (r"ratio cvxpy/fast ([\d.]+)$", 2),
    "surf_speed.py": (r"ratio\s+([\d.]+)", 4),
    "synth_fps.py": (r"speed-up over naive: ([\d.]+)x wall", 1),
}


def test_every_script_has_a_quick_run():
    scripts = {p.name for p in BENCH.glob("*.py") if not p.name.startswith("_")}
    assert scripts == set(RATIO_LINES)


@pytest.fixture(scope="module")
def bench_env():
    env = dict(os.environ, MPLBACKEND="Agg", PYTHONHASHSEED="0")
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[name] = "1"
    return env


@pytest.mark.parametrize("script", sorted(RATIO_LINES))
def test_quick_run_prints_its_ratios(script, bench_env):
    proc = subprocess.run([sys.executable, script, "--quick"], cwd=BENCH, env=bench_env,
                          capture_output=True, text=True, timeout=1200)  # only catches a hang: no wall-time bound
    assert proc.returncode == 0, f"{script} --quick failed:\n{proc.stderr[-2000:]}"
    out = proc.stdout
    assert out.startswith("--quick (a smoke run, not a measurement)")
    pattern, n = RATIO_LINES[script]
    ratios = [float(m.group(1)) for m in re.finditer(pattern, out, re.MULTILINE)]
    assert len(ratios) >= n, f"{script}: expected {n} ratio lines matching {pattern!r}, got:\n{out}"
    assert all(r > 0 for r in ratios), out
    if script == "roms_vs_cvxpy.py":  # timed at equal certified gap: every solve (and Clarabel's answer) within 1e-4
        gaps = [float(x) for x in re.findall(r"(?:gap|cvx cert) +(\S+?)\)", out)]
        assert len(gaps) >= 8 and all(abs(g) <= 1e-4 for g in gaps), out
        # part 2 rows: certified k/n as called (then how many by the finish) | certified k/n by the ADMM alone
        rows = re.findall(r"^\s+(?:l21|g1|full)\s.*?\s(\d+)/(\d+)\s+\d+/\d+ \|.*\s(\d+)/(\d+)\s+\S+ / \S+$", out,
                          re.MULTILINE)
        assert len(rows) == 6 and all(a == b and c == d for a, b, c, d in rows), out


def test_quick_replaces_only_the_given_settings(timing, capsys):
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--seed", type=int, default=3)
    full = timing.parse_args(ap, [], quick=dict(sizes=[5]))
    assert (full.sizes, full.seed, full.quick) == ([100, 1000], 3, False)
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 1000])
    ap.add_argument("--seed", type=int, default=3)
    quick = timing.parse_args(ap, ["--quick"], quick=dict(sizes=[5]))
    assert (quick.sizes, quick.seed) == ([5], 3)
    assert "not a measurement" in capsys.readouterr().out
    ap = argparse.ArgumentParser()
    with pytest.raises(AttributeError, match="nope"):
        timing.parse_args(ap, ["--quick"], quick=dict(nope=1))


def test_dask_run_writes_the_book_table_it_measured(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))
    spec = importlib.util.spec_from_file_location("dask_run", BENCH / "dask_run.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    serial = {**{k: 4.0 for k in mod.STAGES}, "total": 20.0}
    dask = {**{k: 2.0 for k in mod.STAGES}, "verify": 1.6, "total": 11.6, "startup": 3.0}
    rec = dict(command="python benchmarks/dask_run.py --frames 2000 --workers 2", date="2026-12-15", frames=2000,
               config="fused", workers=2, machine="2 cores of an X CPU, load average 0.1 before the runs",
               serial=serial, dask=dask, identical=True)
    text = mod.fragment(rec)
    assert text.count("| 4.0 s | 2.0 s | 2.00 |") == 4 and "| 4.0 s | 1.6 s | 2.50 |" in text
    assert "| **the whole run** | **20.0 s** | **11.6 s** | **1.72** |" in text
    assert "2 cores of an X CPU" in text and "2026-12-15" in text and "are identical" in text
    assert "NOT identical" in mod.fragment({**rec, "identical": False})
    # the page shows the table the benchmark writes
    page = (BENCH.parent / "book" / "running_at_scale.md").read_text()
    assert "```{include} _generated/dask_run.md" in page and mod.BOOK_FRAGMENT.is_file()
