"""Procedural town: road grid, blocks, buildings, street furniture.

The town is an irregular grid of streets (block sides drawn between
``block_min`` and ``block_max``); each block stands on a 15 cm plinth whose
edge is the kerb and whose top is sidewalk or grass. Buildings line the
block fronts with varied footprints, heights and facades; lamps, signs and
trees stand on the sidewalks; lane and centre markings, parking lanes and
zebra crossings are painted in the ground raster. With ``lane_narrowing`` each
street has its own lane width and with ``parking_sides`` < 1 each side of a
street segment has a parking lane or none; the kerb follows the road, the lots
stay where the full-width road puts them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data_synth.config import WorldConfig
from data_synth.route import TOWN_LOOP_NODES, Route
from data_synth.scene import (
    G_MARKING,
    G_PARKING,
    G_ROAD,
    G_SIDEWALK,
    G_TERRAIN,
    LABELS,
    MAT_BARK,
    MAT_FACADE,
    MAT_FOLIAGE,
    MAT_GROUND,
    MAT_METAL,
    MAT_PLAIN,
    MAT_SIGN,
    GroundMap,
    Materials,
    PrimBuilder,
    World,
)

PLINTH = 0.15  # kerb height, metres

# Facade wall colours (linear RGB): plaster, brick, concrete, ochre, white, blue-grey...
WALL_PALETTE = np.array([
    [0.55, 0.50, 0.42], [0.42, 0.16, 0.10], [0.35, 0.35, 0.34], [0.60, 0.42, 0.18], [0.72, 0.70, 0.66],
    [0.30, 0.34, 0.40], [0.50, 0.28, 0.22], [0.62, 0.58, 0.50], [0.25, 0.22, 0.20], [0.46, 0.50, 0.40],
], np.float32)


@dataclass
class Slot:
    """A parking slot: centre, heading of the car, and the road edge it belongs to."""

    x: float
    y: float
    yaw: float


def add_facade_material(mats: Materials, rng: np.random.Generator, height: float, style: int | None = None) -> int:
    """A random facade: wall colour, floor height, window bays, ground floor, shop signs."""
    base = WALL_PALETTE[rng.integers(len(WALL_PALETTE))] * rng.uniform(0.8, 1.15, 3)
    style = int(rng.integers(3)) if style is None else style
    params = [
        rng.uniform(2.8, 3.6),        # 0 floor height
        rng.uniform(2.0, 4.2),        # 1 bay width
        rng.uniform(0.35, 0.7),       # 2 window width share of the bay
        rng.uniform(0.38, 0.62),      # 3 window height share of the floor
        rng.uniform(3.2, 4.6),        # 4 ground-floor height
        style,                        # 5 0 plain, 1 shops, 2 banded
        rng.uniform(0.6, 1.4),        # 6 window-frame brightness
        rng.integers(3, 9),           # 7 door every n bays
        rng.uniform(0, 1),            # 8 sign hue
        rng.uniform(0.05, 0.2),       # 9 wall grime strength
        height,                       # 10 building height
        rng.uniform(0, 1),            # 11 glass tint
    ]
    return mats.add(MAT_FACADE, np.clip(base, 0.03, 0.9), refl=rng.uniform(0.25, 0.55), params=params,
                    seed=int(rng.integers(1 << 30)))


def build_town(cfg: WorldConfig, rng: np.random.Generator, seed: int,
               nodes=TOWN_LOOP_NODES) -> tuple[World, Route, list[Slot]]:
    """Build a town and the road centre line of a route through its node grid.

    ``nodes`` is a template of (i, j) grid nodes (default the ``town-loop``
    route, ``data_synth.route.TOWN_ROUTES`` holds the others); the town itself
    does not depend on it.

    Returns
    -------
    world : World
    route : Route       road centre line of the route (ego drives at +lane_width/2)
    slots : list[Slot]  parking slots along every street
    """
    m = cfg.margin_blocks
    n_nodes = 4 + 2 * m
    xs = np.r_[0.0, np.cumsum(rng.uniform(cfg.block_min, cfg.block_max, n_nodes - 1))]
    ys = np.r_[0.0, np.cumsum(rng.uniform(cfg.block_min, cfg.block_max, n_nodes - 1))]
    hw, sw = cfg.road_half_width, cfg.sidewalk_width
    outer = 32.0  # depth of the backdrop ring beyond the outermost streets
    lines_x = np.r_[xs[0] - hw - outer, xs, xs[-1] + hw + outer]
    lines_y = np.r_[ys[0] - hw - outer, ys, ys[-1] + hw + outer]
    real_x = np.r_[False, np.ones(len(xs), bool), False]
    real_y = np.r_[False, np.ones(len(ys), bool), False]

    # Ground raster.
    res = 0.1
    x0, y0 = lines_x[0] - 20, lines_y[0] - 20
    W = int(np.ceil((lines_x[-1] + 20 - x0) / res))
    H = int(np.ceil((lines_y[-1] + 20 - y0) / res))
    code = np.full((H, W), G_TERRAIN, np.uint8)

    def ix(x):
        return int(np.clip(round((x - x0) / res), 0, W))

    def iy(y):
        return int(np.clip(round((y - y0) / res), 0, H))

    xa, xb, ya, yb = xs[0] - hw, xs[-1] + hw, ys[0] - hw, ys[-1] + hw
    pw = cfg.parking_width
    # The road's cross-section per street (``lane_narrowing``, ``parking_sides``), from its own stream, so a town
    # without them is drawn exactly as before: lanes of each street (along y at xs[i], along x at ys[j]), and per
    # side of each street segment between two crossings whether it has a parking lane.
    lane_x, lane_y, park_x, park_y = _cross_sections(cfg, seed, len(xs), len(ys))
    cross = cfg.lane_narrowing > 0 or cfg.parking_sides < 1
    for i, x in enumerate(xs):   # streets along y
        code[iy(ya):iy(yb), ix(x - hw):ix(x + hw)] = G_PARKING
        code[iy(ya):iy(yb), ix(x - lane_x[i]):ix(x + lane_x[i])] = G_ROAD
    for j, y in enumerate(ys):   # streets along x
        code[iy(y - hw):iy(y + hw), ix(xa):ix(xb)] = G_PARKING
        code[iy(y - lane_y[j]):iy(y + lane_y[j]), ix(xa):ix(xb)] = G_ROAD
    for x in xs:   # intersections are plain road
        for y in ys:
            code[iy(y - hw):iy(y + hw), ix(x - hw):ix(x + hw)] = G_ROAD
    # Markings: dashed centre line, solid lane edges, zebra crossings.
    dash = 3.0
    for i, x in enumerate(xs):
        lwi = lane_x[i]
        for j in range(len(ys) - 1):
            a, b = ys[j] + hw + 1.0, ys[j + 1] - hw - 1.0
            for y in np.arange(a, b - dash, 2.5 * dash):
                code[iy(y):iy(y + dash), ix(x - 0.075):ix(x + 0.075)] = G_MARKING
            for e in (x - lwi, x + lwi):
                code[iy(a):iy(b), ix(e - 0.06):ix(e + 0.06)] = G_MARKING
            for e in (a - 1.0, b + 1.0 - 3.0):
                if rng.random() < 0.5:
                    for k in np.arange(x - lwi + 0.3, x + lwi - 0.3, 1.0):
                        code[iy(e):iy(e + 3.0), ix(k):ix(k + 0.5)] = G_MARKING
    for j, y in enumerate(ys):
        lwj = lane_y[j]
        for i in range(len(xs) - 1):
            a, b = xs[i] + hw + 1.0, xs[i + 1] - hw - 1.0
            for x in np.arange(a, b - dash, 2.5 * dash):
                code[iy(y - 0.075):iy(y + 0.075), ix(x):ix(x + dash)] = G_MARKING
            for e in (y - lwj, y + lwj):
                code[iy(e - 0.06):iy(e + 0.06), ix(a):ix(b)] = G_MARKING
            for e in (a - 1.0, b + 1.0 - 3.0):
                if rng.random() < 0.5:
                    for k in np.arange(y - lwj + 0.3, y + lwj - 0.3, 1.0):
                        code[iy(k):iy(k + 0.5), ix(e):ix(e + 3.0)] = G_MARKING

    pb = PrimBuilder()
    mats = Materials()
    m_ground = mats.add(MAT_GROUND, (0.4, 0.4, 0.38), refl=0.3)
    m_pole = mats.add(MAT_METAL, (0.30, 0.31, 0.32), refl=0.35)
    m_lamp = mats.add(MAT_METAL, (0.15, 0.15, 0.16), refl=0.3, params=[1.0])  # lamp head (emissive at night)
    m_sign = [mats.add(MAT_SIGN, c, refl=0.9, params=[k]) for k, c in enumerate(
        [(0.6, 0.05, 0.04), (0.04, 0.12, 0.5), (0.7, 0.6, 0.05), (0.7, 0.7, 0.7)])]
    m_hedge = mats.add(MAT_FOLIAGE, (0.05, 0.16, 0.04), refl=0.45, params=[1.0], seed=int(rng.integers(1 << 30)))
    lamps = []
    slots: list[Slot] = []
    # Street-to-street variety (sidewalk widths, parking bays): its own stream, so a town without it
    # (the fields at 0) is drawn exactly as before
    vary = np.random.default_rng([int(seed), 29])

    # Blocks.
    for bi in range(len(lines_x) - 1):
        for bj in range(len(lines_y) - 1):
            ax0, ax1 = lines_x[bi], lines_x[bi + 1]
            by0, by1 = lines_y[bj], lines_y[bj + 1]
            road = [real_x[bi], real_x[bi + 1], real_y[bj], real_y[bj + 1]]  # W, E, S, N sides
            # Plinth from kerb to kerb (each side's kerb where its street's lanes and parking lane end).
            kerb = _block_kerbs(bi, bj, lane_x, lane_y, park_x, park_y, pw) if cross else (hw, hw, hw, hw)
            px0 = ax0 + kerb[0] if road[0] else ax0
            px1 = ax1 - kerb[1] if road[1] else ax1
            py0 = by0 + kerb[2] if road[2] else by0
            py1 = by1 - kerb[3] if road[3] else by1
            # the lots stay where the full-width road puts them: a narrower road leaves a wider sidewalk
            qx0, qx1 = (ax0 + hw if road[0] else ax0), (ax1 - hw if road[1] else ax1)
            qy0, qy1 = (by0 + hw if road[2] else by0), (by1 - hw if road[3] else by1)
            pb.box(((px0 + px1) / 2, (py0 + py1) / 2, PLINTH / 2), ((px1 - px0) / 2, (py1 - py0) / 2, PLINTH / 2),
                   label=LABELS["sidewalk"], material=m_ground)
            # Lot inside the sidewalks (each block side its own width when ``sidewalk_spread`` > 0).
            sws = _sidewalks(vary, sw, cfg.sidewalk_spread)
            lx0 = qx0 + (sws[0] if road[0] else 0)
            lx1 = qx1 - (sws[1] if road[1] else 0)
            ly0 = qy0 + (sws[2] if road[2] else 0)
            ly1 = qy1 - (sws[3] if road[3] else 0)
            paved = rng.random() < 0.35
            code[iy(py0):iy(py1), ix(px0):ix(px1)] = G_SIDEWALK
            if not paved:
                code[iy(ly0):iy(ly1), ix(lx0):ix(lx1)] = G_TERRAIN
            park = rng.random() < cfg.park_share and all(road)
            if park:
                _park(pb, mats, rng, lx0, lx1, ly0, ly1, m_hedge, cfg.tree_trunk_scale)
            else:
                _buildings(pb, mats, rng, cfg, lx0, lx1, ly0, ly1, road, m_hedge)
                if cfg.lot_trees > 0:   # back gardens: trees and shrubs inside the lot, seen through the gaps
                    n = int(rng.poisson(cfg.lot_trees * (lx1 - lx0) * (ly1 - ly0) / 1000))
                    for _ in range(n):
                        add_tree(pb, mats, rng, rng.uniform(lx0 + 6, lx1 - 6), rng.uniform(ly0 + 6, ly1 - 6),
                                 scale=rng.uniform(0.6, 1.3), trunk_scale=cfg.tree_trunk_scale)
            # Street furniture along the road-facing sides.
            _furniture(pb, mats, rng, cfg, (px0, px1, py0, py1), road, m_pole, m_lamp, lamps)

    # Signs at intersections.
    for x in xs:
        for y in ys:
            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                if rng.random() < 0.35:
                    px, py = x + sx * (hw + 0.6), y + sy * (hw + 0.6)
                    h = rng.uniform(2.3, 2.9)
                    pb.cylinder(px, py, PLINTH, h, 0.04, label=LABELS["pole"], material=m_pole)
                    yaw = rng.choice([0.0, np.pi / 2])
                    pb.box((px, py, h + 0.25), (0.03, 0.32, 0.32) if yaw == 0 else (0.32, 0.03, 0.32),
                           label=LABELS["traffic-sign"], material=m_sign[int(rng.integers(len(m_sign)))])

    # Parking slots along every street (both sides), away from intersections.
    off = hw - pw / 2
    jitter, lateral = cfg.bay_jitter, cfg.bay_offset
    if cross:   # each street side between two crossings with or without a parking lane, at its street's lanes
        for i, x in enumerate(xs):
            for j in range(len(ys) - 1):
                for sgn, yaw in ((1, np.pi / 2), (-1, -np.pi / 2)):
                    if park_x[i, j, int(sgn > 0)]:
                        o = lane_x[i] + pw / 2
                        for y in _bays(vary, ys[j] + hw + 8, ys[j + 1] - hw - 8, jitter):
                            slots.append(Slot(x + sgn * (o + vary.uniform(-lateral, lateral)), y, yaw))
        for j, y in enumerate(ys):
            for i in range(len(xs) - 1):
                for sgn, yaw in ((-1, 0.0), (1, np.pi)):
                    if park_y[j, i, int(sgn > 0)]:
                        o = lane_y[j] + pw / 2
                        for x in _bays(vary, xs[i] + hw + 8, xs[i + 1] - hw - 8, jitter):
                            slots.append(Slot(x, y + sgn * (o + vary.uniform(-lateral, lateral)), yaw))
    elif jitter == 0 and lateral == 0:   # the same 6.5 m grid on both sides of every street
        for x in xs:
            for j in range(len(ys) - 1):
                for y in np.arange(ys[j] + hw + 8, ys[j + 1] - hw - 8, BAY_PITCH):
                    slots.append(Slot(x + off, y, np.pi / 2))
                    slots.append(Slot(x - off, y, -np.pi / 2))
        for y in ys:
            for i in range(len(xs) - 1):
                for x in np.arange(xs[i] + hw + 8, xs[i + 1] - hw - 8, BAY_PITCH):
                    slots.append(Slot(x, y - off, 0.0))
                    slots.append(Slot(x, y + off, np.pi))
    else:   # each side of each street its own bays: pitch 6.5 m +- jitter, each car +- lateral off the lane's centre
        for x in xs:
            for j in range(len(ys) - 1):
                for sgn, yaw in ((1, np.pi / 2), (-1, -np.pi / 2)):
                    for y in _bays(vary, ys[j] + hw + 8, ys[j + 1] - hw - 8, jitter):
                        slots.append(Slot(x + sgn * (off + vary.uniform(-lateral, lateral)), y, yaw))
        for y in ys:
            for i in range(len(xs) - 1):
                for sgn, yaw in ((-1, 0.0), (1, np.pi)):
                    for x in _bays(vary, xs[i] + hw + 8, xs[i + 1] - hw - 8, jitter):
                        slots.append(Slot(x, y + sgn * (off + vary.uniform(-lateral, lateral)), yaw))

    route = Route.from_nodes(np.array([(xs[i + m], ys[j + m]) for i, j in nodes]), radius=10.0)
    ground = GroundMap(code=code, x0=x0, y0=y0, res=res, seed=seed)
    world = World(prims=pb.build(), materials=mats.arrays(), ground=ground, lamps=np.asarray(lamps).reshape(-1, 3),
                  info={"xs": xs.tolist(), "ys": ys.tolist(), "road_half_width": hw, "materials": mats,
                        "lane_offset": cfg.lane_width / 2})
    if cross:   # each street's lane width and, per segment side, whether it has a parking lane (tests, diagnosis)
        world.info["lanes"] = {"x": lane_x.tolist(), "y": lane_y.tolist()}
        world.info["parking"] = {"x": park_x.tolist(), "y": park_y.tolist()}
    if cfg.ground_relief > 0:   # uneven ground (LiDAR): world-fixed bumps, seeded apart from the rest of the town
        world.info["ground_relief"] = (cfg.ground_relief, cfg.ground_relief_scale, int(seed) * 7919 + 17)
    return world, route, slots


#: Distance (m) between the centres of two neighbouring parking bays (a car is 3.9-4.8 m long, a van 4.9-5.9 m).
BAY_PITCH = 6.5


def _cross_sections(cfg: WorldConfig, seed: int, nx: int, ny: int):
    """Per street its lane width, and per side of each of its segments whether it has a parking lane.

    Returns ``lane_x`` ``(nx,)`` (the streets along y, at ``xs``), ``lane_y`` ``(ny,)``, ``park_x``
    ``(nx, ny - 1, 2)`` (street ``i``, segment ``j`` between crossings ``j`` and ``j + 1``, side 0 towards
    -x, 1 towards +x) and ``park_y`` ``(ny, nx - 1, 2)``. With ``lane_narrowing`` 0 and ``parking_sides`` 1
    (the defaults) every lane is ``lane_width`` and every side parks, and nothing is drawn.
    """
    lw = cfg.lane_width
    if cfg.lane_narrowing <= 0 and cfg.parking_sides >= 1:
        return (np.full(nx, lw), np.full(ny, lw), np.ones((nx, max(ny - 1, 0), 2), bool),
                np.ones((ny, max(nx - 1, 0), 2), bool))
    rng = np.random.default_rng([int(seed), 29, 1])
    lane_x = lw - rng.uniform(0, cfg.lane_narrowing, nx)
    lane_y = lw - rng.uniform(0, cfg.lane_narrowing, ny)
    park_x = rng.random((nx, max(ny - 1, 0), 2)) < cfg.parking_sides
    park_y = rng.random((ny, max(nx - 1, 0), 2)) < cfg.parking_sides
    return lane_x, lane_y, park_x, park_y


def _block_kerbs(bi: int, bj: int, lane_x, lane_y, park_x, park_y, pw: float) -> tuple[float, float, float, float]:
    """Distance (m) from each street's centre line to the kerb of block ``(bi, bj)``'s W, E, S and N sides.

    A side faces one street segment: its lanes, plus ``pw`` when that side of the segment has a parking
    lane. Blocks of the outer ring face no real segment along their long side (the full parking lane).
    """

    def side(lanes, park, street, seg, s):
        if not 0 <= street < len(lanes):
            return 0.0   # no street on this side (the flag ``road`` says so too)
        has = park[street, seg, s] if 0 <= seg < park.shape[1] else True
        return float(lanes[street] + (pw if has else 0.0))

    return (side(lane_x, park_x, bi - 1, bj - 1, 1), side(lane_x, park_x, bi, bj - 1, 0),
            side(lane_y, park_y, bj - 1, bi - 1, 1), side(lane_y, park_y, bj, bi - 1, 0))


def _sidewalks(rng: np.random.Generator, width: float, spread: float) -> np.ndarray:
    """Sidewalk widths (m) of a block's W, E, S and N sides: ``width``, or ``width * U(1 - spread, 1 + spread)``."""
    if spread <= 0:
        return np.full(4, float(width))
    return width * rng.uniform(1 - spread, 1 + spread, 4)


def _bays(rng: np.random.Generator, start: float, stop: float, jitter: float) -> np.ndarray:
    """Bay centres from ``start`` to below ``stop``: the first one pitch-jittered past ``start``, then one every
    :data:`BAY_PITCH` +- ``jitter`` m (a random walk: no fixed period along the street)."""
    n = int(max(stop - start, 0) / (BAY_PITCH - jitter)) + 2
    pos = start + rng.uniform(0, jitter) + np.r_[0.0, np.cumsum(BAY_PITCH + rng.uniform(-jitter, jitter, n))]
    return pos[pos < stop]


def _buildings(pb, mats, rng, cfg, lx0, lx1, ly0, ly1, road, m_hedge):
    """Buildings along the four lot sides, deepest first on S/N so corners do not overlap."""
    style_h = rng.uniform(cfg.building_height_min, cfg.building_height_max)
    lot_w, lot_h = lx1 - lx0, ly1 - ly0
    dmax = min(18.0, 0.45 * lot_w, 0.45 * lot_h)
    if dmax < 5:
        return
    depth_sn = rng.uniform(7.0, dmax, 2)
    for side in range(4):  # 0 S, 1 N, 2 W, 3 E
        if side < 2:
            a0, a1 = lx0, lx1
        else:
            a0, a1 = ly0 + depth_sn[0] + 0.5, ly1 - depth_sn[1] - 0.5
        a = a0
        while a < a1 - 5:
            if rng.random() < cfg.gap_share:  # gap (driveway, alley)
                a += rng.uniform(2, cfg.gap_max)
                continue
            w = min(rng.uniform(cfg.building_width_min, cfg.building_width_max), a1 - a)
            if w < 5:
                break
            depth = depth_sn[side] if side < 2 else rng.uniform(7.0, dmax)
            setback = rng.uniform(0, cfg.setback_max) if rng.random() < cfg.setback_share else 0.0
            spread = cfg.height_spread
            h = float(np.clip(style_h * rng.uniform(1 - spread, 1 + spread), cfg.building_height_min,
                              cfg.building_height_max))
            mat = add_facade_material(mats, rng, h)
            # Footprint rectangle (world axis-aligned).
            if side == 0:
                rect = (a, a + w, ly0 + setback, ly0 + setback + depth)
            elif side == 1:
                rect = (a, a + w, ly1 - setback - depth, ly1 - setback)
            elif side == 2:
                rect = (lx0 + setback, lx0 + setback + depth, a, a + w)
            else:
                rect = (lx1 - setback - depth, lx1 - setback, a, a + w)
            x0, x1, y0, y1 = rect
            pb.box(((x0 + x1) / 2, (y0 + y1) / 2, h / 2), ((x1 - x0) / 2, (y1 - y0) / 2, h / 2),
                   label=LABELS["building"], material=mat)
            if rng.random() < 0.3:  # a second volume: tower or wing set back from the street
                hh = h * rng.uniform(1.2, 1.8)
                shrink = rng.uniform(0.5, 0.8)
                cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
                hx, hy = (x1 - x0) / 2 * shrink, (y1 - y0) / 2 * shrink
                shift = [(0, 1), (0, -1), (1, 0), (-1, 0)][side]
                cx += shift[0] * ((x1 - x0) / 2 - hx)
                cy += shift[1] * ((y1 - y0) / 2 - hy)
                pb.box((cx, cy, hh / 2), (hx, hy, hh / 2), label=LABELS["building"],
                       material=add_facade_material(mats, rng, hh))
            front = _street_face(side, rect, lx0, lx1, ly0, ly1)
            if cfg.facade_relief > 0 and rng.random() < cfg.facade_relief:
                _relief(pb, mats, rng, front, h, mat)
            if cfg.garden_shrubs > 0 and setback > 1.5:
                _shrubs(pb, mats, rng, front, setback, cfg.garden_shrubs)
            if cfg.fence_share > 0 and setback > 0.8 and rng.random() < cfg.fence_share:
                _fence(pb, mats, rng, front)
            if setback > 1.4 and rng.random() < 0.5:  # hedge in the front garden
                hh = rng.uniform(0.8, 1.4)
                if side == 0:
                    pb.box(((x0 + x1) / 2, ly0 + 0.4, PLINTH + hh / 2), (w / 2, 0.3, hh / 2), label=70, material=m_hedge)
                elif side == 1:
                    pb.box(((x0 + x1) / 2, ly1 - 0.4, PLINTH + hh / 2), (w / 2, 0.3, hh / 2), label=70, material=m_hedge)
                elif side == 2:
                    pb.box((lx0 + 0.4, (y0 + y1) / 2, PLINTH + hh / 2), (0.3, w / 2, hh / 2), label=70, material=m_hedge)
                else:
                    pb.box((lx1 - 0.4, (y0 + y1) / 2, PLINTH + hh / 2), (0.3, w / 2, hh / 2), label=70, material=m_hedge)
            a += w


def _street_face(side, rect, lx0, lx1, ly0, ly1):
    """The street face of a footprint: (start xy, end xy, outward normal, lot-front coordinate)."""
    x0, x1, y0, y1 = rect
    if side == 0:
        return (x0, y0), (x1, y0), (0.0, -1.0), ly0
    if side == 1:
        return (x0, y1), (x1, y1), (0.0, 1.0), ly1
    if side == 2:
        return (x0, y0), (x0, y1), (-1.0, 0.0), lx0
    return (x1, y0), (x1, y1), (1.0, 0.0), lx1


def _relief(pb, mats, rng, front, h, mat):
    """Balconies or bay windows on a street face: boxes standing out 0.5-1.3 m, floor after floor."""
    (ax, ay), (bx, by), (nx, ny), _ = front
    length = np.hypot(bx - ax, by - ay)
    if length < 4 or h < 6:
        return
    ux, uy = (bx - ax) / length, (by - ay) / length
    depth = rng.uniform(0.5, 1.3)
    width = rng.uniform(1.8, 4.0)
    pitch = width + rng.uniform(1.0, 4.0)
    floor = rng.uniform(2.8, 3.4)
    bay = rng.random() < 0.4          # bay windows run the full height, balconies are slabs
    m = mat if bay else mats.add(MAT_METAL, np.clip(rng.uniform(0.15, 0.6, 3), 0, 1), refl=0.35)
    for s in np.arange(rng.uniform(0.5, pitch), length - width / 2, pitch):
        cx, cy = ax + ux * s + nx * depth / 2, ay + uy * s + ny * depth / 2
        hx, hy = (abs(ux) * width / 2 + abs(nx) * depth / 2, abs(uy) * width / 2 + abs(ny) * depth / 2)
        if bay:
            pb.box((cx, cy, (3.0 + h - 1.0) / 2), (hx, hy, (h - 4.0) / 2), label=LABELS["building"], material=m)
        else:
            for z in np.arange(3.2, h - 1.5, floor):
                pb.box((cx, cy, z + 0.5), (hx, hy, 0.55), label=LABELS["building"], material=m)


def _shrubs(pb, mats, rng, front, setback, per10):
    """Irregular shrubs in a front garden (small foliage spheres on the plinth)."""
    (ax, ay), (bx, by), (nx, ny), _ = front
    length = np.hypot(bx - ax, by - ay)
    ux, uy = (bx - ax) / length, (by - ay) / length
    crown = mats.add(MAT_FOLIAGE, np.array([0.08, 0.22, 0.05]) * rng.uniform(0.7, 1.3, 3), refl=0.45,
                     params=[0.0, 1.0], seed=int(rng.integers(1 << 30)))
    for _ in range(int(rng.poisson(per10 * length / 10))):
        r = rng.uniform(0.4, min(1.8, setback / 2))
        s, d = rng.uniform(0, length), rng.uniform(r, setback - 0.2)
        x, y = ax + ux * s + nx * d, ay + uy * s + ny * d
        # a loose cluster of small spheres: rays pass between them, as through real foliage
        for _ in range(4):
            rr = r * rng.uniform(0.3, 0.55)
            ox, oy, oz = rng.uniform(-r, r, 3) * (1.0, 1.0, 0.5)
            pb.sphere((x + ox, y + oy, PLINTH + r * 0.8 + oz), rr, label=LABELS["vegetation"], material=crown)


def _fence(pb, mats, rng, front):
    """A fence (thin, 1-1.8 m) or a low wall (thick, 0.5-1 m) along the lot front."""
    (ax, ay), (bx, by), (nx, ny), lot = front
    wall = rng.random() < 0.4
    hh = rng.uniform(0.5, 1.0) if wall else rng.uniform(1.0, 1.8)
    th = rng.uniform(0.2, 0.4) if wall else 0.04
    m = mats.add(MAT_METAL if not wall else MAT_PLAIN, np.clip(rng.uniform(0.15, 0.6, 3), 0, 1), refl=0.4)
    if nx == 0:   # face along x, the lot front at y = lot
        pb.box(((ax + bx) / 2, lot - ny * 0.3, PLINTH + hh / 2), (abs(bx - ax) / 2, th / 2, hh / 2),
               label=LABELS["fence"], material=m)
    else:
        pb.box((lot - nx * 0.3, (ay + by) / 2, PLINTH + hh / 2), (th / 2, abs(by - ay) / 2, hh / 2),
               label=LABELS["fence"], material=m)


def add_tree(pb, mats, rng, x, y, z0=PLINTH, scale=1.0, trunk_scale=1.0, porous=False):
    """A trunk cylinder with an irregular crown of three overlapping spheres (``trunk_scale`` lowers the crown)."""
    h = rng.uniform(2.2, 3.6) * scale * trunk_scale
    r = rng.uniform(1.6, 3.0) * scale
    bark = mats.add(MAT_BARK, (0.18, 0.13, 0.09), refl=0.4, seed=int(rng.integers(1 << 30)))
    crown = mats.add(MAT_FOLIAGE, np.array([0.10, 0.26, 0.06]) * rng.uniform(0.7, 1.3, 3), refl=0.45,
                     params=[0.0, r], seed=int(rng.integers(1 << 30)))
    pb.cylinder(x, y, z0, z0 + h + 0.6 * r, rng.uniform(0.12, 0.25) * scale, label=LABELS["trunk"], material=bark)
    cz = z0 + h + 0.8 * r
    if porous:   # a loose crown of small spheres that rays can pass between
        for _ in range(9):
            o = rng.uniform(-0.8 * r, 0.8 * r, 3) * (1.0, 1.0, 0.7)
            pb.sphere((x + o[0], y + o[1], cz + o[2]), r * rng.uniform(0.25, 0.45), label=LABELS["vegetation"],
                      material=crown)
        return
    pb.sphere((x, y, cz), r, label=LABELS["vegetation"], material=crown)
    for _ in range(2):
        a = rng.uniform(0, 2 * np.pi)
        rr = r * rng.uniform(0.5, 0.75)
        d = r * rng.uniform(0.45, 0.7)
        pb.sphere((x + d * np.cos(a), y + d * np.sin(a), cz + r * rng.uniform(-0.3, 0.35)), rr,
                  label=LABELS["vegetation"], material=crown)


def _park(pb, mats, rng, lx0, lx1, ly0, ly1, m_hedge, trunk_scale=1.0):
    n = int((lx1 - lx0) * (ly1 - ly0) / 120)
    for _ in range(n):
        add_tree(pb, mats, rng, rng.uniform(lx0 + 2, lx1 - 2), rng.uniform(ly0 + 2, ly1 - 2), scale=rng.uniform(0.9, 1.5),
                 trunk_scale=trunk_scale)
    for _ in range(int(rng.integers(1, 4))):
        x, y = rng.uniform(lx0 + 5, lx1 - 5), rng.uniform(ly0 + 5, ly1 - 5)
        ln = rng.uniform(4, 12)
        if rng.random() < 0.5:
            pb.box((x, y, PLINTH + 0.5), (ln / 2, 0.4, 0.5), label=70, material=m_hedge)
        else:
            pb.box((x, y, PLINTH + 0.5), (0.4, ln / 2, 0.5), label=70, material=m_hedge)


def _furniture(pb, mats, rng, cfg, plinth, road, m_pole, m_lamp, lamps):
    """Lamps and trees along the road-facing sides of one block."""
    px0, px1, py0, py1 = plinth
    sides = []  # (start xy, end xy, inward normal)
    if road[2]:
        sides.append(((px0, py0), (px1, py0), (0, 1)))
    if road[3]:
        sides.append(((px1, py1), (px0, py1), (0, -1)))
    if road[0]:
        sides.append(((px0, py1), (px0, py0), (1, 0)))
    if road[1]:
        sides.append(((px1, py0), (px1, py1), (-1, 0)))
    for (sx, sy), (ex, ey), (nx, ny) in sides:
        length = np.hypot(ex - sx, ey - sy)
        ux, uy = (ex - sx) / length, (ey - sy) / length
        # Lamps near the kerb.
        phase = rng.uniform(0, cfg.lamp_spacing)
        for s in np.arange(4 + phase % cfg.lamp_spacing, length - 4, cfg.lamp_spacing):
            x, y = sx + ux * s + nx * 0.5, sy + uy * s + ny * 0.5
            h = rng.uniform(6.5, 8.0)
            pb.cylinder(x, y, PLINTH, h, 0.11, label=LABELS["pole"], material=m_pole)
            hx, hy = x - nx * 0.9, y - ny * 0.9
            pb.box((hx, hy, h - 0.1), (0.5 if nx else 0.22, 0.5 if ny else 0.22, 0.1), label=LABELS["pole"],
                   material=m_lamp)
            lamps.append((hx, hy, h - 0.25))
        # Extra kerb-side poles (bollards, sign and utility posts).
        if cfg.pole_spacing > 0:
            for s in np.cumsum(rng.exponential(cfg.pole_spacing, int(length / cfg.pole_spacing) + 3)):
                if s > length - 2:
                    break
                x, y = sx + ux * s + nx * 0.35, sy + uy * s + ny * 0.35
                tall = rng.random() < 0.35
                h = rng.uniform(3.0, 9.0) if tall else rng.uniform(0.8, 1.2)
                pb.cylinder(x, y, PLINTH, PLINTH + h, 0.12 if tall else 0.07, label=LABELS["pole"], material=m_pole)
        # Street trees on some streets.
        if rng.random() < cfg.street_tree_share:
            sp = cfg.tree_spacing
            for s in np.arange(rng.uniform(3, sp), length - 3, sp):
                s2 = s + rng.uniform(-1.5, 1.5)
                x, y = sx + ux * s2 + nx * 1.6, sy + uy * s2 + ny * 1.6
                add_tree(pb, mats, rng, x, y, trunk_scale=cfg.tree_trunk_scale, porous=cfg.porous_foliage)
        # A few traffic signs along the street.
        if rng.random() < 0.3:
            s = rng.uniform(10, max(11, length - 10))
            x, y = sx + ux * s + nx * 0.4, sy + uy * s + ny * 0.4
            pb.cylinder(x, y, PLINTH, 2.6, 0.04, label=LABELS["pole"], material=m_pole)
            half = (0.03, 0.3, 0.3) if nx else (0.3, 0.03, 0.3)
            pb.box((x, y, 2.85), half, label=LABELS["traffic-sign"],
                   material=mats.add(MAT_SIGN, (0.05, 0.15, 0.55), refl=0.9, params=[rng.integers(4)]))
