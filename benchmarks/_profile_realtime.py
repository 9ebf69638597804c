"""A stream of the real-time preset alone, for a sampling profiler (not a benchmark: it prints no ratio).

``fused-realtime`` pipelined on 2 threads (the stream of
``pipeline_speed.py``) over the first real KITTI 00 frames, or the synthetic
KITTI-size frames with ``--synthetic``. Run it under py-spy to see where the
CPU goes per thread::

    py-spy record --threads --native --rate 200 --format raw -o profile.txt -- \\
        python benchmarks/_profile_realtime.py --frames 40

``--defaults`` streams under the libraries' own thread counts instead of the
library's thread policy (as ``pipeline_speed.py --defaults``).
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

# benchmarks/pipeline_speed.py (run from this folder)
from pipeline_speed import _kitti, _stream, _synthetic


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=40, help="frames streamed (the first verify_top + 1 not timed)")
    ap.add_argument("--synthetic", action="store_true", help="synthetic KITTI-size frames instead of KITTI 00")
    ap.add_argument("--defaults", action="store_true", help="the libraries' default thread counts, not the policy")
    args = ap.parse_args(argv)

    from dynlcd._threads import ThreadPolicy
    from dynlcd.paths import data_root
    from dynlcd.pipeline import PIPELINE_PRESETS, LoopPipeline

    root = data_root()
    cfg = replace(PIPELINE_PRESETS["fused-realtime"], exclusion=0, vocab_frames=1)
    frames, calib = _synthetic(8) if args.synthetic else _kitti(root, 8)
    pipe = LoopPipeline(cfg, weights=root / "weights" / "alike")
    layer = pipe.fit_vocabulary([pipe.frame_features(frames[0], calib)[0]])
    n = os.cpu_count() or 2
    pol = ThreadPolicy(name="libraries-defaults", blas=n, openmp=n, torch=n, opencv=n) if args.defaults else None
    t0 = time.perf_counter()
    rows, _, per = _stream(pipe, cfg, layer, frames, calib, args.frames, 2, True, pol=pol)
    ms = sorted(r["period"] for r in rows)[len(rows) // 2] * 1e3
    print(f"{cfg.name} pipelined, {len(rows)} timed frames in {time.perf_counter() - t0:.1f} s: median period {ms:.1f} ms; "
          "CPU ms per frame per thread: " + ", ".join(f"{k} {1e3 * v:.1f}" for k, v in per))


if __name__ == "__main__":
    main()
