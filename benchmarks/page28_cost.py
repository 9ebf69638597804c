"""CPU seconds per stage of page 28's Table 3 town (``dynlcd.experiments.table3``), one thread.

Runs the Table 3 computation of the given towns with a fresh (temporary)
experiment cache and sums ``time.process_time`` per stage: reading the
rendered town, feature extraction (per world), vocabulary, keypoint labels,
suppression, NetVLAD + retrieval, verification. Prints each stage's share of
the total, so the ratio is independent of the machine's speed::

    .venv/bin/python benchmarks/page28_cost.py                 # one town of the full conf
    .venv/bin/python benchmarks/page28_cost.py --seeds 201 202 203
"""

from __future__ import annotations

import argparse
import collections
import functools
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import parse_args  # noqa: E402

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")


def _timed(owner, name: str, acc: dict, label: str | None = None) -> None:
    fn = getattr(owner, name)

    @functools.wraps(fn)
    def wrapper(*a, **k):
        t = time.process_time()
        try:
            return fn(*a, **k)
        finally:
            acc[label or name] += time.process_time() - t

    setattr(owner, name, wrapper)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--conf", default="full", help="table3 conf (default full)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[201])
    ap.add_argument("--preset", default=None, help="data_synth preset (default: the conf's)")
    ap.add_argument("--pipeline", default=None, help="LoopPipeline preset (default: the conf's)")
    args = parse_args(ap, argv, quick={"conf": "test"})
    import torch

    torch.set_num_threads(1)
    from dynlcd.experiments import table3
    from dynlcd.pipeline import LoopPipeline

    acc: dict[str, float] = collections.defaultdict(float)
    for name in ("extract", "fit_vocabulary", "suppress", "describe", "retrieve", "verify"):
        _timed(LoopPipeline, name, acc)
    _timed(table3, "_dataset", acc, "render/read town")
    _timed(table3, "keypoint_labels", acc)
    over = {"test_seeds": tuple(args.seeds)}
    if args.preset:
        over["preset"] = args.preset
    if args.pipeline:
        over["pipeline"] = args.pipeline
    if args.quick:
        over = {}
    with tempfile.TemporaryDirectory(prefix="page28-cost-") as tmp:
        t0 = time.process_time()
        table3.main(args.conf, cache_dir=tmp, **over)
        total = time.process_time() - t0
    print(f"table3 conf {args.conf!r} {over}: {total:.1f} CPU s in all (1 thread)")
    for k, v in sorted(acc.items(), key=lambda kv: -kv[1]):
        print(f"  {k:22s} {v:8.1f} s  {v / max(total, 1e-9):6.1%}")
    print(f"  {'other':22s} {total - sum(acc.values()):8.1f} s")


if __name__ == "__main__":
    main()
