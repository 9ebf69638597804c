"""``dynlcd run`` serially vs on a Dask LocalCluster, same frames, same process.

Runs the seed 001 pipeline (``LoopPipeline.run``) on a KITTI-layout
sequence twice: serially with one torch thread, then with stage 1 (BEV,
local features, camera descriptors, rotated copies) as Dask tasks on a
``LocalCluster`` of ``--workers`` single-threaded processes. Prints both wall
times, the ratio, and whether the two runs' closures and scores are equal.
Cluster start-up (workers importing torch and dynlcd) is timed separately
and not counted in the ratio.

Usage::

    python benchmarks/dask_run.py [--root KITTI_DIR --sequence 00] [--frames 2000] [--workers 2]

Without ``--root`` it renders (or reuses from the data_synth cache) a
``town-loop`` sequence of ``--frames`` frames.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _timing import parse_args  # benchmarks/_timing.py (scripts run from this folder)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", default=None, help="KITTI-layout root (default: a rendered town-loop)")
    ap.add_argument("--sequence", default="00")
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--config", default="fused", help="pipeline preset")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    args = parse_args(ap, argv, quick=dict(frames=12, config="fast"))

    import torch

    torch.set_num_threads(1)
    from dynlcd.datasets import KittiOdometry
    from dynlcd.parallel import client
    from dynlcd.pipeline import LoopPipeline, PipelineConfig

    root = args.root
    if root is None:
        import data_synth

        t = time.perf_counter()
        root = data_synth.generate(data_synth.presets.get("town-loop", seed=args.seed, frames=args.frames))
        print(f"data: town-loop, {args.frames} frames at {root} ({time.perf_counter() - t:.1f} s to render or load)")
    ds = KittiOdometry(root, args.sequence)
    frames = np.arange(min(args.frames, len(ds)))
    n = len(frames)
    cfg = PipelineConfig.preset(args.config)
    if args.quick:
        from dataclasses import replace

        cfg = replace(cfg, exclusion=4, vocab_frames=n, n_clusters=4)
    pipe = LoopPipeline(cfg)

    def run(c=None):
        t0 = time.perf_counter()
        feats = pipe.extract(ds, frames=frames, client=c)
        t_extract = time.perf_counter() - t0
        res = pipe.run(feats)
        return res, t_extract

    t = time.perf_counter()
    serial, x_serial = run()
    t_serial = time.perf_counter() - t
    t = time.perf_counter()
    with client(workers=args.workers) as c:
        import importlib

        for module in ("torch", "dynlcd.pipeline"):  # worker imports belong to start-up
            c.run(importlib.import_module, module)
        t_start = time.perf_counter() - t
        t = time.perf_counter()
        dask, x_dask = run(c)
        t_dask = time.perf_counter() - t
    same = (np.array_equal(serial.candidates.indices, dask.candidates.indices)
            and np.array_equal(serial.best, dask.best) and np.array_equal(serial.score, dask.score, equal_nan=True))
    print(f"{n} frames, preset {args.config}, torch threads 1 per process")
    print(f"serial           {t_serial:8.1f} s  ({n / t_serial:.2f} frames/s)")
    print(f"dask {args.workers} workers   {t_dask:8.1f} s  ({n / t_dask:.2f} frames/s; cluster start-up {t_start:.1f} s not counted)")
    print(f"stage 1 (extraction) serial {x_serial:.1f} s, dask {x_dask:.1f} s: ratio {x_serial / x_dask:.2f}; "
          f"the rest (suppression, NetVLAD, retrieval, verification) is serial in both: "
          f"{t_serial - x_serial:.1f} s and {t_dask - x_dask:.1f} s")
    print(f"ratio serial/dask {t_serial / t_dask:.2f}; identical results: {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
