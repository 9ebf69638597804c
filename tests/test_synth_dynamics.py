"""data_synth's street knobs: beam layout, foliage porosity, derived frame rate, traffic kinds, parked churn."""

from __future__ import annotations

import numpy as np
import pytest

from data_synth import presets
from data_synth.agents import BUS, PERSON, TRUCK, make_agents, parked_cars
from data_synth.build import code_version, config_hash, plan
from data_synth.config import LidarConfig, TrafficConfig
from data_synth.raycast import ray_noise
from data_synth.scene import Materials
from data_synth.sensors import beam_elevations
from data_synth.town import Slot


def test_hdl64e_beams_two_blocks():
    e = beam_elevations(LidarConfig(beam_layout="hdl64e"))
    assert len(e) == 64 and e[0] == pytest.approx(2.0) and e[-1] == pytest.approx(-24.9)
    up, low = np.diff(e[:32]), np.diff(e[32:])
    assert np.allclose(up, up[0]) and np.allclose(low, low[0]) and abs(up[0]) < abs(low[0])
    assert np.allclose(beam_elevations(LidarConfig()), np.linspace(2.0, -24.9, 64))
    with pytest.raises(ValueError, match="beam_layout"):
        presets.get("town-loop", **{"lidar.beam_layout": "vlp16"})


def test_ray_noise_is_fixed_and_uniform():
    r, c = np.meshgrid(np.arange(64), np.arange(400), indexing="ij")
    a, b = ray_noise(r, c, 7), ray_noise(r, c, 7)
    assert np.array_equal(a, b) and 0 <= a.min() and a.max() < 1
    assert abs((a < 0.5).mean() - 0.5) < 0.02 and not np.array_equal(a, ray_noise(r, c, 8))


def test_ego_speed_sets_frame_rate_and_hash_holds_code():
    cfg = presets.get("kitti-like", step=4.0, ego_speed=8.0)
    assert cfg.rate == pytest.approx(2.0)
    assert presets.get("town-loop").rate == 10.0
    assert len(code_version()) == 16
    assert config_hash(cfg) != config_hash(presets.get("kitti-like", step=4.0, ego_speed=9.0))
    with pytest.raises(ValueError, match="ego_speed"):
        presets.get("kitti-like", ego_speed=-1.0)
    with pytest.raises(ValueError, match="traffic.parked_heavy"):
        presets.get("kitti-like", **{"traffic.parked_heavy": 2.0})


def test_traffic_adds_buses_trucks_and_crowds():
    cfg = presets.get("kitti-like", frames=40, step=4.0, dynamic_ratio=0.0)
    sp = plan(cfg)[0]
    kw = dict(lane_width=3.5, road_half_width=5.7, sidewalk_width=3.5)
    rng = np.random.default_rng
    plain = make_agents(sp.route, sp.track.t, sp.track.s, sp.track.xy, 1.0, rng(0), Materials(), **kw)
    same = make_agents(sp.route, sp.track.t, sp.track.s, sp.track.xy, 1.0, rng(0), Materials(), **kw,
                       traffic=TrafficConfig())
    assert np.array_equal(plain.kind, same.kind) and np.array_equal(plain.s0, same.s0)
    busy = make_agents(sp.route, sp.track.t, sp.track.s, sp.track.xy, 1.0, rng(0), Materials(), **kw,
                       traffic=TrafficConfig(heavy=2.0, crowds=2.0, crowd_size=6.0, clearance=7.0))
    assert np.isin(busy.kind, [BUS, TRUCK]).sum() > 0
    assert (busy.kind == PERSON).sum() > (plain.kind == PERSON).sum() + 10
    assert busy.keep_out == 7.0
    assert {257, 258} & set(np.unique(busy.part_label).tolist())


def test_frozen_churn_keeps_the_cars_and_drops_the_changes():
    t = np.arange(200) / 2.0
    xy = np.c_[np.r_[np.linspace(0, 300, 100), np.linspace(300, 0, 100)], np.zeros(200)]  # out and back
    slots = [Slot(float(x), 4.0, 0.0) for x in np.arange(10, 290, 6.5)]
    a, ev = parked_cars(slots, t, xy, np.random.default_rng(3), Materials(), 0.8, 0.6, first_instance=1)
    b, ev_b = parked_cars(slots, t, xy, np.random.default_rng(3), Materials(), 0.8, 0.6, first_instance=1,
                          churn=False)
    assert len(ev) > 5 and ev_b == []
    arrived = {e["instance"] for e in ev if e["event"] == "arrive"}
    assert set(np.unique(b.instance)) == set(np.unique(a.instance)) - arrived
    assert np.isinf(b.t_on).all() and np.isinf(b.t_off).all()


def test_clearance_from_the_body_keeps_a_long_bus_away_from_the_sensor():
    # one standing bus (10.5-12.5 m long) in the ego's lane, its centre 8 m ahead of the ego along the route
    cfg = presets.get("kitti-like", frames=40, step=4.0, dynamic_ratio=0.0)
    sp = plan(cfg)[0]
    kw = dict(lane_width=3.5, road_half_width=5.7, sidewalk_width=3.5)
    heavy = dict(cars=0.0, pedestrians=0.0, cyclists=0.0, heavy=50.0, clearance=6.0)
    for body in (False, True):
        a = make_agents(sp.route, sp.track.t, sp.track.s, sp.track.xy, 1.0, np.random.default_rng(0), Materials(),
                        **kw, traffic=TrafficConfig(**heavy, clearance_body=body))
        one, _ = a.select(np.arange(len(a)) == int(np.flatnonzero(a.kind == BUS)[0]))
        one.mode[:], one.offset[:], one.speed[:], one.s0[:] = 0, 1.75, 0.0, 60.0
        one.t_on[:], one.t_off[:] = -np.inf, np.inf
        ego, _, _ = sp.route.at(np.array([52.0]), 1.75)
        one.ego_t, one.ego_s, one.ego_xy = np.array([0.0, 1.0]), np.full(2, 52.0), np.repeat(ego.reshape(1, 2), 2, axis=0)
        xy, _, active = one.poses_at(np.array([0.0]))
        assert 7.5 < np.hypot(*(xy[0, 0] - ego.ravel())) <= 8.0 + 1e-9
        reach = one.reach()[0]
        assert 5.25 < reach < 6.4   # half its length, with its half width
        assert bool(active[0, 0]) is (not body)   # ~8 m > 6 m from the centre; 8 m - reach < 6 m from the body
    assert presets.get("kitti-like").traffic.clearance_body and not presets.get("high-dynamic").traffic.clearance_body
