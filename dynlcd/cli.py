"""The ``dynlcd`` console script.

Heavy imports (papermill, torch, jupyter-book) happen inside the command
bodies so ``dynlcd --help`` and ``dynlcd --version`` answer at once.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from dynlcd._version import __version__


class CliError(Exception):
    """An error reported to the user as one line (a traceback with ``--debug``)."""


def _params(pairs) -> dict:
    """``-p NAME VALUE`` pairs (papermill's syntax) to a dict; values parsed as YAML."""
    import yaml

    out = {}
    for name, value in pairs or []:
        try:
            out[name] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise CliError(f"-p {name}: {value!r} is not valid YAML ({first})") from None
    return out


def _cpu(seconds: float | None) -> str:
    return "  cpu    n/a" if seconds is None else f"cpu {seconds:7.1f} s"


def _book_execute(args) -> int:
    from dynlcd import book
    from dynlcd._preflight import check_book_args

    check_book_args(args)
    root = book.project_root(args.root)
    overrides = _params(args.param)
    failures = []

    def on_start(i, n, nb):
        print(f"[{i}/{n}] {nb} ...", flush=True)

    def on_result(i, n, res):
        status = "ok" if res.ok else "FAILED"
        print(f"[{i}/{n}] {res.notebook}  {res.seconds:7.1f} s  {_cpu(res.cpu_seconds)}  {status}", flush=True)
        if not res.ok:
            failures.append(res)
            print(f"        {res.error}", flush=True)

    t0 = time.perf_counter()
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
    elapsed = time.perf_counter() - t0
    total = sum(r.seconds for r in results)
    cpu = [r.cpu_seconds for r in results if r.cpu_seconds is not None]
    if len(results) > 1:
        print("times (longest first; wall, CPU = kernel + papermill):", flush=True)
        for r in sorted(results, key=lambda r: -(r.cpu_seconds if r.cpu_seconds is not None else r.seconds)):
            print(f"  {r.notebook.stem:36s} {r.seconds:8.1f} s  {_cpu(r.cpu_seconds)}", flush=True)
    print(f"executed {len(results)} notebook(s) in {elapsed:.1f} s wall ({total:.1f} s summed over notebooks"
          + (f", {sum(cpu):.1f} CPU s" if cpu else "") + f"), {len(failures)} failed; times in "
          f"{book.TIMINGS_FILE} of the executed folder", flush=True)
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
    if stem not in {nb.stem for nb in book.toc_notebooks(root)}:
        raise CliError(f"NOTEBOOK: {args.notebook!r} is not in _toc.yml (see `dynlcd book params`)")
    overrides = _params(args.param)
    book.load_profile(root, args.profile)  # a bad profile is refused before anything is written
    book.check_overrides(root, book.select_notebooks(root, [stem]), overrides)  # a -p typo, too
    out = book.prepare_run_dir(root, args.out, stem)  # refuses a file or a folder it did not write
    results = book.execute_notebooks(root, args.profile, out_dir=out / "executed", only=[stem],
                                     overrides=overrides)
    (res,) = results
    print(f"{res.notebook}  {res.seconds:.1f} s  {'ok' if res.ok else 'FAILED'}", flush=True)
    if not res.ok:
        raise CliError(str(res.error))
    assert res.output is not None  # set on success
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


# --------------------------------------------------------------------------- run / eval (seed 001 pipeline)


def _open_dataset(name: str, root: str, sequence: str):
    """A LiDAR dataset through :func:`dynlcd.datasets.get_dataset` (only the ones with scans and poses)."""
    from dynlcd.datasets import get_dataset

    if name == "kitti":
        return get_dataset("kitti", root, sequence=sequence, strict=False)
    if name == "kitti360":
        return get_dataset("kitti360", root, drive=sequence)
    raise CliError(f"--dataset: expected 'kitti' or 'kitti360', got {name!r}")


def _frame_range(text: str | None, n: int) -> tuple[int, int]:
    if not text:
        return 0, n
    try:
        a, b = (text.split(":") + [""])[:2]
        start, stop = int(a or 0), int(b) if b else n
    except ValueError as exc:
        raise CliError(f"--frames: expected START:STOP, got {text!r}") from exc
    if not 0 <= start < stop <= n:
        raise CliError(f"--frames: expected 0 <= START < STOP <= {n}, got {text!r}")
    return start, stop


class _Subset:
    """Frames start..stop of a dataset, re-indexed from 0."""

    def __init__(self, ds, start, stop):
        self.ds, self.start, self.stop = ds, start, stop
        self.calib = getattr(ds, "calib", None)

    def __len__(self):
        return self.stop - self.start

    def __getitem__(self, i):
        return self.ds[self.start + int(i)]


def _run(args) -> int:
    """``dynlcd run`` under the thread policy (``--threads`` asks for torch's intra-op count; recorded in run.json)."""
    from dynlcd import _threads
    from dynlcd._preflight import check_run_args

    check_run_args(args)  # every argument before the first expensive step (and before the policy is set)
    n = args.threads
    ok = isinstance(n, int) and not isinstance(n, bool) and n >= 1  # a bad one is refused by check_run_args
    pol = _threads.ThreadPolicy(name=f"torch-threads-{n}", torch=n) if ok and n != 1 else None
    with _threads.policy(pol):
        return _run_under_policy(args)


def _run_under_policy(args) -> int:
    import numpy as np

    from dynlcd._preflight import run_scheduler
    from dynlcd.groundtruth import loop_pairs
    from dynlcd.pipeline import LoopPipeline, PipelineConfig
    from dynlcd.runs import write_run

    config = PipelineConfig.preset(args.config)
    scheduler, _ = run_scheduler(args.scheduler, args.workers)  # $DYNLCD_SCHEDULER unless --workers
    distributed = not args.stream and (args.workers is not None or scheduler is not None)
    netvlad = None
    if args.vocabulary:
        from dynlcd.netvlad import load_layer

        netvlad = load_layer(args.vocabulary)  # a bad file is refused before the dataset is read
    ds = _open_dataset(args.dataset, args.root, args.sequence)
    if ds.poses is None:
        raise CliError(f"{args.dataset} sequence {args.sequence}: no ground-truth poses (needed for suppression and metrics)")
    start, stop = _frame_range(args.frames, len(ds))
    # KITTI-360 indexes its posed frames, whose raw frame numbers have gaps: scans and the
    # frame gap of the ground truth are in raw numbers
    frame_ids = np.asarray(ds.frame_ids[start:stop]) if getattr(ds, "frame_ids", None) is not None else None
    numbers = frame_ids if frame_ids is not None else np.arange(start, stop)
    if hasattr(ds, "available"):
        missing = numbers[~np.isin(numbers, ds.available("velodyne"))]
        if len(missing):
            raise CliError(f"{len(missing)} frame(s) in {start}:{stop} have no LiDAR scan (first: {missing[0]:06d}); "
                           "choose a range with --frames")
    if hasattr(ds, "check_files"):
        ds.check_files(numbers)  # empty or truncated frame files refused before extraction
    sub = _Subset(ds, start, stop)
    poses_lidar = ds.poses_lidar[start:stop]  # needs a valid calibration: checked before extraction
    pipe = LoopPipeline(config, weights=args.weights, progress=not args.no_progress)
    if netvlad is not None:
        from dynlcd.netvlad import check_layer_for

        check_layer_for(netvlad, pipe.extractor, f"--vocabulary {args.vocabulary}")  # before the first frame
        pipe.netvlad = netvlad
    import time

    t_run = time.perf_counter()
    if args.stream:
        result = pipe.run_stream(sub, poses_lidar=poses_lidar, pipelined=True)
    elif distributed:
        from dynlcd.parallel import client as dask_client

        with dask_client(scheduler, args.workers) as c:
            if getattr(c, "dashboard_link", None):
                print(f"Dask dashboard: {c.dashboard_link}", flush=True)
            result = pipe.run(sub, poses_lidar=poses_lidar, client=c)
    else:
        result = pipe.run(sub, poses_lidar=poses_lidar)
    wall = time.perf_counter() - t_run
    n_frames = max(1, stop - start)
    positions = ds.poses[start:stop, :3, 3]
    truth = loop_pairs(positions, radius=args.radius, min_gap=args.min_gap, causal=config.causal, frame_ids=frame_ids)
    top_k = min(100, config.k)
    metrics = result.metrics(truth, k=top_k)
    meta = dict(dataset=args.dataset, root=str(args.root), sequence=str(args.sequence), frames=[start, stop],
                vocabulary=str(args.vocabulary) if args.vocabulary else "fitted on this sequence (k-means)",
                convention=truth.convention, top_k=top_k, mode="stream" if args.stream else "batch")
    # timings stay in stage_seconds (the one part of run.json that differs between identical runs)
    result.stage_seconds = dict(result.stage_seconds, frames_per_second=n_frames / wall,
                                per_frame={k: v / n_frames for k, v in result.stage_seconds.items()})
    out = write_run(args.out, result, config, metrics=metrics, positions=positions, meta=meta, frame_ids=frame_ids)
    print(f"run written to {out}: {len(result.closures)} verified closures, "
          f"AP {metrics['average_precision']:.3f}, F1max {metrics['f1_max']:.3f}; "
          f"{n_frames / wall:.2f} frames/s", flush=True)
    return 0


def _eval(args) -> int:
    import json

    from dynlcd._preflight import check_eval_args
    from dynlcd.groundtruth import loop_pairs
    from dynlcd.metrics import evaluate
    from dynlcd.runs import read_run, to_jsonable

    check_eval_args(args)
    record, arrays = read_run(args.run_dir, config=args.config)
    conv = record["meta"]["convention"]
    radius = conv["radius"] if args.radius is None else args.radius
    min_gap = conv["min_gap"] if args.min_gap is None else args.min_gap
    truth = loop_pairs(arrays["positions"], radius=radius, min_gap=min_gap, causal=conv["causal"],
                       frame_ids=arrays.get("frame_ids"))
    out = evaluate(arrays["best"], arrays["score"], arrays["indices"], truth,
                   k=int(record["meta"].get("top_k", 100)), queries=arrays["queries"])
    out["config"] = record["config"]["name"]
    print(json.dumps(to_jsonable(out), indent=2))
    return 0


def _gallery(args) -> int:
    # the failure gallery of a run folder (dynlcd.viz.gallery); matplotlib is imported there
    from dynlcd.viz.gallery import check_gallery_args, write_gallery

    check_gallery_args(args.false, args.misses, args.dpi)
    page = write_gallery(args.run_dir, n_false=args.false, n_miss=args.misses, dpi=args.dpi)
    print(f"gallery written: {page}", flush=True)
    return 0


def _add_gallery_parser(sub) -> None:
    p = sub.add_parser(
        "gallery", help="write the failure gallery (HTML + PNGs) of a run folder",
        description="The top false positives and the worst misses of a run folder written by 'dynlcd run', "
        "each as query | retrieved | true match (camera and BEV) with distances, scores, ranks, inliers and "
        "moving / parked point shares; written to RUN_DIR/gallery/index.html.")
    p.add_argument("run_dir", help="folder written by dynlcd run")
    p.add_argument("--false", type=int, default=8, help="false positives shown, 0 to 500 (default 8)")
    p.add_argument("--misses", type=int, default=8, help="misses shown, 0 to 500 (default 8)")
    p.add_argument("--dpi", type=int, default=80, help="PNG resolution, 20 to 600 (default 80)")
    p.set_defaults(func=_gallery)


def _synth(args) -> int:
    # data_synth is a separate package (only dynlcd.experiments imports it): run it as a program.
    import subprocess

    argv = list(args.synth_args)
    if argv[:1] == ["--"]:
        argv = argv[1:]
    return subprocess.call([sys.executable, "-m", "data_synth", *(argv or ["--help"])])


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dynlcd",
        description="Loop-closure detection with dynamic-object suppression, ROMS and fixed-partition SURF.",
        epilog="examples:\n"
        "  dynlcd synth generate --preset town-loop --out data/town --seed 1\n"
        "  dynlcd run --dataset kitti --root data/town --sequence 00 --config fused --out runs/town\n"
        "  dynlcd eval runs/town\n"
        "  dynlcd book execute --profile smoke --jobs 2\n"
        "  dynlcd book run NOTEBOOK -p data_root /data/kitti -p sequence 05\n"
        "  dynlcd book build\n"
        "\nerrors are one line; --debug shows the traceback.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"dynlcd {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p_synth = sub.add_parser(
        "synth", help="render a synthetic dataset (runs `python -m data_synth`)", add_help=False,
        description="Forwards its arguments to `python -m data_synth`; `dynlcd synth --help` lists them.")
    p_synth.add_argument("synth_args", nargs=argparse.REMAINDER)
    p_synth.set_defaults(func=_synth)

    p_book = sub.add_parser("book", help="execute and render the Jupyter Book")
    book_sub = p_book.add_subparsers(dest="book_command", metavar="ACTION")
    p_exec = book_sub.add_parser("execute", help="execute notebooks with papermill")
    p_exec.add_argument("--profile", default="full", help="parameters profile: full, smoke or a YAML path")
    p_exec.add_argument("--notebook", action="append", help="only this notebook (stem); repeatable")
    p_exec.add_argument("-p", "--param", action="append", nargs=2, metavar=("NAME", "VALUE"),
                        help="override one parameter (VALUE parsed as YAML); repeatable")
    p_exec.add_argument("--timeout", type=int, default=None, help="per-cell timeout in seconds (default none)")
    p_exec.add_argument("-j", "--jobs", type=int, default=1,
                        help="notebooks executed at once, at most the CPUs (default 1)")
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
    p_lcd_run = sub.add_parser(
        "run", help="run the seed 001 loop-closure pipeline on a sequence",
        description="BEV + local features + dynamic suppression + NetVLAD retrieval + RANSAC/temporal "
        "verification on one sequence; writes per-query candidates, scores, verified closures "
        "(CSV/NPZ, g2o, TUM-style) and metrics.json to --out.",
        epilog="example:\n  dynlcd run --dataset kitti --root DIR --sequence 00 --config fused --out runs/00",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p_lcd_run.add_argument("--dataset", default="kitti", help="kitti (odometry layout, also the synthetic world) or kitti360")
    p_lcd_run.add_argument("--root", required=True, help="dataset root folder")
    p_lcd_run.add_argument("--sequence", required=True, help="sequence number (KITTI-360: drive)")
    p_lcd_run.add_argument("--config", default="fused", help="pipeline preset (dynlcd.pipeline.PIPELINE_PRESETS)")
    p_lcd_run.add_argument("--out", required=True, help="run folder to write")
    p_lcd_run.add_argument("--frames", default=None, help="START:STOP frame range (default all)")
    p_lcd_run.add_argument("--weights", default=None, help="ALIKE weights file or folder (default $DYNLCD_ALIKE_WEIGHTS)")
    p_lcd_run.add_argument("--vocabulary", default=None, help="NetVLAD layer saved by dynlcd.netvlad.save_layer")
    p_lcd_run.add_argument("--radius", type=float, default=4.0, help="loop radius in metres (default 4)")
    p_lcd_run.add_argument("--min-gap", type=int, default=50, help="minimum frame gap of a loop (default 50)")
    p_lcd_run.add_argument("--threads", type=int, default=None, help="torch intra-op threads of each computing thread (default 1: the thread policy)")
    p_lcd_run.add_argument("--workers", type=int, default=None,
                           help="extract frames and verify candidates on a local Dask cluster of N worker processes, "
                           "at most the CPUs (pip install 'dynlcd[scale]')")
    p_lcd_run.add_argument("--scheduler", default=None,
                           help="extract frames and verify candidates on the Dask cluster at this address (tcp://host:8786; "
                           "default $DYNLCD_SCHEDULER when --workers is not given); refused at once when nothing "
                           "answers there")
    p_lcd_run.add_argument("--no-progress", action="store_true", help="no progress bar")
    p_lcd_run.add_argument("--stream", action="store_true",
                           help="process frame by frame (each frame retrieved and verified on arrival, the next "
                           "frame's features made meanwhile on a second thread); needs --vocabulary (fixed NetVLAD centres)")
    p_lcd_run.set_defaults(func=_run)
    p_lcd_eval = sub.add_parser(
        "eval", help="recompute the metrics of a run folder",
        description="Check a run folder written by 'dynlcd run' (complete, unchanged, from the expected "
        "config) and print its metrics as JSON; refuses it with the reason otherwise.")
    p_lcd_eval.add_argument("run_dir", help="folder written by dynlcd run")
    p_lcd_eval.add_argument("--config", default=None, help="refuse the folder unless it ran this preset")
    p_lcd_eval.add_argument("--radius", type=float, default=None, help="loop radius (default: the run's)")
    p_lcd_eval.add_argument("--min-gap", type=int, default=None, help="minimum frame gap (default: the run's)")
    p_lcd_eval.set_defaults(func=_eval)
    _add_gallery_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["synth"]:  # argparse cannot forward leading options, so do it here
        return _synth(argparse.Namespace(synth_args=argv[1:]))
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
    except KeyboardInterrupt:
        print("dynlcd: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug:
            raise
        kind = "" if isinstance(exc, (CliError, FileNotFoundError, ValueError)) else f"{type(exc).__name__}: "
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        from dynlcd._io import printable

        print(printable(f"dynlcd: error: {kind}{first} (--debug for the traceback)"), file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
