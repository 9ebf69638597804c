"""Command line: ``python -m data_synth generate --preset NAME --out DIR --seed N ...``.

Every argument is checked before anything is rendered: ``--set FIELD=VALUE``
values are parsed as JSON and type-checked against the config dataclass
field (finite numbers for floats, integers for ints, ``true``/``false`` for
bools), and errors are one line naming the argument.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import types
import typing
from pathlib import Path

from data_synth import presets
from data_synth.config import NESTED as _NESTED
from data_synth.config import SynthConfig
from dynlcd._io import printable


class ArgumentError(ValueError):
    """A command-line value is refused (one line, names the argument)."""


def _field_hints(cls) -> dict:
    """Type hints of a config dataclass's fields (not its class constants such as ``LIMITS``)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _parse_json(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _check_type(value, hint, what: str):
    """``value`` checked against a dataclass field type hint; returns the value to set."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _check_type(value, inner[0], what)
    if hint is bool:
        if not isinstance(value, bool):
            raise ArgumentError(f"{what}: expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ArgumentError(f"{what}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ArgumentError(f"{what}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ArgumentError(f"{what}: expected a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ArgumentError(f"{what}: expected a string, got {value!r}")
        return value
    if origin is list:
        if not isinstance(value, list):
            raise ArgumentError(f"{what}: expected a JSON list, got {value!r}")
        return [_check_type(v, args[0], f"{what}[{i}]") for i, v in enumerate(value)]
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ArgumentError(f"{what}: expected a JSON object of {hint.__name__} fields, got {value!r}")
        hints = _field_hints(hint)
        unknown = sorted(set(value) - set(hints))
        if unknown:
            raise ArgumentError(f"{what}: unknown field {unknown[0]!r}; {hint.__name__} has {sorted(hints)}")
        return {k: _check_type(v, hints[k], f"{what}.{k}") for k, v in value.items()}
    raise ArgumentError(f"{what}: cannot set a field of type {hint!r} from the command line")


def check_override(key: str, text: str):
    """Parse and type-check one ``--set KEY=TEXT``; returns ``(key, value)`` for :func:`presets.get`."""
    what = f"--set {key}={text}" if (key + text).isprintable() else f"--set {key + '=' + text!r}"
    head, _, sub = key.partition(".")
    top = _field_hints(SynthConfig)
    if head not in top:
        raise ArgumentError(f"{what}: unknown config field {head!r}; fields are {sorted(top)}")
    if sub:
        if head not in _NESTED:
            raise ArgumentError(f"{what}: {head!r} has no sub-fields")
        hints = _field_hints(_NESTED[head])
        if sub not in hints:
            raise ArgumentError(f"{what}: unknown config field {key!r}; {head} has {sorted(hints)}")
        hint = hints[sub]
    else:
        hint = top[head]
    value = _parse_json(text)
    if hint is str:
        value = text  # a string field takes the text as written
    return key, _check_type(value, hint, what)


def _check_args(args) -> None:
    for name in ("seed", "frames", "traversals", "workers"):
        v = getattr(args, name, None)
        if v is not None and v < (0 if name == "seed" else 1):
            raise ArgumentError(f"--{name}: expected {'>= 0' if name == 'seed' else '>= 1'}, got {v}")
    if getattr(args, "workers", None) is not None:
        from dynlcd.parallel import default_workers

        cpus = default_workers()  # the CPUs this process may use
        if args.workers > cpus:
            raise ArgumentError(f"--workers: expected 1 to {cpus} (the CPUs this machine gives the process), "
                                f"got {args.workers}")
    if args.dynamic_ratio is not None and not math.isfinite(args.dynamic_ratio):
        raise ArgumentError(f"--dynamic-ratio: expected a finite number, got {args.dynamic_ratio}")
    if args.poses:
        p = Path(args.poses).expanduser()
        if not p.is_file():
            raise ArgumentError(f"--poses: {p} is not a file")
        from data_synth.trajectory import read_kitti_poses

        read_kitti_poses(p)  # every line checked before anything is built
    if args.out:
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise ArgumentError(f"--out: {out} is an existing file, not a folder")
        parent = next((q for q in out.absolute().parents if q.exists()), None)
        if parent is not None and not parent.is_dir():
            raise ArgumentError(f"--out: {parent} is a file, so {out} cannot be created")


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
                   help="override any config field (JSON value, checked against the field type), "
                        "e.g. --set camera.width=320 --set step=0.8")
    g.add_argument("--overwrite", action="store_true",
                   help="replace an existing --out folder (only one data_synth wrote, or an empty one)")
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
    try:
        _check_args(args)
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
                raise ArgumentError(f"--set expects FIELD=VALUE, got {item!r}")
            k, v = item.split("=", 1)
            key, value = check_override(k.strip(), v.strip())
            over[key] = value
        cfg = presets.get(args.preset, **over)
        from data_synth.build import generate

        root = generate(cfg, args.out, overwrite=args.overwrite, progress=not args.no_progress, workers=args.workers)
    except KeyboardInterrupt:
        sys.stderr.write("error: interrupted\n")
        return 130
    except (ValueError, TypeError, OSError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        sys.stderr.write(printable(f"error: {first}") + "\n")
        return 1
    sys.stdout.write(printable(str(root)) + "\n")
    return 0
