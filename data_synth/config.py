"""Configuration dataclasses of the synthetic world.

Every knob of a generated dataset lives in one of these dataclasses, so a
dataset is fully described by its :class:`SynthConfig` (written to
``meta.json`` and hashed for the cache). :func:`SynthConfig.validate` fails at
once, naming the parameter, when a value is impossible.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from typing import ClassVar

#: Trajectory kinds understood by the generator.
ROUTES = ("town-loop", "town-nested", "kitti-trajectory", "multi-traversal", "corridor")
SEASONS = ("spring", "summer", "autumn", "winter")
WEATHERS = ("clear", "overcast", "fog", "rain", "snow")

#: Sanity caps, so a typo cannot ask for a terabyte of pixels or rays.
MAX_PIXELS_SIDE = 16384
MAX_PIXELS = 4096 * 4096       # pixels per image (width * height)
MAX_BEAMS = 1024
MAX_RAYS = 1 << 22             # LiDAR rays per sweep (beams * 360 / azimuth_resolution)
MAX_FRAMES = 100_000           # frames per sequence
MAX_SEED = 2**32 - 1           # seeds are hashed as 64-bit integers (numpy's legacy seed range)
MAX_GROUND_CELLS = 100_000_000  # cells of a town's ground raster (0.1 m; a town of 1 km a side)
BEAM_LAYOUTS = ("uniform", "hdl64e")
#: A preset name: it starts the cache folder's name, so no path separators, no leading dot.
PRESET_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")

# KITTI odometry intrinsics of camera 0 at full resolution (1241 x 376).
KITTI_FULL = dict(width=1241, height=376, fx=718.856, fy=718.856, cx=607.1928, cy=185.2157)


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera; default is KITTI's camera 0 at half resolution."""

    #: Range of every number (inclusive), checked before anything is built: a value the checks below
    #: allow but no camera has (a 1e9 px blur, a 1e300 focal length) would only end in an allocation error.
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "fx": (1.0, 1e5), "fy": (1.0, 1e5), "cx": (-1e5, 1e5), "cy": (-1e5, 1e5), "height_m": (0.0, 50.0),
        "noise_sigma": (0.0, 255.0), "shot_noise": (0.0, 16.0), "contrast": (0.0, 100.0), "exposure": (0.0, 100.0),
        "blur_sigma": (0.0, 50.0), "vignetting": (0.0, 1.0)}

    width: int = 620
    height: int = 188
    fx: float = KITTI_FULL["fx"] / 2
    fy: float = KITTI_FULL["fy"] / 2
    cx: float = KITTI_FULL["cx"] / 2
    cy: float = KITTI_FULL["cy"] / 2
    height_m: float = 1.65          # camera height above the road (KITTI rig)
    noise_sigma: float = 1.2        # read noise, 8-bit grey levels
    shot_noise: float = 0.35        # photon noise: sigma = shot_noise * sqrt(grey level)
    contrast: float = 1.25          # slope of the tone curve around mid-grey
    exposure: float = 1.0           # exposure multiplier applied after auto-exposure
    auto_exposure: bool = True      # scale each frame towards a target mean brightness
    blur_sigma: float = 0.5         # optics blur in pixels (0 disables)
    vignetting: float = 0.25        # brightness loss in the image corners

    def validate(self, name: str = "camera") -> None:
        _check_limits(self, name)
        _positive(f"{name}.width", self.width, integer=True)
        _positive(f"{name}.height", self.height, integer=True)
        if self.width > MAX_PIXELS_SIDE or self.height > MAX_PIXELS_SIDE:
            raise ValueError(f"{name}.width and {name}.height must be <= {MAX_PIXELS_SIDE}, "
                             f"got {self.width} x {self.height}")
        if self.width * self.height > MAX_PIXELS:
            raise ValueError(f"{name}.width x {name}.height must be <= {MAX_PIXELS} pixels, "
                             f"got {self.width} x {self.height}")
        for k in ("fx", "fy", "height_m"):
            _positive(f"{name}.{k}", getattr(self, k))
        _positive(f"{name}.contrast", self.contrast)
        for k in ("noise_sigma", "shot_noise", "blur_sigma", "vignetting"):
            _nonneg(f"{name}.{k}", getattr(self, k))
        _positive(f"{name}.exposure", self.exposure)


@dataclass(frozen=True)
class LidarConfig:
    """Spinning 64-beam LiDAR (HDL-64E-like)."""

    #: Range of every number (inclusive), checked before anything is built.
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "fov_up": (-90.0, 90.0), "fov_down": (-90.0, 90.0), "azimuth_resolution": (0.01, 10.0),
        "max_range": (0.0, 1000.0), "min_range": (0.0, 1000.0), "rate_hz": (0.0, 100.0), "range_noise": (0.0, 10.0),
        "dropout": (0.0, 1.0), "height_m": (0.0, 50.0), "foliage_porosity": (0.0, 1.0)}

    beams: int = 64
    fov_up: float = 2.0             # degrees
    fov_down: float = -24.9         # degrees
    azimuth_resolution: float = 0.2  # degrees per column
    max_range: float = 80.0         # metres
    min_range: float = 2.0          # metres
    rate_hz: float = 10.0           # sweeps per second
    range_noise: float = 0.02       # metres, 1 sigma
    dropout: float = 0.02           # share of returns lost at random
    height_m: float = 1.73          # LiDAR height above the road (KITTI rig)
    beam_layout: str = "uniform"    # "uniform" elevations, or "hdl64e": two blocks of beams/2, denser above -8.5 deg
    foliage_porosity: float = 0.0   # share of LiDAR rays passing through vegetation (leaves are not opaque)

    def validate(self, name: str = "lidar") -> None:
        _check_limits(self, name)
        _positive(f"{name}.beams", self.beams, integer=True)
        if self.beams > MAX_BEAMS:
            raise ValueError(f"{name}.beams must be <= {MAX_BEAMS}, got {self.beams}")
        if self.beam_layout not in BEAM_LAYOUTS:
            raise ValueError(f"{name}.beam_layout must be one of {BEAM_LAYOUTS}, got {self.beam_layout!r}")
        if not self.fov_down < self.fov_up:
            raise ValueError(f"{name}.fov_down must be < {name}.fov_up, got {self.fov_down} and {self.fov_up}")
        if not 0 < self.azimuth_resolution <= 10:
            raise ValueError(f"{name}.azimuth_resolution must be in (0, 10] degrees, got {self.azimuth_resolution}")
        if self.beams * 360.0 / self.azimuth_resolution > MAX_RAYS:
            raise ValueError(f"{name}.beams x 360 / {name}.azimuth_resolution must be <= {MAX_RAYS} rays per sweep, "
                             f"got {self.beams} beams at {self.azimuth_resolution} degrees")
        _positive(f"{name}.max_range", self.max_range)
        _nonneg(f"{name}.min_range", self.min_range)
        if self.min_range >= self.max_range:
            raise ValueError(f"{name}.min_range must be < max_range, got {self.min_range} >= {self.max_range}")
        _positive(f"{name}.rate_hz", self.rate_hz)
        _nonneg(f"{name}.range_noise", self.range_noise)
        if not 0 <= self.dropout < 1:
            raise ValueError(f"{name}.dropout must be in [0, 1), got {self.dropout}")
        _positive(f"{name}.height_m", self.height_m)
        if not 0 <= self.foliage_porosity < 1:
            raise ValueError(f"{name}.foliage_porosity must be in [0, 1), got {self.foliage_porosity}")


@dataclass(frozen=True)
class Appearance:
    """Illumination, season and weather of one traversal."""

    #: Range of every number (inclusive), checked before anything is built.
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {"hour": (0.0, 24.0), "fog_visibility": (0.0, 1e5)}

    hour: float = 13.0              # local solar time, 0..24; night when the sun is down
    season: str = "summer"          # spring | summer | autumn | winter
    weather: str = "clear"          # clear | overcast | fog | rain | snow
    fog_visibility: float = 0.0     # metres; 0 = default for the weather
    name: str = ""                  # free label for the traversal ("night", ...)

    def validate(self, name: str = "appearance") -> None:
        _check_limits(self, name)
        if not 0 <= self.hour <= 24:
            raise ValueError(f"{name}.hour must be in [0, 24], got {self.hour}")
        if self.season not in SEASONS:
            raise ValueError(f"{name}.season must be one of {SEASONS}, got {self.season!r}")
        if self.weather not in WEATHERS:
            raise ValueError(f"{name}.weather must be one of {WEATHERS}, got {self.weather!r}")
        _nonneg(f"{name}.fog_visibility", self.fog_visibility)

    @property
    def is_night(self) -> bool:
        return self.hour < 6.5 or self.hour > 19.5


@dataclass(frozen=True)
class WorldConfig:
    """Procedural town (or office floor) layout."""

    #: Range of every number (inclusive), checked before anything is built: the town's size and its
    #: object counts follow from these (a 1e-9 m lamp spacing asked for 24 billion lamps).
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "block_min": (0.0, 1000.0), "block_max": (0.0, 1000.0), "lane_width": (0.5, 20.0), "parking_width": (0.5, 20.0),
        "sidewalk_width": (0.5, 20.0), "building_height_min": (0.0, 500.0), "building_height_max": (0.0, 500.0),
        "tree_spacing": (1.0, 1000.0), "lamp_spacing": (1.0, 1000.0), "park_share": (0.0, 1.0),
        "margin_blocks": (0, 10), "setback_share": (0.0, 1.0), "setback_max": (0.0, 50.0),
        "height_spread": (0.0, 1.0), "gap_share": (0.0, 1.0), "gap_max": (2.0, 100.0),
        "building_width_min": (5.0, 500.0), "building_width_max": (5.0, 500.0), "lot_trees": (0.0, 100.0),
        "street_tree_share": (0.0, 1.0), "facade_relief": (0.0, 1.0), "garden_shrubs": (0.0, 100.0),
        "fence_share": (0.0, 1.0), "pole_spacing": (0.0, 1000.0), "tree_trunk_scale": (0.0, 10.0),
        "ground_relief": (0.0, 0.5), "ground_relief_scale": (0.1, 1000.0), "sidewalk_spread": (0.0, 0.9),
        "bay_jitter": (0.0, 0.6), "bay_offset": (0.0, 0.3), "lane_narrowing": (0.0, 10.0),
        "parking_sides": (0.0, 1.0)}

    block_min: float = 55.0         # block side length range, metres (centre line to centre line)
    block_max: float = 85.0
    lane_width: float = 3.5
    parking_width: float = 2.2
    sidewalk_width: float = 3.0
    building_height_min: float = 6.0
    building_height_max: float = 28.0
    tree_spacing: float = 11.0      # mean spacing of street trees where a street has them
    lamp_spacing: float = 28.0
    park_share: float = 0.12        # share of blocks that are parks (trees, no buildings)
    margin_blocks: int = 1          # ring of blocks around the route
    # Street detail (defaults reproduce the 0.3 town; the ``kitti-like`` preset raises them).
    setback_share: float = 0.45     # share of buildings set back from the sidewalk
    setback_max: float = 2.5        # largest setback, metres (front garden depth)
    height_spread: float = 0.4      # building height = street style height * U(1 - spread, 1 + spread)
    gap_share: float = 0.2          # chance of a gap (driveway, alley) before each building
    gap_max: float = 7.0            # widest gap, metres (gaps are 2 .. gap_max)
    building_width_min: float = 8.0  # building frontage range, metres
    building_width_max: float = 24.0
    lot_trees: float = 0.0          # trees per 1000 m2 inside a lot (back gardens)
    street_tree_share: float = 0.5  # share of block sides with a row of street trees
    facade_relief: float = 0.0      # share of buildings with balconies / bay windows on the street face
    garden_shrubs: float = 0.0      # shrubs per 10 m of front garden deeper than 1.5 m
    fence_share: float = 0.0        # share of set-back buildings with a fence or low wall at the lot front
    pole_spacing: float = 0.0       # mean spacing of extra kerb-side poles (bollards, posts); 0 = none
    tree_trunk_scale: float = 1.0   # trunk height factor (< 1: crowns low enough for the LiDAR's +2 deg beam)
    porous_foliage: bool = False    # street-tree crowns as loose clusters of small spheres (rays pass between)
    ground_relief: float = 0.0      # LiDAR: the ground's height varies within +-this (m) about its plane (0: flat)
    ground_relief_scale: float = 4.0  # metres between the coarsest bumps of the relief
    # Street-to-street variety (issue 29: with these 0 every street has the same cross-section and its parked
    # cars stand on the same 6.5 m grid, so the streets of a town register onto each other at the identity).
    sidewalk_spread: float = 0.0    # each block side's sidewalk is sidewalk_width * U(1 - spread, 1 + spread) wide
    bay_jitter: float = 0.0         # metres: each parking bay's pitch is 6.5 m + U(-jitter, +jitter), each side apart
    bay_offset: float = 0.0         # metres: each bay's car stands U(-offset, +offset) off the parking lane's centre
    # The road's own cross-section per street (issue 29: with these at their defaults every street has the same
    # kerb-to-kerb width, the kerbs at the same offsets from the ego). Only the road changes: the lots stay put.
    lane_narrowing: float = 0.0     # metres: each street's lanes are lane_width - U(0, lane_narrowing) wide
    parking_sides: float = 1.0      # share of block sides (a street's side between two crossings) with a parking
                                    # lane; on the others the kerb is at the lane's edge and no car parks

    def validate(self, name: str = "world") -> None:
        _check_limits(self, name)
        _positive(f"{name}.block_min", self.block_min)
        if self.block_max < self.block_min:
            raise ValueError(f"{name}.block_max must be >= block_min, got {self.block_max} < {self.block_min}")
        road_half = self.lane_width + self.parking_width
        widest = self.sidewalk_width * (1 + self.sidewalk_spread)
        if self.block_min < 2 * (road_half + widest) + 20:
            raise ValueError(
                f"{name}.block_min={self.block_min} leaves no room for buildings: it must be at least "
                f"{2 * (road_half + widest) + 20:.1f} m with these road widths (widest sidewalk {widest:g} m)")
        for k in ("lane_width", "parking_width", "sidewalk_width", "tree_spacing", "lamp_spacing"):
            _positive(f"{name}.{k}", getattr(self, k))
        if not 0 < self.building_height_min <= self.building_height_max:
            raise ValueError(f"{name}.building_height_min/max must satisfy 0 < min <= max, got "
                             f"{self.building_height_min}, {self.building_height_max}")
        if not 0 <= self.park_share <= 1:
            raise ValueError(f"{name}.park_share must be in [0, 1], got {self.park_share}")
        for k in ("setback_share", "gap_share", "street_tree_share", "facade_relief", "fence_share"):
            v = getattr(self, k)
            if not 0 <= v <= 1:
                raise ValueError(f"{name}.{k} must be in [0, 1], got {v}")
        if not 5.0 <= self.building_width_min <= self.building_width_max:
            raise ValueError(f"{name}.building_width_min/max must satisfy 5 <= min <= max, got "
                             f"{self.building_width_min}, {self.building_width_max}")
        if self.gap_max < 2:
            raise ValueError(f"{name}.gap_max must be >= 2 m, got {self.gap_max}")
        for k in ("setback_max", "garden_shrubs", "pole_spacing", "lot_trees", "ground_relief", "sidewalk_spread",
                  "bay_jitter", "bay_offset", "lane_narrowing"):
            _nonneg(f"{name}.{k}", getattr(self, k))
        _positive(f"{name}.tree_trunk_scale", self.tree_trunk_scale)
        _positive(f"{name}.ground_relief_scale", self.ground_relief_scale)
        narrowest = self.lane_width - self.lane_narrowing
        if self.lane_narrowing > 0 and narrowest < self.lane_width / 2 + 0.9:
            raise ValueError(
                f"{name}.lane_narrowing={self.lane_narrowing} makes lanes as narrow as {narrowest:g} m: the ego drives "
                f"lane_width / 2 = {self.lane_width / 2:g} m right of the centre line, so a 1.8 m wide car needs lanes "
                f"of at least {self.lane_width / 2 + 0.9:g} m; it must be <= {self.lane_width / 2 - 0.9:g}")
        if not 0 <= self.parking_sides <= 1:
            raise ValueError(f"{name}.parking_sides must be in [0, 1], got {self.parking_sides}")
        if self.ground_relief > 0.5:
            raise ValueError(f"{name}.ground_relief must be <= 0.5 m (a bumpy road, not a hill), got {self.ground_relief}")
        if not 0 <= self.height_spread < 1:
            raise ValueError(f"{name}.height_spread must be in [0, 1), got {self.height_spread}")
        if self.margin_blocks < 0:
            raise ValueError(f"{name}.margin_blocks must be >= 0, got {self.margin_blocks}")
        if 0 < self.pole_spacing < 1:
            raise ValueError(f"{name}.pole_spacing must be 0 (no poles) or >= 1 m, got {self.pole_spacing}")
        cells = (self.town_side_max / 0.1) ** 2
        if cells > MAX_GROUND_CELLS:
            raise ValueError(f"{name}.block_max={self.block_max} with {name}.margin_blocks={self.margin_blocks} makes a "
                             f"town up to {self.town_side_max:.0f} m a side: {cells:.3g} ground cells, more than "
                             f"{MAX_GROUND_CELLS:.3g}; lower one of them")

    @property
    def town_side_max(self) -> float:
        """The largest side (m) of a ``town-loop`` town with these settings (its ground raster's extent)."""
        return (3 + 2 * self.margin_blocks) * self.block_max + 2 * (self.road_half_width + 32 + 20)

    @property
    def road_half_width(self) -> float:
        return self.lane_width + self.parking_width


@dataclass(frozen=True)
class TrafficConfig:
    """Which moving agents a street has and where they drive.

    Densities are agents per 100 m of route at ``dynamic_ratio = 0.1``
    (``agents.DENSITY`` times these multipliers); the generator then scales
    all of them together until the share of moving LiDAR points matches
    ``dynamic_ratio``. Defaults reproduce the 0.3 traffic (cars, cyclists and
    pedestrians, no heavy vehicles or crowds).
    """

    #: Range of every number (inclusive), checked before anything is built (agent counts follow from them).
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "cars": (0.0, 20.0), "pedestrians": (0.0, 20.0), "cyclists": (0.0, 20.0), "heavy": (0.0, 20.0),
        "crowds": (0.0, 20.0), "crowd_size": (0.0, 50.0), "clearance": (0.0, 100.0),
        "follow_gap_min": (0.0, 1000.0), "follow_gap_max": (0.0, 1000.0), "parked_heavy": (0.0, 1.0)}

    cars: float = 1.0               # multiplier on oncoming, same-direction and following cars
    pedestrians: float = 1.0        # multiplier on sidewalk and crossing pedestrians
    cyclists: float = 1.0           # multiplier on cyclists
    heavy: float = 0.0              # moving buses and trucks per 100 m
    crowds: float = 0.0             # groups of pedestrians per 100 m
    crowd_size: float = 8.0         # mean people per group
    clearance: float = 3.0          # moving agents nearer than this to the ego (m) are not drawn
    clearance_body: bool = False    # measure the clearance to the agent's body (its farthest part), not its centre
    follow_gap_min: float = 9.0     # gap range of cars leading or following the ego (m)
    follow_gap_max: float = 30.0
    parked_heavy: float = 0.0       # share of parked vehicles that are vans (tall: they hide facades)

    def validate(self, name: str = "traffic") -> None:
        _check_limits(self, name)
        for k in ("cars", "pedestrians", "cyclists", "heavy", "crowds", "clearance"):
            _nonneg(f"{name}.{k}", getattr(self, k))
        _positive(f"{name}.crowd_size", self.crowd_size)
        if not 0 < self.follow_gap_min <= self.follow_gap_max:
            raise ValueError(f"{name}.follow_gap_min/max must satisfy 0 < min <= max, got "
                             f"{self.follow_gap_min}, {self.follow_gap_max}")
        if not 0 <= self.parked_heavy <= 1:
            raise ValueError(f"{name}.parked_heavy must be in [0, 1], got {self.parked_heavy}")


@dataclass(frozen=True)
class SynthConfig:
    """Everything that defines one generated dataset.

    Attributes
    ----------
    route : str
        ``town-loop``, ``town-nested`` (loops sharing streets in one direction), ``kitti-trajectory``,
        ``multi-traversal`` or ``corridor``.
    seed : int
        Seed of the town, its traffic and the sensor noise. Different seeds
        give different towns.
    frames : int or None
        Frames per sequence; None drives the whole route.
    step : float
        Mean distance between frames in metres (speed = step * frame_rate).
    ego_speed : float
        Ego speed in m/s; when > 0 the frame rate is derived from it,
        ``ego_speed / step`` (so other agents move realistically between
        frames whatever the step), and ``frame_rate`` is ignored.
    dynamic_ratio : float
        Expected share of LiDAR points on moving objects (0 .. ~0.3).
    """

    #: Range of every number (inclusive), checked before anything is built.
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "step": (0.05, 20.0), "frame_rate": (0.0, 1000.0), "ego_speed": (0.0, 40.0), "dynamic_ratio": (0.0, 0.5),
        "parked_share": (0.0, 1.0), "parked_change": (0.0, 1.0), "camera_time_offset": (-0.5, 0.5),
        "poses_start": (0, 10_000_000), "lateral_jitter": (0.0, 5.0)}

    preset: str = "town-loop"
    route: str = "town-loop"
    seed: int = 0
    frames: int | None = None
    step: float = 1.0
    frame_rate: float = 10.0
    ego_speed: float = 0.0          # m/s; > 0: frame rate = ego_speed / step
    sequence: int = 0               # number of the first sequence written
    dynamic_ratio: float = 0.1
    parked_share: float = 0.5       # share of parking slots along the route holding a car
    parked_change: float = 0.35     # share of parked cars that arrive or leave between two visits of their bay
    parked_churn: bool = True       # False: same cars, every bay frozen in its first-visit state (no change)
    camera_time_offset: float = 0.0  # seconds; camera exposure minus LiDAR forward-facing time
    traversals: int = 1             # multi-traversal: number of sequences
    conditions: list[Appearance] = field(default_factory=list)  # one per traversal (multi-traversal)
    poses_path: str = ""            # kitti-trajectory: KITTI poses file to drive
    poses_start: int = 0            # kitti-trajectory: first pose used
    lateral_jitter: float = 0.25    # metres of smooth lateral wander (multi-traversal: per traversal)
    write_lidar: bool = True
    write_images: bool = True
    camera: CameraConfig = field(default_factory=CameraConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    appearance: Appearance = field(default_factory=Appearance)
    world: WorldConfig = field(default_factory=WorldConfig)
    traffic: TrafficConfig = field(default_factory=TrafficConfig)

    @property
    def rate(self) -> float:
        """Frames per second actually used: ``ego_speed / step`` when ``ego_speed > 0``, else ``frame_rate``."""
        return self.ego_speed / self.step if self.ego_speed > 0 else self.frame_rate

    def validate(self) -> SynthConfig:
        """Check every parameter; raise ValueError naming the first bad one."""
        if not isinstance(self.preset, str) or not PRESET_NAME.fullmatch(self.preset):
            raise ValueError(f"preset must be a plain name ({PRESET_NAME.pattern}, it names the cache folder), "
                             f"got {self.preset!r}")
        if self.route not in ROUTES:
            raise ValueError(f"route must be one of {ROUTES}, got {self.route!r}")
        _check_limits(self, "")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must be an int in 0..{MAX_SEED}, got {self.seed!r}")
        if self.frames is not None:
            if not isinstance(self.frames, int) or isinstance(self.frames, bool) or not 0 < self.frames <= MAX_FRAMES:
                raise ValueError(f"frames must be an int in 1..{MAX_FRAMES} or None, got {self.frames!r}")
        _positive("step", self.step)
        if self.step > 20:
            raise ValueError(f"step must be <= 20 m per frame, got {self.step}")
        _positive("frame_rate", self.frame_rate)
        _nonneg("ego_speed", self.ego_speed)
        if self.ego_speed > 40:
            raise ValueError(f"ego_speed must be <= 40 m/s, got {self.ego_speed}")
        if not isinstance(self.sequence, int) or isinstance(self.sequence, bool) or not 0 <= self.sequence <= 99:
            raise ValueError(f"sequence must be an int in 0..99, got {self.sequence!r}")
        if not (0.0 <= self.dynamic_ratio <= 0.5):
            raise ValueError(f"dynamic_ratio must be in [0, 0.5] (about 0.3 is the useful maximum), "
                             f"got {self.dynamic_ratio}")
        for k in ("parked_share", "parked_change"):
            v = getattr(self, k)
            if not 0 <= v <= 1:
                raise ValueError(f"{k} must be in [0, 1], got {v}")
        _number("camera_time_offset", self.camera_time_offset)
        if abs(self.camera_time_offset) > 0.5:
            raise ValueError(f"camera_time_offset must be within +-0.5 s, got {self.camera_time_offset}")
        if not isinstance(self.traversals, int) or isinstance(self.traversals, bool) or self.traversals < 1 or self.sequence + self.traversals > 100:
            raise ValueError(f"traversals must be an int >= 1 with sequence + traversals <= 100, got {self.traversals!r}")
        if self.conditions and len(self.conditions) != self.traversals:
            raise ValueError(f"conditions: expected one Appearance per traversal ({self.traversals}), "
                             f"got {len(self.conditions)}")
        if self.route != "multi-traversal" and self.traversals != 1:
            raise ValueError(f"traversals > 1 needs route='multi-traversal', got route={self.route!r}")
        if self.route == "kitti-trajectory" and not self.poses_path:
            raise ValueError("poses_path: route 'kitti-trajectory' needs a KITTI poses file (e.g. poses/00.txt)")
        if self.poses_start < 0:
            raise ValueError(f"poses_start must be >= 0, got {self.poses_start}")
        _nonneg("lateral_jitter", self.lateral_jitter)
        if not (self.write_lidar or self.write_images):
            raise ValueError("write_lidar and write_images are both False: nothing to generate")
        self.camera.validate()
        self.lidar.validate()
        self.appearance.validate()
        for i, a in enumerate(self.conditions):
            a.validate(f"conditions[{i}]")
        self.world.validate()
        self.traffic.validate()
        return self

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def appearances(self) -> list[Appearance]:
        """The appearance of each sequence written."""
        if self.conditions:
            return list(self.conditions)
        return [self.appearance] * self.traversals


#: The nested config fields of :class:`SynthConfig` and their classes (``--set camera.width=...``).
NESTED: dict[str, type] = {"camera": CameraConfig, "lidar": LidarConfig, "appearance": Appearance,
                           "world": WorldConfig, "traffic": TrafficConfig}


def from_dict(d: dict) -> SynthConfig:
    """Rebuild a :class:`SynthConfig` from :meth:`SynthConfig.to_dict` output."""
    d = dict(d)
    for k, cls in NESTED.items():
        if k in d and isinstance(d[k], dict):
            d[k] = cls(**d[k])
    if "conditions" in d:
        d["conditions"] = [a if isinstance(a, Appearance) else Appearance(**a) for a in d["conditions"]]
    return SynthConfig(**d)


def _check_limits(obj, name: str) -> None:
    """Every number of ``obj`` within its class's ``LIMITS`` (one line naming the field and the range)."""
    for k, (lo, hi) in type(obj).LIMITS.items():
        v = getattr(obj, k)
        full = f"{name}.{k}" if name else k
        _number(full, v)
        if not lo <= v <= hi:
            raise ValueError(f"{full} must be in [{lo:g}, {hi:g}] (a bound on the work it asks for), got {v!r}")


def _number(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v!r}")


def _positive(name, v, integer=False):
    if integer and (not isinstance(v, int) or isinstance(v, bool)):
        raise ValueError(f"{name} must be a positive int, got {v!r}")
    _number(name, v)
    if not v > 0:
        raise ValueError(f"{name} must be > 0, got {v!r}")


def _nonneg(name, v):
    _number(name, v)
    if not v >= 0:
        raise ValueError(f"{name} must be >= 0, got {v!r}")
