"""Frames per second of data_synth (camera + LiDAR) against naive ray casting.

Renders frames of the default ``town-loop`` preset (620x188 camera, 64 x 1800
LiDAR) with the library's culled ray caster, and the same frames' ray casts
with a naive reference (every ray against every primitive within range, no
windows, no occlusion culling) in the same process. The naive reference only
casts (no shading, no writing), so the ratio understates the real gap.

    .venv/bin/python benchmarks/synth_fps.py [--frames 30] [--naive-frames 2] [--write]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np
from _timing import parse_args  # benchmarks/_timing.py (scripts run from this folder)

from data_synth import presets
from data_synth.build import plan, render_sequence
from data_synth.raycast import cast_naive, ground_hit
from data_synth.render import CAMERA_FAR
from data_synth.sensors import velo_to_cam
from data_synth.writer import KittiWriter


def naive_frame(sp, cfg, i, renderer):
    """Camera and LiDAR depth buffers of frame i by brute force (static scene + agents at the frame time)."""
    Tr = velo_to_cam(cfg.camera.height_m, cfg.lidar.height_m)
    T = sp.track.T_w_cam[i]
    t = float(sp.track.t[i])
    agents = sp.agents.prims(t) if sp.agents is not None else None
    for pose, rays, far in ((T, renderer.cam.rays, CAMERA_FAR), (T @ Tr, renderer.lid.rays, cfg.lidar.max_range)):
        o, R = pose[:3, 3], pose[:3, :3]
        d = (rays @ R.T).astype(np.float32)
        D = tuple(np.ascontiguousarray(d[..., k]) for k in range(3))
        tb, _ = ground_hit(D[2], -o[2], far)
        pid = np.full(tb.shape, -1, np.int32)
        p = sp.world.prims
        near = np.flatnonzero(np.linalg.norm(p.center[:, :2] - o[:2], axis=1) - p.bounding_radius() < far)
        for prims, idx in ((p.subset(near), near), (agents, np.arange(len(agents)) if agents is not None else None)):
            if prims is None or len(prims) == 0:
                continue
            cast_naive(D, prims.kind, (prims.center - o).astype(np.float32), prims.half.astype(np.float32),
                       prims.yaw, tb, pid, idx.astype(np.int32))
    return tb


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--naive-frames", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--write", action="store_true", help="also write the KITTI files (PNG, .bin) to a temp dir")
    ap.add_argument("--workers", type=int, default=1, help="also time rendering with this many processes")
    ap.add_argument("--sensor-scale", type=int, default=1,
                    help="divide the camera and LiDAR resolution by this (1: the preset's sensors)")
    args = parse_args(ap, argv, quick=dict(frames=2, naive_frames=1, sensor_scale=4))

    cfg = presets.get("town-loop", seed=args.seed, frames=args.frames)
    k = args.sensor_scale
    if k != 1:
        cam, lid = cfg.camera, cfg.lidar
        cfg = presets.get("town-loop", seed=args.seed, frames=args.frames, **{
            "camera.width": cam.width // k, "camera.height": cam.height // k, "camera.fx": cam.fx / k,
            "camera.fy": cam.fy / k, "camera.cx": cam.cx / k, "camera.cy": cam.cy / k,
            "lidar.beams": max(1, lid.beams // k), "lidar.azimuth_resolution": lid.azimuth_resolution * k})
    t0 = time.perf_counter()
    sp = plan(cfg)[0]
    t_plan = time.perf_counter() - t0
    from data_synth.render import Renderer

    with tempfile.TemporaryDirectory() as tmp:
        writer = KittiWriter(tmp, 0) if args.write else None
        t0, c0 = time.perf_counter(), time.process_time()
        render_sequence(sp, cfg, writer)
        t_ours = (time.perf_counter() - t0) / args.frames
        c_ours = (time.process_time() - c0) / args.frames
        t_par = None
        if args.workers > 1:
            t0 = time.perf_counter()
            render_sequence(sp, cfg, KittiWriter(tmp, 1) if args.write else None, workers=args.workers)
            t_par = (time.perf_counter() - t0) / args.frames
    r = Renderer(sp.world, sp.agents, cfg.camera, cfg.lidar, sp.appearance)
    t0, c0 = time.perf_counter(), time.process_time()
    for i in np.linspace(0, args.frames - 1, args.naive_frames).astype(int):
        naive_frame(sp, cfg, i, r)
    t_naive = (time.perf_counter() - t0) / args.naive_frames
    c_naive = (time.process_time() - c0) / args.naive_frames
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"town-loop {'default settings' if k == 1 else f'sensors at 1/{k} resolution'}: camera {cfg.camera.width}x{cfg.camera.height}, LiDAR {cfg.lidar.beams} x "
          f"{r.lid.C}, {len(sp.world.prims)} static primitives, {0 if sp.agents is None else len(sp.agents)} agents")
    print(f"plan (world, route, traffic calibration): {t_plan:.2f} s")
    what = "camera + LiDAR" + (" + writing" if args.write else "")
    print(f"data_synth {what}: wall {t_ours * 1e3:7.1f} ms/frame = {1 / t_ours:5.2f} fps; "
          f"CPU {c_ours * 1e3:7.1f} ms/frame = {1 / c_ours:5.2f} fps per core  ({args.frames} frames)")
    if t_par is not None:
        print(f"data_synth {what} with {args.workers} worker processes: wall {t_par * 1e3:7.1f} ms/frame = "
              f"{1 / t_par:5.2f} fps")
    print(f"naive ray casting only (no shading): wall {t_naive * 1e3:7.1f} ms/frame = {1 / t_naive:5.2f} fps; "
          f"CPU {c_naive * 1e3:7.1f} ms/frame  ({args.naive_frames} frames)")
    print(f"speed-up over naive: {t_naive / t_ours:.1f}x wall, {c_naive / c_ours:.1f}x CPU   "
          f"(1-min load average during the run: {load:.1f} on {os.cpu_count()} cores; other jobs share the CPU)")


if __name__ == "__main__":
    main()
