"""Fig. 7 of paper 001 (the gain grows with the dynamic level) as a sweep, the oracle's gain beside the fused one.

Each level is a :mod:`dynlcd.experiments.table3` run on the same town seeds
and poses with another ``data_synth`` traffic preset (and overrides), so a
level's towns are cached with Table 3's and the top level *is* Table 3. For
every level: the measured dynamic share (moving LiDAR points; the paper's
pixel share of pedestrians, riders and cars, parked included), and the AP
gain over the baseline of the fused suppressor and of the oracle that zeroes
moving and churned parked objects, with paired-bootstrap intervals.

The claim "stronger dynamics give larger gains" is judged on the fused gain
only at levels where the oracle gain is significant (the Table 3 rule): it
holds when the fused gain is significant at the highest such level and grows
with the level.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dynlcd.experiments import table3
from dynlcd.experiments._base import Table, resolve_conf, sweep

__all__ = ["Fig7Conf", "confs", "level_confs", "main", "verdict"]


@dataclass(frozen=True)
class Fig7Conf:
    """Settings of the sweep.

    Attributes
    ----------
    levels : tuple of (str, str, tuple)
        (name, ``data_synth`` preset, extra overrides) per level, lowest first.
    base : str
        The ``table3.confs`` entry every level inherits (seeds, frames, pipeline, thresholds).
    metrics : tuple of str
        Table 3 metrics whose gains are shown.
    """

    levels: tuple[tuple[str, str, tuple], ...] = (("kitti-like", "kitti-like", ()),
                                                  ("high-dynamic", "high-dynamic", ()))
    base: str = "full"
    metrics: tuple[str, ...] = ("AP (similarity)", "AP (verified, 25 inliers)")


confs: dict[str, Fig7Conf] = {
    "test": Fig7Conf(base="test"),
    "smoke": Fig7Conf(base="smoke"),
    "full": Fig7Conf(base="full"),
}


def level_confs(conf: Fig7Conf | str) -> list[tuple[str, table3.Table3Conf]]:
    """``(level name, Table 3 conf)`` per level, lowest first.

    The top level is Table 3's own conf (same cache); lower levels skip the
    ``no-traffic`` row (the world without traffic is the same at every level).
    """
    conf = resolve_conf(conf, confs)
    base = table3.confs[conf.base]
    out = []
    for k, (name, preset, extra) in enumerate(conf.levels):
        top = k == len(conf.levels) - 1 and preset == base.preset and not extra
        out.append((name, dataclasses.replace(base, preset=preset, overrides=tuple(base.overrides) + tuple(extra),
                                              no_traffic=base.no_traffic and top)))
    return out


def main(conf: Fig7Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         client=None, **overrides) -> dict:
    """Run every level; returns ``{"levels": Table, "results": {name: table3 result}}``.

    The sweep's tasks are the (level, town) pairs (:func:`dynlcd.experiments.sweep`
    over one-town confs of :func:`dynlcd.experiments.table3.town`), each cached
    on its own, so with ``client`` (a ``distributed.Client``, see
    :func:`dynlcd.parallel.client`) they run as Dask tasks and an interrupted
    sweep resumes; the pooled tables are computed here from the gathered towns.
    ``client=None`` runs them one after another; the result is the same.
    """
    conf = resolve_conf(conf, confs, **overrides)
    levels = level_confs(conf)
    tasks = [dataclasses.replace(c, test_seeds=(int(s),)) for _, c in levels for s in c.test_seeds]
    towns = iter(sweep(_town_task, tasks, client=client, progress=progress, cache_dir=cache_dir,
                       use_cache=use_cache).column("town"))
    rows, results = [], {}
    for name, c in levels:
        r = table3.assemble(c, [next(towns) for _ in c.test_seeds])
        results[name] = r
        rows.append(_level_row(conf, name, c.preset, r))
    return {"levels": Table(rows), "results": results}


def _town_task(conf: table3.Table3Conf, **kwargs) -> dict:
    """One sweep task: the town of a one-town conf, as a row ``{"town": result}``."""
    return {"town": table3.town(conf, **kwargs)}


def _level_row(conf: Fig7Conf, name: str, preset: str, r: dict) -> dict:
    towns = r["towns"]
    row = {"level": name, "preset": preset,
           "moving points": float(np.mean([t["moving_share_points"] for t in towns])),
           "paper pixel share": float(np.mean([t["paper_pixel_share"] for t in towns])),
           "moving keypoints": float(np.mean([t["moving_keypoint_share"] for t in towns])),
           "loop queries": int(sum(t["loop_queries"] for t in towns))}
    for m in conf.metrics:
        for who in ("fused", table3.ORACLE):
            d = r["differences"].where(row=who, metric=m)[0]
            key = "oracle" if who == table3.ORACLE else "fused"
            row[f"{key} gain, {m}"] = d["diff"]
            row[f"{key} low, {m}"] = d["low"]
            row[f"{key} high, {m}"] = d["high"]
    return row


def verdict(levels: Table, metric: str) -> dict:
    """The Fig. 7 rule on one metric: ``{"status", "why", "testable"}`` (see the module docstring)."""
    ok = [r for r in levels if r[f"oracle low, {metric}"] > 0]
    if not ok:
        return {"status": "not testable", "testable": [],
                "why": "at no dynamic level does the oracle gain exceed the bootstrap noise"}
    top = ok[-1]
    gains = [r[f"fused gain, {metric}"] for r in ok]
    grows = len(gains) < 2 or all(b > a for a, b in zip(gains, gains[1:], strict=False))
    if top[f"fused low, {metric}"] > 0 and grows:
        return {"status": "reproduced", "testable": [r["level"] for r in ok], "why": ""}
    why = (f"fused gain at {top['level']} {top[f'fused gain, {metric}']:+.3f} "
           f"[{top[f'fused low, {metric}']:+.3f}, {top[f'fused high, {metric}']:+.3f}] while the oracle gains "
           f"{top[f'oracle gain, {metric}']:+.3f}")
    return {"status": "differs", "testable": [r["level"] for r in ok], "why": why}
