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

__all__ = ["run_page", "unplain", "data_root_or_none", "result_admonition", "hand_claim"]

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


def run_page(name: str, conf: Any, compute: Callable[[bool], tuple[dict, dict]], *, inputs,
             cache_dir=None, use_cache: bool = True, figures: bool = False, extra=()) -> dict:
    """A page's result: ``compute(keep)`` gives ``(numbers, arrays)``; numbers are cached by conf and ``inputs``.

    ``inputs`` are the files and folders the page reads (see
    :func:`dynlcd.cache.key`), ``extra`` anything else its numbers depend on.

    With ``figures=True`` the experiment runs (cache or not), the numbers are
    written to the cache and the result gains a ``"figures"`` entry with the arrays.
    """
    if not figures:
        return unplain(cached(name, conf, lambda: compute(False)[0], inputs=inputs, cache_dir=cache_dir,
                              use_cache=use_cache, extra=extra))
    from dynlcd._threads import policy

    with policy():
        numbers, arrays = compute(True)
    plain = _plain(numbers)
    if use_cache:
        cached(name, conf, lambda: plain, inputs=inputs, cache_dir=cache_dir, extra=extra)
    out = unplain(plain)
    out["figures"] = arrays
    return out


def result_admonition(lines: list[str], verdicts: list[dict]) -> str:
    """A page's opening: a MyST "Result" admonition of ``lines``, then one bullet per verdict (its item, status, why)."""
    out = ["```{admonition} Result", ":class: tip", *lines, ""]
    for v in verdicts:
        out.append(f"* **{v['item']}**: {v['status']}" + (f" ({v['why']})" if v.get("why") else "") + ".")
    out.append("```")
    return "\n".join(out)


def hand_claim(paper: str, item: str, *, err: float, tol: float, paper_value: str, ours: str, data: str,
               settings: str) -> dict:
    """A claim checked on a hand-worked example: *reproduced* when the code is within ``tol`` of the hand values.

    ``err`` is the largest absolute difference between the code and the
    values worked out by hand; above ``tol`` (or NaN) the claim *differs*,
    and the page says by how much. The keyword arguments of
    :func:`dynlcd.scorecard.claim`.
    """
    ok = bool(err <= tol)
    return dict(paper=paper, item=item, paper_value=paper_value, ours=ours, data=data, settings=settings,
                status="reproduced" if ok else "differs",
                why="" if ok else f"the code is {err:.1e} from the hand-worked values (tolerance {tol:g})")
