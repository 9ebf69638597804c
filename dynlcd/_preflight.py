"""Up-front checks of ``dynlcd run`` / ``dynlcd eval`` arguments.

Everything here runs before the first expensive step (feature extraction),
so a bad argument costs nothing and its error names it: ``--out`` that is an
existing file or a folder this command did not write, ``--radius nan``, a
negative ``--min-gap``, a missing ``--weights`` / ``--vocabulary``.
"""

from __future__ import annotations

from pathlib import Path

from dynlcd._checks import check_int, check_positive
from dynlcd._io import check_output_dir

__all__ = ["RUN_OWNER", "check_run_args", "check_eval_args", "check_radius", "is_run_folder"]

#: Owner name in the marker of run folders written by ``dynlcd run``.
RUN_OWNER = "dynlcd run"


def is_run_folder(folder: Path) -> bool:
    """A folder written by an older ``dynlcd run`` (holds its ``run.json``)."""
    return (Path(folder) / "run.json").is_file()


def check_radius(value, what: str = "--radius") -> None:
    """A finite radius in metres > 0 (None: the default is used)."""
    if value is not None:
        check_positive(value, what)


def _check_min_gap(value) -> None:
    if value is not None:
        check_positive(value, "--min-gap", allow_zero=True)


def check_run_args(args) -> Path:
    """Check ``dynlcd run`` arguments; returns the output folder (not created)."""
    check_radius(args.radius)
    _check_min_gap(args.min_gap)
    if args.threads is not None:
        check_int(args.threads, "--threads", minimum=1)
    root = Path(args.root)
    if not root.is_dir():
        raise FileNotFoundError(f"--root: {root} is not a folder")
    if args.weights is not None and not Path(args.weights).exists():
        raise FileNotFoundError(f"--weights: {args.weights} not found")
    if args.vocabulary is not None and not Path(args.vocabulary).is_file():
        raise FileNotFoundError(f"--vocabulary: {args.vocabulary} is not a file")
    out = Path(args.out)
    check_output_dir(out, RUN_OWNER, what="--out", replace=False, legacy=is_run_folder)
    parent = next((q for q in out.absolute().parents if q.exists()), None)
    if parent is not None and not parent.is_dir():
        raise ValueError(f"--out: {parent} is a file, so {out} cannot be created")
    return out


def check_eval_args(args) -> None:
    """Check ``dynlcd eval`` arguments."""
    check_radius(args.radius)
    _check_min_gap(args.min_gap)
    if not Path(args.run_dir).is_dir():
        raise FileNotFoundError(f"run_dir: {args.run_dir} is not a folder")
