"""Page 23: Eq. 6–7 (rank-ECDF and EMA) on a synthetic town — what the per-cell smoothing does.

``main`` replays the town's features through the suppressor with several
smoothing factors γ: the smoothed persistence probabilities of moving and
static features (γ = 0.9 and 0), the ROC AUC of the fused q with the EMA
keyed per world cell or per ego cell, and the frame-to-frame jitter of the
rank-ECDF value of static cells (:func:`jitter`).
"""

from __future__ import annotations

import numpy as np

from dynlcd.experiments._base import resolve_conf, weights_inputs
from dynlcd.experiments._dyn import DynConf, dyn_confs, synthetic_run
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "jitter", "hand_examples", "GAMMAS", "HAND_TOL", "NAME"]

NAME = "rank_ema"
Conf = DynConf
confs = dyn_confs
#: Smoothing factors of the AUC sweep.
GAMMAS = (0.0, 0.3, 0.5, 0.7, 0.9, 0.95)


def jitter(results) -> tuple[float, int]:
    """Mean ``|change of p_x|`` of static, in-view features whose world cell is seen in consecutive frames.

    Parameters
    ----------
    results : list of dynlcd.dynamics.FrameResult

    Returns
    -------
    mean : float
        NaN when no cell is seen twice.
    n_pairs : int
    """
    d = []
    for a, b in zip(results[:-1], results[1:], strict=True):
        ka = {tuple(c): v for c, v, m, ok in zip(a.out.cells, a.out.px, a.moving, a.sample.valid, strict=False)
              if ok and not m}
        d += [abs(v - ka[tuple(c)]) for c, v, m, ok in zip(b.out.cells, b.out.px, b.moving, b.sample.valid, strict=False)
              if ok and not m and tuple(c) in ka]
    return (float(np.mean(d)) if d else float("nan")), len(d)


def _compute(conf: DynConf, keep: bool):
    from dynlcd import dynamics
    from dynlcd.features import default_extractor

    extractor = default_extractor(conf.extractor, conf.data_root)
    out: dict = dict(extractor=extractor.name, dim=int(extractor.dim), synth=None)
    figs: dict = {}
    if conf.synth_root is not None:
        syn, results = synthetic_run(conf, extractor)
        poses = syn.poses_lidar

        def replay(**kw):
            return dynamics.replay(results, poses, dynamics.SuppressorConfig.preset("default", **kw))

        mov = np.concatenate([r.moving for r in results[5:]])
        po = {g: np.concatenate([r.out.po for r in replay(gamma=g)[5:]]) for g in (0.9, 0.0)}
        curves = {f"q, EMA per {key} cell": [float(dynamics.auc_table(replay(gamma=g, ema_key=key), names=("q",),
                                                                      skip=5)["q"]) for g in GAMMAS]
                  for key in ("world", "ego")}
        mov_po = np.concatenate([r.out.po[r.moving] for r in results[5:]])
        jit = {str(g): dict(zip(("mean", "n_pairs"), jitter(replay(gamma=g)), strict=True)) for g in (0.0, 0.5, 0.9)}
        out["synth"] = dict(n_frames=len(syn), gammas=list(GAMMAS), auc_q=curves, max_moving_po=float(mov_po.max()),
                            jitter=jit)
        figs["synth"] = dict(moving=mov, po=po)
    return out, (figs if keep else {})


def main(conf: DynConf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         figures: bool = False) -> dict:
    """Run page 23's measurements.

    Returns
    -------
    dict
        ``extractor``, ``synth`` (``auc_q``: AUC of q over :data:`GAMMAS` per EMA key;
        ``max_moving_po``; ``jitter`` per γ); ``figures`` (p_o histograms' data) with ``figures=True``.
    """
    conf = resolve_conf(conf, confs)
    return run_page(NAME, conf, lambda keep: _compute(conf, keep), cache_dir=cache_dir, use_cache=use_cache,
                    figures=figures, inputs=[*weights_inputs(conf.data_root), conf.synth_root])


#: Eq. 6-7 on the hand-worked examples: the code within this of the values by hand (and of scipy's ranks).
HAND_TOL = 1e-12


def hand_examples(seed: int = 0) -> dict:
    """Eq. 6 (rank ECDF, ties by average rank) and Eq. 7 (per-cell EMA) on examples worked out by hand.

    Eq. 6: four scores with a tie, 1000 tied integer scores against
    ``scipy.stats.rankdata(method="average") / N``, and invariance under
    three monotone transforms. Eq. 7: 0.5 -> 0.55 -> 0.595 for a cell seen
    twice with value 1 (gamma 0.9), and 0.45 for a new cell seen with 0.

    Returns
    -------
    dict
        ``ecdf`` (the four-score example), ``ema`` (the three steps),
        ``errors`` per check and ``claims`` (Eq. 6, Eq. 7), each *reproduced*
        when every error of its equation is within :data:`HAND_TOL`.
    """
    from scipy.stats import rankdata

    from dynlcd import dynamics, scorecard
    from dynlcd.experiments._pages import hand_claim

    p = dynamics.rank_ecdf(np.array([10.0, 30.0, 20.0, 20.0]))
    x = np.random.default_rng(seed).integers(0, 20, size=1000).astype(float)
    errors = {"hand": float(np.abs(p - [0.25, 1.0, 0.625, 0.625]).max()),
              "scipy": float(np.abs(dynamics.rank_ecdf(x) - rankdata(x, method="average") / len(x)).max()),
              "monotone": float(max(np.abs(dynamics.rank_ecdf(f(x)) - dynamics.rank_ecdf(x)).max()
                                    for f in (np.exp, np.sqrt, lambda v: -1 / (v + 1))))}
    e = dynamics.Ema(gamma=0.9, init=0.5)
    steps = [float(e.update([1.0], keys=[7])[0]), *e.update([1.0, 0.0], keys=[7, 8]).tolist()]
    errors["ema"] = float(np.abs(np.array(steps) - [0.55, 0.595, 0.45]).max())
    claims = [
        hand_claim("001", "Eq. 6", err=max(errors["hand"], errors["scipy"], errors["monotone"]), tol=HAND_TOL,
                   paper_value=scorecard.paper_value("001", "Eq. 6"),
                   ours=(f"hand example within {errors['hand']:.0e}; equals scipy rankdata/N (max error "
                         f"{errors['scipy']:.0e}); invariant to 3 monotone transforms (max change {errors['monotone']:.0e})"),
                   data="hand-worked example, 1000 tied integer scores", settings="ties by average rank"),
        hand_claim("001", "Eq. 7", err=errors["ema"], tol=HAND_TOL, paper_value=scorecard.paper_value("001", "Eq. 7"),
                   ours=f"0.5 -> {steps[0]:.4g} -> {steps[1]:.4g} and a new key {steps[2]:.4g} (by hand 0.55, 0.595, 0.45)",
                   data="hand-worked example", settings="per world cell; same-cell values averaged first")]
    return dict(ecdf=p, ema=steps, errors=errors, claims=claims)
