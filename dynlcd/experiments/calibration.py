"""Calibration of the synthetic streets against real KITTI, side by side.

Every statistic is computed the same way on real KITTI scans and frames
(read from the real-data folder) and on frames of a ``data_synth`` preset
rendered in memory, and judged against a band on the ratio synthetic / real
median. Nothing real is typed in: without the real-data folder the real
column is empty and no band is judged.

Statistics (per LiDAR scan unless noted)

- ``structure_cells``: 0.4 m BEV cells within +-40 m holding a return more
  than 0.3 m above the road (the road height is the mode of the heights of
  returns 3-15 m away);
- ``range_median``, ``range_p90``: horizontal range of all returns (m);
- ``points``: returns per scan;
- ``moving_share``: share of returns on moving objects (labels 252-259),
  pooled over the scans (real: the SemanticKITTI-labelled 08 scans);
- ``sift_keypoints``: OpenCV SIFT keypoints of a grey frame at 620 x 188;
- ``false_verification``: share of unrelated scan pairs (> ``fv_min_distance``
  apart, each unordered pair once; real: KITTI 00 against 08) that pass the
  pipeline's BEV RANSAC, on a traffic-free synthetic town.

Beside the banded rows, :func:`diagnostics` reports what explains the
misses: the pooled moving share with a bootstrap interval over scans and
without its largest scan, where the moving returns are (range), the
false-verification rates with Wilson intervals and Fisher's exact test of
synthetic against real, the RANSAC inlier counts of the unrelated pairs, and
the rate per town.

``data_synth`` is imported only inside the functions that render (``dynlcd``
itself never imports it).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dynlcd._presets import Presets
from dynlcd.experiments._base import KITTI, Table, cached, data_inputs, resolve_conf

__all__ = ["BANDS", "CalibrationConf", "confs", "diagnostics", "ground_roughness", "image_keypoints", "main",
           "real_samples", "road_height", "scan_stats", "synthetic_samples"]

log = logging.getLogger(__name__)

#: statistic -> (low, high) band on synthetic / real (ratio of medians); "abs" bands are absolute values.
BANDS: dict[str, tuple[str, float, float]] = {
    "structure_cells": ("ratio", 0.7, 1.5),
    "range_median": ("ratio", 0.75, 1.3),
    "range_p90": ("ratio", 0.7, 1.4),
    "points": ("ratio", 0.8, 1.2),
    "sift_keypoints": ("ratio", 0.7, 1.3),
    "moving_share": ("abs", 0.0, 0.02),
    "false_verification": ("abs", 0.0, 0.1),
}

#: the real scans and frames used (relative to ``<data_root>/kitti``), and the unrelated real pairs.
REAL_SCANS = ("00/velodyne/000000", "00/velodyne/000001", "00/velodyne/000005", "00/velodyne/000015",
              "08/velodyne/000720", "08/velodyne/001500")
REAL_PAIRS = tuple((a, b) for a in REAL_SCANS[:4] for b in REAL_SCANS[4:])


@dataclass(frozen=True)
class CalibrationConf:
    """Settings of the calibration run.

    Attributes
    ----------
    preset : str
        ``data_synth`` preset compared with KITTI.
    seeds : tuple of int
        Town seeds (one town each).
    frames_per_town : int
        Frames sampled evenly along each town's route (scans, images, pairs).
    fv_min_distance : float
        Two frames further apart than this (m) form an unrelated pair (more
        than the 80 m across the two +-40 m BEV images: no shared cell, so a
        verified pair is aliasing, not a true geometric match).
    pipeline : str
        ``LoopPipeline`` preset for the verification ("fused": ALIKE-T, falling
        back to "fast", the built-in extractor, without ALIKE weights).
    data_root : str or None
        Real-data folder (None: :func:`dynlcd.data_root`).
    overrides : tuple of (str, value)
        Extra ``data_synth.presets.get`` overrides (e.g. ``(("frames", 200),)``).
    """

    preset: str = "kitti-like"
    seeds: tuple[int, ...] = (0,)
    frames_per_town: int = 8
    fv_min_distance: float = 100.0
    pipeline: str = "fused"
    data_root: str | None = None
    overrides: tuple[tuple[str, object], ...] = field(default_factory=tuple)


confs: Presets[CalibrationConf] = Presets("calibration experiment", {
    "test": CalibrationConf(frames_per_town=3, pipeline="fast"),
    "smoke": CalibrationConf(frames_per_town=4, pipeline="fast"),
    "full": CalibrationConf(seeds=(0, 1, 2, 3, 4, 5), frames_per_town=8),
})


# --------------------------------------------------------------------------- statistics

def road_height(points: np.ndarray) -> float:
    """Height of the road under the sensor: the mode (5 cm bins) of the z of returns 3-15 m away.

    Parameters
    ----------
    points : ndarray, shape (N, >=3), float
        Velodyne-frame points.
    """
    p = np.asarray(points)
    r = np.hypot(p[:, 0], p[:, 1])
    z = p[(r > 3) & (r < 15), 2]
    if len(z) == 0:
        return float(np.median(p[:, 2])) if len(p) else 0.0
    h, e = np.histogram(z, bins=np.arange(z.min(), z.max() + 0.1, 0.05))
    return float(e[int(h.argmax())] + 0.025)


def ground_roughness(points: np.ndarray, *, near: float = 4.0, far: float = 20.0, band: float = 0.25) -> float:
    """Standard deviation (m) of the ground returns about their plane: how uneven the road looks.

    The returns ``near``-``far`` metres away within ``band`` of :func:`road_height` are fitted by a
    plane ``z = a x + b y + c`` (least squares, then once more without the residuals beyond three
    median absolute residuals: kerbs, low objects); the result is the standard deviation of the kept
    residuals (NaN with fewer than 100 such returns). It includes the range noise (KITTI's HDL-64E
    about 2 cm) and the road's camber.

    Parameters
    ----------
    points : ndarray, shape (N, >=3), float
        Velodyne-frame points.
    """
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] < 3:
        raise ValueError(f"points: expected an (N, >=3) array, got shape {p.shape}")
    g = road_height(p)
    r = np.hypot(p[:, 0], p[:, 1])
    m = (r > near) & (r < far) & (np.abs(p[:, 2] - g) < band)
    if m.sum() < 100:
        return float("nan")
    A = np.c_[p[m, 0], p[m, 1], np.ones(int(m.sum()))]
    z = p[m, 2]
    c, *_ = np.linalg.lstsq(A, z, rcond=None)
    res = z - A @ c
    keep = np.abs(res) <= 3.0 * np.median(np.abs(res)) + 1e-9
    c, *_ = np.linalg.lstsq(A[keep], z[keep], rcond=None)
    return float(np.std(z[keep] - A[keep] @ c))


def scan_stats(points: np.ndarray, labels: np.ndarray | None = None, *, cell: float = 0.4, extent: float = 40.0,
               min_height: float = 0.3) -> dict:
    """Statistics of one scan.

    Parameters
    ----------
    points : ndarray, shape (N, >=3), float32
        Velodyne-frame points.
    labels : ndarray, shape (N,), uint32, optional
        SemanticKITTI labels (moving classes 252-259); None: ``moving_share`` is NaN.

    Returns
    -------
    dict
        ``points``, ``structure_cells``, ``range_median``, ``range_p90``,
        ``moving_share``, and the median and 5th percentile of the horizontal
        range of the moving returns, ``moving_range_median``,
        ``moving_range_p5`` (NaN without labels or moving returns), and
        ``ground_roughness`` (:func:`ground_roughness`).
    """
    p = np.asarray(points, np.float64)
    if p.ndim != 2 or p.shape[1] < 3:
        raise ValueError(f"points: expected an (N, >=3) array, got shape {p.shape}")
    g = road_height(p)
    r = np.hypot(p[:, 0], p[:, 1])
    m = (np.abs(p[:, 0]) < extent) & (np.abs(p[:, 1]) < extent) & (p[:, 2] > g + min_height)
    cells = np.unique(np.floor(p[m, :2] / cell).astype(np.int64), axis=0) if m.any() else np.zeros((0, 2))
    moving = moving_range = moving_near = float("nan")
    if labels is not None:
        cls = np.asarray(labels).astype(np.uint32) & 0xFFFF
        mov = (cls >= 252) & (cls <= 259)
        moving = float(mov.mean()) if len(cls) else 0.0
        if mov.any():
            moving_range, moving_near = float(np.median(r[mov])), float(np.percentile(r[mov], 5))
    return {"points": int(len(p)), "structure_cells": int(len(cells)),
            "range_median": float(np.median(r)) if len(r) else float("nan"),
            "range_p90": float(np.percentile(r, 90)) if len(r) else float("nan"), "moving_share": moving,
            "moving_range_median": moving_range, "moving_range_p5": moving_near,
            "ground_roughness": ground_roughness(p) if len(p) else float("nan")}


def image_keypoints(grey: np.ndarray, size: tuple[int, int] = (620, 188)) -> int:
    """OpenCV SIFT keypoints (default settings) of a grey image resized to ``size`` (W, H)."""
    import cv2

    im = np.asarray(grey)
    if im.ndim == 3:
        im = cv2.cvtColor(im, cv2.COLOR_RGB2GRAY)
    if (im.shape[1], im.shape[0]) != tuple(size):
        im = cv2.resize(im, tuple(size), interpolation=cv2.INTER_AREA)
    return len(cv2.SIFT_create().detect(im, None))  # type: ignore[attr-defined]  # cv2's stubs lack SIFT_create


def _pipeline(name: str, root: Path | None):
    from dynlcd.features import alike_available
    from dynlcd.pipeline import LoopPipeline

    weights = None if root is None else root / "weights" / "alike"
    if name == "fused" and not alike_available("alike-t", weights):
        log.info("ALIKE weights not found: the verification uses the built-in extractor (preset 'fast')")
        name = "fast"
    return LoopPipeline(name, weights=weights if name == "fused" else None), name


def _false_verifications(frames: list, calib: dict | None, pairs: list[tuple[int, int]], pipe) -> list[dict]:
    from dynlcd.pipeline import verify_pair

    feats = {}
    for k in sorted({i for p in pairs for i in p}):
        f, _, rot = pipe.query_features(frames[k], calib)
        feats[k] = (f, rot)
    out = []
    for a, b in pairs:
        chk = verify_pair(feats[a][1], feats[b][0], pipe.config.ransac, angles=pipe.angles, seed=0)
        out.append({"a": a, "b": b, "inliers": int(chk.n_inliers), "verified": bool(chk.verified)})
    return out


# --------------------------------------------------------------------------- samples

def real_samples(root: Path, pipe=None) -> dict:
    """Per-scan and per-image statistics of the real KITTI data under ``root`` (the real-data folder)."""
    from dynlcd.datasets.base import Frame

    kroot = Path(root) / "kitti"
    seqs = kroot / "odometry" / "dataset" / "sequences"
    scans: list[dict] = []
    frames: list = []
    for rel in REAL_SCANS:
        f = seqs / f"{rel}.bin"
        if not f.is_file():
            raise FileNotFoundError(f"{f}: a real KITTI scan the calibration needs is missing")
        pts = np.fromfile(f, np.float32).reshape(-1, 4)
        lab_f = seqs / rel.replace("velodyne", "labels")
        lab = np.fromfile(lab_f.with_suffix(".label"), np.uint32) if lab_f.with_suffix(".label").is_file() else None
        scans.append({"name": rel, **scan_stats(pts, lab)})
        frames.append(Frame(index=len(frames), name=Path(rel).name, scan=pts))
    import cv2

    ims = sorted((seqs / "00" / "image_0").glob("*.png")) + sorted((kroot / "image_0_unknown_sequence").glob("*.png"))
    images = [{"name": str(p.relative_to(kroot)), "sift_keypoints": image_keypoints(np.asarray(cv2.imread(str(p), 0)))}
              for p in ims]
    fv = []
    if pipe is not None:
        idx = {rel: i for i, rel in enumerate(REAL_SCANS)}
        fv = _false_verifications(frames, None, [(idx[a], idx[b]) for a, b in REAL_PAIRS], pipe)
    return {"scans": scans, "images": images, "false_verification": fv}


def synthetic_samples(preset: str, seed: int, n_frames: int, *, pipe=None, min_distance: float = 60.0,
                      overrides: dict | None = None) -> dict:
    """Statistics of ``n_frames`` frames rendered in memory along a preset's route.

    Scans and images come from the preset as configured (its traffic); the
    false-verification pairs from the same town and poses with no moving
    agents and no parked-car churn.
    """
    import data_synth
    from data_synth.build import STREAM, plan, rng_for
    from data_synth.render import Renderer, develop
    from data_synth.sensors import Camera, velo_to_cam
    from dynlcd.datasets.base import Frame

    kw = dict(overrides or {})
    kw.setdefault("seed", seed)

    def render(cfg, with_images):
        sp = plan(cfg)[0]
        r = Renderer(sp.world, sp.agents, cfg.camera, cfg.lidar, sp.appearance)
        Tr = velo_to_cam(cfg.camera.height_m, cfg.lidar.height_m)
        n = len(sp.track)
        idx = np.unique(np.linspace(min(5, n - 1), n - 1, n_frames).astype(int))
        out = []
        for i in idx:
            T, t, gz = sp.track.T_w_cam[i], float(sp.track.t[i]), float(sp.track.ground_z[i])
            lf = r.lidar(T @ Tr, t, gz, rng=rng_for(cfg.seed, STREAM["lidar"], sp.number, int(i)))
            grey = rgb = None
            if with_images:
                cf = r.camera(T, t + cfg.camera_time_offset, gz)
                rgb, grey = develop(cf.radiance, cfg.camera, rng_for(cfg.seed, STREAM["camera"], sp.number, int(i)))
            out.append((int(i), sp.track.xy[i].copy(), lf, rgb, grey))
        return out, Camera(cfg.camera).projection(0.0), Tr

    cfg = data_synth.presets.get(preset, **kw)
    rendered, _, _ = render(cfg, True)
    scans = [{"frame": i, **scan_stats(lf.points, lf.label)} for i, _, lf, _, _ in rendered]
    images = [{"frame": i, "sift_keypoints": image_keypoints(np.asarray(grey))} for i, _, _, _, grey in rendered]
    fv = []
    if pipe is not None:
        quiet = data_synth.presets.get(preset, **{**kw, "dynamic_ratio": 0.0, "parked_change": 0.0})
        still, P, Tr = render(quiet, True)
        frames = [Frame(index=k, scan=lf.points, image_2=rgb, image_0=grey) for k, (_, _, lf, rgb, grey) in
                  enumerate(still)]
        xy = np.array([s[1] for s in still])
        pairs = [(a, b) for a in range(len(still)) for b in range(a + 1, len(still))
                 if np.linalg.norm(xy[a] - xy[b]) > min_distance]
        fv = _false_verifications(frames, {"P0": P, "P2": P, "Tr": Tr}, pairs, pipe)
    return {"scans": scans, "images": images, "false_verification": fv}


# --------------------------------------------------------------------------- the table

def _values(rows: list[dict], key: str) -> np.ndarray:
    v = np.array([float(r.get(key, "nan")) for r in rows], float)   # cached NaN come back as "nan"
    return v[np.isfinite(v)]


def _median(rows: list[dict], key: str) -> float:
    v = _values(rows, key)
    return float(np.median(v)) if len(v) else float("nan")


def _pooled(rows: list[dict]) -> float:
    """Moving points over all points, over the scans that have labels."""
    rows = [r for r in rows if np.isfinite(float(r["moving_share"]))]
    n = sum(r["points"] for r in rows)
    return float(sum(float(r["moving_share"]) * r["points"] for r in rows) / n) if n else float("nan")


def _wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """:func:`dynlcd.metrics.wilson_interval` at normal quantile ``z``."""
    from dynlcd import metrics

    return metrics.wilson_interval(k, n, metrics.z_to_level(z))


def compare(synth: dict, real: dict | None) -> Table:
    """The calibration table: one row per statistic (synthetic and real medians, ratio, band, inside)."""
    rows = []
    for stat, (kind, lo, hi) in BANDS.items():
        if stat == "false_verification":
            s_rows, r_rows = synth["false_verification"], (real or {}).get("false_verification", [])
            ks, ns = sum(r["verified"] for r in s_rows), len(s_rows)
            kr, nr = sum(r["verified"] for r in r_rows), len(r_rows)
            s_val = ks / ns if ns else float("nan")
            r_val = kr / nr if nr else float("nan")
            s_txt = f"{ks}/{ns}" + (" [{:.2f}, {:.2f}]".format(*_wilson(ks, ns)) if ns else "")
            r_txt = f"{kr}/{nr}" if nr else "—"
        else:
            src = "images" if stat == "sift_keypoints" else "scans"
            s_val = _median(synth[src], stat)
            r_val = _median(real[src], stat) if real else float("nan")
            if stat == "moving_share":   # pooled over the scans, as data_synth's dynamic_ratio is defined
                s_val, r_val = _pooled(synth[src]), _pooled(real[src]) if real else float("nan")
            s_rng = _values(synth[src], stat)
            r_rng = _values(real[src], stat) if real else np.zeros(0)
            s_txt = f"{s_val:.4g} ({s_rng.min():.4g}–{s_rng.max():.4g}, n={len(s_rng)})" if len(s_rng) else "—"
            r_txt = f"{r_val:.4g} ({r_rng.min():.4g}–{r_rng.max():.4g}, n={len(r_rng)})" if len(r_rng) else "—"
        if kind == "ratio":
            ratio = s_val / r_val if np.isfinite(r_val) and r_val > 0 else float("nan")
            inside = bool(lo <= ratio <= hi) if np.isfinite(ratio) else None
            band = f"{lo:g}–{hi:g} × real"
        else:
            ratio = float("nan")
            inside = bool(lo <= s_val <= hi) if np.isfinite(s_val) else None
            band = f"≤ {hi:g}" if lo == 0 else f"{lo:g}–{hi:g}"
        rows.append({"statistic": stat, "synthetic": s_txt, "real KITTI": r_txt, "synthetic_value": s_val,
                     "real_value": r_val, "ratio": ratio, "band": band,
                     "inside": {True: "in", False: "OUT", None: "not judged"}[inside]})
    return Table(rows)


def _bootstrap_pooled(rows: list[dict], n_boot: int = 2000, seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of the pooled moving share, resampling whole scans."""
    rows = [r for r in rows if np.isfinite(float(r["moving_share"]))]
    if not rows:
        return float("nan"), float("nan")
    pts = np.array([r["points"] for r in rows], float)
    mov = np.array([float(r["moving_share"]) for r in rows]) * pts
    idx = np.random.default_rng(seed).integers(0, len(rows), size=(n_boot, len(rows)))
    v = mov[idx].sum(axis=1) / pts[idx].sum(axis=1)
    return float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))


def _fisher(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided p-value of Fisher's exact test of k1/n1 against k2/n2 (NaN if a sample is empty)."""
    if n1 == 0 or n2 == 0:
        return float("nan")
    from scipy.stats import fisher_exact

    return float(fisher_exact([[k1, n1 - k1], [k2, n2 - k2]])[1])


def _pct(v) -> str:
    return "—" if not np.isfinite(v) else f"{100 * v:.2f} %"


def diagnostics(synth: dict, real: dict | None) -> Table:
    """What lies behind the moving-share and false-verification rows (one row per quantity).

    Columns ``quantity``, ``synthetic``, ``real KITTI`` (text); intervals are
    95 % (bootstrap over scans for the moving share, Wilson for rates).
    """
    rows = []
    s_sc, r_sc = synth["scans"], (real or {}).get("scans", [])
    lo, hi = _bootstrap_pooled(s_sc)
    rows.append({"quantity": "moving share, pooled [bootstrap over scans]",
                 "synthetic": f"{_pct(_pooled(s_sc))} [{_pct(lo)}, {_pct(hi)}] (n={len(s_sc)} scans)",
                 "real KITTI": f"{_pct(_pooled(r_sc))} (n={len(_values(r_sc, 'moving_share'))} labelled scans)"
                 if r_sc else "—"})
    if s_sc:
        shares = np.array([float(r["moving_share"]) for r in s_sc])
        k = int(np.nanargmax(shares))
        rest = [r for i, r in enumerate(s_sc) if i != k]
        rows.append({"quantity": "moving share: the largest scan; pooled without it",
                     "synthetic": f"{_pct(shares[k])} (town {s_sc[k].get('seed', '?')}, frame "
                                  f"{s_sc[k].get('frame', '?')}); {_pct(_pooled(rest))}",
                     "real KITTI": "—"})
    for key, label in (("moving_range_median", "median range of the moving returns (m), median over scans"),
                       ("moving_range_p5", "5th-percentile range of the moving returns (m), min over scans")):
        sv, rv = _values(s_sc, key) if s_sc else np.zeros(0), _values(r_sc, key) if r_sc else np.zeros(0)
        agg = np.median if key == "moving_range_median" else np.min
        rows.append({"quantity": label,
                     "synthetic": f"{agg(sv):.1f} ({sv.min():.1f}–{sv.max():.1f}, n={len(sv)})" if len(sv) else "—",
                     "real KITTI": f"{agg(rv):.1f} ({rv.min():.1f}–{rv.max():.1f}, n={len(rv)})" if len(rv) else "—"})
    s_fv, r_fv = synth["false_verification"], (real or {}).get("false_verification", [])
    ks, ns = sum(r["verified"] for r in s_fv), len(s_fv)
    kr, nr = sum(r["verified"] for r in r_fv), len(r_fv)

    def rate(k, n):
        return f"{k}/{n} = {_pct(k / n)} [{_pct(_wilson(k, n)[0])}, {_pct(_wilson(k, n)[1])}]" if n else "—"

    p = _fisher(ks, ns, kr, nr)
    rows.append({"quantity": "false verification [Wilson 95 %]", "synthetic": rate(ks, ns), "real KITTI": rate(kr, nr)})
    rows.append({"quantity": "synthetic vs real false verification: Fisher's exact test",
                 "synthetic": "—" if not np.isfinite(p) else f"p = {p:.2f}", "real KITTI": ""})
    if ns and ks:
        low = _wilson(ks, ns)[0]   # 0/n has the Wilson upper bound z^2 / (n + z^2)
        need = int(np.floor(1.96 ** 2 * (1 - low) / low)) + 1
        rows.append({"quantity": "real unrelated pairs needed for 0/n to fall below the synthetic rate's lower bound",
                     "synthetic": f"{need} (lower bound {_pct(low)})", "real KITTI": f"{nr} used"})
    si = np.array([r["inliers"] for r in s_fv], float)
    ri = np.array([r["inliers"] for r in r_fv], float)
    rows.append({"quantity": "RANSAC inliers of the unrelated pairs, median (range)",
                 "synthetic": f"{np.median(si):g} ({si.min():g}–{si.max():g})" if len(si) else "—",
                 "real KITTI": f"{np.median(ri):g} ({ri.min():g}–{ri.max():g})" if len(ri) else "—"})
    if len(si) and len(ri):
        from scipy.stats import mannwhitneyu

        pu = float(mannwhitneyu(si, ri, alternative="two-sided").pvalue)
        rows.append({"quantity": "inliers synthetic vs real: Mann-Whitney U (pairs share frames: optimistic)",
                     "synthetic": f"p = {pu:.2g}", "real KITTI": ""})
    seeds = sorted({r.get("seed", 0) for r in s_fv})
    for sd in seeds:
        part = [r for r in s_fv if r.get("seed", 0) == sd]
        rows.append({"quantity": f"false verification, town {sd}", "synthetic": rate(sum(r["verified"] for r in part),
                                                                                     len(part)), "real KITTI": ""})
    return Table(rows)


def main(conf: CalibrationConf | str = "smoke", *, cache_dir=None, progress: bool = False,
         use_cache: bool = True, **overrides) -> dict:
    """Run the calibration; returns ``{"table": Table, "diagnostics": Table, "synthetic": ..., "real": ..., "pipeline": name}``.

    The result is cached by the conf, the library code and the ``data_synth`` version.
    """
    conf = resolve_conf(conf, confs, **overrides)
    import data_synth
    from dynlcd.paths import data_root

    root = data_root(conf.data_root)

    def compute():
        pipe, pname = _pipeline(conf.pipeline, root)
        synth: dict[str, list] = {"scans": [], "images": [], "false_verification": []}
        seeds = conf.seeds
        if progress:
            from tqdm import tqdm

            seeds = tqdm(seeds, desc="calibration towns")
        for s in seeds:
            part = synthetic_samples(conf.preset, int(s), conf.frames_per_town, pipe=pipe,
                                     min_distance=conf.fv_min_distance, overrides=dict(conf.overrides))
            for k in synth:
                synth[k] += [{"seed": int(s), **r} for r in part[k]]
        real = real_samples(root, pipe) if root is not None else None
        return {"synthetic": synth, "real": real, "pipeline": pname}

    read = data_inputs(root, "weights/alike", "kitti/image_0_unknown_sequence", f"{KITTI}/sequences/00/image_0",
                       *(f"{KITTI}/sequences/{r}.bin" for r in REAL_SCANS),
                       *(f"{KITTI}/sequences/{r.replace('velodyne', 'labels')}.label" for r in REAL_SCANS))
    out = cached("calibration", conf, compute, inputs=read, cache_dir=cache_dir, use_cache=use_cache,
                 extra=(data_synth.__version__, data_synth.build.code_version()))
    return {**out, "table": compare(out["synthetic"], out["real"]),
            "diagnostics": diagnostics(out["synthetic"], out["real"])}
