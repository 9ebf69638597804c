"""How many threads a computation runs with: one policy for this process, its threads and its Dask workers.

The bits of a floating-point result can depend on the number of threads a
library call runs on. Measured on the project's 2-core AMD EPYC: OpenBLAS
0.3.29 (numpy's) gives a float32 ``A @ B.T`` other bits at 1 and at 2 threads
in 197 of 200 random shapes, and one such bit flipped a mutual nearest
neighbour of the pipeline's geometric check (59 matches at 1 thread, 58 at
2); OpenCV 5.1's ``warpAffine`` of a BEV raster by 270 degrees differs in
about 500-770 of its 40,000 pixels at 1 and at 2 threads, and so do the
rotated frame's descriptors. Dask workers start with one BLAS thread and
OpenCV's default while the main process had two BLAS threads, so a serial
run and a Dask run gave other matches, inliers and closures.

So every computation of the library runs under one :class:`ThreadPolicy`
(:func:`policy`): BLAS (numpy's and scipy's OpenBLAS or MKL, through
threadpoolctl), other OpenMP runtimes, torch's intra-op threads of the thread
that computes, and OpenCV. The default, ``"reproducible"``, is one thread
each; parallelism comes from processes and threads running whole tasks
(Dask workers, the pipelined stream, the book's two notebook jobs), each
task with the same counts, so the bytes do not depend on how many of them
run. The policy is applied

- around every cached experiment (:func:`dynlcd.cache.cached`) and every
  stage of :class:`dynlcd.pipeline.LoopPipeline` (:func:`policy`, a context
  manager: on leaving, the previous counts come back);
- in every Dask worker: the workers start with the policy's environment
  (:func:`worker_env`), a plugin applies it when a worker starts
  (:func:`worker_plugin`, registered by :func:`dynlcd.parallel.client`, also
  on a remote scheduler's workers), and every task of
  :func:`dynlcd.parallel.map_ordered` runs inside :func:`policy` on the
  thread that runs it (OpenBLAS keeps its count per thread);

and recorded in ``run.json`` (:func:`describe`).

A preset may ask for other pool sizes (issue 30's real-time settings will):
add a :class:`ThreadPolicy` to :data:`THREAD_POLICIES` and pass it (or its
name) to :func:`policy`; :func:`describe` records it, so a run made under
another policy says so.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
import os
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, TypeVar

from dynlcd._presets import Presets

__all__ = ["ThreadPolicy", "THREAD_POLICIES", "DEFAULT_POLICY", "policy", "current", "computes", "apply_to_process",
           "worker_env", "worker_plugin", "describe", "resolve"]

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable[..., Any])


@dataclass(frozen=True)
class ThreadPolicy:
    """Thread counts every computation runs with.

    Attributes
    ----------
    name : str
        The preset's name (recorded in ``run.json``).
    blas : int
        Threads of each BLAS call (numpy's and scipy's OpenBLAS or MKL).
    openmp : int
        Threads of other OpenMP runtimes (scikit-learn's, torch's libgomp
        outside torch's own calls), per calling thread.
    torch : int
        torch intra-op threads of the thread that computes
        (``torch.set_num_threads`` acts on the calling thread's OpenMP team).
    torch_interop : int
        torch's inter-op pool; set once per process, before its first use
        (torch refuses later changes), so only a worker applies it.
    opencv : int
        OpenCV's threads (``cv2.setNumThreads``).
    env : tuple of (str, str)
        Further environment variables of worker processes (e.g. an OpenMP
        wait policy), set before they start.
    """

    name: str = "reproducible"
    blas: int = 1
    openmp: int = 1
    torch: int = 1
    torch_interop: int = 1
    opencv: int = 1
    env: tuple = field(default=())

    def __post_init__(self):
        for n in ("blas", "openmp", "torch", "torch_interop", "opencv"):
            v = getattr(self, n)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"ThreadPolicy.{n}: expected an integer >= 1, got {v!r}")
        for kv in self.env:
            if not (isinstance(kv, tuple) and len(kv) == 2 and all(isinstance(x, str) for x in kv)):
                raise ValueError(f"ThreadPolicy.env: expected (name, value) string pairs, got {kv!r}")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["env"] = [list(kv) for kv in self.env]
        return d


#: Named policies. ``"reproducible"`` (one thread each) is what every number of the book is computed with.
THREAD_POLICIES: Presets[ThreadPolicy] = Presets("thread policy", {"reproducible": ThreadPolicy()})

#: The policy computations use when none is named.
DEFAULT_POLICY = THREAD_POLICIES["reproducible"]


def resolve(p: ThreadPolicy | str | None = None) -> ThreadPolicy:
    """A policy from a policy, a preset name, or None (:data:`DEFAULT_POLICY`)."""
    if p is None:
        return DEFAULT_POLICY
    if isinstance(p, str):
        return THREAD_POLICIES[p]
    if not isinstance(p, ThreadPolicy):
        raise TypeError(f"policy: expected a ThreadPolicy or a preset name, got {type(p).__name__}")
    return p


# ------------------------------------------------------------ applying


def current() -> ThreadPolicy:
    """The policy active in this process (:func:`policy`), else :data:`DEFAULT_POLICY`."""
    return _PROCESS.active or DEFAULT_POLICY


def worker_env(p: ThreadPolicy | str | None = None) -> dict[str, str]:
    """Environment variables that start a child process's libraries with the policy's counts."""
    p = resolve(p)
    env = {"OMP_NUM_THREADS": str(p.openmp), "OPENBLAS_NUM_THREADS": str(p.blas), "MKL_NUM_THREADS": str(p.blas),
           "BLIS_NUM_THREADS": str(p.blas), "NUMEXPR_NUM_THREADS": "1", "VECLIB_MAXIMUM_THREADS": str(p.blas),
           "OPENCV_FOR_THREADS_NUM": str(p.opencv)}
    env.update(dict(p.env))
    return env


def _set_torch(n: int) -> int | None:
    """Set the calling thread's torch intra-op threads; the previous count (None when torch is not loaded)."""
    torch = sys.modules.get("torch")
    if torch is None:
        return None
    before = torch.get_num_threads()
    if before != n:
        torch.set_num_threads(n)
    return before


def _set_opencv(n: int) -> int:
    import cv2  # loaded here, so a first import inside a block cannot start at OpenCV's default count

    before = cv2.getNumThreads()
    if before != n:
        cv2.setNumThreads(n)
    return before


class _Process:
    """The process-wide part (environment, OpenCV): set by the first block to enter, restored by the last."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.depth = 0
        self.active: ThreadPolicy | None = None
        self.permanent: ThreadPolicy | None = None  # set by apply_to_process (a worker's)
        self.undo: list = []

    def enter(self, p: ThreadPolicy) -> None:
        with self.lock:
            if self.depth and self.active is not None and self.active != p:
                raise RuntimeError(f"thread policy {p.name!r} requested while {self.active.name!r} is active "
                                   "in this process (one policy at a time)")
            if self.depth == 0:
                self.undo = _apply_process_wide(p)
                self.active = p
            self.depth += 1

    def leave(self, thread_undo: list) -> None:
        """Leave; ``thread_undo`` (the calling thread's BLAS limits) runs only if no other block is open.

        OpenBLAS keeps its thread count per calling thread (measured with
        0.3.29: a limit set in one thread does not reach another), other
        builds keep one for the process; undoing only when the last block
        closes is right for both (a thread that left earlier keeps the
        policy's counts).
        """
        with self.lock:
            self.depth -= 1
            if self.depth == 0:
                for fn in reversed(thread_undo):
                    fn()
                for fn in reversed(self.undo):
                    fn()
                self.undo, self.active = [], self.permanent


_PROCESS = _Process()
_LOCAL = threading.local()
_CONTROLLER: list = [None, -1]  # threadpoolctl's controller and len(sys.modules) when it was made


def _controller():
    """threadpoolctl's view of the loaded BLAS/OpenMP libraries, made again when modules were imported since.

    Listing the libraries takes tens of milliseconds; setting their limits
    through a kept controller a tenth of one, so a stream can enter the
    policy every frame.
    """
    import numpy  # noqa: F401  # its BLAS is loaded, so the limit reaches it

    if "scipy" in sys.modules:
        import scipy.linalg  # noqa: F401  # scipy's own BLAS
    if _CONTROLLER[0] is None or _CONTROLLER[1] != len(sys.modules):
        from threadpoolctl import ThreadpoolController

        _CONTROLLER[:] = [ThreadpoolController(), len(sys.modules)]
    return _CONTROLLER[0]


def _apply_process_wide(p: ThreadPolicy) -> list:
    """Apply ``p``'s process-wide settings (environment, OpenCV); the callables that undo them."""
    undo: list = []
    # libraries first loaded inside the block read these when they load
    saved = {k: os.environ.get(k) for k in worker_env(p)}
    os.environ.update(worker_env(p))

    def env_back():
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v

    undo.append(env_back)
    before = _set_opencv(p.opencv)
    undo.append(lambda: _set_opencv(before))
    return undo


def _apply_thread(p: ThreadPolicy) -> list:
    """Apply ``p``'s BLAS and OpenMP counts for the calling thread; the callables that undo them."""
    limits = _controller().limit(limits={"blas": p.blas, "openmp": p.openmp})
    return [limits.restore_original_limits]


@contextlib.contextmanager
def policy(p: ThreadPolicy | str | None = None) -> Iterator[ThreadPolicy]:
    """Run a block under a thread policy.

    ``None`` keeps the policy active in this process (a caller chose one,
    e.g. ``dynlcd run --threads``), else :data:`DEFAULT_POLICY`.

    Re-entrant and usable from several threads at once: each thread's first
    block sets its BLAS, OpenMP and torch counts, the first block of the
    process OpenCV's and the environment; torch's count comes back when the
    thread's block ends, the rest when the process's last block ends.

    Raises
    ------
    RuntimeError
        Another policy is active in this process.
    """
    p = _PROCESS.active if p is None and _PROCESS.active is not None else resolve(p)
    _PROCESS.enter(p)
    depth = getattr(_LOCAL, "depth", 0)
    thread_undo: list = []
    torch_before = None
    try:
        if depth == 0:
            thread_undo = _apply_thread(p)
            torch_before = _set_torch(p.torch)
    except BaseException:
        _PROCESS.leave(thread_undo)
        raise
    _LOCAL.depth = depth + 1
    try:
        yield p
    finally:
        _LOCAL.depth = depth
        if depth == 0 and torch_before is not None:
            _set_torch(torch_before)
        _PROCESS.leave(thread_undo)


def computes(fn: F) -> F:
    """Decorate a function so it runs under the default thread policy (:func:`policy`)."""

    @functools.wraps(fn)
    def under_policy(*args, **kwargs):
        with policy():
            return fn(*args, **kwargs)

    return under_policy  # type: ignore[return-value]


def apply_to_process(p: ThreadPolicy | str | None = None) -> dict:
    """Apply a policy for good: this process's environment, OpenCV, torch and the calling thread's BLAS.

    A worker's initialiser (:func:`worker_plugin`); the worker's tasks also
    run inside :func:`policy` (:func:`dynlcd.parallel.map_ordered`), which
    sets the counts of the thread each task runs on. Returns :func:`describe`.
    """
    p = resolve(p)
    os.environ.update(worker_env(p))
    _apply_process_wide(p)
    _apply_thread(p)
    import torch

    torch.set_num_threads(p.torch)
    try:
        torch.set_num_interop_threads(p.torch_interop)
    except RuntimeError:  # the inter-op pool already started: torch refuses a change
        log.debug("torch inter-op threads already fixed at %d", torch.get_num_interop_threads())
    _PROCESS.active = _PROCESS.permanent = p
    return describe(p)


def describe(p: ThreadPolicy | str | None = None) -> dict:
    """The policy and what the loaded libraries report, for ``run.json``.

    Returns
    -------
    dict
        ``policy`` (its fields), ``torch`` (intra-op threads of the calling
        thread, or None when torch is not loaded), ``blas`` (one entry per
        loaded BLAS/OpenMP library: its API, version, threads, and the CPU
        kernel set it chose) and ``opencv``.
    """
    p = resolve(p)
    libs = [{k: d.get(k) for k in ("user_api", "internal_api", "version", "num_threads", "architecture",
                                    "threading_layer")} for d in _controller().info()]
    torch = sys.modules.get("torch")
    cv2 = sys.modules.get("cv2")
    return {"policy": p.to_dict(), "torch": torch.get_num_threads() if torch is not None else None,
            "libraries": libs, "opencv": cv2.getNumThreads() if cv2 is not None else None}


# ------------------------------------------------------------ Dask workers


def worker_plugin(p: ThreadPolicy | str | None = None):
    """A ``distributed.WorkerPlugin`` that applies the policy in each worker process when it starts.

    Registered by :func:`dynlcd.parallel.client` on local and remote clusters,
    so a worker's counts equal the main process's whatever its environment.
    """
    from distributed.diagnostics.plugin import WorkerPlugin

    policy_ = resolve(p)

    class ThreadPolicyPlugin(WorkerPlugin):
        name = "dynlcd-thread-policy"

        def __init__(self, pol: ThreadPolicy):
            self.policy = pol

        def setup(self, worker):  # runs in the worker process
            info = apply_to_process(self.policy)
            log.debug("worker %s: thread policy %s", getattr(worker, "address", "?"), info)

    return ThreadPolicyPlugin(policy_)

