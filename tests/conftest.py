"""Shared fixtures: the project root and the real-data folder (skipped when absent)."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Variables Dask's nanny writes into the process that starts a LocalCluster, as they were before any did.
ENV_AT_START = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                               "PYTHONHASHSEED", "MALLOC_TRIM_THRESHOLD_")}


@pytest.fixture(scope="session")
def project_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real data folder (``$DYNLCD_DATA_ROOT`` or a ``shared/data`` folder above, see ``dynlcd.data_root``); skip if absent."""
    import os

    from dynlcd.paths import DATA_ROOT_ENV

    env = os.environ.get(DATA_ROOT_ENV)
    p = Path(env) if env else ROOT.parent / "shared" / "data"
    if not p.is_dir():
        pytest.skip(f"real data not found at {p} (set ${DATA_ROOT_ENV})")
    return p


# ------------------------------------------------------------------ Dask and load

#: Bounds that only catch a hang: a LocalCluster on a 2-core machine under a load of 20 took ~40 s to start.
DASK_TIMEOUTS = {"distributed.comm.timeouts.connect": "300s", "distributed.comm.timeouts.tcp": "600s",
                 "distributed.deploy.lost-worker-timeout": "600s"}


@pytest.fixture(scope="session")
def dask_config():
    """Generous Dask timeouts for the whole session (no test depends on how fast a cluster starts)."""
    dask = pytest.importorskip("dask")
    pytest.importorskip("distributed")
    with dask.config.set(DASK_TIMEOUTS):
        yield


#: The clusters open now (fixture name -> the stack that closes it) and the last test (node id) naming each.
_CLUSTERS: dict[str, contextlib.ExitStack] = {}
_LAST_USER: dict[str, str] = {}


def _cluster(name: str, **kwargs):
    """Open a cluster for the fixture ``name``; :func:`pytest_runtest_teardown` closes it after its last test."""
    from dynlcd.parallel import client

    with contextlib.ExitStack() as stack:
        c = stack.enter_context(client(**kwargs))
        _CLUSTERS[name] = stack
        yield c
        _CLUSTERS.pop(name, None)


@pytest.fixture(scope="session")
def dask_processes(dask_config):
    """One LocalCluster of two process workers, shared by every test that needs one (closed after the last)."""
    yield from _cluster("dask_processes", workers=2)


@pytest.fixture(scope="module")
def dask_threads(dask_config):
    """A LocalCluster of two thread workers for a module (in this process: cheap to start, not to keep idle)."""
    yield from _cluster("dask_threads", workers=2, processes=False)


def pytest_collection_finish(session):
    """Note the last test that names each cluster fixture (directly or through another fixture)."""
    _LAST_USER.clear()
    for item in session.items:
        for name in ("dask_processes", "dask_threads"):
            if name in getattr(item, "fixturenames", ()):
                _LAST_USER[name] = item.nodeid


@pytest.hookimpl(trylast=True)
def pytest_runtest_teardown(item, nextitem):
    """Close a cluster once its last test has run, not at the end of the session (or module).

    An idle LocalCluster still costs CPU (heartbeats of the scheduler and
    the workers: about a tenth of a core for the two of them), which the
    rest of the session would pay for minutes. A test must name the fixture
    (an argument, or a fixture's argument) to be counted as a user.
    """
    for name, nodeid in _LAST_USER.items():
        if item.nodeid == nodeid and name in _CLUSTERS:
            _CLUSTERS.pop(name).close()


#: Longest a CPU hog may run (it is stopped at the end of its test; this only bounds a killed session).
HOG_SECONDS = 1800


@pytest.fixture
def cpu_hog():
    """A busy loop on every core while the test runs (bounded; stopped when the test ends).

    The determinism tests run once quiet and once beside it: a result that
    depends on the load, a time budget or a thread count shows up as a
    difference.
    """
    import subprocess
    import sys

    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    code = f"import time\nend = time.monotonic() + {HOG_SECONDS}\nwhile time.monotonic() < end:\n    pass\n"
    procs = [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n)]
    try:
        yield n
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


@pytest.fixture(params=["quiet", "beside a CPU hog"])
def load(request):
    """Parametrise a determinism test: as it is, then with :func:`cpu_hog` running."""
    if request.param != "quiet":
        request.getfixturevalue("cpu_hog")
    return request.param
