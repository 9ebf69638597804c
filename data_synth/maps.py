"""Map layers of a world for plotting (plain arrays: ground raster, building footprints, trees)."""

from __future__ import annotations

import numpy as np

from data_synth.scene import BOX, LABELS, SPHERE, World


def town_map(world: World, step: int = 5) -> dict:
    """Layers of ``world`` for a map.

    Returns
    -------
    dict with
        ``ground`` (H, W) uint8 ground codes, every ``step``-th cell (row = y);
        ``extent`` (x0, x1, y0, y1) of that raster in metres;
        ``buildings`` (B, 4, 2) footprint corners of the building boxes;
        ``trees`` (T, 3) x, y, crown radius.
    """
    g = world.ground
    code = g.code[::step, ::step]
    h, w = g.code.shape
    extent = (g.x0, g.x0 + w * g.res, g.y0, g.y0 + h * g.res)
    p = world.prims
    b = (p.kind == BOX) & (p.label == LABELS["building"])
    c, s = np.cos(p.yaw[b]), np.sin(p.yaw[b])
    hx, hy = p.half[b, 0], p.half[b, 1]
    corners = []
    for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        corners.append(np.c_[p.center[b, 0] + c * sx * hx - s * sy * hy, p.center[b, 1] + s * sx * hx + c * sy * hy])
    t = (p.kind == SPHERE) & (p.label == LABELS["vegetation"])
    return {"ground": code, "extent": extent, "buildings": np.stack(corners, 1) if corners else np.zeros((0, 4, 2)),
            "trees": np.c_[p.center[t, :2], p.half[t, 0]]}
