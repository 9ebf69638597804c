"""Page 24: Eq. 8–10 (Beta–Bernoulli fusion) — the four cue combinations, the pseudo-count scale, real labelled scans.

``main`` measures (a) on a synthetic town, per suppression variant, the ROC
AUC of q and the mean and spread of the soft weights, and both over the
pseudo-count scale; (b) on the SemanticKITTI-labelled reverse-loop pair
08/000720 → 08/001500, persistence only (no images), the AUC of q and S2 for
the above-ground cells holding moving-object points. Hits are the cells whose
highest point is more than ``dynlcd.dynamics.STRUCTURE_HEIGHT`` above the
road (``dynlcd.dynamics.GROUND_Z``), moving points the SemanticKITTI
moving classes (:func:`dynlcd.datasets.kitti.is_moving`).
"""

from __future__ import annotations

import numpy as np

from dynlcd.experiments._base import kitti_inputs, resolve_conf, weights_inputs
from dynlcd.experiments._dyn import DynConf, dyn_confs, synthetic_run
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "labelled_pair", "verdicts", "hand_examples", "SCALES", "KITTI08_AUC_BAR", "HAND_TOL",
           "DATA_DRIVEN_SPAN", "NAME"]

NAME = "fusion"
Conf = DynConf
confs = dyn_confs
#: Fig. 3's qualitative claim counts as reproduced on the KITTI 08 pair when
#: the fused q ranks the moving-person cells above the rest with this ROC AUC.
KITTI08_AUC_BAR = 0.75
#: Pseudo-count scales of the sweep.
SCALES = (0.3, 1.0, 3.0, 10.0, 30.0, 100.0)


def labelled_pair(ds, frames=(720, 1500), variant: str = "persistence"):
    """Persistence over labelled scans: per frame the BEV, the scored cells, the suppressor's output, moving cells.

    Parameters
    ----------
    ds : KittiOdometry
        With scans, SemanticKITTI labels and poses.
    frames : tuple of int
        Run in this order (the history of the last one is the others).
    variant : str
        Suppression variant (no images: ``"persistence"``).

    Returns
    -------
    dict of int to (BevImage, ndarray (N, 2) pixel positions, SuppressorOutput, ndarray (N,) bool moving, int n_moving_points)
    """
    from dynlcd import bev, dynamics
    from dynlcd.datasets.kitti import is_moving

    sup = dynamics.DynamicSuppressor(dynamics.SuppressorConfig.preset("default", variant=variant))
    shown = {}
    for i in frames:
        fr = ds[i]
        b = bev.point_cloud_to_bev(fr.scan)
        hit = np.nan_to_num(b.max_height, nan=-np.inf) > dynamics.GROUND_Z + dynamics.STRUCTURE_HEIGHT
        rows, cols = np.nonzero(hit)
        xy = np.c_[cols, rows].astype(float)
        moving = dynamics.moving_features(b, fr.labels, xy, radius=0)
        n = len(xy)
        out = sup.step(xy, np.ones((n, 1)), np.ones((n, 1)), np.zeros(n, bool), ds.poses_lidar[i],
                       hit_map=hit, exposed_map=b.occupied | hit)
        shown[i] = (b, xy, out, moving, int(is_moving(fr.labels).sum()))
    return shown


def _compute(conf: DynConf, keep: bool):
    from sklearn.metrics import roc_auc_score

    from dynlcd import dynamics
    from dynlcd.datasets import KittiOdometry
    from dynlcd.datasets.kitti import is_moving
    from dynlcd.features import default_extractor
    from dynlcd.paths import data_root

    root = data_root(conf.data_root)
    extractor = default_extractor(conf.extractor, conf.data_root)
    out: dict = dict(extractor=extractor.name, dim=int(extractor.dim), synth=None, kitti08=None)
    figs: dict = {}
    if conf.synth_root is not None:
        syn, results = synthetic_run(conf, extractor)
        poses = syn.poses_lidar
        variants = []
        for variant in dynamics.VARIANTS:
            rr = dynamics.replay(results, poses, dynamics.SuppressorConfig.preset("default", variant=variant))
            w = np.concatenate([x.out.w for x in rr[5:]])
            variants.append(dict(variant=variant, auc_q=float(dynamics.auc_table(rr, names=("q",), skip=5)["q"]),
                                 mean_w=float(w.mean()), std_w=float(w.std())))
        auc_s, std_s = [], []
        for s in SCALES:
            rr = dynamics.replay(results, poses, dynamics.SuppressorConfig.preset("default", strength_scale=s))
            auc_s.append(float(dynamics.auc_table(rr, names=("q",), skip=5)["q"]))
            std_s.append(float(np.concatenate([x.out.w for x in rr[5:]]).std()))
        k = int(np.argmax([r.moving[r.sample.valid].sum() for r in results]))
        r = results[k]
        out["synth"] = dict(n_frames=len(syn), frame=int(r.index), n_features=len(r.sample.valid),
                            n_in_view=int(r.sample.valid.sum()), n_moving=int(r.moving.sum()), variants=variants,
                            scales=list(SCALES), auc_by_scale=auc_s, std_w_by_scale=std_s)
        fr = syn[r.index]
        figs["synth"] = dict(result=r, image=fr.image_0, dynamic=fr.dynamic_0)
    kitti = None if root is None else root / "kitti" / "odometry" / "dataset"
    if kitti is not None and (kitti / "sequences" / "08" / "labels" / "001500.label").is_file():
        k08 = KittiOdometry(kitti, "08", strict=False)
        shown = labelled_pair(k08)
        b, xy, o, moving, n_mov_pts = shown[1500]
        out["kitti08"] = dict(n_cells=len(xy), n_moving_cells=int(moving.sum()), n_moving_points=n_mov_pts,
                              s2_moving=float(o.s2[moving].mean()), s2_static=float(o.s2[~moving].mean()),
                              auc_s2=float(roc_auc_score(moving, o.s2)), auc_q=float(roc_auc_score(moving, o.q)))
        figs["kitti08"] = dict(bev=b, xy=xy, out=o, moving=moving,
                               moving_cells=b.labels_per_cell(is_moving(k08[1500].labels)))
    return out, (figs if keep else {})


def main(conf: DynConf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         figures: bool = False) -> dict:
    """Run page 24's measurements.

    Returns
    -------
    dict
        ``extractor``, ``synth`` (per-variant rows, the scale sweep), ``kitti08``
        (AUCs on the labelled pair; None without the data); ``figures`` with ``figures=True``.
    """

    conf = resolve_conf(conf, confs)
    return run_page(NAME, conf, lambda keep: _compute(conf, keep), cache_dir=cache_dir, use_cache=use_cache,
                    figures=figures, inputs=[*weights_inputs(conf.data_root), *kitti_inputs(conf.data_root, "08", [720, 1500]),
                                            conf.synth_root])


def verdicts(result: dict) -> list[dict]:
    """The data-dependent claim of page 24 as keyword arguments of :func:`dynlcd.scorecard.claim`.

    Fig. 3 (dynamic content picked out of the point cloud) is *reproduced*
    when q's ROC AUC on the labelled KITTI 08 pair reaches
    :data:`KITTI08_AUC_BAR`, else it *differs*; no claim without the data.

    Examples
    --------
    >>> k8 = dict(auc_q=0.7, n_moving_cells=12, n_cells=900)
    >>> [v["status"] for v in verdicts(dict(kitti08=k8))], verdicts(dict(kitti08=None))
    (['differs'], [])
    """
    k8 = result.get("kitti08")
    if not k8:
        return []
    ok = k8["auc_q"] >= KITTI08_AUC_BAR
    return [dict(
        paper="001", item="Fig. 3 (point cloud): dynamic content picked out",
        paper_value="qualitative: abnormal (dynamic) information identified in the point cloud",
        ours=f"AUC of q {k8['auc_q']:.3f} for {k8['n_moving_cells']} moving-person cells among {k8['n_cells']}",
        data="KITTI 08 scans 000720 -> 001500, SemanticKITTI labels",
        settings=f"persistence only (no images), 2-frame history, hits = cells > 0.5 m above road, scale 10; "
                 f"bar: AUC q >= {KITTI08_AUC_BAR}",
        status="reproduced" if ok else "differs",
        why="" if ok else f"AUC q below {KITTI08_AUC_BAR}: two frames of history are too few to separate the persons")]


#: Eq. 8-10 and the soft weight on the hand-worked example: the code within this of the values by hand.
HAND_TOL = 1e-8
#: "The posterior becomes data-driven": over every pair of cue values in [0, 1] with full-strength
#: evidence, q spans at least this much of [0, 1] (reaches 0.1 and 0.9 when centred).
DATA_DRIVEN_SPAN = 0.8


def hand_examples() -> dict:
    """Eq. 8-10 and the soft weight on a hand-worked example, and q over the unit square of cue values.

    - Eq. 8-10: ``beta_fusion(0.8, 0.6, 0.5, 1.0) = 2 / 3.5`` and no evidence
      gives 0.5, *reproduced* within :data:`HAND_TOL`;
    - the soft weight ``w = 1 - q`` on that q, the same;
    - "proportions as pseudo sample sizes" (the posterior becomes data-driven
      as evidence accumulates): *reproduced* when, with the strengths at
      their largest literal value (R = 1, ``strength_scale = 1``), q over the
      unit square spans at least :data:`DATA_DRIVEN_SPAN`, else it *differs*
      (the span at scale 10 is given beside it).

    Returns
    -------
    dict
        ``q`` and ``q0`` (no evidence), ``Q`` ``{scale: (101, 101) q over the unit square}`` (rows p_o,
        columns p_x, 0 -> 1) and its ``ranges`` ``{scale: (min, max)}`` for scales 1 and 10, ``claims``.
    """
    from dynlcd import dynamics, scorecard
    from dynlcd.experiments._pages import hand_claim

    q, q0 = float(dynamics.beta_fusion(0.8, 0.6, 0.5, 1.0)), float(dynamics.beta_fusion(0.9, 0.1, 0.0, 0.0))
    err = max(abs(q - 2 / 3.5), abs(q0 - 0.5))
    w = float(dynamics.soft_weight(q))
    px, po = np.meshgrid(np.linspace(0, 1, 101), np.linspace(0, 1, 101))
    Q = {scale: dynamics.beta_fusion(px, po, scale, scale) for scale in (1.0, 10.0)}
    ranges = {scale: (float(v.min()), float(v.max())) for scale, v in Q.items()}
    span = ranges[1.0][1] - ranges[1.0][0]
    driven = span >= DATA_DRIVEN_SPAN
    claims = [
        hand_claim("001", "Eq. 8-10", err=err, tol=HAND_TOL, paper_value=scorecard.paper_value("001", "Eq. 8-10"),
                   ours=f"hand example q = {q:.6f} (2/3.5); no evidence -> {q0:.6f}", data="hand-worked example",
                   settings="alpha0 = beta0 = 1, c = 1e-8"),
        hand_claim("001", "Sec. 2.3, soft weight", err=abs(w - (1 - q)), tol=HAND_TOL,
                   paper_value=scorecard.paper_value("001", "Sec. 2.3, soft weights"),
                   ours=f"w = {w:.6f} for q = {q:.6f}", data="hand-worked example", settings="-"),
        dict(paper="001", item="Sec. 2.3, proportions as pseudo sample sizes",
             paper_value="posterior becomes data-driven as evidence accumulates",
             ours=(f"with R in [0, 1], q stays in [{ranges[1.0][0]:.2f}, {ranges[1.0][1]:.2f}]; scale 10: "
                   f"[{ranges[10.0][0]:.2f}, {ranges[10.0][1]:.2f}]"),
             data="Eq. 8-10 over the unit square", settings=f"alpha0 = beta0 = 1; bar: q spans >= {DATA_DRIVEN_SPAN:g}",
             status="reproduced" if driven else "differs",
             why="" if driven else ("proportions never exceed 1, so the evidence cannot outweigh the Beta(1, 1) prior; "
                                    "scale exposed as strength_scale"))]
    return dict(q=q, q0=q0, Q=Q, ranges=ranges, claims=claims)
