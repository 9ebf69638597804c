"""A town built around a real KITTI trajectory (preset ``kitti-trajectory``).

The ego drives the exact camera poses of a KITTI odometry poses file, so the
loop structure is that of the real sequence. The road follows the driven
path (the ego in the right lane), and buildings, trees, lamps, signs and
parked cars line it wherever they do not overlap another stretch of road.
The ground plane of each frame is the plane under the vehicle (KITTI
sequences climb and descend); static objects stand on the height of the
nearest frame.
"""

from __future__ import annotations

import numpy as np

from data_synth.config import MAX_GROUND_CELLS, SynthConfig
from data_synth.route import Route
from data_synth.scene import (
    G_MARKING,
    G_PARKING,
    G_ROAD,
    G_SIDEWALK,
    G_TERRAIN,
    LABELS,
    MAT_FOLIAGE,
    MAT_METAL,
    MAT_SIGN,
    GroundMap,
    Materials,
    PrimBuilder,
    World,
)
from data_synth.town import Slot, add_facade_material, add_tree
from data_synth.trajectory import read_kitti_poses, track_from_kitti


def build_around_track(cfg: SynthConfig, rng: np.random.Generator):
    """World, road centre line and parking slots around the poses in ``cfg.poses_path``."""
    from pathlib import Path

    from scipy import ndimage
    from scipy.spatial import cKDTree

    path = Path(cfg.poses_path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"poses_path: {path} is not a file")
    poses = read_kitti_poses(path)
    if cfg.poses_start >= len(poses):
        raise ValueError(f"poses_start={cfg.poses_start} is beyond the {len(poses)} poses of {path.name}")
    end = len(poses) if cfg.frames is None else cfg.poses_start + cfg.frames
    if end > len(poses):
        raise ValueError(f"frames={cfg.frames} from poses_start={cfg.poses_start} needs {end} poses; "
                         f"{path.name} has {len(poses)}")
    poses = poses[cfg.poses_start:end]
    poses = np.linalg.inv(poses[0])[None] @ poses      # relative to the first frame used
    track = track_from_kitti(poses, cfg.rate, cfg.camera.height_m)
    W = cfg.world
    lane, hw, sw = W.lane_width / 2, W.road_half_width, W.sidewalk_width
    fwd = track.T_w_cam[:, :3, 2]
    heading = np.arctan2(fwd[:, 1], fwd[:, 0])
    ego = track.xy
    centre = ego + lane * np.c_[-np.sin(heading), np.cos(heading)]   # road centre: half a lane to the ego's left
    seg = np.linalg.norm(np.diff(centre, axis=0), axis=1)
    s_frames = np.r_[0.0, np.cumsum(seg)]
    route = Route(centre, z=track.ground_z)
    track.s = s_frames
    kd = cKDTree(ego)

    def ground_fn(x, y):
        return float(track.ground_z[kd.query([x, y])[1]])

    # Road raster from the distance to the centre line.
    res = 0.2
    x0, y0 = centre.min(0) - 70
    x1, y1 = centre.max(0) + 70
    Wd, Hd = int(np.ceil((x1 - x0) / res)), int(np.ceil((y1 - y0) / res))
    if Wd * Hd * (res / 0.1) ** 2 > MAX_GROUND_CELLS:  # the same bound as a town's, before any raster exists
        raise ValueError(f"poses_path: the track spans {x1 - x0:.0f} m x {y1 - y0:.0f} m, too large a world to build "
                         f"(at most {MAX_GROUND_CELLS:.3g} cells of 0.1 m); use --frames or poses_start for a part")
    dense_s = np.arange(0, route.length, res * 0.5)
    dxy, _, _ = route.at(dense_s)
    ii = np.clip(((dxy[:, 1] - y0) / res).astype(int), 0, Hd - 1)
    jj = np.clip(((dxy[:, 0] - x0) / res).astype(int), 0, Wd - 1)
    line = np.ones((Hd, Wd), bool)
    line[ii, jj] = False
    sgrid = np.zeros((Hd, Wd), np.float32)
    sgrid[ii, jj] = dense_s
    dist, (ni, nj) = ndimage.distance_transform_edt(line, return_indices=True)
    dist = dist.astype(np.float32) * res
    code = np.full((Hd, Wd), G_TERRAIN, np.uint8)
    code[dist < hw + sw] = G_SIDEWALK
    code[dist < hw] = G_PARKING
    code[dist < W.lane_width] = G_ROAD
    s_near = sgrid[ni, nj]
    code[(dist < 0.08) & ((s_near % 7.5) < 3.0)] = G_MARKING
    code[np.abs(dist - W.lane_width) < 0.07] = G_MARKING
    del ni, nj, s_near, line
    ground = GroundMap(code=code, x0=float(x0), y0=float(y0), res=res, seed=cfg.seed)
    occ = np.zeros((Hd, Wd), bool)

    def clear_of_road(cx, cy, hx, hy, yaw, margin):
        """True when the rotated rectangle keeps ``margin`` from every road centre line and other buildings."""
        c, s = np.cos(yaw), np.sin(yaw)
        u, v = np.meshgrid(np.linspace(-hx, hx, max(3, int(hx))), np.linspace(-hy, hy, max(3, int(hy))))
        px = cx + c * u - s * v
        py = cy + s * u + c * v
        i = ((py - y0) / res).astype(int)
        j = ((px - x0) / res).astype(int)
        if i.min() < 0 or j.min() < 0 or i.max() >= Hd or j.max() >= Wd:
            return False, None
        return bool((dist[i, j] > margin).all() and not occ[i, j].any()), (i, j)

    pb = PrimBuilder()
    mats = Materials()
    m_pole = mats.add(MAT_METAL, (0.30, 0.31, 0.32), refl=0.35)
    m_lamp = mats.add(MAT_METAL, (0.15, 0.15, 0.16), refl=0.3, params=[1.0])
    m_sign = mats.add(MAT_SIGN, (0.6, 0.05, 0.04), refl=0.9)
    m_hedge = mats.add(MAT_FOLIAGE, (0.05, 0.16, 0.04), refl=0.45, params=[1.0], seed=int(rng.integers(1 << 30)))
    lamps, slots = [], []
    style_h = W.building_height_min + (W.building_height_max - W.building_height_min) * 0.4
    for side in (1, -1):
        s = rng.uniform(0, 10)
        next_lamp = rng.uniform(0, W.lamp_spacing)
        next_tree = rng.uniform(0, W.tree_spacing)
        trees_on = rng.random() < 0.5
        while s < route.length - 5:
            xy, h, _ = route.at(s)
            nrm = side * np.array([np.sin(h), -np.cos(h)])     # side=+1: right of the road
            gz = ground_fn(*xy)
            # Building lot.
            w = rng.uniform(8, 22)
            depth = rng.uniform(8, 16)
            setback = rng.uniform(0, 2.5) if rng.random() < 0.45 else 0.0
            d = hw + sw + setback + depth / 2
            cx, cy = xy + nrm * d
            ok, cells = clear_of_road(cx, cy, w / 2, depth / 2, h, hw + sw - 0.2)
            if ok and rng.random() > 0.12:
                bh = float(np.clip(style_h * rng.uniform(0.5, 1.6), W.building_height_min, W.building_height_max))
                pb.box((cx, cy, gz - 1.0 + (bh + 1.0) / 2), (w / 2, depth / 2, (bh + 1.0) / 2), h,
                       label=LABELS["building"], material=add_facade_material(mats, rng, bh + 1.0))
                occ[cells] = True
            # Lamps and trees on the sidewalk (checked against other roads).
            if s >= next_lamp:
                px, py = xy + nrm * (hw + 0.5)
                if _on_sidewalk(dist, x0, y0, res, px, py, hw):
                    lh = rng.uniform(6.5, 8.0)
                    pb.cylinder(px, py, gz, gz + lh, 0.11, label=LABELS["pole"], material=m_pole)
                    hx, hy = np.array([px, py]) - nrm * 0.9
                    pb.box((hx, hy, gz + lh - 0.1), (0.4, 0.4, 0.1), label=LABELS["pole"], material=m_lamp)
                    lamps.append((hx, hy, gz + lh - 0.25))
                    if rng.random() < 0.2:
                        pb.cylinder(px + 0.6, py, gz, gz + 2.6, 0.04, label=LABELS["pole"], material=m_pole)
                        pb.box((px + 0.6, py, gz + 2.85), (0.3, 0.03, 0.3), h, label=LABELS["traffic-sign"],
                               material=m_sign)
                next_lamp = s + W.lamp_spacing * rng.uniform(0.8, 1.2)
            if trees_on and s >= next_tree:
                px, py = xy + nrm * (hw + 1.6)
                if _on_sidewalk(dist, x0, y0, res, px, py, hw):
                    add_tree(pb, mats, rng, px, py, z0=gz)
                next_tree = s + W.tree_spacing * rng.uniform(0.7, 1.3)
                if rng.random() < 0.05:
                    trees_on = not trees_on
            elif not trees_on and s >= next_tree:
                next_tree = s + W.tree_spacing
                if rng.random() < 0.08:
                    trees_on = True
            # Parking slot.
            if rng.random() < 0.55:
                px, py = xy + nrm * (hw - W.parking_width / 2)
                i, j = int((py - y0) / res), int((px - x0) / res)
                if 0 <= i < Hd and 0 <= j < Wd and dist[i, j] > hw - W.parking_width / 2 - 0.3:
                    slots.append(Slot(float(px), float(py), float(h if side == 1 else h + np.pi)))
            if rng.random() < 0.03:  # hedge
                px, py = xy + nrm * (hw + sw + 0.4)
                if _on_sidewalk(dist, x0, y0, res, px, py, hw + 1.0):
                    pb.box((px, py, gz + 0.55), (rng.uniform(2, 6), 0.3, 0.55), h, label=70, material=m_hedge)
            s += w + (rng.uniform(2, 7) if rng.random() < 0.2 else 0.0)
    # Thin out parking slots that overlap each other (stretches driven twice).
    if slots:
        pts = np.array([(sl.x, sl.y) for sl in slots])
        keep = np.ones(len(slots), bool)
        tree = cKDTree(pts)
        for i, js in enumerate(tree.query_ball_point(pts, 5.5)):
            if keep[i]:
                for j in js:
                    if j > i:
                        keep[j] = False
        slots = [sl for sl, k in zip(slots, keep, strict=True) if k]
    world = World(prims=pb.build(), materials=mats.arrays(), ground=ground, lamps=np.asarray(lamps).reshape(-1, 3),
                  info={"road_half_width": hw, "materials": mats, "lane_offset": lane, "track": track,
                        "ground_fn": ground_fn, "poses_file": path.name})
    return world, route, slots


def _on_sidewalk(dist, x0, y0, res, x, y, hw):
    i, j = int((y - y0) / res), int((x - x0) / res)
    if not (0 <= i < dist.shape[0] and 0 <= j < dist.shape[1]):
        return False
    return bool(dist[i, j] > hw + 0.3)
