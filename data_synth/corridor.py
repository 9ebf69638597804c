"""An indoor office floor (preset ``corridor``): strong perceptual aliasing.

A rectangular ring of corridors around a core of rooms. Walls carry the
same door every few metres, the same skirting, ceiling tiles and lights;
only rare posters, room plates, cabinets and fire extinguishers tell places
apart, as in indoor datasets such as Lip6 Indoor. The route walks the ring
twice, then once the other way round.
"""

from __future__ import annotations

import numpy as np

from data_synth.config import SynthConfig
from data_synth.route import Route
from data_synth.scene import (
    G_FLOOR,
    LABELS,
    MAT_METAL,
    MAT_WALL,
    GroundMap,
    Materials,
    PrimBuilder,
    World,
)

CEILING = 2.7
WIDTH = 2.4


def build_corridor(cfg: SynthConfig, rng: np.random.Generator):
    """World, walking route and (no) parking slots of an office floor."""
    Lx = float(rng.uniform(48, 64))
    Ly = float(rng.uniform(22, 32))
    w2 = WIDTH / 2
    pb = PrimBuilder()
    mats = Materials()
    wall_col = np.array([0.72, 0.70, 0.64]) * rng.uniform(0.9, 1.05, 3)
    pitch = float(rng.uniform(3.6, 4.4))
    m_wall = mats.add(MAT_WALL, wall_col, refl=0.5, params=[pitch, 0.95, 2.1], seed=int(rng.integers(1 << 30)))
    m_plain = mats.add(MAT_WALL, wall_col * 0.95, refl=0.5, params=[0.0, 0.0, 0.0], seed=int(rng.integers(1 << 30)))
    m_ceil = mats.add(MAT_WALL, (0.8, 0.8, 0.78), refl=0.6, params=[0.0, 0.0, 0.0])
    m_light = mats.add(0, (3.0, 3.0, 2.9), refl=0.7)
    m_red = mats.add(MAT_METAL, (0.6, 0.04, 0.03), refl=0.5)
    m_cab = mats.add(MAT_METAL, (0.35, 0.36, 0.38), refl=0.4)
    t = 0.15
    # Outer walls (with doors) and the inner core walls (with doors).
    for (cx, cy, hx, hy) in [
        (Lx / 2, -w2 - t, Lx / 2 + w2 + 2 * t, t), (Lx / 2, Ly + w2 + t, Lx / 2 + w2 + 2 * t, t),
        (-w2 - t, Ly / 2, t, Ly / 2 + w2 + 2 * t), (Lx + w2 + t, Ly / 2, t, Ly / 2 + w2 + 2 * t),
        (Lx / 2, w2 + t, Lx / 2 - w2 - t, t), (Lx / 2, Ly - w2 - t, Lx / 2 - w2 - t, t),
        (w2 + t, Ly / 2, t, Ly / 2 - w2 - t), (Lx - w2 - t, Ly / 2, t, Ly / 2 - w2 - t),
    ]:
        pb.box((cx, cy, CEILING / 2), (hx, hy, CEILING / 2), label=LABELS["building"], material=m_wall)
    # Core filler so nothing is seen through the core's corners.
    pb.box((Lx / 2, Ly / 2, CEILING / 2), (Lx / 2 - w2 - 2 * t, Ly / 2 - w2 - 2 * t, CEILING / 2),
           label=LABELS["building"], material=m_plain)
    # Ceiling with light panels along the corridor centre lines.
    pb.box((Lx / 2, Ly / 2, CEILING + 0.1), (Lx / 2 + 3, Ly / 2 + 3, 0.1), label=LABELS["building"], material=m_ceil)
    lamp_pitch = 3.0
    for x in np.arange(1.5, Lx - 1, lamp_pitch):
        for y in (0.0, Ly):
            pb.box((x, y, CEILING - 0.01), (0.6, 0.3, 0.01), label=LABELS["building"], material=m_light)
    for y in np.arange(1.5, Ly - 1, lamp_pitch):
        for x in (0.0, Lx):
            pb.box((x, y, CEILING - 0.01), (0.3, 0.6, 0.01), label=LABELS["building"], material=m_light)
    # Rare landmarks: cabinets and fire extinguishers against the walls.
    for _ in range(int(rng.integers(3, 7))):
        side = int(rng.integers(4))
        along = float(rng.uniform(3, (Lx if side < 2 else Ly) - 3))
        off = w2 - 0.25
        if side == 0:
            x, y = along, -off
        elif side == 1:
            x, y = along, Ly + off
        elif side == 2:
            x, y = -off, along
        else:
            x, y = Lx + off, along
        if rng.random() < 0.5:
            pb.box((x, y, 0.6), (0.25 if side >= 2 else 0.45, 0.45 if side >= 2 else 0.25, 0.6),
                   label=LABELS["building"], material=m_cab)
        else:
            pb.cylinder(x, y, 0.3, 0.85, 0.09, label=LABELS["pole"], material=m_red)
    code = np.full((int((Ly + 12) / 0.1), int((Lx + 12) / 0.1)), G_FLOOR, np.uint8)
    ground = GroundMap(code=code, x0=-6.0, y0=-6.0, res=0.1, seed=cfg.seed)
    route = _ring_route(Lx, Ly)
    world = World(prims=pb.build(), materials=mats.arrays(), ground=ground, lamps=np.zeros((0, 3)), indoor=True,
                  ceiling=CEILING, info={"road_half_width": w2 - 0.5, "materials": mats, "lane_offset": 0.0,
                                         "lamp_pitch": lamp_pitch, "indoor": True, "size": [Lx, Ly]})
    return world, route, []


def _ring_route(Lx: float, Ly: float, r_turn: float = 0.4) -> Route:
    """Twice round the ring counter-clockwise, a U-turn on the spot, once round clockwise."""
    ccw_nodes = np.array([(0, 0), (Lx, 0), (Lx, Ly), (0, Ly), (0, 0), (Lx, 0), (Lx, Ly), (0, Ly), (0, 0.0)])
    ccw = Route.from_nodes(ccw_nodes, radius=1.0, ds=0.1)
    # Arriving at (0, 0) heading -y; half circle to (2 r, 0) heading +y.
    th = np.linspace(np.pi, 2 * np.pi, 30)
    u = np.c_[r_turn + r_turn * np.cos(th), r_turn * np.sin(th)]
    cw_nodes = np.array([(2 * r_turn, 0.0), (2 * r_turn, Ly), (Lx, Ly), (Lx, 0), (0, 0)])
    cw = Route.from_nodes(cw_nodes, radius=1.0, ds=0.1)
    return Route(np.r_[ccw.xy, u[1:], cw.xy[1:]])
