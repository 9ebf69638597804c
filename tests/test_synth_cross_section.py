"""Each street's own road (issue 29): ``world.lane_narrowing`` and ``world.parking_sides``."""

import dataclasses
import hashlib

import numpy as np
import pytest

from data_synth import presets
from data_synth.config import WorldConfig
from data_synth.scene import G_MARKING, G_PARKING, G_ROAD, LABELS
from data_synth.town import build_town


def town(**kw):
    return build_town(WorldConfig(**kw), np.random.default_rng(5), 5)


def world_digest(world, slots) -> str:
    """SHA-256 (16 hex) of a town's ground raster, primitives and parking slots."""
    h = hashlib.sha256(world.ground.code.tobytes())
    for k in ("kind", "center", "half", "yaw", "label", "instance", "material"):
        h.update(np.ascontiguousarray(getattr(world.prims, k)).tobytes())
    h.update(np.array([(s.x, s.y, s.yaw) for s in slots]).tobytes())
    return h.hexdigest()[:16]


def test_bad_values_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="world.lane_narrowing"):
        dataclasses.replace(WorldConfig(), lane_narrowing=-0.1).validate()
    # lanes narrower than the ego needs (it drives lane_width / 2 from the centre line, 1.8 m wide)
    with pytest.raises(ValueError, match=r"world.lane_narrowing=1.0 makes lanes as narrow as 2.5 m"):
        dataclasses.replace(WorldConfig(), lane_narrowing=1.0).validate()
    with pytest.raises(ValueError, match="world.lane_narrowing"):
        dataclasses.replace(WorldConfig(), lane_narrowing=float("nan")).validate()
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="world.parking_sides"):
            dataclasses.replace(WorldConfig(), parking_sides=bad).validate()
    with pytest.raises(ValueError, match="lane_narrowing"):
        presets.get("kitti-loops", **{"world.lane_narrowing": 5.0})
    dataclasses.replace(WorldConfig(), lane_narrowing=0.85, parking_sides=0.0).validate()   # the limits themselves


def test_defaults_draw_every_town_as_before():
    # digests of the towns these presets drew before the two fields existed (seed 5): the same bytes
    before = {"town-loop": "b7c22b2950f75011", "kitti-like": "7fea4da6052fafab", "high-dynamic": "7fea4da6052fafab"}
    for name, digest in before.items():
        w = presets.get(name).world
        assert (w.lane_narrowing, w.parking_sides) == (0.0, 1.0), name
        world, _, slots = build_town(w, np.random.default_rng(5), 5)
        assert world_digest(world, slots) == digest, name
        assert "lanes" not in world.info
    # the regime presets narrow the lanes (2.75-3.50 m, RASt 06) and keep a parking lane on every side
    for name in ("kitti-loops", "high-dynamic-loops"):
        w = presets.get(name).world
        assert (w.lane_narrowing, w.parking_sides) == (0.75, 1.0), name


def _road_width(world, axis: str, k: int, at: float) -> float:
    """Width (m) of the road band (lanes and their painted edges) of street ``k`` (along y at xs[k] for ``"x"``)
    across the raster at ``at``."""
    g = world.ground
    c = world.info["xs" if axis == "x" else "ys"][k]
    if axis == "x":
        row = g.code[int(round((at - g.y0) / g.res))]
        j0 = int(round((c - g.x0) / g.res))
    else:
        row = g.code[:, int(round((at - g.x0) / g.res))]
        j0 = int(round((c - g.y0) / g.res))
    band = row[j0 - 100:j0 + 100]
    return float(((band == G_ROAD) | (band == G_MARKING)).sum() * g.res)


def test_lanes_differ_between_streets_and_the_kerbs_follow():
    plain, narrow = town(), town(lane_narrowing=0.75)
    lanes = narrow[0].info["lanes"]
    assert set(lanes) == {"x", "y"}
    all_lanes = np.r_[lanes["x"], lanes["y"]]
    assert all_lanes.min() >= 2.75 - 1e-9 and all_lanes.max() <= 3.5 + 1e-9 and all_lanes.std() > 0.1
    ys = narrow[0].info["ys"]
    mid = (ys[1] + ys[2]) / 2   # half way along a block: no crossing, no zebra
    widths = [_road_width(narrow[0], "x", k, mid) for k in range(len(lanes["x"]))]
    # the raster's road band is each street's two lanes (0.1 m cells, the edge lines 0.12 m), and the widths differ between streets
    assert np.allclose(widths, 2 * np.asarray(lanes["x"]), atol=0.25)
    assert max(widths) - min(widths) > 0.4
    assert np.allclose([_road_width(plain[0], "x", k, mid) for k in range(len(lanes["x"]))], 7.0, atol=0.25)
    # the parking lane (2.2 m) still lies between the lanes and the kerb on both sides
    g = narrow[0].ground
    row = g.code[int(round((mid - g.y0) / g.res))]
    x1 = narrow[0].info["xs"][1]
    j = int(round((x1 - g.x0) / g.res))
    assert abs((row[j - 100:j + 100] == G_PARKING).sum() * g.res - 4.4) < 0.3
    # parked cars stand in the middle of their street's parking lane: lane + 1.1 m from the centre line
    east = [s.x - x1 for s in narrow[2] if abs(s.yaw - np.pi / 2) < 1e-9 and abs(s.x - x1) < 8]
    assert east and np.allclose(east, lanes["x"][1] + 1.1)
    # the kerbs follow: every block's plinth (the sidewalk box) starts lane + 2.2 m from its street's centre line
    pr = narrow[0].prims
    side = pr.label == LABELS["sidewalk"]
    west_edges = pr.center[side, 0] - pr.half[side, 0]
    xs = narrow[0].info["xs"]
    seen = 0
    for e in west_edges:
        k = int(np.argmin(np.abs(e - np.asarray(xs))))
        if 0 < e - xs[k] < 8:
            assert abs(e - xs[k] - (lanes["x"][k] + 2.2)) < 1e-9
            seen += 1
    assert seen >= 10


def test_parking_sides_removes_parking_lanes_side_by_side():
    none, half = town(parking_sides=0.0), town(parking_sides=0.5)
    assert len(none[2]) == 0
    px = np.asarray(half[0].info["parking"]["x"])
    assert 0.2 < px.mean() < 0.8
    x1, ys = half[0].info["xs"][1], half[0].info["ys"]
    for j in range(len(ys) - 1):   # bays only on the sides that have a parking lane
        for s, sgn in ((0, -1), (1, 1)):
            n = sum(1 for sl in half[2] if sgn * (sl.x - x1) > 0 and abs(sl.x - x1) < 8 and ys[j] < sl.y < ys[j + 1])
            assert (n > 0) == bool(px[1, j, s]), (j, s)
    # without a parking lane the raster shows no parking band there (the sidewalk reaches the lane's edge)
    g = none[0].ground
    mid = (ys[1] + ys[2]) / 2
    row = g.code[int(round((mid - g.y0) / g.res))]
    j0 = int(round((x1 - g.x0) / g.res))
    assert not (row[j0 - 100:j0 + 100] == G_PARKING).any()
