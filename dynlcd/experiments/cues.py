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
  (``exposure="returns"``);
- ``track``: the practitioner reading with S2 smoothed per feature track
  instead of per 0.4 m world cell (:func:`dynlcd.dynamics.replay_tracks`):
  keypoints are linked frame to frame with the known poses (nearest within
  0.6 m), each frame's evidence is the occupied-evidence persistence of the
  most persistent seen cell in the keypoint's 3 x 3 world cells, and the
  track averages it with forgetting 0.9; S1 as ``practitioner``.

Labels: a keypoint is moving when a moving point lies in its 3 x 3 BEV cell
neighbourhood (:func:`dynlcd.dynamics.moving_features`). Sequences: the
first frames of the Table 3 towns at the ``kitti-like`` and ``high-dynamic``
levels, and the real SemanticKITTI pair 08/720 -> 08/1500 (BEV persistence
only: the cross-path cue needs camera images, and the real data has none for
08, so S1 and q are not defined there).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments import table3
from dynlcd.experiments._base import Table, cached, kitti_inputs, resolve_conf, weights_inputs

__all__ = ["READINGS", "CuesConf", "auc_interval", "confs", "main", "track_sensitivity"]

#: The readings of the cues, in table order (see the module docstring).
READINGS = ("literal", "practitioner", "track")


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
    track_radii : tuple of float
        Association radii (m) of the ``track`` reading's sensitivity table
        (the reading itself uses ``TrackConfig().radius``, 0.6 m).
    """

    table3: str = "full"
    levels: tuple[str, ...] = ("kitti-like", "high-dynamic")
    frames: int = 100
    fit_frames: int = 20
    extractor: str = "auto"
    data_root: str | None = None
    track_radii: tuple[float, ...] = (0.6, 1.0, 1.5)


confs: Presets[CuesConf] = Presets("cues experiment", {
    "smoke": CuesConf(table3="smoke", frames=40, fit_frames=10, extractor="builtin"),
    "full": CuesConf(),
})


def _readings(results, poses, fit_frames: int, radii=()) -> dict:
    from dynlcd.dynamics import CrossModalProjection, TrackConfig, auc_table, replay, replay_tracks

    fit = [r.sample for r in results[:fit_frames]]
    fb = np.concatenate([s.f_bev[s.valid] for s in fit])
    fi = np.concatenate([s.f_img[s.valid] for s in fit])
    proj = CrossModalProjection().fit(fb, fi)
    practitioner = replay(results, poses, projection=proj, hit="structure", exposure="returns")
    track = replay_tracks(results, poses, projection=proj, hit="structure", exposure="returns")
    out: dict[str, Any] = {}
    for name, res in (("literal", results), ("practitioner", practitioner), ("track", track)):
        a = auc_table(res, skip=fit_frames)
        out[name] = {k: a[k] for k in ("s1", "s2", "q")}
        out["n_moving"], out["n_static"] = a["n_moving"], a["n_static"]
    out["track_length"] = _track_lengths(track[fit_frames:])
    res = [r for r in results[fit_frames:] if r.moving is not None]
    ok = np.concatenate([r.sample.valid for r in res])
    mov = np.concatenate([r.moving for r in res])
    out["n_moving_s1"], out["n_static_s1"] = int((mov & ok).sum()), int((~mov & ok).sum())
    sens = []
    for rad in radii:
        for er in (0, 1):
            tr = replay_tracks(results, poses, projection=proj, hit="structure", exposure="returns",
                               track=TrackConfig(radius=float(rad)), evidence_radius=er)
            a = auc_table(tr, skip=fit_frames)
            ln = np.concatenate([r.out.extra["track_length"] for r in tr[fit_frames:]])
            sens.append({"radius": float(rad), "evidence_radius": er, "s2": a["s2"], "q": a["q"],
                         "linked": float((ln > 1).mean())})
    out["sensitivity"] = sens
    return out


def _track_lengths(track) -> dict:
    """Share of the moving and of the static keypoints that continue a track (linked to the previous frame)."""
    res = [r for r in track if r.moving is not None]
    mov = np.concatenate([r.moving for r in res])
    ln = np.concatenate([r.out.extra["track_length"] for r in res])
    return {k: float((ln[m] > 1).mean()) if m.any() else float("nan") for k, m in (("moving", mov), ("static", ~mov))}


def auc_interval(auc: float, n_pos: int, n_neg: int, z: float = 1.959964) -> tuple[float, float]:
    """95 % interval of a ROC AUC by the Hanley-McNeil standard error, clipped to [0, 1].

    Treats the keypoints as independent (they are pooled over frames, so the
    interval is optimistic); NaN when the AUC is NaN or a class is empty.
    """
    a = float(auc)
    if not np.isfinite(a) or n_pos < 1 or n_neg < 1:
        return float("nan"), float("nan")
    q1, q2 = a / (2 - a), 2 * a * a / (1 + a)
    var = (a * (1 - a) + (n_pos - 1) * (q1 - a * a) + (n_neg - 1) * (q2 - a * a)) / (n_pos * n_neg)
    h = z * float(np.sqrt(max(var, 0.0)))
    return max(0.0, a - h), min(1.0, a + h)


def _synthetic(conf: CuesConf, preset: str, extractor) -> dict:
    from dynlcd.dynamics import run_sequence

    t3 = dataclasses.replace(table3.confs[conf.table3], preset=preset)
    ds, meta = table3.town_data(t3, int(t3.test_seeds[0]))
    n = min(conf.frames, len(ds))
    res = run_sequence(ds, extractor, cam=2, frames=range(n), keep_bev=True)
    out = _readings(res, ds.poses_lidar, conf.fit_frames, conf.track_radii)
    return {"level": preset, "frames": n, "moving points": meta["dynamic_share_measured"], **out}


def _real_pair(root, extractor) -> dict:
    """Persistence on 08/1500 with 08/720 as its only history (a reverse revisit 3.6 m away).

    BEV only: the cross-path cue needs camera images, which the real data
    does not have for 08 (S1 and q are NaN).
    """
    from dynlcd.bev import BevConfig, point_cloud_to_bev
    from dynlcd.datasets.kitti import KittiOdometry
    from dynlcd.dynamics import CrossPathSample, FrameResult, moving_features, replay, replay_tracks

    ds = KittiOdometry(root / "kitti" / "odometry" / "dataset", "08", strict=False)
    poses = ds.poses_lidar
    if poses is None:
        raise FileNotFoundError("08: the poses are missing")
    bev_cfg = BevConfig()
    frames = []
    for i in (720, 1500):
        fr = ds[i]
        if fr.labels is None:
            raise FileNotFoundError(f"08/{i:06d}: its SemanticKITTI labels are missing")
        bev = point_cloud_to_bev(fr.scan, bev_cfg)
        f = extractor.extract(bev.image)
        n = len(f)
        smp = CrossPathSample(bev=bev, bev_xy=f.keypoints.astype(np.float32), f_bev=f.descriptors,
                              f_img=np.zeros((n, extractor.dim), np.float32), valid=np.zeros(n, bool),
                              uv=np.full((n, 2), np.nan), scores=f.scores)
        frames.append(FrameResult(index=i, sample=smp, out=None,  # type: ignore[arg-type]  # filled by replay
                                  moving=moving_features(bev, fr.labels, f.keypoints, radius=1)))
    readings = {"literal": replay(frames, poses, "default", hit="features", exposure="fov"),
                "practitioner": replay(frames, poses, "default", hit="structure", exposure="returns"),
                "track": replay_tracks(frames, poses, "default", hit="structure", exposure="returns")}
    out: dict[str, Any] = {}
    mov = frames[-1].moving
    assert mov is not None
    for name, res in readings.items():
        out[name] = {"s1": float("nan"), "s2": table3.label_auc(mov, res[-1].out.s2), "q": float("nan")}
    out["n_moving"], out["n_static"] = int(mov.sum()), int((~mov).sum())
    out["track_length"] = _track_lengths(readings["track"][-1:])
    return {"level": "real KITTI 08/1500 (history: 08/720; BEV only)", "frames": 2,
            "moving points": float("nan"), **out}


def _run(conf: CuesConf, cache_dir, use_cache: bool) -> dict:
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

    return cached("cues", conf, compute, inputs=[*weights_inputs(root), *kitti_inputs(root, "08", [720, 1500])],
                  cache_dir=cache_dir, use_cache=use_cache, extra=(data_synth.__version__, code_version()))


def main(conf: CuesConf | str = "smoke", *, cache_dir=None, progress: bool = False, use_cache: bool = True,
         **overrides) -> Table:
    """AUC of S1, S2 and q per sequence and reading (one row each; see :data:`READINGS`).

    Each AUC comes with a 95 % interval (:func:`auc_interval`; for S1 over
    the keypoints with a valid image sample) and the counts of moving and
    static keypoints.
    """
    conf = resolve_conf(conf, confs, **overrides)
    out = _run(conf, cache_dir, use_cache)
    table = []
    for r in out["rows"]:
        n1, n0 = int(r["n_moving"]), int(r["n_static"])
        for reading in READINGS:
            tl = r["track_length"] if reading == "track" else {}
            row = {"sequence": r["level"], "reading": reading}
            for k in ("s1", "s2", "q"):
                a = float(r[reading][k])
                lo, hi = (auc_interval(a, int(r.get("n_moving_s1", 0)), int(r.get("n_static_s1", 0))) if k == "s1"
                          else auc_interval(a, n1, n0))
                row[f"AUC {k.upper() if k != 'q' else 'q'}"] = a
                row[f"{k.upper() if k != 'q' else 'q'} 95 %"] = "—" if not np.isfinite(lo) else f"[{lo:.2f}, {hi:.2f}]"
            row["moving / static keypoints"] = f"{n1} / {n0}"
            row["linked to a track, moving / static"] = (
                " / ".join("—" if not np.isfinite(float(tl[k])) else f"{100 * float(tl[k]):.0f} %"
                           for k in ("moving", "static")) if tl else "—")
            row["extractor"] = out["extractor"]
            table.append(row)
    return Table(table)


def track_sensitivity(conf: CuesConf | str = "smoke", *, cache_dir=None, use_cache: bool = True,
                      **overrides) -> Table:
    """The ``track`` reading's AUCs at other association radii and evidence neighbourhoods (synthetic levels).

    Same run and cache as :func:`main`. ``evidence radius`` 0 reads only the
    keypoint's own world cell, 1 its 3 x 3 cells; ``linked`` is the share of
    keypoints continuing a track.
    """
    conf = resolve_conf(conf, confs, **overrides)
    out = _run(conf, cache_dir, use_cache)
    return Table({"sequence": r["level"], "association radius (m)": s["radius"],
                  "evidence radius (cells)": s["evidence_radius"], "AUC S2": s["s2"], "AUC q": s["q"],
                  "linked": s["linked"]} for r in out["rows"] for s in r.get("sensitivity", []))
