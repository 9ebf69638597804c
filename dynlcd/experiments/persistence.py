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

__all__ = ["Conf", "confs", "main", "verdicts", "hand_examples", "fresh_cell_s2", "LAMBDAS", "HAND_TOL", "NEUTRAL", "NAME"]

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


#: Eq. 3-5 on the hand-worked 3-cell example: the code within this of the values by hand.
HAND_TOL = 1e-7
#: An unbiased prior reads this dynamic probability on a fresh cell (neither static nor dynamic).
NEUTRAL = 0.5


def fresh_cell_s2() -> tuple[float, float]:
    """S2 of a never-seen cell: the paper's prior H0 = M0 = 0.5, and the neutral M0 = 1 (``init_exposure``)."""
    from dynlcd import dynamics

    return (float(dynamics.PersistenceGrid((1,)).s2()[0]),
            float(dynamics.PersistenceGrid((1,), init_exposure=1.0).s2()[0]))


def verdicts(result: dict) -> list[dict]:
    """The claims of page 22 that its measurements decide, as keyword arguments of :func:`dynlcd.scorecard.claim`.

    - "H0 = M0 = 0.5 is a prior unbiased toward static or dynamic" is
      *reproduced* when a fresh cell's first reading ``1 - S2`` under that
      prior is :data:`NEUTRAL` (0.5), else it *differs* (the neutral M0 = 1
      reading is given beside it).
    - "Z = 1 if S_bev > 0" as a hit indicator is *reproduced* when some BEV
      cells score 0 (the test separates cells), *differs* when every cell
      scores above 0 (a sigmoid output: every cell would be hit); no claim
      without the KITTI scan and ALIKE (``score_map`` None).
    """
    prior, neutral = fresh_cell_s2()
    unbiased = abs((1 - prior) - NEUTRAL) <= 1e-6  # Eq. 5's c = 1e-8 moves the reading by about 1e-8
    out = [dict(paper="001", item="Sec. 2.2, initialisation H0 = M0 = 0.5",
                paper_value="a prior unbiased toward static or dynamic",
                ours=f"first read p = {1 - prior:.2g} (S2 = {prior:.2g}); M0 = 1 gives p = {1 - neutral:.2g}",
                data="Eq. 5 at t = 1", settings="H0 = M0 = 0.5, c = 1e-8",
                status="reproduced" if unbiased else "differs",
                why="" if unbiased else (f"H0/M0 = 1, so a fresh cell reads p = {1 - prior:.2g}, not {NEUTRAL:g}; kept as "
                                         "the default, M0 exposed as init_exposure"))]
    sm = result.get("score_map")
    if sm:
        every = sm["share_positive"] >= 1.0
        out.append(dict(
            paper="001", item="Eq. 3, Z = 1 if S_bev > 0", paper_value="binary hit indicator from the ALIKE BEV score",
            ours=f"{sm['share_positive']:.1%} of cells have S_bev > 0 (min {sm['min']:.1e})"
                 + (": every cell hit" if every else ""),
            data="KITTI 00 scan 000000 BEV", settings=f"{sm['extractor']} score map (sigmoid)",
            status="differs" if every else "reproduced",
            why="a sigmoid is never 0; hits are taken as cells holding a detected keypoint instead" if every else ""))
    return out


def hand_examples() -> dict:
    """Eq. 3-5 (hits, exposures, forgetting, S2) on a 3-cell, 3-step example worked out by hand.

    Returns
    -------
    dict
        ``reads`` (3, 3) the code's S2 per step, ``by_hand`` (3, 3),
        ``error`` and ``claims`` (one, *reproduced* within :data:`HAND_TOL`).
    """
    from dynlcd import dynamics, scorecard
    from dynlcd.experiments._pages import hand_claim

    g = dynamics.PersistenceGrid((3,), forgetting=0.9, init=0.5)
    reads = [g.update(np.array([True, False, False]), np.array([True, True, False]))]
    reads.append(g.update(np.zeros(3, bool), np.ones(3, bool)))
    reads.append(g.update(np.zeros(3, bool), np.ones(3, bool)))
    by_hand = np.array([[0, 0, 0], [0, 1 - 0.45 / 1.45, 0], [1 - 1.305 / 2.305, 1 - 0.405 / 2.305, 1 - 0.45 / 1.45]])
    err = float(np.abs(np.array(reads) - by_hand).max())
    claim = hand_claim("001", "Eq. 3-5", err=err, tol=HAND_TOL, paper_value=scorecard.paper_value("001", "Eq. 3-5"),
                       ours=f"3-cell, 3-step hand example (max error {err:.1e})", data="hand-worked example",
                       settings="lam = 0.9, c = 1e-8; counts change only in exposed cells")
    return dict(reads=np.array(reads), by_hand=by_hand, error=err, claims=[claim])
