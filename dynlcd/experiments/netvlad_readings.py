"""Page 26: NetVLAD's two soft-weight readings on real KITTI descriptors, and a small triplet-training demonstration.

``main`` describes six real scans (KITTI 00 frames 0, 1, 5, 15 and the
reverse loop 08/720–08/1500) with the pipeline's BEV features (ALIKE-T, or
the built-in extractor without its weights), fits k-means centres on them,
and compares the global descriptors of the ``"scale"`` and
``"contribution"`` readings with no weights, oracle weights (0 on
moving-object cells) and a uniform 0.5; then trains a layer with the triplet
loss on a toy two-lap sequence (:func:`triplet_demo`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import kitti_inputs, resolve_conf, weights_inputs
from dynlcd.experiments._pages import run_page

__all__ = ["Conf", "confs", "main", "triplet_demo", "verdicts", "SCANS", "UNCHANGED_TOL", "NAME"]

NAME = "netvlad_readings"
#: Column headers of the table.
LABELS = {"cos_true_loop": "cos(1500, 720)", "max_cos_other": "max cos(1500, 00/*)", "change_vs_none": "change vs none",
          "mean_cos_all": "mean cos, all pairs"}
#: The real scans described: sequence -> frames.
SCANS = (("00", (0, 1, 5, 15)), ("08", (720, 1500)))


@dataclass(frozen=True)
class Conf:
    """Settings of page 26.

    Attributes
    ----------
    data_root : str or None
        Real-data folder (KITTI with SemanticKITTI labels of 08, ALIKE weights).
    clusters : int
        NetVLAD K.
    seed : int
        k-means, toy data and training seed.
    epochs : int
        Triplet epochs of the demonstration.
    """

    data_root: str | None = None
    clusters: int = 16
    seed: int = 0
    epochs: int = 6


confs = Presets("netvlad_readings experiment", {"smoke": Conf(epochs=3), "full": Conf(epochs=8)})


def triplet_demo(seed: int = 0, epochs: int = 6, *, progress: bool = False) -> dict:
    """Triplet training on a toy two-lap sequence (40 places, 8 noisy descriptors each).

    Returns
    -------
    dict
        ``before`` / ``after``: second-lap top-1 recall on the training frames
        themselves; ``history``: mean loss per epoch.
    """
    from dynlcd.netvlad import NetVLADLayer, TripletConfig, train_triplet
    from dynlcd.retrieval import search

    rng = np.random.default_rng(seed)
    n_places, dim = 40, 16
    protos = [rng.normal(size=(8, dim)) for _ in range(n_places)]
    descs, pos = [], []
    for _lap in range(2):
        for p in range(n_places):
            descs.append((protos[p] + 1.0 * rng.normal(size=protos[p].shape)).astype(np.float32))
            pos.append([10.0 * p, 0.0])
    layer = NetVLADLayer(dim=dim, n_clusters=8).init_from_descriptors(np.concatenate(descs), seed=seed)

    def recall():
        g = np.array([layer.describe(d) for d in descs])
        best, _ = search(g, k=1, exclusion=10).best
        return float(np.mean(best[n_places:] == np.arange(n_places)))

    before = recall()
    hist = train_triplet(layer, descs, np.array(pos), config=TripletConfig(pos_radius=1.0, neg_radius=20.0, min_gap=10,
                                                                           epochs=epochs, batch=8, lr=5e-3),
                         seed=seed, progress=progress)
    return dict(before=before, after=recall(), history=[float(h) for h in hist])


def _real(conf: Conf, root):
    import torch

    from dynlcd import bev
    from dynlcd.datasets.kitti import KittiOdometry, is_moving
    from dynlcd.features import alike_available
    from dynlcd.netvlad import NetVLADLayer
    from dynlcd.pipeline import LoopPipeline
    from dynlcd.retrieval import cosine_similarity

    torch.set_num_threads(1)
    kroot = root / "kitti" / "odometry" / "dataset"
    weights = root / "weights" / "alike"
    preset = "fused" if alike_available("alike-t", weights) else "fast"
    pipe = LoopPipeline(preset, weights=weights if preset == "fused" else None)
    frames = {}
    for seq, idx in SCANS:
        ds = KittiOdometry(kroot, seq, strict=False)
        for i in idx:
            fr = ds[i]
            f, _ = pipe.frame_features(fr)
            w = np.ones(len(f))
            if fr.labels is not None:
                # BEV cells holding a moving point -> oracle weight 0 for keypoints in them
                moving_cells = bev.point_cloud_to_bev(fr.scan, pipe.bev_config).labels_per_cell(is_moving(fr.labels))
                col = np.clip(np.round(f.pix[:, 0]).astype(int), 0, moving_cells.shape[1] - 1)
                row = np.clip(np.round(f.pix[:, 1]).astype(int), 0, moving_cells.shape[0] - 1)
                w[moving_cells[row, col]] = 0.0
            frames[f"{seq}/{i:06d}"] = (f.desc, w)
    pool = np.concatenate([d for d, _ in frames.values()])
    base = NetVLADLayer(dim=pool.shape[1], n_clusters=conf.clusters).init_from_descriptors(pool, seed=conf.seed)
    names = list(frames)
    i, j = names.index("08/001500"), names.index("08/000720")
    rows, ref = [], {}
    for weighting in ("scale", "contribution"):
        layer = base.with_weighting(weighting)
        for wname in ("none", "oracle", "uniform 0.5"):
            parts = []
            for n in names:
                d, w = frames[n]
                wt = None if wname == "none" else (w if wname == "oracle" else np.full(len(d), 0.5))
                parts.append(layer.describe(d, wt))
            g = np.array(parts)
            if wname == "none":
                ref[weighting] = g
            s = cosine_similarity(g, g)
            rows.append(dict(reading=weighting, weights=wname, cos_true_loop=float(s[i, j]),
                             max_cos_other=float(max(s[i, names.index(n)] for n in names if n.startswith("00/"))),
                             change_vs_none=float(np.abs(g - ref[weighting]).max()),
                             mean_cos_all=float(s[np.triu_indices(len(g), 1)].mean())))
    scans = [dict(scan=n, keypoints=len(d), on_moving=int((w == 0).sum())) for n, (d, w) in frames.items()]
    return dict(preset=preset, extractor=pipe.extractor.name, n_descriptors=len(pool), alpha=float(base.alpha),
                scans=scans, rows=rows)


def _compute(conf: Conf, keep: bool, progress: bool = False):
    from dynlcd.paths import data_root

    root = data_root(conf.data_root)
    real = None
    if root is not None and (root / "kitti" / "odometry" / "dataset" / "sequences" / "08" / "labels").is_dir():
        real = _real(conf, root)
    return dict(real=real, triplet=triplet_demo(conf.seed, conf.epochs, progress=progress)), {}


def main(conf: Conf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         figures: bool = False) -> dict:
    """Run page 26's measurements.

    Returns
    -------
    dict
        ``real`` (None without the data): per reading × weights the cosine of
        the true loop, the best cosine to another place, the change vs no
        weights and the mean cosine; ``triplet``: :func:`triplet_demo`.
    """

    conf = resolve_conf(conf, confs)
    return run_page(NAME, conf, lambda keep: _compute(conf, keep, progress), cache_dir=cache_dir, use_cache=use_cache,
                    figures=figures, inputs=[*weights_inputs(conf.data_root),
                                            *(p for seq, idx in SCANS for p in kitti_inputs(conf.data_root, seq, idx))])


#: A descriptor "unchanged" by uniform weights: no entry moves by more than this (float32 round-off).
UNCHANGED_TOL = 1e-5


def verdicts(result: dict, conf: Conf | str = "smoke") -> list[dict]:
    """Page 26's claim on the two soft-weight readings, as keyword arguments of :func:`dynlcd.scorecard.claim`.

    "Soft weights applied before NetVLAD (f~ = w f)" is *reproduced* when,
    on the real scans, a uniform weight of 0.5 leaves the ``contribution``
    reading's descriptors unchanged (within :data:`UNCHANGED_TOL`) and
    moves the ``scale`` reading's (the two readings differ as the
    conventions page says), else it *differs*; no claim without the data.
    """
    real = result.get("real")
    if not real:
        return []
    c = resolve_conf(conf, confs)
    change = {r["reading"]: r["change_vs_none"] for r in real["rows"] if r["weights"] == "uniform 0.5"}
    ok = change.get("contribution", math.inf) <= UNCHANGED_TOL < change.get("scale", 0.0)
    scans = ", ".join(sorted({s["scan"] for s in real["scans"]}))
    return [dict(
        paper="001", item="Sec. 2.2-2.4: soft weights applied before NetVLAD (f~ = w f)",
        paper_value=_paper_value(),
        ours=(f"both readings implemented; a uniform w = 0.5 changes the 'contribution' reading by "
              f"{change.get('contribution', math.nan):.1e} and the 'scale' reading by {change.get('scale', math.nan):.1e}"
              " (table below)"),
        data=f"KITTI odometry real scans {scans}, {real['extractor']} on BEV",
        settings=f"K={c.clusters}, k-means seed {c.seed}, alpha from the data; unchanged: <= {UNCHANGED_TOL:g}",
        status="reproduced" if ok else "differs",
        why="" if ok else "a uniform weight does not separate the two readings as stated")]


def _paper_value() -> str:
    from dynlcd import scorecard

    return scorecard.paper_value("001", "Sec. 2.3, soft weights")
