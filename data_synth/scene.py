"""The scene: primitives, materials and the textured ground.

A scene is a flat list of primitives (oriented boxes, vertical cylinders,
spheres), each with a semantic label, an instance id and a material, over a
ground plane whose class and texture come from a raster (:class:`GroundMap`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Primitive kinds.
BOX, CYLINDER, SPHERE = 0, 1, 2

# SemanticKITTI classes used here (class id in the low 16 bits of a .label).
LABELS = {
    "unlabeled": 0, "car": 10, "bicycle": 11, "bus": 13, "truck": 18, "person": 30, "bicyclist": 31,
    "road": 40, "parking": 44, "sidewalk": 48, "other-ground": 49, "building": 50,
    "fence": 51, "lane-marking": 60, "vegetation": 70, "trunk": 71, "terrain": 72,
    "pole": 80, "traffic-sign": 81,
    "moving-car": 252, "moving-bicyclist": 253, "moving-person": 254, "moving-bus": 257, "moving-truck": 258,
}
#: static class -> moving class, for objects that move.
MOVING = {10: 252, 31: 253, 30: 254, 13: 257, 18: 258}
#: the paper's "dynamic" pixel classes (pedestrian, rider, car), parked and moving.
PAPER_DYNAMIC = (10, 30, 31, 252, 253, 254)

# Material kinds (see shading.py).
MAT_PLAIN, MAT_FACADE, MAT_FOLIAGE, MAT_BARK, MAT_GROUND, MAT_SIGN, MAT_CAR, MAT_PERSON, MAT_WALL, MAT_METAL = range(10)
N_MAT_PARAMS = 12


@dataclass
class Materials:
    """Material table: kind, base colour (linear RGB), reflectance and parameters."""

    kind: list = field(default_factory=list)
    color: list = field(default_factory=list)
    refl: list = field(default_factory=list)
    params: list = field(default_factory=list)
    seed: list = field(default_factory=list)

    def add(self, kind: int, color, refl: float, params=(), seed: int = 0) -> int:
        p = np.zeros(N_MAT_PARAMS, np.float32)
        p[: len(params)] = params
        self.kind.append(kind)
        self.color.append(np.asarray(color, np.float32))
        self.refl.append(float(refl))
        self.params.append(p)
        self.seed.append(int(seed) & 0x7FFFFFFF)
        return len(self.kind) - 1

    def arrays(self) -> MaterialArrays:
        return MaterialArrays(
            kind=np.asarray(self.kind, np.int16), color=np.asarray(self.color, np.float32).reshape(-1, 3),
            refl=np.asarray(self.refl, np.float32), params=np.asarray(self.params, np.float32).reshape(-1, N_MAT_PARAMS),
            seed=np.asarray(self.seed, np.int64))


@dataclass
class MaterialArrays:
    kind: np.ndarray    # (M,) int16
    color: np.ndarray   # (M, 3) float32
    refl: np.ndarray    # (M,) float32
    params: np.ndarray  # (M, N_MAT_PARAMS) float32
    seed: np.ndarray    # (M,) int64


@dataclass
class Prims:
    """A set of primitives (structure of arrays).

    Attributes
    ----------
    kind : (P,) int8        BOX, CYLINDER or SPHERE
    center : (P, 3) float64 box/cylinder centre (cylinder: mid-height), sphere centre
    half : (P, 3) float64   box half extents; cylinder (r, r, half height); sphere (r, r, r)
    yaw : (P,) float64      rotation about z (boxes)
    label : (P,) uint16     SemanticKITTI class
    instance : (P,) uint16  instance id (0 for stuff)
    material : (P,) int32   row of the material table
    t_on, t_off : (P,) float64  the primitive exists for t_on <= t < t_off (semi-static objects)
    """

    kind: np.ndarray
    center: np.ndarray
    half: np.ndarray
    yaw: np.ndarray
    label: np.ndarray
    instance: np.ndarray
    material: np.ndarray
    t_on: np.ndarray
    t_off: np.ndarray

    def __len__(self) -> int:
        return len(self.kind)

    def subset(self, idx) -> Prims:
        return Prims(*(getattr(self, f)[idx] for f in _FIELDS))

    @staticmethod
    def empty() -> Prims:
        return PrimBuilder().build()

    @staticmethod
    def concat(parts) -> Prims:
        parts = [p for p in parts if len(p)]
        if not parts:
            return Prims.empty()
        return Prims(*(np.concatenate([getattr(p, f) for p in parts]) for f in _FIELDS))

    def bounding_radius(self) -> np.ndarray:
        return np.linalg.norm(self.half, axis=1)


_FIELDS = ("kind", "center", "half", "yaw", "label", "instance", "material", "t_on", "t_off")


class PrimBuilder:
    """Collect primitives one by one, then :meth:`build` the arrays."""

    def __init__(self):
        self.rows = []

    def box(self, center, half, yaw=0.0, *, label, material, instance=0, t_on=-np.inf, t_off=np.inf):
        self.rows.append((BOX, center, half, yaw, label, instance, material, t_on, t_off))

    def cylinder(self, x, y, z0, z1, r, *, label, material, instance=0, t_on=-np.inf, t_off=np.inf):
        self.rows.append((CYLINDER, (x, y, 0.5 * (z0 + z1)), (r, r, 0.5 * (z1 - z0)), 0.0, label, instance,
                          material, t_on, t_off))

    def sphere(self, center, r, *, label, material, instance=0, t_on=-np.inf, t_off=np.inf):
        self.rows.append((SPHERE, center, (r, r, r), 0.0, label, instance, material, t_on, t_off))

    def build(self) -> Prims:
        n = len(self.rows)
        cols = list(zip(*self.rows, strict=True)) if n else [[]] * 9
        return Prims(
            kind=np.asarray(cols[0], np.int8).reshape(n),
            center=np.asarray(cols[1], np.float64).reshape(n, 3),
            half=np.asarray(cols[2], np.float64).reshape(n, 3),
            yaw=np.asarray(cols[3], np.float64).reshape(n),
            label=np.asarray(cols[4], np.uint16).reshape(n),
            instance=np.asarray(cols[5], np.uint16).reshape(n),
            material=np.asarray(cols[6], np.int32).reshape(n),
            t_on=np.asarray(cols[7], np.float64).reshape(n),
            t_off=np.asarray(cols[8], np.float64).reshape(n),
        )


# Ground raster codes.
G_ROAD, G_MARKING, G_SIDEWALK, G_TERRAIN, G_PARKING, G_FLOOR, G_CURB = range(7)
GROUND_LABEL = np.array([40, 60, 48, 72, 44, 49, 48], np.uint16)
GROUND_COLOR = np.array([
    [0.10, 0.10, 0.105],   # asphalt
    [0.80, 0.80, 0.78],    # white marking
    [0.36, 0.35, 0.33],    # paving
    [0.12, 0.22, 0.07],    # grass
    [0.13, 0.13, 0.135],   # parking lane
    [0.45, 0.42, 0.38],    # indoor floor
    [0.40, 0.40, 0.38],    # kerb
], np.float32)
GROUND_REFL = np.array([0.18, 0.75, 0.30, 0.45, 0.20, 0.35, 0.30], np.float32)


@dataclass
class GroundMap:
    """Class raster of the ground plane.

    Attributes
    ----------
    code : (H, W) uint8   ground code per cell (G_ROAD, ...); row = y, column = x
    x0, y0 : float        world coordinates of cell (0, 0)'s corner
    res : float           cell size in metres
    seed : int            texture seed
    """

    code: np.ndarray
    x0: float
    y0: float
    res: float
    seed: int = 0

    def lookup(self, x, y) -> np.ndarray:
        """Ground code at world points (nearest cell; outside = terrain)."""
        h, w = self.code.shape
        fi = (np.asarray(y, np.float64) - self.y0) * (1.0 / self.res)
        fj = (np.asarray(x, np.float64) - self.x0) * (1.0 / self.res)
        inside = (fi >= 0) & (fi < h) & (fj >= 0) & (fj < w)
        i = np.clip(fi, 0, h - 1).astype(np.int32)
        j = np.clip(fj, 0, w - 1).astype(np.int32)
        out = self.code.ravel()[i.astype(np.int64) * w + j]
        if not inside.all():
            out = np.where(inside, out, np.uint8(G_TERRAIN))
        return out


@dataclass
class World:
    """A static world and what the generator needs to drive and populate it."""

    prims: Prims
    materials: MaterialArrays
    ground: GroundMap
    lamps: np.ndarray                  # (L, 3) street-lamp positions (night lighting)
    indoor: bool = False
    ceiling: float = 0.0               # indoor: ceiling height (lamps on it)
    info: dict = field(default_factory=dict)
