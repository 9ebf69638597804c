"""Seed 001: evaluating the cues on a sequence (inputs from scans and images, runs, replays, AUCs)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynlcd.dynamics.equations import CrossModalProjection, beta_fusion, rank_ecdf
from dynlcd.dynamics.suppressor import DynamicSuppressor, SuppressorConfig, SuppressorOutput
from dynlcd.dynamics.tracks import TrackConfig, TrackPersistence

__all__ = ["EXPOSURES", "GROUND_Z", "HITS", "STRUCTURE_HEIGHT", "CrossPathSample", "FrameResult", "auc_table", "moving_features", "replay", "replay_tracks", "run_sequence",
           "sample_cross_path"]

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------
# building one frame's inputs from a scan and an image
# --------------------------------------------------------------------------

@dataclass
class CrossPathSample:
    """One frame's inputs to :meth:`DynamicSuppressor.step`, built by :func:`sample_cross_path`.

    Attributes
    ----------
    bev : dynlcd.bev.BevImage
        The scan's BEV image.
    bev_xy : ndarray, shape (N, 2), float32
        BEV keypoints ``(col, row)`` detected on the BEV image.
    f_bev : ndarray, shape (N, D), float32
        Their BEV descriptors.
    f_img : ndarray, shape (N, D), float32
        Image descriptors at their projections (zero rows where invalid).
    valid : ndarray, shape (N,), bool
        The keypoint's cell projects in front of the camera, inside the image.
    uv : ndarray, shape (N, 2), float64
        Image pixels of the projections (NaN where behind the camera).
    scores : ndarray, shape (N,), float32
        Detector scores on the BEV image.
    """

    bev: Any
    bev_xy: np.ndarray
    f_bev: np.ndarray
    f_img: np.ndarray
    valid: np.ndarray
    uv: np.ndarray
    scores: np.ndarray

    def __len__(self) -> int:
        return len(self.bev_xy)


def sample_cross_path(scan, image, P, Tr, extractor, bev_config=None, *, image_extractor=None,
                      min_depth: float = 0.5) -> CrossPathSample:
    """Detect BEV features of a scan and describe them in both paths.

    The scan is rasterised (:func:`dynlcd.bev.point_cloud_to_bev`), the
    extractor detects keypoints on the BEV image and describes them there;
    each keypoint's cell is lifted to 3-D, projected into the camera, and the
    (image) extractor describes the image at the projection.

    Parameters
    ----------
    scan : ndarray, shape (N, 3) or (N, 4)
    image : ndarray, shape (H, W) or (H, W, 3)
    P, Tr : ndarray
        Projection (3, 4) of this camera and LiDAR → camera-0 transform.
    extractor : dynlcd.features.base.Extractor
        Used on the BEV image (and on the camera image unless ``image_extractor``).
    bev_config : dynlcd.bev.BevConfig, optional

    Returns
    -------
    CrossPathSample
    """
    from dynlcd.bev import align_to_camera, point_cloud_to_bev

    bev = point_cloud_to_bev(scan, bev_config)
    feats = extractor.extract(bev.image)
    al = align_to_camera(bev, P, Tr, np.asarray(image).shape, bev_xy=feats.keypoints, min_depth=min_depth)
    img_ex = extractor if image_extractor is None else image_extractor
    f_img = np.zeros((len(feats), img_ex.dim), dtype=np.float32)
    if al.valid.any():
        f_img[al.valid] = img_ex.describe_at(image, al.uv[al.valid])
    return CrossPathSample(bev=bev, bev_xy=feats.keypoints.astype(np.float32), f_bev=feats.descriptors,
                           f_img=f_img, valid=al.valid, uv=al.uv, scores=feats.scores)


def moving_features(bev, labels, bev_xy, radius: int = 1) -> np.ndarray:
    """Ground truth per feature: a moving point lies in its BEV cell or within ``radius`` cells.

    Parameters
    ----------
    bev : dynlcd.bev.BevImage
        The BEV image of the scan the labels belong to.
    labels : ndarray, shape (N_points,), uint32
        SemanticKITTI labels (low 16 bits: class; 252-259 are moving).
    bev_xy : ndarray, shape (N, 2)
        Feature positions in BEV pixels.
    radius : int
        Chebyshev radius in cells (1: the 3 x 3 neighbourhood).

    Returns
    -------
    ndarray, shape (N,), bool
    """
    from scipy import ndimage

    from dynlcd.datasets.kitti import is_moving

    cells = bev.labels_per_cell(is_moving(labels))
    if radius > 0:
        cells = ndimage.binary_dilation(cells, np.ones((2 * radius + 1,) * 2, bool))
    h, w = cells.shape
    pix = np.round(np.asarray(bev_xy, dtype=float)).astype(np.int64)
    col, row = np.clip(pix[:, 0], 0, w - 1), np.clip(pix[:, 1], 0, h - 1)
    return cells[row, col]


@dataclass
class FrameResult:
    """One frame of :func:`run_sequence`: the inputs, the suppressor's output and the truth."""

    index: int
    sample: CrossPathSample
    out: SuppressorOutput
    moving: np.ndarray | None


#: What counts as a hit (Eq. 3) in :func:`run_sequence`: ``"features"``, the
#: cells holding a detected BEV keypoint (the local maxima of the BEV score
#: the detector keeps); ``"structure"``, cells holding points more than
#: ``STRUCTURE_HEIGHT`` m above the road.
HITS = ("features", "structure")
#: What counts as exposed: ``"fov"``, every cell of the BEV extent;
#: ``"returns"``, cells holding any LiDAR return (observed, not occluded).
EXPOSURES = ("fov", "returns")
#: Height above the road (m) for ``hit="structure"``, with the road at
#: ``GROUND_Z`` m in the sensor frame (KITTI's Velodyne is 1.73 m up).
STRUCTURE_HEIGHT, GROUND_Z = 0.5, -1.73


def _frame_maps(bev, hit: str, exposure: str):
    if hit not in HITS:
        raise ValueError(f"hit: expected one of {HITS}, got {hit!r}")
    if exposure not in EXPOSURES:
        raise ValueError(f"exposure: expected one of {EXPOSURES}, got {exposure!r}")
    hit_map = None
    if hit == "structure":
        hit_map = np.nan_to_num(bev.max_height, nan=-np.inf) > GROUND_Z + STRUCTURE_HEIGHT
    exposed = None if exposure == "fov" else bev.occupied
    return hit_map, exposed


def _sample_maps(smp, hit: str, exposure: str):
    """``_frame_maps`` of a kept sample; the defaults need no BEV image."""
    if (hit, exposure) == ("features", "fov"):
        return None, None
    if smp.bev is None:
        raise ValueError("results: BEV images were not kept (keep_bev=False); needed for this hit/exposure")
    return _frame_maps(smp.bev, hit, exposure)


def run_sequence(dataset, extractor, config: SuppressorConfig | str = "default", *, bev_config=None,
                 cam: int = 0, frames=None, projection: CrossModalProjection | None = None,
                 image_extractor=None, label_radius: int = 1, keep_bev: bool = True,
                 hit: str = "features", exposure: str = "fov", progress: bool = False) -> list[FrameResult]:
    """Run :class:`DynamicSuppressor` over a KITTI-layout sequence.

    Parameters
    ----------
    dataset : dynlcd.datasets.KittiOdometry
        Anything with ``len``, ``ds[i]`` frame records (``.scan``,
        ``.image_0``/``.image_2``, optional ``.labels``), ``.calib``
        (``P0``/``P2``, ``Tr``) and ``.poses_lidar`` ``(N, 4, 4)``.
    extractor : dynlcd.features.base.Extractor
    config : SuppressorConfig or preset name
    cam : {0, 2}
        Which camera the image path uses.
    frames : iterable of int, optional
        Frame indices in order (default all).
    projection : CrossModalProjection, optional
        Applied to BEV descriptors before Eq. 2.
    label_radius : int
        See :func:`moving_features`.
    keep_bev : bool
        Keep each frame's BEV image in the result (set False to save memory;
        :func:`replay` then only supports ``hit="features"``, ``exposure="fov"``).
    hit, exposure : str
        See :data:`HITS` and :data:`EXPOSURES`.
    progress : bool
        A tqdm bar over the frames.

    Returns
    -------
    list of FrameResult
        Frames without features are skipped (with a log message).
    """
    from dynlcd.bev import BevConfig

    bev_config = BevConfig() if bev_config is None else bev_config
    sup = DynamicSuppressor(config, bev=bev_config, projection=projection)
    P = dataset.calib[f"P{cam}"]
    Tr = dataset.calib["Tr"]
    poses = dataset.poses_lidar
    if poses is None:
        raise ValueError("dataset: has no poses; the world-fixed persistence grid needs them")
    results = []
    order = list(range(len(dataset))) if frames is None else list(frames)
    if progress:
        from tqdm.auto import tqdm

        order = tqdm(order, desc="suppressor", unit="frame")
    for i in order:
        fr = dataset[i]
        image = getattr(fr, f"image_{cam}")
        if fr.scan is None or image is None:
            raise ValueError(f"dataset[{i}]: needs a scan and image_{cam}")
        smp = sample_cross_path(fr.scan, image, P, Tr, extractor, bev_config, image_extractor=image_extractor)
        if len(smp) == 0:
            log.info("frame %d: no BEV features, skipped", i)
            continue
        hit_map, exposed = _frame_maps(smp.bev, hit, exposure)
        # step() counts the hit cells as exposed itself
        out = sup.step(smp.bev_xy, smp.f_bev, smp.f_img, smp.valid, poses[i], hit_map=hit_map, exposed_map=exposed)
        moving = None if fr.labels is None else moving_features(smp.bev, fr.labels, smp.bev_xy, label_radius)
        if not keep_bev:
            smp.bev = None
        results.append(FrameResult(index=int(i), sample=smp, out=out, moving=moving))
    return results


def replay(results: list[FrameResult], poses, config: SuppressorConfig | str = "default", *, bev_config=None,
           projection: CrossModalProjection | None = None, hit: str = "features",
           exposure: str = "fov") -> list[FrameResult]:
    """Re-run only the suppressor on the samples of a previous :func:`run_sequence`.

    Feature extraction dominates the cost of a run; a parameter sweep (lambda,
    gamma, pseudo-count scale, variants) reuses the samples.

    Parameters
    ----------
    results : list of FrameResult
    poses : ndarray, shape (N, 4, 4)
        LiDAR-frame poses of the dataset (indexed by ``FrameResult.index``).
    hit, exposure : str
        As :func:`run_sequence` (other than the defaults need the BEV kept).
    """
    from dynlcd.bev import BevConfig

    sup = DynamicSuppressor(config, bev=BevConfig() if bev_config is None else bev_config, projection=projection)
    out = []
    for r in results:
        smp = r.sample
        hit_map, exposed = _sample_maps(smp, hit, exposure)
        o = sup.step(smp.bev_xy, smp.f_bev, smp.f_img, smp.valid, poses[r.index], hit_map=hit_map, exposed_map=exposed)
        out.append(FrameResult(index=r.index, sample=smp, out=o, moving=r.moving))
    return out


def replay_tracks(results: list[FrameResult], poses, config: SuppressorConfig | str = "default", *,
                  bev_config=None, projection: CrossModalProjection | None = None, hit: str = "structure",
                  exposure: str = "returns", track: TrackConfig | str = "default",
                  evidence_radius: int = 1) -> list[FrameResult]:
    """Persistence smoothed per feature track (:mod:`dynlcd.dynamics.tracks`) on the samples of a run.

    Per frame, before the suppressor's update: each keypoint's evidence is
    the persistence of the most persistent of the ``(2 evidence_radius + 1)^2``
    world cells around it (:meth:`DynamicSuppressor.evidence_at`, from the ``hit`` /
    ``exposure`` maps, by default ray-cast occupied evidence); the keypoints
    are linked to the previous frame's with the poses and the evidence is
    smoothed along each track (:class:`TrackPersistence`). Then ``S2`` is the
    track score, ``p_o`` its per-frame rank (Eq. 6, without the per-cell
    Eq. 7: the track already smooths), ``R_o`` the track's filled memory
    times ``strength_scale``, and ``q`` Eq. 8-10 with the suppressor's own
    ``p_x``, ``R_x`` (cross-path, with ``projection`` if given).

    Parameters
    ----------
    results : list of FrameResult
        Samples of :func:`run_sequence` (BEV images kept unless
        ``hit="features"`` and ``exposure="fov"``).
    poses : ndarray, shape (N, 4, 4)
        LiDAR-frame poses indexed by ``FrameResult.index``.
    config : SuppressorConfig or preset name
    track : TrackConfig or preset name
    evidence_radius : int
        Chebyshev radius in world cells of the evidence read around a keypoint.

    Returns
    -------
    list of FrameResult
        ``out.extra`` holds ``"track_id"`` and ``"track_length"`` (frames), shape (N,).
    """
    from dynlcd.bev import BevConfig

    sup = DynamicSuppressor(config, bev=BevConfig() if bev_config is None else bev_config, projection=projection)
    cfg = sup.config
    tp = TrackPersistence(track)
    out = []
    for r in results:
        smp = r.sample
        hit_map, exposed = _sample_maps(smp, hit, exposure)
        T = np.asarray(poses[r.index], dtype=np.float64)
        ev = sup.evidence_at(sup.world_cells(smp.bev_xy, T), evidence_radius)
        xy = sup.bev.pixel_to_metric(smp.bev_xy) @ T[:2, :2].T + T[:2, 3]
        s2, ro_t, ids = tp.step(xy, ev)
        o = sup.step(smp.bev_xy, smp.f_bev, smp.f_img, smp.valid, T, hit_map=hit_map, exposed_map=exposed)
        po = rank_ecdf(s2)
        ro = cfg.strength_scale * ro_t if cfg.use_persistence else np.zeros(len(s2))
        rx = o.rx
        q = np.zeros(len(s2)) if cfg.variant == "none" else beta_fusion(o.px, po, rx, ro, cfg.alpha0, cfg.beta0, cfg.c)
        res = SuppressorOutput(q=q, w=1.0 - q, s1=o.s1, s2=s2, px=o.px, po=po, rx=rx, ro=ro, cells=o.cells,
                               extra={"track_id": ids, "track_length": tp.lengths.copy()})
        out.append(FrameResult(index=r.index, sample=smp, out=res, moving=r.moving))
    return out


def auc_table(results: list[FrameResult], names=("s1", "s2", "q"), skip: int = 0) -> dict[str, float]:
    """ROC AUC of per-feature scores for moving vs static features, pooled over frames.

    ``s1`` is scored on features with a valid image sample only; NaN when a
    score has only one class. ``skip`` drops the first frames (warm-up).
    Also returns the counts under ``"n_moving"``, ``"n_static"``.
    """
    from sklearn.metrics import roc_auc_score

    res = [r for r in results[skip:] if r.moving is not None]
    if not res:
        raise ValueError("results: no frame has labels")
    mov = np.concatenate([r.moving for r in res])
    out: dict[str, float] = {"n_moving": int(mov.sum()), "n_static": int((~mov).sum())}
    for name in names:
        s = np.concatenate([getattr(r.out, name) for r in res])
        ok = np.isfinite(s)
        y = mov[ok]
        out[name] = float(roc_auc_score(y, s[ok])) if 0 < y.sum() < len(y) else float("nan")
    return out
