"""Table 3 of paper 001 (the cue ablation) on calibrated synthetic towns, with oracle and no-traffic rows.

Rows (the same features, poses, vocabulary and verification for every row;
only the soft weights before NetVLAD, or the world, differ):

- ``baseline``: w = 1;
- ``cross-path``, ``persistence``, ``fused``: the paper's suppressor (Eq. 1-10),
  one cue, the other, both;
- ``oracle-moving``: w = 0 on keypoints whose 3 x 3 BEV neighbourhood holds a
  point of a moving object (SemanticKITTI labels), w = 1 elsewhere;
- ``oracle-moving+churn``: also w = 0 on parked vehicles that arrive or
  leave between two visits (the semi-static change);
- ``no-traffic``: the baseline on the same town and poses with no moving
  agents and every parking bay frozen in its first-visit state.

Metrics, pooled over the test towns: AP of the top-1 NetVLAD similarity
(retrieval alone), R@1 and R@1 % (share of loop queries with a true match in
the first candidate / the first 1 % of the frames), and AP after geometric
and temporal verification at fixed minimum inlier counts. Differences to the
baseline come with paired bootstrap intervals over queries.

**Verdict rule** (fixed before any run): on a benchmark and metric, the claim
"suppression raises AP" is testable only where ``oracle-moving+churn -
baseline`` (the best a dynamic probability could do) has a 95 % interval
above 0; there the ``fused`` row is judged: its interval above 0 is a gain
(reproduced), below 0 a loss (differs), else no detectable gain (differs).
Where the oracle gain is not significant the benchmark cannot test the claim.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynlcd.experiments._base import Table, cached, resolve_conf, weights_inputs

__all__ = ["ROWS", "Table3Conf", "assemble", "confs", "differences", "inputs", "keypoint_labels", "main", "mid_high_precision",
           "per_town", "pr_curves", "summary", "town", "town_dataset", "verdicts"]

log = logging.getLogger(__name__)

ROWS = ("baseline", "cross-path", "persistence", "fused", "oracle-moving", "oracle-moving+churn", "no-traffic")
SUPPRESSION = ("cross-path", "persistence", "fused")
ORACLE = "oracle-moving+churn"


@dataclass(frozen=True)
class Table3Conf:
    """Settings of the Table 3 run (all fixed before the run).

    Attributes
    ----------
    preset : str
        ``data_synth`` preset of the test towns (the dynamic level).
    test_seeds : tuple of int
        Town seeds; each town is one sequence driving the whole town-loop route.
    step : float
        Metres between frames (the frame rate follows from the preset's ``ego_speed``).
    frames : int or None
        Frames per town (None: the whole route).
    pipeline : str
        ``LoopPipeline`` preset ("town": ALIKE-T, 0/180 degree rotations; the
        built-in extractor replaces ALIKE-T when its weights are missing).
    thresholds : tuple of int
        Minimum RANSAC inliers of the verified rows.
    radius, min_gap : float, int
        Ground truth: frames within ``radius`` m, more than ``min_gap`` frames apart, causal.
    n_boot : int
        Paired-bootstrap resamples.
    data_root : str or None
        Real-data folder (ALIKE weights); None: :func:`dynlcd.data_root`.
    overrides : tuple of (str, value)
        Extra ``data_synth.presets.get`` overrides for every town.
    no_traffic : bool
        Also run the ``no-traffic`` row (one more LiDAR-only rendering per town);
        without it the row is absent from the tables.
    """

    preset: str = "high-dynamic"
    test_seeds: tuple[int, ...] = (201, 202)
    step: float = 4.0
    frames: int | None = None
    pipeline: str = "town"
    thresholds: tuple[int, ...] = (25, 40, 60)
    radius: float = 4.0
    min_gap: int = 50
    n_boot: int = 1000
    data_root: str | None = None
    overrides: tuple[tuple[str, object], ...] = field(default_factory=tuple)
    no_traffic: bool = True


#: a small camera and a coarse LiDAR for quick runs (tests, the smoke profile): KITTI's intrinsics at quarter size
QUICK = (("camera.width", 310), ("camera.height", 94), ("camera.fx", 179.7), ("camera.fy", 179.7),
         ("camera.cx", 151.8), ("camera.cy", 46.3), ("lidar.azimuth_resolution", 0.8))

confs: dict[str, Table3Conf] = {
    "test": Table3Conf(test_seeds=(201,), frames=70, pipeline="fast", n_boot=100, overrides=QUICK),
    "smoke": Table3Conf(test_seeds=(201,), frames=84, pipeline="fast", n_boot=200, overrides=QUICK),
    # three towns x 200 frames (4 m apart): about 70 loop queries each, more than 200 in all
    "full": Table3Conf(test_seeds=(201, 202, 203), frames=200, n_boot=1000),
}


# --------------------------------------------------------------------------- per-keypoint labels

def keypoint_labels(frame, bev_config, bev_xy: np.ndarray, churned: set[int], radius: int = 1) -> dict:
    """Ground truth per keypoint of one frame.

    Parameters
    ----------
    frame : dynlcd.datasets.base.Frame
        Needs ``scan`` and ``labels`` (SemanticKITTI, instance in the high 16 bits).
    bev_config : dynlcd.bev.BevConfig
        The pipeline's BEV settings.
    bev_xy : ndarray, shape (N, 2)
        Keypoints in BEV pixels.
    churned : set of int
        Instance ids of the parked vehicles that change between visits.
    radius : int
        Chebyshev radius in BEV cells (1: the 3 x 3 neighbourhood).

    Returns
    -------
    dict of ndarray (N,) bool
        ``moving`` and ``churn`` (a churned parked vehicle in the neighbourhood).
    """
    from scipy import ndimage

    from dynlcd.bev import point_cloud_to_bev
    from dynlcd.dynamics import moving_features

    n = len(bev_xy)
    if frame.labels is None or n == 0:
        return {"moving": np.zeros(n, bool), "churn": np.zeros(n, bool)}
    bev = point_cloud_to_bev(frame.scan, bev_config)
    moving = moving_features(bev, frame.labels, bev_xy, radius=radius)
    inst = (np.asarray(frame.labels, np.uint32) >> np.uint32(16)).astype(np.int64)
    cls = np.asarray(frame.labels, np.uint32) & 0xFFFF
    mask = np.isin(inst, sorted(churned)) & np.isin(cls, (10, 18, 13))
    cells = bev.labels_per_cell(mask)
    if radius > 0:
        cells = ndimage.binary_dilation(cells, np.ones((2 * radius + 1,) * 2, bool))
    h, w = cells.shape
    pix = np.round(np.asarray(bev_xy, float)).astype(np.int64)
    churn = cells[np.clip(pix[:, 1], 0, h - 1), np.clip(pix[:, 0], 0, w - 1)]
    return {"moving": np.asarray(moving, bool), "churn": np.asarray(churn, bool)}


# --------------------------------------------------------------------------- one town

def _pipeline(conf: Table3Conf):
    from dynlcd.features import alike_available
    from dynlcd.paths import data_root
    from dynlcd.pipeline import LoopPipeline, PipelineConfig

    root = data_root(conf.data_root)
    weights = None if root is None else root / "weights" / "alike"
    config = PipelineConfig.preset(conf.pipeline)
    if config.extractor.startswith("alike") and not alike_available(config.extractor, weights):
        log.info("ALIKE weights not found: the built-in extractor replaces %s", config.extractor)
        config = dataclasses.replace(config, extractor="builtin")
    pipe = LoopPipeline(config, weights=weights if config.extractor.startswith("alike") else None)
    return pipe


def _dataset(conf: Table3Conf, seed: int, **extra):
    import json

    import data_synth
    from dynlcd.datasets.kitti import KittiOdometry

    kw = {**dict(conf.overrides), "seed": seed, "step": conf.step, "frames": conf.frames, **extra}
    root = data_synth.generate(data_synth.presets.get(conf.preset, **kw))
    meta = json.loads((root / "meta.json").read_text())["sequences"]["00"]
    mods = ("velodyne", "image_2", "labels") if kw.get("write_images", True) else ("velodyne", "labels")
    return KittiOdometry(root, "00", modalities=mods), meta


def town_dataset(conf: Table3Conf | str, seed: int):
    """The KITTI-layout dataset of one town of ``conf`` (rendered, or read from the data_synth cache)."""
    return _dataset(resolve_conf(conf, confs), seed)[0]


def _per_query_retrieval(cands, truth, k1: int) -> dict:
    """Top-1 similarity AP inputs and R@1 / R@k1 hits per query."""
    from dynlcd import metrics as M

    q = cands.queries
    top1 = cands.indices[:, 0]
    s, c, h = M.per_query(top1, cands.scores[:, 0], truth, queries=q)
    hit_k = np.zeros(len(q), bool)
    for r, qi in enumerate(q):
        m = set(np.asarray(truth.matches(int(qi))).tolist())
        if m:
            hit_k[r] = bool(m & set(cands.indices[r, :k1].tolist()))
    return {"sim_s": s, "sim_c": c, "has": h, "r1": c & h, "rk": hit_k & h}


def _town(conf: Table3Conf, seed: int, progress: bool) -> dict:
    """Per-query results of every row on one test town (JSON-ready)."""
    from dynlcd import metrics as M
    from dynlcd.groundtruth import loop_pairs

    pipe = _pipeline(conf)
    pipe.progress = progress
    ds, meta = _dataset(conf, seed)
    truth = loop_pairs(ds.poses, radius=conf.radius, min_gap=conf.min_gap, causal=True)
    base_cfg = pipe.config
    feats = pipe.extract(ds)                    # SequenceFeatures: owns the pair-check cache of this town
    layer = pipe.fit_vocabulary(feats)          # k-means on this town's features, shared by every row
    churned = {int(e["instance"]) for e in meta.get("semi_static_events", [])}
    kp = [keypoint_labels(ds[i], pipe.bev_config, f.pix, churned) for i, f in enumerate(feats)]
    weights = {"baseline": [np.ones(len(f)) for f in feats]}
    for v in SUPPRESSION:
        weights[v] = pipe.suppress(feats, variant=v)
    weights["oracle-moving"] = [(~k["moving"]).astype(float) for k in kp]
    weights[ORACLE] = [(~(k["moving"] | k["churn"])).astype(float) for k in kp]
    k1 = max(1, math.ceil(0.01 * len(ds)))

    def evaluate(feats_, w):
        g = pipe.describe(feats_, w, netvlad=layer)
        cands = pipe.retrieve(g)
        out = _per_query_retrieval(cands, truth, k1)
        for thr in conf.thresholds:   # the pair checks are cached in feats_: only the acceptance rule changes
            ransac = dataclasses.replace(base_cfg.ransac, min_inliers=int(thr))
            res = pipe.verify(feats_, cands, config={"ransac": ransac})
            s, c, _ = M.per_query(res.best, res.score, truth, queries=cands.queries)
            out[f"ver{thr}_s"], out[f"ver{thr}_c"] = s, c
            out[f"ver{thr}_tier"] = res.tiers[:, 0].astype(int)
        return out

    rows = {}
    for name in ROWS[:-1]:
        rows[name] = evaluate(feats, weights[name])
    if conf.no_traffic:  # the same town and poses without traffic or churn (LiDAR only: the baseline needs no image)
        ds0, _ = _dataset(conf, seed, dynamic_ratio=0.0, parked_churn=False, write_images=False)
        feats0 = pipe.extract(ds0)              # its own pair-check cache
        rows["no-traffic"] = evaluate(feats0, [np.ones(len(f)) for f in feats0])
    n_kp = sum(len(f) for f in feats)
    mov = np.concatenate([k["moving"] for k in kp]) if kp else np.zeros(0, bool)
    semi = np.concatenate([k["moving"] | k["churn"] for k in kp]) if kp else np.zeros(0, bool)
    auc = {v: {"moving": _auc(mov, 1 - np.concatenate(weights[v])),
               "moving+churn": _auc(semi, 1 - np.concatenate(weights[v]))} for v in SUPPRESSION}
    w_spread = {v: float(np.median([w.std() for w in weights[v] if len(w)])) for v in SUPPRESSION}
    return {
        "auc": auc, "weight_spread": w_spread,
        "seed": seed, "frames": len(ds), "loop_queries": int(truth.n_loop_queries),
        "queries": int(len(rows["baseline"]["has"])), "k1": k1,
        "moving_share_points": meta["dynamic_share_measured"], "paper_pixel_share": meta.get("paper_dynamic_pixel_share"),
        "churn_events": len(churned), "keypoints": n_kp,
        "moving_keypoint_share": float(sum(k["moving"].sum() for k in kp) / max(n_kp, 1)),
        "churn_keypoint_share": float(sum((k["churn"] & ~k["moving"]).sum() for k in kp) / max(n_kp, 1)),
        "extractor": pipe.config.extractor,
        "rows": {k: {m: np.asarray(v).tolist() for m, v in r.items()} for k, r in rows.items()},
    }


# --------------------------------------------------------------------------- statistics

def _auc(labels: np.ndarray, score: np.ndarray) -> float:
    """ROC AUC of ``score`` for ``labels`` (NaN when one class is absent)."""
    labels = np.asarray(labels, bool)
    if labels.all() or not labels.any():
        return float("nan")
    from scipy.stats import rankdata

    r = rankdata(score)
    n1 = labels.sum()
    return float((r[labels].sum() - n1 * (n1 + 1) / 2) / (n1 * (~labels).sum()))


def pr_curves(result: dict, metric: str = "ver25", rows=ROWS) -> dict:
    """Pooled precision-recall curves (``dynlcd.metrics.PRCurve``) of the rows; ``metric`` "sim" or "ver<thr>"."""
    from dynlcd import metrics as M

    out = {}
    for name in rows:
        if name in _rows(result):
            d = _pooled(result["towns"], name)
            out[name] = M.pr_curve(d[f"{metric}_s"], d[f"{metric}_c"], d["has"])
    return out


def per_town(result: dict, rows=("baseline", "fused", ORACLE), metric: str = "ver25") -> Table:
    """AP and F1max per town and row (the verified metric at the first threshold by default)."""
    from dynlcd import metrics as M

    out = []
    for t in result["towns"]:
        one = {**result, "towns": [t]}
        r = {"seed": t["seed"], "loop queries": t["loop_queries"], "moving points": t["moving_share_points"],
             "paper pixel share": t["paper_pixel_share"]}
        for name in rows:
            d = _pooled(one["towns"], name)
            s, c, h = d[f"{metric}_s"], d[f"{metric}_c"], d["has"]
            r[f"AP {name}"] = M.average_precision(s, c, h)
            r[f"F1max {name}"] = M.f1_max(s, c, h)
        out.append(r)
    return Table(out)


def _metric_fns(thresholds):
    from dynlcd import metrics as M

    def ap(prefix):
        return lambda d, ix: M.average_precision(d[f"{prefix}_s"][ix], d[f"{prefix}_c"][ix], d["has"][ix])

    fns = {"AP (similarity)": ap("sim"),
           "R@1": lambda d, ix: float(d["r1"][ix].sum() / max(d["has"][ix].sum(), 1)),
           "R@1%": lambda d, ix: float(d["rk"][ix].sum() / max(d["has"][ix].sum(), 1))}
    for thr in thresholds:
        fns[f"AP (verified, {thr} inliers)"] = ap(f"ver{thr}")
    return fns


def _rows(result: dict) -> list[str]:
    """The rows present in every town, in :data:`ROWS` order."""
    return [r for r in ROWS if all(r in t["rows"] for t in result["towns"])]


def mid_high_precision(curve, r_max: float) -> float:
    """Interpolated precision (best precision at recall >= r) averaged over r in [r_max / 2, r_max] (Fig. 8)."""
    grid = np.linspace(0.5 * r_max, r_max, 21)
    rec, prec = np.nan_to_num(np.asarray(curve.recall, float)), np.asarray(curve.precision, float)
    return float(np.mean([prec[rec >= r].max() if (rec >= r).any() else 0.0 for r in grid]))


def _pooled(towns: list[dict], row: str) -> dict:
    keys = towns[0]["rows"][row].keys()
    out = {}
    for k in keys:
        v = [np.asarray(t["rows"][row][k]) for t in towns]
        out[k] = np.concatenate(v)
    for k in list(out):
        if k.endswith("_s"):
            out[k] = np.array([float(x) for x in out[k]], float)   # "-inf" from the JSON cache
        elif k.endswith("_c") or k in ("has", "r1", "rk"):
            out[k] = out[k].astype(bool)
    return out


def summary(result: dict) -> Table:
    """One row per Table 3 row: every metric pooled over the towns."""
    towns, thr = result["towns"], result["conf"]["thresholds"]
    fns = _metric_fns(thr)
    rows = []
    for name in _rows(result):
        d = _pooled(towns, name)
        ix = np.arange(len(d["has"]))
        r: dict[str, Any] = {"row": name}
        for m, f in fns.items():
            r[m] = f(d, ix)
        for t in thr:   # wrong places accepted: non-loop queries whose best candidate passed RANSAC
            r[f"false verified @{t}"] = int(((np.asarray(d[f"ver{t}_tier"]) >= 1) & ~d["has"]).sum())
        rows.append(r)
    return Table(rows)


def differences(result: dict) -> Table:
    """Row minus baseline for every metric, with paired-bootstrap intervals over queries (95 %)."""
    towns, conf = result["towns"], result["conf"]
    fns = _metric_fns(conf["thresholds"])
    base = _pooled(towns, "baseline")
    n = len(base["has"])
    rng = np.random.default_rng(0)
    samples = [rng.integers(0, n, n) for _ in range(int(conf["n_boot"]))]
    full = np.arange(n)
    rows = []
    for name in _rows(result)[1:]:
        d = _pooled(towns, name)
        for m, f in fns.items():
            diff = f(d, full) - f(base, full)
            boot = np.array([f(d, ix) - f(base, ix) for ix in samples])
            boot = boot[np.isfinite(boot)]
            lo, hi = (np.percentile(boot, [2.5, 97.5]) if len(boot) else (np.nan, np.nan))
            rows.append({"row": name, "metric": m, "diff": float(diff), "low": float(lo), "high": float(hi),
                         "significant": bool(lo > 0 or hi < 0)})
    return Table(rows)


def verdicts(diffs: Table) -> Table:
    """The verdict rule, metric by metric (see the module docstring)."""
    out = []
    for m in dict.fromkeys(diffs.column("metric")):
        o = diffs.where(row=ORACLE, metric=m)[0]
        f = diffs.where(row="fused", metric=m)[0]
        if not o["low"] > 0:
            v = "not testable (oracle gain not significant)"
        elif f["low"] > 0:
            v = "reproduced (fused gain significant)"
        elif f["high"] < 0:
            v = "differs (fused significantly worse)"
        else:
            v = "differs (no significant fused gain)"
        out.append({"metric": m, "oracle - baseline": f"{o['diff']:+.3f} [{o['low']:+.3f}, {o['high']:+.3f}]",
                    "fused - baseline": f"{f['diff']:+.3f} [{f['low']:+.3f}, {f['high']:+.3f}]", "verdict": v})
    return Table(out)


def town(conf: Table3Conf | str, seed: int | None = None, *, cache_dir=None, progress: bool = False,
         use_cache: bool = True) -> dict:
    """Per-query results of every row on one town of ``conf`` (cached; JSON-ready).

    The cache key is the conf without its seed list and bootstrap count, plus
    the seed, the library code and ``data_synth``'s code: a town is computed
    once whichever conf (one town or several) asks for it. ``seed`` defaults
    to the conf's only seed. Module-level, so a sweep can ship it to Dask workers.
    """
    conf = resolve_conf(conf, confs)
    if seed is None:
        if len(conf.test_seeds) != 1:
            raise ValueError(f"seed: the conf has {len(conf.test_seeds)} test seeds {conf.test_seeds}; name one")
        seed = conf.test_seeds[0]
    import data_synth
    from data_synth.build import code_version

    sub = dataclasses.replace(conf, test_seeds=(), n_boot=0)
    return cached("table3-town", sub, functools.partial(_town, conf, int(seed), progress), inputs=inputs(conf),
                  cache_dir=cache_dir, use_cache=use_cache, extra=(int(seed), data_synth.__version__, code_version()))


def inputs(conf: Table3Conf) -> list:
    """The files a town's result reads besides what ``data_synth`` renders: the ALIKE weights, a poses file."""
    poses = dict(conf.overrides).get("poses_path")
    return [*weights_inputs(conf.data_root), *([poses] if poses else [])]


def assemble(conf: Table3Conf | str, towns: list[dict]) -> dict:
    """The pooled tables of ``conf`` from its towns' results (:func:`town`, in ``conf.test_seeds`` order)."""
    conf = resolve_conf(conf, confs)
    got = [int(t["seed"]) for t in towns]
    if got != [int(s) for s in conf.test_seeds]:
        raise ValueError(f"towns: expected the seeds {list(conf.test_seeds)} in order, got {got}")
    result: dict[str, Any] = {"conf": dataclasses.asdict(conf), "towns": list(towns)}
    # page 28 asks for the same tables up to four times (Table 3, Fig. 7's top level, Table 2, the
    # real-time check): the bootstrap runs once per (conf, towns) in a process
    from dynlcd import cache

    tables = cache.memo("table3_tables", conf, lambda: (summary(result), differences(result)), inputs=[],
                        extra=[towns], maxsize=8)
    result["summary"], result["differences"] = (Table([dict(r) for r in t]) for t in tables)
    result["verdicts"] = verdicts(result["differences"])
    return result


def main(conf: Table3Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         **overrides) -> dict:
    """Run Table 3; returns ``{"conf", "towns", "summary", "differences", "verdicts"}``.

    Each town is cached separately (:func:`town`), so a longer run reuses
    the towns it shares.
    """
    conf = resolve_conf(conf, confs, **overrides)
    towns = [town(conf, int(s), cache_dir=cache_dir, progress=progress, use_cache=use_cache) for s in conf.test_seeds]
    return assemble(conf, towns)
