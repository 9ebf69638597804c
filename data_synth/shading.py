"""Surfaces, procedural textures and lighting.

Given ray hits (points, primitive ids), :func:`surface` finds each hit's
normal, texture coordinates, material, semantic label and instance;
:func:`albedo` evaluates the procedural textures (facades with windows,
doors, shop signs and brick courses; paving tiles, asphalt, grass, foliage,
bark, car paint and glass ...); :func:`light` applies the appearance
condition (sun, sky, night lamps and lit windows, fog, snow, season).
Everything is vectorised over hits and deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data_synth.config import Appearance
from data_synth.noise import fbm, hash01, value_noise
from data_synth.raycast import GROUND
from data_synth.scene import (
    BOX,
    CYLINDER,
    G_CURB,
    G_FLOOR,
    G_MARKING,
    G_PARKING,
    G_ROAD,
    G_SIDEWALK,
    G_TERRAIN,
    GROUND_COLOR,
    GROUND_LABEL,
    GROUND_REFL,
    MAT_BARK,
    MAT_CAR,
    MAT_FACADE,
    MAT_FOLIAGE,
    MAT_GROUND,
    MAT_METAL,
    MAT_PERSON,
    MAT_SIGN,
    MAT_WALL,
    SPHERE,
    GroundMap,
    MaterialArrays,
    Prims,
)

F = np.float32


@dataclass
class Surface:
    """Per-hit surface attributes (N hits)."""

    normal: np.ndarray    # (N, 3) float32 world
    u: np.ndarray         # (N,) float32 texture coordinate along the surface, metres
    v: np.ndarray         # (N,) float32 texture coordinate up the surface, metres
    face: np.ndarray      # (N,) int8 box face 0..5 (+x,-x,+y,-y,+z,-z), 6 cylinder side, 7 top cap, 8 sphere, 9 ground
    mat: np.ndarray       # (N,) int32 material row (-1 ground plane)
    label: np.ndarray     # (N,) uint16 SemanticKITTI class
    instance: np.ndarray  # (N,) uint16
    gcode: np.ndarray     # (N,) uint8 ground code where the ground raster applies, else 255
    xyz: np.ndarray       # (N, 3) float64 world points
    lx: np.ndarray        # (N,) float32 box-frame x (cars: front/back), else 0
    lz: np.ndarray        # (N,) float32 height inside the primitive's box frame, metres from its bottom


def surface(xyz: np.ndarray, ids: np.ndarray, prims: Prims, labels: np.ndarray, ground: GroundMap,
            ground_z: float) -> Surface:
    """Surface attributes of hits ``xyz`` (world, (N, 3)) on primitives ``ids`` (N,) (-1 = ground plane).

    ``labels`` gives the label written for each primitive of ``prims`` (moving
    objects carry their moving class there).
    """
    n = len(ids)
    normal = np.zeros((n, 3), F)
    u = np.zeros(n, F)
    v = np.zeros(n, F)
    lz = np.zeros(n, F)
    lx = np.zeros(n, F)
    face = np.full(n, 9, np.int8)
    mat = np.full(n, -1, np.int32)
    label = np.zeros(n, np.uint16)
    inst = np.zeros(n, np.uint16)
    gcode = np.full(n, 255, np.uint8)

    g = np.flatnonzero(ids == GROUND)
    normal[g, 2] = 1
    u[g], v[g] = xyz[g, 0], xyz[g, 1]
    gcode[g] = ground.lookup(xyz[g, 0], xyz[g, 1])
    label[g] = GROUND_LABEL[gcode[g]]

    o = np.flatnonzero(ids >= 0)
    if len(o):
        pid = ids[o]
        kind = prims.kind[pid]
        h = prims.half.astype(F)[pid]
        q = (xyz[o] - prims.center[pid]).astype(F)
        cy = np.cos(prims.yaw).astype(F)[pid]
        sy = np.sin(prims.yaw).astype(F)[pid]
        qx = cy * q[:, 0] + sy * q[:, 1]
        qy = cy * q[:, 1] - sy * q[:, 0]
        qz = q[:, 2]
        nrm = np.zeros((len(pid), 3), F)
        uu = np.zeros(len(pid), F)
        vv = qz + h[:, 2]
        ff = np.zeros(len(pid), np.int8)
        # Boxes: the face is the axis where the point is closest to the boundary.
        b = kind == BOX
        if b.any():
            qxb, qyb, qzb, hb = qx[b], qy[b], qz[b], h[b]
            dx_ = hb[:, 0] - np.abs(qxb)
            dy_ = hb[:, 1] - np.abs(qyb)
            dz_ = hb[:, 2] - np.abs(qzb)
            ax = np.where((dx_ <= dy_) & (dx_ <= dz_), 0, np.where(dy_ <= dz_, 1, 2))
            sgn = np.where(ax == 0, np.sign(qxb), np.where(ax == 1, np.sign(qyb), np.sign(qzb)))
            sgn = np.where(sgn == 0, 1.0, sgn)
            lnx, lny = (ax == 0) * sgn, (ax == 1) * sgn
            cyb, syb = cy[b], sy[b]
            nrm[b, 0] = cyb * lnx - syb * lny
            nrm[b, 1] = syb * lnx + cyb * lny
            nrm[b, 2] = (ax == 2) * sgn
            ub = np.where(ax == 0, sgn * qyb + hb[:, 1], np.where(ax == 1, -sgn * qxb + hb[:, 0], qxb))
            uu[b] = ub
            vv[b] = np.where(ax == 2, qyb, vv[b])
            ff[b] = 2 * ax + (sgn < 0)
        cyl = kind == CYLINDER
        if cyl.any():
            top = qz[cyl] > h[cyl, 2] - 1e-3
            ang = np.arctan2(q[cyl, 1], q[cyl, 0])
            r = h[cyl, 0]
            nc = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], 1)
            nc[top] = (0, 0, 1)
            nrm[cyl] = nc
            uu[cyl] = ang * r
            ff[cyl] = np.where(top, 7, 6)
        sp = kind == SPHERE
        if sp.any():
            ns = q[sp] / h[sp, :1]
            nrm[sp] = ns
            uu[sp] = np.arctan2(ns[:, 1], ns[:, 0]) * h[sp, 0]
            vv[sp] = np.arcsin(np.clip(ns[:, 2], -1, 1)) * h[sp, 0]
            ff[sp] = 8
        normal[o] = nrm
        u[o], v[o], face[o] = uu, vv, ff
        lz[o] = qz + h[:, 2]
        lx[o] = qx
        mat[o] = prims.material[pid]
        label[o] = labels[pid]
        inst[o] = prims.instance[pid]
    return Surface(normal, u, v, face, mat, label, inst, gcode, xyz, lx, lz)


def resolve_ground_materials(s: Surface, mats: MaterialArrays, ground: GroundMap) -> None:
    """Block plinths: the top takes the ground raster's class, the sides are kerb."""
    m = s.mat >= 0
    pl = np.zeros(len(s.mat), bool)
    pl[m] = mats.kind[s.mat[m]] == MAT_GROUND
    top = pl & (s.face == 4)
    s.gcode[top] = ground.lookup(s.xyz[top, 0], s.xyz[top, 1])
    s.label[top] = GROUND_LABEL[s.gcode[top]]
    side = pl & ~top
    s.gcode[side] = G_CURB
    s.label[side] = 48


def _ground_albedo(code, x, y, seed):
    col = GROUND_COLOR[code].copy()
    coarse = fbm(x * 0.35, y * 0.35, seed=seed + 1)
    fine = hash01(np.floor(x * 25), np.floor(y * 25), seed=seed + 2)
    mid = value_noise(x * 3.0, y * 3.0, seed=seed + 3)
    k = np.ones(len(code), F)
    road = (code == G_ROAD) | (code == G_PARKING)
    k[road] = 0.7 + 0.45 * coarse[road] + 0.25 * fine[road] + 0.15 * mid[road]
    # Patches and tar seams on the road.
    seam = road & (value_noise(x * 0.08, y * 0.08, seed=seed + 9) > 0.72)
    k[seam] *= 0.75
    sw = (code == G_SIDEWALK) | (code == G_CURB)
    if sw.any():
        tx, ty = x[sw] / 0.6, y[sw] / 0.6
        gx = np.abs(tx - np.round(tx)) < 0.05
        gy = np.abs(ty - np.round(ty)) < 0.05
        tile = hash01(np.floor(tx), np.floor(ty), seed=seed + 4)
        k[sw] = (0.8 + 0.3 * tile + 0.15 * fine[sw]) * np.where(gx | gy, 0.6, 1.0)
    gr = code == G_TERRAIN
    k[gr] = 0.55 + 0.6 * value_noise(x[gr] * 4.0, y[gr] * 4.0, seed=seed + 5) + 0.35 * coarse[gr] * fine[gr]
    mk = code == G_MARKING
    k[mk] = 0.85 + 0.2 * fine[mk] - 0.25 * (coarse[mk] > 0.7)
    fl = code == G_FLOOR
    if fl.any():
        tx, ty = x[fl] / 0.5, y[fl] / 0.5
        tile = hash01(np.floor(tx), np.floor(ty), seed=seed + 6)
        grout = (np.abs(tx - np.round(tx)) < 0.04) | (np.abs(ty - np.round(ty)) < 0.04)
        k[fl] = (0.85 + 0.25 * tile) * np.where(grout, 0.65, 1.0)
    return col * k[:, None]


def albedo(s: Surface, mats: MaterialArrays, ground: GroundMap, app: Appearance, sky_rgb=None):
    """Albedo (N, 3), emission (N, 3) and LiDAR reflectance (N,) of each hit, all float32."""
    n = len(s.mat)
    rgb = np.zeros((n, 3), F)
    emit = np.zeros((n, 3), F)
    refl = np.zeros(n, F)
    gm = s.gcode != 255
    if gm.any():
        rgb[gm] = _ground_albedo(s.gcode[gm], s.xyz[gm, 0], s.xyz[gm, 1], ground.seed)
        refl[gm] = GROUND_REFL[s.gcode[gm]] * (0.8 + 0.4 * np.clip(rgb[gm, 1] / np.maximum(GROUND_COLOR[s.gcode[gm], 1], 1e-3) - 0.5, 0, 1))
    has = (s.mat >= 0) & ~gm
    kind = np.full(n, -1, np.int16)
    kind[has] = mats.kind[s.mat[has]]
    for k, fn in _MATERIALS.items():
        sel = kind == k
        if sel.any():
            mi = s.mat[sel]
            a, e, r = fn(s, sel, mats.color[mi], mats.params[mi], mats.seed[mi], mats.refl[mi], app)
            rgb[sel], emit[sel], refl[sel] = a, e, r
    return rgb, emit, refl


def reflectance(s: Surface, mats: MaterialArrays, ground: GroundMap) -> np.ndarray:
    """LiDAR reflectance (N,) float32 without the full textures: material, markings, glass."""
    n = len(s.mat)
    refl = np.zeros(n, F)
    gm = s.gcode != 255
    fine = hash01(np.floor(s.u * 6), np.floor(s.v * 6), seed=ground.seed + 31)
    refl[gm] = GROUND_REFL[s.gcode[gm]]
    has = (s.mat >= 0) & ~gm
    mi = s.mat[has]
    refl[has] = mats.refl[mi]
    fac = np.zeros(n, bool)
    fac[has] = mats.kind[mi] == MAT_FACADE
    if fac.any():
        p = mats.params[s.mat[fac]]
        u, v = s.u[fac], s.v[fac]
        fu = (u / p[:, 1]) % 1.0
        ffv = ((v - p[:, 4]) / p[:, 0]) % 1.0
        win = (s.face[fac] < 4) & (v >= p[:, 4]) & (np.abs(fu - 0.5) < p[:, 2] / 2) & (np.abs(ffv - 0.45) < p[:, 3] / 2)
        refl[fac] *= np.where(win, 0.15, 1.0)
    return refl * (0.8 + 0.4 * fine)


def _facade(s, sel, col, p, seed, refl, app):
    night = app.is_night
    u, v, face = s.u[sel], s.v[sel], s.face[sel]
    fh, bay, ww, wh, gf, style, frame, door_n, hue, grime, H, tint = (p[:, i] for i in range(12))
    side = face < 4
    iu = np.floor(u / bay)
    fu = u / bay - iu
    fv = (v - gf) / fh
    iv = np.floor(fv)
    ffv = fv - iv
    upper = side & (v >= gf) & (v < H - 0.9)
    win = upper & (np.abs(fu - 0.5) < ww / 2) & (np.abs(ffv - 0.45) < wh / 2)
    fr = upper & ~win & (np.abs(fu - 0.5) < ww / 2 + 0.09 / bay) & (np.abs(ffv - 0.45) < wh / 2 + 0.09 / fh)
    sill = upper & ~win & ~fr & (np.abs(fu - 0.5) < ww / 2 + 0.15 / bay) & (ffv - 0.45 < -wh / 2) & (ffv - 0.45 > -wh / 2 - 0.12 / fh)
    # Wall: colour, grime, fine grain; brick courses on style 2.
    g = fbm(u * 0.6, v * 0.6, seed=7)
    grain = hash01(np.floor(u * 30), np.floor(v * 30), seed=8)
    k = (1 - grime * 2 * g) * (0.92 + 0.12 * grain)
    brick = style == 2
    if brick.any():
        row = np.floor(v / 0.3)
        bx = u / 0.6 + 0.5 * (row % 2)
        mortar = (np.abs(v / 0.3 - np.round(v / 0.3)) < 0.08) | (np.abs(bx - np.round(bx)) < 0.04)
        bvar = hash01(np.floor(bx), row, seed=9)
        k = np.where(brick, k * np.where(mortar, 0.7, 0.9 + 0.2 * bvar), k)
    band = (style >= 1) & side & (v >= gf) & (ffv < 0.07)
    rgb = col * k[:, None]
    rgb[band] = np.minimum(col[band] * 1.35 + 0.05, 1)
    cornice = side & (v > H - 0.6)
    rgb[cornice] = col[cornice] * 0.6
    # Windows: glass with per-window reflection and blinds.
    rnd = hash01(iu, iv, seed=seed)
    rnd2 = hash01(iu, iv, seed=seed + 1)
    glass = np.stack([0.04 + 0.05 * tint, 0.06 + 0.03 * tint, 0.08 + 0.02 * (1 - tint)], 1) * (0.6 + 0.9 * rnd)[:, None]
    blind = rnd2 > 0.72
    blind_part = (ffv - 0.45) > wh / 2 - wh * (rnd2 - 0.7) * 3
    glass = np.where((blind & blind_part)[:, None], np.array([0.55, 0.5, 0.4], F) * (0.8 + 0.3 * rnd)[:, None], glass)
    rgb[win] = glass[win]
    rgb[fr] = np.clip(np.array([0.6, 0.6, 0.58], F) * frame[fr, None] * 0.7, 0, 1)
    rgb[sill] = col[sill] * 1.2
    # Ground floor: shops with signs, or doors.
    low = side & (v < gf)
    shop = low & (style == 1)
    shopwin = shop & (np.abs(fu - 0.5) < 0.42) & (v > 0.45) & (v < gf - 1.0)
    rgb[shopwin] = (np.array([0.05, 0.06, 0.07], F) + 0.12 * rnd[shopwin, None])
    sign = shop & (v > gf - 0.85) & (v < gf - 0.2)
    if sign.any():
        grp = np.floor(u / (bay * 3))
        h2 = (hue + hash01(grp, seed=seed + 3)) % 1.0
        sc = _hue(h2[sign])
        letter = hash01(np.floor(u[sign] / 0.32), np.floor((v[sign] - gf[sign]) / 0.22), seed=seed[sign] + 4) > 0.45
        rgb[sign] = np.where(letter[:, None], 0.85, sc)
    door = low & ~shop & ((iu % door_n) == 0) & (np.abs(fu - 0.5) * bay < 0.65) & (v < 2.3)
    rgb[door] = np.array([0.18, 0.1, 0.05], F) * (0.8 + 0.4 * rnd[door, None])
    lowwin = low & ~shop & ~door & (np.abs(fu - 0.5) < ww / 2) & (v > 1.0) & (v < gf - 0.6)
    rgb[lowwin] = glass[lowwin]
    base = side & (v < 0.45)
    rgb[base] *= 0.6
    roof = face == 4
    rgb[roof] = np.array([0.12, 0.12, 0.12], F) * (0.8 + 0.4 * grain[roof, None])
    emit = np.zeros_like(rgb)
    if night:
        lit = (win | lowwin | shopwin) & (hash01(iu, iv, seed=seed + 7) < 0.4)
        emit[lit] = np.array([1.0, 0.8, 0.5], F) * (0.35 + 0.4 * rnd[lit, None])
        emit[sign] = rgb[sign] * 0.6
    r = refl * np.where(win | shopwin | lowwin, 0.15, 1.0)
    return rgb, emit, r


def _hue(h):
    h = np.asarray(h, F)[:, None]
    rgb = np.clip(np.abs((h * 6 + np.array([0, 4, 2], F)) % 6 - 3) - 1, 0, 1)
    return (0.1 + 0.6 * rgb).astype(F)


def _foliage(s, sel, col, p, seed, refl, app):
    u, v = s.u[sel], s.v[sel]
    n1 = value_noise(u * 3.0, v * 3.0, seed=11)
    n2 = hash01(np.floor(u * 14), np.floor(v * 14), seed=12)
    k = 0.45 + 0.7 * n1 * (0.6 + 0.6 * n2)
    hedge = p[:, 0] > 0.5
    col = col.copy()
    season = SEASON_FOLIAGE.get(app.season)
    if season is not None:
        # Season palette for tree crowns (hedges stay evergreen), varying from tree to tree.
        var = hash01(seed, seed=3)[:, None]
        c = season[0] * (1 - var) + season[1] * var
        col[~hedge] = c[~hedge] * (col[~hedge].sum(1, keepdims=True) / 0.28)
        if app.season == "winter":
            # Bare branches: dark twigs with sky showing through as light speckles.
            twig = n2 > 0.55
            k = np.where(~hedge & twig, 1.6, k)
    rgb = col * k[:, None]
    # Light from above: crowns darker underneath.
    rgb *= (0.75 + 0.35 * np.clip(s.normal[sel, 2], -1, 1))[:, None]
    return rgb, np.zeros_like(rgb), refl * (0.7 + 0.6 * n2)


SEASON_FOLIAGE = {
    "spring": (np.array([0.10, 0.26, 0.05], F), np.array([0.35, 0.25, 0.30], F)),
    "autumn": (np.array([0.30, 0.13, 0.02], F), np.array([0.32, 0.24, 0.03], F)),
    "winter": (np.array([0.10, 0.085, 0.07], F), np.array([0.14, 0.12, 0.10], F)),
}


def _bark(s, sel, col, p, seed, refl, app):
    u, v = s.u[sel], s.v[sel]
    k = 0.6 + 0.6 * value_noise(u * 20, v * 2, seed=13)
    rgb = col * k[:, None]
    return rgb, np.zeros_like(rgb), refl * k


def _metal(s, sel, col, p, seed, refl, app):
    night = app.is_night
    k = 0.85 + 0.3 * value_noise(s.u[sel] * 5, s.v[sel] * 5, seed=14)
    rgb = col * k[:, None]
    emit = np.zeros_like(rgb)
    if night:
        lamp = (p[:, 0] > 0.5) & (s.face[sel] == 5)
        emit[lamp] = (3.0, 2.6, 1.8)
    return rgb, emit, refl * k


def _sign(s, sel, col, p, seed, refl, app):
    # Plate faces: coloured disc with a white rim and symbol; edges and back grey.
    u, v, face = s.u[sel], s.v[sel], s.face[sel]
    front = face < 4
    dv = v - 0.3
    cu = (u % 0.64) - 0.32
    r = np.sqrt(cu ** 2 + dv ** 2)
    rgb = np.where((r < 0.3)[:, None], col, np.array([0.5, 0.5, 0.5], F))
    rim = (r > 0.24) & (r < 0.3)
    rgb[rim] = 0.85
    sym = (np.abs(cu) < 0.12) & (np.abs(dv) < 0.04) | ((p[:, 0] % 2 == 1) & (np.abs(cu + dv) < 0.03) & (r < 0.22))
    rgb[sym] = 0.9
    rgb[~front] = 0.4
    return rgb.astype(F), np.zeros_like(rgb, F), refl * np.where(front, 1.0, 0.3)


def _car(s, sel, col, p, seed, refl, app):
    night = app.is_night
    glass = p[:, 0] > 0.5
    lz, face = s.lz[sel], s.face[sel]
    u = s.u[sel]
    rgb = col * (0.85 + 0.3 * value_noise(u * 2, lz * 4, seed=15))[:, None]
    rgb[glass] = np.array([0.03, 0.04, 0.05], F) + 0.15 * hash01(np.floor(u * 2), seed=16)[glass, None]
    pillar = glass & ((np.abs((u % 1.2) - 0.6) < 0.07) | (face >= 4))
    rgb[pillar] = col[pillar] * 0.8
    body = ~glass
    # Dark lower band (bumpers, wheels), lights at front (+x) and back (-x) faces.
    rgb[body & (lz < 0.3)] *= 0.25
    front, back = body & (face == 0), body & (face == 1)
    half_w = p[:, 1]
    lamp_zone = (lz > 0.35) & (lz < 0.6) & (np.abs(np.abs(s.u[sel] - half_w) - half_w * 0.75) < 0.18)
    emit = np.zeros_like(rgb)
    rgb[front & lamp_zone] = 0.8
    rgb[back & lamp_zone] = (0.6, 0.05, 0.03)
    plate = (front | back) & (np.abs(s.u[sel] - half_w) < 0.26) & (lz > 0.2) & (lz < 0.32)
    rgb[plate] = 0.85
    if night:
        emit[front & lamp_zone] = (3.0, 2.8, 2.2)
        emit[back & lamp_zone] = (1.2, 0.05, 0.02)
    r = refl * np.where(glass, 0.1, 1.0) + np.where(plate, 0.6, 0.0)
    return rgb, emit, r


def _person(s, sel, col, p, seed, refl, app):
    lz = s.lz[sel]
    height = p[:, 3]
    rgb = np.where((lz > 0.5 * height)[:, None], col, p[:, :3])
    face = s.face[sel] == 8
    rgb[face] = (0.55, 0.38, 0.28)
    rgb = rgb * (0.85 + 0.3 * value_noise(s.u[sel] * 8, lz * 8, seed=17))[:, None]
    return rgb.astype(F), np.zeros_like(rgb, F), refl * np.ones(len(lz), F)


def _wall(s, sel, col, p, seed, refl, app):
    # Indoor walls: paint, skirting board, doors every p0 metres, posters.
    u, v, face = s.u[sel], s.v[sel], s.face[sel]
    pitch, door_w, door_h = p[:, 0], p[:, 1], p[:, 2]
    k = 0.9 + 0.1 * value_noise(u * 1.5, v * 1.5, seed=18) + 0.05 * hash01(np.floor(u * 40), np.floor(v * 40), seed=19)
    rgb = col * k[:, None]
    side = face < 4
    safe = np.where(pitch > 0, pitch, 1.0)
    iu = np.floor(u / safe)
    fu = u - iu * safe - safe / 2
    door = side & (pitch > 0) & (np.abs(fu) < door_w / 2) & (v < door_h)
    frame = side & (pitch > 0) & ~door & (np.abs(fu) < door_w / 2 + 0.08) & (v < door_h + 0.08)
    rgb[door] = np.array([0.32, 0.2, 0.1], F) * (0.9 + 0.2 * value_noise(u[door] * 10, v[door] * 0.5, seed=20))[:, None]
    handle = door & (np.abs(fu - door_w * 0.38) < 0.04) & (np.abs(v - 1.05) < 0.03)
    rgb[handle] = 0.8
    rgb[frame] = 0.7
    sk = side & (v < 0.12)
    rgb[sk] = 0.15
    # Occasional posters / room plates between doors.
    ph = hash01(iu, seed=seed)
    poster = side & ~door & ~frame & (ph > 0.8) & (np.abs(fu - pitch / 2 + 0.6) < 0.3) & (np.abs(v - 1.55) < 0.4)
    if poster.any():
        rgb[poster] = _hue(hash01(iu[poster], np.floor(v[poster] * 5), seed=seed[poster] + 1))
    plate = side & ~door & (np.abs(fu - door_w / 2 - 0.25) < 0.08) & (np.abs(v - 1.5) < 0.06)
    rgb[plate] = 0.85
    ceil = face == 5
    if ceil.any():
        gx = np.abs((s.xyz[sel][ceil, 0] / 0.6) % 1 - 0.5) > 0.46
        gy = np.abs((s.xyz[sel][ceil, 1] / 0.6) % 1 - 0.5) > 0.46
        rgb[ceil] = np.where((gx | gy)[:, None], 0.5, 0.8)
    return rgb, np.zeros_like(rgb), refl * k


def _plain(s, sel, col, p, seed, refl, app):
    k = 0.85 + 0.3 * value_noise(s.u[sel] * 3, s.v[sel] * 3, seed=21)
    return col * k[:, None], np.zeros((sel.sum(), 3), F), refl * k


_MATERIALS = {MAT_FACADE: _facade, MAT_FOLIAGE: _foliage, MAT_BARK: _bark, MAT_METAL: _metal, MAT_SIGN: _sign,
              MAT_CAR: _car, MAT_PERSON: _person, MAT_WALL: _wall, 0: _plain, MAT_GROUND: _plain}


@dataclass
class Lighting:
    sun: np.ndarray        # (3,) direction towards the sun
    sun_rgb: np.ndarray    # (3,)
    ambient: np.ndarray    # (3,)
    sky_top: np.ndarray
    sky_horizon: np.ndarray
    fog_rgb: np.ndarray
    visibility: float      # metres (inf = no fog)
    snow: float            # 0..1 snow cover on up-facing surfaces
    wet: float             # 0..1 darkening of the ground (rain)


def lighting(app: Appearance, indoor: bool = False) -> Lighting:
    """Sun, sky and fog of an appearance condition."""
    h = app.hour
    day = np.clip(np.sin(np.pi * (h - 6.0) / 13.0), 0, 1)
    season_el = {"winter": 0.55, "autumn": 0.8, "spring": 0.9, "summer": 1.0}[app.season]
    el = np.radians(62 * season_el) * day
    az = np.radians(90 + 180 * (h - 6.0) / 13.0)
    sun = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], F)
    warm = 1 - day
    sun_rgb = np.array([1.0, 0.92 - 0.25 * warm, 0.82 - 0.45 * warm], F) * (1.6 * day)
    ambient = np.array([0.32, 0.35, 0.42], F) * (0.25 + 0.75 * day)
    sky_top = np.array([0.18, 0.32, 0.62], F) * (0.15 + 0.85 * day)
    sky_hor = np.array([0.62, 0.68, 0.75], F) * (0.1 + 0.9 * day) + np.array([0.3, 0.12, 0.0], F) * warm * (day > 0.02)
    vis, snow, wet = np.inf, 0.0, 0.0
    if app.weather in ("overcast", "rain", "snow", "fog"):
        sun_rgb = sun_rgb * 0.15
        ambient = ambient * 1.5
        sky_top = sky_hor = np.array([0.55, 0.56, 0.58], F) * (0.1 + 0.9 * day)
    if app.weather == "fog":
        vis = 60.0
    if app.weather == "rain":
        vis, wet = 250.0, 1.0
    if app.weather == "snow" or app.season == "winter" and app.weather == "snow":
        vis, snow = 180.0, 0.9
    if app.fog_visibility > 0:
        vis = app.fog_visibility
    if app.is_night:
        sun_rgb = sun_rgb * 0
        ambient = np.array([0.02, 0.022, 0.03], F)
        sky_top = np.array([0.005, 0.006, 0.012], F)
        sky_hor = np.array([0.03, 0.03, 0.035], F)
    if indoor:
        sun_rgb = sun_rgb * 0
        ambient = np.array([0.8, 0.8, 0.78], F)
        sky_top = sky_hor = np.array([0.1, 0.1, 0.1], F)
    fog_rgb = sky_hor.copy()
    return Lighting(sun, sun_rgb, ambient, sky_top, sky_hor, fog_rgb, vis, snow, wet)


def lamp_light(ground: GroundMap, lamps: np.ndarray, res: float = 1.0) -> tuple[np.ndarray, float, float, float]:
    """Night illumination of the ground by street lamps, as a coarse raster (row = y)."""
    h, w = ground.code.shape
    H = int(np.ceil(h * ground.res / res)) + 1
    W = int(np.ceil(w * ground.res / res)) + 1
    img = np.zeros((H, W), F)
    yy, xx = np.mgrid[-12:13, -12:13] * res
    for lx, ly, lz in lamps:
        i = int((ly - ground.y0) / res)
        j = int((lx - ground.x0) / res)
        blob = (lz * lz / (lz * lz + xx ** 2 + yy ** 2)) ** 1.5
        i0, j0 = max(i - 12, 0), max(j - 12, 0)
        i1, j1 = min(i + 13, H), min(j + 13, W)
        if i1 > i0 and j1 > j0:
            img[i0:i1, j0:j1] += blob[i0 - (i - 12): i1 - (i - 12), j0 - (j - 12): j1 - (j - 12)]
    return img, ground.x0, ground.y0, res


def shadow_raster(prims: Prims, mats: MaterialArrays, ground: GroundMap, sun: np.ndarray, res: float = 0.25):
    """Cast shadows of the static boxes and tree crowns on the ground plane, as a raster in [0, 1].

    Each box's shadow is the convex hull of its footprint and its roof
    outline projected along the sun direction; each crown casts an ellipse.
    """
    import cv2

    if sun[2] <= 0.05:
        return None
    h, w = ground.code.shape
    H, W = int(np.ceil(h * ground.res / res)), int(np.ceil(w * ground.res / res))
    img = np.zeros((H, W), np.uint8)
    shift = -np.asarray(sun[:2]) / sun[2]
    box = (prims.kind == BOX) & (prims.half[:, 2] > 0.3)
    box[box] = mats.kind[prims.material[box]] != MAT_GROUND
    for i in np.flatnonzero(box):
        c, hh, yaw = prims.center[i], prims.half[i], prims.yaw[i]
        cy, sy = np.cos(yaw), np.sin(yaw)
        fp = np.array([[c[0] + cy * a * hh[0] - sy * b * hh[1], c[1] + sy * a * hh[0] + cy * b * hh[1]]
                       for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
        top = fp + shift * (c[2] + hh[2])
        pts = np.r_[fp, top]
        px = np.c_[(pts[:, 0] - ground.x0) / res, (pts[:, 1] - ground.y0) / res].astype(np.int32)
        cv2.fillConvexPoly(img, cv2.convexHull(px), 255)
    el = np.arcsin(np.clip(sun[2], 0, 1))
    ang = float(np.degrees(np.arctan2(shift[1], shift[0]))) if np.hypot(*shift) > 1e-6 else 0.0
    for i in np.flatnonzero(prims.kind == SPHERE):
        c, r = prims.center[i], prims.half[i, 0]
        cx, cy_ = c[:2] + shift * c[2]
        centre = (int((cx - ground.x0) / res), int((cy_ - ground.y0) / res))
        axes = (max(1, int(r / max(np.sin(el), 0.2) / res)), max(1, int(r / res)))
        cv2.ellipse(img, centre, axes, ang, 0, 360, 200, -1)
    img = cv2.GaussianBlur(img, (5, 5), 1.0)
    return img, ground.x0, ground.y0, res


def shade(s: Surface, rgb, emit, t, dirs, lit: Lighting, lamp_raster=None, ceiling_lamps=None, shadows=None):
    """Radiance (N, 3) of the hits: diffuse sun + sky ambient + lamps + emission, then fog."""
    n = s.normal
    direct = np.clip(n @ lit.sun, 0, None)
    if shadows is not None:
        img, x0, y0, res = shadows
        flat = s.gcode != 255
        i = np.clip(((s.xyz[flat, 1] - y0) / res).astype(np.int64), 0, img.shape[0] - 1)
        j = np.clip(((s.xyz[flat, 0] - x0) / res).astype(np.int64), 0, img.shape[1] - 1)
        direct[flat] *= 1.0 - img[i, j].astype(F) / 255.0
    diff = direct[:, None] * lit.sun_rgb
    amb = lit.ambient[None] * (0.75 + 0.25 * n[:, 2:3])
    # Ambient occlusion near the ground on vertical surfaces.
    ao = np.where((np.abs(n[:, 2]) < 0.5) & (s.lz < 1.0), 0.7 + 0.3 * np.clip(s.lz, 0, 1), 1.0)[:, None]
    light = (diff + amb) * ao
    if lamp_raster is not None:
        img, x0, y0, res = lamp_raster
        i = np.clip(((s.xyz[:, 1] - y0) / res).astype(np.int64), 0, img.shape[0] - 1)
        j = np.clip(((s.xyz[:, 0] - x0) / res).astype(np.int64), 0, img.shape[1] - 1)
        light = light + (img[i, j] * 1.1)[:, None] * np.array([1.0, 0.85, 0.6], F) * (0.4 + 0.6 * np.clip(n[:, 2:3], 0, 1))
    if ceiling_lamps is not None:
        # Indoor: brightness pulses along the corridor under the ceiling lights.
        pitch = ceiling_lamps
        ph = np.cos(2 * np.pi * (s.xyz[:, 0] + s.xyz[:, 1]) / pitch)
        light = light * (0.8 + 0.25 * ph)[:, None]
    alb = rgb
    if lit.snow > 0:
        up = np.clip((n[:, 2] - 0.55) / 0.3, 0, 1) * lit.snow
        road = np.isin(s.gcode, (G_ROAD, G_MARKING, G_PARKING))
        up = np.where(road, up * 0.55, up)
        alb = alb * (1 - up[:, None]) + up[:, None] * np.array([0.85, 0.87, 0.9], F)
    if lit.wet > 0:
        alb = np.where((s.gcode != 255)[:, None], alb * (1 - 0.35 * lit.wet), alb)
    out = alb * light + emit
    if np.isfinite(lit.visibility):
        f = np.exp(-3.0 * t / lit.visibility)[:, None]
        out = out * f + lit.fog_rgb * (1 - f)
    return out.astype(F)


def sky(dirs_z, lit: Lighting):
    """Sky radiance (N, 3) for ray directions with vertical component ``dirs_z``."""
    k = np.clip(dirs_z, 0, 1)[:, None] ** 0.6
    return (lit.sky_horizon * (1 - k) + lit.sky_top * k).astype(F)
