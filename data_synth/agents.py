"""Moving agents (cars, buses, trucks, pedestrians and crowds, cyclists) and parked cars and vans.

Agents move along the route's road centre line at a lateral offset: cars in
both lanes (oncoming traffic, cars that lead or follow the ego vehicle),
cyclists near the lane edge, pedestrians on the sidewalks and across the
road. Their pose is an exact function of time, so an agent can be placed at
the instant each LiDAR column fires. Parked cars are static primitives that
may arrive or leave while the ego is elsewhere (semi-static objects).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data_synth.config import TrafficConfig
from data_synth.route import Route
from data_synth.scene import (
    BOX,
    CYLINDER,
    LABELS,
    MAT_CAR,
    MAT_PERSON,
    MOVING,
    SPHERE,
    Materials,
    PrimBuilder,
    Prims,
)

CAR, PERSON, CYCLIST, BUS, TRUCK = 0, 1, 2, 3, 4
CAR_COLORS = np.array([[0.8, 0.8, 0.8], [0.03, 0.03, 0.03], [0.45, 0.46, 0.48], [0.25, 0.25, 0.26],
                       [0.5, 0.04, 0.03], [0.05, 0.1, 0.35], [0.06, 0.2, 0.1], [0.6, 0.5, 0.3]], np.float32)
CLOTHES = np.array([[0.05, 0.05, 0.06], [0.1, 0.12, 0.3], [0.5, 0.1, 0.1], [0.6, 0.6, 0.55], [0.2, 0.3, 0.15],
                    [0.35, 0.25, 0.15], [0.7, 0.55, 0.1]], np.float32)

# Agent counts per 100 m of route for dynamic_ratio = 0.1 (scaled linearly by the traffic intensity).
DENSITY = {"oncoming": 1.3, "same": 0.5, "pedestrian": 4.0, "cyclist": 0.5, "crossing": 0.6, "follow": 0.5}


@dataclass
class Agents:
    """Agents and their parts; poses are functions of time.

    Motion: ``s(t) = s0 + speed * t`` along ``route`` (speed signed) at lateral
    ``offset``, or for followers ``s(t) = s_ego(t) + gap(t)``; crossing
    pedestrians walk the straight segment ``p0 -> p1`` from ``t0`` at ``speed``.
    Parts are primitives in the agent frame (x forward, y left, z up).
    """

    kind: np.ndarray      # (A,) CAR/PERSON/CYCLIST
    mode: np.ndarray      # (A,) 0 free, 1 follow, 2 crossing
    s0: np.ndarray
    speed: np.ndarray
    offset: np.ndarray
    gap: np.ndarray
    t_on: np.ndarray
    t_off: np.ndarray
    p0: np.ndarray        # (A, 2) crossing start
    p1: np.ndarray        # (A, 2) crossing end
    # parts
    part_agent: np.ndarray
    part_kind: np.ndarray
    part_off: np.ndarray
    part_half: np.ndarray
    part_label: np.ndarray
    part_material: np.ndarray
    part_instance: np.ndarray
    route: Route
    ego_t: np.ndarray     # frame times
    ego_s: np.ndarray     # ego arc length along the route at those times
    ego_xy: np.ndarray    # (N, 2) ego positions
    keep_out: float = 3.0
    key: np.ndarray | None = None  # (A,) uniform keys: thinning the pool keeps agents with key < fraction
    keep_out_body: bool = False    # keep_out from the agent's body (centre distance minus its reach)

    def reach(self) -> np.ndarray:
        """(A,) horizontal distance from each agent's centre to the farthest corner of its parts (m)."""
        r = np.zeros(len(self.kind))
        if len(self.part_agent):
            off, half = np.abs(self.part_off[:, :2]), np.abs(self.part_half[:, :2])
            np.maximum.at(r, self.part_agent, np.hypot(off[:, 0] + half[:, 0], off[:, 1] + half[:, 1]))
        return r

    def __len__(self):
        return len(self.kind)

    def poses(self, t: float):
        """Positions (A, 2), yaw (A,), speed (A,) and activity (A,) bool at time t."""
        xy, yaw, active = self.poses_at(np.array([float(t)]))
        return xy[0], yaw[0], np.abs(self.speed), active[0]

    def poses_at(self, times: np.ndarray):
        """Positions (K, A, 2), yaw (K, A) and activity (K, A) at K times."""
        t = np.asarray(times, float)[:, None]
        A = len(self.kind)
        if A == 0:
            K = t.shape[0]
            return np.zeros((K, 0, 2)), np.zeros((K, 0)), np.zeros((K, 0), bool)
        s_ego = np.interp(t, self.ego_t, self.ego_s)
        ramp = np.clip(np.minimum(t - self.t_on, self.t_off - t) / 4.0, 0, 1)
        gap = self.gap * ramp + np.sign(self.gap) * 90 * (1 - ramp)
        s = np.where(self.mode == 1, s_ego + gap, self.s0 + self.speed * t)
        xy, heading, _ = self.route.at(s, self.offset)
        yaw = heading + np.where(self.speed < 0, np.pi, 0.0)
        active = (t >= self.t_on) & (t < self.t_off) & (s > 0) & (s < self.route.length)
        cr = np.flatnonzero(self.mode == 2)
        if len(cr):
            d = self.p1[cr] - self.p0[cr]
            L = np.linalg.norm(d, axis=1)
            f = np.clip((t - self.t_on[cr]) * np.abs(self.speed[cr]) / L, 0, 1)
            xy[:, cr] = self.p0[cr] + f[..., None] * d
            yaw[:, cr] = np.arctan2(d[:, 1], d[:, 0])
            active[:, cr] = (t >= self.t_on[cr]) & (f < 1)
        ex = np.interp(t, self.ego_t, self.ego_xy[:, 0])
        ey = np.interp(t, self.ego_t, self.ego_xy[:, 1])
        d = np.hypot(xy[..., 0] - ex, xy[..., 1] - ey)
        if self.keep_out_body:
            if getattr(self, "_reach", None) is None:
                self._reach = self.reach()
            d = d - self._reach
        active &= d > self.keep_out
        return xy, yaw, active

    def prims(self, t: float, ground_z: float = 0.0) -> Prims:
        """Primitives of the active agents at time ``t`` (label: moving class)."""
        xy, yaw, _, active = self.poses(t)
        if len(self.part_agent) == 0:
            return Prims.empty()
        a = self.part_agent
        keep = active[a]
        a = a[keep]
        off = self.part_off[keep]
        c, s_ = np.cos(yaw[a]), np.sin(yaw[a])
        cx = xy[a, 0] + c * off[:, 0] - s_ * off[:, 1]
        cy = xy[a, 1] + s_ * off[:, 0] + c * off[:, 1]
        n = len(a)
        return Prims(kind=self.part_kind[keep], center=np.stack([cx, cy, off[:, 2] + ground_z], 1),
                     half=self.part_half[keep], yaw=np.where(self.part_kind[keep] == BOX, yaw[a], 0.0),
                     label=self.part_label[keep], instance=self.part_instance[keep],
                     material=self.part_material[keep], t_on=np.full(n, -np.inf), t_off=np.full(n, np.inf))

    def select(self, keep: np.ndarray) -> tuple[Agents, np.ndarray]:
        """The agents where ``keep`` (A,) is True, and the indices of their parts in this set."""
        keep = np.asarray(keep, bool)
        new_index = np.cumsum(keep) - 1
        pk = keep[self.part_agent]
        sub = Agents(
            kind=self.kind[keep], mode=self.mode[keep], s0=self.s0[keep], speed=self.speed[keep],
            offset=self.offset[keep], gap=self.gap[keep], t_on=self.t_on[keep], t_off=self.t_off[keep],
            p0=self.p0[keep], p1=self.p1[keep], part_agent=new_index[self.part_agent[pk]],
            part_kind=self.part_kind[pk], part_off=self.part_off[pk], part_half=self.part_half[pk],
            part_label=self.part_label[pk], part_material=self.part_material[pk],
            part_instance=self.part_instance[pk], route=self.route, ego_t=self.ego_t, ego_s=self.ego_s,
            ego_xy=self.ego_xy, keep_out=self.keep_out, key=self.key[keep], keep_out_body=self.keep_out_body)
        return sub, np.flatnonzero(pk)

    def prims_at_times(self, times, ground_z: float = 0.0):
        """Part geometry at several times: centres (K, Q, 3), yaw (K, Q), active (K, Q)."""
        xy, yaw, active = self.poses_at(np.asarray(times, float))
        a, off = self.part_agent, self.part_off
        ya = yaw[:, a]
        c, s_ = np.cos(ya), np.sin(ya)
        cen = np.empty((len(xy), len(a), 3))
        cen[..., 0] = xy[:, a, 0] + c * off[:, 0] - s_ * off[:, 1]
        cen[..., 1] = xy[:, a, 1] + s_ * off[:, 0] + c * off[:, 1]
        cen[..., 2] = off[:, 2] + ground_z
        yw = np.where(self.part_kind == BOX, ya, 0.0)
        return cen, yw, active[:, a]


def car_parts(rng, mats: Materials, moving: bool):
    """Body and cabin boxes of a car in its frame, and their materials."""
    L, W = rng.uniform(3.9, 4.8), rng.uniform(1.7, 1.9)
    hb = rng.uniform(0.75, 0.95)
    col = CAR_COLORS[rng.integers(len(CAR_COLORS))] * rng.uniform(0.85, 1.1)
    m_body = mats.add(MAT_CAR, np.clip(col, 0, 1), refl=0.25, params=[0.0, W / 2])
    m_cab = mats.add(MAT_CAR, np.clip(col, 0, 1), refl=0.2, params=[1.0, W / 2 * 0.9])
    z0 = 0.22
    cab_l = L * rng.uniform(0.45, 0.6)
    cab_h = rng.uniform(0.45, 0.6)
    parts = [
        (BOX, (0.0, 0.0, z0 + hb / 2), (L / 2, W / 2, hb / 2), m_body),
        (BOX, (-L * 0.06, 0.0, z0 + hb + cab_h / 2), (cab_l / 2, W / 2 * 0.9, cab_h / 2), m_cab),
    ]
    return parts, LABELS["car"]


def heavy_parts(rng, mats: Materials, kind: int):
    """A bus (one long box) or a truck (cab and cargo box), and their class."""
    col = CAR_COLORS[rng.integers(len(CAR_COLORS))] * rng.uniform(0.85, 1.1)
    if kind == BUS:
        L, W, H = rng.uniform(10.5, 12.5), rng.uniform(2.45, 2.55), rng.uniform(2.9, 3.2)
        m = mats.add(MAT_CAR, np.clip(col, 0, 1), refl=0.3, params=[1.0, W / 2])
        return [(BOX, (0.0, 0.0, 0.3 + H / 2), (L / 2, W / 2, H / 2), m)], LABELS["bus"]
    L, W = rng.uniform(6.5, 9.0), rng.uniform(2.3, 2.5)
    H = rng.uniform(2.8, 3.6)
    m_cab = mats.add(MAT_CAR, np.clip(col, 0, 1), refl=0.25, params=[1.0, W / 2])
    m_box = mats.add(MAT_CAR, np.clip(rng.uniform(0.4, 0.85, 3), 0, 1), refl=0.35, params=[0.0, W / 2])
    cab = 1.9
    return [(BOX, (L / 2 - cab / 2, 0.0, 0.3 + 1.25), (cab / 2, W / 2, 1.25), m_cab),
            (BOX, (-cab / 2, 0.0, 0.4 + H / 2), ((L - cab) / 2, W / 2, H / 2), m_box)], LABELS["truck"]


def van_parts(rng, mats: Materials):
    """A parked van (taller than a car: it hides the facade behind it)."""
    L, W, H = rng.uniform(4.9, 5.9), rng.uniform(1.95, 2.1), rng.uniform(1.9, 2.5)
    col = CAR_COLORS[rng.integers(len(CAR_COLORS))] * rng.uniform(0.85, 1.1)
    m = mats.add(MAT_CAR, np.clip(col, 0, 1), refl=0.25, params=[1.0, W / 2])
    return [(BOX, (0.0, 0.0, 0.2 + H / 2), (L / 2, W / 2, H / 2), m)], LABELS["truck"]


def person_parts(rng, mats: Materials):
    h = rng.uniform(1.55, 1.9)
    up, low = CLOTHES[rng.integers(len(CLOTHES))], CLOTHES[rng.integers(len(CLOTHES))]
    m = mats.add(MAT_PERSON, up, refl=0.3, params=[*low, h])
    r = rng.uniform(0.2, 0.28)
    body_h = h - 0.25
    return [(CYLINDER, (0.0, 0.0, body_h / 2), (r, r, body_h / 2), m),
            (SPHERE, (0.0, 0.0, h - 0.12), (0.12, 0.12, 0.12), m)], LABELS["person"]


def cyclist_parts(rng, mats: Materials):
    up = CLOTHES[rng.integers(len(CLOTHES))]
    m = mats.add(MAT_PERSON, up, refl=0.3, params=[*CLOTHES[0], 1.75])
    m_bike = mats.add(0, (0.1, 0.1, 0.12), refl=0.35)
    return [(BOX, (0.0, 0.0, 0.5), (0.85, 0.08, 0.38), m_bike),
            (CYLINDER, (-0.15, 0.0, 1.25), (0.22, 0.22, 0.45), m),
            (SPHERE, (-0.05, 0.0, 1.82), (0.12, 0.12, 0.12), m)], LABELS["bicyclist"]


def make_agents(route: Route, ego_t, ego_s, ego_xy, intensity: float, rng: np.random.Generator, mats: Materials,
                *, lane_width: float, road_half_width: float, sidewalk_width: float, first_instance: int = 1,
                indoor: bool = False, traffic: TrafficConfig | None = None) -> Agents:
    """Spawn agents along ``route`` with densities ``DENSITY * intensity`` per 100 m.

    ``traffic`` scales the kinds (cars, pedestrians, cyclists), adds buses and
    trucks and crowds, and sets the clearance around the ego and the gaps of
    following cars; the default reproduces the 0.3 traffic draw for draw.

    ``indoor``: only pedestrians, walking both ways within the corridor width.
    """
    T = float(ego_t[-1]) + 1.0
    L = route.length
    rows = []   # (kind, mode, s0, speed, offset, gap, t_on, t_off, p0, p1)
    tc = traffic if traffic is not None else TrafficConfig()

    def count(per100, span):
        return int(rng.poisson(max(per100 * intensity, 0) * span / 100.0))

    if indoor:
        for _ in range(count(DENSITY["pedestrian"] * 1.5, L + 3 * T)):
            v = rng.uniform(0.8, 1.5) * (1 if rng.random() < 0.5 else -1)
            off = np.sign(v) * rng.uniform(0.45, 0.75)
            rows.append((PERSON, 0, rng.uniform(-2 * T, L + 2 * T), v, off, 0, -np.inf, np.inf, (0, 0), (0, 0)))
        return _assemble(rows, rng, mats, route, ego_t, ego_s, ego_xy, first_instance, keep_out=0.9)

    lane = lane_width / 2
    sidewalk = road_half_width + sidewalk_width * 0.5
    # Oncoming cars (left lane, against the route direction).
    for _ in range(count(DENSITY["oncoming"] * tc.cars, L + 12 * T)):
        v = rng.uniform(7, 13)
        rows.append((CAR, 0, rng.uniform(0, L + v * T), -v, -lane, 0, -np.inf, np.inf, (0, 0), (0, 0)))
    # Same-direction traffic (slower or faster than the ego).
    for _ in range(count(DENSITY["same"] * tc.cars, L + 6 * T)):
        v = rng.uniform(6, 14)
        rows.append((CAR, 0, rng.uniform(-v * T, L), v, lane, 0, -np.inf, np.inf, (0, 0), (0, 0)))
    # Cars leading / following the ego for a while.
    n_follow = count(DENSITY["follow"] * tc.cars, L)
    for _ in range(n_follow):
        t0 = rng.uniform(-10, T)
        dur = rng.uniform(10, 40)
        gap = rng.uniform(tc.follow_gap_min, tc.follow_gap_max) * (1 if rng.random() < 0.6 else -1)
        rows.append((CAR, 1, 0, 1.0, lane, gap, t0, t0 + dur, (0, 0), (0, 0)))
    # Cyclists near the right edge of the lane, both directions.
    for _ in range(count(DENSITY["cyclist"] * tc.cyclists, L + 5 * T)):
        v = rng.uniform(3.5, 6.5) * (1 if rng.random() < 0.5 else -1)
        off = (lane + 1.1) * np.sign(v)
        rows.append((CYCLIST, 0, rng.uniform(-5 * T, L + 5 * T), v, off, 0, -np.inf, np.inf, (0, 0), (0, 0)))
    # Pedestrians on both sidewalks.
    for _ in range(count(DENSITY["pedestrian"] * tc.pedestrians, L + 3 * T)):
        v = rng.uniform(0.9, 1.7) * (1 if rng.random() < 0.5 else -1)
        off = (sidewalk + rng.uniform(-0.8, 0.8)) * (1 if rng.random() < 0.5 else -1)
        rows.append((PERSON, 0, rng.uniform(-2 * T, L + 2 * T), v, off, 0, -np.inf, np.inf, (0, 0), (0, 0)))
    # Pedestrians crossing the road ahead of the ego (finished 1.5 s before it arrives) or behind it.
    for _ in range(count(DENSITY["crossing"] * tc.pedestrians, L) if L > 50 else 0):
        s = rng.uniform(20, L - 20)
        xy, h, _ = route.at(s)
        nrm = np.array([np.sin(h), -np.cos(h)])
        a = xy + nrm * road_half_width * 1.1
        b = xy - nrm * road_half_width * 1.1
        if rng.random() < 0.5:
            a, b = b, a
        v = rng.uniform(1.0, 1.6)
        dur = np.linalg.norm(b - a) / v
        k = np.searchsorted(ego_s, s)
        if k >= len(ego_t):
            continue
        t_arrive = ego_t[k]
        t0 = t_arrive - dur - rng.uniform(1.5, 5) if rng.random() < 0.6 else t_arrive + rng.uniform(1.0, 4)
        rows.append((PERSON, 2, s, v, 0, 0, t0, t0 + dur, tuple(a), tuple(b)))
    # Buses and trucks in both lanes.
    if tc.heavy > 0:
        for _ in range(count(tc.heavy, L + 10 * T)):
            v = rng.uniform(6, 11)
            kind = BUS if rng.random() < 0.5 else TRUCK
            if rng.random() < 0.5:
                rows.append((kind, 0, rng.uniform(0, L + v * T), -v, -lane, 0, -np.inf, np.inf, (0, 0), (0, 0)))
            else:
                rows.append((kind, 0, rng.uniform(-v * T, L), v, lane, 0, -np.inf, np.inf, (0, 0), (0, 0)))
    # Crowds: groups walking together on a sidewalk.
    if tc.crowds > 0:
        for _ in range(count(tc.crowds, L + 2 * T)):
            v = rng.uniform(0.3, 1.3) * (1 if rng.random() < 0.5 else -1)
            side = 1 if rng.random() < 0.5 else -1
            s0 = rng.uniform(-T, L + T)
            for _ in range(1 + int(rng.poisson(max(tc.crowd_size - 1, 0)))):
                off = (sidewalk + rng.uniform(-1.0, 1.0)) * side
                rows.append((PERSON, 0, s0 + rng.uniform(-3, 3), v * rng.uniform(0.92, 1.08), off, 0, -np.inf, np.inf,
                             (0, 0), (0, 0)))
    return _assemble(rows, rng, mats, route, ego_t, ego_s, ego_xy, first_instance, keep_out=tc.clearance,
                     keep_out_body=tc.clearance_body)


def _assemble(rows, rng, mats, route, ego_t, ego_s, ego_xy, first_instance, keep_out=3.0,
              keep_out_body: bool = False) -> Agents:
    A = len(rows)
    pb_rows = []
    for i, r in enumerate(rows):
        if r[0] == CAR:
            parts, lab = car_parts(rng, mats, True)
        elif r[0] in (BUS, TRUCK):
            parts, lab = heavy_parts(rng, mats, r[0])
        elif r[0] == PERSON:
            parts, lab = person_parts(rng, mats)
        else:
            parts, lab = cyclist_parts(rng, mats)
        for kind, off, half, m in parts:
            pb_rows.append((i, kind, off, half, MOVING[lab], m, first_instance + i))
    cols = list(zip(*rows, strict=True)) if A else [[]] * 10
    pcols = list(zip(*pb_rows, strict=True)) if pb_rows else [[]] * 7
    Q = len(pb_rows)
    return Agents(
        kind=np.asarray(cols[0], np.int8).reshape(A), mode=np.asarray(cols[1], np.int8).reshape(A),
        s0=np.asarray(cols[2], float).reshape(A), speed=np.asarray(cols[3], float).reshape(A),
        offset=np.asarray(cols[4], float).reshape(A), gap=np.asarray(cols[5], float).reshape(A),
        t_on=np.asarray(cols[6], float).reshape(A), t_off=np.asarray(cols[7], float).reshape(A),
        p0=np.asarray(cols[8], float).reshape(A, 2), p1=np.asarray(cols[9], float).reshape(A, 2),
        part_agent=np.asarray(pcols[0], np.int64).reshape(Q), part_kind=np.asarray(pcols[1], np.int8).reshape(Q),
        part_off=np.asarray(pcols[2], float).reshape(Q, 3), part_half=np.asarray(pcols[3], float).reshape(Q, 3),
        part_label=np.asarray(pcols[4], np.uint16).reshape(Q), part_material=np.asarray(pcols[5], np.int32).reshape(Q),
        part_instance=np.asarray(pcols[6], np.uint16).reshape(Q),
        route=route, ego_t=np.asarray(ego_t, float), ego_s=np.asarray(ego_s, float), ego_xy=np.asarray(ego_xy, float),
        keep_out=keep_out, key=rng.random(A), keep_out_body=keep_out_body)


def parked_cars(slots, ego_t, ego_xy, rng, mats: Materials, share: float, change: float, first_instance: int,
                ground_z=None, heavy_share: float = 0.0, churn: bool = True):
    """Static car primitives in parking slots; a share ``change`` arrive or leave when the ego is far away.

    ``share`` is the share of bays holding a vehicle at some time; a share
    ``heavy_share`` of the vehicles are vans (class truck).  ``churn=False`` draws exactly the same
    cars and changes but freezes every bay in its state at the first visit
    (a car that would arrive never comes, one that would leave stays), and
    records no events: the same street without semi-static change.

    A changing car whose slot is passed twice changes between the first and
    the second visit, so it is present on one visit and gone on the next.

    Returns
    -------
    prims : Prims   label 10 (car), instance ids from ``first_instance``
    events : list of dict   the semi-static changes (slot position, time, arrive/leave)
    """
    pb = PrimBuilder()
    events = []
    T = float(ego_t[-1])
    inst = first_instance
    for sl in slots:
        if rng.random() >= share:
            continue
        if heavy_share > 0 and rng.random() < heavy_share:
            parts, lab = van_parts(rng, mats)
        else:
            parts, lab = car_parts(rng, mats, False)
        t_on, t_off = -np.inf, np.inf
        if rng.random() < change and T > 0:
            # Change between two visits when the slot is seen twice (gap of the ego's distance > 70 m),
            # else at a random time when the ego is far away.
            dist = np.hypot(ego_xy[:, 0] - sl.x, ego_xy[:, 1] - sl.y)
            near = dist < 40
            far = np.flatnonzero(dist > 70)
            tc = None
            if near.any():
                first_visit_end = np.flatnonzero(near)[0]
                while first_visit_end + 1 < len(near) and near[first_visit_end + 1]:
                    first_visit_end += 1
                later = np.flatnonzero(near[first_visit_end + 1:])
                if len(later):
                    gap = far[(far > first_visit_end) & (far < first_visit_end + 1 + later[0])]
                    if len(gap):
                        tc = float(ego_t[gap[rng.integers(len(gap))]])
            if tc is None and len(far):
                tc = float(ego_t[far[rng.integers(len(far))]])
            if tc is not None:
                arrive = rng.random() < 0.5
                if churn:
                    t_on, t_off = (tc, np.inf) if arrive else (-np.inf, tc)
                    events.append({"x": round(sl.x, 3), "y": round(sl.y, 3), "t": round(tc, 3),
                                   "event": "arrive" if arrive else "leave", "instance": inst})
                elif arrive:   # frozen before it arrives: never there
                    inst += 1
                    continue
        c, s = np.cos(sl.yaw), np.sin(sl.yaw)
        gz = 0.0 if ground_z is None else ground_z(sl.x, sl.y)
        for _kind, off, half, m in parts:
            cx = sl.x + c * off[0] - s * off[1]
            cy = sl.y + s * off[0] + c * off[1]
            pb.box((cx, cy, off[2] + gz), half, sl.yaw, label=lab, material=m, instance=inst, t_on=t_on, t_off=t_off)
        inst += 1
    return pb.build(), events
