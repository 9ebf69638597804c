"""The one result cache: keys from the files really read, the conf, the seeds and the code; checked entries.

Every result the project keeps between runs or calls goes through this
module: experiment results (:func:`cached`, JSON), arrays (:func:`cached_arrays`,
e.g. a dataset's features), per-process memos (:func:`memo`) and folders an
experiment writes (:func:`entry_dir`). One :func:`key` names them all; it hashes

- the **inputs**: each path resolved, and its content: every file under it
  by relative path, size and SHA-256 (:func:`fingerprint`). Size and
  modification time are not enough: a folder swapped for another with the
  same names and sizes, or a file restored with its old time stamp, is new
  content;
- **every field of the conf** (dataclasses, tuples, paths, numbers), which
  holds the seeds; ``extra`` holds anything else the result depends on (a
  seed given outside the conf, another experiment's conf);
- the **code**: :func:`code_fingerprint` (every ``.py`` of ``dynlcd`` and
  ``data_synth``), so a change to the library never serves a stale result;
- the **thread policy** computations run with (:mod:`dynlcd._threads`).

Hashing a big folder again on every call would dominate: a file's SHA-256 is
remembered by its identity on disk (device, inode, size, modification and
change time in nanoseconds) in a small SQLite table (``digests.sqlite`` in
``~/.cache/dynlcd``, or ``$DYNLCD_DIGEST_CACHE``; ``off`` keeps it in memory only).
Any write to a file changes its change time, which no tool can set back, and
a swapped file has another inode; a digest is not remembered while its file
is younger than two seconds (a file can change again within the time
stamps' resolution: git's "racy" rule).

An entry carries the SHA-256 of its payload, written after the payload;
a truncated, edited or half-written entry is logged, recomputed and replaced,
never served. Writes are atomic (a fresh temporary name in the target
folder, then ``os.replace``; :mod:`dynlcd._io`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
import math
import os
import sqlite3
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CACHE_ENV", "DIGEST_ENV", "Key", "cache_root", "code_fingerprint", "file_sha256", "fingerprint",
           "key", "cached", "cached_arrays", "cached_file", "memo", "clear_memo", "entry_dir", "plain"]

log = logging.getLogger(__name__)

#: Environment variable naming the results' cache folder (default ``~/.cache/dynlcd/experiments``).
CACHE_ENV = "DYNLCD_EXPERIMENT_CACHE"
#: Environment variable naming the file-digest table (``off``: in memory only).
DIGEST_ENV = "DYNLCD_DIGEST_CACHE"
#: Version of the key recipe and the entry layout; entries of another version are not read.
FORMAT = "dynlcd-cache/2"

_RACY_NS = 2_000_000_000  # a file younger than this is hashed again next time


# ------------------------------------------------------------------ plain values


def plain(x: Any) -> Any:
    """JSON-ready copy of dataclasses, paths, numpy scalars/arrays and containers.

    Non-finite floats become the strings ``"nan"``, ``"inf"``, ``"-inf"``
    (JSON has no such numbers).
    """
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, Mapping):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, np.generic):
        return plain(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)
    return x


def _dumps(x: Any) -> str:
    return json.dumps(x, sort_keys=True, separators=(",", ":"), allow_nan=False)


# ------------------------------------------------------------------ where


def cache_root(cache_dir: str | os.PathLike | None = None) -> Path:
    """``cache_dir``, else ``$DYNLCD_EXPERIMENT_CACHE``, else ``~/.cache/dynlcd/experiments``."""
    if cache_dir is not None:
        return Path(cache_dir).expanduser()
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "dynlcd" / "experiments"


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 over the source of every module of the installed ``dynlcd`` and, beside it, ``data_synth``."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for pkg in ("dynlcd", "data_synth"):
        folder = root / pkg
        if not folder.is_dir():
            continue
        for p in sorted(folder.rglob("*.py")):
            h.update(p.relative_to(root).as_posix().encode())
            h.update(b"\0")
            h.update(p.read_bytes())
    return h.hexdigest()


# ------------------------------------------------------------------ file digests


class _DigestTable:
    """SHA-256 of files by their identity on disk, in memory and in a SQLite table shared by processes.

    The identity (device, inode, size, modification and change time) is the
    key, not the path: a folder renamed into place (a finished dataset) keeps
    its files' digests.
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.mem: dict[tuple, str] = {}
        self.db: sqlite3.Connection | None = None
        self.db_path: str | None = None
        self.pid = -1

    def _conn(self) -> sqlite3.Connection | None:
        where = os.environ.get(DIGEST_ENV, "")
        if where.lower() == "off":
            return None
        path = str(Path(where).expanduser() if where else Path.home() / ".cache" / "dynlcd" / "digests.sqlite")
        if self.db is not None and self.pid == os.getpid() and self.db_path == path:
            return self.db
        self.db, self.db_path, self.pid = None, path, os.getpid()  # a forked child opens its own
        try:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            db = sqlite3.connect(path, timeout=30, check_same_thread=False, isolation_level=None)
            db.execute("CREATE TABLE IF NOT EXISTS file_digests (ident TEXT PRIMARY KEY, sha256 TEXT NOT NULL, "
                       "path TEXT)")
            self.db = db
        except sqlite3.Error as e:
            log.warning("file digests: cannot use %s (%s); digests are kept in memory only", path, e)
        return self.db

    def get(self, ident: tuple) -> str | None:
        with self.lock:
            hit = self.mem.get(ident)
            if hit is not None:
                return hit
            db = self._conn()
            if db is None:
                return None
            try:
                row = db.execute("SELECT sha256 FROM file_digests WHERE ident = ?", (_dumps(list(ident)),)).fetchone()
            except sqlite3.Error as e:
                log.debug("file digests: lookup failed (%s)", e)
                return None
            if row is not None:
                self.mem[ident] = row[0]
                return row[0]
            return None

    def put(self, ident: tuple, sha: str, path: str) -> None:
        with self.lock:
            self.mem[ident] = sha
            db = self._conn()
            if db is None:
                return
            try:
                db.execute("INSERT OR REPLACE INTO file_digests VALUES (?, ?, ?)", (_dumps(list(ident)), sha, path))
            except sqlite3.Error as e:
                log.debug("file digests: store failed (%s)", e)


_DIGESTS = _DigestTable()


def _ident(st: os.stat_result) -> tuple:
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of a file's bytes, remembered by the file's identity on disk (see the module notes).

    Raises
    ------
    FileNotFoundError, IsADirectoryError
        ``path`` is not a file.
    """
    p = Path(path).resolve()
    st = p.stat()
    if not p.is_file():
        raise IsADirectoryError(f"{p}: expected a file")
    ident = _ident(st)
    hit = _DIGESTS.get(ident)
    if hit is not None:
        return hit
    h = hashlib.sha256()
    with open(p, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    sha = h.hexdigest()
    after = p.stat()
    young = time.time_ns() - max(after.st_mtime_ns, after.st_ctime_ns) < _RACY_NS
    if _ident(after) == ident and not young:
        _DIGESTS.put(ident, sha, str(p))
    return sha


def _files(root: Path) -> list[Path]:
    """Every regular file under ``root`` (symbolic links followed, each real folder once), sorted."""
    out: list[Path] = []
    seen: set[str] = set()
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        real = os.path.realpath(dirpath)
        if real in seen:
            dirnames[:] = []
            continue
        seen.add(real)
        dirnames.sort()
        for f in filenames:
            p = Path(dirpath) / f
            if p.is_file():
                out.append(p)
    return sorted(out, key=lambda q: q.relative_to(root).as_posix())


def fingerprint(path: str | os.PathLike | None) -> dict:
    """What a key records of one input: its resolved path and a digest of its content.

    Parameters
    ----------
    path : path or None
        A file or a folder (every file under it, at any depth). ``None``
        stands for an input that is not there (e.g. no real-data folder
        was found), and a path that does not exist is recorded as missing:
        a result computed without the data differs from one with it.

    Returns
    -------
    dict
        ``path`` (resolved, or None), ``kind`` ("file", "folder", "missing"
        or "none"), ``files`` and ``bytes`` (counts), ``sha256`` (of the
        file; for a folder, of every file's relative path, size and SHA-256).
    """
    if path is None:
        return {"path": None, "kind": "none", "files": 0, "bytes": 0, "sha256": None}
    p = Path(path).expanduser().resolve()
    if p.is_file():
        return {"path": str(p), "kind": "file", "files": 1, "bytes": p.stat().st_size, "sha256": file_sha256(p)}
    if not p.is_dir():
        return {"path": str(p), "kind": "missing", "files": 0, "bytes": 0, "sha256": None}
    h = hashlib.sha256()
    n = size = 0
    t0 = time.perf_counter()
    for f in _files(p):
        s = f.stat().st_size
        h.update(f"{f.relative_to(p).as_posix()}\0{s}\0{file_sha256(f)}\n".encode())
        n, size = n + 1, size + s
    if time.perf_counter() - t0 > 5:
        log.info("fingerprinted %s: %d files, %.1f MB", p, n, size / 1e6)
    return {"path": str(p), "kind": "folder", "files": n, "bytes": size, "sha256": h.hexdigest()}


# ------------------------------------------------------------------ keys


@dataclasses.dataclass(frozen=True)
class Key:
    """A cache key: the entry's name, its digest, and what went into it.

    Attributes
    ----------
    name : str
        The entry family (a sub-folder of the cache root).
    digest : str
        24 hex digits of SHA-256 over ``record``.
    record : dict
        The recipe, stored in every entry: ``format``, ``name``, ``conf``
        (every field), ``inputs`` (:func:`fingerprint` of each), ``extra``,
        ``code`` (:func:`code_fingerprint`) and ``threads`` (the policy).
    """

    name: str
    digest: str
    record: dict


def _check_name(name: str) -> None:
    """An entry family is one plain folder name under the cache root (nothing that climbs out or hides)."""
    if (not isinstance(name, str) or not name or "/" in name or "\\" in name or "\0" in name
            or name.startswith(".")):
        raise ValueError(f"experiment cache: name: expected a plain folder name (no '/', '\\', NUL or leading "
                         f"'.'), got {name!r}")


def key(name: str, conf: Any, *, inputs: Iterable[str | os.PathLike | None], extra: Sequence[Any] = (),
        code: str | None = None) -> Key:
    """The key of a result.

    Parameters
    ----------
    name : str
        The entry family (e.g. the experiment's name).
    conf : dataclass instance or JSON-ready value
        Every field is hashed (seeds included).
    inputs : iterable of path or None
        Every file or folder the result reads, as the computation will
        resolve it (a conf's ``data_root=None`` resolved through
        :func:`dynlcd.paths.data_root`, not None). Required: pass ``()``
        for a result that reads no files.
    extra : sequence
        Anything else the result depends on.
    code : str, optional
        Code fingerprint (default :func:`code_fingerprint`).
    """
    from dynlcd._threads import current

    _check_name(name)
    if isinstance(inputs, (str, os.PathLike)):
        raise TypeError("inputs: expected a sequence of paths, got a single path (wrap it in a list)")
    record = {"format": FORMAT, "name": name, "conf": plain(conf), "inputs": [fingerprint(p) for p in inputs],
              "extra": plain(list(extra)), "code": code or code_fingerprint(),
              "threads": current().to_dict()}
    return Key(name, hashlib.sha256(_dumps(record).encode()).hexdigest()[:24], record)


def entry_dir(k: Key, cache_dir: str | os.PathLike | None = None) -> Path:
    """The folder of key ``k`` under the cache root (``<root>/<name>/<digest>``), for outputs written as files.

    Raises
    ------
    NotADirectoryError
        A symlink or a file sits where the cache's folders go (checked before any work).
    """
    root = cache_root(cache_dir)
    folder = root / k.name / k.digest
    _check_entry(folder / ".entry.json", k.name, root)
    return folder


# ------------------------------------------------------------------ entries


def _write_atomic(path: Path, data: bytes) -> None:
    from dynlcd._io import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, data)


def _no_links_below(root: Path, path: Path) -> None:
    """Refuse a symlink between the cache root and ``path``'s folder: an entry is never written through a link.

    The root itself may be a link (a cache kept on another disk); the folders the cache makes under it are
    its own, so a link there was planted, and writing through it would reach a folder the cache did not make.
    """
    try:
        parts = path.parent.relative_to(root).parts
    except ValueError:
        return
    p = root
    for part in parts:
        p = p / part
        if p.is_symlink():
            raise NotADirectoryError(f"experiment cache: {p} is a symlink inside the cache folder {root}; entries "
                                     "are never written or read through a link (remove it, or set "
                                     "$DYNLCD_EXPERIMENT_CACHE to another folder)")


def _check_entry(path: Path, name: str, root: Path | None = None) -> None:
    """Refuse, before any work, an entry that could not be stored: a file where a folder goes, an unwritable
    folder, a symlinked folder under the cache root, or a folder where the entry goes (a result that cannot be
    stored is not computed)."""
    folder = path.parent
    hint = "set $DYNLCD_EXPERIMENT_CACHE to a folder (or pass use_cache=False)"
    if root is not None:
        _no_links_below(root, path)
    for p in (folder, *folder.parents):
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                raise NotADirectoryError(f"experiment cache: {p} is a file, so results cannot be stored in {folder}; "
                                         f"{hint}")
            if not os.access(p, os.W_OK | os.X_OK):
                raise PermissionError(f"experiment cache: {p} is not writable, so results cannot be stored; {hint}")
            break
    if path.is_dir() and not path.is_symlink():
        raise IsADirectoryError(f"experiment cache: {path} is a folder, not a cached result; remove it or {hint}")


def _read_json_entry(path: Path, k: Key) -> tuple[bool, Any]:
    """``(True, result)`` for an intact entry of ``k``, else ``(False, None)`` (a damaged one is logged).

    An entry that is a symlink is never read through (it is replaced by the entry written next).
    """
    if path.is_symlink():
        log.warning("%s: cache entry %s is a symlink; not followed, recomputed", k.name, path)
        return False, None
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return False, None
    except OSError as e:
        log.warning("%s: cannot read cache entry %s (%s); recomputing", k.name, path, e)
        return False, None
    try:
        entry = json.loads(raw)
        body = entry["result"]
        ok = (entry.get("format") == FORMAT and entry.get("key") == k.digest
              and hashlib.sha256(_dumps(body).encode()).hexdigest() == entry.get("sha256"))
    except (ValueError, KeyError, TypeError) as e:
        log.warning("%s: damaged cache entry %s (%s); recomputing", k.name, path, e)
        return False, None
    if not ok:
        log.warning("%s: cache entry %s fails its checksum (edited or from another layout); recomputing",
                    k.name, path)
        return False, None
    return True, body


def _json_entry(k: Key, result: Any) -> bytes:
    body = _dumps(result)
    head = {"format": FORMAT, "key": k.digest, "sha256": hashlib.sha256(body.encode()).hexdigest(),
            "recipe": k.record}
    return (_dumps(head)[:-1] + ',"result":' + body + "}").encode()


def _compute(compute: Callable[[], Any]) -> Any:
    from dynlcd._threads import policy

    with policy():
        return compute()


def cached(name: str, conf: Any, compute: Callable[[], Any], *, inputs: Iterable[str | os.PathLike | None],
           extra: Sequence[Any] = (), cache_dir: str | os.PathLike | None = None, use_cache: bool = True) -> Any:
    """``compute()``'s JSON-ready result, read from or written to ``<root>/<name>/<digest>.json``.

    Parameters
    ----------
    name : str
        The experiment's name (the cache sub-folder).
    conf : dataclass instance
        Every field is part of the key.
    compute : callable
        Returns the result: dicts, lists, strings and numbers (numpy scalars
        and arrays are converted, non-finite floats become strings). It runs
        under the thread policy (:mod:`dynlcd._threads`).
    inputs : iterable of path or None
        Every file or folder the result reads, resolved (see :func:`key`).
    extra : sequence
        Further inputs of the result (a seed outside the conf, another conf).
    cache_dir : path, optional
        See :func:`cache_root`.
    use_cache : bool
        ``False`` always computes and writes nothing.

    Returns
    -------
    The result as JSON gives it back (the same value whether it was just
    computed or read).
    """
    if not use_cache:
        return plain(_compute(compute))
    k = key(name, conf, inputs=inputs, extra=extra)
    root = cache_root(cache_dir)
    path = root / name / f"{k.digest}.json"
    _check_entry(path, name, root)
    ok, out = _read_json_entry(path, k)
    if ok:
        log.info("%s: cached result %s", name, path)
        return out
    result = json.loads(_dumps(plain(_compute(compute))))
    _write_atomic(path, _json_entry(k, result))
    return result


def cached_arrays(name: str, conf: Any, compute: Callable[[], Mapping[str, np.ndarray]], *,
                  inputs: Iterable[str | os.PathLike | None], extra: Sequence[Any] = (),
                  cache_dir: str | os.PathLike | None = None, use_cache: bool = True) -> dict[str, np.ndarray]:
    """Named numeric arrays, read from or written to ``<root>/<name>/<digest>.npz``.

    The ``.npz`` is written first; then ``<digest>.json`` with its SHA-256
    and the key's recipe. An ``.npz`` without its record, or whose bytes
    differ from it, is recomputed. Arrays are read with
    ``allow_pickle=False`` (numbers, booleans and fixed-width strings).

    Parameters are those of :func:`cached`; ``compute`` returns a mapping of
    names to arrays.
    """
    if not use_cache:
        return {n: np.asarray(a) for n, a in _compute(compute).items()}
    k = key(name, conf, inputs=inputs, extra=extra)
    root = cache_root(cache_dir)
    folder = root / name
    npz, rec = folder / f"{k.digest}.npz", folder / f"{k.digest}.json"
    _check_entry(npz, name, root)
    _check_entry(rec, name, root)
    ok, meta = _read_json_entry(rec, k)
    if ok and npz.is_file() and not npz.is_symlink():
        if file_sha256(npz) == meta.get("npz_sha256"):
            try:
                with np.load(npz, allow_pickle=False) as z:
                    return {n: z[n] for n in z.files}
            except (OSError, ValueError) as e:
                log.warning("%s: unreadable arrays %s (%s); recomputing", name, npz, e)
        else:
            log.warning("%s: %s differs from its record (edited or truncated); recomputing", name, npz)
    arrays = {n: np.asarray(a) for n, a in _compute(compute).items()}
    for n, a in arrays.items():
        if a.dtype.kind not in "biufcSU":
            raise TypeError(f"{name}: array {n!r} has dtype {a.dtype}; expected numbers, booleans or strings")
    import io

    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]  # the stub reads the mapping as allow_pickle=
    data = buf.getvalue()
    _write_atomic(npz, data)
    _write_atomic(rec, _json_entry(k, {"npz_sha256": hashlib.sha256(data).hexdigest(),
                                       "arrays": {n: [str(a.dtype), list(a.shape)] for n, a in arrays.items()}}))
    return arrays


def cached_file(name: str, conf: Any, write: Callable[[Path], Any], filename: str, *,
                inputs: Iterable[str | os.PathLike | None], extra: Sequence[Any] = (),
                cache_dir: str | os.PathLike | None = None) -> Path:
    """A file made by ``write(path)``, kept at ``<root>/<name>/<digest>/<filename>`` (for tools that read a path).

    ``write`` fills a fresh temporary file; it is renamed into place, then
    ``.entry.json`` records its SHA-256. A file without its record, or whose
    bytes differ from it, is written again.
    """
    from dynlcd._io import atomic_write_path

    k = key(name, conf, inputs=inputs, extra=extra)
    folder = entry_dir(k, cache_dir)
    path, rec = folder / filename, folder / ".entry.json"
    _check_entry(rec, name, cache_root(cache_dir))
    _check_entry(path, name)
    ok, meta = _read_json_entry(rec, k)
    if ok and path.is_file() and not path.is_symlink() and file_sha256(path) == meta.get("sha256") and meta.get("file") == filename:
        return path
    if ok or path.exists():
        log.warning("%s: %s differs from its record or has none; writing it again", name, path)
    folder.mkdir(parents=True, exist_ok=True)
    with _threads_policy():
        atomic_write_path(path, write)
    _write_atomic(rec, _json_entry(k, {"file": filename, "sha256": file_sha256(path)}))
    return path


def _threads_policy():
    from dynlcd._threads import policy

    return policy()


# ------------------------------------------------------------------ per-process memos


_MEMO: OrderedDict[tuple[str, str], Any] = OrderedDict()
_MEMO_LOCK = threading.Lock()


def memo(name: str, conf: Any, compute: Callable[[], Any], *, inputs: Iterable[str | os.PathLike | None],
         extra: Sequence[Any] = (), maxsize: int = 4) -> Any:
    """``compute()`` once per process and key (the same key as :func:`cached`'s), the last ``maxsize`` kept.

    For data loaded by many calls of one process (a sweep's points reading
    one dataset): the inputs are fingerprinted on every call, so a folder
    swapped between two calls is loaded again, never served from memory.
    The value is shared: callers must not change it.
    """
    k = key(name, conf, inputs=inputs, extra=extra)
    mk = (name, k.digest)
    with _MEMO_LOCK:
        if mk in _MEMO:
            _MEMO.move_to_end(mk)
            return _MEMO[mk]
    value = _compute(compute)
    with _MEMO_LOCK:
        _MEMO[mk] = value
        mine = [m for m in _MEMO if m[0] == name]
        for old in mine[: max(0, len(mine) - maxsize)]:
            del _MEMO[old]
    return value


def clear_memo(name: str | None = None) -> None:
    """Forget the memos of ``name`` (default: all)."""
    with _MEMO_LOCK:
        for m in [m for m in _MEMO if name is None or m[0] == name]:
            del _MEMO[m]
