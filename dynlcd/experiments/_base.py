"""What every experiment module shares: named confs, tidy tables, and the result cache.

Results are cached by :func:`dynlcd.cache.cached` (re-exported here as
:func:`cached`): ``<cache_root>/<experiment>/<key>.json``, where the key
hashes the resolved input files (their content, not only their names), every
conf field, any ``extra`` inputs and the code (:func:`code_fingerprint`),
and every entry carries its checksum. See :mod:`dynlcd.cache`.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

from dynlcd._presets import Presets
from dynlcd.cache import CACHE_ENV, cache_root, cached, code_fingerprint
from dynlcd.cache import plain as _plain

__all__ = ["CACHE_ENV", "KITTI", "Table", "cache_root", "cached", "code_fingerprint", "data_inputs", "grid",
           "kitti_inputs", "resolve_conf", "sweep", "weights_inputs"]

log = logging.getLogger(__name__)

C = TypeVar("C")

#: Where KITTI odometry sits in the real-data folder.
KITTI = "kitti/odometry/dataset"


def data_inputs(data_root: str | os.PathLike | None, *parts: str) -> list[Path | None]:
    """The files and folders under the real-data folder a result reads, resolved (a cache key's inputs).

    Parameters
    ----------
    data_root : path or None
        A conf's ``data_root``; None resolves as the computation resolves it
        (:func:`dynlcd.paths.data_root`: ``$DYNLCD_DATA_ROOT``, or a
        ``shared/data`` folder above the current one).
    *parts : str
        Paths relative to it (e.g. ``"nordland"``); none: the folder itself.

    Returns
    -------
    list
        One resolved path per part, or ``[None]`` when no data folder is found.
    """
    from dynlcd.paths import data_root as find_root

    root = find_root(data_root)
    if root is None:
        return [None]
    return [root / part for part in parts] if parts else [root]


def kitti_inputs(data_root: str | os.PathLike | None, sequence: str, frames: Iterable[int] | None = None, *,
                 under: str = KITTI) -> list[Path | None]:
    """KITTI odometry inputs of one sequence (a cache key's inputs).

    Parameters
    ----------
    data_root : path or None
        As :func:`data_inputs`.
    sequence : str
        ``"00"`` ...
    frames : iterable of int, optional
        The frames read: each sub-folder's ``NNNNNN.*`` file of those frames
        (scans, labels, images), besides ``calib.txt``, ``times.txt`` and the
        poses. None: the whole sequence folder.
    under : str
        Where the dataset sits in the data folder.
    """
    roots = data_inputs(data_root, under)
    if roots[0] is None:
        return [None]
    base = roots[0]
    seq = base / "sequences" / sequence
    out: list[Path | None] = [base / "poses" / f"{sequence}.txt"]
    if frames is None:
        return [*out, seq]
    out += [seq / "calib.txt", seq / "times.txt"]
    subs = sorted(p for p in seq.iterdir() if p.is_dir()) if seq.is_dir() else []
    for i in sorted(set(int(f) for f in frames)):
        for sub in subs:
            out += sorted(sub.glob(f"{i:06d}.*"))
    return out


def weights_inputs(data_root: str | os.PathLike | None, weights: str | os.PathLike | None = None) -> list[Path | None]:
    """The ALIKE weights an extractor may read (a cache key's inputs).

    ``[weights]`` when given; else ``<data_root>/weights/alike`` (None when no
    data folder is found) and ``$DYNLCD_ALIKE_WEIGHTS`` when it is set (the
    two places :func:`dynlcd.features.default_extractor` and the pages look).
    """
    from dynlcd.features import ALIKE_WEIGHTS_ENV

    if weights is not None:
        return [Path(weights).expanduser().resolve()]
    out = data_inputs(data_root, "weights/alike")
    env = os.environ.get(ALIKE_WEIGHTS_ENV)
    return out + ([Path(env).expanduser().resolve()] if env else [])


def resolve_conf(conf: C | str, confs: Mapping[str, C], **overrides) -> C:
    """A conf from a preset name or a conf object, with field overrides.

    The same as ``confs.resolve(conf, **overrides)`` when ``confs`` is a
    :class:`~dynlcd._presets.Presets` (every experiment's ``confs`` is); a
    plain mapping is read as one.

    Parameters
    ----------
    conf : dataclass instance or str
        A conf, or the name of one in ``confs``.
    confs : Presets or mapping
        The module's named presets.
    **overrides
        Fields to replace (``dataclasses.replace``).

    Raises
    ------
    ValueError
        ``conf`` names no preset (:class:`~dynlcd._presets.UnknownPresetError`),
        or an override names no field.
    TypeError
        ``conf`` is neither a name nor a conf.
    """
    presets = confs if isinstance(confs, Presets) else Presets("conf", confs)
    return presets.resolve(conf, **overrides)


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
