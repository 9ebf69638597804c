"""Page 25: does the suppressor detect dynamics? S1, S2 and q against moving labels on synthetic towns.

A cross-modal projection (BEV → image descriptors, ridge regression) is
fitted on the static pairs of a training sequence; on each test sequence the
suppressor runs with literal and projected Eq. 2 and with two exposure
readings, and the ROC AUC of S1, S2 and q for moving vs static features
(frames 5+) is measured with the static-pair agreement (:func:`static_agreement`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import resolve_conf, weights_inputs
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "static_agreement", "summary", "value_range", "verdicts", "Q_AUC_BAR", "NAME"]

NAME = "detection"
#: Column headers of the table.
LABELS = {"reading": "Eq. 2", "s1": "AUC S1", "s2": "AUC S2", "q": "AUC q", "u_static": "U static",
          "u_shuffled": "U shuffled", "n_moving": "moving", "n_static": "static"}


@dataclass(frozen=True)
class Conf:
    """Settings of page 25.

    Attributes
    ----------
    data_root : str or None
        Real-data folder (ALIKE weights).
    train_root : str or None
        KITTI-layout synthetic training sequence (labels, dynamic masks).
    test_roots : tuple of (float, str)
        ``(dynamic ratio, folder)`` of each test sequence.
    extractors : tuple of str
        Extractors measured (ALIKE variants without weights are skipped).
    ridge : float
        Ridge weight of the projection (fixed on another seed).
    """

    data_root: str | None = None
    train_root: str | None = None
    test_roots: tuple[tuple[float, str], ...] = ()
    extractors: tuple[str, ...] = ("alike-t", "builtin")
    ridge: float = 0.01


confs = Presets("detection experiment", {"smoke": Conf(extractors=("builtin",)), "full": Conf(extractors=("alike-t", "builtin"))})
#: The fused q "separates dynamic features" (the paper's qualitative claim,
#: Fig. 3) when its ROC AUC, moving vs static, reaches this bar.
Q_AUC_BAR = 0.7


def static_agreement(runs, projection=None, seed: int = 0) -> tuple[float, float]:
    """Mean cosine U of aligned static (BEV, image) descriptor pairs, and of the same pairs shuffled.

    Parameters
    ----------
    runs : list of dynlcd.dynamics.FrameResult
    projection : dynlcd.dynamics.CrossModalProjection, optional
        Applied to the BEV descriptors first.
    seed : int
        The shuffle.
    """
    from dynlcd import dynamics

    rng = np.random.default_rng(seed)
    fb = np.concatenate([r.sample.f_bev[r.sample.valid & ~r.moving] for r in runs])
    fi = np.concatenate([r.sample.f_img[r.sample.valid & ~r.moving] for r in runs])
    if projection is not None:
        fb = projection.transform(fb)
    u = 1 - 2 * dynamics.cross_path_score(fb, fi)
    u_sh = 1 - 2 * dynamics.cross_path_score(fb, fi[rng.permutation(len(fi))])
    return float(u.mean()), float(u_sh.mean())


def summary(rows: list[dict]) -> dict:
    """Counts over the FOV-exposure rows: where literal and projected Eq. 2 help or hurt the fused q.

    ``n_s1_literal_below_chance`` counts the cases whose literal S1 ranks worse than chance (AUC < 0.5).
    """
    fov = [r for r in rows if r["exposure"] == "fov"]
    lit = {(r["extractor"], r["ratio"]): r for r in fov if r["reading"] == "literal"}
    prj = {(r["extractor"], r["ratio"]): r for r in fov if r["reading"] == "projected"}
    keys = list(lit)
    return dict(
        n=len(keys), s1_literal=[lit[k]["s1"] for k in keys], s1_projected=[prj[k]["s1"] for k in keys],
        s2=[lit[k]["s2"] for k in keys],
        gap_literal=[lit[k]["u_static"] - lit[k]["u_shuffled"] for k in keys],
        gap_projected=[prj[k]["u_static"] - prj[k]["u_shuffled"] for k in keys],
        n_s1_literal_below_chance=sum(lit[k]["s1"] < 0.5 for k in keys),
        n_literal_q_below_s2=sum(lit[k]["q"] < lit[k]["s2"] for k in keys),
        n_projected_q_above_literal=sum(prj[k]["q"] > lit[k]["q"] for k in keys),
        n_projected_q_above_s2=sum(prj[k]["q"] > prj[k]["s2"] for k in keys),
        best_q=max(r["q"] for r in rows))


def value_range(values) -> str:
    """The span ``"min–max"`` of a list of AUCs or gaps, two decimals, as page 25 prints it.

    >>> value_range([0.61, 0.5, 0.734])
    '0.50–0.73'
    """
    vals = [float(v) for v in values]
    if not vals:
        raise ValueError("value_range: expected at least one value, got none")
    return f"{min(vals):.2f}–{max(vals):.2f}"


def verdicts(result: dict, conf: Conf, *, train_seed: int, test_seeds: dict) -> list[dict]:
    """The page's claims as keyword arguments of :func:`dynlcd.scorecard.claim`, one per FOV-exposure row.

    A row (extractor, dynamic ratio, reading of Eq. 2) is *reproduced* when
    the fused q's ROC AUC reaches :data:`Q_AUC_BAR`, else it *differs*.
    ``train_seed`` and ``test_seeds`` (dynamic ratio -> seed) name the
    synthetic towns in the claim's data.

    Examples
    --------
    >>> row = dict(exposure="fov", extractor="builtin", ratio=0.3, reading="projected", s1=0.6, s2=0.7, q=0.72,
    ...            n_moving=10, n_static=90)
    >>> res = dict(rows=[row, dict(row, exposure="lidar")], test_frames={"0.3": 12})
    >>> [v["status"] for v in verdicts(res, Conf(), train_seed=11, test_seeds={0.3: 21})]
    ['reproduced']
    """
    out = []
    for r in result["rows"]:
        if r["exposure"] != "fov":
            continue
        ok = r["q"] >= Q_AUC_BAR
        frames = result["test_frames"][str(r["ratio"])]
        out.append(dict(
            paper="001", item=f"Sec. 2.2-2.3, q separates dynamic features ({r['extractor']}, dynamic ratio "
                              f"{r['ratio']}, {r['reading']} Eq. 2)",
            paper_value="dynamic features get a high dynamic probability q (qualitative, Fig. 3)",
            ours=f"ROC AUC S1 {r['s1']:.3f}, S2 {r['s2']:.3f}, q {r['q']:.3f}",
            data=f"data_synth town-loop seed {test_seeds[r['ratio']]}, {r['n_moving']} moving / {r['n_static']} static features",
            settings=(f"preset default (lam 0.9, gamma 0.9, scale 10), hits = keypoint cells, exposure = FOV; "
                      f"{frames} frames, first 5 not scored; projection ridge {conf.ridge} fitted on seed {train_seed}; "
                      f"bar: AUC q >= {Q_AUC_BAR}"),
            status="reproduced" if ok else "differs",
            why="" if ok else f"AUC q below {Q_AUC_BAR}: both cues are weak on this data (see the discussion below)"))
    return out


def _extractors(conf: Conf):
    from dynlcd.features import alike_available, default_extractor
    from dynlcd.paths import data_root

    root = data_root(conf.data_root)
    weights = None if root is None else root / "weights" / "alike"
    out, skipped = {}, []
    for name in conf.extractors:
        if name.startswith("alike") and not (weights is not None and alike_available(name, weights)):
            skipped.append(name)
            continue
        out[name] = default_extractor(name, weights=weights)
    return out, skipped


def _compute(conf: Conf, keep: bool):
    from dynlcd import dynamics
    from dynlcd.datasets import KittiOdometry

    extractors, skipped = _extractors(conf)
    train = KittiOdometry(conf.train_root, "00")
    tests = {float(ratio): KittiOdometry(root, "00") for ratio, root in conf.test_roots}
    out: dict = dict(extractors=list(extractors), skipped=skipped, train_frames=len(train),
                     test_frames={str(r): len(d) for r, d in tests.items()}, training=[], rows=[])
    projections, test_runs = {}, {}
    for name, ex in extractors.items():
        t0 = time.perf_counter()
        runs = dynamics.run_sequence(train, ex, "default", keep_bev=False)
        keep_ = [r.sample.valid & ~np.asarray(r.moving, bool) for r in runs]
        fb = np.concatenate([r.sample.f_bev[k] for r, k in zip(runs, keep_, strict=True)])
        fi = np.concatenate([r.sample.f_img[k] for r, k in zip(runs, keep_, strict=True)])
        projections[name] = dynamics.CrossModalProjection(conf.ridge).fit(fb, fi)
        out["training"].append(dict(extractor=name, n_pairs=len(fb), dim=int(ex.dim),
                                    seconds=time.perf_counter() - t0))
    for name, ex in extractors.items():
        for ratio, ds in tests.items():
            base = dynamics.run_sequence(ds, ex, "default")
            poses = ds.poses_lidar
            test_runs[name, ratio] = base
            for reading, proj in (("literal", None), ("projected", projections[name])):
                for exposure in ("fov", "returns"):
                    rr = base if (proj is None and exposure == "fov") else dynamics.replay(
                        base, poses, "default", projection=proj, exposure=exposure)
                    a = dynamics.auc_table(rr, skip=5)
                    u, u_sh = static_agreement(rr, proj)
                    out["rows"].append(dict(extractor=name, ratio=ratio, reading=reading, exposure=exposure, **a,
                                            u_static=u, u_shuffled=u_sh))
    figs: dict = {}
    if keep and tests:
        hi = max(tests)
        for name in extractors:
            rr = dynamics.replay(test_runs[name, hi], tests[hi].poses_lidar, "default", projection=projections[name])[5:]
            figs[name] = dict(ratio=hi, moving=np.concatenate([r.moving for r in rr]),
                              scores={"S1 (projected)": np.concatenate([r.out.s1 for r in rr]),
                                      "S2": np.concatenate([r.out.s2 for r in rr]),
                                      "q": np.concatenate([r.out.q for r in rr])})
    return out, figs


def main(conf: Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         figures: bool = False) -> dict:
    """Run page 25's measurements.

    Returns
    -------
    dict
        ``rows`` (extractor, ratio, reading, exposure, AUCs ``s1``/``s2``/``q``,
        counts, ``u_static``/``u_shuffled``), ``training`` (pairs per extractor),
        ``skipped`` extractors; ``figures`` (ROC inputs of the higher ratio) with ``figures=True``.
    """

    conf = resolve_conf(conf, confs)
    return run_page(NAME, conf, lambda keep: _compute(conf, keep), cache_dir=cache_dir, use_cache=use_cache,
                    figures=figures, inputs=[*weights_inputs(conf.data_root), conf.train_root, *(r for _, r in conf.test_roots)])
