"""MapClosures (Gupta et al., 2024) through the ``map-closures`` PyPI package, fed the way its pipeline feeds it.

MapClosures matches ORB features on BEV density images of *local maps*
(scans merged with odometry) and verifies them with RANSAC; its score is the
number of inliers. The local maps follow the package's own pipeline
(``map_closures.pipeline.MapClosurePipeline``), with given poses (ground
truth here) in place of its KISS-ICP odometry:

* every scan, cropped to ``0 < |p| < max_range`` (KISS-ICP's preprocessing,
  100 m there), is integrated into the package's own voxel map
  (``map_closures.voxel_map.VoxelMap``, voxel = the density-map resolution,
  at most 20 points per voxel) in the frame of the map's origin;
* a map is closed once the sensor is more than ``map_range`` (100 m, the
  pipeline's) from that origin, or at the last scan, and passed to
  ``get_closures(map_id, points)``, which both searches the database and
  inserts the map (the package skips the 3 most recent maps);
* its closures count only with more than ``inliers_threshold`` inliers (the
  pipeline's filter; the C++ itself keeps any closure above 2);
* the next map starts at the closing scan and **carries over** the points
  within ``max_range`` of it (``remove_far_away_points``), re-expressed in
  the new origin.

Per-frame output, for the shared protocol: a frame belongs to the local map
it was merged into. For each closure (reference map ``r``, inliers, relative
pose ``P``, with ``x_query = P x_reference``) the frame's position is
predicted in the reference map with ``P``, and the nearest frame whose scan
is in map ``r`` (its own frames and those whose points were carried into it)
becomes the candidate, scored by the closure's inliers, unless the predicted
position is more than ``max_offset`` metres from every such frame (a correct
registration of overlapping maps, but not a revisit of the same spot).
Closures to maps with a frame within the exclusion window are dropped.
Deskewing (KISS-ICP's) is not done: the scans are taken as given.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from dynlcd._checks import check_positive
from dynlcd.baselines import scans_of
from dynlcd.retrieval import Candidates

__all__ = ["MapClosuresBaselineConfig", "MapClosuresBaseline", "LocalMap", "Closure", "local_maps", "crop_scan"]


@dataclass(frozen=True)
class MapClosuresBaselineConfig:
    """Settings; the defaults are the package pipeline's (``config/basic_config.yaml`` and ``pipeline.py``).

    Attributes
    ----------
    map_range : float
        A local map is closed once the sensor is farther than this from the
        map's origin (m; the pipeline's 100, KISS-ICP's ``max_range``).
    max_range : float
        Scan points at this 3-D range or beyond are dropped (m; 100), and
        points of a closed map within it of the closing scan are carried
        into the next map.
    carry_over : bool
        Start each map with the previous map's points near the closing scan,
        as the pipeline does; ``False`` builds every map from its own scans.
    density_map_resolution, density_threshold, hamming_distance_threshold : float, float, int
        The package's ``MapClosuresConfig`` (0.5 m also the voxel size of the
        local maps, 0.05, 50).
    inliers_threshold : int
        A closure counts only with more than this many RANSAC inliers (5).
    max_offset : float
        Per-frame candidates: the predicted position must lie within this of
        a frame of the reference map (m).
    k : int
        Candidates kept per frame.
    exclusion : int
        Frames; closures to a map with a frame in ``[i - exclusion, i]`` are dropped.
    """

    map_range: float = 100.0
    max_range: float = 100.0
    carry_over: bool = True
    density_map_resolution: float = 0.5
    density_threshold: float = 0.05
    hamming_distance_threshold: int = 50
    inliers_threshold: int = 5
    max_offset: float = 5.0
    k: int = 100
    exclusion: int = 50

    def __post_init__(self):
        for name in ("map_range", "max_range", "density_map_resolution", "max_offset"):
            check_positive(getattr(self, name), name)


@dataclass(frozen=True)
class LocalMap:
    """One closed local map.

    Attributes
    ----------
    id : int
        Its index (the package's map id).
    frames : ndarray, shape (F,), int64
        The frames merged into it.
    members : ndarray, shape (G,), int64
        Frames whose points it holds: ``frames`` and the earlier frames within
        ``max_range`` of each carry-over origin (``frames`` without carry-over).
    origin : ndarray, shape (4, 4), float64
        Pose of the map's frame (the first scan's, then each closing scan's).
    points : ndarray, shape (M, 3), float64
        The map's points in its own frame.
    """

    id: int
    frames: np.ndarray
    members: np.ndarray
    origin: np.ndarray
    points: np.ndarray


@dataclass(frozen=True)
class Closure:
    """A map closure the package found and the pipeline's filter kept.

    Attributes
    ----------
    reference, query : int
        Map ids (the package's ``source_id``, ``target_id``).
    inliers : int
    pose : ndarray, shape (4, 4), float64
        ``x_query = pose @ x_reference`` between the two maps' frames.
    """

    reference: int
    query: int
    inliers: int
    pose: np.ndarray


def _rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform, ``[R^T, -R^T t]``."""
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def crop_scan(scan: np.ndarray, max_range: float) -> np.ndarray:
    """``(N, 3)`` float64 points with ``0 < |p| < max_range`` (KISS-ICP's range crop)."""
    p = np.asarray(scan, dtype=np.float64)[:, :3]
    r = np.linalg.norm(p, axis=1)
    return p[(r > 0) & (r < max_range)]


def local_maps(scans, poses_lidar: np.ndarray, config: MapClosuresBaselineConfig = MapClosuresBaselineConfig()
               ) -> Iterator[LocalMap]:
    """The local maps of a sequence, in order, as the package's pipeline builds them (with given poses).

    Parameters
    ----------
    scans : sequence of (N, 3|4) arrays
    poses_lidar : ndarray, shape (F, 4, 4)
        Sensor poses in a common world frame.
    config : MapClosuresBaselineConfig

    Yields
    ------
    LocalMap
    """
    from map_closures.voxel_map import VoxelMap

    c = config
    poses = np.asarray(poses_lidar, dtype=np.float64)
    n = len(poses)
    vmap = VoxelMap(c.density_map_resolution, c.max_range)
    origin = poses[0]
    start, mid, carried = 0, 0, np.zeros(0, np.int64)
    for i in range(n):
        to_map = _rigid_inverse(origin) @ poses[i]
        vmap.integrate_frame(crop_scan(scans[i], c.max_range), to_map)
        if np.linalg.norm(to_map[:3, 3]) <= c.map_range and i < n - 1:
            continue
        frames = np.arange(start, i + 1)
        members = np.union1d(carried, frames)
        yield LocalMap(mid, frames, members, origin, vmap.point_cloud())
        # the next map: its frame is the closing scan's; it keeps the points near it (the pipeline's carry-over)
        if c.carry_over:
            vmap.remove_far_away_points(to_map[:3, 3])
            keep = vmap.point_cloud()
            vmap.clear()
            vmap.integrate_frame(keep, _rigid_inverse(poses[i]) @ origin)
            carried = members[np.linalg.norm(poses[members, :3, 3] - poses[i, :3, 3], axis=1) < c.max_range]
        else:
            vmap.clear()
        origin, start, mid = poses[i], i + 1, mid + 1


class MapClosuresBaseline:
    """MapClosures over a sequence, local maps from given poses (see the module docstring)."""

    name = "MapClosures"

    def __init__(self, config: MapClosuresBaselineConfig = MapClosuresBaselineConfig()):
        self.config = config

    def closures(self, scans, *, poses_lidar: np.ndarray) -> tuple[list[LocalMap], list[Closure]]:
        """The local maps and the map closures kept (more than ``inliers_threshold`` inliers), in order.

        Parameters
        ----------
        scans : dataset or sequence of (N, 3|4) arrays
        poses_lidar : ndarray, shape (F, 4, 4)
            Poses used to build the local maps (ground truth here).
        """
        from map_closures.config import MapClosuresConfig
        from map_closures.map_closures import MapClosures

        from dynlcd._checks import as_array

        c = self.config
        src = scans_of(scans)
        poses = as_array(poses_lidar, "poses_lidar", shape=(len(src), 4, 4), dtype=np.float64)
        mc = MapClosures(MapClosuresConfig(density_map_resolution=c.density_map_resolution,
                                           density_threshold=c.density_threshold,
                                           hamming_distance_threshold=c.hamming_distance_threshold,
                                           inliers_threshold=c.inliers_threshold))
        maps: list[LocalMap] = []
        kept: list[Closure] = []
        for lm in local_maps(src, poses, c):
            maps.append(lm)
            for cl in mc.get_closures(lm.id, lm.points):
                if int(cl.number_of_inliers) > c.inliers_threshold:  # the pipeline's filter
                    kept.append(Closure(int(cl.source_id), int(cl.target_id), int(cl.number_of_inliers),
                                        np.asarray(cl.pose, dtype=np.float64)))
        return maps, kept

    def retrieve(self, scans, *, poses_lidar: np.ndarray) -> Candidates:
        """Top-k candidates per frame (scores = number of inliers of the map closure); arguments as :meth:`closures`."""
        c = self.config
        maps, kept = self.closures(scans, poses_lidar=poses_lidar)
        poses = np.asarray(poses_lidar, dtype=np.float64)
        n = len(poses)
        idx = np.full((n, c.k), -1, np.int64)
        scores = np.full((n, c.k), -np.inf)
        for lm in maps:
            found = sorted(((cl.reference, cl.inliers, cl.pose) for cl in kept
                            if cl.query == lm.id and cl.reference < lm.id
                            and maps[cl.reference].frames[-1] < lm.frames[0] - c.exclusion),
                           key=lambda t: (-t[1], t[0]))
            for i in lm.frames:
                # frame i in the query map, mapped into the reference map with the closure pose
                x_q = np.linalg.solve(lm.origin, poses[i][:, 3])
                row = []
                for r, inl, P in found:
                    ref = maps[r]
                    x_world = ref.origin @ np.linalg.solve(P, x_q)
                    dist = np.linalg.norm(poses[ref.members, :3, 3] - x_world[:3], axis=1)
                    near = int(ref.members[np.argmin(dist)])
                    if near < i - c.exclusion and dist.min() <= c.max_offset:
                        row.append((near, inl))
                for k, (j, inl) in enumerate(row[:c.k]):
                    idx[i, k] = j
                    scores[i, k] = inl
        return Candidates(idx, scores, np.arange(n))
