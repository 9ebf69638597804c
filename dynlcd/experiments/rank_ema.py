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

__all__ = ["Conf", "confs", "main", "jitter", "GAMMAS", "NAME"]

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
