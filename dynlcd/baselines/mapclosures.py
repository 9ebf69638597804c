"""MapClosures (Gupta et al., 2024) through the ``map-closures`` PyPI package.

MapClosures matches ORB features on BEV density images of *local maps*
(scans merged with odometry) and verifies them with RANSAC; its score is the
number of inliers. We follow its own pipeline with ground-truth poses in
place of its odometry: a local map collects the scans (voxel-downsampled,
in the frame of its first scan) until the sensor has moved more than
``map_range`` metres from that first scan, then it is closed and passed to
the package (``get_closures(map_id, points)``, which both searches the
database and inserts the map: every query is inserted).

Per-frame output, for the shared protocol: a frame belongs to the local map
it was merged into. For each closure (reference map ``r``, inliers, relative
pose ``P``, with ``x_query = P x_reference``) the frame's position is
predicted in the reference map with ``P`` and its nearest frame of map ``r``
becomes the candidate, scored by the closure's inliers, unless the predicted
position is more than ``max_offset`` metres from every frame of map ``r``
(a correct registration of overlapping maps, but not a revisit of the same
spot). Closures to maps with a frame within the exclusion window are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynlcd.baselines import scans_of
from dynlcd.retrieval import Candidates

__all__ = ["MapClosuresBaselineConfig", "MapClosuresBaseline", "local_map", "split_local_maps"]


@dataclass(frozen=True)
class MapClosuresBaselineConfig:
    """Settings: local-map extent and voxel, the package's own thresholds, retrieval."""

    map_range: float = 15.0
    voxel: float = 0.5
    max_range: float = 50.0
    density_map_resolution: float = 0.5
    density_threshold: float = 0.05
    hamming_distance_threshold: int = 50
    inliers_threshold: int = 5
    max_offset: float = 5.0
    k: int = 100
    exclusion: int = 50


def _voxel_down(p: np.ndarray, voxel: float) -> np.ndarray:
    key = np.floor(p / voxel).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return p[np.sort(first)]


def local_map(scans, poses_lidar: np.ndarray, frames, anchor: int, voxel: float, max_range: float) -> np.ndarray:
    """Scans ``frames`` placed in the frame of scan ``anchor``: ``(M, 3)`` float64, voxel-downsampled."""
    Ta_inv = np.linalg.inv(poses_lidar[anchor])
    parts = []
    for j in frames:
        p = np.asarray(scans[j], dtype=np.float64)[:, :3]
        p = p[np.linalg.norm(p[:, :2], axis=1) < max_range]
        T = Ta_inv @ poses_lidar[j]
        parts.append(p @ T[:3, :3].T + T[:3, 3])
    return _voxel_down(np.concatenate(parts), voxel)


def split_local_maps(poses_lidar: np.ndarray, map_range: float) -> list[np.ndarray]:
    """Consecutive frame groups: a new map starts once the sensor is ``map_range`` m from the map's first frame."""
    xy = np.asarray(poses_lidar)[:, :3, 3]
    maps, start = [], 0
    for i in range(1, len(xy)):
        if np.linalg.norm(xy[i] - xy[start]) > map_range:
            maps.append(np.arange(start, i))
            start = i
    maps.append(np.arange(start, len(xy)))
    return maps


class MapClosuresBaseline:
    """MapClosures over a sequence with ground-truth local maps."""

    name = "MapClosures"

    def __init__(self, config: MapClosuresBaselineConfig = MapClosuresBaselineConfig()):
        self.config = config

    def retrieve(self, scans, *, poses_lidar: np.ndarray) -> Candidates:
        """Top-k candidates per frame (scores = number of inliers of the map closure).

        Parameters
        ----------
        scans : dataset or sequence of (N, 3|4) arrays
        poses_lidar : ndarray, shape (F, 4, 4)
            Poses used to build the local maps (ground truth here).
        """
        from map_closures.config import MapClosuresConfig
        from map_closures.map_closures import MapClosures

        c = self.config
        src = scans_of(scans)
        n = len(src)
        poses = np.asarray(poses_lidar, float)
        if poses.shape != (n, 4, 4):
            raise ValueError(f"poses_lidar: expected shape ({n}, 4, 4), got {poses.shape}")
        mc = MapClosures(MapClosuresConfig(density_map_resolution=c.density_map_resolution,
                                           density_threshold=c.density_threshold,
                                           hamming_distance_threshold=c.hamming_distance_threshold,
                                           inliers_threshold=c.inliers_threshold))
        idx = np.full((n, c.k), -1, np.int64)
        scores = np.full((n, c.k), -np.inf)
        maps = split_local_maps(poses, c.map_range)
        for m, frames in enumerate(maps):
            anchor = int(frames[0])
            closures = mc.get_closures(m, local_map(src, poses, frames, anchor, c.voxel, c.max_range))
            found = []
            for cl in closures:
                r = int(cl.source_id)
                if int(cl.target_id) != m or r >= m:
                    continue
                ref = maps[r]
                if ref[-1] >= frames[0] - c.exclusion:
                    continue
                found.append((r, int(cl.number_of_inliers), np.asarray(cl.pose, float)))
            found.sort(key=lambda t: (-t[1], t[0]))
            ref_xyz = {r: poses[maps[r], :3, 3] for r, _, _ in found}
            for i in frames:
                # frame i in the query map, mapped into the reference map with the closure pose
                x_q = np.linalg.inv(poses[anchor]) @ poses[i][:, 3]
                row = []
                for r, inl, P in found:
                    x_world = poses[int(maps[r][0])] @ np.linalg.solve(P, x_q)
                    dist = np.linalg.norm(ref_xyz[r] - x_world[:3], axis=1)
                    near = int(maps[r][np.argmin(dist)])
                    if near < i - c.exclusion and dist.min() <= c.max_offset:
                        row.append((near, inl))
                row = row[:c.k]
                for k, (j, inl) in enumerate(row):
                    idx[i, k] = j
                    scores[i, k] = inl
        return Candidates(idx, scores, np.arange(n))
