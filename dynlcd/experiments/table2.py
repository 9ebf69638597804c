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

from dynlcd._presets import Presets
from dynlcd.experiments import table3
from dynlcd.experiments._base import Table, cached, resolve_conf

__all__ = ["BASELINES", "Table2Conf", "confs", "main", "verdicts"]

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


confs: Presets[Table2Conf] = Presets("table2 experiment", {
    "smoke": Table2Conf(table3="smoke", baselines=("Scan Context",), n_boot=200),
    "full": Table2Conf(table3="full"),
    # on Table 3's regime towns (issue 29)
    "regime-smoke": Table2Conf(table3="regime-smoke", baselines=("Scan Context",), n_boot=200),
    "regime-full": Table2Conf(table3="regime-full"),
})


def _baseline_town(conf: Table2Conf, t3: table3.Table3Conf, seed: int) -> dict:
    from dynlcd.baselines.m2dp import M2DPBaseline, M2DPConfig
    from dynlcd.baselines.mapclosures import MapClosuresBaseline, MapClosuresBaselineConfig
    from dynlcd.baselines.scancontext import ScanContext, ScanContextConfig
    from dynlcd.groundtruth import loop_pairs

    ds, _ = table3.town_data(t3, seed)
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
                      inputs=table3.inputs(t3c), cache_dir=cache_dir, use_cache=use_cache,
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


def verdicts(result: dict, table3_status: str, paper: dict | None = None) -> Table:
    """Every scorecard claim of Table 2 and Fig. 6 from one :func:`main` result (the notebook records them).

    Parameters
    ----------
    result : dict
        :func:`main` output.
    table3_status : str
        The Table 3 family verdict's status (``table3.family_verdict``):
        Fig. 6's suppression claim is not testable where Table 3's is not.
    paper : mapping, optional
        The paper's values by ``book/claims.yml`` item (default: read from it).

    Rules (fixed before the run): Fig. 6 is reproduced when F1max with
    suppression is higher than without on every town; where it is not, the
    verdict is "not reproducible here" if the Table 3 rule found the
    benchmark unable to test a suppression gain, else "differs". Table 2's
    ranking claim is reproduced when the fused row has the best AP of the
    methods run. The baselines' values exist only in the paper's table image.
    """
    data, settings = table3.describe_data(result["table3"])
    pt, tab = result["per_town"], {r["method"]: r for r in result["table"]}
    gated = table3_status == "not testable"
    gate_why = "the benchmark cannot test suppression gains (Table 3 rule: oracle gain not significant); " if gated else ""
    f1_ok = all(r["F1max fused"] > r["F1max baseline"] for r in pt)
    out = [dict(item="Fig. 6: suppression improves F1 on every sequence",
                paper_value=table3.paper_item(paper, "Fig. 6, F1 improvement"),
                ours=", ".join(f"seed {r['seed']} ({r['loop queries']} loop queries): {r['F1max baseline']:.3f} -> "
                               f"{r['F1max fused']:.3f}" for r in pt),
                status="reproduced" if f1_ok else ("not reproducible here" if gated else "differs"),
                why="" if f1_ok else gate_why + "F1max is not higher with suppression on every town")]
    for name in BASELINES:
        if name in tab:
            out.append(dict(item=f"Table 2, {name}, AP", paper_value="in the paper's table image only",
                            ours=f"{tab[name]['AP']:.3f} (ours - this: {tab[name].get('ours - this AP', '—')})",
                            status="not reproducible here",
                            why="the paper gives Table 2's values only as an image, on KITTI-360, which is not here"))
    base = tab["NetVLAD, no suppression"]
    out.append(dict(item="Table 2, FUSIONLCD-like NetVLAD baseline, AP", paper_value="in the paper's table image only",
                    ours=f"{base['AP']:.3f} (ours - this: {base.get('ours - this AP', '—')})",
                    status="not reproducible here",
                    why="FUSIONLCD is approximated by our pipeline without suppression; the paper's value is an image"))
    out.append(dict(item="Table 2, OverlapTransformer", paper_value="reported in Table 2 (table image)", ours="not run",
                    data="—", settings="—", status="not reproducible here",
                    why="no pretrained OverlapTransformer weights can be obtained offline; no number is invented"))
    best = max((r for r in result["table"] if r["AP"] == r["AP"]), key=lambda r: r["AP"])["method"]
    ok = best == "NetVLAD, fused suppression"
    out.append(dict(item="Table 2: ours (fused suppression) has the best AP",
                    paper_value=table3.paper_item(paper, "Table 2, the proposed method best in AP, R@100 and F1"),
                    ours=f"best AP: {best} ({tab[best]['AP']:.3f})", status="reproduced" if ok else "differs",
                    why="" if ok else f"{best} has the higher AP on these towns"))
    return Table({"paper": "001", "data": data, "settings": settings, **c} for c in out)
