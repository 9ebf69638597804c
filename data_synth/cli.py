"""Command line: ``python -m data_synth generate --preset NAME --out DIR --seed N ...``."""

from __future__ import annotations

import argparse
import json
import logging
import sys

from data_synth import presets


def _value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m data_synth", description="Synthetic town in KITTI layout.")
    sub = ap.add_subparsers(dest="cmd")
    g = sub.add_parser("generate", help="render a dataset")
    g.add_argument("--preset", required=True, help=f"one of {presets.names()}")
    g.add_argument("--out", help="output folder (default: the cache folder for this config)")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--frames", type=int, help="frames per sequence (default: the whole route)")
    g.add_argument("--dynamic-ratio", type=float, help="expected share of LiDAR points on moving objects (0..0.3)")
    g.add_argument("--poses", help="kitti-trajectory: KITTI poses file to drive")
    g.add_argument("--traversals", type=int, help="multi-traversal: number of traversals")
    g.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override any config field, e.g. --set camera.width=320 --set step=0.8")
    g.add_argument("--overwrite", action="store_true", help="replace an existing --out folder")
    g.add_argument("--workers", type=int, default=None,
                   help="processes rendering frames in parallel (default $DATA_SYNTH_WORKERS or 1)")
    g.add_argument("--no-progress", action="store_true")
    sub.add_parser("presets", help="list the presets and their configs")
    args = ap.parse_args(argv)
    if args.cmd is None:
        ap.print_help()
        return 2
    if args.cmd == "presets":
        for n in presets.names():
            kw = {"poses_path": "POSES"} if n == "kitti-trajectory" else {}
            try:
                cfg = presets.get(n, **kw)
            except ValueError:
                cfg = None
            sys.stdout.write(f"{n}\n  {json.dumps(cfg.to_dict() if cfg else {}, default=str)}\n")
        return 0
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    over = {"seed": args.seed}
    if args.frames is not None:
        over["frames"] = args.frames
    if args.dynamic_ratio is not None:
        over["dynamic_ratio"] = args.dynamic_ratio
    if args.poses:
        over["poses_path"] = args.poses
    if args.traversals is not None:
        over["traversals"] = args.traversals
    for item in args.set:
        if "=" not in item:
            ap.error(f"--set expects FIELD=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        over[k.strip()] = _value(v)
    try:
        cfg = presets.get(args.preset, **over)
        from data_synth.build import generate

        root = generate(cfg, args.out, overwrite=args.overwrite, progress=not args.no_progress, workers=args.workers)
    except (ValueError, FileExistsError, FileNotFoundError) as e:
        sys.stderr.write(f"error: {e}\n")
        return 1
    sys.stdout.write(f"{root}\n")
    return 0
