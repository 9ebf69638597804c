"""How well the two cues and their fusion find moving keypoints: both readings, ROC AUC vs labels.

Readings (same keypoints, same image samples, same suppressor settings):

- ``literal``: Eq. 1-10 as written — S1 from the raw BEV and image
  descriptors, S2 from "a keypoint was detected in the world cell" over the
  cells in the sensor's field of view;
- ``practitioner``: S1 after the fitted :class:`dynlcd.dynamics.CrossModalProjection`
  (ridge map from BEV to image descriptors, fitted on the first
  ``fit_frames`` frames, which are then left out of every AUC), S2 from
  occupied evidence — a LiDAR return above the road in the cell
  (``hit="structure"``), exposure counted only where the scan has returns
  (``exposure="returns"``).

Labels: a keypoint is moving when a moving point lies in its 3 x 3 BEV cell
neighbourhood (:func:`dynlcd.dynamics.moving_features`). Sequences: the
first frames of the Table 3 towns at the ``kitti-like`` and ``high-dynamic``
levels, and the real SemanticKITTI pair 08/720 -> 08/1500 (persistence only:
the real data has no images for 08, so S1 and q are not defined there).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynlcd.experiments import table3
from dynlcd.experiments._base import Table, cached, resolve_conf

__all__ = ["CuesConf", "confs", "main"]


@dataclass(frozen=True)
class CuesConf:
    """Settings.

    Attributes
    ----------
    table3 : str
        The ``table3.confs`` entry whose first town is used at each level.
    levels : tuple of str
        ``data_synth`` presets (dynamic levels).
    frames : int
        Frames of each town used (from the first).
    fit_frames : int
        Frames that fit the cross-modal projection (excluded from the AUCs).
    extractor : str
        :func:`dynlcd.features.default_extractor` name ("auto": ALIKE-T when found).
    data_root : str or None
    """

    table3: str = "full"
    levels: tuple[str, ...] = ("kitti-like", "high-dynamic")
    frames: int = 100
    fit_frames: int = 20
    extractor: str = "auto"
    data_root: str | None = None


confs: dict[str, CuesConf] = {
    "smoke": CuesConf(table3="smoke", frames=40, fit_frames=10, extractor="builtin"),
    "full": CuesConf(),
}


def _readings(results, poses, fit_frames: int) -> dict:
    from dynlcd.dynamics import CrossModalProjection, auc_table, replay

    fit = [r.sample for r in results[:fit_frames]]
    fb = np.concatenate([s.f_bev[s.valid] for s in fit])
    fi = np.concatenate([s.f_img[s.valid] for s in fit])
    proj = CrossModalProjection().fit(fb, fi)
    practitioner = replay(results, poses, projection=proj, hit="structure", exposure="returns")
    out: dict[str, Any] = {}
    for name, res in (("literal", results), ("practitioner", practitioner)):
        a = auc_table(res, skip=fit_frames)
        out[name] = {k: a[k] for k in ("s1", "s2", "q")}
        out["n_moving"], out["n_static"] = a["n_moving"], a["n_static"]
    return out


def _synthetic(conf: CuesConf, preset: str, extractor) -> dict:
    from dynlcd.dynamics import run_sequence

    t3 = dataclasses.replace(table3.confs[conf.table3], preset=preset)
    ds, meta = table3._dataset(t3, int(t3.test_seeds[0]))
    n = min(conf.frames, len(ds))
    res = run_sequence(ds, extractor, cam=2, frames=range(n), keep_bev=True)
    out = _readings(res, ds.poses_lidar, conf.fit_frames)
    return {"level": preset, "frames": n, "moving points": meta["dynamic_share_measured"], **out}


def _real_pair(root, extractor) -> dict:
    """Persistence on 08/1500 with 08/720 as its only history (a reverse revisit 3.6 m away)."""
    from dynlcd.bev import BevConfig, point_cloud_to_bev
    from dynlcd.datasets.kitti import KittiOdometry
    from dynlcd.dynamics import DynamicSuppressor, SuppressorConfig, _frame_maps, moving_features

    ds = KittiOdometry(root / "kitti" / "odometry" / "dataset", "08", strict=False)
    bev_cfg = BevConfig()
    out: dict[str, Any] = {}
    for reading, (hit, exposure) in (("literal", ("features", "fov")), ("practitioner", ("structure", "returns"))):
        sup = DynamicSuppressor(SuppressorConfig.preset("default", variant="persistence"), bev=bev_cfg)
        for i in (720, 1500):
            fr = ds[i]
            bev = point_cloud_to_bev(fr.scan, bev_cfg)
            f = extractor.extract(bev.image)
            hit_map, exposed = _frame_maps(bev, hit, exposure)
            z = np.zeros((len(f), extractor.dim), np.float32)
            poses = ds.poses_lidar
            if poses is None:
                raise FileNotFoundError("08: the poses are missing")
            o = sup.step(f.keypoints.astype(np.float32), f.descriptors, z, np.zeros(len(f), bool), poses[i],
                         hit_map=hit_map, exposed_map=exposed)
        if fr.labels is None:
            raise FileNotFoundError("08/001500: its SemanticKITTI labels are missing")
        mov = moving_features(bev, fr.labels, f.keypoints, radius=1)
        out[reading] = {"s1": float("nan"), "s2": table3._auc(mov, o.s2), "q": float("nan")}
        out["n_moving"], out["n_static"] = int(mov.sum()), int((~mov).sum())
    return {"level": "real KITTI 08/1500 (history: 08/720)", "frames": 2,
            "moving points": float("nan"), **out}


def main(conf: CuesConf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         **overrides) -> Table:
    """AUC of S1, S2 and q per level and reading (one row each)."""
    conf = resolve_conf(conf, confs, **overrides)
    import data_synth
    from data_synth.build import code_version
    from dynlcd.features import default_extractor
    from dynlcd.paths import data_root

    root = data_root(conf.data_root)

    def compute():
        ex = default_extractor(conf.extractor, root)
        rows = [_synthetic(conf, lv, ex) for lv in conf.levels]
        if root is not None and (root / "kitti/odometry/dataset/sequences/08/labels/001500.label").is_file():
            rows.append(_real_pair(root, ex))
        return {"extractor": ex.name, "rows": rows}

    out = cached("cues", conf, compute, cache_dir=cache_dir, use_cache=use_cache,
                 extra=(str(root), data_synth.__version__, code_version()))
    table = []
    for r in out["rows"]:
        for reading in ("literal", "practitioner"):
            table.append({"sequence": r["level"], "reading": reading, "AUC S1": r[reading]["s1"],
                          "AUC S2": r[reading]["s2"], "AUC q": r[reading]["q"],
                          "moving / static keypoints": f"{r['n_moving']} / {r['n_static']}",
                          "extractor": out["extractor"]})
    return Table(table)
