"""Run folders: what ``dynlcd run`` writes and ``dynlcd eval`` reads.

A run folder holds the candidates (NPZ + CSV), the verified closures (CSV,
g2o, TUM-style), the metrics, ``run.json`` (the settings, the data it ran on
with its root resolved, the thread policy) and ``SHA256SUMS``, written last:
the SHA-256 of every other file, ``run.json`` included (``sha256sum -c
SHA256SUMS`` checks it too). :func:`~dynlcd.runs.read_run` refuses a folder
without it, with a file missing or changed (editing ``run.json``'s radius
included), or written by an older layout, in one line naming the file.
"""

from __future__ import annotations

import csv
import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from dynlcd.pipeline import PipelineConfig, RunResult

__all__ = ["RUN_FILES", "RUN_MANIFEST", "RUN_LAYOUT", "RUN_OWNER", "RunFolderError", "is_run_folder", "write_run", "read_run", "check_run_contents",
           "to_jsonable"]


#: Data files of a complete run folder (with ``run.json``, listed in :data:`RUN_MANIFEST`).
RUN_FILES = ("candidates.npz", "candidates.csv", "closures.csv", "closures.g2o", "closures_tum.txt", "metrics.json")
#: The manifest, written last: ``<sha256>  <name>`` per line for every file of the folder, ``run.json`` included.
RUN_MANIFEST = "SHA256SUMS"
#: Layout of the folder (``run.json``'s ``layout``); 1, the first, had the hashes inside ``run.json`` and none of it.
RUN_LAYOUT = 2


#: Owner name in the marker of a run folder (:mod:`dynlcd._io`).
RUN_OWNER = "dynlcd run"


def is_run_folder(folder: str | Path) -> bool:
    """A folder written by an older ``dynlcd run`` (holds its ``run.json``, from before the marker)."""
    return (Path(folder) / "run.json").is_file()


class RunFolderError(ValueError):
    """A run folder is incomplete, corrupted or from another configuration."""


def _atomic_write(path: Path, write: Callable[[Path], object]) -> None:
    """``write(tmp)`` to a fresh temporary name in ``path``'s folder, then rename it to ``path``."""
    from dynlcd._io import atomic_write_path

    atomic_write_path(path, write)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return 0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2))


def write_run(out: str | Path, result: RunResult, config: PipelineConfig, *, metrics: dict,
              positions: np.ndarray, meta: dict[str, Any], frame_ids: np.ndarray | None = None) -> Path:
    """Write a run folder: candidates (NPZ + CSV), closures (CSV, g2o, TUM-style), metrics, ``run.json``.

    :data:`RUN_MANIFEST` is written last and lists every file with its
    SHA-256, ``run.json`` included, so a folder without it (or with a file
    that changed) is refused. ``meta["root"]`` is stored resolved;
    ``run.json`` records the thread policy (:func:`dynlcd._threads.describe`).

    Parameters
    ----------
    out : path
    result : RunResult
    config : PipelineConfig
    metrics : dict
    positions : ndarray, shape (F, 2|3)
        Ground-truth positions (m) used for the truth, kept so ``eval`` needs no dataset.
    meta : dict
        Dataset, root, sequence, convention ...
    frame_ids : ndarray, shape (F,), int, optional
        Raw frame numbers when they have gaps (KITTI-360); kept so ``eval``
        counts the frame gap of the truth the same way.
    """
    from dynlcd._io import check_output_dir, mark_owned

    out = Path(out)
    # the folder is refused unless it is new, empty or a run folder; it is marked before its first
    # file, so an interrupted write leaves a folder the next run recognises as its own
    check_output_dir(out, RUN_OWNER, what="out", replace=False, legacy=is_run_folder)
    out.mkdir(parents=True, exist_ok=True)
    mark_owned(out, RUN_OWNER)
    for name in (RUN_MANIFEST, "run.json"):
        stale = out / name
        if stale.exists():
            stale.unlink()  # an interrupted rewrite must not look complete
    c = result.candidates

    def npz(tmp):
        arrays: dict[str, np.ndarray] = dict(
            queries=c.queries, indices=c.indices, similarity=c.scores, ranked=result.ranked, tiers=result.tiers,
            translation=result.translation, inliers=result.inliers, best=result.best, score=result.score,
            positions=np.asarray(positions, float))
        if frame_ids is not None:
            arrays["frame_ids"] = np.asarray(frame_ids, np.int64)
        with open(tmp, "wb") as fh:
            np.savez(fh, allow_pickle=False, **arrays)

    _atomic_write(out / "candidates.npz", npz)

    def cand_csv(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["query", "rank", "candidate", "tier", "translation_m", "inliers", "best", "score"])
            for r, q in enumerate(c.queries):
                for k in range(result.ranked.shape[1]):
                    if result.ranked[r, k] < 0:
                        continue
                    w.writerow([int(q), k, int(result.ranked[r, k]), int(result.tiers[r, k]),
                                f"{result.translation[r, k]:.4f}", int(result.inliers[r, k]),
                                int(result.best[r]), f"{result.score[r]:.6f}"])

    _atomic_write(out / "candidates.csv", cand_csv)

    def clo_csv(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["query", "match", "dx_m", "dy_m", "dyaw_rad", "inliers", "score"])
            for e in result.closures:
                w.writerow([e["query"], e["match"], f"{e['dx']:.4f}", f"{e['dy']:.4f}", f"{e['dyaw']:.6f}",
                            e["inliers"], f"{e['score']:.6f}"])

    _atomic_write(out / "closures.csv", clo_csv)

    def g2o(tmp):
        # EDGE_SE2 from the match to the query frame; information from the inlier count
        with open(tmp, "w") as fh:
            fh.write("# loop edges: EDGE_SE2 match query dx dy dyaw I11 I12 I13 I22 I23 I33 (query LiDAR frame -> match)\n")
            for e in result.closures:
                info = float(e["inliers"])
                fh.write(f"EDGE_SE2 {e['match']} {e['query']} {e['dx']:.6f} {e['dy']:.6f} {e['dyaw']:.6f} "
                         f"{info:.1f} 0 0 {info:.1f} 0 {info * 10:.1f}\n")

    _atomic_write(out / "closures.g2o", g2o)

    def tum(tmp):
        with open(tmp, "w") as fh:
            fh.write("# query match tx ty tz qx qy qz qw  (TUM pose fields; relative pose query -> match)\n")
            for e in result.closures:
                qx, qy, qz, qw = _yaw_quat(e["dyaw"])
                fh.write(f"{e['query']} {e['match']} {e['dx']:.6f} {e['dy']:.6f} 0.0 {qx:.6f} {qy:.6f} {qz:.6f} {qw:.6f}\n")

    _atomic_write(out / "closures_tum.txt", tum)
    _atomic_write(out / "metrics.json", lambda tmp: tmp.write_text(json.dumps(to_jsonable(metrics), indent=2)))
    from dynlcd import _threads
    from dynlcd._version import __version__

    meta = dict(meta)
    if meta.get("root") is not None:  # a relative root would name another folder when read from elsewhere
        meta["root"] = str(Path(meta["root"]).expanduser().resolve())
    with _threads.policy():  # the policy the run computed with (the active one, else the default)
        threads = _threads.describe(_threads.current())
    record = dict(status="complete", layout=RUN_LAYOUT, config=config.to_dict(), meta=to_jsonable(meta),
                  version=__version__, n_queries=int(len(c)), threads=threads, stage_seconds=result.stage_seconds)
    _atomic_write(out / "run.json", lambda tmp: tmp.write_text(json.dumps(to_jsonable(record), indent=2)))
    _seal(out)
    return out


def _seal(out: Path) -> None:
    """Write :data:`RUN_MANIFEST` (last): the SHA-256 of every file of the run, ``run.json`` included."""
    lines = "".join(f"{_sha256(out / name)}  {name}\n" for name in (*RUN_FILES, "run.json"))
    _atomic_write(out / RUN_MANIFEST, lambda tmp: tmp.write_text(lines))


def _read_manifest(d: Path) -> dict[str, str]:
    """``{name: sha256}`` of a run folder's manifest; refused in one line when it is missing or malformed."""
    m = d / RUN_MANIFEST
    rj = d / "run.json"
    if not m.is_file():
        if rj.is_file():
            try:
                old = json.loads(rj.read_text())
            except (OSError, ValueError):
                old = None
            if isinstance(old, dict) and "files" in old and "layout" not in old:
                raise RunFolderError(f"{rj}: written by an older dynlcd run (layout 1: run.json is not covered by "
                                     f"a checksum); run dynlcd run again to rewrite the folder")
        raise RunFolderError(f"{d}: incomplete run (no {RUN_MANIFEST}; the run did not finish)")
    want: dict[str, str] = {}
    for n, line in enumerate(m.read_text().splitlines(), 1):
        parts = line.split("  ", 1)
        if len(parts) != 2 or len(parts[0]) != 64 or parts[1] in want:
            raise RunFolderError(f"{m}: line {n}: expected '<sha256>  <file name>' once per file, got {line[:80]!r}")
        want[parts[1]] = parts[0]
    expected = {*RUN_FILES, "run.json"}
    if set(want) != expected:
        raise RunFolderError(f"{m}: lists {sorted(want)}; expected {sorted(expected)}")
    return want


def to_jsonable(x):
    """A JSON-ready copy: numpy scalars and arrays to Python numbers and lists, non-finite floats to ``None``, paths to str."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, Path):
        return str(x)
    return x


def read_run(run_dir: str | Path, *, config: str | None = None) -> tuple[dict, dict]:
    """Check a run folder and load it.

    Parameters
    ----------
    run_dir : path
    config : str, optional
        Expected preset name; a run from another config is refused. The
        stored settings must also equal the current preset of that name.

    Returns
    -------
    record : dict
        ``run.json``.
    arrays : dict of ndarray
        ``candidates.npz``.

    Raises
    ------
    RunFolderError
        With the reason, in one line naming the file: missing ``run.json`` or
        :data:`RUN_MANIFEST` (incomplete run), a missing or changed file
        (``run.json`` included), a folder of an older layout, or a config
        mismatch.
    """
    d = Path(run_dir)
    if not d.is_dir():
        raise RunFolderError(f"{d}: not a folder")
    rj = d / "run.json"
    if not rj.is_file():
        raise RunFolderError(f"{d}: incomplete run (no run.json; the run did not finish)")
    want = _read_manifest(d)
    for name in (*RUN_FILES, "run.json"):
        p = d / name
        if not p.is_file():
            raise RunFolderError(f"{d}: incomplete run ({name} is missing)")
        if _sha256(p) != want[name]:
            raise RunFolderError(f"{p}: changed since the run wrote it (SHA-256 differs from {RUN_MANIFEST})")
    try:
        record = json.loads(rj.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise RunFolderError(f"{rj}: not UTF-8 text (byte {exc.start}); expected the JSON dynlcd run writes") from None
    except json.JSONDecodeError as exc:
        raise RunFolderError(f"{rj}: not valid JSON ({exc})") from exc
    if not isinstance(record, dict):
        raise RunFolderError(f"{rj}: expected a JSON object, got {type(record).__name__}")
    if record.get("status") != "complete":
        raise RunFolderError(f"{rj}: status is {record.get('status')!r}, not 'complete'")
    if record.get("layout") != RUN_LAYOUT:
        raise RunFolderError(f"{rj}: layout {record.get('layout')!r}; this dynlcd reads layout {RUN_LAYOUT} "
                             "(run dynlcd run again)")
    name = record.get("config", {}).get("name")
    if config is not None:
        from dynlcd.pipeline.config import PIPELINE_PRESETS

        if name != config:
            raise RunFolderError(f"{d}: run used config {name!r}, not {config!r}")
        if config in PIPELINE_PRESETS and PIPELINE_PRESETS[config].to_dict() != record["config"]:
            raise RunFolderError(f"{d}: run's {config!r} settings differ from the current preset {config!r}")
    with np.load(d / "candidates.npz") as z:
        arrays = {k: z[k] for k in z.files}
    check_run_contents(d, record, arrays)
    return record, arrays


#: Arrays of ``candidates.npz`` and their (row, column) layout: "Q" per query, "F" per frame.
_ARRAYS = {"queries": ("Q",), "indices": ("Q", "K"), "similarity": ("Q", "K"), "ranked": ("Q", "V"),
           "tiers": ("Q", "V"), "translation": ("Q", "V"), "inliers": ("Q", "V"), "best": ("Q",), "score": ("Q",)}
def check_run_contents(run_dir: str | Path, record: dict, arrays: dict) -> None:
    """Refuse a run folder whose ``run.json`` or ``candidates.npz`` is not what ``dynlcd run`` writes.

    The one check of a run folder's contents (after the hashes): ``meta``
    with its ground-truth convention (a radius > 0, a frame gap >= 0), the
    arrays with their shapes and dtypes, positions finite and within
    ``MAX_POSITION_M``, and every frame index (queries, candidates,
    re-ranked and best candidates) inside the run's frames. Each error is
    one line naming the file and the entry.

    Raises
    ------
    RunFolderError
    """
    from dynlcd.groundtruth import MAX_POSITION_M

    d = Path(run_dir)
    rj, npz = d / "run.json", d / "candidates.npz"
    meta = record.get("meta")
    if not isinstance(meta, dict):
        raise RunFolderError(f"{rj}: no 'meta' object (dataset, frames and the ground-truth convention); "
                             "expected a run.json written by dynlcd run")
    conv = meta.get("convention")
    if not isinstance(conv, dict):
        raise RunFolderError(f"{rj}: meta.convention missing (needed to rebuild the ground truth)")
    for key, zero_ok in (("radius", False), ("min_gap", True)):
        v = conv.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0 or (v == 0 and not zero_ok):
            raise RunFolderError(f"{rj}: meta.convention.{key} is {v!r}; expected a number {'>=' if zero_ok else '>'} 0")
    if not isinstance(conv.get("causal", True), bool):
        raise RunFolderError(f"{rj}: meta.convention.causal is {conv.get('causal')!r}; expected true or false")
    for key in ("dataset", "root", "sequence"):
        if key in meta and not isinstance(meta[key], str):
            raise RunFolderError(f"{rj}: meta.{key} is {meta[key]!r}; expected a string")
    top_k = meta.get("top_k", 100)
    if isinstance(top_k, bool) or not isinstance(top_k, int) or top_k < 1:
        raise RunFolderError(f"{rj}: meta.top_k is {top_k!r}; expected an integer >= 1")
    if not isinstance(record.get("config"), dict) or not isinstance(record["config"].get("name"), str):
        raise RunFolderError(f"{rj}: no config name; expected the settings dynlcd run stores")
    sizes: dict[str, int] = {}
    for name, axes in {**_ARRAYS, "positions": ("F", "D")}.items():
        a = arrays.get(name)
        if a is None:
            raise RunFolderError(f"{npz}: no array {name!r} (an older or foreign run folder); run dynlcd run again")
        if a.ndim != len(axes):
            raise RunFolderError(f"{npz}: {name} has shape {a.shape}; expected {len(axes)}-D ({', '.join(axes)})")
        for ax, n in zip(axes, a.shape, strict=True):
            if sizes.setdefault(ax, n) != n:
                raise RunFolderError(f"{npz}: {name} has shape {a.shape}; expected {ax} = {sizes[ax]} like the other arrays")
        kind = "f" if name in ("similarity", "translation", "score", "positions") else "iu"
        if a.dtype.kind not in kind:
            raise RunFolderError(f"{npz}: {name} has dtype {a.dtype}; expected {'floats' if kind == 'f' else 'integers'}")
    pos = arrays["positions"]
    if pos.shape[1] not in (2, 3):
        raise RunFolderError(f"{npz}: positions has shape {pos.shape}; expected (F, 2) or (F, 3) metres")
    if not np.isfinite(pos).all() or (pos.size and np.abs(pos).max() > MAX_POSITION_M):
        bad = int(np.flatnonzero(~np.isfinite(pos).all(1) | (np.abs(np.nan_to_num(pos, nan=np.inf)) > MAX_POSITION_M).any(1))[0])
        raise RunFolderError(f"{npz}: positions[{bad}] = {pos[bad].tolist()}; expected finite metres within "
                             f"{MAX_POSITION_M:g}")
    n_frames = len(pos)
    frames = meta.get("frames")
    if frames is not None and not (isinstance(frames, list) and len(frames) == 2
                                   and all(isinstance(f, int) and not isinstance(f, bool) for f in frames)
                                   and 0 <= frames[0] and frames[1] - frames[0] == n_frames):
        raise RunFolderError(f"{rj}: meta.frames is {frames!r}; expected [start, stop] with stop - start = "
                             f"{n_frames} (the run's frames)")
    for name, low in (("queries", 0), ("indices", -1), ("ranked", -1), ("best", -1)):
        a = arrays[name]
        out = (a < low) | (a >= n_frames)
        if out.any():
            where = tuple(int(i) for i in np.argwhere(out)[0])
            raise RunFolderError(f"{npz}: {name}{list(where)} = {int(a[where])} is outside the run's {n_frames} frames "
                                 f"(expected {low} .. {n_frames - 1})")
    fid = arrays.get("frame_ids")
    if fid is not None and (fid.shape != (n_frames,) or fid.dtype.kind not in "iu" or np.any(np.diff(fid) <= 0)):
        raise RunFolderError(f"{npz}: frame_ids must be {n_frames} increasing integers, got shape {fid.shape}")
