"""Table 2 of paper 001 (method comparison) and Fig. 6 (F1 per sequence) on the Table 3 towns.

The LiDAR baselines see the same scans as our pipeline: our Scan Context,
M2DP from the ``m2dp`` package and MapClosures from ``map-closures`` (local
maps from the ground-truth poses, built as its pipeline builds them). The
pipeline's 100 m local maps suit KITTI's kilometres of road; a town loop of
about 800 m that stays within a few hundred metres of its start makes only a
few of them, too few for the package, which never matches a map with its 3
predecessors. So MapClosures also runs with smaller local maps
(``mapclosures_map_ranges``, every one shown as its own row, none chosen on
the test towns): the row ``"MapClosures"`` is the pipeline's setting. Our rows are Table 3's ``baseline``
(NetVLAD without suppression, the FUSIONLCD-like pipeline) and ``fused``,
after verification at the first fixed inlier threshold. OverlapTransformer
needs pretrained weights that cannot be obtained offline: its row stays
empty. Every method is scored by the same protocol (best candidate and its
score per query, causal, the same ground truth), pooled over the towns, with
paired-bootstrap intervals of AP against ours.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynlcd.experiments import table3
from dynlcd.experiments._base import Table, cached, resolve_conf

__all__ = ["BASELINES", "Table2Conf", "confs", "main"]

BASELINES = ("Scan Context", "M2DP", "MapClosures")


@dataclass(frozen=True)
class Table2Conf:
    """Settings: the Table 3 conf whose towns are used, the baselines run and their candidate count.

    ``mapclosures_map_ranges``: MapClosures' local-map extents (m), one row
    each; the pipeline's 100 m is the row ``"MapClosures"``, the others
    ``"MapClosures (R m local maps)"``.
    """

    table3: str = "full"
    baselines: tuple[str, ...] = BASELINES
    k: int = 100
    n_boot: int = 1000
    mapclosures_map_ranges: tuple[float, ...] = (100.0, 50.0, 25.0)


confs: dict[str, Table2Conf] = {
    "smoke": Table2Conf(table3="smoke", baselines=("Scan Context",), n_boot=200),
    "full": Table2Conf(table3="full"),
}


def _baseline_town(conf: Table2Conf, t3: table3.Table3Conf, seed: int) -> dict:
    from dynlcd.baselines.m2dp import M2DPBaseline, M2DPConfig
    from dynlcd.baselines.mapclosures import MapClosuresBaseline, MapClosuresBaselineConfig
    from dynlcd.baselines.scancontext import ScanContext, ScanContextConfig
    from dynlcd.groundtruth import loop_pairs

    ds, _ = table3._dataset(t3, seed)
    truth = loop_pairs(ds.poses, radius=t3.radius, min_gap=t3.min_gap, causal=True)
    scans = [ds.scan(i) for i in range(len(ds))]
    out = {}
    for name in conf.baselines:
        if name == "Scan Context":
            c = ScanContext(ScanContextConfig(k=conf.k)).retrieve(scans)
        elif name == "M2DP":
            c = M2DPBaseline(M2DPConfig(k=conf.k)).retrieve(scans)
        elif name == "MapClosures":
            for r in conf.mapclosures_map_ranges:
                mc = MapClosuresBaselineConfig(k=conf.k, map_range=float(r))
                label = name if mc.map_range == MapClosuresBaselineConfig().map_range else f"{name} ({r:g} m local maps)"
                out[label] = _scored(MapClosuresBaseline(mc).retrieve(scans, poses_lidar=ds.poses_lidar), truth)
            continue
        else:
            raise ValueError(f"baselines: unknown baseline {name!r}; expected some of {BASELINES}")
        out[name] = _scored(c, truth)
    return out


def _scored(c, truth) -> dict:
    """Best candidate, score, correctness and loop flag per query of a baseline's candidates (JSON-ready)."""
    from dynlcd import metrics as M

    best, score = c.best
    s, cor, has = M.per_query(best, score, truth, queries=c.queries)
    return {"s": s.tolist(), "c": cor.tolist(), "has": has.tolist()}


def main(conf: Table2Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         **overrides) -> dict:
    """Run Table 2; returns ``{"table": Table, "per_town": Table, "table3": result}``."""
    conf = resolve_conf(conf, confs, **overrides)
    import data_synth
    from data_synth.build import code_version
    from dynlcd import metrics as M

    t3c = table3.confs[conf.table3]
    t3 = table3.main(t3c, cache_dir=cache_dir, progress=progress, use_cache=use_cache)
    thr = t3c.thresholds[0]
    per_method: dict[str, list[dict]] = {}
    for town in t3["towns"]:
        seed = int(town["seed"])
        base = cached("table2-town", dataclasses.replace(conf, n_boot=0), functools.partial(_baseline_town, conf, t3c, seed),
                      cache_dir=cache_dir, use_cache=use_cache,
                      extra=(seed, dataclasses.asdict(t3c), data_synth.__version__, code_version()))
        for name, d in base.items():
            per_method.setdefault(name, []).append(d)
        for key, label in (("baseline", "NetVLAD, no suppression"), ("fused", "NetVLAD, fused suppression")):
            r = town["rows"][key]
            per_method.setdefault(label, []).append({"s": r[f"ver{thr}_s"], "c": r[f"ver{thr}_c"], "has": r["has"]})

    def arrays(parts):
        s = np.concatenate([np.array([float(x) for x in p["s"]]) for p in parts])
        return s, np.concatenate([np.asarray(p["c"], bool) for p in parts]), \
            np.concatenate([np.asarray(p["has"], bool) for p in parts])

    ours = arrays(per_method["NetVLAD, fused suppression"])
    n = len(ours[0])
    rng = np.random.default_rng(0)
    samples = [rng.integers(0, n, n) for _ in range(conf.n_boot)]
    rows: list[dict[str, Any]] = []
    for name, parts in per_method.items():
        s, c, h = arrays(parts)
        row: dict[str, Any] = {"method": name, "AP": M.average_precision(s, c, h), "F1max": M.f1_max(s, c, h),
               "R@100%P": M.recall_at_full_precision(s, c, h)}
        if name != "NetVLAD, fused suppression" and len(s) == n:
            boot = np.array([M.average_precision(*ours_ix) - M.average_precision(s[ix], c[ix], h[ix])
                             for ix in samples for ours_ix in [(ours[0][ix], ours[1][ix], ours[2][ix])]])
            boot = boot[np.isfinite(boot)]
            lo, hi = np.percentile(boot, [2.5, 97.5]) if len(boot) else (np.nan, np.nan)
            row["ours - this AP"] = f"{M.average_precision(*ours) - row['AP']:+.3f} [{lo:+.3f}, {hi:+.3f}]"
        rows.append(row)
    rows.append({"method": "OverlapTransformer", "AP": float("nan"), "F1max": float("nan"), "R@100%P": float("nan"),
                 "ours - this AP": "not run: no pretrained weights offline"})
    return {"table": Table(rows), "per_town": table3.per_town(t3, rows=("baseline", "fused")), "table3": t3}
