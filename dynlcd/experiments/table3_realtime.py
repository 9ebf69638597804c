"""Issue 17's and 29's accuracy check: Table 3 under the real-time preset, on KITTI-size frames, with odometry.

The real-time preset (``fused-realtime``, a :class:`dynlcd.pipeline.PipelineConfig`
preset: the sparse ALIKE head, the half-resolution camera and one query
rotation per pair, the one nearest the odometry's relative yaw) is compared
with Table 3's pipeline on the same towns. Two things make the check a real
one:

- **KITTI-size frames.** The towns are rendered with KITTI's full camera
  (1241 x 376, its intrinsics), not the 620 x 188 of the tables, so the
  half-resolution camera of the real-time preset sees what it would see on
  KITTI (``camera="kitti"``);
- **odometry that is not the ground truth.** Suppression's persistence cue
  and the real-time rotation search both read the poses; the candidate runs
  once with the ground truth and once with a drifting odometry with a few
  flipped headings (:class:`dynlcd.experiments._odometry.OdometryNoise`,
  fixed before the run), while the reference keeps the ground truth, as
  Table 3 does.

Every run sees the same towns, frames, poses and ground truth, so every
query is answered by all: for every row and metric the difference
``candidate - reference`` gets a paired-bootstrap 95 % interval over the
queries. The tables "keep their numbers" where that interval contains 0.
The rows compared are Table 3's rows whose weights act before NetVLAD (the
rows with weights in RANSAC would each add a verification pass per run;
the constant row needs validation towns of its own; the no-traffic row
another rendering per town).
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments import _paired, table3
from dynlcd.experiments._base import Table, resolve_conf
from dynlcd.experiments._odometry import OdometryNoise

__all__ = ["ROWS", "RealtimeTablesConf", "confs", "main", "paired_differences", "report", "run_confs"]

#: Table 3 rows compared
ROWS = ("baseline", "cross-path", "persistence", "fused", "shuffled", "oracle-moving", table3.ORACLE, "oracle-all")

#: KITTI odometry camera at full resolution (``data_synth.config.KITTI_FULL``)
KITTI_CAMERA = (("camera.width", 1241), ("camera.height", 376), ("camera.fx", 718.856), ("camera.fy", 718.856),
                ("camera.cx", 607.1928), ("camera.cy", 185.2157))


@dataclass(frozen=True)
class RealtimeTablesConf:
    """Settings of the comparison (fixed before the run).

    Attributes
    ----------
    base : str
        The ``table3.confs`` entry (world, frames, thresholds, bootstrap count).
    reference : str or None
        ``LoopPipeline`` preset of the reference run (None: the base conf's, Table 3's).
    candidate : str
        The real-time preset compared (``candidate - reference``).
    camera : str
        ``"kitti"``: render the towns with KITTI's full-size camera;
        ``"base"``: the base conf's camera.
    odometry : OdometryNoise or None
        The candidate's second run uses this odometry (None: no second run).
    test_seeds : tuple of int or None
        Towns (None: all of the base conf's).
    rows : tuple of str
        Table 3 rows compared.
    """

    base: str = "full"
    reference: str | None = None
    candidate: str = "fused-realtime"
    camera: str = "kitti"
    odometry: OdometryNoise | None = field(default_factory=OdometryNoise)
    test_seeds: tuple[int, ...] | None = None
    rows: tuple[str, ...] = ROWS

    def __post_init__(self):
        if self.camera not in ("kitti", "base"):
            raise ValueError(f"camera: expected 'kitti' or 'base', got {self.camera!r}")
        bad = [r for r in self.rows if r in ("constant", "no-traffic")]
        if bad:
            raise ValueError(f"rows: {bad} need towns of their own (validation towns, an empty world)")


confs: Presets[RealtimeTablesConf] = Presets("table3_realtime experiment", {
    "test": RealtimeTablesConf(base="test", camera="base"),
    # the smoke towns under the tables' own pipeline (ALIKE-T, 2 rotations) as the reference
    "smoke": RealtimeTablesConf(base="smoke", reference="town", camera="base"),
    # one KITTI-size town: about 7 CPU min from a cold cache; see book/conventions.md
    "full": RealtimeTablesConf(base="full", test_seeds=(201,)),
    "full-all-towns": RealtimeTablesConf(base="full"),
})


def run_confs(conf: RealtimeTablesConf | str) -> dict[str, table3.Table3Conf]:
    """The Table 3 confs of the runs: ``reference``, ``candidate`` (ground truth) and ``candidate, odometry``."""
    conf = resolve_conf(conf, confs)
    base = table3.confs[conf.base]
    seeds = base.test_seeds if conf.test_seeds is None else tuple(int(s) for s in conf.test_seeds)
    over = tuple(base.overrides)
    if conf.camera == "kitti":
        over = tuple(kv for kv in over if not kv[0].startswith("camera.")) + KITTI_CAMERA
    ref = dataclasses.replace(base, pipeline=conf.reference or base.pipeline, test_seeds=seeds, overrides=over,
                              rows=tuple(conf.rows), odometry=None)
    out = {"reference": ref, "candidate": dataclasses.replace(ref, pipeline=conf.candidate)}
    if conf.odometry is not None:
        out["candidate, odometry"] = dataclasses.replace(ref, pipeline=conf.candidate, odometry=conf.odometry)
    return out


def paired_differences(reference: dict, candidate: dict) -> Table:
    """``candidate - reference`` per Table 3 row and metric, with paired-bootstrap intervals over the queries.

    Parameters
    ----------
    reference, candidate : dict
        :func:`dynlcd.experiments.table3.main` results on the same towns
        (same seeds, frames and queries; checked).

    Returns
    -------
    Table
        Rows ``row``, ``metric``, ``reference``, ``candidate``, ``diff``,
        ``low``, ``high`` (95 %), ``p``, ``within noise`` (the interval holds
        0), ``queries`` and ``loop queries``.
    """
    ta, tb = reference["towns"], candidate["towns"]
    ka = [(t["seed"], t["frames"], t["queries"]) for t in ta]
    kb = [(t["seed"], t["frames"], t["queries"]) for t in tb]
    if ka != kb:
        raise ValueError(f"candidate: expected the reference's towns (seed, frames, queries) {ka}, got {kb}")
    conf = reference["conf"]
    fns = table3.metric_fns(conf["thresholds"])
    rows_a, rows_b = table3.row_names(reference), table3.row_names(candidate)
    names = [r for r in rows_a if r in rows_b]
    n = int(sum(t["queries"] for t in ta))
    n_loop = int(sum(t["loop_queries"] for t in ta))
    samples = _paired.resamples(n, int(conf["n_boot"]), seed=0)
    out: list[dict[str, Any]] = []
    for name in names:
        da, db = table3.pool_towns(ta, name), table3.pool_towns(tb, name)
        if not np.array_equal(da["has"], db["has"]):
            raise ValueError(f"candidate: row {name!r} has other loop queries than the reference's")
        for m, f in fns.items():
            r = _paired.paired(functools.partial(f, da), functools.partial(f, db), n, samples)
            out.append({"row": name, "metric": m, "reference": r["a"], "candidate": r["b"], "diff": r["diff"],
                        "low": r["low"], "high": r["high"], "p": r["p"],
                        "within noise": bool(r["low"] <= 0 <= r["high"]), "queries": n, "loop queries": n_loop})
    return Table(out)


def main(conf: RealtimeTablesConf | str = "smoke", *, cache_dir=None, progress: bool = False,
         use_cache: bool = True, client=None, **overrides) -> dict:
    """Run every side; returns ``{"conf", "runs": {name: table3 result}, "differences": {name: Table}, "odometry"}``.

    ``differences`` holds ``candidate - reference`` for the candidate with
    the ground truth and, when the conf has one, with the noisy odometry.
    Each run is a Table 3 run (cached per town, Dask tasks with ``client``).
    """
    conf = resolve_conf(conf, confs, **overrides)
    cs = run_confs(conf)
    got = table3.run(list(cs.values()), client=client, cache_dir=cache_dir, progress=progress, use_cache=use_cache)
    runs = dict(zip(cs, got, strict=True))
    diffs = {name: paired_differences(runs["reference"], r) for name, r in runs.items() if name != "reference"}
    odo = [t["odometry"] | {"seed": t["seed"]} for t in runs.get("candidate, odometry", {"towns": []})["towns"]]
    return {"conf": dataclasses.asdict(conf), "runs": runs, "differences": diffs, "odometry": Table(odo)}


def report(result: dict, shown: int = 3) -> str:
    """One Markdown paragraph: towns, frame size, counts and, per candidate run, how many differences are within the noise.

    The ``shown`` largest differences outside the noise are named, with how many more there are.
    """
    ref = result["runs"]["reference"]
    towns = ref["towns"]
    c = result["conf"]
    cam = dict(ref["conf"]["overrides"])
    size = f"{cam.get('camera.width', 620)} x {cam.get('camera.height', 188)} camera"
    parts = []
    for name, d in result["differences"].items():
        if not len(d):
            parts.append(f"{name}: no row common to both runs")
            continue
        out_rows = sorted((r for r in d if not r["within noise"]), key=lambda r: -abs(r["diff"]))
        outside = [f"{r['row']} / {r['metric']} {r['diff']:+.3f} [{r['low']:+.3f}, {r['high']:+.3f}]"
                   for r in out_rows[:shown]]
        more = f" and {len(out_rows) - shown} more" if len(out_rows) > shown else ""
        parts.append(f"**{c['candidate']}, {'noisy odometry' if 'odometry' in name else 'ground-truth poses'}** − "
                     f"{ref['conf']['pipeline']}: {len(d) - len(out_rows)} of {len(d)} row/metric differences within "
                     f"the bootstrap noise" + (f" (outside it, largest first: {'; '.join(outside)}{more})"
                                               if outside else ""))
    first = next((d for d in result["differences"].values() if len(d)), None)
    head = "" if first is None else (f"Towns {tuple(t['seed'] for t in towns)} with a {size}, {first[0]['queries']} "
                                     f"queries ({first[0]['loop queries']} loop queries). ")
    return head + "; ".join(parts) + "."
