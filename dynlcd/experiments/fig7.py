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
from dynlcd.experiments._base import Table, resolve_conf

__all__ = ["Fig7Conf", "confs", "main", "verdict"]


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
    "smoke": Fig7Conf(base="smoke"),
    "full": Fig7Conf(base="full"),
}


def main(conf: Fig7Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         **overrides) -> dict:
    """Run every level; returns ``{"levels": Table, "results": {name: table3 result}}``."""
    conf = resolve_conf(conf, confs, **overrides)
    base = table3.confs[conf.base]
    rows, results = [], {}
    for k, (name, preset, extra) in enumerate(conf.levels):
        # the top level is Table 3 itself (same conf, same cache); lower levels skip the no-traffic row
        top = k == len(conf.levels) - 1 and preset == base.preset and not extra
        c = dataclasses.replace(base, preset=preset, overrides=tuple(base.overrides) + tuple(extra),
                                no_traffic=base.no_traffic and top)
        r = table3.main(c, cache_dir=cache_dir, progress=progress, use_cache=use_cache)
        results[name] = r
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
        rows.append(row)
    return {"levels": Table(rows), "results": results}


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
