"""What every experiment module shares: named confs, tidy tables, a result cache.

A result is cached under ``<cache_root>/<experiment>/<key>.json`` where the
key hashes the conf *and* :func:`code_fingerprint` (every ``.py`` file of the
installed ``dynlcd``), so a change to the library never serves a stale
result. Writes are atomic (a fresh temporary name in the target folder, then
``os.replace``).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import logging
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

__all__ = ["CACHE_ENV", "Table", "cache_root", "cached", "code_fingerprint", "conf_key", "grid", "resolve_conf", "sweep"]

log = logging.getLogger(__name__)

#: Environment variable naming the experiments' result cache folder.
CACHE_ENV = "DYNLCD_EXPERIMENT_CACHE"

C = TypeVar("C")


def resolve_conf(conf: C | str, confs: Mapping[str, C], **overrides) -> C:
    """A conf from a preset name or a conf object, with field overrides.

    Parameters
    ----------
    conf : dataclass instance or str
        A conf, or the name of one in ``confs``.
    confs : mapping
        The module's named presets.
    **overrides
        Fields to replace (``dataclasses.replace``).

    Raises
    ------
    ValueError
        ``conf`` names no preset, or an override names no field.
    """
    if isinstance(conf, str):
        if conf not in confs:
            raise ValueError(f"unknown conf {conf!r}; expected one of {sorted(confs)}")
        conf = confs[conf]
    if not dataclasses.is_dataclass(conf) or isinstance(conf, type):
        raise ValueError(f"conf: expected a preset name or a dataclass instance, got {type(conf).__name__}")
    if overrides:
        names = {f.name for f in dataclasses.fields(conf)}
        bad = sorted(set(overrides) - names)
        if bad:
            raise ValueError(f"unknown conf field(s) {bad}; expected some of {sorted(names)}")
        conf = dataclasses.replace(conf, **overrides)
    return conf


def _plain(x: Any) -> Any:
    """JSON-ready copy of dataclasses, paths, numpy scalars/arrays and containers."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, Mapping):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, np.generic):
        return _plain(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return repr(x)  # "nan", "inf": JSON has no such numbers
    return x


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 over the source of every module of the installed ``dynlcd``."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def conf_key(conf: Any, *extra: Any) -> str:
    """Hex key of a conf (and any extra inputs) plus the library's code."""
    blob = json.dumps([_plain(conf), _plain(list(extra)), code_fingerprint()], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def cache_root(cache_dir: str | os.PathLike | None = None) -> Path:
    """``cache_dir``, else ``$DYNLCD_EXPERIMENT_CACHE``, else ``~/.cache/dynlcd/experiments``."""
    if cache_dir is not None:
        return Path(cache_dir).expanduser()
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    return Path.home() / ".cache" / "dynlcd" / "experiments"


def _check_cache_entry(path: Path, experiment: str) -> None:
    """Refuse, before any work, a cache entry that could not be written: a file where the folder goes, a
    folder where the entry goes, an unwritable folder, or an experiment name that is not a plain name."""
    if not experiment or experiment.startswith(".") or any(c in experiment for c in "/\\\0"):
        raise ValueError(f"experiment: {experiment!r} is not a plain folder name")
    folder = path.parent
    hint = f"set ${CACHE_ENV} to a folder (or pass use_cache=False)"
    for p in (folder, *folder.parents):
        if p.exists():
            if not p.is_dir():
                raise NotADirectoryError(f"experiment cache: {p} is a file, so results cannot be stored in {folder}; "
                                         f"{hint}")
            if not os.access(p, os.W_OK | os.X_OK):
                raise PermissionError(f"experiment cache: {p} is not writable, so results cannot be stored; {hint}")
            break
    if path.is_dir() and not path.is_symlink():
        raise IsADirectoryError(f"experiment cache: {path} is a folder, not a cached result; remove it or {hint}")


def _write_json_atomic(path: Path, obj: Any) -> None:
    from dynlcd._io import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, json.dumps(obj, sort_keys=True))


def cached(experiment: str, conf: Any, compute: Callable[[], Any], *,
           cache_dir: str | os.PathLike | None = None, use_cache: bool = True,
           extra: Sequence[Any] = ()) -> Any:
    """``compute()``'s JSON-ready result, read from or written to the cache.

    Parameters
    ----------
    experiment : str
        The experiment's name (the cache sub-folder).
    conf : dataclass instance
        What the result depends on (with ``extra``), hashed by :func:`conf_key`.
    compute : callable
        Returns the result; it must be made of dicts, lists, strings and
        numbers (numpy scalars and arrays are converted).
    cache_dir : path, optional
        See :func:`cache_root`.
    use_cache : bool
        ``False`` always computes and writes nothing.
    extra : sequence
        Further inputs of the result (e.g. a data folder's path).
    """
    if not use_cache:
        return _plain(compute())
    path = cache_root(cache_dir) / experiment / f"{conf_key(conf, *extra)}.json"
    _check_cache_entry(path, experiment)  # before compute: a result that cannot be stored is not computed
    if path.is_symlink():
        log.warning("%s: cache entry %s is a symlink; not followed, recomputed", experiment, path)
    elif path.is_file():
        try:
            with open(path) as f:
                out = json.load(f)
            log.info("%s: cached result %s", experiment, path)
            return out
        except (OSError, json.JSONDecodeError) as e:  # a damaged entry is recomputed
            log.warning("%s: ignoring unreadable cache entry %s (%s)", experiment, path, e)
    out = _plain(compute())
    _write_json_atomic(path, out)
    return out


class Table(list):
    """A tidy table: a list of row dicts sharing column names.

    ``Table(rows)`` keeps the rows in order; :meth:`column` reads one column,
    :meth:`where` filters, and :meth:`to_markdown` renders a Markdown table
    for a notebook (``IPython.display.Markdown``).
    """

    def __init__(self, rows: Iterable[Mapping[str, Any]] = ()):
        super().__init__(dict(r) for r in rows)

    @property
    def columns(self) -> list[str]:
        """Column names in first-seen order."""
        seen: dict[str, None] = {}
        for r in self:
            for k in r:
                seen.setdefault(k, None)
        return list(seen)

    def column(self, name: str) -> list[Any]:
        """The values of one column (``KeyError`` names the column if absent)."""
        if self and name not in self.columns:
            raise KeyError(f"no column {name!r}; columns are {self.columns}")
        return [r.get(name) for r in self]

    def where(self, **equals) -> Table:
        """Rows whose columns equal the given values."""
        return Table(r for r in self if all(r.get(k) == v for k, v in equals.items()))

    def to_markdown(self, columns: Sequence[str] | None = None, *, digits: int = 3,
                    labels: Mapping[str, str] | None = None) -> str:
        """A Markdown table (floats to ``digits`` decimals; ``labels`` renames column headers)."""
        cols = list(columns) if columns is not None else self.columns
        names = [(labels or {}).get(c, c) for c in cols]

        def cell(v: Any) -> str:
            if isinstance(v, float):
                return f"{v:.{digits}f}" if math.isfinite(v) else str(v)
            return str(v).replace("|", "\\|").replace("\n", " ")

        lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(cell(r.get(c, "")) for c in cols) + " |" for r in self]
        return "\n".join(lines)


def grid(base: C, **axes: Iterable[Any]) -> list[C]:
    """Every combination of the given field values on top of ``base``.

    ``grid(conf, lam1=[0.1, 1], s=[5, 10])`` gives four confs, the last axis
    varying fastest.
    """
    import itertools

    names = list(axes)
    values = [list(v) for v in axes.values()]
    for n, v in zip(names, values, strict=True):
        if not v:
            raise ValueError(f"grid: axis {n!r} has no values")
    return [resolve_conf(base, {}, **dict(zip(names, combo, strict=True)))
            for combo in itertools.product(*values)]


def _rows_of(result: Any) -> list[dict]:
    if isinstance(result, Mapping):
        return [dict(result)]
    if isinstance(result, (list, tuple)) and all(isinstance(r, Mapping) for r in result):
        return [dict(r) for r in result]
    raise TypeError("sweep: main must return a row dict or a list of row dicts, "
                    f"got {type(result).__name__}")


def _varying(confs: Sequence[Any]) -> list[str]:
    if not confs or not dataclasses.is_dataclass(confs[0]):
        return []
    names = [f.name for f in dataclasses.fields(confs[0])]
    return [n for n in names if len({json.dumps(_plain(getattr(c, n)), sort_keys=True) for c in confs}) > 1]


def sweep(main: Callable[..., Any], confs: Sequence[Any], *, client=None, progress: bool = False,
          columns: Sequence[str] | None = None, **kwargs: Any) -> Table:
    """Run ``main(conf, **kwargs)`` for every conf and gather one tidy table.

    Each result's rows are prefixed with the conf fields that vary across
    ``confs`` (or the fields named in ``columns``). Every experiment's
    ``main`` caches its result by conf, so an interrupted sweep resumes where
    it stopped when run again.

    Parameters
    ----------
    main : callable
        An experiment module's ``main`` (module-level, so Dask can ship it).
    confs : sequence of confs
        E.g. from :func:`grid`.
    client : distributed.Client, optional
        Run the confs as Dask tasks (see :func:`dynlcd.parallel.client`);
        ``None`` runs them here, one after another.
    progress : bool
        A bar over finished confs.
    columns : sequence of str, optional
        Conf fields to prefix every row with; default the fields that vary.
    **kwargs
        Passed to every ``main`` call (``cache_dir``, data paths).
    """
    import functools as _ft

    from dynlcd.parallel import map_ordered

    confs = list(confs)
    varying = _varying(confs) if columns is None else list(columns)
    bad = sorted({n for n in varying for c in confs if not hasattr(c, n)})
    if bad:
        raise ValueError(f"columns: {bad} are not fields of the confs")
    results = map_ordered(_ft.partial(main, **kwargs), confs, client=client, progress=progress, desc="sweep")
    rows: list[dict] = []
    for conf, result in zip(confs, results, strict=True):
        tag = {n: _plain(getattr(conf, n)) for n in varying}
        rows.extend({**tag, **r} for r in _rows_of(result))
    return Table(rows)
