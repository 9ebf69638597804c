"""Render one frame: a camera image and a LiDAR sweep of the world.

Both sensors cast rays against the same primitives. The camera sees the
agents at its exposure time; the LiDAR sweep is split into column chunks and
the agents are placed at each chunk's firing time, so moving objects move
during the sweep. The ego motion within a sweep is compensated (the scan is
given in the sensor frame at the frame time, as after de-skewing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data_synth.agents import Agents
from data_synth.config import Appearance, CameraConfig, LidarConfig
from data_synth.raycast import GROUND, NO_HIT, cast_one, cast_windows, ground_hit, relief_hit
from data_synth.scene import LABELS, Prims, World
from data_synth.sensors import Camera, Lidar, prim_corners
from data_synth.shading import (
    albedo,
    lamp_light,
    lighting,
    reflectance,
    resolve_ground_materials,
    shade,
    shadow_raster,
    sky,
    surface,
)

CAMERA_FAR = 250.0


@dataclass
class CameraFrame:
    radiance: np.ndarray   # (H, W, 3) float32 linear RGB before exposure and noise
    range: np.ndarray      # (H, W) float32 metres along the ray (inf = sky)
    depth: np.ndarray      # (H, W) float32 camera z (inf = sky)
    ids: np.ndarray        # (H, W) int32 primitive id (-1 ground, -2 none)
    label: np.ndarray      # (H, W) uint16 semantic class
    instance: np.ndarray   # (H, W) uint16
    moving: np.ndarray     # (H, W) bool, pixel on a moving object


@dataclass
class LidarFrame:
    points: np.ndarray     # (N, 4) float32 x y z reflectance, velodyne frame
    label: np.ndarray      # (N,) uint32 SemanticKITTI (instance << 16 | class)
    time: np.ndarray       # (N,) float32 firing time relative to the frame time, seconds
    moving: np.ndarray     # (N,) bool
    row: np.ndarray        # (N,) int beam
    col: np.ndarray        # (N,) int column


class Renderer:
    """Renders frames of one world with one set of agents under one appearance."""

    def __init__(self, world: World, agents: Agents | None, camera: CameraConfig, lidar: LidarConfig,
                 appearance: Appearance, chunk: int = 24, cull: bool = True):
        self.world = world
        self.agents = agents
        self.cam = Camera(camera)
        self.lid = Lidar(lidar)
        self.lcfg = lidar
        self.app = appearance
        self.lit = lighting(appearance, world.indoor)
        self.lamps = lamp_light(world.ground, world.lamps) if appearance.is_night and len(world.lamps) else None
        self.shadows = None
        if not world.indoor and float(self.lit.sun_rgb.max()) > 0.3:
            self.shadows = shadow_raster(world.prims, world.materials, world.ground, self.lit.sun)
        self.chunk = chunk
        self.cull = cull
        p = world.prims
        self.bound = p.bounding_radius()
        self.n_static = len(p)
        self._cache: dict = {}  # LiDAR static ray casts by cache key

    # -- helpers ---------------------------------------------------------------------------------------------
    def _static(self, origin, t, radius):
        p = self.world.prims
        d = np.linalg.norm(p.center[:, :2] - origin[None, :2], axis=1) - self.bound
        return np.flatnonzero((d < radius) & (p.t_on <= t) & (t < p.t_off))

    def _scene(self, idx, agent_prims: Prims):
        p = self.world.prims.subset(idx)
        prims = Prims.concat([p, agent_prims]) if len(agent_prims) else p
        ids = np.r_[idx, self.n_static + np.arange(len(agent_prims))].astype(np.int32)
        return prims, ids

    def _combined(self, agent_prims: Prims):
        """All static primitives followed by the given agent primitives (for surface lookups)."""
        p = Prims.concat([self.world.prims, agent_prims]) if len(agent_prims) else self.world.prims
        return p

    def _surfaces(self, xyz, ids, prims_all, ground_z):
        s = surface(xyz, ids, prims_all, prims_all.label, self.world.ground, ground_z)
        resolve_ground_materials(s, self.world.materials, self.world.ground)
        return s

    # -- camera ----------------------------------------------------------------------------------------------
    def camera(self, T_w_cam: np.ndarray, t: float, ground_z: float = 0.0, shade_image: bool = True) -> CameraFrame:
        """Render the camera at pose ``T_w_cam`` (4x4, KITTI camera axes) at time ``t``."""
        o = T_w_cam[:3, 3]
        R = T_w_cam[:3, :3]
        dirs = self.cam.rays @ R.T
        D = tuple(np.ascontiguousarray(dirs[..., k], dtype=np.float32) for k in range(3))
        tb, ok = ground_hit(D[2], ground_z - o[2], CAMERA_FAR)
        pid = np.where(ok, GROUND, NO_HIT).astype(np.int32)
        ap = self.agents.prims(t, ground_z) if self.agents is not None else Prims.empty()
        idx = self._static(o, t, CAMERA_FAR)
        prims, ids = self._scene(idx, ap)
        rel = prims.center - o[None]
        corners = prim_corners(prims, o) @ R   # camera frame
        win = self.cam.windows(corners)
        good = (win[:, 1] > win[:, 0]) & (win[:, 3] > win[:, 2])
        order = np.flatnonzero(good)
        dmin = np.linalg.norm(rel[order], axis=1) - np.linalg.norm(prims.half[order], axis=1)
        order = order[np.argsort(dmin, kind="stable")]
        windows = np.c_[order, win[order]]
        cast_windows(D, prims.kind, rel.astype(np.float32), prims.half.astype(np.float32),
                     prims.yaw, windows, tb, pid, ids, cull=self.cull)
        moving = pid >= self.n_static
        depth = np.where(np.isfinite(tb), tb * self.cam.z_of_ray, np.inf).astype(np.float32)
        H, W = pid.shape
        label = np.zeros((H, W), np.uint16)
        inst = np.zeros((H, W), np.uint16)
        rad = np.zeros((H, W, 3), np.float32)
        hit = pid != NO_HIT
        if hit.any():
            prims_all = self._combined(ap)
            d3 = np.stack([D[0][hit], D[1][hit], D[2][hit]], 1).astype(np.float64)
            xyz = o[None] + tb[hit, None] * d3
            s = self._surfaces(xyz, pid[hit], prims_all, ground_z)
            label[hit] = s.label
            inst[hit] = s.instance
            if shade_image:
                alb, emit, _ = albedo(s, self.world.materials, self.world.ground, self.app)
                rad[hit] = shade(s, alb, emit, tb[hit], d3, self.lit, self.lamps,
                                 ceiling_lamps=self.world.info.get("lamp_pitch") if self.world.indoor else None,
                                 shadows=self.shadows)
        if shade_image:
            rad[~hit] = sky(D[2][~hit], self.lit)
        return CameraFrame(rad, tb, depth, pid, label, inst, moving)

    # -- LiDAR -----------------------------------------------------------------------------------------------
    def lidar(self, T_w_velo: np.ndarray, t: float, ground_z: float = 0.0,
              rng: np.random.Generator | None = None, cache_key=None) -> LidarFrame:
        """Sweep the LiDAR at pose ``T_w_velo`` (4x4, velodyne axes); ``t`` is the forward-facing time.

        ``cache_key``: keep the static part of this sweep under that key and
        reuse it on the next call with the same key (only the agents are cast
        again), for repeated sweeps of one pose with different traffic.
        """
        cfg = self.lcfg
        o = T_w_velo[:3, 3]
        R = T_w_velo[:3, :3]
        dirs = self.lid.rays @ R.T
        D = tuple(np.ascontiguousarray(dirs[..., k], dtype=np.float32) for k in range(3))
        max_range = cfg.max_range
        if np.isfinite(self.lit.visibility):
            max_range = min(max_range, 2.0 * self.lit.visibility)
        heading = float(np.arctan2(R[1, 0], R[0, 0]))
        tilt = float(np.arccos(np.clip(R[2, 2], -1, 1)))
        cached = self._cache.get(cache_key) if cache_key is not None else None
        if cached is not None:
            tb, pid = cached[0].copy(), cached[1].copy()
        else:
            tb, ok = ground_hit(D[2], ground_z - o[2], max_range)
            relief = self.world.info.get("ground_relief")
            if relief is not None and relief[0] > 0:
                tb, ok = relief_hit(tb, ok, D, o, ground_z, max_range, *relief)
            pid = np.where(ok, GROUND, NO_HIT).astype(np.int32)
            idx = self._static(o, t, max_range)
            sp = self.world.prims.subset(idx)
            rel = sp.center - o[None]
            wl = self.lid.windows(sp, o, heading, tilt)
            if wl:
                w = np.asarray(wl, np.int64)
                dmin = np.linalg.norm(rel[w[:, 0]], axis=1) - np.linalg.norm(sp.half[w[:, 0]], axis=1)
                w = w[np.argsort(dmin, kind="stable")]
                por = None
                if cfg.foliage_porosity > 0:
                    por = np.where(sp.label == LABELS["vegetation"], cfg.foliage_porosity, 0.0).astype(np.float32)
                cast_windows(D, sp.kind, rel.astype(np.float32), sp.half.astype(np.float32), sp.yaw, w, tb, pid,
                             idx.astype(np.int32), cull=self.cull, porosity=por)
            if cache_key is not None:
                self._cache[cache_key] = (tb.copy(), pid.copy())
        ap_frame = Prims.empty()
        if self.agents is not None and len(self.agents.part_agent):
            ap_frame = self._cast_agents(D, o, heading, tilt, t, ground_z, tb, pid, max_range)
        valid = (pid != NO_HIT) & (tb >= cfg.min_range) & (tb <= max_range)
        rng = rng if rng is not None else np.random.default_rng(0)
        drop = cfg.dropout + (0.03 if self.app.weather == "rain" else 0.0)
        valid &= rng.random(valid.shape) >= drop
        # Column-major order: the order in which a spinning sensor fires.
        B, C = valid.shape
        sel = np.flatnonzero(valid.T.ravel())
        rows, cols = sel % B, sel // B
        lin = rows * C + cols
        r = tb.ravel()[lin].astype(np.float64)
        ids = pid.ravel()[lin]
        d3 = dirs.reshape(-1, 3)[lin]
        xyz = o[None] + r[:, None] * d3
        prims_all = self._combined(ap_frame)
        s = self._surfaces(xyz, ids, prims_all, ground_z)
        refl = reflectance(s, self.world.materials, self.world.ground)
        cosi = np.abs(np.sum(s.normal * d3, 1))
        refl = refl * (0.35 + 0.65 * cosi) * np.exp(-r / 150.0)
        refl = np.clip(refl + rng.normal(0, 0.015, len(r)), 0, 1).astype(np.float32)
        rn = r + rng.normal(0, cfg.range_noise, len(r))
        local = self.lid.rays.reshape(-1, 3)[lin] * rn[:, None]
        pts = np.c_[local, refl].astype(np.float32)
        lab = (s.instance.astype(np.uint32) << np.uint32(16)) | s.label.astype(np.uint32)
        moving = ids >= self.n_static
        return LidarFrame(pts, lab, self.lid.col_time[cols].astype(np.float32), moving, rows, cols)

    def _cast_agents(self, D, o, heading, tilt, t, ground_z, tb, pid, max_range):
        full = self.agents
        C = self.lid.C
        ch = self.chunk
        # Frame-time geometry of every part (for surface lookups), then only the agents near the sensor.
        cen0, yw0, _ = full.prims_at_times([t], ground_z)
        xy, _, speed, _ = full.poses(t)
        near_a = np.linalg.norm(xy - o[None, :2], axis=1) < max_range + 8.0 + speed / self.lcfg.rate_hz
        cen_s, yw_s = cen0[0].copy(), yw0[0].copy()
        if not near_a.any():
            return self._agent_surface_prims(cen_s, yw_s)
        ag, part_idx = full.select(near_a)
        K = (C + ch - 1) // ch
        mids = np.minimum(np.arange(K) * ch + ch // 2, C - 1)
        cen, yw, act = ag.prims_at_times(t + self.lid.col_time[mids], ground_z)
        # Windows at the mid-sweep geometry, widened by the motion within half a sweep.
        Q = len(ag.part_agent)
        k_mid = K // 2
        move = np.abs(ag.speed[ag.part_agent]) * (0.55 / self.lcfg.rate_hz) + 0.05
        allp = Prims(kind=ag.part_kind, center=cen[k_mid], half=ag.part_half + move[:, None] * np.array([1, 1, 0]),
                     yaw=yw[k_mid], label=ag.part_label, instance=ag.part_instance, material=ag.part_material,
                     t_on=np.full(Q, -np.inf), t_off=np.full(Q, np.inf))
        live = np.flatnonzero(act.any(0))
        wl = self.lid.windows(allp.subset(live), o, heading, tilt) if len(live) else []
        half32 = ag.part_half.astype(np.float32)
        rel_all = (cen - o[None, None]).astype(np.float32)
        dmin = np.linalg.norm(rel_all, axis=2) - np.linalg.norm(half32, axis=1)[None]
        for q_local, r0, r1, c0, c1 in wl:
            q = live[q_local]
            kind, h, id_ = ag.part_kind[q], half32[q], self.n_static + part_idx[q]
            for k in range(c0 // ch, (c1 - 1) // ch + 1):
                if act[k, q]:
                    cast_one(D, kind, rel_all[k, q], h, yw[k, q], r0, r1, max(c0, k * ch),
                             min(c1, (k + 1) * ch), tb, pid, id_, dmin[k, q], self.cull)
        cen_s[part_idx] = cen[k_mid]
        yw_s[part_idx] = yw[k_mid]
        return self._agent_surface_prims(cen_s, yw_s)

    def _agent_surface_prims(self, cen, yw):
        ag = self.agents
        Q = len(ag.part_agent)
        return Prims(kind=ag.part_kind, center=cen, half=ag.part_half, yaw=yw, label=ag.part_label,
                     instance=ag.part_instance, material=ag.part_material, t_on=np.full(Q, -np.inf),
                     t_off=np.full(Q, np.inf))


_VIGNETTE = {}


def _vignette(H, W, strength):
    key = (H, W, strength)
    if key not in _VIGNETTE:
        yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
        r2 = ((xx - W / 2) / (W / 2)) ** 2 + ((yy - H / 2) / (W / 2)) ** 2
        _VIGNETTE[key] = (1 - strength * r2 / 1.3).astype(np.float32)
    return _VIGNETTE[key]


def develop(radiance: np.ndarray, cfg: CameraConfig, rng: np.random.Generator, night: bool = False,
            rain: float = 0.0, snowfall: float = 0.0):
    """Camera response: auto-exposure, vignetting, blur, gamma, shot and read noise.

    Returns
    -------
    rgb : (H, W, 3) uint8, grey : (H, W) uint8
    """
    import cv2

    img = radiance.astype(np.float32)
    H, W = img.shape[:2]
    if cfg.auto_exposure:
        lum = float(np.mean(img @ np.array([0.299, 0.587, 0.114], np.float32)))
        target = 0.07 if night else 0.18
        gain = np.clip(target / max(lum, 1e-4), 0.5, 4.0 if night else 3.0)
    else:
        gain = 1.0
    gain *= cfg.exposure * float(np.exp(rng.normal(0, 0.04)))
    img = img * gain
    if cfg.vignetting > 0:
        img *= _vignette(H, W, cfg.vignetting)[..., None]
    if rain > 0:
        streak = (rng.random((H, W)) < 0.004 * rain).astype(np.float32)
        streak = cv2.filter2D(streak, -1, np.ones((9, 1), np.float32) / 3)
        img = img * 0.92 + 0.05 + 0.25 * streak[..., None]
    if snowfall > 0:
        flakes = (rng.random((H, W)) < 0.002 * snowfall).astype(np.float32)
        flakes = cv2.GaussianBlur(flakes, (3, 3), 0.7) * 3
        img = img + flakes[..., None] * 0.6
    if cfg.blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), cfg.blur_sigma)
    # Gamma, then a mild contrast curve (KITTI's grey images are contrasty).
    img = np.clip((np.clip(img, 0, 1) ** (1 / 2.2) - 0.45) * cfg.contrast + 0.42, 0, 1) * 255.0
    noise_scale = (2.5 if night else 1.0)
    sig = np.sqrt(cfg.noise_sigma ** 2 + (cfg.shot_noise ** 2) * img) * noise_scale
    rgb = img + rng.standard_normal(img.shape, dtype=np.float32) * sig
    rgb = np.clip(np.round(rgb), 0, 255).astype(np.uint8)
    grey = img @ np.array([0.299, 0.587, 0.114], np.float32)
    gsig = np.sqrt(cfg.noise_sigma ** 2 + (cfg.shot_noise ** 2) * grey) * noise_scale
    grey = np.clip(np.round(grey + rng.standard_normal(grey.shape, dtype=np.float32) * gsig), 0, 255).astype(np.uint8)
    return rgb, grey
