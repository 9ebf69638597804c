"""The ``dynlcd`` console script.

Heavy imports (papermill, torch, jupyter-book) happen inside the command
bodies so ``dynlcd --help`` and ``dynlcd --version`` answer at once.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from dynlcd._version import __version__


class CliError(Exception):
    """An error reported to the user as one line (a traceback with ``--debug``)."""


def _params(pairs) -> dict:
    """``-p NAME VALUE`` pairs (papermill's syntax) to a dict; values parsed as YAML."""
    import yaml

    return {name: yaml.safe_load(value) for name, value in (pairs or [])}


def _book_execute(args) -> int:
    from dynlcd import book

    root = book.project_root(args.root)
    overrides = _params(args.param)
    failures = []

    def on_start(i, n, nb):
        print(f"[{i}/{n}] {nb} ...", flush=True)

    def on_result(i, n, res):
        status = "ok" if res.ok else "FAILED"
        print(f"[{i}/{n}] {res.notebook}  {res.seconds:7.1f} s  {status}", flush=True)
        if not res.ok:
            failures.append(res)
            print(f"        {res.error}", flush=True)

    results = book.execute_notebooks(
        root,
        args.profile,
        only=args.notebook or None,
        overrides=overrides,
        timeout=args.timeout,
        jobs=getattr(args, "jobs", 1),
        on_start=on_start,
        on_result=on_result,
    )
    total = sum(r.seconds for r in results)
    print(f"executed {len(results)} notebook(s) in {total:.1f} s, {len(failures)} failed", flush=True)
    if failures:
        names = "; ".join(str(f.error) for f in failures)
        raise CliError(f"notebook execution failed: {names}")
    return 0


def _book_build(args) -> int:
    from dynlcd import book

    root = book.project_root(args.root)
    index = book.build_book(root, strict=not args.no_strict)
    print(f"book built: {index}", flush=True)
    return 0


def _book_run(args) -> int:
    from dynlcd import book

    root = book.project_root(args.root)
    if args.all:
        if args.notebook:
            raise CliError("give either a NOTEBOOK or --all, not both")
        args.notebook, args.timeout = None, None
        _book_execute(args)
        return _book_build(args)
    if not args.notebook:
        raise CliError("name a NOTEBOOK (see `dynlcd book params`) or pass --all")
    stem = Path(args.notebook).stem
    out = Path(args.out) if args.out else root / "_build" / "run" / stem
    results = book.execute_notebooks(root, args.profile, out_dir=out / "executed", only=[stem],
                                     overrides=_params(args.param))
    (res,) = results
    print(f"{res.notebook}  {res.seconds:.1f} s  {'ok' if res.ok else 'FAILED'}", flush=True)
    if not res.ok:
        raise CliError(str(res.error))
    html = book.render_page(root, res.output, out)
    print(f"executed notebook: {res.output}\nrendered page: {html}", flush=True)
    return 0


def _book_params(args) -> int:
    from dynlcd import book

    root = book.project_root(args.root)
    for stem, params in book.notebook_parameters(root).items():
        print(stem)
        for name, p in params.items():
            help_ = f"  # {p['help']}" if p["help"] else ""
            print(f"    {name} = {p['default']}{help_}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dynlcd",
        description="Loop-closure detection with dynamic-object suppression, ROMS and fixed-partition SURF.",
        epilog="examples:\n"
        "  dynlcd book execute --profile smoke\n"
        "  dynlcd book execute --notebook 00_quickstart -p n_frames 800\n"
        "  dynlcd book run NOTEBOOK -p data_root /data/kitti -p sequence 05\n"
        "  dynlcd book build",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"dynlcd {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p_book = sub.add_parser("book", help="execute and render the Jupyter Book")
    book_sub = p_book.add_subparsers(dest="book_command", metavar="ACTION")
    p_exec = book_sub.add_parser("execute", help="execute notebooks with papermill")
    p_exec.add_argument("--profile", default="full", help="parameters profile: full, smoke or a YAML path")
    p_exec.add_argument("--notebook", action="append", help="only this notebook (stem); repeatable")
    p_exec.add_argument("-p", "--param", action="append", nargs=2, metavar=("NAME", "VALUE"),
                        help="override one parameter (VALUE parsed as YAML); repeatable")
    p_exec.add_argument("--timeout", type=int, default=None, help="per-cell timeout in seconds")
    p_exec.add_argument("-j", "--jobs", type=int, default=1, help="notebooks executed at once (default 1)")
    p_exec.add_argument("--root", default=None, help="project root (default: search upwards)")
    p_exec.set_defaults(func=_book_execute)
    p_build = book_sub.add_parser("build", help="render executed notebooks to _build/html")
    p_build.add_argument("--no-strict", action="store_true", help="do not turn warnings into errors")
    p_build.add_argument("--root", default=None, help="project root (default: search upwards)")
    p_build.set_defaults(func=_book_build)
    p_run = book_sub.add_parser(
        "run", help="execute one notebook on your data and render it",
        description="Execute one notebook with papermill (profile values, then -p overrides) and render "
        "it as a standalone page; with --all, execute and build the whole book.",
        epilog="examples:\n"
        "  dynlcd book run 00_quickstart -p n_frames 800\n"
        "  dynlcd book run NOTEBOOK -p data_root /data/kitti -p sequence 05\n"
        "  dynlcd book run --all --profile my_params.yml",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p_run.add_argument("notebook", nargs="?", help="notebook stem, e.g. 00_quickstart")
    p_run.add_argument("--all", action="store_true", help="every notebook, then the whole book")
    p_run.add_argument("--profile", default="full", help="parameters profile: full, smoke or a YAML path")
    p_run.add_argument("-p", "--param", action="append", nargs=2, metavar=("NAME", "VALUE"),
                       help="override one parameter (VALUE parsed as YAML); repeatable")
    p_run.add_argument("--out", default=None, help="output folder (default _build/run/NOTEBOOK)")
    p_run.add_argument("--no-strict", action="store_true", help="with --all: do not turn warnings into errors")
    p_run.add_argument("--root", default=None, help="project root (default: search upwards)")
    p_run.set_defaults(func=_book_run)
    p_params = book_sub.add_parser("params", help="list every notebook's parameters and defaults")
    p_params.add_argument("--root", default=None, help="project root (default: search upwards)")
    p_params.set_defaults(func=_book_params)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.debug else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return func(args)
    except (CliError, FileNotFoundError, ValueError, RuntimeError) as exc:
        if args.debug:
            raise
        print(f"dynlcd: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
