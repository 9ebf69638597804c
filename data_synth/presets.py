"""Named presets: each is a frozen :class:`~data_synth.config.SynthConfig` with its own defaults.

>>> from data_synth import presets
>>> cfg = presets.get("town-loop", seed=3, frames=300, dynamic_ratio=0.2)
>>> cfg = presets.get("town-loop", **{"camera.width": 320, "camera.height": 96})

:data:`PRESETS` is a :class:`dynlcd._presets.Presets`, the one preset
mechanism of the project (book/conventions.md, "One configuration
mechanism"). Any field can be overridden, nested ones with a dotted name or a
dict (``camera={"width": 320}``). Unknown presets and fields raise the same
``ValueError`` as every other preset's.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from data_synth.config import (
    NESTED,
    Appearance,
    CameraConfig,
    LidarConfig,
    SynthConfig,
    TrafficConfig,
    WorldConfig,
)
from dynlcd._presets import Presets, replace_fields

#: Appearance conditions cycled through by ``multi-traversal``.
TRAVERSAL_CONDITIONS = (
    Appearance(hour=11.0, season="summer", weather="clear", name="summer-day"),
    Appearance(hour=23.0, season="summer", weather="clear", name="night"),
    Appearance(hour=12.5, season="winter", weather="snow", name="winter-snow"),
    Appearance(hour=9.0, season="autumn", weather="fog", name="autumn-fog"),
    Appearance(hour=16.5, season="spring", weather="rain", name="spring-rain"),
    Appearance(hour=18.8, season="summer", weather="overcast", name="dusk-overcast"),
)


def _town_loop() -> SynthConfig:
    return SynthConfig(preset="town-loop", route="town-loop")


def _kitti_trajectory() -> SynthConfig:
    return SynthConfig(preset="kitti-trajectory", route="kitti-trajectory")


def _multi_traversal() -> SynthConfig:
    n = 4
    return SynthConfig(preset="multi-traversal", route="multi-traversal", traversals=n,
                       conditions=list(TRAVERSAL_CONDITIONS[:n]))


def _corridor() -> SynthConfig:
    return SynthConfig(preset="corridor", route="corridor", step=0.5, dynamic_ratio=0.05, parked_share=0.0,
                       camera=CameraConfig(height_m=1.5), lidar=LidarConfig(height_m=1.2, min_range=0.5, max_range=40.0),
                       appearance=Appearance(hour=12.0, name="indoor"))


def _kitti_world() -> WorldConfig:
    """Streets calibrated on real KITTI scans (see ``dynlcd.experiments.calibration``)."""
    return WorldConfig(sidewalk_width=3.5, setback_share=0.85, setback_max=9.0, height_spread=0.6, gap_share=0.5,
                       street_tree_share=0.85, tree_spacing=9.0, tree_trunk_scale=0.6, facade_relief=0.5,
                       garden_shrubs=9.0, fence_share=0.7, pole_spacing=12.0)


def _kitti_lidar() -> LidarConfig:
    return LidarConfig(azimuth_resolution=0.18, beam_layout="hdl64e", foliage_porosity=0.5)


def _kitti_like() -> SynthConfig:
    """KITTI-like streets and traffic: few moving points (about 1 %), 6 m or more away; parked cars churn.

    The 6 m clearance is kept to the agents' bodies, not their centres
    (``clearance_body``): measured from the centre, a 12 m bus overtaking in
    the ego's lane was drawn 2 m from the sensor (20 % of a scan's points;
    real KITTI's labelled moving returns are 15-41 m away).
    """
    traffic = TrafficConfig(heavy=0.05, clearance=6.0, clearance_body=True, follow_gap_min=15.0, follow_gap_max=40.0,
                            parked_heavy=0.05)
    return SynthConfig(preset="kitti-like", route="town-loop", dynamic_ratio=0.01, parked_share=0.8,
                       parked_change=0.35, ego_speed=8.0, lidar=_kitti_lidar(), world=_kitti_world(),
                       traffic=traffic)


def _high_dynamic() -> SynthConfig:
    """The kitti-like streets with heavy traffic, crowds, buses and trucks, full parking lanes and strong churn.

    "High" in the paper's sense: the share of pedestrian / rider / car pixels
    (parked cars included) is what ``meta.json`` reports as
    ``paper_dynamic_pixel_share``.
    """
    traffic = TrafficConfig(cars=2.0, pedestrians=2.0, heavy=0.4, crowds=1.0, crowd_size=8.0, clearance=3.0,
                            parked_heavy=0.1)
    return SynthConfig(preset="high-dynamic", route="town-loop", dynamic_ratio=0.12, parked_share=0.95,
                       parked_change=0.5, ego_speed=8.0, lidar=_kitti_lidar(), world=_kitti_world(), traffic=traffic)


def _loops(cfg: SynthConfig, name: str) -> SynthConfig:
    """``cfg`` in the regime of the paper's benchmark (issue 29): KITTI's revisits and KITTI's uneven ground.

    The ``town-nested`` route revisits streets in the direction first driven (KITTI 00: 1 % of the
    loop queries revisit in reverse; the ``town-loop`` route about 75 %), frames about 1 m apart as
    KITTI's (its 10 Hz at street speed; ``step``), and the road has a world-fixed relief whose
    roughness matches the real scans' (``dynlcd.experiments.calibration.ground_roughness``): a flat
    road draws the LiDAR's rings at the same places in every scan, which made unrelated places
    agree geometrically (see ``dynlcd.experiments.baseline_diagnosis``).

    Streets differ from one another (a change made after the first ``regime-full`` measurement, issue 29):
    there, 82 of the 119 non-loop queries that verified a wrong place verified one 55-83 m away, a
    parallel street driven the same way, and RANSAC's model was the identity (translation under 4 m
    against the true 55-83 m): every street had the same cross-section and its parked cars stood on the
    same 6.5 m grid at the same kerb offset, so two streets registered onto each other (parked cars
    carried 16 % of those inliers, 6 % of the keypoints). Real streets do not repeat so: each block
    side has its own sidewalk width (``world.sidewalk_spread``: 2.1-4.9 m about the calibrated 3.5 m),
    and parked cars stand where their drivers left them (``world.bay_jitter``: bays 6.0-7.0 m apart,
    the longest van 5.9 m; ``world.bay_offset``: up to 0.25 m off the lane's centre), each side of a
    street on its own. Set from those lengths before the re-measurement; the bands it must meet are
    unchanged: every band of ``baseline_diagnosis.REGIME_BANDS`` and of ``calibration.BANDS``.

    Each street has its own road (a second change, after the second ``regime-full`` measurement, issue 29):
    there 72 of the 100 wrong verifications were still parallel streets registered at the identity, now on
    the road itself: re-checked on 10 of them, none reached 25 inliers without the road, parking lane and
    markings, or without sidewalk and terrain. What the first change left alike in every street was the
    road's cross-section, every lane 3.5 m wide, so the kerbs and lane edges at the same offsets from the
    ego in every street. German urban lanes are 2.75-3.50 m wide (RASt 06), the calibrated 3.5 m the widest:
    each street's lanes are now 3.5 - U(0, 0.75) m (``world.lane_narrowing``), both directions alike, the
    kerbs, lane edges and parking lanes with them; the lots stay where they were (the sidewalk takes up the
    difference), the ego and the moving cars keep driving 1.75 m from the centre line. Streets without a
    parking lane on some sides (``world.parking_sides``) were written too but are not enabled: with half the
    sides parking, the calibration's structure cells fell out of their band on the calibration test's town
    (seed 0, four scans: 1922 against at least 0.7 x the real 3030; 2303 with lanes narrowed alone), and no
    real share of such sides could be measured on the six unlabelled real scans.
    """
    world = dataclasses.replace(cfg.world, ground_relief=0.2, ground_relief_scale=3.0, sidewalk_spread=0.4,
                                bay_jitter=0.5, bay_offset=0.25, lane_narrowing=0.75)
    return dataclasses.replace(cfg, preset=name, route="town-nested", step=1.0, world=world)


def _kitti_loops() -> SynthConfig:
    """The ``kitti-like`` streets and traffic with KITTI's loops, frame spacing and road relief."""
    return _loops(_kitti_like(), "kitti-loops")


def _high_dynamic_loops() -> SynthConfig:
    """The ``high-dynamic`` traffic on the ``kitti-loops`` streets and route."""
    return _loops(_high_dynamic(), "high-dynamic-loops")


#: The named synthetic worlds (frozen configs; :func:`get` applies overrides and validates).
PRESETS: Presets[SynthConfig] = Presets("synthetic-world", {
    "town-loop": _town_loop(), "kitti-like": _kitti_like(), "high-dynamic": _high_dynamic(),
    "kitti-loops": _kitti_loops(), "high-dynamic-loops": _high_dynamic_loops(),
    "kitti-trajectory": _kitti_trajectory(), "multi-traversal": _multi_traversal(), "corridor": _corridor()})


def names() -> list[str]:
    """Names of the presets."""
    return list(PRESETS)


def get(name: str, **overrides: Any) -> SynthConfig:
    """The preset ``name`` with ``overrides`` applied, validated.

    Parameters
    ----------
    name : str
        One of :func:`names`.
    **overrides
        Fields of :class:`~data_synth.config.SynthConfig`; a nested one as
        ``"camera.width"`` or ``camera={"width": 320}``; ``conditions`` as
        ``Appearance`` objects or dicts.

    Raises
    ------
    ValueError
        Unknown preset or field, or an impossible value (the message names it).
    """
    cfg = PRESETS[name]
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        head, dot, sub = key.partition(".")
        if dot and head in NESTED:
            nested.setdefault(head, {})[sub] = value
        elif key in NESTED and isinstance(value, dict):
            nested.setdefault(key, {}).update(value)
        elif key == "conditions":
            top[key] = [v if isinstance(v, Appearance) else Appearance(**v) for v in value]
        else:
            top[key] = value  # an unknown key is named by replace_fields
    for head, subs in nested.items():
        top[head] = replace_fields(getattr(cfg, head), subs, f"{PRESETS.kind} {head}")
    cfg = replace_fields(cfg, top, PRESETS.kind)
    if cfg.route == "multi-traversal" and "conditions" not in overrides and len(cfg.conditions) != cfg.traversals:
        cfg = dataclasses.replace(cfg, conditions=[TRAVERSAL_CONDITIONS[i % len(TRAVERSAL_CONDITIONS)]
                                                   for i in range(cfg.traversals)])
    return cfg.validate()
