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
def thread_client(dask_threads):
    return dask_threads


def test_map_ordered_keeps_order(thread_client):
    items = list(range(40))
    fn = functools.partial(operator.mul, 3)
    assert map_ordered(fn, items) == [3 * x for x in items]
    assert map_ordered(fn, items, client=thread_client) == [3 * x for x in items]
    assert map_ordered(fn, items, client=thread_client, batch=7, progress=True) == [3 * x for x in items]
    # items sent to the workers first: the same results in the same order, equal items included
    same = [5] * 3 + items
    assert map_ordered(fn, same, client=thread_client, batch=6, scatter=True) == [3 * x for x in same]


def _product(seed: int):
    """A float32 product whose bits depend on the BLAS thread count (OpenBLAS splits its rows between threads)."""
    import numpy as np

    rng = np.random.default_rng(seed)
    a, b = rng.random((700, 128), dtype=np.float32), rng.random((650, 128), dtype=np.float32)
    return a @ b.T


def test_map_ordered_on_process_workers(dask_processes):
    import os

    import numpy as np
    from conftest import ENV_AT_START
    from threadpoolctl import threadpool_limits

    c = dask_processes
    assert map_ordered(math.sqrt, [4.0, 9.0, 2.0], client=c) == [2.0, 3.0, math.sqrt(2.0)]
    env = c.run(lambda: {k: os.environ.get(k) for k in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS",
                                                        "OPENBLAS_NUM_THREADS", "OPENCV_FOR_THREADS_NUM")})
    assert len(env) == 2
    # glibc's default allocator behaviour (Dask's 64 KiB trim threshold slowed extraction 1.7x); the thread
    # policy's counts from the start
    assert all(e == {"MALLOC_TRIM_THRESHOLD_": None, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                     "OPENCV_FOR_THREADS_NUM": "1"} for e in env.values())
    # a task's bits are the main process's under the policy, whatever BLAS threads this process has
    with threadpool_limits(2, user_api="blas"):
        serial = map_ordered(_product, [0, 1])
        np.testing.assert_array_equal(serial[0], _product_one_thread(0))
    for a, b in zip(map_ordered(_product, [0, 1], client=c), serial, strict=True):
        np.testing.assert_array_equal(a, b)
    # starting the cluster left this process's environment as it was (Dask's nanny writes its variables here)
    assert {k: os.environ.get(k) for k in ENV_AT_START} == ENV_AT_START


def _product_one_thread(seed):
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, user_api="blas"):
        return _product(seed)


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
