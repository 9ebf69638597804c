"""Per-stage speed of the seed 001 pipeline on KITTI-size frames: the book's path vs the real-time one.

Both run frame by frame (:meth:`dynlcd.pipeline.LoopPipeline.online`, which
gives the batch run's result with fixed NetVLAD centres) on the same frames in
this process, at 1 and 2 threads:

- old: the ``fused`` preset (the book's tables): ALIKE's dense head on the
  full-resolution camera image, every BEV rotation of every frame; torch with
  1 or 2 intra-op threads (its only way to use a second core);
- new: ``fused-realtime``: the sparse head on the half-resolution camera
  image, one rotation per verified pair from the odometry yaw. At 1 thread
  every stage runs in turn; at 2 threads the detector is pipelined
  (``pipelined=True``): frame t + 1's BEV and camera paths run on a worker
  thread while frame t is suppressed, retrieved and verified, one torch
  thread each. The benchmark checks that the 2-thread steps equal the
  1-thread ones (same candidates, scores and closures).

Frames: distinct synthetic KITTI-size frames (1241x376 textured camera image,
a 120k-point scan; one seed each) and the first real KITTI 00 frames when
``--data-root`` has them. Every timed frame retrieves among the earlier ones
and verifies ``verify_top`` candidates; the odometry yaw alternates 0 / 180
degrees every two frames, so about half of the pairs need the reverse
rotation. The first ``verify_top + 1`` frames are not timed.

Per frame it records: the period (wall seconds between two consecutive
results: what a sensor rate has to beat), the wall seconds of the ``step``
call (pipelined: without the next frame's features, made meanwhile), the CPU seconds of the process, and per stage the wall and
CPU seconds (``time.thread_time`` of the thread that ran the stage; torch's
own intra-op threads of ``fused`` at 2 threads are only in the process CPU). It
prints the medians, the ratios old / new, our 2-point RANSAC vs
``cv2.estimateAffinePartial2D`` on the same matches (of each set's first
frame, with 40 % outliers), and with ``--out FILE``
writes them as JSON (plus ``FILE`` with ``.md``: the table for the book page).
On a loaded machine wall times are inflated; the CPU seconds are not. "Busiest
thread" is the CPU seconds of the stages on a frame's busier thread (features
vs the rest when pipelined, every stage otherwise): about what the period
would be on free cores, an estimate, not a measurement.

Usage::

    python benchmarks/pipeline_speed.py [--data-root DATA_DIR] [--frames 16] [--threads 1 2] [--out results.json]

Without the ALIKE weights it times the built-in extractor (``fast``; the
new side only changes the rotation search and the pipelining) and says so.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from _timing import parse_args  # benchmarks/_timing.py (scripts run from this folder)


@dataclass
class _Frame:
    index: int
    scan: np.ndarray
    image_0: np.ndarray | None = None
    image_2: np.ndarray | None = None


_P = np.array([[718.856, 0, 607.19, 0], [0, 718.856, 185.22, 0], [0, 0, 1, 0]])
# LiDAR x forward, y left, z up -> camera x right, y down, z forward
_TR = np.array([[0, -1, 0, 0], [0, 0, -1, -0.08], [1, 0, 0, -0.27], [0, 0, 0, 1.0]])


def _synthetic(n: int, seed: int = 0) -> tuple[list[_Frame], dict]:
    """``n`` distinct KITTI-size frames and their calibration.

    Like consecutive frames of a drive: one random scene, each frame's scan
    jittered by 2 cm and its camera image shifted by 3 pixels per frame.
    """
    import cv2

    rng = np.random.default_rng(seed)
    scan = np.c_[rng.uniform(-60, 60, (120000, 2)), rng.uniform(-1.7, 2, 120000), rng.random(120000)]
    img = cv2.GaussianBlur((rng.random((376, 1241 + 3 * n, 3)) * 255).astype(np.uint8), (0, 0), 2.0)
    frames = []
    for i in range(n):
        jitter = np.c_[0.02 * rng.normal(size=(len(scan), 3)), np.zeros(len(scan))]
        frames.append(_Frame(i, (scan + jitter).astype(np.float32), image_2=np.ascontiguousarray(img[:, 3 * i:3 * i + 1241])))
    return frames, {"P2": _P, "P0": _P, "Tr": _TR}


def _kitti(root, n: int) -> tuple[list[_Frame], dict] | None:
    import cv2

    from dynlcd.datasets.kitti import read_kitti_calib

    seq = root / "kitti" / "odometry" / "dataset" / "sequences" / "00"
    if not (seq / "calib.txt").is_file() or not (seq / "velodyne").is_dir():
        return None
    frames = []
    for p in sorted((seq / "velodyne").glob("*.bin"))[:n]:  # the first n frames the folder has (with an image)
        q = seq / "image_0" / f"{p.stem}.png"
        if q.is_file():
            frames.append(_Frame(int(p.stem), np.fromfile(p, np.float32).reshape(-1, 4),
                                 image_0=cv2.imread(str(q), cv2.IMREAD_GRAYSCALE)))
    return (frames, read_kitti_calib(seq / "calib.txt")) if frames else None


def _cpu_name() -> str:
    """The CPU model (``/proc/cpuinfo`` where there is one)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _environment() -> tuple[dict, list[str]]:
    """What the numbers depend on: the CPU, the BLAS/OpenMP libraries and their threads, the thread policy, the load.

    Returns the record (for ``--out``) and the lines printed with every run.
    """
    import cv2
    import threadpoolctl
    import torch

    from dynlcd import _threads

    info: dict = {}
    try:
        text = Path("/proc/cpuinfo").read_text()
        first = text.split("\n\n")[0]
        fields = dict(line.split(":", 1) for line in first.splitlines() if ":" in line)
        fields = {k.strip(): v.strip() for k, v in fields.items()}
        flags = set(fields.get("flags", "").split())
        info["cpu"] = {"model": fields.get("model name", platform.processor()), "vendor": fields.get("vendor_id"),
                       "family/model/stepping": "/".join(fields.get(k, "?") for k in ("cpu family", "model", "stepping")),
                       "simd": [f for f in ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_vnni", "amx_tile")
                                if f in flags]}
    except OSError:
        info["cpu"] = {"model": platform.processor() or platform.machine()}
    info["cpus"] = os.cpu_count()
    info["load"] = list(os.getloadavg())
    info["libraries"] = [{k: d.get(k) for k in ("internal_api", "version", "num_threads", "architecture",
                                                "threading_layer", "prefix")} for d in threadpoolctl.threadpool_info()]
    par = torch.__config__.parallel_info()
    info["torch"] = {"version": torch.__version__, "intra_op": torch.get_num_threads(),
                     "inter_op": torch.get_num_interop_threads(),
                     "backend": next((ln.split(":", 1)[1].strip() for ln in par.splitlines() if "parallel backend" in ln), "?"),
                     "mkl": torch.backends.mkl.is_available(), "mkldnn": torch.backends.mkldnn.is_available(),
                     "cpu_capability": torch.backends.cpu.get_cpu_capability()}
    info["opencv"] = {"version": cv2.__version__, "threads": cv2.getNumThreads()}
    info["env"] = {k: v for k, v in sorted(os.environ.items())
                   if k.split("_")[0] in ("OMP", "KMP", "MKL", "OPENBLAS", "GOMP", "BLIS") or k.startswith("OPENCV_FOR")}
    pol = _threads.resolve()
    info["policy"] = pol.to_dict()
    cpu = info["cpu"]
    lines = [f"CPU: {cpu['model']} ({cpu.get('vendor', '?')}, family/model/stepping {cpu.get('family/model/stepping', '?')}, "
             f"SIMD {' '.join(cpu.get('simd', [])) or '?'}), {info['cpus']} CPUs; "
             f"load average {info['load'][0]:.2f} {info['load'][1]:.2f} {info['load'][2]:.2f} (1, 5, 15 min)"]
    for d in info["libraries"]:
        lines.append(f"library: {d['internal_api']} {d['version'] or ''} ({d['prefix']}; kernels {d['architecture'] or '-'}, "
                     f"{d['threading_layer'] or '-'}) at {d['num_threads']} thread(s) before the policy")
    t = info["torch"]
    lines.append(f"torch {t['version']}: {t['backend']} backend, MKL {'yes' if t['mkl'] else 'no'}, oneDNN "
                 f"{'yes' if t['mkldnn'] else 'no'}, kernels {t['cpu_capability']}; {t['intra_op']} intra-op and {t['inter_op']} inter-op thread(s) "
                 f"before the policy; OpenCV {info['opencv']['version']} at {info['opencv']['threads']} thread(s)")
    lines.append("thread policy (every stage; set by the library): " + ", ".join(
        f"{k} {v}" for k, v in info["policy"].items() if k != "env") + "; environment: "
        + (", ".join(f"{k}={v}" for k, v in info["env"].items()) or "no OMP/MKL/OpenBLAS variables set"))
    return info, lines


def _thread_cpu() -> dict[int, float]:
    """CPU seconds of every thread of this process so far (``/proc/self/task/*/schedstat``; empty where there is none)."""
    out: dict[int, float] = {}
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:
        return out
    for tid in tasks:
        try:
            out[int(tid)] = int(Path(f"/proc/self/task/{tid}/schedstat").read_text().split()[0]) * 1e-9
        except (OSError, ValueError, IndexError):
            pass
    return out


def _per_thread(before: dict[int, float], after: dict[int, float], frames: int) -> list[tuple[str, float]]:
    """CPU seconds per frame of each thread that ran between two :func:`_thread_cpu` snapshots, busiest first.

    Threads are named by role: the calling thread (``main``), the stream's
    Python worker threads by their names, and the rest (BLAS, OpenMP,
    OpenCV pools: threads Python did not start) ``library pool``.
    """
    import threading

    names = {t.native_id: t.name for t in threading.enumerate()}
    main = threading.main_thread().native_id
    rows = []
    for tid, c in after.items():
        d = (c - before.get(tid, 0.0)) / max(frames, 1)
        if d > 0:
            rows.append(("main" if tid == main else names.get(tid, "library pool"), d))
    return sorted(rows, key=lambda r: -r[1])


def _poses(n: int) -> np.ndarray:
    T = np.tile(np.eye(4), (n, 1, 1))
    flip = (np.arange(n) // 2) % 2 == 1
    T[flip, 0, 0] = T[flip, 1, 1] = -1.0  # 180 degrees of yaw
    T[:, 0, 3] = 0.3 * np.arange(n)
    return T


def _stream(pipe, cfg, layer, frames, calib, n: int, threads: int, pipelined: bool,
            pol=None) -> tuple[list[dict], list[tuple], list[tuple[str, float]]]:
    """Per-frame timings of ``n`` frames (cycling ``frames``; the first ``verify_top + 1`` not kept), every step's result
    and the CPU seconds per timed frame of each thread of the process (:func:`_per_thread`).

    ``pol``: the thread policy to run under (default: torch with ``threads`` intra-op threads when not pipelined,
    else the library's own).
    """
    from dynlcd import _threads

    # one stream, torch with `threads` intra-op threads (its only way to use a second core); pipelined: one each
    if pol is None and threads > 1 and not pipelined:
        pol = _threads.ThreadPolicy(name=f"torch-threads-{threads}", torch=threads)
    poses = _poses(n)
    seq = [frames[i % len(frames)] for i in range(n)]
    out, steps = [], []
    per_thread = before = None
    with _threads.policy(pol), pipe.online(layer, calib=calib, config=cfg, pipelined=pipelined) as det:
        last = time.perf_counter()
        for i in range(n):
            if hasattr(pipe.extractor, "clear_cache"):
                pipe.extractor.clear_cache()  # a stream never sees an image twice: no cached maps (harmless if pipelined)
            if i == cfg.verify_top + 1:
                before = _thread_cpu()
            c0, t0 = time.process_time(), time.perf_counter()
            step = det.step(seq[i], poses[i], next_frame=seq[i + 1] if pipelined and i + 1 < n else None)
            t1 = time.perf_counter()
            cpu = time.process_time() - c0  # CPU seconds of this process (every thread)
            if i > cfg.verify_top:  # every candidate slot filled
                out.append(dict(period=t1 - last, latency=t1 - t0, cpu=cpu,
                                wall={k: v for k, v in step.seconds.items()}, stage_cpu=dict(step.cpu)))
            last = t1
            steps.append((step.best, round(float(step.score), 12), None if step.closure is None else
                          (step.closure["match"], step.closure["inliers"])))
        if before is not None:  # inside the block: the stream's worker thread still exists
            per_thread = _per_thread(before, _thread_cpu(), len(out))
    return out, steps, per_thread or []


def _med(rows: list[dict], key: str, stage: str | None = None) -> float:
    return float(statistics.median(r[key][stage] if stage else r[key] for r in rows))


def _busiest(r: dict, pipelined: bool) -> float:
    """CPU seconds of a frame's busiest thread: the features' thread or the rest (pipelined), else every stage."""
    feats = r["stage_cpu"]["bev"] + r["stage_cpu"]["camera"]
    rest = sum(r["stage_cpu"].values()) - feats
    return max(feats, rest) if pipelined else feats + rest


def _summary(rows: list[dict], stages, pipelined: bool, per_thread=()) -> dict:
    busy = float(statistics.median(_busiest(r, pipelined) for r in rows))
    return {"per_thread": [list(t) for t in per_thread], "period": _med(rows, "period"), "latency": _med(rows, "latency"), "cpu": _med(rows, "cpu"), "busiest": busy,
            "stage_wall": {s: _med(rows, "wall", s) for s in stages}, "stage_cpu": {s: _med(rows, "stage_cpu", s) for s in stages},
            "frames": len(rows)}


def _row(name: str, cols: list[dict], threads, get) -> None:
    """Print one row: ``get(column)`` in ms per column, then old / new per thread count."""
    vals = {(c["side"], c["threads"]): get(c) for c in cols}
    rat = " ".join(f"{vals['old', t] / vals['new', t]:9.2f}" if vals["new", t] > 1e-6 else f"{'-':>9s}" for t in threads)
    print(f"{name:22s} " + " ".join(f"{1e3 * get(c):17.1f}" for c in cols) + " " + rat)


def _markdown(results: dict) -> str:
    """The book's table: median ms per frame per stage (CPU) and per frame (period, latency, CPU), ratios old / new."""
    lines = []
    for label, r in results["sets"].items():
        cols = r["columns"]
        lines += [f"**{label}** ({results['machine']}; load average {r['load'][0]:.1f} at the start, "
                  f"{r['load'][1]:.1f} at the end; {r['frames_timed']} timed frames per column)", ""]
        head = " | ".join(f"`{c['preset']}` {c['threads']} thr" for c in cols)
        ratios = " | ".join(f"ratio {t} thr" for t in r["threads"])
        lines += [f"| median ms per frame | {head} | {ratios} |", "|---" * (1 + len(cols) + len(r["threads"])) + "|"]
        rows = [(f"{s} (CPU)", ("stage_cpu", s)) for s in r["stages"]]
        rows += [("frame CPU, busiest thread", ("busiest", None)), ("frame CPU (process)", ("cpu", None)),
                 ("step call (wall)", ("latency", None)),
                 ("**frame period (wall)**", ("period", None))]
        for name, (key, stage) in rows:
            vals = [c[key][stage] if stage else c[key] for c in cols]
            rat = []
            for t in r["threads"]:
                old, new = (next(c for c in cols if c["threads"] == t and c["side"] == side) for side in ("old", "new"))
                a, b = (old[key][stage], new[key][stage]) if stage else (old[key], new[key])
                rat.append(f"{a / b:.1f}" if b > 1e-6 else "-")
            lines.append(f"| {name} | " + " | ".join(f"{1e3 * v:.1f}" for v in vals) + " | " + " | ".join(rat) + " |")
        lines.append("")
    return "\n".join(lines)


def _wait_until_quiet(limit: float = 5.0, step: float = 0.2) -> float:
    """Sleep until this process's other threads have gone quiet; the seconds waited.

    The pipeline timed just before leaves work in other threads for up to a
    second (measured: the process's CPU beside the calling thread's doubled
    our RANSAC's per call for the first ~0.6 s, then vanished). The RANSAC
    lines compare process CPU, so they start once a ``step``-second sleep
    costs the process under 1 % of it in CPU (at most ``limit`` seconds).
    """
    waited = 0.0
    while waited < limit:
        c0, t0 = time.process_time(), time.thread_time()
        time.sleep(step)
        waited += step
        if (time.process_time() - c0) - (time.thread_time() - t0) < 0.01 * step:
            break
    return waited


def _ransac_vs_opencv(keep, label: str) -> dict:
    """Our RANSAC vs ``cv2.estimateAffinePartial2D`` on one frame's matches (shifted, 40 % outliers), printed.

    One call per candidate pair as the pipeline makes them, both on one
    thread, median CPU per call of 40 interleaved batches of 10.
    """
    import cv2

    from dynlcd import _threads
    from dynlcd.features.matching import mutual_nn
    from dynlcd.verify import RansacConfig, ransac_rigid_2d

    rng = np.random.default_rng(0)
    cand_xy = keep.xy + [3.0, 0.5]
    m = mutual_nn(keep.desc, keep.desc)
    src, dst = keep.xy[m[:, 0]], cand_xy[m[:, 1]]
    noisy = dst + 0.05 * rng.normal(size=dst.shape)
    out = rng.random(len(noisy)) < 0.4
    noisy[out] = rng.uniform(-40, 40, (out.sum(), 2))
    rc = RansacConfig(threshold=0.8, iterations=500, min_inliers=10)
    s32, d32 = src.astype(np.float32), noisy.astype(np.float32)

    def ours_fn():
        return ransac_rigid_2d(src, noisy, rc, seed=0)

    def cv_fn():
        return cv2.estimateAffinePartial2D(s32, d32, method=cv2.RANSAC, ransacReprojThreshold=0.8, maxIters=500,
                                           confidence=0.999)

    waited = _wait_until_quiet()
    with _threads.policy():  # both on one thread (OpenCV's RANSAC would otherwise use its pool)
        cpu: dict[str, list[float]] = {"ours": [], "cv": [], "ours_thread": []}
        for f in (ours_fn, cv_fn):
            f()
        for _ in range(40):  # interleaved batches: a load change hits both sides alike
            for key, f in (("ours", ours_fn), ("cv", cv_fn)):
                c0, t0 = time.process_time(), time.thread_time()
                for _ in range(10):
                    f()
                cpu[key].append((time.process_time() - c0) / 10)
                if key == "ours":  # the calling thread alone: what the call itself costs
                    cpu["ours_thread"].append((time.thread_time() - t0) / 10)
        t_ours, t_cv = statistics.median(cpu["ours"]), statistics.median(cpu["cv"])
        t_thread = statistics.median(cpu["ours_thread"])
        ours = ours_fn()
        M, inl = cv_fn()
    same = int((ours.inliers == inl.ravel().astype(bool)).sum()) if inl is not None else 0
    load = os.getloadavg()[0]
    print(f"\nRANSAC on {len(src)} matches of {label} (40 % outliers, 500 iterations, threshold 0.8 px), one call per "
          f"candidate pair as the pipeline makes them, both on one thread, median CPU per call of 40 batches of 10 "
          f"({_cpu_name()}): ours {1e3 * t_ours:.3f} ms, OpenCV estimateAffinePartial2D {1e3 * t_cv:.3f} ms, ratio "
          f"ours/OpenCV {t_ours / t_cv:.2f} (goal <= 3; the calling thread alone {1e3 * t_thread:.3f} ms, "
          f"{t_thread / t_cv:.2f}; started after {waited:.1f} s for the process's other threads to go quiet); "
          f"inliers ours {ours.n_inliers}, OpenCV "
          f"{int(inl.sum()) if inl is not None else 0}, same verdict on {same}/{len(src)} matches; "
          f"t ours {np.round(ours.t, 2)}, OpenCV {np.round(M[:, 2], 2) if M is not None else None} "
          f"(load average {load:.1f})")
    return {"matches": len(src), "ours_cpu": t_ours, "opencv_cpu": t_cv, "ratio": t_ours / t_cv,
            "ours_thread_cpu": t_thread, "waited_s": waited,
            "batches": 40, "calls_per_batch": 10, "load": load,
            "inliers_ours": ours.n_inliers, "inliers_opencv": int(inl.sum()) if inl is not None else 0,
            "same_verdict": same}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", default=None, help="shared data folder (default: dynlcd.paths.data_root())")
    ap.add_argument("--frames", type=int, default=16, help="frames streamed per setting (the first verify_top + 1 not timed)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="thread counts to time (1 and/or 2)")
    ap.add_argument("--synthetic", action="store_true",
                    help="ignore the real data and the ALIKE weights (synthetic frames, built-in extractor)")
    ap.add_argument("--defaults", action="store_true",
                    help="also stream the real-time preset (pipelined, 2 threads) under the libraries' own default "
                         "thread counts (BLAS, OpenMP, torch and OpenCV at one thread per CPU, what a process gets "
                         "without the library's thread policy) and compare it with the policy")
    ap.add_argument("--out", default=None, help="also write the medians to this JSON file (and the table to .md beside it)")
    args = parse_args(ap, argv, quick=dict(frames=8, synthetic=True, threads=[1, 2], defaults=True))
    bad = sorted(set(args.threads) - {1, 2})
    if bad:
        ap.error(f"--threads: expected 1 and/or 2, got {bad}")
    if args.out is not None and not Path(args.out).parent.is_dir():
        ap.error(f"--out: folder {Path(args.out).parent} does not exist")

    import torch

    from dynlcd._io import atomic_write
    from dynlcd.features import alike_available
    from dynlcd.paths import data_root
    from dynlcd.pipeline import PIPELINE_PRESETS, LoopPipeline
    from dynlcd.pipeline.online import STAGES

    try:
        root = None if args.synthetic else data_root(args.data_root)
    except FileNotFoundError:
        root = None
    weights = root / "weights" / "alike" if root is not None and alike_available("alike-t", root / "weights" / "alike") else None
    if weights is not None:
        old, new = PIPELINE_PRESETS["fused"], PIPELINE_PRESETS["fused-realtime"]
    else:
        print("ALIKE weights not found: timing the built-in extractor (fast) instead")
        old = PIPELINE_PRESETS["fast"]
        new = replace(old, name="fast-realtime", rotation_search="odometry")
    # every frame after the first verify_top has verify_top earlier candidates
    old, new = (replace(c, exclusion=0, vocab_frames=1) for c in (old, new))
    machine = f"{_cpu_name()}, {os.cpu_count()} CPUs, torch {torch.__version__}"
    env, env_lines = _environment()
    print("\n".join(env_lines))
    print(f"{machine}; presets {old.name} (old) vs {new.name} (new); {args.frames} frames per setting")
    sets = [("synthetic KITTI-size", *_synthetic(min(args.frames, 8)))]
    real = _kitti(root, min(args.frames, 8)) if root is not None and not args.synthetic else None
    if real is not None:
        sets.append((f"real KITTI 00 (frames {', '.join(str(f.index) for f in real[0])})", *real))
    pipes = {c.name: LoopPipeline(c, weights=weights) for c in (old, new)}
    results: dict = {"machine": machine, "environment": env, "command": "python benchmarks/pipeline_speed.py " + " ".join(argv or []),
                     "presets": {"old": old.name, "new": new.name}, "sets": {}}
    keeps = []  # (set label, its first frame's features)
    for label, frames, calib in sets:
        f0 = frames[0]
        img = f0.image_0 if f0.image_0 is not None else f0.image_2
        print(f"\n== {label}: scan {f0.scan.shape[0]} points, camera {img.shape[1]}x{img.shape[0]}, "
              f"extractor {pipes[old.name].extractor.name}, top_k {old.top_k}, rotations {old.rotations}")
        feats = pipes[old.name].frame_features(f0, calib)[0]
        layer = pipes[old.name].fit_vocabulary([feats])
        keeps.append((label, feats))
        load0 = os.getloadavg()[0]
        cols, steps = [], {}
        for threads in args.threads:
            for side, c in (("old", old), ("new", new)):
                pipelined = side == "new" and threads == 2
                rows, steps[side, threads], per = _stream(pipes[c.name], c, layer, frames, calib, args.frames, threads,
                                                          pipelined)
                cols.append(dict(_summary(rows, STAGES, pipelined, per), side=side, preset=c.name, threads=threads,
                                 pipelined=pipelined))
        torch.set_num_threads(1)
        same = all(steps["new", t] == steps["new", args.threads[0]] for t in args.threads)
        results["sets"][label] = dict(columns=cols, threads=list(args.threads), stages=list(STAGES),
                                          load=[load0, os.getloadavg()[0]], frames_timed=cols[0]["frames"],
                                          identical_steps_across_threads=same)
        print(f"{'median ms per frame':22s} " + " ".join(f"{c['preset'][:14]}@{c['threads']}".rjust(17) for c in cols)
              + " " + " ".join(f"{'ratio@' + str(t):>9s}" for t in args.threads))

        for s in STAGES:
            _row(f"{s} (CPU)", cols, args.threads, lambda c, s=s: c["stage_cpu"][s])
        for key in ("busiest", "cpu", "latency", "period"):
            _row(f"frame {key}", cols, args.threads, lambda c, key=key: c[key])
        for t in args.threads:
            a, b = (next(c for c in cols if c["threads"] == t and c["side"] == side) for side in ("old", "new"))
            print(f"{label}, {t} thread(s): median period per frame {old.name} {1e3 * a['period']:.1f} ms, {new.name} "
                  f"{1e3 * b['period']:.1f} ms{' (pipelined)' if b['pipelined'] else ''}, ratio today/real-time "
                  f"{a['period'] / b['period']:.2f}; {new.name} {'meets' if b['period'] <= 0.1 else 'misses'} 100 ms; "
                  f"CPU per frame {1e3 * a['cpu']:.1f} ms, {1e3 * b['cpu']:.1f} ms (load average {os.getloadavg()[0]:.1f})")
        if len(args.threads) > 1:
            print(f"{new.name} steps identical at {' and '.join(map(str, args.threads))} thread(s): {'yes' if same else 'NO'}")
        else:
            print(f"{new.name} steps at {args.threads[0]} thread(s) only: nothing to compare (--threads 1 2 checks them)")
        for c in cols:
            print(f"threads of {c['preset']}@{c['threads']}{' (pipelined)' if c['pipelined'] else ''}, CPU ms per frame: "
                  + (", ".join(f"{name} {1e3 * sec:.1f}" for name, sec in c["per_thread"]) or "not available"))
        if args.defaults and 2 in args.threads:
            from dynlcd._threads import ThreadPolicy

            n_cpu = os.cpu_count() or 2
            dflt = ThreadPolicy(name="libraries-defaults", blas=n_cpu, openmp=n_cpu, torch=n_cpu, opencv=n_cpu)
            rows, steps_d, per = _stream(pipes[new.name], new, layer, frames, calib, args.frames, 2, True, pol=dflt)
            d = dict(_summary(rows, STAGES, True, per), side="new", preset=new.name, threads=2, pipelined=True,
                     policy=dflt.name)
            p = next(c for c in cols if c["threads"] == 2 and c["side"] == "new")
            results["sets"][label]["libraries_defaults"] = d
            results["sets"][label]["libraries_defaults_identical"] = steps_d == steps["new", 2]
            print(f"{new.name}@2 (pipelined) under the libraries' defaults ({n_cpu} BLAS, OpenMP, torch and OpenCV "
                  f"threads per computing thread) vs the library's thread policy (1 each): period "
                  f"{1e3 * d['period']:.1f} vs {1e3 * p['period']:.1f} ms, CPU per frame {1e3 * d['cpu']:.1f} vs "
                  f"{1e3 * p['cpu']:.1f} ms, busiest thread (stages) {1e3 * d['busiest']:.1f} vs {1e3 * p['busiest']:.1f} ms; "
                  f"ratio defaults/policy {d['cpu'] / p['cpu']:.2f} (CPU), {d['period'] / p['period']:.2f} (period); "
                  f"steps equal to the policy's: {'yes' if steps_d == steps['new', 2] else 'NO'} "
                  f"(load average {os.getloadavg()[0]:.1f})")
            print(f"threads of {new.name}@2 under the libraries' defaults, CPU ms per frame: "
                  + (", ".join(f"{name} {1e3 * sec:.1f}" for name, sec in per) or "not available"))
            for s_ in STAGES:
                print(f"  {s_} (CPU) {1e3 * d['stage_cpu'][s_]:.1f} vs {1e3 * p['stage_cpu'][s_]:.1f} ms")

    # our RANSAC vs OpenCV on the same matches, each set's first frame (the synthetic one first, as before)
    results["ransac_sets"] = {}
    for label, feats in keeps:
        rec = _ransac_vs_opencv(feats, label)
        results["ransac_sets"][label] = rec
        results.setdefault("ransac", rec)
    if args.out is not None:
        path = Path(args.out)
        atomic_write(path, json.dumps(results, indent=1) + "\n")
        atomic_write(path.with_suffix(".md"), _markdown(results) + "\n")
        print(f"wrote {path} and {path.with_suffix('.md')}")


if __name__ == "__main__":
    main()
