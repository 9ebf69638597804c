"""dynlcd.parallel and experiments.sweep: Dask results equal serial ones, exactly."""

from __future__ import annotations

import functools
import math
import operator
import subprocess
import sys
from dataclasses import dataclass

import pytest

from dynlcd.experiments import cached, grid, sweep
from dynlcd.parallel import client, map_ordered

distributed = pytest.importorskip("distributed")


def test_no_distributed_at_import_time():
    # every module of the library, the ones that use Dask (pipeline, experiments, cli) included
    code = ("import importlib, pkgutil, sys, dynlcd\n"
            "names = [m.name for m in pkgutil.walk_packages(dynlcd.__path__, 'dynlcd.')]\n"
            "for name in names: importlib.import_module(name)\n"
            "assert {'dynlcd.parallel', 'dynlcd.pipeline.detector', 'dynlcd.experiments.roms_fig5', 'dynlcd.cli'}"
            " <= set(sys.modules), names\n"
            "loaded = sorted(k for k in sys.modules if k.split('.')[0] in ('dask', 'distributed'))\n"
            "assert not loaded, loaded[:5]")
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("kwargs, match", [
    ({"scheduler": "localhost:8786"}, "scheduler: expected an address like tcp://host:8786"),
    ({"workers": 0}, r"workers: expected an integer in \[1, inf\], got 0"),
    ({"threads_per_worker": 0}, r"threads_per_worker: expected an integer in \[1, inf\]"),
])
def test_client_refuses_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        client(**kwargs)


def test_scheduler_from_environment_is_checked(monkeypatch):
    monkeypatch.setenv("DYNLCD_SCHEDULER", "no-scheme")
    with pytest.raises(ValueError, match="'no-scheme'"):
        client()


@pytest.fixture(scope="module")
def thread_client():
    with client(workers=2, processes=False) as c:
        yield c


def test_map_ordered_keeps_order(thread_client):
    items = list(range(40))
    fn = functools.partial(operator.mul, 3)
    assert map_ordered(fn, items) == [3 * x for x in items]
    assert map_ordered(fn, items, client=thread_client) == [3 * x for x in items]
    assert map_ordered(fn, items, client=thread_client, batch=7, progress=True) == [3 * x for x in items]
    # items sent to the workers first: the same results in the same order, equal items included
    same = [5] * 3 + items
    assert map_ordered(fn, same, client=thread_client, batch=6, scatter=True) == [3 * x for x in same]


def test_map_ordered_on_process_workers():
    import os

    with client(workers=2) as c:
        assert map_ordered(math.sqrt, [4.0, 9.0, 2.0], client=c) == [2.0, 3.0, math.sqrt(2.0)]
        env = c.run(lambda: {k: os.environ.get(k) for k in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS")})
    assert len(env) == 2
    # glibc's default allocator behaviour (Dask's 64 KiB trim threshold slowed extraction 1.7x), one thread each
    assert all(e == {"MALLOC_TRIM_THRESHOLD_": None, "OMP_NUM_THREADS": "1"} for e in env.values())


@dataclass(frozen=True)
class Conf:
    lam: float = 0.1
    s: int = 5
    name: str = "x"


CALLS: list[Conf] = []


def toy_main(conf: Conf, *, cache_dir=None):
    def compute():
        CALLS.append(conf)
        return [{"metric": "a", "value": conf.lam * conf.s}, {"metric": "b", "value": conf.s - conf.lam}]

    return cached("toy", conf, compute, inputs=[], cache_dir=cache_dir)


def test_grid_and_sweep_serial_equals_dask_and_resumes(tmp_path, thread_client):
    confs = grid(Conf(), lam=[0.1, 1.0], s=[5, 10])
    assert [(c.lam, c.s) for c in confs] == [(0.1, 5), (0.1, 10), (1.0, 5), (1.0, 10)]
    CALLS.clear()
    serial = sweep(toy_main, confs, cache_dir=tmp_path / "a")
    assert len(CALLS) == 4
    assert serial.columns == ["lam", "s", "metric", "value"] and len(serial) == 8
    assert serial.where(lam=1.0, s=10, metric="a")[0]["value"] == 10.0
    dask = sweep(toy_main, confs, client=thread_client, cache_dir=tmp_path / "b")
    assert dask == serial
    CALLS.clear()
    again = sweep(toy_main, confs, cache_dir=tmp_path / "a")  # every conf cached: nothing recomputed
    assert again == serial and CALLS == []
    with pytest.raises(ValueError, match="axis 's' has no values"):
        grid(Conf(), s=[])
