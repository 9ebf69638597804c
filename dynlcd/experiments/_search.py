"""Grid search that can choose: a pick that says how it was decided, and axes that grow at their edges.

The protocol of :mod:`dynlcd.experiments.roms_table2` (and of any study that
chooses settings on validation) needs three things a plain ``argmax`` over a
fixed grid hides:

* **how** a setting was chosen (:func:`pick`): by the metric, by the
  tie-break (AP when recall ties), or as the middle of a plateau where both
  tie — never silently the first of a flat stretch;
* **where** it sits (:meth:`Axis.describe`): how many grid steps inside the
  final grid, or on which edge and why that edge could not move;
* a grid that **grows** when a choice lands on its edge (:func:`search`):
  one log step (λ fractions, within a floor and a cap) or a doubling /
  halving (sequence lengths), a bounded number of times per side, every
  extension logged.
"""

from __future__ import annotations

__all__ = ["pick", "round_sig", "edge", "Axis", "search"]


def pick(cands: list) -> tuple:
    """Best ``(key, summary)`` by recall at 100 % precision, then AP, then order; and how it was decided.

    Returns ``(key, how, n_tied)``: ``how`` is ``"recall"``, ``"AP (recall
    tied)"`` or ``"plateau middle (…)"`` (recall and AP tied: the middle of
    the tied settings in grid order); ``n_tied`` the candidates sharing the
    best recall.
    """
    best_r = max(r["r100"] for _, r in cands)
    tied = [(k, r) for k, r in cands if r["r100"] == best_r]
    if len(tied) == 1:
        return tied[0][0], "recall", 1
    best_ap = max(r["ap"] for _, r in tied)
    tied_ap = [(k, r) for k, r in tied if r["ap"] == best_ap]
    if len(tied_ap) == 1:
        return tied_ap[0][0], "AP (recall tied)", len(tied)
    # a plateau: its middle setting (in grid order), not the first, so a flat stretch does not pull to an edge
    return tied_ap[(len(tied_ap) - 1) // 2][0], f"plateau middle (recall and AP tied over {len(tied_ap)})", len(tied)


def round_sig(x: float) -> float:
    """``x`` to 4 significant digits (grid values that print and hash the same everywhere)."""
    return float(f"{x:.4g}")


def edge(values: list, v, at_limit_low: bool, at_limit_high: bool, budget_low: bool, budget_high: bool) -> tuple:
    """``(steps from the nearest edge, text)`` of value ``v`` on the (final) grid ``values``."""
    i = values.index(v)
    steps = min(i, len(values) - 1 - i)
    if len(values) == 1:
        return 0, "single value"
    if i == 0:
        why = "the floor" if at_limit_low else "extension budget used" if budget_low else "not extended"
        return 0, f"at the lower edge ({why})"
    if i == len(values) - 1:
        why = "the limit" if at_limit_high else "extension budget used" if budget_high else "not extended"
        return 0, f"at the upper edge ({why})"
    return steps, f"{steps} step{'s' if steps > 1 else ''} inside"


class Axis:
    """One grid axis that grows by a log step (``kind="lambda"``) or by doubling / halving (``kind="s"``) at an edge.

    Parameters
    ----------
    values : iterable of float or int
        The first grid.
    floor, cap : float
        No value below ``floor`` or above ``cap`` is added.
    kind : {"lambda", "s"}
    budget : int
        Extensions allowed per side.
    """

    def __init__(self, values, *, floor, cap, kind: str, budget: int):
        self.values = sorted(values)
        self.floor, self.cap, self.kind, self.budget = floor, cap, kind, budget
        self.used = {"low": 0, "high": 0}
        self.log: list[str] = []

    def _next(self, side):
        v = self.values
        if self.kind == "s":
            x = v[0] // 2 if side == "low" else v[-1] * 2
        else:
            ratio = v[1] / v[0] if len(v) > 1 else 3.0
            x = round_sig(v[0] / ratio) if side == "low" else round_sig(min(self.cap, v[-1] * ratio))
        if side == "low":
            return x if x >= self.floor and x < v[0] else None
        return x if x <= self.cap and x > v[-1] else None

    def at_limit(self, side) -> bool:
        return self._next(side) is None

    def extend(self, side) -> bool:
        if self.used[side] >= self.budget:
            return False
        x = self._next(side)
        if x is None:
            return False
        self.values = sorted([*self.values, x])
        self.used[side] += 1
        self.log.append(f"{side} +{x:g}")
        return True

    def describe(self, v) -> tuple:
        return edge(self.values, v, self.at_limit("low"), self.at_limit("high"),
                     self.used["low"] >= self.budget, self.used["high"] >= self.budget)


def search(axes: dict, evaluate, names) -> dict:
    """Grid search with edge extension.

    ``axes``: ``{field: Axis}``; ``evaluate(keys)`` returns ``{key: {name:
    summary}}`` for keys (tuples of the axes' values in ``axes`` order);
    every name picks its own best, and any pick on an edge extends that axis
    (then the search runs again) until no pick is on an extendable edge.
    Returns ``{name: (key, how, n_tied, summary, results)}``.
    """
    import itertools

    fields = list(axes)
    while True:
        keys = list(itertools.product(*(axes[f].values for f in fields)))
        res = evaluate(keys)
        picks = {}
        for name in names:
            key, how, tied = pick([(k, res[k][name]) for k in keys])
            picks[name] = (key, how, tied, res[key][name], res)
        grow = set()
        for key, *_ in picks.values():
            for f, v in zip(fields, key, strict=True):
                vals = axes[f].values
                if len(vals) > 1 and v == vals[0]:
                    grow.add((f, "low"))
                if v == vals[-1]:
                    grow.add((f, "high"))
        if not any([axes[f].extend(side) for f, side in sorted(grow)]):
            return picks
