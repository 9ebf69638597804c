"""Page 21: Eq. 1–2 (cross-path consistency) — the BEV-to-camera alignment, the static-agreement premise, S1 on the town.

``main`` measures (a) the edge-alignment ratio of KITTI 00/000000 under the
calibration and under 2° rotations of it, (b) the mean cosine of aligned vs
shuffled BEV/camera descriptor pairs on the static frames 0–1 of KITTI 00,
(c) the ROC AUC of literal S1 for moving vs static features on a synthetic town.
"""

from __future__ import annotations

import numpy as np

from dynlcd.experiments._base import kitti_inputs, resolve_conf, weights_inputs
from dynlcd.experiments._dyn import DynConf, dyn_confs, synthetic_run
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "static_agreement", "verdicts", "hand_examples", "HAND_TOL", "NAME"]

NAME = "cross_path"
Conf = DynConf
confs = dyn_confs


def static_agreement(ds, extractor, frames=(0, 1), seed: int = 0):
    """Cosine U of aligned BEV/camera descriptor pairs and of the same pairs shuffled.

    Parameters
    ----------
    ds : KittiOdometry
        With scans, ``image_0`` and ``P0``/``Tr``.
    extractor : Extractor
    frames : tuple of int
    seed : int
        The shuffle.

    Returns
    -------
    u_aligned, u_shuffled : ndarray (P,), float64
    """
    from dynlcd import bev, dynamics

    rng = np.random.default_rng(seed)
    u_al, u_sh = [], []
    for i in frames:
        fr = ds[i]
        b = bev.point_cloud_to_bev(fr.scan)
        al = bev.align_to_camera(b, ds.calib["P0"], ds.calib["Tr"], fr.image_0.shape)
        fb = extractor.describe_at(b.image, al.bev_xy[al.valid])
        fi = extractor.describe_at(fr.image_0, al.uv[al.valid])
        u_al.append(1 - 2 * dynamics.cross_path_score(fb, fi))
        u_sh.append(1 - 2 * dynamics.cross_path_score(fb, fi[rng.permutation(len(fi))]))
    return np.concatenate(u_al), np.concatenate(u_sh)


def _alignment(k00):
    from scipy.spatial.transform import Rotation

    from dynlcd import bev

    fr = k00[0]
    scan, image = fr.scan, fr.image_0
    P0, Tr = k00.calib["P0"], k00.calib["Tr"]
    b = bev.point_cloud_to_bev(scan)
    uv, depth, valid = bev.project_points(scan[:, :3], P0, Tr, image.shape)
    al = bev.align_to_camera(b, P0, Tr, image.shape)
    ratios = {}
    for axis in "xyz":
        for deg in (-2, 2):
            T = Tr.copy()
            T[:3, :3] = Rotation.from_euler(axis, deg, degrees=True).as_matrix() @ T[:3, :3]
            ratios[f"{axis} {deg:+d}°"] = bev.edge_alignment_ratio(scan, image, P0, T)
    nums = dict(n_points=len(scan), n_valid=int(valid.sum()), valid_share=float(valid.mean()),
                occupied=int(b.occupied.sum()), in_view=int(al.valid.sum()), ratios=ratios,
                true_ratio=float(bev.edge_alignment_ratio(scan, image, P0, Tr)), best_wrong=float(max(ratios.values())))
    return nums, dict(bev=b.image, image=image, uv=uv[valid], depth=depth[valid], al_uv=al.uv[al.valid],
                      al_depth=al.depth[al.valid])


def _compute(conf: DynConf, keep: bool):
    from dynlcd import dynamics
    from dynlcd.datasets import KittiOdometry
    from dynlcd.features import default_extractor, get_extractor
    from dynlcd.paths import data_root

    root = data_root(conf.data_root)
    extractor = default_extractor(conf.extractor, conf.data_root)
    out: dict = dict(extractor=extractor.name, dim=int(extractor.dim), alignment=None, agreement=None, synth=None)
    figs: dict = {}
    kitti = None if root is None else root / "kitti" / "odometry" / "dataset"
    if kitti is not None and (kitti / "sequences" / "00" / "velodyne" / "000000.bin").is_file():
        k00 = KittiOdometry(kitti, "00", strict=False)
        out["alignment"], figs["alignment"] = _alignment(k00)
        extractors = {"builtin": get_extractor("builtin")}
        if extractor.name.startswith("alike"):
            extractors[extractor.name] = extractor
        out["agreement"] = []
        for name, ex in extractors.items():
            u_al, u_sh = static_agreement(k00, ex)
            out["agreement"].append(dict(extractor=name, n=len(u_al), u_aligned=float(u_al.mean()),
                                         u_shuffled=float(u_sh.mean()), **agreement_gap(u_al, u_sh)))
    if conf.synth_root is not None:
        syn, results = synthetic_run(conf, extractor)
        n_mov = [int(r.moving[r.sample.valid].sum()) for r in results]
        r = results[int(np.argmax(n_mov))]
        auc = dynamics.auc_table(results, names=("s1",))
        out["synth"] = dict(n_frames=len(syn), frame=int(r.index), n_features=len(r.sample),
                            n_in_view=int(r.sample.valid.sum()), n_moving=int(r.moving.sum()), auc_s1=float(auc["s1"]),
                            n_moving_all=int(auc["n_moving"]), n_static_all=int(auc["n_static"]))
        fr = syn[r.index]
        figs["synth"] = dict(result=r, image=fr.image_0, dynamic=fr.dynamic_0)
    return out, (figs if keep else {})


def main(conf: DynConf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         figures: bool = False) -> dict:
    """Run page 21's measurements.

    Returns
    -------
    dict
        ``extractor``; ``alignment`` (KITTI edge-alignment ratios), ``agreement``
        (rows: extractor, n, u_aligned, u_shuffled), ``synth`` (AUC of S1 and
        counts); each None without its data. ``figures`` with ``figures=True``.
    """

    conf = resolve_conf(conf, confs)
    return run_page(NAME, conf, lambda keep: _compute(conf, keep), cache_dir=cache_dir, use_cache=use_cache,
                    figures=figures, inputs=[*weights_inputs(conf.data_root), *kitti_inputs(conf.data_root, "00", [0, 1]),
                                            conf.synth_root])


#: "Strong directional alignment" (Sec. 2.2), read as a mean cosine U of aligned BEV/camera pairs of at least
#: this (60 degrees between the two descriptors), fixed with the rule below before it was applied.
STRONG_COSINE = 0.5


def agreement_gap(u_aligned: np.ndarray, u_shuffled: np.ndarray, *, n_boot: int = 1000, seed: int = 0) -> dict:
    """The paired gap mean(U aligned - U shuffled) with its 95 % bootstrap interval (pairs resampled).

    Parameters
    ----------
    u_aligned, u_shuffled : ndarray (P,), float64
        :func:`static_agreement`'s cosines, pair by pair.

    Returns
    -------
    dict
        ``gap``, ``gap_low``, ``gap_high`` (float), ``n_boot``.
    """
    from dynlcd.experiments._paired import paired, resamples

    a, b = np.asarray(u_aligned, float), np.asarray(u_shuffled, float)
    if a.shape != b.shape or a.ndim != 1 or not len(a):
        raise ValueError(f"u_aligned, u_shuffled: expected two non-empty (P,) arrays, got {a.shape} and {b.shape}")
    d = paired(lambda ix: b[ix].mean(), lambda ix: a[ix].mean(), len(a), resamples(len(a), n_boot, seed))
    return dict(gap=d["diff"], gap_low=d["low"], gap_high=d["high"], n_boot=int(n_boot))


def verdicts(result: dict) -> list[dict]:
    """The data-dependent claims of page 21 as keyword arguments of :func:`dynlcd.scorecard.claim`.

    - The static cross-path agreement premise (Sec. 2.2), one claim per
      extractor, is *reproduced* when the aligned pairs' mean cosine is at
      least ``STRONG_COSINE`` and above the shuffled pairs' (the paired
      gap's 95 % lower bound > 0), else it *differs* (raw BEV-raster and
      camera-patch descriptors live in different spaces; page 25 fits a
      projection).
    - The BEV-camera alignment (Sec. 2.1) is *reproduced* when the true
      calibration's edge-alignment ratio beats every rotated calibration's
      (``true_ratio > best_wrong``), else it *differs*.

    Examples
    --------
    >>> al = dict(true_ratio=1.8, best_wrong=1.2, valid_share=0.4)
    >>> [v["status"] for v in verdicts(dict(agreement=None, alignment=al))]
    ['reproduced']
    """
    out = []
    for row in result.get("agreement") or []:
        strong, above = row["u_aligned"] >= STRONG_COSINE, row["gap_low"] > 0
        why = [] if strong else [f"mean aligned cosine below {STRONG_COSINE}"]
        why += [] if above else ["aligned pairs not above shuffled ones (95 % interval of the gap reaches 0)"]
        out.append(dict(
            paper="001", item=f"Sec. 2.2 premise, static cross-path agreement ({row['extractor']})",
            paper_value="static structures exhibit strong directional alignment",
            ours=(f"mean U aligned {row['u_aligned']:.3f} vs shuffled {row['u_shuffled']:.3f}, gap "
                  f"{row['gap']:+.3f} [{row['gap_low']:+.3f}, {row['gap_high']:+.3f}] over {row['n']} pairs"),
            data="KITTI 00 frames 0-1, all occupied BEV cells in view",
            settings=(f"{row['extractor']} describe_at on BEV image and image_0; BEV 0.4 m; strong = mean cosine "
                      f">= {STRONG_COSINE}; paired bootstrap {row['n_boot']}"),
            status="reproduced" if strong and above else "differs",
            why="" if strong and above else "; ".join(why) + ": raw descriptors of a BEV raster and a camera patch "
                                                              "live in different spaces; page 25 fits a cross-modal "
                                                              "projection on training sequences"))
    al = result.get("alignment")
    if al:
        ok = al["true_ratio"] > al["best_wrong"]
        out.append(dict(
            paper="001", item="Sec. 2.1 BEV-camera alignment",
            paper_value="point cloud projected to BEV and aligned with the image",
            ours=f"edge-alignment ratio {al['true_ratio']:.2f} (best 2-degree rotation {al['best_wrong']:.2f}); "
                 f"{al['valid_share']:.1%} of points in image",
            data="KITTI 00 scan/image 000000", settings="BEV +-40 m, 0.4 m; P0, Tr of calib.txt",
            status="reproduced" if ok else "differs", why="" if ok else "a rotated calibration scores higher"))
    return out


#: Eq. 1-2 on the hand-worked pairs: the code within this of the values by hand (float64 round-off).
HAND_TOL = 1e-12


def hand_examples() -> dict:
    """Eq. 1 (L2 normalisation) and Eq. 2 (the cross-path score S1) on five pairs worked out by hand.

    Returns
    -------
    dict
        ``s1`` (5,) the code's S1, ``by_hand`` (5,), ``error`` the largest
        difference (Eq. 1 and Eq. 2), and ``claims``: one
        :func:`dynlcd.experiments._pages.hand_claim` per equation, each
        *reproduced* within :data:`HAND_TOL`.
    """
    from dynlcd import dynamics, scorecard
    from dynlcd.experiments._pages import hand_claim

    f_bev = np.array([[3.0, 4.0], [1.0, 0.0], [1.0, 1.0], [0.0, 2.0], [0.0, 0.0]])
    f_img = np.array([[6.0, 8.0], [-2.0, 0.0], [1.0, 0.0], [5.0, 0.0], [1.0, 0.0]])
    by_hand = np.array([0.0, 1.0, (1 - 2 ** -0.5) / 2, 0.5, 0.5])
    s1 = dynamics.cross_path_score(f_bev, f_img)
    err2 = float(np.abs(s1 - by_hand).max())
    eq1 = dynamics.l2_normalize(f_bev[:1])
    err1 = float(np.abs(eq1 - [[3 / (5 + 1e-8), 4 / (5 + 1e-8)]]).max())
    claims = [
        hand_claim("001", "Eq. 1", err=err1, tol=HAND_TOL, paper_value=scorecard.paper_value("001", "Eq. 1"),
                   ours=f"(3, 4) -> (3, 4)/(5 + 1e-8), error {err1:.1e}", data="hand-worked example", settings="c = 1e-8"),
        hand_claim("001", "Eq. 2", err=err2, tol=HAND_TOL, paper_value=scorecard.paper_value("001", "Eq. 2"),
                   ours=f"5 hand-worked pairs, max error {err2:.1e}", data="hand-worked example",
                   settings="c = 1e-8; zero vector -> U = 0")]
    return dict(s1=s1, by_hand=by_hand, error=max(err1, err2), claims=claims)
