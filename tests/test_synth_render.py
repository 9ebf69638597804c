"""data_synth rendering: exact ground truth (depth agreement, moving labels), ray casting vs references."""

from __future__ import annotations

import numpy as np
import pytest

from data_synth import presets
from data_synth.build import plan
from data_synth.raycast import INF, cast_naive, cast_windows, hit_box, hit_cylinder, hit_sphere
from data_synth.render import Renderer
from data_synth.scene import BOX, CYLINDER, SPHERE
from data_synth.sensors import Camera, velo_to_cam


@pytest.fixture(scope="module")
def frame():
    cfg = presets.get("town-loop", seed=11, frames=80, dynamic_ratio=0.2, **{"lidar.range_noise": 0.0,
                      "lidar.dropout": 0.0, "lidar.azimuth_resolution": 0.4})
    sp = plan(cfg)[0]
    r = Renderer(sp.world, sp.agents, cfg.camera, cfg.lidar, sp.appearance)
    i = 60
    Tr = velo_to_cam(cfg.camera.height_m, cfg.lidar.height_m)
    T = sp.track.T_w_cam[i]
    cam = r.camera(T, float(sp.track.t[i]), shade_image=False)
    lid = r.lidar(T @ Tr, float(sp.track.t[i]))
    return cfg, sp, r, cam, lid, Tr, T


def test_unit_ray_hits_match_hand_computed_values():
    d = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.6, 0.8, 0]], np.float32)
    dx, dy, dz = d.T
    t = hit_box(dx, dy, dz, np.array([5.0, 0, 0]), np.array([1.0, 1.0, 1.0]), 0.0)
    assert t[0] == pytest.approx(4.0) and np.isinf(t[1])
    # Rotated by 45 degrees: the corner points at the origin, at distance 5 - sqrt(2).
    t = hit_box(dx, dy, dz, np.array([5.0, 0, 0]), np.array([1.0, 1.0, 1.0]), np.pi / 4)
    assert t[0] == pytest.approx(5 - np.sqrt(2), abs=1e-5)
    t = hit_cylinder(dx, dy, dz, np.array([0.0, 10.0, 0]), np.array([2.0, 2.0, 1.0]))
    assert t[1] == pytest.approx(8.0) and np.isinf(t[0])
    t = hit_sphere(dx, dy, dz, np.array([3.0, 4.0, 0]), np.array([1.0, 1.0, 1.0]))
    assert t[2] == pytest.approx(4.0, abs=1e-5)


def test_culled_casting_equals_naive_casting(frame):
    cfg, sp, r, cam, lid, Tr, T = frame
    # Re-cast the camera's static scene without windows or culling: same depth and ids.
    o, R = T[:3, 3], T[:3, :3]
    dirs = (r.cam.rays @ R.T).astype(np.float32)
    D = tuple(np.ascontiguousarray(dirs[..., k]) for k in range(3))
    p = sp.world.prims
    near = np.flatnonzero((np.linalg.norm(p.center[:, :2] - o[:2], axis=1) < 120) & (p.t_on <= sp.track.t[60])
                          & (sp.track.t[60] < p.t_off))
    sub = p.subset(near)
    rel = (sub.center - o).astype(np.float32)
    t1 = np.full(dirs.shape[:2], INF, np.float32)
    id1 = np.full(dirs.shape[:2], -2, np.int32)
    cast_naive(D, sub.kind, rel, sub.half.astype(np.float32), sub.yaw, t1, id1, near.astype(np.int32))
    from data_synth.sensors import prim_corners

    win = r.cam.windows(prim_corners(sub, o) @ R)
    order = np.flatnonzero((win[:, 1] > win[:, 0]) & (win[:, 3] > win[:, 2]))
    order = order[np.argsort(np.linalg.norm(rel[order], axis=1))]
    t2 = np.full_like(t1, INF)
    id2 = np.full_like(id1, -2)
    cast_windows(D, sub.kind, rel, sub.half.astype(np.float32), sub.yaw, np.c_[order, win[order]], t2, id2,
                 near.astype(np.int32))
    assert np.isfinite(t1).mean() > 0.3
    np.testing.assert_array_equal(id1, id2)
    np.testing.assert_array_equal(t1, t2)


def test_culled_lidar_equals_naive_casting(frame):
    """The LiDAR's conservative windows (azimuth wrap, elevation bounds) lose no hit."""
    cfg, sp, _, _, _, Tr, T = frame
    r = Renderer(sp.world, None, cfg.camera, cfg.lidar, sp.appearance)
    t = float(sp.track.t[60])
    lf = r.lidar(T @ Tr, t)
    Tv = T @ Tr
    o, R = Tv[:3, 3], Tv[:3, :3]
    d = (r.lid.rays @ R.T).astype(np.float32)
    D = tuple(np.ascontiguousarray(d[..., k]) for k in range(3))
    from data_synth.raycast import ground_hit

    tb, _ = ground_hit(D[2], -o[2], cfg.lidar.max_range)
    pid = np.full(tb.shape, -1, np.int32)
    p = sp.world.prims
    near = np.flatnonzero((np.linalg.norm(p.center[:, :2] - o[:2], axis=1) - p.bounding_radius() < 80)
                          & (p.t_on <= t) & (t < p.t_off))
    sub = p.subset(near)
    cast_naive(D, sub.kind, (sub.center - o).astype(np.float32), sub.half.astype(np.float32), sub.yaw, tb, pid,
               near.astype(np.int32))
    valid = (tb >= cfg.lidar.min_range) & (tb <= cfg.lidar.max_range)
    got = np.zeros_like(valid)
    got[lf.row, lf.col] = True
    np.testing.assert_array_equal(got, valid)
    rng_naive = tb[lf.row, lf.col]
    np.testing.assert_allclose(np.linalg.norm(lf.points[:, :3], axis=1), rng_naive, rtol=1e-5)


def test_lidar_points_project_onto_the_surfaces_they_hit(frame):
    """Static LiDAR points, projected with P0 and Tr, agree with the camera's depth map."""
    cfg, sp, r, cam, lid, Tr, T = frame
    P0 = Camera(cfg.camera).projection()
    static = ~lid.moving
    X = np.c_[lid.points[static, :3].astype(np.float64), np.ones(static.sum())]
    Xc = (Tr @ X.T).T[:, :3]
    front = Xc[:, 2] > 1.0
    uvw = (P0 @ np.c_[Xc[front], np.ones(front.sum())].T).T
    u = np.round(uvw[:, 0] / uvw[:, 2]).astype(int)
    v = np.round(uvw[:, 1] / uvw[:, 2]).astype(int)
    inside = (u >= 0) & (u < cfg.camera.width) & (v >= 0) & (v < cfg.camera.height)
    z = Xc[front][inside, 2]
    zd = cam.depth[v[inside], u[inside]]
    ok = np.isfinite(zd)
    rel = np.abs(zd[ok] - z[ok]) / z[ok]
    assert inside.sum() > 3000
    # The LiDAR sits 0.27 m behind and 0.08 m above the camera, so a few points are occluded for the
    # camera or fall on a depth edge; the rest agree to within pixel rounding.
    assert np.median(rel) < 0.01
    assert (rel < 0.05).mean() > 0.9


def _signed_distance(p, kind, c, h, yaw):
    q = p - c
    if kind == BOX:
        cy, sy = np.cos(yaw), np.sin(yaw)
        q = np.c_[cy * q[:, 0] + sy * q[:, 1], -sy * q[:, 0] + cy * q[:, 1], q[:, 2]]
        d = np.abs(q) - h
        return np.linalg.norm(np.maximum(d, 0), axis=1) + np.minimum(d.max(1), 0)
    if kind == CYLINDER:
        dr = np.hypot(q[:, 0], q[:, 1]) - h[0]
        dz = np.abs(q[:, 2]) - h[2]
        return np.hypot(np.maximum(dr, 0), np.maximum(dz, 0)) + np.minimum(np.maximum(dr, dz), 0)
    assert kind == SPHERE
    return np.linalg.norm(q, axis=1) - h[0]


def test_labels_mark_exactly_the_points_on_moving_objects(frame):
    cfg, sp, r, cam, lid, Tr, T = frame
    sem = lid.label & 0xFFFF
    inst = lid.label >> 16
    moving = sem >= 252
    assert moving.sum() > 200
    np.testing.assert_array_equal(moving, lid.moving)
    T_w_velo = T @ Tr
    world = (T_w_velo[:3, :3] @ lid.points[:, :3].T.astype(np.float64)).T + T_w_velo[:3, 3]
    # Agents are placed at the firing time of their column chunk (r.chunk columns).
    ch, C = r.chunk, r.lid.C
    chunk = lid.col // ch
    t0 = float(sp.track.t[60])
    d_own = np.full(len(world), np.inf)    # distance to the surface of the labelled instance
    d_any = np.full(len(world), np.inf)    # distance to the surface of any agent
    for k in np.unique(chunk):
        sel = np.flatnonzero(chunk == k)
        pr = sp.agents.prims(t0 + float(r.lid.col_time[min(k * ch + ch // 2, C - 1)]))
        near = np.flatnonzero(np.linalg.norm(pr.center[:, :2] - T_w_velo[:2, 3], axis=1) < 85)
        for q in near:
            d = np.abs(_signed_distance(world[sel], pr.kind[q], pr.center[q], pr.half[q], pr.yaw[q]))
            d_any[sel] = np.minimum(d_any[sel], d)
            own = inst[sel] == pr.instance[q]
            d_own[sel[own]] = np.minimum(d_own[sel[own]], d[own])
    # float32 ray casting: millimetre agreement.
    assert d_own[moving].max() < 5e-3
    assert (d_any[~moving] > 5e-3).all()


def test_moving_objects_move_during_the_sweep(frame):
    cfg, sp, r, cam, lid, Tr, T = frame
    # Firing times span the sweep; the pixel mask and LiDAR both see movers.
    assert lid.time.min() < -0.045 and lid.time.max() > 0.045
    assert cam.moving.any()
    sem = cam.label
    assert (sem[cam.moving] >= 252).all() and (sem[~cam.moving] < 252).all()


def test_dynamic_ratio_zero_has_no_movers_and_share_is_measured(tmp_path):
    import json

    from data_synth.build import generate

    kw = {"frames": 6, "camera.width": 96, "camera.height": 30, "camera.fx": 55.6, "camera.fy": 55.6,
          "camera.cx": 47.0, "camera.cy": 14.4, "lidar.azimuth_resolution": 1.0}
    root0 = generate(presets.get("town-loop", seed=4, dynamic_ratio=0.0, **kw), tmp_path / "r0")
    lab = np.fromfile(root0 / "sequences/00/labels/000003.label", np.uint32)
    assert ((lab & 0xFFFF) >= 252).sum() == 0
    m0 = json.loads((root0 / "meta.json").read_text())["sequences"]["00"]
    assert m0["dynamic_share_measured"] == 0.0
    root1 = generate(presets.get("town-loop", seed=4, dynamic_ratio=0.25, **kw), tmp_path / "r1")
    m1 = json.loads((root1 / "meta.json").read_text())["sequences"]["00"]
    assert m1["dynamic_ratio_requested"] == 0.25
    assert 0.1 < m1["dynamic_share_measured"] < 0.45
