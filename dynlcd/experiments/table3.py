"""Table 3 of paper 001 (the cue ablation) on calibrated synthetic towns, with oracle, control and no-traffic rows.

Rows (the same towns, poses, features, vocabulary and verification for every
row; only the soft weights, where they act, or the world differ):

- ``baseline``: w = 1;
- ``cross-path``, ``persistence``, ``fused``: the paper's suppressor (Eq. 1-10),
  one cue, the other, both; the weights act before NetVLAD only, as the
  paper has it;
- controls of the fused row: ``constant`` (every keypoint gets one weight,
  the median of the fused weights on the conf's *validation* towns, never
  the test towns: what the weights' overall scale alone does to NetVLAD) and
  ``shuffled`` (the fused weights permuted among a frame's keypoints, seeded:
  the same weights on the wrong keypoints);
- oracles: ``oracle-moving`` (w = 0 on keypoints whose 3 x 3 BEV
  neighbourhood holds a point of a moving object, SemanticKITTI labels),
  ``oracle-moving+churn`` (also parked vehicles that arrive or leave between
  two visits: the best a *dynamic* probability could do) and ``oracle-all``
  (every vehicle and person, parked or not); w = 1 elsewhere;
- the same weights also in verification: ``fused+ransac``,
  ``oracle-moving+churn+ransac``, ``oracle-all+ransac``: NetVLAD as in the
  row named, and RANSAC sees the weights too (below);
- ``no-traffic``: the baseline on the same town and poses with no moving
  agents and every parking bay frozen in its first-visit state.

**Weights in verification** (fixed before the run). A frame's weights are
divided by their median over its keypoints of positive weight and capped at
1 (:func:`verification_weights`): a constant weight then changes nothing,
an oracle's 0/1 weights stay 0/1. Keypoints of weight 0 are not matched;
every match counts with the product of its two keypoints' weights in the
MSAC cost, the refinement and the inlier count that the thresholds are
compared with (:func:`dynlcd.pipeline.features.verify_pair`). The query's
rotated BEV copies are re-detected keypoints: an oracle labels them from
the scan like any keypoint, a suppressor's weight is that of the nearest
unrotated keypoint. The paper's text has the weights act before NetVLAD
only ("Without modifying the standard NetVLAD-based retrieval and geometric
verification backbone"); these rows are the other reading.

Metrics, pooled over the test towns: AP of the top-1 NetVLAD similarity
(retrieval alone), R@1 and R@1 % (share of loop queries with a true match in
the first candidate / the first 1 % of the frames), and AP after geometric
and temporal verification at fixed minimum inlier counts. Differences to the
baseline come with paired-bootstrap intervals and p-values over queries
(:mod:`dynlcd.experiments._paired`).

**Verdict rule** (fixed before any run; :func:`metric_verdicts` per metric on
the page, :func:`family_verdict` for the scorecard). The claim "suppression
raises AP" is testable on a metric only where ``oracle-moving+churn -
baseline`` has a 95 % interval above 0; there the ``fused`` row is judged:
its interval above 0 is a gain (reproduced), else no detectable gain
(differs). Two repairs, fixed before the run of this version:

1. a fused row whose interval lies *below* 0 is reported as "differs (fused
   significantly worse than the baseline)" whatever the oracle does: a loss
   is a finding, not an untestable case;
2. the scorecard judges verified AP at *every* inlier threshold together,
   with Holm's step-down correction over the thresholds at a family-wise
   level of 5 % (two-sided bootstrap p-values): differs if fused is
   significantly worse at any threshold; else not testable if the oracle's
   gain is significant at none; else reproduced if fused gains significantly
   at a threshold where the oracle does, differs otherwise.

The ``fused+ransac`` row is judged by the same rule against
``oracle-moving+churn+ransac``. The control rows are not part of the rule;
the page shows ``fused - constant`` and ``fused - shuffled`` beside it, so a
gain that a constant weight gives as well is read as what it is.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynlcd import cache
from dynlcd._presets import Presets
from dynlcd.experiments import _paired
from dynlcd.experiments._base import Table, cached, resolve_conf, sweep, weights_inputs
from dynlcd.experiments._odometry import OdometryNoise, noisy_poses, pose_errors

__all__ = ["ALPHA", "GATES", "LABELS", "NETVLAD", "ORACLE", "ORACLES", "PAPER_AP", "RANSAC_OF", "ROWS", "SUPPRESSION",
           "Table3Conf", "assemble", "confs", "contrasts", "describe_data", "differences", "family_verdict",
           "headline", "inputs", "keypoint_labels", "loop_queries", "main", "metric_verdicts", "mid_high_precision", "per_town",
           "planned_poses", "pr_curves", "recovered", "run", "side_by_side", "summary", "town", "town_dataset", "validation",
           "verdicts", "verification_weights", "verified", "against_baseline", "compare", "label_auc", "metric_fns",
           "paper_item", "pool_towns", "row_names", "town_data"]

log = logging.getLogger(__name__)

SUPPRESSION = ("cross-path", "persistence", "fused")
ORACLE = "oracle-moving+churn"
ORACLES = ("oracle-moving", ORACLE, "oracle-all")
#: verification rows and the row whose weights they use
RANSAC_OF = {"fused+ransac": "fused", "oracle-moving+churn+ransac": ORACLE, "oracle-all+ransac": "oracle-all"}
ROWS = ("baseline", *SUPPRESSION, "constant", "shuffled", *ORACLES, *RANSAC_OF, "no-traffic")
#: the judged rows and the oracle that gates each
GATES = {"fused": ORACLE, "fused+ransac": "oracle-moving+churn+ransac"}
#: family-wise level of the verdicts
ALPHA = 0.05
#: NetVLAD vocabularies a conf can name ("kmeans": centres fitted on each test town's own features, no labels;
#: "trained": the layer :func:`dynlcd.experiments.baseline_diagnosis.train` trains with the library's triplet
#: training on other towns, the conf's ``train``)
NETVLAD = ("kmeans", "trained")
#: SemanticKITTI classes of "every vehicle and person" (parked and moving)
VEHICLE_PERSON = (10, 11, 13, 15, 16, 18, 20, 30, 31, 32, *range(252, 260))

LABELS = {
    "baseline": "baseline (w = 1)", "cross-path": "cross-path only", "persistence": "persistence only",
    "fused": "fused (the paper's method)", "constant": "control: one constant weight",
    "shuffled": "control: fused weights shuffled in the frame", "oracle-moving": "oracle: moving objects w = 0",
    ORACLE: "oracle: moving + churned parked w = 0", "oracle-all": "oracle: every vehicle and person w = 0",
    "fused+ransac": "fused, also in RANSAC", "oracle-moving+churn+ransac": "oracle moving + churned, also in RANSAC",
    "oracle-all+ransac": "oracle every vehicle and person, also in RANSAC", "no-traffic": "no traffic at all",
}


@dataclass(frozen=True)
class Table3Conf:
    """Settings of the Table 3 run (all fixed before the run).

    Attributes
    ----------
    preset : str
        ``data_synth`` preset of the towns (the world and its dynamic level).
    test_seeds : tuple of int
        Town seeds; each town is one sequence driving the town-loop route.
    step : float
        Metres between frames (the frame rate follows from the preset's ``ego_speed``).
    frames : int or None
        Frames per town (None: the whole route).
    pipeline : str
        ``LoopPipeline`` preset ("town": ALIKE-T, 0/180 degree rotations; the
        built-in extractor replaces ALIKE-T when its weights are missing).
    netvlad : str
        NetVLAD vocabulary, one of :data:`NETVLAD`.
    train : str or None
        With ``netvlad="trained"``: the ``baseline_diagnosis.train_confs``
        entry whose BEV layer (every frame) every row of every town uses; its
        towns are never test or validation towns, its pipeline is the conf's.
    thresholds : tuple of int
        Minimum RANSAC inliers of the verified metrics (the verdict's family).
    radius, min_gap : float, int
        Ground truth: frames within ``radius`` m, more than ``min_gap`` frames apart, causal.
    n_boot : int
        Paired-bootstrap resamples.
    data_root : str or None
        Real-data folder (ALIKE weights); None: :func:`dynlcd.data_root`.
    overrides : tuple of (str, value)
        Extra ``data_synth.presets.get`` overrides for every town (test and validation).
    rows : tuple of str
        Rows computed, a subset of ``ROWS`` holding ``baseline``.
    val_seeds : tuple of int
        Validation towns (same preset and overrides, other seeds): the
        ``constant`` row's weight is the median fused weight there.
    val_frames : int or None
        Frames per validation town (None: ``frames``).
    odometry : OdometryNoise or None
        Poses given to suppression and to an odometry rotation search: None
        the ground truth, else :func:`dynlcd.experiments._odometry.noisy_poses`.
    """

    preset: str = "high-dynamic"
    test_seeds: tuple[int, ...] = (201, 202)
    step: float = 4.0
    frames: int | None = None
    pipeline: str = "town"
    netvlad: str = "kmeans"
    train: str | None = None
    thresholds: tuple[int, ...] = (25, 40, 60)
    radius: float = 4.0
    min_gap: int = 50
    n_boot: int = 1000
    data_root: str | None = None
    overrides: tuple[tuple[str, object], ...] = field(default_factory=tuple)
    rows: tuple[str, ...] = ROWS
    val_seeds: tuple[int, ...] = (101,)
    val_frames: int | None = None
    odometry: OdometryNoise | None = None

    def __post_init__(self):
        bad = [r for r in self.rows if r not in ROWS]
        if bad or "baseline" not in self.rows:
            raise ValueError(f"rows: expected a subset of {list(ROWS)} holding 'baseline', got {list(self.rows)}")
        if len(set(self.rows)) != len(self.rows):
            raise ValueError(f"rows: a row is named twice in {list(self.rows)}")
        if self.netvlad not in NETVLAD:
            raise ValueError(f"netvlad: expected one of {list(NETVLAD)}, got {self.netvlad!r}")
        if (self.netvlad == "trained") != (self.train is not None):
            raise ValueError(f"train: netvlad='trained' needs a train conf and 'kmeans' none, got netvlad="
                             f"{self.netvlad!r}, train={self.train!r}")
        if self.train is not None:
            from dynlcd.experiments import baseline_diagnosis as bd

            if self.train not in bd.train_confs:
                raise ValueError(f"train: expected one of {sorted(bd.train_confs)}, got {self.train!r}")
            tc = bd.train_confs[self.train]
            if tc.pipeline != self.pipeline or "bev" not in tc.kinds or 1 not in tc.subsample:
                raise ValueError(f"train: {self.train!r} trains {tc.kinds} layers at spacings {tc.subsample} with "
                                 f"the {tc.pipeline!r} pipeline; the conf needs a 'bev' layer at spacing 1 of its "
                                 f"own pipeline {self.pipeline!r}")
            shared = sorted(set(tc.seeds) & (set(self.test_seeds) | set(self.val_seeds)))
            if shared:
                raise ValueError(f"train: the training towns {shared} are also test or validation towns")
        if not self.thresholds or any(int(t) != t or t < 2 for t in self.thresholds):
            raise ValueError(f"thresholds: expected integers >= 2, got {self.thresholds}")
        need = math.ceil(2 * len(self.thresholds) / ALPHA) - 1
        if 0 < self.n_boot < need:  # n_boot = 0 is the cache key's placeholder
            raise ValueError(f"n_boot: the smallest two-sided bootstrap p-value is 2 / (n_boot + 1), so Holm over "
                             f"{len(self.thresholds)} thresholds at {ALPHA} needs n_boot >= {need}, got {self.n_boot}")
        if "constant" in self.rows:
            if not self.val_seeds:
                raise ValueError("val_seeds: the constant row needs at least one validation town")
            shared = sorted(set(self.val_seeds) & set(self.test_seeds))
            if shared:
                raise ValueError(f"val_seeds: {shared} are also test seeds; the constant must not see the test towns")


#: a small camera and a coarse LiDAR for quick runs (tests, the smoke profile): KITTI's intrinsics at quarter size
QUICK = (("camera.width", 310), ("camera.height", 94), ("camera.fx", 179.7), ("camera.fy", 179.7),
         ("camera.cx", 151.8), ("camera.cy", 46.3), ("lidar.azimuth_resolution", 0.8))
#: the rows a quick run computes (no verification rows: each needs its own RANSAC checks)
QUICK_ROWS = tuple(r for r in ROWS if r not in ("oracle-moving+churn+ransac",))

confs: Presets[Table3Conf] = Presets("table3 experiment", {
    "test": Table3Conf(test_seeds=(201,), frames=70, pipeline="fast", n_boot=200, overrides=QUICK, val_frames=30),
    "smoke": Table3Conf(test_seeds=(201,), frames=84, pipeline="fast", n_boot=200, overrides=QUICK, val_frames=40,
                        rows=QUICK_ROWS),
    "smoke-kitti-like": Table3Conf(preset="kitti-like", test_seeds=(201,), frames=84, pipeline="fast", n_boot=200,
                                   overrides=QUICK, val_frames=40, rows=QUICK_ROWS),
    # three towns x 200 frames (4 m apart): about 70 loop queries each, more than 200 in all
    "full": Table3Conf(test_seeds=(201, 202, 203), frames=200, n_boot=1000, val_frames=100),
    "full-kitti-like": Table3Conf(preset="kitti-like", test_seeds=(201, 202, 203), frames=200, n_boot=1000,
                                  val_frames=100),
    # the paper's regime (issue 29; fixed before any of them was run): the regime presets' streets and route
    # (data_synth "kitti-loops" / "high-dynamic-loops": KITTI's same-direction revisits, road relief), frames
    # 1 m apart, NetVLAD trained with the library's triplet training on towns 211-212 (no traffic), never on a
    # test town: the baseline page 28a judges against the regime bands. The test towns and frames are 28a's
    # (201-203, 800 frames: 206 + 189 + 158 = 553 loop queries of 2,400 queries), so the no-traffic row is
    # 28a's regime baseline on the same rendered towns; the constant row's weight comes from 200 frames of
    # validation town 101 (the median of a weight, not a retrieval number).
    "regime-full": Table3Conf(preset="high-dynamic-loops", test_seeds=(201, 202, 203), step=1.0, frames=800,
                              netvlad="trained", train="regime-full", n_boot=1000, val_frames=200),
    "regime-full-kitti-like": Table3Conf(preset="kitti-loops", test_seeds=(201, 202, 203), step=1.0, frames=800,
                                         netvlad="trained", train="regime-full", n_boot=1000, val_frames=200),
    # the same towns small (smoke, CI): 28a's regime-smoke town (180 frames 2 m apart, 34 loop queries) and
    # its trained layer
    "regime-smoke": Table3Conf(preset="high-dynamic-loops", test_seeds=(201,), step=2.0, frames=180,
                               pipeline="fast", netvlad="trained", train="regime-smoke", n_boot=200, overrides=QUICK,
                               val_frames=40, rows=QUICK_ROWS),
    "regime-smoke-kitti-like": Table3Conf(preset="kitti-loops", test_seeds=(201,), step=2.0, frames=180,
                                          pipeline="fast", netvlad="trained", train="regime-smoke", n_boot=200,
                                          overrides=QUICK, val_frames=40, rows=QUICK_ROWS),
})


# --------------------------------------------------------------------------- per-keypoint labels

def label_cells(frame, bev_config, churned: set[int], radius: int = 1) -> dict | None:
    """Per BEV cell of one frame: is a moving object, a churned parked vehicle, any vehicle or person within ``radius``?

    Parameters
    ----------
    frame : dynlcd.datasets.base.Frame
        Needs ``scan`` and ``labels`` (SemanticKITTI, instance in the high 16 bits).
    bev_config : dynlcd.bev.BevConfig
        The pipeline's BEV settings.
    churned : set of int
        Instance ids of the parked vehicles that change between visits.
    radius : int
        Chebyshev radius in BEV cells (1: the 3 x 3 neighbourhood).

    Returns
    -------
    dict of ndarray (H, W) bool, or None
        ``moving``, ``churn`` and ``vehicle_person`` (``VEHICLE_PERSON``);
        None when the frame has no labels.
    """
    from scipy import ndimage

    from dynlcd.bev import point_cloud_to_bev
    from dynlcd.datasets.kitti import is_moving

    if frame.labels is None:
        return None
    bev = point_cloud_to_bev(frame.scan, bev_config)
    lab = np.asarray(frame.labels, np.uint32)
    inst = (lab >> np.uint32(16)).astype(np.int64)
    cls = lab & 0xFFFF
    masks = {"moving": is_moving(lab), "churn": np.isin(inst, sorted(churned)) & np.isin(cls, (10, 18, 13)),
             "vehicle_person": np.isin(cls, VEHICLE_PERSON)}
    out = {}
    for k, m in masks.items():
        cells = bev.labels_per_cell(m)
        if radius > 0:
            cells = ndimage.binary_dilation(cells, np.ones((2 * radius + 1,) * 2, bool))
        out[k] = cells
    out["vehicle_person"] = out["vehicle_person"] | out["moving"]
    return out


def labels_at(cells: dict | None, bev_xy: np.ndarray) -> dict:
    """``label_cells`` read at keypoints ``(N, 2)`` in BEV pixels: ``{name: (N,) bool}``."""
    n = len(bev_xy)
    if cells is None or n == 0:
        return {k: np.zeros(n, bool) for k in ("moving", "churn", "vehicle_person")}
    pix = np.round(np.asarray(bev_xy, float)).astype(np.int64)
    h, w = cells["moving"].shape
    r, c = np.clip(pix[:, 1], 0, h - 1), np.clip(pix[:, 0], 0, w - 1)
    return {k: np.asarray(v[r, c], bool) for k, v in cells.items()}


def keypoint_labels(frame, bev_config, bev_xy: np.ndarray, churned: set[int], radius: int = 1) -> dict:
    """Ground truth per keypoint of one frame (``label_cells`` read at ``bev_xy``).

    Returns
    -------
    dict of ndarray (N,) bool
        ``moving``, ``churn`` (a churned parked vehicle in the neighbourhood)
        and ``vehicle_person`` (any vehicle or person, ``VEHICLE_PERSON``).
    """
    return labels_at(label_cells(frame, bev_config, churned, radius) if len(bev_xy) else None, bev_xy)


def verification_weights(w: np.ndarray) -> np.ndarray:
    """A frame's weights as verification counts them: ``min(1, w / median(w[w > 0]))``, zeros kept.

    A constant weight becomes 1 everywhere (no change to verification); 0/1
    oracle weights stay 0/1. ``(N,)`` float64 in [0, 1].
    """
    w = np.asarray(w, float)
    if w.ndim != 1 or not np.all(np.isfinite(w)) or (w < 0).any():
        raise ValueError(f"w: expected finite non-negative weights (N,), got shape {w.shape}")
    pos = w[w > 0]
    if not len(pos):
        return np.zeros_like(w)
    return np.minimum(1.0, w / float(np.median(pos)))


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


def town_data(conf: Table3Conf, seed: int, **extra):
    """One town of ``conf`` and its ``meta.json`` entry: ``(KittiOdometry, dict)``; ``extra`` overrides data_synth fields."""
    import data_synth
    from dynlcd.datasets.kitti import KittiOdometry

    kw = {**dict(conf.overrides), "seed": seed, "step": conf.step, "frames": conf.frames, **extra}
    root = data_synth.generate(data_synth.presets.get(conf.preset, **kw))
    meta = json.loads((root / "meta.json").read_text())["sequences"]["00"]
    mods = ("velodyne", "image_2", "labels") if kw.get("write_images", True) else ("velodyne", "labels")
    return KittiOdometry(root, "00", modalities=mods), meta


def town_dataset(conf: Table3Conf | str, seed: int):
    """The KITTI-layout dataset of one town of ``conf`` (rendered, or read from the data_synth cache)."""
    return town_data(resolve_conf(conf, confs), seed)[0]


def planned_poses(conf: Table3Conf | str, seed: int) -> np.ndarray:
    """The KITTI poses ``(N, 4, 4)`` float64 of one town of ``conf`` without rendering any sensor.

    The world, route and ego track ``data_synth`` builds before it renders
    (the first steps of ``data_synth.build.plan``, traffic left out: it
    does not move the ego); a test checks them against a rendered town's
    ``poses/00.txt``. Costs about a second, not a render.
    """
    import data_synth
    from data_synth.build import STREAM, rng_for, world_and_route
    from data_synth.trajectory import drive_route

    conf = resolve_conf(conf, confs)
    cfg = data_synth.presets.get(conf.preset, **{**dict(conf.overrides), "seed": int(seed), "step": conf.step,
                                                  "frames": conf.frames})
    if cfg.route not in ("town-loop", "town-nested"):
        raise ValueError(f"conf.preset: planned poses need a town route, {conf.preset!r} drives {cfg.route!r}")
    world, route, _ = world_and_route(cfg)
    lane = world.info.get("lane_offset", cfg.world.lane_width / 2)
    track = drive_route(route, frames=cfg.frames, step=cfg.step, frame_rate=cfg.rate, lane_offset=lane,
                        cam_height=cfg.camera.height_m, rng=rng_for(cfg.seed, STREAM["track"], 0),
                        lateral_jitter=cfg.lateral_jitter)
    return track.kitti_poses()


def loop_queries(conf: Table3Conf | str) -> dict[int, int]:
    """Loop queries per test town of ``conf`` (its ground-truth rule on :func:`planned_poses`; nothing rendered)."""
    from dynlcd.groundtruth import loop_pairs

    conf = resolve_conf(conf, confs)
    return {int(s): int(loop_pairs(planned_poses(conf, int(s)), radius=conf.radius, min_gap=conf.min_gap,
                                   causal=True).n_loop_queries) for s in conf.test_seeds}


def _poses(conf: Table3Conf, ds, seed: int) -> tuple[np.ndarray, dict | None]:
    """The poses suppression and verification see: the ground truth, or the conf's noisy odometry."""
    truth = np.asarray(ds.poses_lidar, float)
    if conf.odometry is None:
        return truth, None
    odo, flipped = noisy_poses(truth, conf.odometry, seed=seed)
    return odo, {**pose_errors(truth, odo), "flipped": flipped.tolist()}


def _vocabulary(conf: Table3Conf, pipe, feats, trained: dict | None = None):
    """The NetVLAD layer every row of a town shares (:data:`NETVLAD`).

    ``trained`` is :func:`dynlcd.experiments.baseline_diagnosis.train`'s
    result for ``conf.train`` (its BEV layer at spacing 1 is used).
    """
    if conf.netvlad == "kmeans":
        return pipe.fit_vocabulary(feats)
    if conf.netvlad == "trained":
        from dynlcd.experiments import baseline_diagnosis as bd

        if trained is None or "bev/1" not in trained["layers"]:
            raise ValueError(f"trained: expected the layers of train conf {conf.train!r} with a 'bev/1' layer")
        if trained["config"].get("extractor") != pipe.config.extractor:
            raise ValueError(f"trained: the layer was trained on {trained['config'].get('extractor')!r} "
                             f"features, the town's are {pipe.config.extractor!r}")
        return bd.layer_from_state(trained["layers"]["bev/1"])
    raise ValueError(f"netvlad: expected one of {list(NETVLAD)}, got {conf.netvlad!r}")


def _trained(conf: Table3Conf, cache_dir=None, progress: bool = False, use_cache: bool = True) -> dict | None:
    """The conf's trained NetVLAD layers (:func:`dynlcd.experiments.baseline_diagnosis.train`, cached), or None."""
    if conf.train is None:
        return None
    from dynlcd.experiments import baseline_diagnosis as bd

    return bd.train(conf.train, cache_dir=cache_dir, progress=progress, use_cache=use_cache)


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


def _nearest(pix_from: np.ndarray, values: np.ndarray, pix_to: np.ndarray, default: float) -> np.ndarray:
    """The value of the nearest ``pix_from`` keypoint at each ``pix_to`` keypoint (``default`` without any)."""
    if not len(pix_to):
        return np.zeros(0)
    if not len(pix_from):
        return np.full(len(pix_to), default)
    from scipy.spatial import cKDTree

    _, j = cKDTree(np.asarray(pix_from, float)).query(np.asarray(pix_to, float))
    return np.asarray(values, float)[j]


def _query_copies(pipe, feats, cands, cfg) -> dict[int, dict]:
    """The rotated query copies verification will match for these candidates, made now where not made yet.

    ``{q: {key: FrameFeatures}}`` with ``("rot", k)`` keys for the ``k``-th
    rotation of ``feats.rotated`` (rotation search "all" or "lazy") and
    ``("at", degrees)`` keys for single rotations (rotation search
    "odometry"). They are the copies the unweighted verification makes, kept
    in ``feats``.
    """
    out: dict[int, dict] = {}
    if cfg.rotations == 1:
        return out
    odometry = pipe.uses_odometry(feats, cfg)
    for r in range(len(cands)):
        q = int(cands.queries[r])
        top = cands.indices[r, :cfg.verify_top]
        top = top[top >= 0]
        if not len(top):
            continue
        got = out.setdefault(q, {})
        if odometry:
            for j in top:
                a = pipe.odometry_angle(feats.poses_lidar, q, int(j), cfg)
                if a != 0.0:
                    got[("at", float(a))] = pipe.query_rotation_at(feats, q, a, cfg)
        else:
            for k, rf in enumerate(pipe.query_rotations(feats, q, cfg)[1:], start=1):
                got[("rot", k)] = rf
    return out


def _verification_features(feats, w: list[np.ndarray], copies: dict[int, dict], copy_weights):
    """A copy of ``feats`` whose keypoints carry verification weights (fresh caches, nothing made on demand).

    ``w`` are the row's raw weights per frame; ``copies`` the rotated query
    copies verification will read (:func:`_query_copies`); ``copy_weights(q,
    copy, w_q)`` gives a copy's raw weights. Every frame and its copies are
    normalised by the frame's own median positive weight
    (:func:`verification_weights`).
    """
    from dynlcd.pipeline.features import SequenceFeatures

    frames = [dataclasses.replace(f, weight=verification_weights(wi)) for f, wi in zip(feats, w, strict=True)]
    rotated: dict[int, list] = {}
    rotated_at: dict[tuple[int, float], Any] = {}
    for q, got in copies.items():
        pos = np.asarray(w[q], float)[np.asarray(w[q]) > 0]
        med = float(np.median(pos)) if len(pos) else 1.0

        def weigh(rf, q=q, med=med):
            return dataclasses.replace(rf, weight=np.minimum(1.0, np.asarray(copy_weights(q, rf, w[q]), float) / med))

        rot = sorted((k[1], rf) for k, rf in got.items() if k[0] == "rot")
        if rot:
            rotated[q] = [frames[q], *(weigh(rf) for _, rf in rot)]
        for k, rf in got.items():
            if k[0] == "at":
                rotated_at[(q, k[1])] = weigh(rf)
    return SequenceFeatures(frames, rotated=rotated, angles=feats.angles, extraction=feats.extraction,
                            poses_lidar=feats.poses_lidar, rotated_at=rotated_at)


def _town(conf: Table3Conf, seed: int, constant: float | None, progress: bool, trained: dict | None = None) -> dict:
    """Per-query results of every row on one test town (JSON-ready)."""
    from dynlcd import metrics as M
    from dynlcd.groundtruth import loop_pairs

    rows = set(conf.rows)
    pipe = _pipeline(conf)
    pipe.progress = progress
    ds, meta = town_data(conf, seed)
    truth = loop_pairs(ds.poses, radius=conf.radius, min_gap=conf.min_gap, causal=True)
    base_cfg = pipe.config
    feats = pipe.extract(ds)                    # SequenceFeatures: owns the pair-check cache of this town
    poses, odometry = _poses(conf, ds, seed)
    feats.poses_lidar = poses
    layer = _vocabulary(conf, pipe, feats, trained)      # shared by every row
    churned = {int(e["instance"]) for e in meta.get("semi_static_events", [])}
    kp = [keypoint_labels(ds[i], pipe.bev_config, f.pix, churned) for i, f in enumerate(feats)]
    cells_of = functools.lru_cache(maxsize=8)(lambda q: label_cells(ds[q], pipe.bev_config, churned))

    def oracle_w(k: dict, name: str) -> np.ndarray:
        bad = {"oracle-moving": k["moving"], ORACLE: k["moving"] | k["churn"],
               "oracle-all": k["moving"] | k["churn"] | k["vehicle_person"]}[name]
        return (~bad).astype(float)

    weights: dict[str, list[np.ndarray]] = {"baseline": [np.ones(len(f)) for f in feats]}
    for v in SUPPRESSION:                        # fused always: the controls and the weight statistics use it
        if v in rows or v == "fused":
            weights[v] = pipe.suppress(feats, variant=v)
    if "constant" in rows:
        if constant is None:
            raise ValueError("constant: the constant row needs the validation towns' median weight")
        weights["constant"] = [np.full(len(f), float(constant)) for f in feats]
    if "shuffled" in rows:                       # each frame's fused weights on a seeded permutation of its keypoints
        weights["shuffled"] = [w[np.random.default_rng([seed, i, 0x5F]).permutation(len(w))]
                               for i, w in enumerate(weights["fused"])]
    for name in ORACLES:
        weights[name] = [oracle_w(k, name) for k in kp]
    k1 = max(1, math.ceil(0.01 * len(ds)))

    def copy_weights(src):
        """Raw weights of a rotated query copy: an oracle labels it from the scan, a suppressor's is the nearest."""
        if src in ORACLES:
            return lambda q, rf, wq: oracle_w(labels_at(cells_of(q), rf.pix), src)
        return lambda q, rf, wq: _nearest(feats[q].pix, wq, rf.pix, 1.0)

    def evaluate(feats_, w, ransac_src=None):
        g = pipe.describe(feats_, w, netvlad=layer)
        cands = pipe.retrieve(g)
        out = _per_query_retrieval(cands, truth, k1)
        vf = feats_
        if ransac_src is not None:   # the row's weights in verification too: its own features and pair checks
            vf = _verification_features(feats_, w, _query_copies(pipe, feats_, cands, base_cfg),
                                        copy_weights(ransac_src))
        for thr in conf.thresholds:   # the pair checks are cached in vf: only the acceptance rule changes
            ransac = dataclasses.replace(base_cfg.ransac, min_inliers=int(thr))
            res = pipe.verify(vf, cands, config={"ransac": ransac})
            s, c, _ = M.per_query(res.best, res.score, truth, queries=cands.queries)
            out[f"ver{thr}_s"], out[f"ver{thr}_c"] = s, c
            out[f"ver{thr}_tier"] = res.tiers[:, 0].astype(int)
        return out

    results = {}
    for name in conf.rows:
        if name == "no-traffic":
            continue
        if name in RANSAC_OF:
            results[name] = evaluate(feats, weights[RANSAC_OF[name]], RANSAC_OF[name])
        else:
            results[name] = evaluate(feats, weights[name])
    if "no-traffic" in rows:  # the same town and poses without traffic or churn (LiDAR only: the baseline needs no image)
        ds0, _ = town_data(conf, seed, dynamic_ratio=0.0, parked_churn=False, write_images=False)
        feats0 = pipe.extract(ds0)              # its own pair-check cache
        feats0.poses_lidar = poses
        results["no-traffic"] = evaluate(feats0, [np.ones(len(f)) for f in feats0])
    n_kp = sum(len(f) for f in feats)
    cat = {k: (np.concatenate([x[k] for x in kp]) if kp else np.zeros(0, bool)) for k in ("moving", "churn",
                                                                                          "vehicle_person")}
    dyn = cat["moving"] | cat["churn"]
    auc = {v: {"moving": label_auc(cat["moving"], 1 - np.concatenate(weights[v])),
               "moving+churn": label_auc(dyn, 1 - np.concatenate(weights[v]))} for v in SUPPRESSION if v in weights}
    fused = np.concatenate(weights["fused"]) if n_kp else np.zeros(0)
    w_spread = {v: float(np.median([w.std() for w in weights[v] if len(w)])) for v in SUPPRESSION if v in weights}
    q25, q50, q75 = (np.percentile(fused, [25, 50, 75]) if len(fused) else (np.nan,) * 3)
    return {
        "auc": auc, "weight_spread": w_spread,
        "fused_weights": {"median": float(q50), "q25": float(q25), "q75": float(q75), "keypoints": int(len(fused))},
        "constant": None if constant is None else float(constant),
        "odometry": odometry,
        "seed": seed, "frames": len(ds), "loop_queries": int(truth.n_loop_queries),
        "queries": int(len(results["baseline"]["has"])), "k1": k1,
        "moving_share_points": meta["dynamic_share_measured"], "paper_pixel_share": meta.get("paper_dynamic_pixel_share"),
        "churn_events": len(churned), "keypoints": n_kp,
        "moving_keypoint_share": float(cat["moving"].sum() / max(n_kp, 1)),
        "churn_keypoint_share": float((cat["churn"] & ~cat["moving"]).sum() / max(n_kp, 1)),
        "dynamic_keypoint_share": float(dyn.sum() / max(n_kp, 1)),
        "vehicle_person_keypoint_share": float((cat["vehicle_person"] | dyn).sum() / max(n_kp, 1)),
        "extractor": pipe.config.extractor,
        "rows": {k: {m: np.asarray(v).tolist() for m, v in r.items()} for k, r in results.items()},
    }


def _validation(conf: Table3Conf, progress: bool) -> dict:
    """The fused weights on the validation towns: their median is the ``constant`` row's weight."""
    pipe = _pipeline(conf)
    pipe.progress = progress
    pooled, per = [], []
    frames = conf.frames if conf.val_frames is None else conf.val_frames
    for seed in conf.val_seeds:
        ds, _ = town_data(dataclasses.replace(conf, frames=frames), int(seed))
        feats = pipe.extract(ds, rotated=False)      # never queried: no rotated copies
        poses, _ = _poses(conf, ds, int(seed))
        w = np.concatenate(pipe.suppress(feats, poses, variant="fused") or [np.zeros(0)])
        pooled.append(w)
        per.append({"seed": int(seed), "frames": len(ds), "keypoints": int(len(w)),
                    "median": float(np.median(w)) if len(w) else float("nan")})
    w = np.concatenate(pooled) if pooled else np.zeros(0)
    if not len(w):
        raise ValueError(f"val_seeds {conf.val_seeds}: the validation towns gave no keypoints")
    q25, q50, q75 = np.percentile(w, [25, 50, 75])
    return {"median": float(q50), "q25": float(q25), "q75": float(q75), "keypoints": int(len(w)), "towns": per}


def _key_conf(conf: Table3Conf) -> Table3Conf:
    """What a cached town depends on besides its seed: the conf without the seed list and bootstrap count."""
    return dataclasses.replace(conf, test_seeds=(), n_boot=0)


def validation(conf: Table3Conf | str, *, cache_dir=None, progress: bool = False, use_cache: bool = True) -> dict:
    """The validation towns' fused-weight statistics (cached; ``median`` is the constant row's weight).

    Keyed by what the weights depend on: the world (preset, overrides,
    step, validation seeds and frames), the pipeline, the poses given to the
    suppressor, the library and ``data_synth``'s code.
    """
    conf = resolve_conf(conf, confs)
    import data_synth
    from data_synth.build import code_version

    key = {"preset": conf.preset, "overrides": conf.overrides, "step": conf.step, "pipeline": conf.pipeline,
           "frames": conf.frames if conf.val_frames is None else conf.val_frames, "val_seeds": conf.val_seeds,
           "data_root": conf.data_root, "odometry": conf.odometry}
    return cached("table3-validation", key, functools.partial(_validation, conf, progress), inputs=inputs(conf),
                  cache_dir=cache_dir, use_cache=use_cache, extra=(data_synth.__version__, code_version()))


def town(conf: Table3Conf | str, seed: int | None = None, *, cache_dir=None, progress: bool = False,
         use_cache: bool = True) -> dict:
    """Per-query results of every row on one town of ``conf`` (cached; JSON-ready).

    The cache key is the conf without its seed list and bootstrap count, plus
    the seed, the library code and ``data_synth``'s code: a town is computed
    once whichever conf (one town or several) asks for it. ``seed`` defaults
    to the conf's only seed. The constant row's weight comes from
    :func:`validation` (cached). Module-level, so a sweep can ship it to Dask workers.
    """
    conf = resolve_conf(conf, confs)
    if seed is None:
        if len(conf.test_seeds) != 1:
            raise ValueError(f"seed: the conf has {len(conf.test_seeds)} test seeds {conf.test_seeds}; name one")
        seed = conf.test_seeds[0]
    import data_synth
    from data_synth.build import code_version

    def compute():
        constant = None
        if "constant" in conf.rows:
            constant = validation(conf, cache_dir=cache_dir, progress=progress, use_cache=use_cache)["median"]
        trained = _trained(conf, cache_dir=cache_dir, progress=progress, use_cache=use_cache)
        return _town(conf, int(seed), constant, progress, trained)

    return cached("table3-town", _key_conf(conf), compute, inputs=inputs(conf), cache_dir=cache_dir,
                  use_cache=use_cache, extra=(int(seed), data_synth.__version__, code_version(), _train_key(conf)))


def _train_key(conf: Table3Conf) -> dict | None:
    """The training conf itself (not only its name) for a town's cache key."""
    if conf.train is None:
        return None
    from dynlcd.experiments import baseline_diagnosis as bd

    return dataclasses.asdict(bd.train_confs[conf.train])


def inputs(conf: Table3Conf) -> list:
    """The files a town's result reads besides what ``data_synth`` renders: the ALIKE weights, a poses file."""
    poses = dict(conf.overrides).get("poses_path")
    return [*weights_inputs(conf.data_root), *([poses] if poses else [])]


# --------------------------------------------------------------------------- statistics

def label_auc(labels: np.ndarray, score: np.ndarray) -> float:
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
        if name in row_names(result):
            d = pool_towns(result["towns"], name)
            out[name] = M.pr_curve(d[f"{metric}_s"], d[f"{metric}_c"], d["has"])
    return out


def per_town(result: dict, rows=("baseline", "fused", ORACLE), metric: str = "ver25") -> Table:
    """AP and F1max per town and row (the verified metric at the first threshold by default)."""
    from dynlcd import metrics as M

    out = []
    for t in result["towns"]:
        r = {"seed": t["seed"], "loop queries": t["loop_queries"], "queries": t["queries"],
             "moving points": t["moving_share_points"], "paper pixel share": t["paper_pixel_share"]}
        for name in rows:
            d = pool_towns([t], name)
            s, c, h = d[f"{metric}_s"], d[f"{metric}_c"], d["has"]
            r[f"AP {name}"] = M.average_precision(s, c, h)
            r[f"F1max {name}"] = M.f1_max(s, c, h)
        out.append(r)
    return Table(out)


def metric_fns(thresholds):
    """Table 3's metrics by name: ``{name: f(scores, correct, has_loop) -> float}``, verified AP at each threshold."""
    from dynlcd import metrics as M

    def ap(prefix):
        return lambda d, ix: M.average_precision(d[f"{prefix}_s"][ix], d[f"{prefix}_c"][ix], d["has"][ix])

    fns = {"AP (similarity)": ap("sim"),
           "R@1": lambda d, ix: float(d["r1"][ix].sum() / max(d["has"][ix].sum(), 1)),
           "R@1%": lambda d, ix: float(d["rk"][ix].sum() / max(d["has"][ix].sum(), 1))}
    for thr in thresholds:
        fns[verified(thr)] = ap(f"ver{thr}")
    return fns


def verified(threshold: int) -> str:
    """The name of the verified-AP metric at one inlier threshold."""
    return f"AP (verified, {int(threshold)} inliers)"


def row_names(result: dict) -> list[str]:
    """The rows present in every town, in ``ROWS`` order."""
    return [r for r in ROWS if all(r in t["rows"] for t in result["towns"])]


def mid_high_precision(curve, r_max: float) -> float:
    """Interpolated precision (best precision at recall >= r) averaged over r in [r_max / 2, r_max] (Fig. 8)."""
    grid = np.linspace(0.5 * r_max, r_max, 21)
    rec, prec = np.nan_to_num(np.asarray(curve.recall, float)), np.asarray(curve.precision, float)
    return float(np.mean([prec[rec >= r].max() if (rec >= r).any() else 0.0 for r in grid]))


def pool_towns(towns: list[dict], row: str) -> dict:
    """One row's per-query arrays of every town, concatenated (the pooled test set the metrics are computed on)."""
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


def _samples(result: dict) -> list[np.ndarray]:
    n = int(sum(t["queries"] for t in result["towns"]))
    return _paired.resamples(n, int(result["conf"]["n_boot"]), seed=0)


class _Resampled:
    """The rows of one result pooled over its towns, and each row's metrics on its resamples computed once.

    :func:`summary` and :func:`compare` share one while :func:`assemble`
    makes the tables: the baseline's resampled AP, for one, is in every
    comparison and in the summary, and is the same number each time.
    """

    def __init__(self, result: dict):
        self.towns = result["towns"]
        self.fns = metric_fns(result["conf"]["thresholds"])
        self.samples = _samples(result)
        self._at = {id(ix): k for k, ix in enumerate(self.samples)}
        self._pooled: dict[str, dict] = {}
        self._memo: dict[tuple[str, str], dict[int, float]] = {}

    def pooled(self, row: str) -> dict:
        """:func:`pool_towns` of ``row``, made once."""
        if row not in self._pooled:
            self._pooled[row] = pool_towns(self.towns, row)
        return self._pooled[row]

    def metric(self, row: str, m: str):
        """``ix -> fns[m](pooled(row), ix)``, remembered for the resamples (anything else computed as asked)."""
        f, d, seen = self.fns[m], self.pooled(row), self._memo.setdefault((row, m), {})

        def value(ix):
            k = self._at.get(id(ix))
            if k is None or self.samples[k] is not ix:
                return f(d, ix)
            if k not in seen:
                seen[k] = f(d, ix)
            return seen[k]

        return value


def summary(result: dict, resampled: _Resampled | None = None) -> Table:
    """One row per Table 3 row: every metric pooled over the towns, AP with its 95 % bootstrap interval, counts.

    ``resampled`` (:class:`_Resampled` of ``result``) shares the resampled metrics with :func:`compare`.
    """
    thr = result["conf"]["thresholds"]
    rs = _Resampled(result) if resampled is None else resampled
    fns, samples = rs.fns, rs.samples
    rows = []
    for name in row_names(result):
        d = rs.pooled(name)
        ix = np.arange(len(d["has"]))
        r: dict[str, Any] = {"row": name, "queries": int(len(d["has"])), "loop queries": int(d["has"].sum())}
        for m, f in fns.items():
            r[m] = f(d, ix)
            if m.startswith("AP"):
                g = rs.metric(name, m)
                boot = np.array([g(s) for s in samples], float)
                boot = boot[np.isfinite(boot)]
                r[f"{m} low"], r[f"{m} high"] = (np.percentile(boot, [2.5, 97.5]).tolist() if len(boot)
                                                 else (float("nan"),) * 2)
        for t in thr:   # wrong places accepted: non-loop queries whose best candidate passed RANSAC
            r[f"false verified @{t}"] = int(((np.asarray(d[f"ver{t}_tier"]) >= 1) & ~d["has"]).sum())
        r["non-loop queries"] = int((~d["has"]).sum())
        rows.append(r)
    return Table(rows)


def compare(result: dict, pairs: Sequence[tuple[str, str]],
            resampled: _Resampled | None = None) -> tuple[Table, dict]:
    """``b - a`` for each pair of rows and metric: paired-bootstrap rows, and the resampled values by (a, b, metric).

    Memoised per assembled result (its ``key``) and pairs: a page asks for
    the same comparisons several times. ``resampled`` (:class:`_Resampled`
    of ``result``) shares the resampled metrics with :func:`summary`.
    """
    pairs = [(str(a), str(b)) for a, b in pairs]
    if result.get("key") is None:
        out = _compare_now(result, pairs, resampled)
    else:
        out = cache.memo("table3_compare", {"result": result["key"], "pairs": pairs},
                         lambda: _compare_now(result, pairs, resampled), inputs=[], maxsize=64)
    return Table([dict(r) for r in out[0]]), dict(out[1])


def _compare_now(result: dict, pairs: Sequence[tuple[str, str]],
                 resampled: _Resampled | None = None) -> tuple[Table, dict]:
    rs = _Resampled(result) if resampled is None else resampled
    samples = rs.samples
    have = set(row_names(result))
    n = int(sum(t["queries"] for t in result["towns"]))
    rows, boots = [], {}
    for a, b in pairs:
        if a not in have or b not in have:
            continue
        for m in rs.fns:
            res = _paired.paired(rs.metric(a, m), rs.metric(b, m), n, samples)
            boots[(a, b, m)] = res.pop("boot")
            rows.append({"row": b, "against": a, "metric": m, "diff": res["diff"], "low": res["low"],
                         "high": res["high"], "p": res["p"], "significant": bool(res["low"] > 0 or res["high"] < 0),
                         "queries": n, "loop queries": int(rs.pooled(a)["has"].sum())})
    return Table(rows), boots


#: the control contrasts shown beside the verdict (a, b: b - a)
CONTRASTS = (("constant", "fused"), ("shuffled", "fused"), ("fused", "fused+ransac"),
             ("oracle-all", "oracle-all+ransac"), (ORACLE, "no-traffic"))


def against_baseline(result: dict) -> list[tuple[str, str]]:
    """The ``(baseline, row)`` pairs of every other row present in ``result`` (what :func:`compare` judges)."""
    return [("baseline", r) for r in row_names(result)[1:]]


def differences(result: dict, resampled: _Resampled | None = None) -> Table:
    """Row minus baseline for every metric, with paired-bootstrap 95 % intervals and p-values over queries.

    ``resampled`` (:class:`_Resampled` of ``result``) shares the resampled metrics with :func:`summary`.
    """
    return compare(result, against_baseline(result), resampled)[0]


def contrasts(result: dict) -> Table:
    """The control contrasts (``CONTRASTS``), ``row - against``, with paired-bootstrap intervals."""
    return compare(result, CONTRASTS)[0]


def recovered(result: dict, row: str = "fused", oracle: str = ORACLE) -> Table:
    """Per metric: the share of the oracle's gain that ``row`` recovers, ``(row - base) / (oracle - base)``.

    The interval is the percentile interval over the same paired resamples,
    keeping those where the oracle gains (``kept``); it is shown only where
    the oracle's gain is significant (a share of no gain means nothing).
    """
    d, boots = compare(result, against_baseline(result))
    out = []
    for m in dict.fromkeys(d.column("metric") if len(d) else []):
        o = d.where(row=oracle, metric=m)
        f = d.where(row=row, metric=m)
        if not o or not f:
            continue
        r = _paired.ratio(boots[("baseline", row, m)], boots[("baseline", oracle, m)], f[0]["diff"], o[0]["diff"])
        ok = o[0]["low"] > 0
        out.append({"metric": m, "row": row, "oracle": oracle, "share": r["ratio"] if ok else float("nan"),
                    "low": r["low"] if ok else float("nan"), "high": r["high"] if ok else float("nan"),
                    "kept": r["kept"], "oracle significant": bool(ok)})
    return Table(out)


def _fmt(d: Mapping) -> str:
    return f"{d['diff']:+.3f} [{d['low']:+.3f}, {d['high']:+.3f}]"


def metric_verdicts(diffs: Table, row: str = "fused", gate: str | None = None) -> Table:
    """The verdict rule, metric by metric at the 95 % level (the module docstring; repair 1 included).

    Parameters
    ----------
    diffs : Table
        :func:`differences` rows (``row``, ``metric``, ``diff``, ``low``, ``high``).
    row : str
        The judged row (``fused`` or ``fused+ransac``).
    gate : str, optional
        Its oracle; default :data:`GATES` ``[row]``.
    """
    gate = GATES[row] if gate is None else gate
    out = []
    for m in dict.fromkeys(diffs.column("metric") if len(diffs) else []):
        o, f = diffs.where(row=gate, metric=m), diffs.where(row=row, metric=m)
        if not o or not f:
            continue
        o, f = o[0], f[0]
        if f["high"] < 0:
            v = f"differs ({row} significantly worse than the baseline)"
        elif not o["low"] > 0:
            v = "not testable (oracle gain not significant)"
        elif f["low"] > 0:
            v = f"reproduced ({row} gain significant)"
        else:
            v = f"differs (no significant {row} gain)"
        out.append({"metric": m, "row": row, "oracle - baseline": _fmt(o), f"{row} - baseline": _fmt(f), "verdict": v})
    return Table(out)


def family_verdict(diffs: Table, thresholds: Sequence[int], row: str = "fused", gate: str | None = None,
                   alpha: float = ALPHA) -> dict:
    """The scorecard's verdict: verified AP at every threshold, Holm-corrected (repair 2 of the module docstring).

    Returns
    -------
    dict
        ``status`` ("reproduced", "differs" or "not testable"), ``why``, and
        ``tests``: per threshold the oracle's and the row's difference,
        interval and Holm-adjusted p-value.
    """
    gate = GATES[row] if gate is None else gate
    ms = [verified(t) for t in thresholds]
    o_rows = [diffs.where(row=gate, metric=m) for m in ms]
    f_rows = [diffs.where(row=row, metric=m) for m in ms]
    if not all(o_rows) or not all(f_rows):
        raise ValueError(f"diffs: expected rows {row!r} and {gate!r} at every metric {ms}")
    o: list[dict] = [x[0] for x in o_rows]
    f: list[dict] = [x[0] for x in f_rows]
    po, pf = _paired.holm([x["p"] for x in o]), _paired.holm([x["p"] for x in f])
    tests = [{"threshold": int(t), "oracle": _fmt(a), "oracle p (Holm)": float(pa), row: _fmt(b),
              f"{row} p (Holm)": float(pb)} for t, a, b, pa, pb in zip(thresholds, o, f, po, pf, strict=True)]
    worse = [t for t, b, p in zip(thresholds, f, pf, strict=True) if p <= alpha and b["diff"] < 0]
    o_gain = [t for t, a, p in zip(thresholds, o, po, strict=True) if p <= alpha and a["diff"] > 0]
    f_gain = [t for t, b, p in zip(thresholds, f, pf, strict=True) if p <= alpha and b["diff"] > 0]
    at = ", ".join(str(t) for t in worse)
    if worse:
        return {"status": "differs", "tests": tests,
                "why": f"{row} significantly worse than the baseline at {at} inliers (Holm over {len(ms)} thresholds)"}
    if not o_gain:
        return {"status": "not testable", "tests": tests,
                "why": f"the oracle's gain is significant at no inlier threshold (Holm over {len(ms)} thresholds): "
                       "the benchmark cannot show a suppression gain"}
    both = [t for t in f_gain if t in o_gain]
    if both:
        return {"status": "reproduced", "tests": tests, "why": ""}
    return {"status": "differs", "tests": tests,
            "why": f"the oracle gains significantly at {', '.join(map(str, o_gain))} inliers, {row} does not "
                   f"(Holm over {len(ms)} thresholds)"}


# --------------------------------------------------------------------------- claims

#: scorecard status of a verdict status
STATUS = {"reproduced": "reproduced", "differs": "differs", "not testable": "not reproducible here"}


def paper_item(paper: Mapping[str, str] | None, item: str) -> str:
    """The paper's value of one ``book/claims.yml`` item: from ``paper`` when given, else read from the inventory."""
    if paper is not None:
        return str(paper[item])
    from dynlcd.scorecard import paper_value

    return paper_value("001", item)


def describe_data(result: dict) -> tuple[str, str]:
    """``(data, settings)`` strings of a result for a scorecard claim."""
    c, towns = result["conf"], result["towns"]
    n_loop = sum(t["loop_queries"] for t in towns)
    n = sum(t["queries"] for t in towns)
    data = f"data_synth {c['preset']} towns calibrated to KITTI (synthetic), not KITTI-360-00"
    settings = (f"seeds {tuple(c['test_seeds'])}, {towns[0]['frames']} frames every {c['step']} m per town "
                f"({n_loop} loop queries of {n} queries), pipeline {c['pipeline']} ({towns[0]['extractor']}), "
                f"NetVLAD {c['netvlad']}{_trained_on(c)}, GT {c['radius']} m / {c['min_gap']} frames causal, "
                f"paired bootstrap {c['n_boot']}, inlier thresholds {tuple(c['thresholds'])}")
    return data, settings


def _trained_on(c: Mapping) -> str:
    """`` on towns (211, 212)`` for a conf dict with a trained NetVLAD, else ``""``."""
    if c.get("train") is None:
        return ""
    from dynlcd.experiments import baseline_diagnosis as bd

    tc = bd.train_confs[c["train"]]
    return f" (triplet-trained on {tc.preset} towns {tuple(tc.seeds)}, no traffic)"


def verdicts(result: dict, paper: Mapping[str, str] | None = None) -> Table:
    """Every scorecard claim of Table 3 and Fig. 8 from one :func:`main` result (the notebook records them).

    Parameters
    ----------
    result : dict
        :func:`main` / :func:`assemble` output (the high-dynamic level: the
        paper's Table 3 is on its high-dynamic sequence 00).
    paper : mapping, optional
        The paper's values by ``book/claims.yml`` item (default: read from it).

    Returns
    -------
    Table
        One row per claim: ``paper``, ``item``, ``paper_value``, ``ours``,
        ``data``, ``settings``, ``status`` (a scorecard status), ``why``.
    """
    data, settings = describe_data(result)
    summ, diffs = result["summary"], result["differences"]
    thr = [int(t) for t in result["conf"]["thresholds"]]
    main_m = verified(thr[0])
    ap = {r["row"]: r for r in summ}
    why_data = "synthetic towns instead of KITTI-360-00 (not available here); absolute values are not comparable"

    def ap_text(row):
        r = ap[row]
        return (f"{r[main_m]:.3f} [{r[main_m + ' low']:.3f}, {r[main_m + ' high']:.3f}] ({main_m}, "
                f"{r['loop queries']} loop queries of {r['queries']})")

    out = [dict(item="Table 3, baseline, AP", paper_value=paper_item(paper, "Table 3, baseline AP (KITTI-360-00)"),
                ours=ap_text("baseline"), status="differs", why=why_data),
           dict(item="Table 3, fused, AP", paper_value=paper_item(paper, "Table 3, fused AP (KITTI-360-00)"),
                ours=ap_text("fused"), status="differs", why=why_data)]
    fam = family_verdict(diffs, thr)
    ctrl = contrasts(result)
    c_text = "; ".join(f"fused - {r['against']} {_fmt(r)}" for r in ctrl
                       if r["row"] == "fused" and r["metric"] == main_m)
    gains = "; ".join(f"{t['threshold']} inliers: fused {t['fused']} (Holm p {t['fused p (Holm)']:.3f}), oracle "
                      f"{t['oracle']} (Holm p {t['oracle p (Holm)']:.3f})" for t in fam["tests"])
    out.append(dict(item="Table 3: fusing both cues raises AP over the baseline (oracle-gated)",
                    paper_value="+0.050 AP (0.895 -> 0.945)", ours=gains + (f"; controls: {c_text}" if c_text else ""),
                    status=STATUS[fam["status"]], why=fam["why"]))
    for v in ("cross-path", "persistence"):
        d = diffs.where(row=v, metric=main_m)
        if d:
            out.append(dict(item=f"Table 3, {v} only, AP vs baseline",
                            paper_value=paper_item(paper, "Table 3, a single cue raises precision and loses some recall"),
                            ours=f"{_fmt(d[0])} ({main_m})", status="not reproducible here",
                            why="the paper's per-cue numbers are in a table image not available to us"))
    # Fig. 8: the fused PR curve steadier than both single cues at mid-to-high recall, gated like Table 3
    curves = pr_curves(result, f"ver{thr[0]}", rows=SUPPRESSION)
    if all(v in curves for v in SUPPRESSION):
        r_max = min(float(np.nanmax(curves[v].recall)) for v in SUPPRESSION)
        mhp = {v: mid_high_precision(curves[v], r_max) for v in SUPPRESSION}
        ok = all(mhp["fused"] > mhp[v] + 0.01 for v in ("cross-path", "persistence"))
        gated = fam["status"] == "not testable"
        status = "reproduced" if ok else ("not reproducible here" if gated else "differs")
        why = "" if ok else (("the benchmark cannot test suppression gains (Table 3 rule); " if gated else "")
                             + "fused not above both single cues")
        out.append(dict(item="Fig. 8: fused PR curve steadier than single cues at mid-to-high recall",
                        paper_value=paper_item(paper, "Fig. 8, PR curves of the ablation"),
                        ours=", ".join(f"{v} {p:.3f}" for v, p in mhp.items())
                        + f" (interpolated precision, recall {r_max / 2:.2f}-{r_max:.2f}, {main_m})",
                        status=status, why=why))
    out.append(dict(item="Sec. 3.2: KITTI-360-09 headroom (baseline precision 96.8 %, +1.5 %)",
                    paper_value=paper_item(paper, "Sec. 3.2, headroom on KITTI-360-09"), ours="not run",
                    status="not reproducible here", why="KITTI-360 is not available on this machine", data="—",
                    settings="—"))
    return Table({"paper": "001", "data": data, "settings": settings, **c} for c in out)


#: the paper's Table 3 numbers on KITTI-360-00 we can read (the rest is in a table image)
PAPER_AP = {"baseline": "0.895", "fused": "0.945", "cross-path": "table image only", "persistence": "table image only"}


def _cell(r: Mapping, m: str) -> str:
    return f"{r[m]:.3f} [{r[m + ' low']:.3f}, {r[m + ' high']:.3f}]" if f"{m} low" in r else f"{r[m]:.3f}"


def side_by_side(results: Mapping[str, dict], metrics: Sequence[str] | None = None) -> Table:
    """The paper's Table 3 beside ours at each level: one row per Table 3 row, AP with its interval.

    Parameters
    ----------
    results : mapping
        Level name -> :func:`main` result (e.g. ``{"kitti-like": ..., "high-dynamic": ...}``).
    metrics : sequence of str, optional
        Default: AP on similarity and verified AP at the first threshold.
    """
    first = next(iter(results.values()))
    ms = list(metrics) if metrics is not None else ["AP (similarity)", verified(first["conf"]["thresholds"][0])]
    out = []
    for name in ROWS:
        if not any(name in row_names(r) for r in results.values()):
            continue
        row: dict[str, Any] = {"row": LABELS[name], "paper AP, KITTI-360-00": PAPER_AP.get(name, "—")}
        for level, r in results.items():
            s = r["summary"].where(row=name)
            for m in ms:
                row[f"{level}: {m}"] = _cell(s[0], m) if s else "—"
        out.append(row)
    return Table(out)


def headline(results: Mapping[str, dict]) -> str:
    """The Result box's note: per level, the key numbers with intervals and counts, and the verdict."""
    lines = []
    for level, r in results.items():
        thr = [int(t) for t in r["conf"]["thresholds"]]
        m = verified(thr[0])
        s = {x["row"]: x for x in r["summary"]}
        d = r["differences"]
        n_loop, n = s["baseline"]["loop queries"], s["baseline"]["queries"]

        def gain(row, metric=m, d=d):
            g = d.where(row=row, metric=metric)
            return _fmt(g[0]) if g else "—"

        fam = family_verdict(d, thr)
        parts = [f"**{level}** ({len(r['towns'])} towns, {n_loop} loop queries of {n}): {m} baseline "
                 f"{_cell(s['baseline'], m)}, fused {_cell(s['fused'], m)}; gain over the baseline: fused "
                 f"{gain('fused')}, oracle (moving + churned) {gain(ORACLE)}"]
        if "oracle-all+ransac" in s:
            parts.append(f"every vehicle and person removed from NetVLAD and RANSAC {gain('oracle-all+ransac')}")
        if "constant" in s:
            c = contrasts(r).where(row="fused", against="constant", metric="AP (similarity)")
            if c:
                parts.append(f"on similarity AP fused {gain('fused', 'AP (similarity)')} and a constant weight "
                             f"{gain('constant', 'AP (similarity)')} (fused − constant {_fmt(c[0])})")
        verdict = fam["status"] + (f" — {fam['why']}" if fam["why"] else "")
        lines.append("; ".join(parts) + f". Verdict over {len(thr)} inlier thresholds (Holm): {verdict}.")
    return "\n\n".join(lines)


# --------------------------------------------------------------------------- running

def assemble(conf: Table3Conf | str, towns: list[dict]) -> dict:
    """The pooled tables of ``conf`` from its towns' results (:func:`town`, in ``conf.test_seeds`` order)."""
    conf = resolve_conf(conf, confs)
    got = [int(t["seed"]) for t in towns]
    if got != [int(s) for s in conf.test_seeds]:
        raise ValueError(f"towns: expected the seeds {list(conf.test_seeds)} in order, got {got}")
    result: dict[str, Any] = {"conf": dataclasses.asdict(conf), "towns": list(towns)}
    # page 28 asks for the same tables several times (Table 3, Fig. 7, Table 2, the real-time check):
    # the bootstrap runs once per (conf, towns) in a process
    result["key"] = cache.key("table3_tables", conf, inputs=[], extra=[towns]).digest
    tables = cache.memo("table3_tables", conf, lambda: _tables(result), inputs=[], extra=[towns], maxsize=16)
    result["summary"], result["differences"] = (Table([dict(r) for r in t]) for t in tables)
    result["verdicts"] = Table([*metric_verdicts(result["differences"]),
                                *(metric_verdicts(result["differences"], "fused+ransac")
                                  if "fused+ransac" in row_names(result) else [])])
    return result


def _tables(result: dict) -> tuple[Table, Table]:
    """:func:`summary` and :func:`differences` of ``result``, sharing its resampled metrics."""
    rs = _Resampled(result)
    return summary(result, rs), differences(result, rs)


def _town_task(conf: Table3Conf, **kwargs) -> dict:
    """One sweep task: the town of a one-town conf, as a row ``{"town": result}``."""
    return {"town": town(conf, **kwargs)}


def _train_task(conf: Table3Conf, **kwargs) -> dict:
    """One sweep task: the trained NetVLAD of a conf, cached (a row ``{"train": conf.train}``)."""
    _trained(conf, **kwargs)
    return {"train": conf.train}


def _validation_task(conf: Table3Conf, **kwargs) -> dict:
    """One sweep task: the validation statistics of a conf, as a row ``{"validation": result}``."""
    return {"validation": validation(conf, **kwargs)}


def run(conf_list: Sequence[Table3Conf | str], *, client=None, cache_dir=None, progress: bool = False,
        use_cache: bool = True) -> list[dict]:
    """Several Table 3 runs as one sweep: trained NetVLAD and validation towns first, then every (conf, town) task.

    With ``client`` (a ``distributed.Client``, :func:`dynlcd.parallel.client`)
    the tasks run as Dask tasks; each is cached on its own, so an interrupted
    run resumes. The results equal the serial ones (``client=None``).
    """
    cs = [resolve_conf(c, confs) for c in conf_list]
    kw = {"cache_dir": cache_dir, "use_cache": use_cache}
    trains = {c.train: c for c in cs if c.train is not None}
    if trains and use_cache:  # the trained layers, once each, before the towns that read them
        sweep(_train_task, list(trains.values()), client=client, progress=progress, columns=(), **kw)
    vals = {json.dumps(_val_key(c), sort_keys=True, default=str): c for c in cs if "constant" in c.rows}
    if vals and use_cache:  # the constant rows' weights, before the towns that need them (no task computes them twice)
        sweep(_validation_task, list(vals.values()), client=client, progress=progress, columns=(), **kw)
    tasks = [dataclasses.replace(c, test_seeds=(int(s),)) for c in cs for s in c.test_seeds]
    got = iter(sweep(_town_task, tasks, client=client, progress=progress, columns=(), **kw).column("town"))
    return [assemble(c, [next(got) for _ in c.test_seeds]) for c in cs]


def _val_key(conf: Table3Conf) -> tuple:
    return (conf.preset, conf.overrides, conf.step, conf.pipeline, conf.frames, conf.val_frames, conf.val_seeds,
            conf.data_root, conf.odometry)


def main(conf: Table3Conf | str = "smoke", *, client=None, cache_dir=None, progress: bool = False,
         use_cache: bool = True, **overrides) -> dict:
    """Run Table 3; returns ``{"conf", "towns", "summary", "differences", "verdicts"}``.

    Each town is cached separately (:func:`town`), so a longer run reuses
    the towns it shares; ``client`` runs the towns as Dask tasks (:func:`run`).
    """
    conf = resolve_conf(conf, confs, **overrides)
    return run([conf], client=client, cache_dir=cache_dir, progress=progress, use_cache=use_cache)[0]
