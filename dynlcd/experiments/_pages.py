"""Helpers shared by the experiment modules of the book's pages (00–29, 91).

A page's ``main`` returns JSON-ready numbers (cached by :func:`dynlcd.experiments.cached`);
``figures=True`` also returns the arrays its plots need, computed in the
same pass and never cached (they are large and cheap to recompute).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any

from dynlcd.experiments._base import _plain, cached

__all__ = ["run_page", "unplain", "data_root_or_none", "folder_stamp"]

_SPECIAL = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def unplain(x: Any) -> Any:
    """Undo the cache's JSON encoding of non-finite floats (``"nan"`` → ``nan``)."""
    if isinstance(x, dict):
        return {k: unplain(v) for k, v in x.items()}
    if isinstance(x, list):
        return [unplain(v) for v in x]
    if isinstance(x, str) and x in _SPECIAL:
        return _SPECIAL[x]
    return x


def data_root_or_none(path: str | os.PathLike | None):
    """:func:`dynlcd.paths.data_root` (None when no real data is found)."""
    from dynlcd.paths import data_root

    return data_root(path)


def folder_stamp(path: str | os.PathLike | None) -> str | None:
    """A digest of a data folder's files (relative path, size, modification time), for cache keys.

    A regenerated synthetic sequence gets new modification times, so results
    computed on its previous contents are not served again.
    """
    import hashlib
    from pathlib import Path

    if path is None:
        return None
    root = Path(path)
    h = hashlib.sha256(str(root.resolve()).encode())
    for p in sorted(root.rglob("*")):
        if p.is_file():
            st = p.stat()
            h.update(f"{p.relative_to(root).as_posix()}:{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:16]


def run_page(name: str, conf: Any, compute: Callable[[bool], tuple[dict, dict]], *,
             cache_dir=None, use_cache: bool = True, figures: bool = False, extra=()) -> dict:
    """A page's result: ``compute(keep)`` gives ``(numbers, arrays)``; numbers are cached by conf.

    With ``figures=True`` the experiment runs (cache or not), the numbers are
    written to the cache and the result gains a ``"figures"`` entry with the arrays.
    """
    if not figures:
        return unplain(cached(name, conf, lambda: compute(False)[0], cache_dir=cache_dir,
                              use_cache=use_cache, extra=extra))
    numbers, arrays = compute(True)
    plain = _plain(numbers)
    if use_cache:
        cached(name, conf, lambda: plain, cache_dir=cache_dir, extra=extra)
    out = unplain(plain)
    out["figures"] = arrays
    return out
