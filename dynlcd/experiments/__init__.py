"""Experiments: one module per table or figure of the papers.

Each module follows one protocol (hloc's pattern):

- a frozen config dataclass, and ``confs``, a dict of named presets
  (at least ``"smoke"`` and ``"full"``);
- ``main(conf, *, cache_dir=None, progress=False, ...)`` that runs the
  experiment and returns a tidy result (:class:`Table` rows or a small
  dataclass of tables), cached on disk by :func:`cached` under a key made
  from the conf and the library's code.

:func:`grid` and :func:`sweep` run a ``main`` over many confs, serially or as
Dask tasks (:mod:`dynlcd.parallel`), into one table.

Notebooks call ``main`` and read as prose; users call it from their own code
with their own data paths in the conf.
"""

from dynlcd.experiments._base import (
    CACHE_ENV,
    Table,
    cache_root,
    cached,
    code_fingerprint,
    grid,
    resolve_conf,
    sweep,
)

__all__ = ["CACHE_ENV", "Table", "cache_root", "cached", "code_fingerprint", "grid", "resolve_conf", "sweep"]
