"""Generate a dataset: build the world, drive it, render and write KITTI layout.

:func:`generate` is the entry point. Output goes to a temporary folder that
is renamed into place only when complete (``meta.json`` is written last), so
an interrupted run never leaves a folder that looks finished. Without an
explicit ``out`` the dataset lands in the cache (``$DATA_SYNTH_CACHE`` or
``~/.cache/dynlcd/data_synth``) under a name holding the hash of the config
and the generator version, and an existing complete folder is reused after
:func:`verify_dataset` (manifest hash, per-file sizes and checksums).

Every folder written carries data_synth's ownership marker
(:mod:`dynlcd._io`): ``overwrite`` replaces only such a folder, and the
hidden ``.NAME.partial-PID`` folders of killed runs are removed by the next
run once their process is gone.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import os
import re
import shutil
import socket
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from data_synth._version import __version__
from data_synth.agents import Agents, make_agents, parked_cars
from data_synth.config import Appearance, SynthConfig
from data_synth.render import Renderer, develop
from data_synth.route import MULTI_TRAVERSAL_NODES, Route
from data_synth.scene import LABELS, PAPER_DYNAMIC, Prims, World
from data_synth.sensors import Camera, velo_to_cam
from data_synth.trajectory import EgoTrack, drive_route
from data_synth.writer import KittiWriter
from dynlcd._io import (
    MARKER_NAME,
    OutputFolderError,
    check_output_dir,
    listdir_names,
    mark_owned,
    owner_of,
    pid_alive,
    remove_owned,
)

log = logging.getLogger(__name__)

CACHE_ENV = "DATA_SYNTH_CACHE"
STREAM = {"world": 1, "track": 2, "agents": 3, "parked": 4, "camera": 5, "lidar": 6, "calib": 7}


def rng_for(seed: int, *keys: int) -> np.random.Generator:
    """Independent random stream for (seed, keys...)."""
    return np.random.default_rng([int(seed), *[int(k) for k in keys]])


def default_cache_dir() -> Path:
    env = os.environ.get(CACHE_ENV)
    return Path(env).expanduser() if env else Path.home() / ".cache" / "dynlcd" / "data_synth"


_NOT_RENDERING = ("cli.py", "__main__.py", "maps.py")


def code_version() -> str:
    """SHA-256 (16 hex) of the source of every ``data_synth`` module that shapes a dataset.

    Part of :func:`config_hash`, so a change to the renderer, the town or the
    agents never reuses a dataset cached by older code.
    """
    global _CODE_VERSION
    if _CODE_VERSION is None:
        h = hashlib.sha256()
        for f in sorted(Path(__file__).resolve().parent.glob("*.py")):
            if f.name not in _NOT_RENDERING:
                h.update(f.name.encode())
                h.update(f.read_bytes())
        _CODE_VERSION = h.hexdigest()[:16]
    return _CODE_VERSION


_CODE_VERSION: str | None = None


def config_hash(cfg: SynthConfig) -> str:
    """Hash of the config, the generator version and code (:func:`code_version`) and (kitti-trajectory) the poses."""
    payload = {"config": cfg.to_dict(), "generator": __version__, "code": code_version()}
    if cfg.route == "kitti-trajectory" and cfg.poses_path:
        p = Path(cfg.poses_path).expanduser()
        payload["poses_sha256"] = _sha256_file(p) if p.is_file() else "missing"
        payload["config"]["poses_path"] = p.name
    blob = json.dumps(payload, sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


@dataclass
class SequencePlan:
    """Everything needed to render one sequence."""

    number: int
    world: World
    track: EgoTrack
    agents: Agents | None
    appearance: Appearance
    route: Route
    events: list
    intensity: float


def world_and_route(cfg: SynthConfig):
    """Static world, road centre line and parking slots for the route kind."""
    rng = rng_for(cfg.seed, STREAM["world"])
    if cfg.route in ("town-loop", "town-nested", "multi-traversal"):
        from data_synth.route import TOWN_ROUTES
        from data_synth.town import build_town

        world, route, slots = build_town(cfg.world, rng, cfg.seed, TOWN_ROUTES.get(cfg.route, TOWN_ROUTES["town-loop"]))
        if cfg.route == "multi-traversal":
            m = cfg.world.margin_blocks
            xs, ys = world.info["xs"], world.info["ys"]
            route = Route.from_nodes(np.array([(xs[i + m], ys[j + m]) for i, j in MULTI_TRAVERSAL_NODES]), radius=10.0)
        return world, route, slots
    if cfg.route == "kitti-trajectory":
        from data_synth.kitti_world import build_around_track

        return build_around_track(cfg, rng)
    if cfg.route == "corridor":
        from data_synth.corridor import build_corridor

        return build_corridor(cfg, rng)
    raise ValueError(f"route: unknown route {cfg.route!r}")


def plan(cfg: SynthConfig) -> list[SequencePlan]:
    """Build the world(s), tracks and agents of every sequence of ``cfg`` (no rendering)."""
    cfg.validate()
    world, route, slots = world_and_route(cfg)
    base_track = None
    plans = []
    for k, app in enumerate(cfg.appearances()):
        seq = cfg.sequence + k
        rng_t = rng_for(cfg.seed, STREAM["track"], k)
        if cfg.route == "kitti-trajectory":
            track = world.info["track"]
        else:
            lane = world.info.get("lane_offset", cfg.world.lane_width / 2)
            s_prof = None if base_track is None else base_track.s
            track = drive_route(route, frames=cfg.frames, step=cfg.step, frame_rate=cfg.rate, lane_offset=lane,
                                cam_height=cfg.camera.height_m, rng=rng_t, lateral_jitter=cfg.lateral_jitter,
                                s_profile=s_prof)
            if base_track is None:
                base_track = track
        w = _seasonal(world, app)
        mats = copy.deepcopy(world.info["materials"])
        ground_fn = world.info.get("ground_fn")
        parked, events = parked_cars(slots, track.t, track.xy, rng_for(cfg.seed, STREAM["parked"], k), mats,
                                     cfg.parked_share, cfg.parked_change, first_instance=1, ground_z=ground_fn,
                                     heavy_share=cfg.traffic.parked_heavy, churn=cfg.parked_churn)
        w = World(prims=Prims.concat([w.prims, parked]), materials=mats.arrays(), ground=w.ground, lamps=w.lamps,
                  indoor=w.indoor, ceiling=w.ceiling, info=w.info)
        first = 1 + (int(parked.instance.max()) if len(parked) else 0)
        agents, intensity, mats = _traffic(cfg, w, route, track, mats, first, k)
        w.materials = mats.arrays()
        plans.append(SequencePlan(seq, w, track, agents, app, route, events, intensity))
    return plans


POOL_INTENSITY = 16.0


def _traffic(cfg: SynthConfig, world: World, route: Route, track: EgoTrack, mats, first_instance: int, k: int,
             iterations: int = 4, sample: int = 12):
    """Spawn agents whose LiDAR share matches ``cfg.dynamic_ratio``.

    A pool of agents is spawned at a high traffic intensity (agent densities
    ``POOL_INTENSITY`` times ``agents.DENSITY``), each with a uniform key; the
    traffic keeps the agents whose key is below a fraction ``f``, so the share
    of moving points grows monotonically with ``f``. ``f`` is found by
    bracketing with a coarse (1 degree) LiDAR on ``sample`` frames. The share
    achieved by the full sweeps is measured again while rendering (meta.json).
    """
    if cfg.dynamic_ratio <= 0:
        return None, 0.0, mats
    target = cfg.dynamic_ratio
    pool = make_agents(route, track.t, track.s, track.xy, POOL_INTENSITY, rng_for(cfg.seed, STREAM["agents"], k), mats,
                       lane_width=cfg.world.lane_width, road_half_width=world.info["road_half_width"],
                       sidewalk_width=cfg.world.sidewalk_width, first_instance=first_instance, indoor=world.indoor,
                       traffic=cfg.traffic)
    coarse = replace(cfg.lidar, azimuth_resolution=1.0, dropout=0.0)  # configs are frozen
    Tr = velo_to_cam(cfg.camera.height_m, cfg.lidar.height_m)
    frames = np.unique(np.linspace(0, len(track) - 1, min(sample, len(track))).astype(int))
    w = World(prims=world.prims, materials=mats.arrays(), ground=world.ground, lamps=world.lamps,
              indoor=world.indoor, ceiling=world.ceiling, info=world.info)

    r = Renderer(w, None, cfg.camera, coarse, Appearance())

    def share(f):
        r.agents, _ = pool.select(pool.key < f)
        tot = mov = 0
        for i in frames:
            lf = r.lidar(track.T_w_cam[i] @ Tr, float(track.t[i]), float(track.ground_z[i]), cache_key=int(i))
            tot += len(lf.points)
            mov += int(lf.moving.sum())
        return mov / max(tot, 1)

    # Bracket the fraction: start from the typical share per unit intensity, widen until above the target.
    lo, s_lo = 0.0, 0.0
    hi = min(1.0, 2.0 * target / 0.075 / POOL_INTENSITY)
    s_hi = share(hi)
    while s_hi < target and hi < 1.0:
        lo, s_lo = hi, s_hi
        hi = min(1.0, hi * 2.5)
        s_hi = share(hi)
    best = (abs(s_hi - target), hi)
    if abs(s_lo - target) < best[0] and lo > 0:
        best = (abs(s_lo - target), lo)
    if s_hi > target:
        f = lo + (hi - lo) * (target - s_lo) / max(s_hi - s_lo, 1e-9)
        for _ in range(iterations):
            sf = share(f)
            log.debug("traffic fraction %.4f -> share %.4f (target %.4f)", f, sf, target)
            if abs(sf - target) < best[0]:
                best = (abs(sf - target), f)
            if abs(sf - target) < 0.05 * target:
                break
            if sf < target:
                lo, s_lo = f, sf
            else:
                hi, s_hi = f, sf
            f = lo + (hi - lo) * (target - s_lo) / max(s_hi - s_lo, 1e-9)
            f = float(np.clip(f, lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo)))
    f = best[1]
    agents, _ = pool.select(pool.key < f)
    return agents, f * POOL_INTENSITY, mats


def _seasonal(world: World, app: Appearance) -> World:
    """Season-dependent geometry: bare, smaller crowns in winter."""
    if app.season != "winter":
        return world
    p = world.prims
    veg = (p.label == LABELS["vegetation"]) & (p.kind == 2)
    half = p.half.copy()
    half[veg] *= 0.6
    return World(prims=Prims(p.kind, p.center, half, p.yaw, p.label, p.instance, p.material, p.t_on, p.t_off),
                 materials=world.materials, ground=world.ground, lamps=world.lamps, indoor=world.indoor,
                 ceiling=world.ceiling, info=world.info)


def _render_frames(sp: SequencePlan, cfg: SynthConfig, frames, writer: KittiWriter | None, progress=None,
                   renderer: Renderer | None = None):
    """Render (and write) the given frames; returns (frame, points, moving points, moving pixel share,
    paper-dynamic pixel share) per frame."""
    r = renderer or Renderer(sp.world, sp.agents, cfg.camera, cfg.lidar, sp.appearance)
    Tr = velo_to_cam(cfg.camera.height_m, cfg.lidar.height_m)
    rows = []
    for i in frames:
        T_cam = sp.track.T_w_cam[i]
        t = float(sp.track.t[i])
        gz = float(sp.track.ground_z[i])
        out = {}
        n_pts = n_mov = 0
        pix = paper = float("nan")
        if cfg.write_images:
            cf = r.camera(T_cam, t + cfg.camera_time_offset, gz)
            rng = rng_for(cfg.seed, STREAM["camera"], sp.number, i)
            rgb, grey = develop(cf.radiance, cfg.camera, rng, night=sp.appearance.is_night and not sp.world.indoor,
                                rain=1.0 if sp.appearance.weather == "rain" else 0.0,
                                snowfall=1.0 if sp.appearance.weather == "snow" else 0.0)
            out.update(rgb=rgb, grey=grey, mask=cf.moving)
            pix = float(cf.moving.mean())
            paper = float(np.isin(cf.label, PAPER_DYNAMIC).mean())
        if cfg.write_lidar:
            lf = r.lidar(T_cam @ Tr, t, gz, rng=rng_for(cfg.seed, STREAM["lidar"], sp.number, i))
            out.update(points=lf.points, labels=lf.label, times=lf.time)
            n_pts, n_mov = len(lf.points), int(lf.moving.sum())
        if writer is not None:
            writer.write_frame(int(i), **out)
        if progress is not None:
            progress.update(1)
        rows.append((int(i), n_pts, n_mov, pix, paper))
    return rows


_WORK = {}  # the sequence being rendered by forked worker processes


def _worker(frames):
    sp, cfg, root = _WORK["job"]
    if "renderer" not in _WORK:
        _WORK["renderer"] = Renderer(sp.world, sp.agents, cfg.camera, cfg.lidar, sp.appearance)
    w = KittiWriter(root, sp.number, images=cfg.write_images, lidar=cfg.write_lidar) if root is not None else None
    return _render_frames(sp, cfg, frames, w, renderer=_WORK["renderer"])


def render_sequence(sp: SequencePlan, cfg: SynthConfig, writer: KittiWriter | None = None, progress=None,
                    workers: int = 1):
    """Render (and optionally write) every frame of a sequence; returns per-frame statistics.

    ``workers > 1`` renders chunks of frames in forked processes (POSIX only);
    each frame depends only on its index, so the files are the same.
    """
    n = len(sp.track)
    if workers > 1 and n >= 16 and hasattr(os, "fork"):
        import multiprocessing as mp

        chunks = [list(range(k, min(k + 8, n))) for k in range(0, n, 8)]
        _WORK.clear()
        _WORK["job"] = (sp, cfg, writer.root if writer is not None else None)
        rows = []
        try:
            with mp.get_context("fork").Pool(workers) as pool:
                for part in pool.imap(_worker, chunks):
                    rows.extend(part)
                    if progress is not None:
                        progress.update(len(part))
        finally:
            _WORK.clear()
    else:
        rows = _render_frames(sp, cfg, range(n), writer, progress)
    rows.sort()
    return {"points": [r[1] for r in rows] if cfg.write_lidar else [],
            "moving_points": [r[2] for r in rows] if cfg.write_lidar else [],
            "moving_pixel_share": [r[3] for r in rows] if cfg.write_images else [],
            "paper_dynamic_pixel_share": [r[4] for r in rows] if cfg.write_images else []}


def default_workers() -> int:
    """Worker processes used by :func:`generate`: ``$DATA_SYNTH_WORKERS``, else 1."""
    try:
        return max(1, int(os.environ.get("DATA_SYNTH_WORKERS", "1")))
    except ValueError:
        raise ValueError(f"$DATA_SYNTH_WORKERS must be an int, got {os.environ['DATA_SYNTH_WORKERS']!r}") from None


def generate(config: SynthConfig, out: str | os.PathLike | None = None, *, overwrite: bool = False,
             progress: bool = False, cache_dir: str | os.PathLike | None = None, workers: int | None = None) -> Path:
    """Generate the dataset described by ``config`` and return its root folder.

    Parameters
    ----------
    config : SynthConfig
        Validated first; an impossible parameter raises ValueError naming it.
    out : path, optional
        Output folder. If omitted, the cache folder for the config hash is
        used and reused when already complete.
    overwrite : bool
        Replace an existing ``out`` (otherwise FileExistsError) -- only a
        folder data_synth wrote (its marker, or an older dataset's
        ``meta.json``) or an empty one; anything else is refused
        (:class:`dynlcd._io.OutputFolderError`, a FileExistsError).
    progress : bool
        Show a tqdm progress bar on stderr.
    cache_dir : path, optional
        Cache root (default ``$DATA_SYNTH_CACHE`` or ``~/.cache/dynlcd/data_synth``).
    workers : int, optional
        Processes rendering frames in parallel (default :func:`default_workers`);
        the output does not depend on it.

    Returns
    -------
    pathlib.Path
        The KITTI-layout root (``sequences/``, ``poses/``, ``meta.json``).
    """
    if not isinstance(config, SynthConfig):
        raise TypeError(f"config: expected a SynthConfig (see data_synth.presets.get), got {type(config).__name__}")
    config.validate()
    h = config_hash(config)
    if out is None:
        root = Path(cache_dir).expanduser() if cache_dir else default_cache_dir()
        out = root / f"{config.preset}-{h}"
        if root.exists() and not root.is_dir():
            raise NotADirectoryError(f"cache: {root} is a file, not a folder; set ${CACHE_ENV} to a folder")
        if out.parent != root or out.resolve().parent != root.resolve():  # validate() allows plain names only
            raise ValueError(f"preset: {config.preset!r} would place the dataset outside the cache folder {root}")
        if root.is_dir():
            clean_stale_partials(root)
        if _complete(out, h):
            log.info("data_synth: reusing %s", out)
            return out
        overwrite = reuse = True
    else:
        reuse = False
    out = Path(out)
    if out.exists() or out.is_symlink():
        if not overwrite:
            raise FileExistsError(f"out: {out} exists; pass overwrite=True (CLI: --overwrite) to replace it")
        # only a folder this tool wrote (or an empty one) is ever replaced
        check_output_dir(out, OWNER, what="out", legacy=_is_legacy_dataset)
        _refuse_foreign_files(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_partials(out.parent)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    remove_owned(tmp, OWNER)  # a leftover of this very process id (refused if not ours)
    tmp.mkdir()
    mark_owned(tmp, OWNER)
    (tmp / PARTIAL_INFO).write_text(json.dumps({"host": socket.gethostname(), "pid": os.getpid()}))
    t0 = time.perf_counter()
    try:
        plans = plan(config)
        total = sum(len(p.track) for p in plans)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, desc=f"data_synth {config.preset}", unit="frame")
        cam = Camera(config.camera)
        Tr = velo_to_cam(config.camera.height_m, config.lidar.height_m)
        seqs = {}
        for sp in plans:
            w = KittiWriter(tmp, sp.number, images=config.write_images, lidar=config.write_lidar)
            w.write_calib(cam.projection(0.0), cam.projection(0.54), cam.projection(0.0), cam.projection(0.54), Tr)
            w.write_times(sp.track.t)
            w.write_poses(sp.track.kitti_poses())
            stats = render_sequence(sp, config, w, bar, workers=workers or default_workers())
            seqs[f"{sp.number:02d}"] = _sequence_meta(sp, stats, config)
        if bar is not None:
            bar.close()
        (tmp / PARTIAL_INFO).unlink()
        manifest = _manifest(tmp)
        (tmp / MANIFEST).write_bytes(manifest)
        meta = {
            "generator": "data_synth", "version": __version__, "code_version": code_version(), "config_hash": h,
            "seed": config.seed,
            "preset": config.preset, "config": config.to_dict(), "sequences": seqs,
            "labels": {k: v for k, v in LABELS.items()},
            "manifest_sha256": hashlib.sha256(manifest).hexdigest(),
            "conventions": {
                "label": "uint32: semantic class in the low 16 bits (SemanticKITTI ids; 252-254 = moving car, "
                         "bicyclist, person), instance id in the high 16 bits",
                "poses": "KITTI: camera-0 pose of frame i in the camera-0 frame of frame 0, 3x4 row-major",
                "calib": "P0..P3 3x4 projections (P2 = P0: image_2 is rendered from camera 0's centre); "
                         "Tr velodyne -> camera 0",
                "velodyne_time": "float32 seconds from the frame time; the forward-facing column fires at 0",
                "lidar_deskew": "scans are in the sensor frame at the frame time (ego motion compensated); "
                                "moving objects are placed at each point's firing time",
                "dynamic_masks": "uint8 PNG, 255 where the pixel sees a moving object at the camera time",
                "camera_time": "frame time + camera_time_offset",
                "manifest": f"{MANIFEST}: size and SHA-256 of every data file; checked before a cached copy is reused",
            },
        }
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1, sort_keys=True, default=_json_default) + "\n")
        if reuse and _complete(out, h):
            # Another process finished the same cached dataset meanwhile: keep theirs.
            shutil.rmtree(tmp, ignore_errors=True)
            return out
        if out.exists():
            check_output_dir(out, OWNER, what="out", legacy=_is_legacy_dataset)  # still ours?
            old = out.parent / f".{out.name}.old-{os.getpid()}"
            remove_owned(old, OWNER, legacy=_is_legacy_dataset)
            out.rename(old)
            try:
                tmp.rename(out)
            except BaseException:
                old.rename(out)  # put the previous dataset back
                raise
            shutil.rmtree(old, ignore_errors=True)
        else:
            try:
                tmp.rename(out)
            except OSError:
                if not (reuse and _complete(out, h)):
                    raise
                shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("data_synth: wrote %s (%d frames) in %.1f s", out, total, time.perf_counter() - t0)
    return out


#: Owner name in the marker of every folder data_synth writes (see :mod:`dynlcd._io`).
OWNER = "data_synth"
#: Per-file sizes and SHA-256 of a dataset, hashed into ``meta.json``.
MANIFEST = "manifest.json"
_TOP_LEVEL = {"sequences", "poses", "meta.json", MANIFEST, MARKER_NAME}
#: Inside a partial folder while it renders: the host and process writing it.
PARTIAL_INFO = ".data_synth-partial.json"
_STALE = re.compile(r"^\.(?P<name>.+)\.(?P<kind>partial|old)-(?P<pid>\d+)$")


def _data_files(root: Path) -> list[Path]:
    skip = {root / "meta.json", root / MANIFEST, root / MARKER_NAME}
    return sorted((p for p in root.rglob("*") if p.is_file() and p not in skip),
                  key=lambda p: p.relative_to(root).as_posix())


def _sha256_file(path: Path) -> str:
    """The file's SHA-256 through the project's one digest table (:func:`dynlcd.cache.file_sha256`).

    A digest is remembered by the file's identity on disk (inode, size,
    modification and change times), so checking a reused dataset again reads
    only what changed.
    """
    from dynlcd.cache import file_sha256

    return file_sha256(path)


def _manifest(root: Path) -> bytes:
    """JSON bytes listing ``{relative path: [size, sha256]}`` of every data file (deterministic)."""
    files = {p.relative_to(root).as_posix(): [p.stat().st_size, _sha256_file(p)] for p in _data_files(root)}
    return (json.dumps(files, indent=0, sort_keys=True) + "\n").encode()


def verify_dataset(out: Path, h: str | None = None) -> str | None:
    """Why ``out`` is not a complete, intact dataset (None when it is).

    Checks ``meta.json`` (and its config hash ``h``), that ``manifest.json``
    hashes to the value in ``meta.json``, that every listed file exists with
    its size and its SHA-256, and that no data file is unlisted.
    """
    out = Path(out)
    try:
        meta = json.loads((out / "meta.json").read_text())
        raw = (out / MANIFEST).read_bytes()
    except (OSError, ValueError) as exc:
        return f"no readable meta.json / {MANIFEST} ({exc.__class__.__name__})"
    if not isinstance(meta, dict) or (h is not None and meta.get("config_hash") != h):
        return "meta.json is for another config"
    if hashlib.sha256(raw).hexdigest() != meta.get("manifest_sha256"):
        return f"{MANIFEST} does not match the hash in meta.json"
    try:
        files = json.loads(raw)
    except ValueError:
        return f"{MANIFEST} is not valid JSON"
    on_disk = {p.relative_to(out).as_posix(): p for p in _data_files(out)}
    if set(on_disk) != set(files):
        extra = sorted(set(on_disk) ^ set(files))[:3]
        return f"files differ from {MANIFEST} (e.g. {extra})"
    for rel, (size, digest) in files.items():
        p = on_disk[rel]
        if p.stat().st_size != size:
            return f"{rel}: {p.stat().st_size} bytes, {MANIFEST} says {size}"
        if _sha256_file(p) != digest:
            return f"{rel}: content changed (SHA-256 differs from {MANIFEST})"
    return None


def _complete(out: Path, h: str) -> bool:
    """True when ``out`` holds a finished, intact dataset with config hash ``h`` (:func:`verify_dataset`)."""
    if not (out / "meta.json").is_file():
        return False
    why = verify_dataset(out, h)
    if why is not None:
        log.warning("data_synth: %s is not reused: %s", out, why)
    return why is None


def _is_legacy_dataset(folder: Path) -> bool:
    """A dataset written by an older data_synth (``meta.json`` of ours, only dataset entries)."""
    try:
        meta = json.loads((folder / "meta.json").read_text())
        names = {e.name for e in os.scandir(folder)}
    except (OSError, ValueError):
        return False
    return isinstance(meta, dict) and meta.get("generator") == "data_synth" and names <= _TOP_LEVEL


def _refuse_foreign_files(out: Path) -> None:
    """Refuse to replace a dataset folder holding files data_synth did not write (e.g. a user's notes)."""
    if not out.is_dir():
        return
    try:
        listed = set(json.loads((out / MANIFEST).read_bytes()))
    except (OSError, ValueError, TypeError):
        listed = None
    extra = sorted({e.name for e in os.scandir(out)} - _TOP_LEVEL)
    if listed is not None:
        extra += sorted(set(p.relative_to(out).as_posix() for p in _data_files(out)) - listed - set(extra))
    if extra:
        raise OutputFolderError(f"out: {out} holds files data_synth did not write (e.g. {extra[:3]}); "
                                "refusing to replace it; move them out or choose another folder")


def _same_host(partial: Path) -> bool:
    try:
        info = json.loads((partial / PARTIAL_INFO).read_text())
    except (OSError, ValueError):
        return True  # no record (killed before writing it): the marker alone decides
    return isinstance(info, dict) and info.get("host") == socket.gethostname()


def clean_stale_partials(folder: Path) -> list[Path]:
    """Delete ``.NAME.partial-PID`` / ``.NAME.old-PID`` folders of data_synth whose process is dead.

    Only folders carrying data_synth's marker are touched (a killed run's
    leftovers); returns what was removed.
    """
    removed = []
    for name in listdir_names(Path(folder), "."):
        m = _STALE.match(name)
        if m is None or pid_alive(int(m["pid"])):
            continue
        p = Path(folder) / name
        if p.is_symlink() or not p.is_dir():
            continue
        if m["kind"] == "partial" and not _same_host(p):
            continue  # written by another machine sharing the folder: its pid means nothing here
        if owner_of(p) == OWNER or (m["kind"] == "old" and _is_legacy_dataset(p)):
            log.info("data_synth: removing %s, left by a killed run (process %s)", p, m["pid"])
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _json_default(o):
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _sequence_meta(sp: SequencePlan, stats: dict, cfg: SynthConfig) -> dict:
    xy = sp.track.xy
    path = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()) if len(xy) > 1 else 0.0
    pts, mov = np.asarray(stats["points"], float), np.asarray(stats["moving_points"], float)
    share = float(mov.sum() / pts.sum()) if pts.sum() > 0 else 0.0
    per_frame = mov / np.maximum(pts, 1)
    return {
        "frames": len(sp.track),
        "appearance": sp.appearance.__dict__.copy(),
        "route_length_m": round(sp.route.length, 3),
        "path_length_m": round(path, 3),
        "dynamic_ratio_requested": cfg.dynamic_ratio,
        "dynamic_share_measured": round(share, 6),
        "dynamic_share_per_frame_quartiles": [round(float(q), 6) for q in
                                              (np.percentile(per_frame, [25, 50, 75]) if len(per_frame) else [0, 0, 0])],
        "moving_pixel_share": round(float(np.mean(stats["moving_pixel_share"])) if stats["moving_pixel_share"] else 0.0, 6),
        # the paper's dynamic share: pixels of pedestrians, riders and cars, parked cars included
        "paper_dynamic_pixel_share": round(float(np.mean(stats["paper_dynamic_pixel_share"]))
                                           if stats.get("paper_dynamic_pixel_share") else 0.0, 6),
        "frame_rate": round(cfg.rate, 6),
        "traffic_intensity": round(sp.intensity, 6),
        "agents": {"moving": 0 if sp.agents is None else len(sp.agents)},
        "semi_static_events": sp.events,
        "points_per_scan_mean": round(float(pts.mean()) if len(pts) else 0.0, 1),
    }
