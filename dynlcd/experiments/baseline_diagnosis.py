"""Why the seed-001 baseline hardly recognises places (issue 29), and the bands of the paper's regime.

Seed 001 measures a NetVLAD baseline at AP 0.895 on KITTI-360 00 before it
asks whether dynamic-object suppression helps. A benchmark whose baseline
sits at AP 0.04-0.07 cannot answer that question, so this module asks first
*where* the baseline fails, stage by stage, on towns without traffic, and
then judges a benchmark against bands written down before it was measured.

Regime bands (:data:`REGIME_BANDS`, fixed before any regime preset was run)

- ``similarity_ap``: AP of the top-1 NetVLAD similarity, no traffic, pooled
  over the towns: at least 0.85;
- ``top5``: share of loop queries whose true place is among the first 5
  retrieved: at least 0.90;
- ``wrong_verified``: share of non-loop queries whose best candidate passes
  the geometric check at :data:`REGIME_INLIERS` inliers: at most 0.02;
- ``unrelated_inliers``: the median and the 90th percentile of the RANSAC
  inliers of unrelated synthetic pairs (more than 100 m apart) lie inside
  the range (min-max) of the real unrelated KITTI pairs
  (``dynlcd.experiments.calibration.REAL_PAIRS``);
- ``ground_roughness``: the median residual of the ground returns about their
  plane (:func:`dynlcd.experiments.calibration.ground_roughness`) is
  0.75-1.3 x the real scans' median;
- ``reverse_share``: the share of loop queries whose nearest true match was
  driven the other way is at most the largest such share among KITTI
  sequences 00, 02, 05, 06, 07 and 09 (08, almost all reverse, is the
  project's reverse-loop test case, not a street's typical revisit);
- ``spacing``: the median distance between frames is 0.75-1.3 x KITTI 00's.

The calibration bands of :data:`dynlcd.experiments.calibration.BANDS` stay
in force for every regime preset as well.

Stages measured per town (:func:`town`), every one on the same frames

- retrieval: the rank of the first true place among the NetVLAD candidates
  (top 1 / 5 / 25) and the AP of the top-1 similarity, for the BEV-branch
  descriptors (the pipeline's), the camera-branch descriptors at the same
  keypoints, and both (the two NetVLAD vectors concatenated);
- the vocabulary: NetVLAD with k-means centres on the town's own features
  (what Table 3 used) against NetVLAD trained with
  :func:`dynlcd.netvlad.train_triplet` on *other* towns (:func:`train`), as the
  paper trains on other sequences than it tests;
- the frame spacing: every frame (``step`` metres apart) against every n-th
  frame of the same drive (``subsample``);
- the revisit's direction: loop queries whose nearest true match was driven
  the same way, crossing, or the other way;
- verification: the RANSAC inliers of right and wrong retrieved pairs, of
  random unrelated pairs, against the real unrelated KITTI pairs and the
  real 08 reverse loop (:func:`real`).

Each town is rendered without traffic (no moving agents, every parking bay in
its first-visit state): what is measured is the static world and the
baseline, not suppression. Towns are cached one by one and run as
:func:`dynlcd.experiments.sweep` tasks (Dask with ``client=``).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import Table, cached, data_inputs, resolve_conf, weights_inputs

__all__ = ["DESCRIPTORS", "DIRECTIONS", "DiagnosisConf", "REAL_SEQUENCES", "REGIME_BANDS", "REGIME_INLIERS",
           "GroundConf", "TrainConf", "confs", "direction_table", "factor_rows", "factors", "ground", "ground_confs",
           "inlier_groups", "judge", "main", "real", "real_sequences", "regime",
           "result_text", "retrieval_table", "town", "train", "train_confs", "trained_layer", "verification_table",
           "wrong_places", "layer_from_state"]

log = logging.getLogger(__name__)

#: The regime bands: name -> (kind, low, high). ``"min"``: value >= low; ``"max"``: value <= high;
#: ``"ratio"``: low <= synthetic / real <= high; ``"range"``: low and high are the real min and max.
REGIME_BANDS: dict[str, tuple[str, float, float]] = {
    "similarity_ap": ("min", 0.85, math.inf),
    "top5": ("min", 0.90, math.inf),
    "wrong_verified": ("max", -math.inf, 0.02),
    "unrelated_inliers": ("range", math.nan, math.nan),
    "ground_roughness": ("ratio", 0.75, 1.3),
    "reverse_share": ("max", -math.inf, math.nan),
    "spacing": ("ratio", 0.75, 1.3),
}

#: Minimum RANSAC inliers at which ``wrong_verified`` is judged: the pipelines' own acceptance
#: (``PipelineConfig.ransac.min_inliers``) and Table 3's first threshold.
REGIME_INLIERS = 25

#: KITTI odometry sequences whose revisits bound ``reverse_share`` (08 excluded, see the module docstring).
REAL_SEQUENCES = ("00", "02", "05", "06", "07", "09")


def judge(name: str, value, real=None) -> bool | None:
    """Whether ``value`` is inside the regime band ``name`` (None: not judged, e.g. no real data).

    Parameters
    ----------
    name : str
        A key of :data:`REGIME_BANDS`.
    value : float or (float, float)
        The synthetic value; for ``"unrelated_inliers"`` the (median, 90th percentile) pair.
    real : float, (float, float) or None
        The real reference: the real median for ``"ratio"`` bands, the (min, max) of the real
        pairs for ``"range"``, the real bound for ``"reverse_share"``; unused for the others.
    """
    if name not in REGIME_BANDS:
        raise ValueError(f"name: expected one of {sorted(REGIME_BANDS)}, got {name!r}")
    kind, lo, hi = REGIME_BANDS[name]
    if kind == "range":
        if real is None:
            return None
        (rlo, rhi), vals = real, np.atleast_1d(np.asarray(value, float))
        if not (np.isfinite(vals).all() and np.isfinite([rlo, rhi]).all()):
            return None
        return bool(((vals >= rlo) & (vals <= rhi)).all())
    v = float(value)
    if not math.isfinite(v):
        return None
    if kind == "ratio":
        if real is None or not math.isfinite(float(real)) or float(real) <= 0:
            return None
        return bool(lo <= v / float(real) <= hi)
    if kind == "max" and math.isnan(hi):
        if real is None or not math.isfinite(float(real)):
            return None
        hi = float(real)
    return bool(lo <= v <= hi) if kind == "max" else bool(v >= lo)


#: Descriptor kinds compared: NetVLAD of the BEV-branch descriptors (the pipeline's), of the camera-branch
#: descriptors at the same keypoints (those that project into the image), and both vectors concatenated.
DESCRIPTORS = ("bev", "camera", "fused")


@dataclass(frozen=True)
class TrainConf:
    """Towns a NetVLAD layer is trained on (never a test town) and how.

    Attributes
    ----------
    preset : str
        ``data_synth`` preset of the training towns.
    overrides : tuple of (str, value)
        Extra ``data_synth.presets.get`` overrides.
    seeds : tuple of int
        Training town seeds (kept apart from every test seed).
    frames : int
        Frames per training town, ``step`` metres apart.
    step : float
    traffic : bool
        Keep the preset's traffic (True) or remove it as in the diagnosis (False).
    pipeline : str
        ``LoopPipeline`` preset of the local features (ALIKE-T; the built-in extractor without its weights).
    kinds : tuple of str
        Descriptor kinds to train (``"bev"``, ``"camera"``).
    subsample : tuple of int
        Train on every n-th frame too (one layer per n), to match a test at that spacing.
    epochs : int
        Triplet epochs (:class:`dynlcd.netvlad.TripletConfig`; its other settings are its defaults).
    data_root : str or None
        Real-data folder (ALIKE weights).
    """

    preset: str = "kitti-like"
    overrides: tuple[tuple[str, object], ...] = field(default_factory=tuple)
    seeds: tuple[int, ...] = (211, 212)
    frames: int = 800
    step: float = 1.0
    traffic: bool = False
    pipeline: str = "town"
    kinds: tuple[str, ...] = ("bev", "camera")
    subsample: tuple[int, ...] = (1, 4)
    epochs: int = 5
    data_root: str | None = None


#: the last round's benchmark: the ``kitti-like`` streets driven along the ``town-loop`` route
BEFORE = (("route", "town-loop"),)
#: a small camera and a coarse LiDAR (tests): KITTI's intrinsics at quarter size
QUICK = (("camera.width", 310), ("camera.height", 94), ("camera.fx", 179.7), ("camera.fy", 179.7),
         ("camera.cx", 151.8), ("camera.cy", 46.3), ("lidar.azimuth_resolution", 0.8))

train_confs: Presets[TrainConf] = Presets("baseline_diagnosis train experiment", {
    # small towns 4 m apart along the last round's route (its first revisit comes after about 280 m)
    "test": TrainConf(seeds=(211,), frames=90, step=4.0, overrides=QUICK, pipeline="fast", kinds=("bev",),
                      subsample=(1,), epochs=1),
    "smoke": TrainConf(seeds=(211,), frames=180, step=2.0, overrides=QUICK, pipeline="fast", kinds=("bev",),
                       subsample=(1, 2), epochs=2),
    "full": TrainConf(seeds=(211,)),
    # the regime presets' training towns (no traffic; BEV only, the pipeline's descriptor)
    "regime-smoke": TrainConf(preset="kitti-loops", seeds=(211,), frames=180, step=2.0, overrides=QUICK,
                              pipeline="fast", kinds=("bev",), subsample=(1,), epochs=2),
    "regime-full": TrainConf(preset="kitti-loops", seeds=(211, 212), kinds=("bev",), subsample=(1,)),
})


@dataclass(frozen=True)
class DiagnosisConf:
    """Settings of one diagnosis (or regime check) run, all fixed before the run.

    Attributes
    ----------
    preset : str
        ``data_synth`` preset of the test towns (its streets; the traffic is removed).
    overrides : tuple of (str, value)
        Extra ``data_synth.presets.get`` overrides (``BEFORE``: the last round's route).
    seeds : tuple of int
        Test towns.
    frames : int
        Frames per town, ``step`` metres apart.
    step : float
    subsample : tuple of int
        Spacings compared: every n-th frame of the same drive (1: all frames).
    pipeline : str
        ``LoopPipeline`` preset (the built-in extractor replaces ALIKE-T without its weights).
    pipeline_overrides : tuple of (str, value)
        ``PipelineConfig`` field overrides (e.g. the rotations of the run being diagnosed).
    images : bool
        Render the camera too: the camera-only and fused descriptors (False: the BEV rows only).
    train : str or None
        A ``train_confs`` name: the trained-NetVLAD rows (None: k-means rows only).
    vocabulary : str
        The regime's NetVLAD: ``"kmeans"`` (centres on each test town's own features) or ``"trained"``.
    top : tuple of int
        Ranks at which the true place is looked for.
    thresholds : tuple of int
        Minimum RANSAC inliers of the verified rows.
    radius, min_gap : float, int
        Ground truth: within ``radius`` m, more than ``min_gap`` frames apart, causal.
    unrelated : int
        Random unrelated pairs (more than ``unrelated_distance`` m apart) checked per town.
    unrelated_distance : float
    n_boot : int
        Bootstrap resamples of the intervals.
    data_root : str or None
        Real-data folder (ALIKE weights, the real KITTI scans and poses).
    """

    preset: str = "kitti-like"
    overrides: tuple[tuple[str, object], ...] = BEFORE
    seeds: tuple[int, ...] = (201,)
    frames: int = 800
    step: float = 1.0
    subsample: tuple[int, ...] = (1, 4)
    pipeline: str = "town"
    pipeline_overrides: tuple[tuple[str, object], ...] = field(default_factory=tuple)
    images: bool = True
    train: str | None = "full"
    vocabulary: str = "kmeans"
    top: tuple[int, ...] = (1, 5, 25)
    thresholds: tuple[int, ...] = (25, 40, 60)
    radius: float = 4.0
    min_gap: int = 50
    unrelated: int = 150
    unrelated_distance: float = 100.0
    n_boot: int = 1000
    data_root: str | None = None

    def __post_init__(self):
        if self.vocabulary not in ("kmeans", "trained"):
            raise ValueError(f"vocabulary: expected 'kmeans' or 'trained', got {self.vocabulary!r}")
        if self.vocabulary == "trained" and self.train is None:
            raise ValueError("vocabulary='trained' needs a train conf (train=)")
        if not self.subsample or min(self.subsample) < 1:
            raise ValueError(f"subsample: expected spacings >= 1, got {self.subsample}")


confs: Presets[DiagnosisConf] = Presets("baseline_diagnosis experiment", {
    "test": DiagnosisConf(seeds=(201,), frames=90, step=4.0, overrides=BEFORE + QUICK, pipeline="fast", images=False,
                          subsample=(1,), train="test", unrelated=20, n_boot=100),
    # the last round's benchmark (kitti-like streets, town-loop route): one small town 2 m / 4 m apart (smoke),
    # one town of 800 frames 1 m / 4 m apart, camera and BEV, with the rotations of the last round's "town" preset
    # (full; its NetVLAD trained on one other town)
    "smoke": DiagnosisConf(seeds=(201,), frames=180, step=2.0, overrides=BEFORE + QUICK, pipeline="fast",
                           images=False, subsample=(1, 2), train="smoke", unrelated=40, n_boot=200),
    "full": DiagnosisConf(pipeline_overrides=(("rotations", 2), ("rotation_search", "all"))),
    # the regime check (fixed before it was run): the kitti-loops streets and route, frames 1 m apart, the
    # "town" preset, NetVLAD trained on two other towns as the paper trains it; three towns, BEV only
    "regime-smoke": DiagnosisConf(preset="kitti-loops", overrides=QUICK, seeds=(201,), frames=180, step=2.0,
                                  subsample=(1,), pipeline="fast", images=False, train="regime-smoke",
                                  vocabulary="trained", unrelated=40, n_boot=200),
    "regime-full": DiagnosisConf(preset="kitti-loops", overrides=(), seeds=(201, 202, 203), subsample=(1,),
                                 images=False, train="regime-full", vocabulary="trained"),
})


# --------------------------------------------------------------------------- data and features

def _pipeline(name: str, overrides, data_root):
    from dynlcd.features import alike_available
    from dynlcd.paths import data_root as find_root
    from dynlcd.pipeline import LoopPipeline, PipelineConfig

    root = find_root(data_root)
    weights = None if root is None else root / "weights" / "alike"
    config = PipelineConfig.preset(name, **dict(overrides))
    if config.extractor.startswith("alike") and not alike_available(config.extractor, weights):
        log.info("ALIKE weights not found: the built-in extractor replaces %s", config.extractor)
        config = dataclasses.replace(config, extractor="builtin")
    return LoopPipeline(config, weights=weights if config.extractor.startswith("alike") else None)


def _dataset(preset: str, overrides, seed: int, frames: int, step: float, *, traffic: bool = False,
             images: bool = True):
    """A town of ``preset`` (without traffic unless ``traffic``), rendered or read from the data_synth cache."""
    import data_synth
    from dynlcd.datasets.kitti import KittiOdometry

    kw: dict[str, Any] = {**dict(overrides), "seed": int(seed), "frames": int(frames), "step": float(step),
                          "write_images": bool(images)}
    if not traffic:
        kw.update(dynamic_ratio=0.0, parked_churn=False)
    root = data_synth.generate(data_synth.presets.get(preset, **kw))
    return KittiOdometry(root, "00", modalities=("velodyne", "image_2") if images else ("velodyne",))


def _subset(sf, every: int):
    """The features of every ``every``-th frame (re-indexed from 0), their rotations and BEV images kept."""
    from dynlcd.pipeline import SequenceFeatures

    if every == 1:
        return sf
    idx = np.arange(0, len(sf), every)
    pos = {int(i): k for k, i in enumerate(idx)}
    return SequenceFeatures([sf[int(i)] for i in idx], rotated={pos[i]: r for i, r in sf.rotated.items() if i in pos},
                            angles=sf.angles, extraction=sf.extraction,
                            poses_lidar=None if sf.poses_lidar is None else sf.poses_lidar[idx],
                            bev_images={pos[i]: b for i, b in sf.bev_images.items() if i in pos})


def _local(feats, kind: str) -> list[np.ndarray]:
    """Per frame the local descriptors of one branch: BEV ``desc``, or the camera's ``img_desc`` where valid."""
    if kind == "bev":
        return [f.desc for f in feats]
    return [f.img_desc[f.valid] for f in feats]


def _kmeans_layer(descs: list[np.ndarray], n_clusters: int, vocab_frames: int, seed: int):
    """NetVLAD with k-means centres on ``vocab_frames`` evenly spaced frames (the pipeline's rule)."""
    from dynlcd.netvlad import NetVLADLayer

    pick = np.unique(np.linspace(0, len(descs) - 1, min(vocab_frames, len(descs))).astype(int))
    pool = [descs[i] for i in pick if len(descs[i])]
    if not pool:
        raise ValueError("no local descriptors to fit the NetVLAD centres on")
    x = np.concatenate(pool)
    return NetVLADLayer(dim=x.shape[1], n_clusters=n_clusters).init_from_descriptors(x, seed=seed)


def _describe(layer, descs: list[np.ndarray]) -> np.ndarray:
    out = np.zeros((len(descs), layer.output_dim), np.float32)
    for i, d in enumerate(descs):
        if len(d):
            out[i] = layer.describe(d)
    return out


def _layer_state(layer) -> dict:
    return {"config": dataclasses.asdict(layer.config),
            "state": {k: v.detach().cpu().numpy().tolist() for k, v in layer.state_dict().items()}}


def layer_from_state(d: dict):
    """A :class:`NetVLADLayer` rebuilt from a cached training result's layer state (its config and tensors)."""
    import torch

    from dynlcd.netvlad import NetVLADConfig, NetVLADLayer

    layer = NetVLADLayer(NetVLADConfig(**d["config"]))
    layer.load_state_dict({k: torch.tensor(np.asarray(v, np.float32)) for k, v in d["state"].items()})
    layer.eval()
    return layer


# --------------------------------------------------------------------------- training on other towns

def _train(conf: TrainConf, progress: bool) -> dict:
    import torch

    from dynlcd.netvlad import TripletConfig, train_triplet

    torch.manual_seed(0)
    pipe = _pipeline(conf.pipeline, (), conf.data_root)
    pipe.progress = progress
    towns = []
    for s in conf.seeds:
        ds = _dataset(conf.preset, conf.overrides, s, conf.frames, conf.step, traffic=conf.traffic,
                      images="camera" in conf.kinds)
        towns.append((pipe.extract(ds, rotated=False), np.asarray(ds.poses_lidar, float)))
    triplet = TripletConfig(epochs=conf.epochs)
    out: dict[str, Any] = {"config": pipe.config.to_dict(), "layers": {}}
    for kind in conf.kinds:
        for every in conf.subsample:
            descs, pos, offset = [], [], 0.0
            for sf, poses in towns:   # sequences kept apart: no positive across two towns
                idx = np.arange(0, len(sf), every)
                descs += _local([sf[int(i)] for i in idx], kind)
                xyz = poses[idx, :3, 3].copy()
                xyz[:, 0] += offset - xyz[:, 0].min()
                offset = xyz[:, 0].max() + 10.0 * triplet.neg_radius + 1.0
                pos.append(xyz)
            layer = _kmeans_layer(descs, pipe.config.n_clusters, pipe.config.vocab_frames, pipe.config.seed)
            hist = train_triplet(layer, descs, np.concatenate(pos), config=triplet, seed=pipe.config.seed,
                                 progress=progress)
            out["layers"][f"{kind}/{every}"] = {**_layer_state(layer), "loss": hist}
    return out


def train(conf: TrainConf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True) -> dict:
    """NetVLAD layers trained on the conf's towns (cached by the conf and the code; JSON-ready).

    Returns ``{"config": the pipeline's settings, "layers": {"<kind>/<every>": {"config", "state", "loss"}}}``;
    :func:`trained_layer` rebuilds one. The weights are made here from our own towns, never downloaded.
    """
    import data_synth
    from data_synth.build import code_version

    conf = resolve_conf(conf, train_confs)
    return cached("baseline-diagnosis-train", conf, functools.partial(_train, conf, progress), cache_dir=cache_dir,
                  use_cache=use_cache, inputs=[], extra=(data_synth.__version__, code_version()))


def trained_layer(conf: TrainConf | str = "regime-full", kind: str = "bev", every: int = 1, **kw):
    """The :class:`dynlcd.netvlad.NetVLADLayer` trained by :func:`train` for one descriptor kind and spacing.

    ``kw`` goes to :func:`train` (``cache_dir``, ``progress``).
    """
    layers = train(conf, **kw)["layers"]
    key = f"{kind}/{every}"
    if key not in layers:
        raise ValueError(f"kind, every: the train conf has layers {sorted(layers)}, not {key!r}")
    return layer_from_state(layers[key])


# --------------------------------------------------------------------------- one town

#: direction classes of a loop query (its nearest true match driven the same way, crossing, the other way)
DIRECTIONS = ("same", "crossing", "reverse")


def _yaw(poses: np.ndarray) -> np.ndarray:
    """Heading (rad) of KITTI camera-frame poses ``(N, 4, 4)``: the forward axis (z) on the ground plane (x, z)."""
    p = np.asarray(poses, float)
    return np.arctan2(p[:, 0, 2], p[:, 2, 2])


def _directions(poses: np.ndarray, truth) -> np.ndarray:
    """Per query: -1 (no loop), else the :data:`DIRECTIONS` index of its nearest true match (45 / 135 degrees)."""
    xyz = np.asarray(poses, float)[:, :3, 3]
    yaw = _yaw(poses)
    out = np.full(truth.shape[0], -1, np.int64)
    for q in np.flatnonzero(truth.has_loop):
        m = truth.matches(int(q))
        j = int(m[np.argmin(np.linalg.norm(xyz[m] - xyz[q], axis=1))])
        d = abs((yaw[q] - yaw[j] + np.pi) % (2 * np.pi) - np.pi)
        out[q] = 2 if d > 0.75 * np.pi else (1 if d > 0.25 * np.pi else 0)
    return out


def _ranks(cands, truth, k: int) -> np.ndarray:
    """Per query the 0-based rank of its first true match among the first ``k`` candidates (-1: none there)."""
    out = np.full(len(cands.queries), -1, np.int64)
    for r, q in enumerate(cands.queries):
        hit = truth.is_match(int(q), cands.indices[r, :k])
        if np.any(hit):
            out[r] = int(np.argmax(hit))
    return out


def _pair_inliers(pipe, sf, cands, cfg, n: int) -> list[list[int]]:
    """``[query, candidate, rank]`` and the check's inliers of the first ``n`` candidates of every query (checks made)."""
    rows = []
    for r, q in enumerate(cands.queries):
        top = cands.indices[r, :n]
        top = top[top >= 0]
        if len(top):
            for rank, (j, key) in enumerate(zip(top, pipe.pair_keys(sf, int(q), top, cfg), strict=True)):
                if key in sf.pairs:
                    rows.append([int(q), int(j), rank, int(sf.pairs[key].n_inliers)])
    return rows


def _unrelated_checks(pipe, sf, queries: list[int], matches: list[int]) -> list[int]:
    """RANSAC inliers of unrelated pairs ``(queries[k], matches[k])``, the query at every rotation of the grid.

    The real unrelated KITTI pairs are checked so (their poses say nothing about a relative yaw), so the
    synthetic ones are too, whatever the pipeline's ``rotation_search``: the best of every rotation, never
    the one rotation the poses give (a change made after the first ``regime-full`` measurement, issue 29).
    """
    from dynlcd.pipeline import verify_pair

    cfg = pipe.config
    return [int(verify_pair(pipe.query_rotations(sf, int(q), cfg), sf[int(j)], cfg.ransac, angles=pipe.angles,
                            seed=cfg.seed).n_inliers) for q, j in zip(queries, matches, strict=True)]


def _level(conf: DiagnosisConf, pipe, full, ds, every: int, trained: dict | None, seed: int) -> dict:
    """Every stage on the frames ``every`` apart of one town (JSON-ready)."""
    from dynlcd import metrics as M
    from dynlcd.groundtruth import loop_pairs
    from dynlcd.retrieval import search

    cfg = pipe.config
    sf = _subset(full, every)
    idx = np.arange(0, len(full), every)
    cam_poses = np.asarray(ds.poses, float)[idx]
    truth = loop_pairs(cam_poses, radius=conf.radius, min_gap=conf.min_gap, causal=True)
    kinds = DESCRIPTORS if conf.images else ("bev",)
    g: dict[str, np.ndarray] = {}
    for kind in [k for k in kinds if k != "fused"]:
        descs = _local(sf, kind)
        g[f"kmeans/{kind}"] = _describe(_kmeans_layer(descs, cfg.n_clusters, cfg.vocab_frames, cfg.seed), descs)
        if trained is not None and f"{kind}/{every}" in trained["layers"]:
            g[f"trained/{kind}"] = _describe(layer_from_state(trained["layers"][f"{kind}/{every}"]), descs)
    for init in ("kmeans", "trained"):
        if "fused" in kinds and f"{init}/bev" in g and f"{init}/camera" in g:
            g[f"{init}/fused"] = np.hstack([g[f"{init}/bev"], g[f"{init}/camera"]]) / np.sqrt(2.0)
    k = max(conf.top)
    retrieval, has = {}, None
    for name, G in g.items():
        cands = search(G, k=k, exclusion=cfg.exclusion, causal=cfg.causal)
        s, c, h = M.per_query(cands.indices[:, 0], cands.scores[:, 0], truth, queries=cands.queries)
        retrieval[name] = {"rank": _ranks(cands, truth, k), "sim_s": s, "sim_c": c}
        has = h
    assert has is not None
    queries = search(g["kmeans/bev"], k=1, exclusion=cfg.exclusion, causal=cfg.causal).queries
    # verification of the pipeline's own retrieval (BEV descriptors) with each vocabulary
    verified, pairs = {}, {}
    for init in ("kmeans", "trained"):
        if f"{init}/bev" not in g:
            continue
        cands = pipe.retrieve(g[f"{init}/bev"])
        out = {}
        for thr in conf.thresholds:   # the checks are kept in sf: only the acceptance rule changes
            ransac = dataclasses.replace(cfg.ransac, min_inliers=int(thr))
            res = pipe.verify(sf, cands, config={"ransac": ransac})
            s, c, _ = M.per_query(res.best, res.score, truth, queries=cands.queries)
            out[f"ver{thr}_s"], out[f"ver{thr}_c"] = s, c
            out[f"ver{thr}_tier"] = res.tiers[:, 0].astype(int)
        verified[init] = out
        pairs[init] = _pair_inliers(pipe, sf, cands, cfg, cfg.verify_top)
    # random unrelated pairs: a query frame (with its rotations) and any frame far away
    xy = np.asarray(ds.poses_lidar, float)[idx, :2, 3]
    rng = np.random.default_rng([int(seed), int(every)])
    qs = np.array(sorted(set(sf.rotated) | set(sf.bev_images)) if cfg.rotations > 1 else np.arange(len(sf)), np.int64)
    un_q: list[int] = []
    un_j: list[int] = []
    for _ in range(50 * conf.unrelated):
        if len(un_q) >= conf.unrelated or not len(qs):
            break
        q, j = int(rng.choice(qs)), int(rng.integers(len(sf)))
        if np.linalg.norm(xy[q] - xy[j]) > conf.unrelated_distance and (q, j) not in zip(un_q, un_j, strict=True):
            un_q.append(q)
            un_j.append(j)
    unrelated = _unrelated_checks(pipe, sf, un_q, un_j)
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    return {"every": every, "spacing": float(np.median(step)) if len(step) else float("nan"),
            "frames": len(sf), "loop_queries": int(truth.n_loop_queries), "queries": queries,
            "has": has, "direction": _directions(cam_poses, truth)[queries],
            "retrieval": retrieval, "verified": verified, "pairs": pairs,
            "pair_distance": {init: [float(np.linalg.norm(xy[int(q)] - xy[int(j)])) for q, j, _, _ in rows]
                              for init, rows in pairs.items()},
            "pair_right": {init: [bool(truth.is_match(int(q), int(j))) for q, j, _, _ in rows]
                           for init, rows in pairs.items()},
            "unrelated": unrelated}


def _town(conf: DiagnosisConf, seed: int, trained: dict | None, progress: bool) -> dict:
    from dynlcd.experiments.calibration import ground_roughness

    pipe = _pipeline(conf.pipeline, conf.pipeline_overrides, conf.data_root)
    pipe.progress = progress
    ds = _dataset(conf.preset, conf.overrides, seed, conf.frames, conf.step, images=conf.images)
    full = pipe.extract(ds)
    levels = {str(n): _level(conf, pipe, full, ds, int(n), trained, seed) for n in conf.subsample}
    sample = np.unique(np.linspace(0, len(ds) - 1, min(12, len(ds))).astype(int))
    rough = [ground_roughness(ds[int(i)].scan) for i in sample]
    return {"seed": int(seed), "frames": len(ds), "extractor": pipe.config.extractor,
            "pipeline": pipe.config.to_dict(), "roughness": rough, "levels": levels}


def town(conf: DiagnosisConf | str, seed: int, *, cache_dir=None, progress: bool = False,
         use_cache: bool = True) -> dict:
    """Every stage on one test town of ``conf`` (cached by the conf without its seed list, the seed and the code).

    Module-level, so a sweep can ship it to Dask workers; the trained layers come from :func:`train`
    (cached, so a worker reads them instead of training again).
    """
    import data_synth
    from data_synth.build import code_version

    conf = resolve_conf(conf, confs)
    trained = train(conf.train, cache_dir=cache_dir, use_cache=use_cache) if conf.train is not None else None
    sub = dataclasses.replace(conf, seeds=(), n_boot=0)
    key_train = None if conf.train is None else dataclasses.asdict(train_confs[conf.train])
    return cached("baseline-diagnosis-town", sub, functools.partial(_town, conf, int(seed), trained, progress),
                  cache_dir=cache_dir, use_cache=use_cache, inputs=weights_inputs(conf.data_root),
                  extra=(int(seed), key_train, data_synth.__version__, code_version()))


def _town_task(conf: DiagnosisConf, **kw) -> dict:
    """One sweep task: the one-town conf's town, as a row ``{"town": result}``."""
    return {"town": town(conf, conf.seeds[0], **kw)}


# --------------------------------------------------------------------------- the real references

def _sequence_stats(poses: np.ndarray, radius: float, min_gap: int) -> dict:
    """Median frame spacing, loop queries and their directions of one sequence's KITTI camera poses."""
    from dynlcd.groundtruth import loop_pairs

    truth = loop_pairs(poses, radius=radius, min_gap=min_gap, causal=True)
    d = _directions(poses, truth)
    step = np.linalg.norm(np.diff(np.asarray(poses, float)[:, :3, 3], axis=0), axis=1)
    n_loop = int(truth.n_loop_queries)
    return {"frames": len(poses), "spacing": float(np.median(step)), "loop_queries": n_loop,
            **{f"{name} revisits": int((d == k).sum()) for k, name in enumerate(DIRECTIONS)},
            "reverse_share": float((d == 2).sum() / n_loop) if n_loop else float("nan")}


def _real(conf: DiagnosisConf, root) -> dict:
    from pathlib import Path

    from dynlcd.datasets.base import Frame
    from dynlcd.datasets.formats import read_pose_rows
    from dynlcd.experiments import calibration as C
    from dynlcd.pipeline import verify_pair

    pipe = _pipeline(conf.pipeline, conf.pipeline_overrides, conf.data_root)
    samples = C.real_samples(Path(root), pipe)
    seqs = Path(root) / "kitti" / "odometry" / "dataset"
    scans = {}
    for name in ("08/velodyne/000720", "08/velodyne/001500"):
        scans[name] = np.fromfile(seqs / "sequences" / f"{name}.bin", np.float32).reshape(-1, 4)
    loop = []
    for a, b in (("08/velodyne/001500", "08/velodyne/000720"), ("08/velodyne/000720", "08/velodyne/001500")):
        _, _, rot = pipe.query_features(Frame(index=0, name=a, scan=scans[a]), None)
        fb, _ = pipe.frame_features(Frame(index=1, name=b, scan=scans[b]), None)
        chk = verify_pair(rot, fb, pipe.config.ransac, angles=pipe.angles, seed=pipe.config.seed)
        loop.append({"query": a, "match": b, "inliers": int(chk.n_inliers), "rotation": float(chk.rotation_tried)})
    sequences = {}
    for s in (*REAL_SEQUENCES, "08"):
        f = seqs / "poses" / f"{s}.txt"
        if f.is_file():
            sequences[s] = _sequence_stats(read_pose_rows(f, 12), conf.radius, conf.min_gap)
    return {"unrelated": [int(r["inliers"]) for r in samples["false_verification"]],
            "roughness": [float(r["ground_roughness"]) for r in samples["scans"]],
            "loop_08": loop, "sequences": sequences, "extractor": pipe.config.extractor}


def _real_inputs(data_root) -> list:
    """The real files :func:`real` and :func:`ground` read (their cache keys' inputs): the scans, labels and
    images of the calibration, the two 08 scans of the reverse loop, the KITTI poses and the ALIKE weights."""
    from dynlcd.experiments import calibration as C

    k = "kitti/odometry/dataset"
    return [*data_inputs(data_root, "kitti/image_0_unknown_sequence", f"{k}/sequences/00/image_0",
                         *(f"{k}/sequences/{r}.bin" for r in C.REAL_SCANS),
                         *(f"{k}/sequences/{r.replace('velodyne', 'labels')}.label" for r in C.REAL_SCANS),
                         f"{k}/sequences/08/velodyne/000720.bin", f"{k}/sequences/08/velodyne/001500.bin",
                         f"{k}/poses"),
            *weights_inputs(data_root)]


def real(conf: DiagnosisConf | str = "smoke", *, cache_dir=None, use_cache: bool = True) -> dict | None:
    """The real references (cached): unrelated KITTI pairs' inliers, the 08 reverse loop, ground roughness, and per
    KITTI sequence its frame spacing, loop queries and reverse share (from the poses). None without the real data."""
    from dynlcd.paths import data_root

    conf = resolve_conf(conf, confs)
    root = data_root(conf.data_root)
    if root is None:
        return None
    sub = {"pipeline": conf.pipeline, "pipeline_overrides": conf.pipeline_overrides, "radius": conf.radius,
           "min_gap": conf.min_gap}
    return cached("baseline-diagnosis-real", sub, functools.partial(_real, conf, root), cache_dir=cache_dir,
                  use_cache=use_cache, inputs=_real_inputs(root))


# --------------------------------------------------------------------------- the run

def main(conf: DiagnosisConf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         client=None, **overrides) -> dict:
    """Run the diagnosis; returns ``{"conf", "towns", "real", "train"}`` (the tables come from the functions below).

    The training towns are trained first (:func:`train`, cached); then every test town is one
    :func:`dynlcd.experiments.sweep` task (Dask with ``client``), cached on its own, so an interrupted
    run resumes and a longer run reuses the towns it shares.
    """
    from dynlcd.experiments._base import sweep

    conf = resolve_conf(conf, confs, **overrides)
    trained = train(conf.train, cache_dir=cache_dir, progress=progress, use_cache=use_cache) \
        if conf.train is not None else None
    tasks = [dataclasses.replace(conf, seeds=(int(s),)) for s in conf.seeds]
    towns = sweep(_town_task, tasks, client=client, progress=progress, columns=(), cache_dir=cache_dir,
                  use_cache=use_cache).column("town")
    return {"conf": dataclasses.asdict(conf), "towns": towns, "real": real(conf, cache_dir=cache_dir,
                                                                            use_cache=use_cache),
            "train": None if trained is None else {k: v["loss"] for k, v in trained["layers"].items()}}


# --------------------------------------------------------------------------- tables

def _wilson(k: int, n: int) -> tuple[float, float]:
    from dynlcd.experiments.single_image import wilson_interval

    return wilson_interval(int(k), int(n))


def _rate(k: int, n: int) -> str:
    """``k/n = share [Wilson 95 %]``."""
    if n == 0:
        return "—"
    lo, hi = _wilson(k, n)
    return f"{k}/{n} = {k / n:.2f} [{lo:.2f}, {hi:.2f}]"


def _spacings(result: dict) -> list[str]:
    return [str(n) for n in result["conf"]["subsample"]]


def _pooled(result: dict, every: str, name: str) -> dict:
    """One retrieval variant pooled over the towns: ``rank``, ``sim_s``, ``sim_c``, ``has``, ``direction``."""
    lv = [t["levels"][every] for t in result["towns"]]
    out = {k: np.concatenate([np.asarray(v["retrieval"][name][k]) for v in lv]) for k in ("rank", "sim_s", "sim_c")}
    out["sim_s"] = np.array([float(x) for x in out["sim_s"]], float)   # "-inf" from the JSON cache
    out["sim_c"] = out["sim_c"].astype(bool)
    out["has"] = np.concatenate([np.asarray(v["has"], bool) for v in lv])
    out["direction"] = np.concatenate([np.asarray(v["direction"], np.int64) for v in lv])
    out["rank"] = out["rank"].astype(np.int64)
    return out


def _ap(d: dict, ix: np.ndarray) -> float:
    from dynlcd import metrics as M

    return M.average_precision(d["sim_s"][ix], d["sim_c"][ix], d["has"][ix])


def _top(d: dict, ix: np.ndarray, k: int) -> float:
    sel = ix[d["has"][ix]]
    return float(np.mean((d["rank"][sel] >= 0) & (d["rank"][sel] < k))) if len(sel) else float("nan")


def _interval(values) -> tuple[float, float]:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return (float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))) if len(v) else (float("nan"), float("nan"))


def _samples(n: int, n_boot: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, n, n) for _ in range(int(n_boot))]


def _variants(result: dict, every: str) -> list[str]:
    names = list(result["towns"][0]["levels"][every]["retrieval"])
    return [n for n in names if all(n in t["levels"][every]["retrieval"] for t in result["towns"])]


def _metres(result: dict, every: str) -> float:
    return float(np.median([t["levels"][every]["spacing"] for t in result["towns"]]))


def retrieval_table(result: dict) -> Table:
    """The true place among the first 1 / 5 / 25 candidates and the similarity AP, per spacing, vocabulary and
    descriptor, pooled over the towns (Wilson intervals for the shares, bootstrap over queries for AP)."""
    conf, rows = result["conf"], []
    for every in _spacings(result):
        for name in _variants(result, every):
            d = _pooled(result, every, name)
            ix = np.arange(len(d["has"]))
            n = int(d["has"].sum())
            vocab, kind = name.split("/")
            r: dict[str, Any] = {"spacing (m)": round(_metres(result, every), 2), "vocabulary": vocab,
                                 "descriptor": kind, "loop queries": n}
            for k in conf["top"]:
                hits = int(round(_top(d, ix, k) * n))
                r[f"top {k}"] = _rate(hits, n)
                r[f"top{k}_value"] = hits / n if n else float("nan")
                r[f"top{k}_low"], r[f"top{k}_high"] = _wilson(hits, n)
            ap = _ap(d, ix)
            lo, hi = _interval([_ap(d, s) for s in _samples(len(ix), conf["n_boot"])])
            r["AP (similarity)"] = f"{ap:.3f} [{lo:.3f}, {hi:.3f}]"
            r["ap_value"] = ap
            rows.append(r)
    return Table(rows)


def direction_table(result: dict) -> Table:
    """The same per direction of the revisit (BEV descriptor, each vocabulary), pooled over the towns."""
    conf, rows = result["conf"], []
    for every in _spacings(result):
        for name in [v for v in _variants(result, every) if v.endswith("/bev")]:
            d = _pooled(result, every, name)
            for c, label in enumerate(DIRECTIONS):
                sel = np.flatnonzero(d["has"] & (d["direction"] == c))
                if not len(sel):
                    continue
                r: dict[str, Any] = {"spacing (m)": round(_metres(result, every), 2), "vocabulary": name.split("/")[0],
                                     "revisit": label, "loop queries": len(sel)}
                for k in conf["top"]:
                    r[f"top {k}"] = _rate(int(((d["rank"][sel] >= 0) & (d["rank"][sel] < k)).sum()), len(sel))
                rows.append(r)
    return Table(rows)


def _paired(d1: dict, d2: dict, fn, n_boot: int) -> tuple[float, float, float]:
    ix = np.arange(len(d1["has"]))
    diff = fn(d2, ix) - fn(d1, ix)
    lo, hi = _interval([fn(d2, s) - fn(d1, s) for s in _samples(len(ix), n_boot)])
    return diff, lo, hi


def _unpaired(d1: dict, d2: dict, fn, n_boot: int) -> tuple[float, float, float]:
    i1, i2 = np.arange(len(d1["has"])), np.arange(len(d2["has"]))
    diff = fn(d2, i2) - fn(d1, i1)
    s1, s2 = _samples(len(i1), n_boot, 1), _samples(len(i2), n_boot, 2)
    lo, hi = _interval([fn(d2, b) - fn(d1, a) for a, b in zip(s1, s2, strict=True)])
    return diff, lo, hi


def factors(result: dict) -> Table:
    """What each factor is worth: the change of the top-5 share and of the similarity AP, with 95 % bootstrap intervals.

    Paired over the same queries for the descriptor and the vocabulary; unpaired (independent
    resamples) for the spacing (other frames) and the revisit direction (other queries).
    """
    conf = result["conf"]
    nb = conf["n_boot"]
    fine, coarse = _spacings(result)[0], _spacings(result)[-1]
    have = _variants(result, fine)
    rows = []

    def top5(d, ix):
        return _top(d, ix, 5)

    def add(factor, a_label, b_label, d1, d2, paired=True):
        for metric, fn in (("top 5", top5), ("AP (similarity)", _ap)):
            diff, lo, hi = (_paired if paired else _unpaired)(d1, d2, fn, nb)
            i1, i2 = np.arange(len(d1["has"])), np.arange(len(d2["has"]))
            rows.append({"factor": factor, "from": a_label, "to": b_label, "metric": metric,
                         "from value": fn(d1, i1), "to value": fn(d2, i2), "change": diff, "low": lo, "high": hi,
                         "loop queries (from / to)": f"{int(d1['has'].sum())} / {int(d2['has'].sum())}"})

    base = _pooled(result, fine, "kmeans/bev")
    for kind in ("camera", "fused"):
        if f"kmeans/{kind}" in have:
            add("descriptor", "BEV", kind, base, _pooled(result, fine, f"kmeans/{kind}"))
    if "trained/bev" in have:
        add("vocabulary", "k-means on the town", "trained on other towns", base, _pooled(result, fine, "trained/bev"))
    if coarse != fine:
        add("spacing", f"{_metres(result, coarse):.1f} m", f"{_metres(result, fine):.1f} m",
            _pooled(result, coarse, "kmeans/bev"), base, paired=False)
    rev = base["has"] & (base["direction"] == 2)
    if rev.any() and (base["has"] & ~rev).any():
        keep = ~rev   # the same queries without the reverse revisits (their loop queries removed)
        sub = {k: v[keep] for k, v in base.items()}
        same = {k: v[base["direction"] != 2] for k, v in base.items()}
        only_rev = {k: v[rev | ~base["has"]] for k, v in base.items()}
        add("revisit direction", "reverse revisits (and the non-loop queries)", "same-direction and crossing",
            only_rev, same, paired=False)
        rows[-1]["note"] = rows[-2]["note"] = f"AP without the reverse loop queries: {_ap(sub, np.arange(len(sub['has']))):.3f}"
    return Table(rows)


def _inlier_row(label: str, values, thresholds) -> dict:
    v = np.asarray(values, float)
    r: dict[str, Any] = {"pairs": label, "n": len(v)}
    if len(v):
        r.update({"median inliers": float(np.median(v)), "p90": float(np.percentile(v, 90)),
                  "range": f"{v.min():g}–{v.max():g}"})
        for t in thresholds:
            r[f">= {t}"] = _rate(int((v >= t).sum()), len(v))
    return r


def inlier_groups(result: dict, vocabulary: str = "kmeans") -> dict[str, list[float]]:
    """RANSAC inliers per group of pairs (finest spacing): the retrieved pairs (the first ``verify_top`` candidates of
    every query, BEV retrieval with ``vocabulary``) at the right place and at wrong places near and far, random
    unrelated synthetic pairs, the real unrelated KITTI pairs and the real 08 loop (both ways)."""
    conf = result["conf"]
    every = _spacings(result)[0]
    inl, dist, right, unrel = [], [], [], []
    for t in result["towns"]:
        lv = t["levels"][every]
        if vocabulary not in lv["pairs"]:
            continue
        inl += [p[3] for p in lv["pairs"][vocabulary]]
        dist += lv["pair_distance"][vocabulary]
        right += lv["pair_right"][vocabulary]
        unrel += lv["unrelated"]
    inl_a, dist_a, right_a = np.asarray(inl, float), np.asarray(dist, float), np.asarray(right, bool)
    out = {"retrieved, right place": inl_a[right_a].tolist(),
           "retrieved, wrong place 4–20 m away": inl_a[~right_a & (dist_a <= 20)].tolist(),
           "retrieved, wrong place > 20 m away": inl_a[~right_a & (dist_a > 20)].tolist(),
           f"random unrelated (> {conf['unrelated_distance']:g} m), synthetic": [float(x) for x in unrel]}
    rl = result.get("real")
    if rl:
        out["unrelated real KITTI (00 against 08)"] = [float(x) for x in rl["unrelated"]]
        out["the real 08 reverse loop (720 / 1500, both ways)"] = [float(x["inliers"]) for x in rl["loop_08"]]
    return out


def verification_table(result: dict, vocabulary: str = "kmeans") -> Table:
    """Per group of :func:`inlier_groups`: pairs, median, 90th percentile and range of the inliers, and the share of
    pairs at or above each inlier threshold (Wilson intervals)."""
    thr = result["conf"]["thresholds"]
    return Table(_inlier_row(k, v, thr) for k, v in inlier_groups(result, vocabulary).items())


def wrong_places(result: dict) -> Table:
    """Queries whose final candidate is verified at each inlier threshold but is the wrong place, per vocabulary
    (pooled over the towns, finest spacing): among the non-loop queries and among the loop queries."""
    every = _spacings(result)[0]
    rows = []
    for vocab in ("kmeans", "trained"):
        lvs = [t["levels"][every] for t in result["towns"] if vocab in t["levels"][every]["verified"]]
        if not lvs:
            continue
        has = np.concatenate([np.asarray(v["has"], bool) for v in lvs])
        for thr in result["conf"]["thresholds"]:
            tier = np.concatenate([np.asarray(v["verified"][vocab][f"ver{thr}_tier"]) for v in lvs])
            ok = np.concatenate([np.asarray(v["verified"][vocab][f"ver{thr}_c"], bool) for v in lvs])
            wrong = (tier >= 1) & ~ok
            rows.append({"vocabulary": vocab, "min inliers": thr,
                         "non-loop queries verifying a wrong place": _rate(int((wrong & ~has).sum()), int((~has).sum())),
                         "loop queries verifying a wrong place": _rate(int((wrong & has).sum()), int(has.sum())),
                         "loop queries verifying the right place": _rate(int(((tier >= 1) & ok & has).sum()),
                                                                         int(has.sum())),
                         "wrong_value": float((wrong & ~has).sum() / max(int((~has).sum()), 1))})
    return Table(rows)


def real_sequences(result: dict) -> Table:
    """Per real KITTI sequence (from its poses): frames, spacing, loop queries and their directions."""
    rl = result.get("real") or {}
    return Table({"sequence": k, **v} for k, v in rl.get("sequences", {}).items())


def regime(result: dict) -> Table:
    """The regime bands (:data:`REGIME_BANDS`) judged on a run: value, count or interval, the real reference, in/out.

    Read at the finest spacing with the conf's ``vocabulary`` and the BEV descriptor (the pipeline's).
    """
    conf = result["conf"]
    every = _spacings(result)[0]
    vocab = conf["vocabulary"]
    rl = result.get("real") or {}
    d = _pooled(result, every, f"{vocab}/bev")
    ix = np.arange(len(d["has"]))
    n = int(d["has"].sum())
    rows = []

    def add(name, value, shown, real_ref, real_shown):
        ok = judge(name, value, real_ref)
        kind, lo, hi = REGIME_BANDS[name]
        band = {"min": f">= {lo:g}", "max": f"<= {hi:g}" if math.isfinite(hi) else "<= real",
                "ratio": f"{lo:g}–{hi:g} x real", "range": "median and p90 inside the real range"}[kind]
        rows.append({"band": name, "synthetic": shown, "real": real_shown, "required": band,
                     "inside": {True: "in", False: "OUT", None: "not judged"}[ok]})

    ap = _ap(d, ix)
    lo, hi = _interval([_ap(d, b) for b in _samples(len(ix), conf["n_boot"])])
    add("similarity_ap", ap, f"{ap:.3f} [{lo:.3f}, {hi:.3f}] ({len(ix)} queries, {n} with a loop)", None, "paper 0.895")
    k5 = int(round(_top(d, ix, 5) * n))
    add("top5", k5 / n if n else float("nan"), _rate(k5, n), None, "—")
    wp = wrong_places(result).where(vocabulary=vocab, **{"min inliers": REGIME_INLIERS})
    if wp:
        add("wrong_verified", wp[0]["wrong_value"], wp[0]["non-loop queries verifying a wrong place"], None, "—")
    un = np.concatenate([np.asarray(t["levels"][every]["unrelated"], float) for t in result["towns"]])
    ru = np.asarray(rl.get("unrelated", []), float)
    add("unrelated_inliers", (np.median(un), np.percentile(un, 90)) if len(un) else (math.nan, math.nan),
        f"median {np.median(un):g}, p90 {np.percentile(un, 90):g} (n={len(un)})" if len(un) else "—",
        (ru.min(), ru.max()) if len(ru) else None,
        f"{ru.min():g}–{ru.max():g}, median {np.median(ru):g} (n={len(ru)})" if len(ru) else "—")
    ro = np.array([x for t in result["towns"] for x in t["roughness"]], float)
    ro = ro[np.isfinite(ro)]
    rr = np.asarray(rl.get("roughness", []), float)
    add("ground_roughness", float(np.median(ro)) if len(ro) else math.nan,
        f"{np.median(ro):.3f} m (n={len(ro)} scans)" if len(ro) else "—",
        float(np.median(rr)) if len(rr) else None, f"{np.median(rr):.3f} m (n={len(rr)})" if len(rr) else "—")
    rev = int((d["has"] & (d["direction"] == 2)).sum())
    seqs = rl.get("sequences", {})
    bound = [v["reverse_share"] for k, v in seqs.items() if k in REAL_SEQUENCES and np.isfinite(v["reverse_share"])]
    add("reverse_share", rev / n if n else math.nan, _rate(rev, n), max(bound) if bound else None,
        f"<= {max(bound):.2f} (KITTI {', '.join(k for k in seqs if k in REAL_SEQUENCES)})" if bound else "—")
    sp = _metres(result, every)
    k00 = seqs.get("00", {}).get("spacing")
    add("spacing", sp, f"{sp:.2f} m", k00, f"{k00:.2f} m (KITTI 00)" if k00 else "—")
    return Table(rows)


def factor_rows(result: dict, metric: str = "top 5") -> Table:
    """:func:`factors` rows of one metric as ``row``/``metric``/``diff``/``low``/``high`` (for ``viz.plot_paired_differences``)."""
    return Table({"row": f"{r['factor']}: {r['from']} → {r['to']}", "metric": r["metric"], "diff": r["change"],
                  "low": r["low"], "high": r["high"]} for r in factors(result) if r["metric"] == metric)


def result_text(before: dict, after: dict) -> str:
    """The page's opening box (Markdown): the last round's baseline, its largest factor, and the regime bands."""
    every = _spacings(before)[0]
    d = _pooled(before, every, "kmeans/bev")
    ix = np.arange(len(d["has"]))
    n = int(d["has"].sum())
    rev = int((d["has"] & (d["direction"] == 2)).sum())
    same = d["has"] & (d["direction"] != 2)
    k5 = int(round(_top(d, ix, 5) * n))
    k5s = int(((d["rank"] >= 0) & (d["rank"] < 5) & same).sum())
    reg = regime(after)
    out = [r["band"] for r in reg if r["inside"] == "OUT"]
    unjudged = [r["band"] for r in reg if r["inside"] == "not judged"]
    rv = d["has"] & (d["direction"] == 2)
    k5r = int(((d["rank"] >= 0) & (d["rank"] < 5) & rv).sum())
    lines = [":::{admonition} Result", ":class: tip", "",
             f"- **The last round's benchmark** ({before['conf']['preset']} streets, "
             f"{dict(before['conf']['overrides']).get('route', 'its own')} route, no traffic, "
             f"{_metres(before, every):.1f} m spacing, k-means NetVLAD): the true place is in the top 5 for "
             f"{_rate(k5, n)} loop queries, similarity AP {_ap(d, ix):.3f}. {rev} of the {n} loop queries revisit "
             f"their place in the reverse direction (KITTI 00: {_kitti_share(before, '00')})"
             + (f"; the true place is in the top 5 for {_rate(k5r, rev)} of those and for "
                f"{_rate(k5s, int(same.sum()))} of the others." if rev else "."),
             f"- **The regime presets** ({after['conf']['preset']}, {len(after['towns'])} towns): "
             + "; ".join(f"{r['band']} {r['synthetic']} ({r['inside']})" for r in reg) + ".",
             "- **Verdict:** " + ("every regime band is met" if not out and not unjudged else
                                  (f"outside: {', '.join(out)}" if out else "") +
                                  (f"; not judged (no real data): {', '.join(unjudged)}" if unjudged else "")) + ".",
             ":::"]
    return "\n".join(lines)


def _kitti_share(result: dict, seq: str) -> str:
    s = (result.get("real") or {}).get("sequences", {}).get(seq)
    if not s:
        return "not measured, no real data"
    return f"{s['reverse revisits']} of {s['loop_queries']}"


# --------------------------------------------------------------------------- the ground probe

@dataclass(frozen=True)
class GroundConf:
    """Unrelated pairs with and without the road, on flat and uneven synthetic roads and on real KITTI.

    Attributes
    ----------
    preset : str
        ``data_synth`` preset whose streets are probed (traffic removed).
    reliefs : tuple of (float, float)
        ``(world.ground_relief, world.ground_relief_scale)`` per world probed; ``(0, ...)`` is a flat road.
    seeds : tuple of int
        Towns; ``frames`` frames rendered in memory along each one's route.
    frames : int
    min_distance : float
        Two frames further apart than this (m) form an unrelated pair.
    pipeline : str
    pipeline_overrides : tuple of (str, value)
    road_band : float
        Returns within this height (m) of :func:`dynlcd.experiments.calibration.road_height` are "the road".
    data_root : str or None
    """

    preset: str = "kitti-like"
    reliefs: tuple[tuple[float, float], ...] = ((0.0, 4.0), (0.2, 3.0))
    seeds: tuple[int, ...] = (0, 1, 2)
    frames: int = 12
    min_distance: float = 100.0
    pipeline: str = "town"
    pipeline_overrides: tuple[tuple[str, object], ...] = (("rotations", 2), ("rotation_search", "all"))
    road_band: float = 0.3
    data_root: str | None = None


ground_confs: Presets[GroundConf] = Presets("baseline_diagnosis ground experiment", {
    "smoke": GroundConf(seeds=(0,), frames=8, pipeline="fast", pipeline_overrides=()),
    "full": GroundConf(),
})


def _without_road(points: np.ndarray, band: float) -> np.ndarray:
    from dynlcd.experiments.calibration import road_height

    p = np.asarray(points)
    return p[p[:, 2] > road_height(p) + band]


def _unrelated_inliers(pipe, scans: list[np.ndarray], xy: np.ndarray | None, min_distance: float) -> list[int]:
    from dynlcd.datasets.base import Frame
    from dynlcd.pipeline import verify_pair

    feats = [pipe.query_features(Frame(index=k, scan=s), None) for k, s in enumerate(scans)]
    out = []
    for a in range(len(scans)):
        for b in range(a + 1, len(scans)):
            if xy is None or np.linalg.norm(xy[a] - xy[b]) > min_distance:
                out.append(int(verify_pair(feats[a][2], feats[b][0], pipe.config.ransac, angles=pipe.angles,
                                           seed=pipe.config.seed).n_inliers))
    return out


def _ground(conf: GroundConf) -> dict:
    from pathlib import Path

    import data_synth
    from data_synth.build import STREAM, plan, rng_for
    from data_synth.render import Renderer
    from data_synth.sensors import velo_to_cam
    from dynlcd.datasets.base import Frame
    from dynlcd.experiments import calibration as C
    from dynlcd.paths import data_root
    from dynlcd.pipeline import verify_pair

    pipe = _pipeline(conf.pipeline, conf.pipeline_overrides, conf.data_root)
    rows = []
    for relief, scale in conf.reliefs:
        rough: list[float] = []
        inl: dict[bool, list[int]] = {True: [], False: []}
        for s in conf.seeds:
            cfg = data_synth.presets.get(conf.preset, seed=int(s), dynamic_ratio=0.0, parked_change=0.0,
                                         write_images=False, **{"world.ground_relief": float(relief),
                                                                "world.ground_relief_scale": float(scale)})
            sp = plan(cfg)[0]
            r = Renderer(sp.world, sp.agents, cfg.camera, cfg.lidar, sp.appearance)
            Tr = velo_to_cam(cfg.camera.height_m, cfg.lidar.height_m)
            n = len(sp.track)
            town_scans, town_xy = [], []
            for i in np.unique(np.linspace(min(5, n - 1), n - 1, conf.frames).astype(int)):
                T, t, gz = sp.track.T_w_cam[i], float(sp.track.t[i]), float(sp.track.ground_z[i])
                lf = r.lidar(T @ Tr, t, gz, rng=rng_for(cfg.seed, STREAM["lidar"], sp.number, int(i)))
                town_scans.append(lf.points)
                town_xy.append(sp.track.xy[i].copy())
                rough.append(C.ground_roughness(lf.points))
            xy = np.array(town_xy)
            for keep in (True, False):
                sc = town_scans if keep else [_without_road(p, conf.road_band) for p in town_scans]
                inl[keep] += _unrelated_inliers(pipe, sc, xy, conf.min_distance)
        for keep in (True, False):
            rows.append({"world": "flat road" if relief == 0 else f"relief ±{relief:g} m / {scale:g} m",
                         "road": "kept" if keep else "removed", "inliers": inl[keep],
                         "roughness": float(np.nanmedian(rough))})
    root = data_root(conf.data_root)
    if root is not None:
        seqs = Path(root) / "kitti" / "odometry" / "dataset" / "sequences"
        real_scans = [np.fromfile(seqs / f"{rel}.bin", np.float32).reshape(-1, 4) for rel in C.REAL_SCANS]
        pairs = [(C.REAL_SCANS.index(a), C.REAL_SCANS.index(b)) for a, b in C.REAL_PAIRS]
        for keep in (True, False):
            sc = real_scans if keep else [_without_road(p, conf.road_band) for p in real_scans]
            feats = [pipe.query_features(Frame(index=k, scan=p), None) for k, p in enumerate(sc)]
            inl_real = [int(verify_pair(feats[a][2], feats[b][0], pipe.config.ransac, angles=pipe.angles,
                                        seed=pipe.config.seed).n_inliers) for a, b in pairs]
            rows.append({"world": "real KITTI (00 against 08)", "road": "kept" if keep else "removed",
                         "inliers": inl_real,
                         "roughness": float(np.median([C.ground_roughness(p) for p in real_scans]))})
    return {"rows": rows, "extractor": pipe.config.extractor}


def ground(conf: GroundConf | str = "smoke", *, cache_dir=None, use_cache: bool = True) -> Table:
    """Unrelated pairs' inliers with the road kept and removed, per world (cached): one row per (world, road).

    Columns ``world``, ``road``, ``pairs``, ``median``, ``p90``, ``max`` and ``ground roughness (m)`` (the median
    of :func:`dynlcd.experiments.calibration.ground_roughness` over the world's scans).
    """
    import data_synth
    from data_synth.build import code_version

    conf = resolve_conf(conf, ground_confs)
    out = cached("baseline-diagnosis-ground", conf, functools.partial(_ground, conf), cache_dir=cache_dir,
                 use_cache=use_cache, inputs=_real_inputs(conf.data_root),
                 extra=(data_synth.__version__, code_version()))
    rows = []
    for r in out["rows"]:
        v = np.asarray(r["inliers"], float)
        rows.append({"world": r["world"], "road": r["road"], "pairs": len(v),
                     "median": float(np.median(v)) if len(v) else float("nan"),
                     "p90": float(np.percentile(v, 90)) if len(v) else float("nan"),
                     "max": float(v.max()) if len(v) else float("nan"), "ground roughness (m)": r["roughness"]})
    return Table(rows)
