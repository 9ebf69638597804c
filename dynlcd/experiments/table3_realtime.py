"""Issue 17's accuracy check: Table 3 under the ``town`` and the ``town-realtime`` pipeline on the same towns.

``town-realtime`` (a :class:`dynlcd.pipeline.PipelineConfig` preset) is the
``town`` pipeline with the sparse ALIKE head, the half-resolution camera and
one query rotation per pair from the odometry yaw. Both runs see the same
towns, frames, poses and ground truth, so every query is answered by both:
for every Table 3 row and metric the difference ``realtime - town`` gets a
paired-bootstrap 95 % interval over the queries (resampling the same queries
for both). The tables "change by no more than their bootstrap interval" where
that interval contains 0.

The reference run is Table 3's own conf (the same cache), so on the full
profile only the real-time run costs anything; a run under another pipeline
than the base conf's leaves out the ``no-traffic`` row (the rows compared are
those both runs have).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynlcd.experiments import table3
from dynlcd.experiments._base import Table, resolve_conf

__all__ = ["RealtimeTablesConf", "confs", "main", "paired_differences", "report"]


@dataclass(frozen=True)
class RealtimeTablesConf:
    """Settings of the comparison.

    Attributes
    ----------
    base : str
        The ``table3.confs`` entry (towns, frames, thresholds, bootstrap count).
    reference, candidate : str
        ``LoopPipeline`` presets compared (``candidate - reference``).
    test_seeds : tuple of int or None
        Towns (None: all of the base conf's).
    """

    base: str = "full"
    reference: str = "town"
    candidate: str = "town-realtime"
    test_seeds: tuple[int, ...] | None = None


confs: dict[str, RealtimeTablesConf] = {
    "test": RealtimeTablesConf(base="test"),
    "smoke": RealtimeTablesConf(base="smoke"),
    # one town: all three would add about 2 CPU min to page 28 (its budget is 12); see book/conventions.md
    "full": RealtimeTablesConf(base="full", test_seeds=(201,)),
    "full-all-towns": RealtimeTablesConf(base="full"),
}


def _conf(conf: RealtimeTablesConf, pipeline: str) -> table3.Table3Conf:
    """The Table 3 conf of one side: the base conf itself for its own pipeline (Table 3's cache), else without
    the ``no-traffic`` world (a second rendering and extraction per town that the comparison does not need)."""
    base = table3.confs[conf.base]
    seeds = base.test_seeds if conf.test_seeds is None else tuple(int(s) for s in conf.test_seeds)
    own = pipeline == base.pipeline
    return dataclasses.replace(base, pipeline=pipeline, test_seeds=seeds, no_traffic=base.no_traffic and own)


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
        ``low``, ``high`` (95 %), ``within noise`` (the interval holds 0),
        ``queries`` and ``loop queries``.
    """
    ta, tb = reference["towns"], candidate["towns"]
    ka = [(t["seed"], t["frames"], t["queries"]) for t in ta]
    kb = [(t["seed"], t["frames"], t["queries"]) for t in tb]
    if ka != kb:
        raise ValueError(f"candidate: expected the reference's towns (seed, frames, queries) {ka}, got {kb}")
    conf = reference["conf"]
    fns = table3._metric_fns(conf["thresholds"])
    rows_a, rows_b = table3._rows(reference), table3._rows(candidate)
    names = [r for r in rows_a if r in rows_b]
    n = int(sum(t["queries"] for t in ta))
    n_loop = int(sum(t["loop_queries"] for t in ta))
    rng = np.random.default_rng(0)
    samples = [rng.integers(0, n, n) for _ in range(int(conf["n_boot"]))]
    full = np.arange(n)
    out: list[dict[str, Any]] = []
    for name in names:
        da, db = table3._pooled(ta, name), table3._pooled(tb, name)
        if not np.array_equal(da["has"], db["has"]):
            raise ValueError(f"candidate: row {name!r} has other loop queries than the reference's")
        for m, f in fns.items():
            a, b = f(da, full), f(db, full)
            boot = np.array([f(db, ix) - f(da, ix) for ix in samples])
            boot = boot[np.isfinite(boot)]
            lo, hi = (np.percentile(boot, [2.5, 97.5]) if len(boot) else (np.nan, np.nan))
            out.append({"row": name, "metric": m, "reference": float(a), "candidate": float(b),
                        "diff": float(b - a), "low": float(lo), "high": float(hi),
                        "within noise": bool(lo <= 0 <= hi), "queries": n, "loop queries": n_loop})
    return Table(out)


def main(conf: RealtimeTablesConf | str = "smoke", *, cache_dir=None, progress: bool = False,
         use_cache: bool = True, **overrides) -> dict:
    """Run both pipelines; returns ``{"reference", "candidate", "differences", "conf"}``.

    Each run is a Table 3 run (cached per town); with the base conf's own
    pipeline as the reference, that run is Table 3's.
    """
    conf = resolve_conf(conf, confs, **overrides)
    ref = table3.main(_conf(conf, conf.reference), cache_dir=cache_dir, progress=progress, use_cache=use_cache)
    cand = table3.main(_conf(conf, conf.candidate), cache_dir=cache_dir, progress=progress, use_cache=use_cache)
    return {"conf": dataclasses.asdict(conf), "reference": ref, "candidate": cand,
            "differences": paired_differences(ref, cand)}


def report(result: dict) -> str:
    """One Markdown sentence: towns, query counts and how many differences are within the noise (the others named)."""
    d = result["differences"]
    if not len(d):
        return "No row is common to both runs."
    outside = [f"{r['row']} / {r['metric']} {r['diff']:+.3f} [{r['low']:+.3f}, {r['high']:+.3f}]" for r in d
               if not r["within noise"]]
    head = (f"Towns {tuple(result['candidate']['conf']['test_seeds'])}, {d[0]['queries']} queries "
            f"({d[0]['loop queries']} loop queries), {result['conf']['candidate']} − {result['conf']['reference']}: "
            f"{len(d) - len(outside)} of {len(d)} row/metric differences within the bootstrap noise")
    return head + (f"; outside it: {'; '.join(outside)}." if outside else ".")
