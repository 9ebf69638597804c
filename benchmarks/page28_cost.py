"""CPU seconds per stage of page 28's Table 3 town (``dynlcd.experiments.table3``), one thread.

Runs the Table 3 computation of the given towns with a fresh (temporary)
experiment cache and sums ``time.process_time`` per stage: reading the
rendered town, feature extraction (per world), vocabulary, keypoint labels,
suppression, NetVLAD + retrieval, verification. Prints each stage's share of
the total, so the ratio is independent of the machine's speed::

    .venv/bin/python benchmarks/page28_cost.py                 # one town of the full conf
    .venv/bin/python benchmarks/page28_cost.py --seeds 201 202 203
    .venv/bin/python benchmarks/page28_cost.py --conf regime-full --frames 200   # a subset of a regime town

``--frames`` measures the first frames of a town (a subset). ``--estimate
FIG7CONF`` then also measures one further Fig. 7 density (its fewer rows) on
the same frames and extrapolates page 28's Table 3 and Fig. 7 towns
linearly in frames (every stage is per frame or per query: extraction,
labels, suppression, NetVLAD, verification of a fixed number of candidates;
retrieval is quadratic but a small share); the validation towns are counted
once per level, and what it does not measure (training, Table 2's baselines,
the gallery, the real-time check) is named. The load average is printed
beside the CPU seconds::

    .venv/bin/python benchmarks/page28_cost.py --conf regime-full --frames 200 --estimate regime-full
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
    ap.add_argument("--frames", type=int, default=None, help="frames per town (default: the conf's)")
    ap.add_argument("--realtime", default="full", help="table3_realtime conf of --page (default full)")
    ap.add_argument("--val-frames", type=int, default=None, help="validation frames (default: the conf's)")
    ap.add_argument("--kmeans", action="store_true",
                    help="k-means NetVLAD instead of the conf's trained layer (the same per-frame work; training is "
                         "then not measured)")
    ap.add_argument("--estimate", default=None, metavar="FIG7CONF",
                    help="also measure one Fig. 7 density and extrapolate page 28's towns of this fig7 conf")
    ap.add_argument("--page", action="store_true",
                    help="the whole page's calls (Table 3 at both levels, Fig. 7, the real-time check, Table 2, "
                         "gallery) on the named confs, --seeds ignored")
    # --quick only checks that every stage runs and its shares print (tests/test_benchmarks.py): a town's
    # fixed cost (world, traffic calibration) dominates, so a dozen frames do it at half the CPU of 40
    args = parse_args(ap, argv, quick={"conf": "test", "frames": 12, "val_frames": 6})
    import torch

    torch.set_num_threads(1)
    from dynlcd.experiments import table3
    from dynlcd.pipeline import LoopPipeline

    acc: dict[str, float] = collections.defaultdict(float)
    for name in ("extract", "fit_vocabulary", "suppress", "describe", "retrieve", "verify"):
        _timed(LoopPipeline, name, acc)
    _timed(table3, "town_data", acc, "render/read town")
    _timed(table3, "keypoint_labels", acc)
    _timed(table3, "_validation", acc, "validation towns (constant row)")
    _timed(table3, "_verification_features", acc, "weights for RANSAC rows")
    from dynlcd.experiments import baseline_diagnosis

    _timed(baseline_diagnosis, "_train", acc, "NetVLAD training")
    over = {"test_seeds": tuple(args.seeds)}
    if args.preset:
        over["preset"] = args.preset
    if args.pipeline:
        over["pipeline"] = args.pipeline
    if args.frames:
        over["frames"] = int(args.frames)
    if args.val_frames:
        over["val_frames"] = int(args.val_frames)
    if args.kmeans:
        over.update(netvlad="kmeans", train=None)
    if args.page:
        over = {}
    calls: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="page28-cost-") as tmp:
        t0 = time.process_time()
        table3.main(args.conf, cache_dir=tmp, **over)
        calls["table3.main"] = time.process_time() - t0
        if args.page:
            _page(args.conf, tmp, acc, calls, args.realtime)
        t3_total = time.process_time() - t0
        if args.estimate and not args.quick:
            from dynlcd.experiments import fig7

            _, point = fig7.point_confs(args.estimate)[-1]
            acc_t3 = dict(acc)
            t = time.process_time()
            pover = {k: v for k, v in over.items() if k in ("frames", "netvlad", "train")}
            table3.main(point, cache_dir=tmp, **{**pover, "test_seeds": tuple(args.seeds)})
            calls["fig7 further point"] = time.process_time() - t
        total = time.process_time() - t0
    load = os.getloadavg()
    print(f"table3 conf {args.conf!r} {over}: {total:.1f} CPU s in all (1 thread), load average "
          f"{load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min)")
    for k, v in calls.items():
        print(f"  call {k:17s} {v:8.1f} s  {v / max(total, 1e-9):6.1%}")
    for k, v in sorted(acc.items(), key=lambda kv: -kv[1]):
        print(f"  {k:22s} {v:8.1f} s  {v / max(total, 1e-9):6.1%}")
    print(f"  {'other':22s} {total - sum(acc.values()):8.1f} s")
    print(f"ratio extraction/all {acc['extract'] / max(total, 1e-9):.3f}")
    if args.estimate and not args.quick:
        val, train = acc["validation towns (constant row)"], acc["NetVLAD training"]
        c = table3.confs[args.conf]
        val_full = val * c.val_frames / over.get("val_frames", c.val_frames)   # validation is linear in its frames
        per_query = ("retrieve", "verify", "weights for RANSAC rows")
        q3 = sum(acc_t3.get(k, 0.0) for k in per_query)
        qf = sum(acc.get(k, 0.0) for k in per_query) - q3
        _estimate(args.conf, args.estimate, over.get("frames") or c.frames, len(args.seeds),
                  (t3_total - val - train - q3, q3), val_full, (calls["fig7 further point"] - qf, qf))


def _estimate(conf: str, fig7_conf: str, frames: int, n_towns: int, t3_cpu: tuple[float, float], val_cpu: float,
              f7_cpu: tuple[float, float]) -> None:
    """Page 28's Table 3 and Fig. 7 towns from one measured subset (module docstring).

    ``t3_cpu`` and ``f7_cpu`` are (per-frame stages, per-query stages) CPU seconds of the measured towns:
    retrieval and verification scale with the frames that have candidates (beyond the pipeline's
    exclusion window), everything else with the frames.
    """
    from dynlcd.experiments import fig7, table3
    from dynlcd.pipeline import PipelineConfig

    excl = PipelineConfig.preset(table3.confs[conf].pipeline).exclusion
    nq = max(frames - excl, 1) * n_towns

    def rates(cpu):
        return cpu[0] / (frames * n_towns), cpu[1] / nq

    def cost(r, keys):
        return sum(r[0] * k.frames + r[1] * max(k.frames - excl, 0) for k, _ in keys)

    r3, rf = rates(t3_cpu), rates(f7_cpu)
    tables = [table3.confs[f"{conf}-kitti-like"], table3.confs[conf]] if f"{conf}-kitti-like" in table3.confs \
        else [table3.confs[conf]]
    towns = {(table3._key_conf(c), int(s)) for c in tables for s in c.test_seeds}
    t3_frames = sum(k.frames for k, _ in towns)
    # the curve's Table 3 points are Table 3's own cached towns
    f7 = {(table3._key_conf(c), int(s)) for _, c in fig7.point_confs(fig7_conf) for s in c.test_seeds} - towns
    f7_frames = sum(k.frames for k, _ in f7)
    c3, cf = cost(r3, towns), cost(rf, f7)
    est = c3 + cf + val_cpu * len(tables)
    print(f"estimate from {n_towns} town(s) x {frames} frames (exclusion {excl}): Table 3 {r3[0]:.2f} CPU s a frame "
          f"+ {r3[1]:.2f} a query with candidates (all rows, no-traffic world included); a further Fig. 7 point "
          f"{rf[0]:.2f} + {rf[1]:.2f}; validation {val_cpu:.0f} CPU s per level")
    print(f"  Table 3 towns {len(towns)} ({t3_frames} frames): {c3:8.0f} CPU s")
    print(f"  Fig. 7 further towns {len(f7)} ({f7_frames} frames): {cf:8.0f} CPU s")
    print(f"  validation towns x {len(tables)}: {val_cpu * len(tables):8.0f} CPU s")
    print(f"  page 28 Table 3 + Fig. 7 from a cold cache: {est:.0f} CPU s = {est / 120:.1f} min on 2 cores "
          "(not counted: NetVLAD training, shared with page 28a; Table 2's baselines; the gallery; the real-time "
          "check)")


def _page(conf: str, tmp: str, acc: dict, calls: dict, realtime: str = "full") -> None:
    """The page's other calls after Table 3, each timed (children's CPU counted for the gallery's run)."""
    import resource

    from dynlcd.baselines import m2dp, mapclosures, scancontext
    from dynlcd.experiments import fig7, gallery, table2, table3, table3_realtime

    _timed(scancontext.ScanContext, "retrieve", acc, "table2 Scan Context")
    _timed(m2dp.M2DPBaseline, "retrieve", acc, "table2 M2DP")
    _timed(mapclosures.MapClosuresBaseline, "retrieve", acc, "table2 MapClosures")
    low = f"{conf}-kitti-like"
    for name, fn in (("table3.main, kitti-like", lambda: table3.main(low, cache_dir=tmp) if low in table3.confs
                      else None),
                     ("fig7.main", lambda: fig7.main(conf, cache_dir=tmp)),
                     ("table3_realtime.main", lambda: table3_realtime.main(realtime, cache_dir=tmp)),
                     ("table2.main", lambda: table2.main(conf, cache_dir=tmp))):
        t = time.process_time()
        fn()
        calls[name] = time.process_time() - t
    from dynlcd.viz import gallery as gview

    t = time.process_time()
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    ds = table3.town_dataset(conf, table3.confs[conf].test_seeds[0])
    g = gallery.main(conf, root=ds.root, config="fast", cache_dir=tmp)
    gview.show(g["run_dir"], dataset=ds)
    k2 = resource.getrusage(resource.RUSAGE_CHILDREN)
    calls["gallery"] = time.process_time() - t + (k2.ru_utime + k2.ru_stime - kids.ru_utime - kids.ru_stime)


if __name__ == "__main__":
    main()
