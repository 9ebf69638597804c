"""Fig. 7 of paper 001 (stronger dynamics, larger gains) as a dose-response curve, the oracle's gain beside the fused one.

Each point is a :mod:`dynlcd.experiments.table3` run on the same town seeds
and poses with more or less traffic: the two Table 3 levels themselves
(their cached towns) and further densities made by ``data_synth`` overrides
of the same presets (``dynamic_ratio``, ``parked_change``; the presets keep
their meaning). The x axis is the *measured* share of keypoints on dynamic
objects (a moving object or a parked vehicle that changes between visits in
the keypoint's 3 x 3 BEV neighbourhood: what the ``oracle-moving+churn`` row
zeroes), pooled over the point's towns; the y axis the gain over the
baseline of that oracle and of the fused suppressor, with paired-bootstrap
95 % intervals, and the share of the oracle's gain that fused recovers.

Points share the towns' seeds, frames and poses, so they answer the same
queries; their bootstrap resamples (the same index vectors) are then paired
across points too, and the slope below is resampled with them.

**Rule** (fixed before the run; :func:`rule`). The family is verified AP at
each inlier threshold of the base conf. At a threshold, a point is
*testable* where the oracle's gain has a 95 % interval above 0. The slope
is the least-squares slope of the fused gain on the dynamic keypoint share
over the testable points, with a two-sided bootstrap p-value; the slopes'
p-values are Holm-corrected over the thresholds (5 %). Then:

- differs, where the fused gain is significantly *below* 0 at some point
  (Holm over every point and threshold): a loss is reported, whatever the
  oracle does;
- not testable, where no threshold has two testable points;
- reproduced, where some threshold has a significantly positive slope and a
  significant fused gain at its highest testable point;
- differs otherwise.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments import _paired, table3
from dynlcd.experiments._base import Table, resolve_conf

__all__ = ["DENSITIES", "Fig7Conf", "LOOPS", "REGIME_DENSITIES", "ROWS", "confs", "main", "point_confs", "rule", "slope", "verdicts"]

#: the rows a density point computes (the ones the curve and its verdict read)
ROWS = ("baseline", "fused", "oracle-moving", table3.ORACLE, "oracle-all")

#: further densities: (name, data_synth preset, overrides), fixed before the run
DENSITIES: tuple[tuple[str, str, tuple], ...] = (
    ("no traffic", "kitti-like", (("dynamic_ratio", 0.0), ("parked_churn", False))),
    ("kitti-like, 5 % moving points", "kitti-like", (("dynamic_ratio", 0.05),)),
    ("high-dynamic, 30 % moving points, 80 % churn", "high-dynamic", (("dynamic_ratio", 0.3), ("parked_change", 0.8))),
    ("high-dynamic, 45 % moving points, all parked churn", "high-dynamic",
     (("dynamic_ratio", 0.45), ("parked_change", 1.0))),
)

#: the regime presets of each town preset (issue 29: the same traffic knobs on KITTI's loops, 1 m frames)
LOOPS = {"kitti-like": "kitti-loops", "high-dynamic": "high-dynamic-loops"}
#: :data:`DENSITIES` on the regime presets (the same overrides), and one further dose: the traffic knobs at their
#: maximum (``dynamic_ratio`` 0.5, the most ``data_synth`` accepts; every parking bay filled and churning) with
#: moving agents drawn only beyond 8 m, so the moving points spread over more BEV cells instead of crowding the
#: nearest ones. Measured before the run on the first 300 frames of town 201 (LiDAR only, coarse azimuth): the
#: 45 % point puts 21 % of the keypoints on dynamic objects, short of the 40 % the curve must reach. Fixed before
#: any regime point was run.
REGIME_DENSITIES: tuple[tuple[str, str, tuple], ...] = (*(
    (name.replace(preset, LOOPS[preset], 1), LOOPS[preset], extra) for name, preset, extra in DENSITIES),
    ("high-dynamic-loops, 50 % moving points beyond 8 m, every bay parked and churning", "high-dynamic-loops",
     (("dynamic_ratio", 0.5), ("parked_share", 1.0), ("parked_change", 1.0), ("traffic.clearance", 8.0))))


@dataclass(frozen=True)
class Fig7Conf:
    """Settings of the dose-response sweep.

    Attributes
    ----------
    base : str
        The ``table3.confs`` entry every density point inherits (seeds,
        frames, pipeline, NetVLAD, thresholds, bootstrap count).
    tables : tuple of str
        ``table3.confs`` entries that are points too (their cached towns),
        e.g. the two Table 3 levels; each must hold the curve's seeds and
        have the base's frames and step.
    seeds : tuple of int or None
        The towns of every point (None: the base's test seeds); a table
        point is its conf on these towns (the same cached towns).
    points : tuple of (str, str, tuple)
        (name, ``data_synth`` preset, extra overrides) of the further densities.
    rows : tuple of str
        Table 3 rows a further point computes.
    metrics : tuple of str
        Table 3 metrics drawn.
    """

    base: str = "full"
    tables: tuple[str, ...] = ("full-kitti-like", "full")
    seeds: tuple[int, ...] | None = None
    points: tuple[tuple[str, str, tuple], ...] = DENSITIES
    rows: tuple[str, ...] = ROWS
    metrics: tuple[str, ...] = ("AP (similarity)", "AP (verified, 25 inliers)")

    def __post_init__(self):
        missing = [r for r in ("baseline", "fused", table3.ORACLE) if r not in self.rows]
        if missing:
            raise ValueError(f"rows: the curve needs {missing}")


confs: Presets[Fig7Conf] = Presets("fig7 experiment", {
    "test": Fig7Conf(base="test", tables=(), points=DENSITIES[:1] + DENSITIES[3:]),
    "smoke": Fig7Conf(base="smoke", tables=("smoke-kitti-like", "smoke"), points=DENSITIES[:1] + DENSITIES[3:]),
    # two towns a point (the first two of Table 3's three): about 140 loop queries each
    "full": Fig7Conf(base="full", seeds=(201, 202)),
    # the paper's regime (issue 29): Table 3's regime towns, the first two of its three (206 + 189 = 395 loop
    # queries a point), the two Table 3 levels and the four further densities on the regime presets
    "regime-full": Fig7Conf(base="regime-full", tables=("regime-full-kitti-like", "regime-full"), seeds=(201, 202),
                            points=REGIME_DENSITIES),
    "regime-smoke": Fig7Conf(base="regime-smoke", tables=("regime-smoke-kitti-like", "regime-smoke"),
                             points=(REGIME_DENSITIES[0], REGIME_DENSITIES[3])),
})


def point_confs(conf: Fig7Conf | str) -> list[tuple[str, table3.Table3Conf]]:
    """``(point name, Table 3 conf)`` for every point: the tables first, then the further densities.

    Raises
    ------
    ValueError
        A table conf with other seeds or frames than the base (the points
        must answer the same queries).
    """
    conf = resolve_conf(conf, confs)
    base = table3.confs[conf.base]
    seeds = tuple(base.test_seeds if conf.seeds is None else conf.seeds)
    out = []
    for name in conf.tables:
        c = table3.confs[name]
        if not set(seeds) <= set(c.test_seeds) or (c.frames, c.step) != (base.frames, base.step):
            raise ValueError(f"tables: {name!r} has seeds/frames/step {(c.test_seeds, c.frames, c.step)}; the curve "
                             f"needs the seeds {seeds} and the base's frames/step {(base.frames, base.step)}: points "
                             "must share towns")
        out.append((f"{c.preset} (Table 3)", dataclasses.replace(c, test_seeds=seeds)))
    for name, preset, extra in conf.points:
        out.append((name, dataclasses.replace(base, preset=preset, overrides=tuple(base.overrides) + tuple(extra),
                                              rows=tuple(conf.rows), test_seeds=seeds)))
    return out


def slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of ``y`` on ``x`` (NaN with fewer than two distinct ``x``)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 2 or np.ptp(x) == 0:
        return float("nan")
    xc = x - x.mean()
    return float((xc * (y - y.mean())).sum() / (xc * xc).sum())


def _point(name: str, c: table3.Table3Conf, r: dict) -> tuple[dict, dict]:
    """One point's row (shares, counts, gains per metric) and its resampled gains per (who, metric)."""
    towns = r["towns"]
    kp = np.array([t["keypoints"] for t in towns], float)

    def share(k):
        return float((np.array([t[k] for t in towns], float) * kp).sum() / max(kp.sum(), 1))

    row: dict[str, Any] = {"point": name, "preset": c.preset, "overrides": dict(c.overrides),
                           "dynamic keypoints": share("dynamic_keypoint_share"),
                           "moving keypoints": share("moving_keypoint_share"),
                           "vehicle/person keypoints": share("vehicle_person_keypoint_share"),
                           "moving points": float(np.mean([t["moving_share_points"] for t in towns])),
                           "paper pixel share": float(np.mean([t["paper_pixel_share"] or np.nan for t in towns])),
                           "loop queries": int(sum(t["loop_queries"] for t in towns)),
                           "queries": int(sum(t["queries"] for t in towns))}
    diffs, boots = table3.compare(r, table3.against_baseline(r))
    rec = table3.recovered(r)
    out_boot = {}
    for m in dict.fromkeys(diffs.column("metric")):
        for who, key in (("fused", "fused"), (table3.ORACLE, "oracle"), ("oracle-all", "oracle-all")):
            d = diffs.where(row=who, metric=m)
            if d:
                row[f"{key} gain, {m}"], row[f"{key} low, {m}"] = d[0]["diff"], d[0]["low"]
                row[f"{key} high, {m}"], row[f"{key} p, {m}"] = d[0]["high"], d[0]["p"]
                out_boot[(key, m)] = boots[("baseline", who, m)]
        s = rec.where(metric=m)
        if s:
            row[f"recovered, {m}"], row[f"recovered low, {m}"] = s[0]["share"], s[0]["low"]
            row[f"recovered high, {m}"] = s[0]["high"]
    return row, out_boot


def rule(points: Table, boots: Mapping[tuple[str, str, str], np.ndarray], thresholds, alpha: float = 0.05) -> dict:
    """The Fig. 7 rule (module docstring) on point rows and their resampled gains.

    Parameters
    ----------
    points : Table
        Rows with ``point``, ``dynamic keypoints`` and, per verified metric,
        ``fused``/``oracle`` ``gain``/``low``/``high``/``p``.
    boots : mapping
        ``(point, "fused", metric) -> (B,)`` resampled fused gains, the same
        resample index ``b`` at every point.
    thresholds : sequence of int

    Returns
    -------
    dict
        ``status``, ``why`` and per threshold ``tests`` (testable points,
        slope, its interval and Holm-adjusted p-value).
    """
    ms = [table3.verified(t) for t in thresholds]
    # a loss anywhere, Holm over every point and threshold
    cells = [(r["point"], t, m) for t, m in zip(thresholds, ms, strict=True) for r in points]
    p_all = _paired.holm([float(points.where(point=pt)[0][f"fused p, {m}"]) for pt, _, m in cells])
    worse = [(pt, t) for (pt, t, m), p in zip(cells, p_all, strict=True)
             if p <= alpha and points.where(point=pt)[0][f"fused gain, {m}"] < 0]
    tests: list[dict[str, Any]] = []
    p_slope = []
    for t, m in zip(thresholds, ms, strict=True):
        ok = sorted((r for r in points if r[f"oracle low, {m}"] > 0), key=lambda r: r["dynamic keypoints"])
        x = np.array([r["dynamic keypoints"] for r in ok], float)
        y = np.array([r[f"fused gain, {m}"] for r in ok], float)
        s = slope(x, y)
        if len(ok) >= 2:
            bs = np.stack([np.asarray(boots[(r["point"], "fused", m)], float) for r in ok])  # (points, B)
            b = np.array([slope(x, bs[:, k]) for k in range(bs.shape[1])])
            fin = b[np.isfinite(b)]
            lo, hi = (np.percentile(fin, [2.5, 97.5]) if len(fin) else (np.nan, np.nan))
            p = _paired.bootstrap_p(fin)
        else:
            lo = hi = p = float("nan")
        p_slope.append(p)
        tests.append({"threshold": int(t), "testable": [r["point"] for r in ok], "slope": s, "slope low": float(lo),
                      "slope high": float(hi), "top": ok[-1] if ok else None})
    adj = _paired.holm(p_slope)
    for tt, a in zip(tests, adj, strict=True):
        tt["slope p (Holm)"] = float(a)
    if worse:
        at = "; ".join(f"{pt} at {t} inliers" for pt, t in worse)
        return {"status": "differs", "tests": _plain_tests(tests), "why": f"fused significantly worse than the "
                f"baseline: {at} (Holm over {len(cells)} point-threshold tests)"}
    if not any(len(tt["testable"]) >= 2 for tt in tests):
        return {"status": "not testable", "tests": _plain_tests(tests),
                "why": "fewer than two dynamic levels where the oracle gains significantly, at every inlier threshold"}
    for tt, m in zip(tests, ms, strict=True):
        top = tt["top"]
        if (len(tt["testable"]) >= 2 and tt["slope p (Holm)"] <= alpha and tt["slope"] > 0
                and top[f"fused low, {m}"] > 0):
            return {"status": "reproduced", "tests": _plain_tests(tests), "why": ""}
    parts = [f"{tt['threshold']} inliers: slope {tt['slope']:+.3f} per unit share [{tt['slope low']:+.3f}, "
             f"{tt['slope high']:+.3f}] (Holm p {tt['slope p (Holm)']:.3f}) over {len(tt['testable'])} testable points"
             for tt in tests if len(tt["testable"]) >= 2]
    return {"status": "differs", "tests": _plain_tests(tests),
            "why": "no significantly growing fused gain with a significant gain at the top: " + "; ".join(parts)}


def _plain_tests(tests: list[dict]) -> list[dict]:
    return [{k: v for k, v in t.items() if k != "top"} for t in tests]


def main(conf: Fig7Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         client=None, **overrides) -> dict:
    """Run every point; returns ``{"points": Table, "results": {name: table3 result}, "rule": dict, "conf"}``.

    The sweep's tasks are the (point, town) pairs
    (:func:`dynlcd.experiments.table3.run`), each cached on its own, so with
    ``client`` (a ``distributed.Client``, :func:`dynlcd.parallel.client`)
    they run as Dask tasks and an interrupted sweep resumes. Points are
    sorted by their measured dynamic keypoint share.
    """
    conf = resolve_conf(conf, confs, **overrides)
    pcs = point_confs(conf)
    results = table3.run([c for _, c in pcs], client=client, cache_dir=cache_dir, progress=progress,
                         use_cache=use_cache)
    rows, boots = [], {}
    for (name, c), r in zip(pcs, results, strict=True):
        row, b = _point(name, c, r)
        rows.append(row)
        boots.update({(name, who, m): v for (who, m), v in b.items()})
    rows.sort(key=lambda r: r["dynamic keypoints"])
    pts = Table(rows)
    thr = table3.confs[conf.base].thresholds
    return {"conf": dataclasses.asdict(conf), "points": pts, "results": {n: r for (n, _), r in zip(pcs, results,
                                                                                                  strict=True)},
            "rule": rule(pts, boots, thr), "boots": boots}


def verdicts(result: dict, paper: Mapping[str, str] | None = None) -> Table:
    """The scorecard claim of Fig. 7 from one :func:`main` result (the notebook records it)."""
    pts, r = result["points"], result["rule"]
    m = table3.verified(table3.confs[result["conf"]["base"]].thresholds[0])
    ours = "; ".join(f"{p['point']} ({100 * p['dynamic keypoints']:.0f} % dynamic keypoints, {p['loop queries']} loop "
                     f"queries): fused {p[f'fused gain, {m}']:+.3f} [{p[f'fused low, {m}']:+.3f}, "
                     f"{p[f'fused high, {m}']:+.3f}], oracle {p[f'oracle gain, {m}']:+.3f} "
                     f"[{p[f'oracle low, {m}']:+.3f}, {p[f'oracle high, {m}']:+.3f}]" for p in pts)
    first = next(iter(result["results"].values()))
    _, settings = table3.describe_data(first)
    presets = sorted({x["conf"]["preset"] for x in result["results"].values()})
    data = (f"data_synth {' and '.join(presets)} towns calibrated to KITTI (synthetic) at {len(pts)} traffic "
            "densities, not KITTI-360")
    paper_value = table3.paper_item(paper, "Fig. 7, stronger dynamics give larger gains")
    return Table([{"paper": "001", "item": "Fig. 7: stronger dynamics give larger gains", "paper_value": paper_value,
                   "ours": f"{ours} ({m})", "data": data, "settings": settings + " (per point)",
                   "status": table3.STATUS[r["status"]], "why": r["why"]}])
