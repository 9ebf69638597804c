"""``dynlcd run`` serially vs on a Dask LocalCluster, same frames, same process.

Runs the seed 001 pipeline (``LoopPipeline.extract`` then ``LoopPipeline.run``,
what ``dynlcd run`` does) on a KITTI-layout sequence twice: serially with one
torch thread, then with a ``LocalCluster`` of ``--workers`` single-threaded
processes, where stage 1 (BEV, local features, camera descriptors, rotated
copies) and the geometric checks of verification are Dask tasks and the rest
(suppression, NetVLAD, retrieval, the sequential part of verification) runs
in this process. Prints each stage's wall time and ratio, the whole run's
ratio, and whether the two runs' results are identical. Cluster start-up
(workers importing torch and dynlcd) is timed apart and not counted.

Usage::

    python benchmarks/dask_run.py [--root KITTI_DIR --sequence 00] [--frames 2000] [--workers 2] [--book]
                                  [--weights ALIKE_DIR]

Without ``--root`` it renders (or reuses from the data_synth cache) a
``town-loop`` sequence of ``--frames`` frames. ``--book`` writes the result,
with the machine it ran on, to ``book/_generated/dask_run.md``, the fragment
that ``book/running_at_scale.md`` includes; ``--json PATH`` writes the raw
numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from datetime import date
from pathlib import Path

import numpy as np
from _timing import parse_args  # benchmarks/_timing.py (scripts run from this folder)

STAGES = ("extract", "suppress", "netvlad", "retrieve", "verify")
LABELS = {"extract": "stage 1, extraction (Dask tasks)", "suppress": "stage 2, suppression",
          "netvlad": "stage 3, NetVLAD", "retrieve": "stage 4, retrieval",
          "verify": "stage 5, verification (geometric checks as Dask tasks)"}
BOOK_FRAGMENT = Path(__file__).resolve().parents[1] / "book" / "_generated" / "dask_run.md"


def machine() -> str:
    """CPU model, the cores this process may use, and the load average before the runs."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{cores} cores of an {model}, load average {load:.1f} before the runs"


def identical(a, b) -> bool:
    """The two runs' candidates, verified rankings, decisions, scores and closures are equal."""
    arrays = ("ranked", "tiers", "translation", "inliers", "best", "score")
    return (np.array_equal(a.candidates.indices, b.candidates.indices)
            and all(np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True) for k in arrays)
            and a.closures == b.closures)


def fragment(rec: dict) -> str:
    """The Markdown the book includes: the setting, a table of stages, the whole-run ratio."""
    s, d = rec["serial"], rec["dask"]
    lines = [f"Measured with `{rec['command']}` on {rec['date']}: {rec['frames']} frames of a synthetic town "
             f"loop, preset `{rec['config']}`, one torch thread per process, serial and Dask runs in one "
             f"process, on {rec['machine']}.", "",
             f"| | serial | LocalCluster, {rec['workers']} workers | ratio |", "|---|---|---|---|"]
    for k in STAGES:
        lines.append(f"| {LABELS[k]} | {s[k]:.1f} s | {d[k]:.1f} s | {s[k] / d[k]:.2f} |")
    lines.append(f"| **the whole run** | **{s['total']:.1f} s** | **{d['total']:.1f} s** | "
                 f"**{s['total'] / d['total']:.2f}** |")
    lines += ["", f"Cluster start-up ({d['startup']:.1f} s) is not counted. The two runs' results are "
              f"{'identical' if rec['identical'] else 'NOT identical'} (candidates, verified rankings, scores "
              "and closures).", ""]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", default=None, help="KITTI-layout root (default: a rendered town-loop)")
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--config", default="fused", help="pipeline preset")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--step", type=float, default=0.5,
                    help="metres between rendered frames (one town loop is about 1.3-1.4 km: 2,000 frames need <= 0.65 m)")
    ap.add_argument("--weights", default=None,
                    help="ALIKE weights, file or folder (default $DYNLCD_ALIKE_WEIGHTS; presets using ALIKE need them)")
    ap.add_argument("--book", action="store_true", help=f"write the result to {BOOK_FRAGMENT}")
    ap.add_argument("--json", default=None, help="write the raw numbers to this file")
    args = parse_args(ap, argv, quick=dict(frames=12, config="fast"))
    if args.quick and args.book:
        ap.error("--book: a --quick run is not a measurement")
    if args.frames < 2 or args.workers < 1 or not args.step > 0:
        ap.error("--frames >= 2, --workers >= 1 and --step > 0 are required")
    host = machine()

    import torch

    torch.set_num_threads(1)
    from dynlcd.datasets import KittiOdometry
    from dynlcd.parallel import client
    from dynlcd.pipeline import LoopPipeline, PipelineConfig

    root = args.root
    if root is None:
        import data_synth

        t = time.perf_counter()
        root = data_synth.generate(data_synth.presets.get("town-loop", seed=args.seed, frames=args.frames,
                                                             step=args.step))
        print(f"data: town-loop, {args.frames} frames {args.step} m apart at {root} ({time.perf_counter() - t:.1f} s to render or load)",
              flush=True)
    ds = KittiOdometry(root, args.sequence)
    frames = np.arange(min(args.frames, len(ds)))
    n = len(frames)
    cfg = PipelineConfig.preset(args.config)
    if args.quick:
        from dataclasses import replace

        cfg = replace(cfg, exclusion=4, vocab_frames=n, n_clusters=4)
    pipe = LoopPipeline(cfg, weights=args.weights)

    def run(c=None):
        t0 = time.perf_counter()
        feats = pipe.extract(ds, frames=frames, client=c)
        seconds = {"extract": time.perf_counter() - t0}
        res = pipe.run(feats, client=c)
        seconds.update({k: v for k, v in res.stage_seconds.items() if k != "extract"})
        seconds["total"] = time.perf_counter() - t0
        return res, seconds

    serial, s = run()
    print(f"serial run done ({s['total']:.1f} s)", flush=True)
    t = time.perf_counter()
    with client(workers=args.workers) as c:
        import importlib

        for module in ("torch", "dynlcd.pipeline"):  # worker imports belong to start-up
            c.run(importlib.import_module, module)
        startup = time.perf_counter() - t
        dask, d = run(c)
    d["startup"] = startup
    same = identical(serial, dask)
    print(f"{n} frames, preset {args.config}, torch threads 1 per process, {host}")
    print(f"{'stage':58s} {'serial':>9s} {'dask':>9s}  ratio")
    for k in STAGES:
        print(f"{LABELS[k]:58s} {s[k]:8.1f}s {d[k]:8.1f}s  {s[k] / d[k]:.2f}")
    print(f"{'the whole run':58s} {s['total']:8.1f}s {d['total']:8.1f}s  {s['total'] / d['total']:.2f}"
          f"  ({n / s['total']:.2f} vs {n / d['total']:.2f} frames/s; cluster start-up {startup:.1f} s not counted)")
    print(f"ratio serial/dask {s['total'] / d['total']:.2f}; identical results: {'yes' if same else 'NO'}")
    command = f"python benchmarks/dask_run.py --frames {args.frames} --workers {args.workers} --step {args.step}"
    if args.config != "fused":
        command += f" --config {args.config}"
    rec = {"command": command, "date": date.today().isoformat(), "frames": n, "config": args.config,
           "workers": args.workers, "machine": host, "serial": s, "dask": d, "identical": same}
    from dynlcd._io import atomic_write

    if args.json:
        atomic_write(Path(args.json), json.dumps(rec, indent=1, sort_keys=True))
    if args.book:
        BOOK_FRAGMENT.parent.mkdir(exist_ok=True)
        atomic_write(BOOK_FRAGMENT, fragment(rec))
        print(f"wrote {BOOK_FRAGMENT}")


if __name__ == "__main__":
    main()
