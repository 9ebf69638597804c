"""Page 22: Eq. 3–5 (BEV persistence) — the ALIKE BEV score map as a hit test, S2 on a synthetic town, λ and the prior.

``main`` measures (a) the share of BEV cells with a positive ALIKE score on
KITTI 00/000000 (Eq. 3's ``S_bev > 0``), (b) the persistence over time of
a world cell a moving object passes and of the most-seen static cell, the
ROC AUC of S2 (frames 5+), (c) that AUC over forgetting factors with the
paper's prior H0 = M0 = 0.5 and with a neutral M0 = 1 (stored features
replayed through the suppressor).
"""

from __future__ import annotations

import numpy as np

from dynlcd.experiments._base import kitti_inputs, resolve_conf, weights_inputs
from dynlcd.experiments._dyn import DynConf, dyn_confs, synthetic_run
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "LAMBDAS", "NAME"]

NAME = "persistence"
Conf = DynConf
confs = dyn_confs
#: Forgetting factors of the sweep.
LAMBDAS = (0.5, 0.7, 0.8, 0.9, 0.95, 0.99)
#: The two priors of the sweep: label -> M0 (H0 = 0.5).
PRIORS = {"H0 = M0 = 0.5 (paper)": 0.5, "M0 = 1 (neutral)": 1.0}


def _score_map(conf: DynConf, extractor, root):
    from dynlcd import bev
    from dynlcd.datasets import KittiOdometry
    from dynlcd.features import default_extractor

    kitti = None if root is None else root / "kitti" / "odometry" / "dataset"
    if not (extractor.name.startswith("alike") and kitti is not None
            and (kitti / "sequences/00/velodyne/000000.bin").is_file()):
        return None
    dense = default_extractor(extractor.name, conf.data_root, keep_dense=True)
    b = bev.point_cloud_to_bev(KittiOdometry(kitti, "00", strict=False)[0].scan)
    smap = dense.extract(b.image).dense["scores"]
    return dict(extractor=extractor.name, min=float(smap.min()), share_positive=float((smap > 0).mean()))


def _compute(conf: DynConf, keep: bool):
    from dynlcd import dynamics
    from dynlcd.features import default_extractor
    from dynlcd.paths import data_root

    root = data_root(conf.data_root)
    extractor = default_extractor(conf.extractor, conf.data_root)
    out: dict = dict(extractor=extractor.name, dim=int(extractor.dim), score_map=_score_map(conf, extractor, root),
                     synth=None)
    figs: dict = {}
    if conf.synth_root is not None:
        syn, results = synthetic_run(conf, extractor)
        poses = syn.poses_lidar
        r = results[int(np.argmax([x.moving.sum() for x in results]))]
        # a world cell that held a moving feature in that frame, and the static cell seen most often
        mov_cell = r.out.cells[np.flatnonzero(r.moving)[0]]
        stat = np.concatenate([x.out.cells[~x.moving] for x in results])
        uniq, counts = np.unique(stat, axis=0, return_counts=True)
        stat_cell = uniq[np.argmax(counts)]
        sup = dynamics.DynamicSuppressor("default")
        track, present = [], []
        for x in results:
            sup.step(x.sample.bev_xy, x.sample.f_bev, x.sample.f_img, x.sample.valid, poses[x.index])
            track.append(sup.persistence_at(np.vstack([mov_cell, stat_cell])))
            present.append(bool(((x.out.cells == mov_cell).all(axis=1) & x.moving).any()))
        auc = dynamics.auc_table(results, names=("s2",), skip=5)
        sweep: dict[str, list[float]] = {name: [] for name in PRIORS}
        for lam in LAMBDAS:
            for name, m0 in PRIORS.items():
                cfg = dynamics.SuppressorConfig.preset("default", forgetting=lam, init_exposure=m0)
                sweep[name].append(float(dynamics.auc_table(dynamics.replay(results, poses, cfg), names=("s2",),
                                                            skip=5)["s2"]))
        out["synth"] = dict(n_frames=len(syn), frame=int(r.index), auc_s2=float(auc["s2"]), n_moving=int(auc["n_moving"]),
                            n_static=int(auc["n_static"]), lambdas=list(LAMBDAS), auc_by_prior=sweep)
        figs["synth"] = dict(result=r, track=np.array(track), present=np.array(present),
                             frames=np.array([x.index for x in results]))
    return out, (figs if keep else {})


def main(conf: DynConf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         figures: bool = False) -> dict:
    """Run page 22's measurements.

    Returns
    -------
    dict
        ``extractor``, ``score_map`` (None without ALIKE and KITTI), ``synth``
        (AUC of S2, the λ sweep per prior); ``figures`` with ``figures=True``.
    """

    conf = resolve_conf(conf, confs)
    return run_page(NAME, conf, lambda keep: _compute(conf, keep), cache_dir=cache_dir, use_cache=use_cache,
                    figures=figures, inputs=[*weights_inputs(conf.data_root), *kitti_inputs(conf.data_root, "00", [0]),
                                            conf.synth_root])
