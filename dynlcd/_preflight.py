"""Up-front checks of the ``dynlcd`` commands' arguments (the validation layer of each entry point).

Everything here runs before the first expensive step (feature extraction, a
notebook, a figure), so a bad argument costs nothing and its error names it:
``--out`` that is an existing file or a folder this command did not write,
``--radius nan``, a negative ``--min-gap``, a missing ``--weights`` /
``--vocabulary``,
``--workers`` beyond this machine's CPUs, a Dask scheduler (``--scheduler``
or ``$DYNLCD_SCHEDULER``) that does not answer, ``-j`` / ``--timeout``
outside their ranges.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

from dynlcd._checks import check_positive
from dynlcd._io import check_output_dir
from dynlcd.runs import RUN_OWNER, is_run_folder

__all__ = ["RUN_OWNER", "check_run_args", "check_eval_args", "check_radius", "is_run_folder", "check_cpus",
           "run_scheduler", "check_scheduler", "check_book_args"]

#: Seconds a scheduler address gets to answer before ``dynlcd run`` gives up (Dask itself waits 30).
CONNECT_TIMEOUT = 3.0



def check_radius(value, what: str = "--radius") -> None:
    """A finite radius in metres > 0 (None: the default is used)."""
    if value is not None:
        check_positive(value, what)


def _check_min_gap(value) -> None:
    if value is not None:
        check_positive(value, "--min-gap", allow_zero=True)


def check_cpus(value, what: str, hint: str = "") -> int:
    """A count of parallel processes or threads: an integer from 1 to the CPUs this process may use."""
    from dynlcd.parallel import default_workers

    n = default_workers()
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= n:
        raise ValueError(f"{what}: expected an integer from 1 to {n} (the CPUs this machine gives the process), "
                         f"got {value!r}{hint}")
    return value


def run_scheduler(scheduler: str | None, workers: int | None) -> tuple[str | None, str]:
    """The scheduler address ``dynlcd run`` uses, and the argument it came from (for messages).

    ``--scheduler`` if given; else ``$DYNLCD_SCHEDULER`` unless ``--workers``
    asks for a local cluster (as ``--help`` says); else None.
    """
    from dynlcd.parallel import SCHEDULER_ENV

    if scheduler is not None:
        return scheduler, "--scheduler"
    env = os.environ.get(SCHEDULER_ENV) or None
    if env is not None and workers is None:
        return env, f"${SCHEDULER_ENV}"
    return None, ""


def check_scheduler(address: str, what: str = "--scheduler", timeout: float = CONNECT_TIMEOUT) -> str:
    """A Dask scheduler address that answers: ``tcp://HOST:PORT`` (or ``tls://``) reached within ``timeout`` s.

    Other schemes (``ucx://``, ``inproc://``) are checked for their form and
    for a Dask transport that can connect over them here (``ucx://`` without
    its library is refused now, not after the dataset is read).
    """
    from urllib.parse import urlsplit

    form = f"{what}: expected an address like tcp://host:8786, got {address!r}"
    if "://" not in str(address):
        raise ValueError(form)
    try:
        u = urlsplit(str(address))
        host, port = u.hostname, u.port
    except ValueError:  # a malformed host ("tcp://[::1") or port ("tcp://h:99999")
        host, port = None, None
        u = None
    if u is None or u.scheme in ("tcp", "tls"):
        if not host or port is None:
            raise ValueError(f"{what}: expected an address like tcp://host:8786 (with a port), got {address!r}")
        try:
            with socket.create_connection((host, port), timeout=timeout):
                pass
        except OSError as exc:
            why = exc.strerror or type(exc).__name__
            raise ValueError(f"{what}: no Dask scheduler answers at {address} ({why} within {timeout:g} s); "
                             "start it, or drop the address to run here") from None
    else:
        try:
            from distributed.comm.registry import get_backend

            get_backend(u.scheme).get_connector()
        except Exception as exc:  # an unknown scheme, or a transport whose library is missing
            raise ValueError(f"{what}: Dask cannot connect over {u.scheme}:// here ({type(exc).__name__}); "
                             "expected an address like tcp://host:8786") from None
    return str(address)


def check_run_args(args) -> Path:
    """Check ``dynlcd run`` arguments; returns the output folder (not created)."""
    check_radius(args.radius)
    _check_min_gap(args.min_gap)
    if args.threads is not None:
        check_cpus(args.threads, "--threads")
    workers, scheduler = getattr(args, "workers", None), getattr(args, "scheduler", None)
    if workers is not None and scheduler is not None:
        raise ValueError("--workers, --scheduler: give one (--workers starts a local cluster, --scheduler joins one)")
    if workers is not None:
        check_cpus(workers, "--workers", "; for more, start a Dask cluster and pass --scheduler")
    address, source = run_scheduler(scheduler, workers)
    stream = getattr(args, "stream", False)
    if stream and not args.vocabulary:
        raise ValueError("--stream: needs --vocabulary (a frame-by-frame run cannot fit NetVLAD centres on later frames)")
    if stream and (workers is not None or scheduler is not None):
        raise ValueError("--stream: runs in this process; drop --workers/--scheduler")
    if workers is not None or (address is not None and not stream):
        import importlib.util

        if importlib.util.find_spec("distributed") is None:
            raise ValueError(f"{source or '--workers'}: needs Dask: pip install 'dynlcd[scale]'")
    root = Path(args.root)
    if not root.is_dir():
        raise FileNotFoundError(f"--root: {root} is not a folder")
    if args.weights is not None and not Path(args.weights).exists():
        raise FileNotFoundError(f"--weights: {args.weights} not found")
    config = getattr(args, "config", None)
    if config is not None:
        from dynlcd.pipeline.config import PipelineConfig

        extractor = PipelineConfig.preset(config).extractor  # an unknown preset is refused here, naming it
        if args.weights is not None and not extractor.startswith("alike"):
            raise ValueError(f"--weights: --config {config} uses the {extractor!r} extractor, which reads no "
                             "weights; drop --weights or choose a config with ALIKE features")
    if args.vocabulary is not None and not Path(args.vocabulary).is_file():
        raise FileNotFoundError(f"--vocabulary: {args.vocabulary} is not a file")
    out = Path(args.out)
    check_output_dir(out, RUN_OWNER, what="--out", replace=False, legacy=is_run_folder)
    parent = next((q for q in out.absolute().parents if q.exists()), None)
    if parent is not None and not parent.is_dir():
        raise ValueError(f"--out: {parent} is a file, so {out} cannot be created")
    if address is not None and not stream:
        check_scheduler(address, source)  # last: the only check that waits (at most CONNECT_TIMEOUT)
    return out


def check_book_args(args) -> None:
    """Check ``dynlcd book execute`` arguments (``-j``, ``--timeout``)."""
    from dynlcd.book import MAX_TIMEOUT

    jobs = getattr(args, "jobs", 1)
    check_cpus(jobs, "-j/--jobs")
    timeout = getattr(args, "timeout", None)
    if timeout is not None and (isinstance(timeout, bool) or not isinstance(timeout, int)
                                or not 1 <= timeout <= MAX_TIMEOUT):
        raise ValueError(f"--timeout: expected seconds per cell from 1 to {MAX_TIMEOUT} (a week), got {timeout!r}; "
                         "omit it for no limit")


def check_eval_args(args) -> None:
    """Check ``dynlcd eval`` arguments."""
    check_radius(args.radius)
    _check_min_gap(args.min_gap)
    if not Path(args.run_dir).is_dir():
        raise FileNotFoundError(f"run_dir: {args.run_dir} is not a folder")
