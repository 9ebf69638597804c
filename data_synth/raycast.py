"""Vectorised ray casting against the ground plane, boxes, cylinders and spheres.

Rays form a 2-D grid (camera pixels, or LiDAR beams x azimuth columns) that
start at one sensor origin. Each primitive is tested only against the rays
inside its bounding window on that grid (computed by the sensor, see
``sensors.py``), nearest primitive first, and skipped altogether when the
window is already covered by nearer hits (occlusion culling). All
coordinates here are relative to the sensor origin, in float32.
"""

from __future__ import annotations

import numpy as np

from data_synth.scene import BOX, CYLINDER, SPHERE

INF = np.float32(np.inf)
EPS = np.float32(1e-4)
NO_HIT = -2      # id of a ray that hits nothing (sky, beyond range)
GROUND = -1      # id of a ray that hits the ground plane


def hit_box(dx, dy, dz, c, h, yaw):
    """Ray parameter of the first hit of rays from the origin with an oriented box.

    Parameters
    ----------
    dx, dy, dz : ndarray (...), float32   unit ray directions
    c : (3,) box centre relative to the origin; h : (3,) half extents; yaw : float

    Returns
    -------
    t : ndarray (...), float32, inf where missed (or the origin is inside).
    """
    cy, sy = np.float32(np.cos(yaw)), np.float32(np.sin(yaw))
    # Origin and directions in the box frame.
    ox = -(cy * c[0] + sy * c[1])
    oy = -(-sy * c[0] + cy * c[1])
    oz = -c[2]
    lx = cy * dx + sy * dy
    ly = cy * dy - sy * dx
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ix = np.float32(1.0) / lx
        iy = np.float32(1.0) / ly
        iz = np.float32(1.0) / dz
        t1 = (np.float32(-h[0] - ox)) * ix
        t2 = (np.float32(h[0] - ox)) * ix
        tn = np.minimum(t1, t2)
        tf = np.maximum(t1, t2)
        t1 = (np.float32(-h[1] - oy)) * iy
        t2 = (np.float32(h[1] - oy)) * iy
        tn = np.maximum(tn, np.minimum(t1, t2))
        tf = np.minimum(tf, np.maximum(t1, t2))
        t1 = (np.float32(-h[2] - oz)) * iz
        t2 = (np.float32(h[2] - oz)) * iz
        tn = np.maximum(tn, np.minimum(t1, t2))
        tf = np.minimum(tf, np.maximum(t1, t2))
    return np.where((tn <= tf) & (tn > EPS), tn, INF)


def hit_cylinder(dx, dy, dz, c, h):
    """First hit with a vertical cylinder (side and top cap); c centre, h = (r, r, half height)."""
    r = np.float32(h[0])
    px, py, pz = np.float32(-c[0]), np.float32(-c[1]), np.float32(-c[2])
    hz = np.float32(h[2])
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a = dx * dx + dy * dy
        b = dx * px + dy * py
        cc = px * px + py * py - r * r
        disc = b * b - a * cc
        t = (-b - np.sqrt(np.maximum(disc, 0))) / a
        z = pz + t * dz
        side = (disc >= 0) & (t > EPS) & (np.abs(z) <= hz)
        t_side = np.where(side, t, INF)
        # Top cap (seen from above).
        tc = (hz - pz) / dz
        xc = px + tc * dx
        yc = py + tc * dy
        cap = (tc > EPS) & (xc * xc + yc * yc <= r * r) & (pz > hz)
    return np.where(cap, np.minimum(tc, t_side), t_side).astype(np.float32)


def hit_sphere(dx, dy, dz, c, h):
    """First hit with a sphere of radius h[0] at c."""
    r = np.float32(h[0])
    px, py, pz = np.float32(-c[0]), np.float32(-c[1]), np.float32(-c[2])
    b = dx * px + dy * py + dz * pz
    cc = px * px + py * py + pz * pz - r * r
    disc = b * b - cc
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(np.maximum(disc, 0))
    return np.where((disc >= 0) & (t > EPS), t, INF).astype(np.float32)


def hit(kind, dx, dy, dz, c, h, yaw):
    if kind == BOX:
        return hit_box(dx, dy, dz, c, h, yaw)
    if kind == CYLINDER:
        return hit_cylinder(dx, dy, dz, c, h)
    if kind == SPHERE:
        return hit_sphere(dx, dy, dz, c, h)
    raise ValueError(f"kind: unknown primitive kind {kind}")


def ground_hit(dz, ground_z: float, max_range: float):
    """Hit of rays from the origin with the plane z = ground_z (< 0 below the sensor)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.float32(ground_z) / dz
    ok = (dz < 0) & (t > 0) & (t <= max_range)
    return np.where(ok, t, INF).astype(np.float32), ok


def ground_relief(x, y, amplitude: float, scale: float, seed: int) -> np.ndarray:
    """Height (m) of an uneven road above its plane at world ``(x, y)``: world-fixed, within +-amplitude.

    Three octaves of value noise with the coarsest lattice ``scale`` metres apart, centred on 0: the
    same place has the same bumps on every visit, two places have different ones.
    """
    from data_synth.noise import fbm

    n = fbm(np.asarray(x) / scale, np.asarray(y) / scale, seed=seed, octaves=3)
    return (np.float32(2.0 * amplitude) * (n - np.float32(0.5))).astype(np.float32)


def relief_hit(t, ok, D, origin, ground_z: float, max_range: float, amplitude: float, scale: float, seed: int,
               steps: int = 2):
    """Ground hits ``t`` of :func:`ground_hit` moved onto the relief ``ground_z + ground_relief(x, y)``.

    A few fixed-point steps ``t = (ground_z + h(x(t), y(t)) - o_z) / d_z`` along each ray (the relief
    is smooth and a few centimetres high, so two steps land within millimetres).
    """
    dz = D[2]
    tt = t.copy()
    sel = np.flatnonzero(ok.ravel())
    if not len(sel):
        return t, ok
    dx, dy, dzs = D[0].ravel()[sel], D[1].ravel()[sel], dz.ravel()[sel]
    ts = tt.ravel()[sel].astype(np.float64)
    for _ in range(steps):
        h = ground_relief(origin[0] + ts * dx, origin[1] + ts * dy, amplitude, scale, seed)
        ts = (ground_z + h.astype(np.float64) - origin[2]) / dzs
    good = (ts > 0) & (ts <= max_range)
    flat_t, flat_ok = tt.ravel(), ok.ravel().copy()
    flat_t[sel] = np.where(good, ts, INF).astype(np.float32)
    flat_ok[sel] = good
    return flat_t.reshape(t.shape), flat_ok.reshape(ok.shape)


def cast_one(D, kind, c, h, yaw, r0, r1, c0, c1, t, pid, id_, dmin=0.0, cull=True) -> int:
    """Cast one primitive into the window rows r0:r1, columns c0:c1 of the buffers; returns rays tested."""
    tb = t[r0:r1, c0:c1]
    if tb.size == 0 or (cull and dmin >= tb.max()):
        return 0
    th = hit(kind, D[0][r0:r1, c0:c1], D[1][r0:r1, c0:c1], D[2][r0:r1, c0:c1], c, h, yaw)
    m = th < tb
    tb[m] = th[m]
    pid[r0:r1, c0:c1][m] = id_
    return tb.size


def ray_noise(rows: np.ndarray, cols: np.ndarray, prim: int) -> np.ndarray:
    """A fixed uniform [0, 1) value per (ray row, ray column, primitive): no random state, same bytes every run."""
    x = np.sin(rows.astype(np.float64) * 12.9898 + cols.astype(np.float64) * 78.233 + (prim % 100003) * 37.719)
    return (x * 43758.5453) % 1.0


def cast_windows(D, kind, center, half, yaw, windows, t, pid, ids, *, cull=True, porosity=None):
    """Cast primitive windows into the depth buffer ``t`` and id buffer ``pid`` in place.

    Parameters
    ----------
    D : tuple of three (R, C) float32 arrays      unit ray directions (x, y, z)
    kind, center, half, yaw : per-primitive arrays; center relative to the origin
    windows : ndarray (K, 6) int64                rows (prim index, r0, r1, c0, c1, order key)
                                                  already sorted nearest first
    t : (R, C) float32, pid : (R, C) int32        buffers, updated in place
    ids : (P,) int32                               id written for each primitive
    cull : bool                                    skip windows already covered by nearer hits
    porosity : (P,) float32, optional              share of rays passing through each primitive
                                                   (foliage to a LiDAR), fixed per ray by :func:`ray_noise`
    """
    dmin = np.maximum(np.linalg.norm(center, axis=1) - np.linalg.norm(half, axis=1), 0).astype(np.float32)
    dx, dy, dz = D
    tested = 0
    for p, r0, r1, c0, c1 in windows[:, :5]:
        tb = t[r0:r1, c0:c1]
        if tb.size == 0:
            continue
        if cull and dmin[p] >= tb.max():
            continue
        tested += tb.size
        th = hit(kind[p], dx[r0:r1, c0:c1], dy[r0:r1, c0:c1], dz[r0:r1, c0:c1], center[p], half[p], yaw[p])
        m = th < tb
        if porosity is not None and porosity[p] > 0 and m.any():
            m &= ray_noise(np.arange(r0, r1)[:, None], np.arange(c0, c1)[None, :], int(ids[p])) >= porosity[p]
        if m.any():
            tb[m] = th[m]
            pid[r0:r1, c0:c1][m] = ids[p]
    return tested


def cast_naive(D, kind, center, half, yaw, t, pid, ids):
    """Reference: test every ray against every primitive (no windows, no culling)."""
    dx, dy, dz = D
    for p in range(len(kind)):
        th = hit(kind[p], dx, dy, dz, center[p], half[p], yaw[p])
        m = th < t
        t[m] = th[m]
        pid[m] = ids[p]
