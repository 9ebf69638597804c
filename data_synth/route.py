"""Routes: a road centre line as an arc-length parametrised polyline.

The ego vehicle and every moving agent follow a route at a lateral offset
(positive = to the right of the direction of travel, as in right-hand traffic).
"""

from __future__ import annotations

import numpy as np

#: Template of the ``town-loop`` route on the town's node grid (i, j): a loop
#: around one block, its first street again (same-direction revisit after
#: about 280 m), a second loop, the first block in reverse, a third loop and a
#: long way back; no U-turn anywhere.
TOWN_LOOP_NODES = [
    (1, 1), (2, 1), (2, 2), (1, 2), (1, 1),   # block loop, counter-clockwise
    (2, 1),                                   # its first street again, same direction
    (3, 1), (3, 2), (2, 2),                   # second loop
    (2, 1), (1, 1), (1, 2), (2, 2),           # the first block in reverse
    (2, 3), (3, 3), (3, 2),                   # third loop
    (3, 1), (3, 0), (2, 0), (1, 0), (1, 1),   # back along the south streets
    (1, 2),                                   # the west street again
]

#: Template of the ``town-nested`` route: loops that share streets driven in the same direction, as
#: KITTI's loops mostly are (00: 1 % of the loop queries revisit a place in reverse, 05-07 and 09: none;
#: the ``town-loop`` route drives its first block in reverse). A loop around one block, counter-clockwise;
#: the loop around it and the block east of it, also counter-clockwise, so three of the first block's
#: streets come again in their first direction; an outer loop round the south and north streets that
#: revisits two more streets in their direction; the first street once more. No U-turn, no reverse revisit.
TOWN_NESTED_NODES = [
    (1, 1), (2, 1), (2, 2), (1, 2), (1, 1),           # block loop, counter-clockwise
    (2, 1), (3, 1), (3, 2), (2, 2), (1, 2), (1, 1),   # two-block loop: three streets again, same direction
    (1, 0), (2, 0), (3, 0), (3, 1), (3, 2), (3, 3),   # outer loop: south streets, the east street again
    (2, 3), (1, 3), (1, 2), (1, 1),                   # north streets, the west street again
    (2, 1), (2, 2),                                   # the first block's first streets once more
]

#: Node templates of the town routes, by route name.
TOWN_ROUTES = {"town-loop": TOWN_LOOP_NODES, "town-nested": TOWN_NESTED_NODES}

#: Route of the ``multi-traversal`` preset: one loop around two blocks.
MULTI_TRAVERSAL_NODES = [(1, 1), (3, 1), (3, 2), (1, 2), (1, 1), (2, 1)]


class Route:
    """A polyline sampled every ``ds`` metres with heading and arc length.

    Parameters
    ----------
    xy : ndarray, shape (M, 2), float64
        Dense points of the centre line (spacing about ``ds``).
    """

    def __init__(self, xy: np.ndarray, z: np.ndarray | None = None):
        xy = np.asarray(xy, np.float64)
        if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2:
            raise ValueError(f"xy: expected shape (M>=2, 2), got {xy.shape}")
        seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        keep = np.r_[True, seg > 1e-9]
        self.xy = xy[keep]
        self.z = np.zeros(len(self.xy)) if z is None else np.asarray(z, np.float64)[keep]
        d = np.diff(self.xy, axis=0)
        self.s = np.r_[0.0, np.cumsum(np.linalg.norm(d, axis=1))]
        heading = np.arctan2(d[:, 1], d[:, 0])
        self.heading = np.unwrap(np.r_[heading, heading[-1:]])

    @property
    def length(self) -> float:
        return float(self.s[-1])

    def at(self, s, offset=0.0):
        """Position and heading at arc length ``s`` with lateral ``offset`` (right positive).

        Returns
        -------
        xy : ndarray (..., 2), heading : ndarray (...,), z : ndarray (...,)
        """
        s = np.clip(np.asarray(s, np.float64), 0.0, self.length)
        x = np.interp(s, self.s, self.xy[:, 0])
        y = np.interp(s, self.s, self.xy[:, 1])
        h = np.interp(s, self.s, self.heading)
        z = np.interp(s, self.s, self.z)
        off = np.asarray(offset, np.float64)
        x = x + off * np.sin(h)
        y = y - off * np.cos(h)
        return np.stack([x, y], -1), h, z

    @staticmethod
    def from_nodes(nodes_xy: np.ndarray, radius: float = 10.0, ds: float = 0.25) -> Route:
        """Centre line through ``nodes_xy`` with circular fillets of ``radius`` at the corners.

        Raises ValueError on a U-turn (a corner that turns by more than 150 degrees).
        """
        p = np.asarray(nodes_xy, np.float64)
        pts = [p[0]]
        for k in range(1, len(p) - 1):
            a, b, c = p[k - 1], p[k], p[k + 1]
            u = (b - a) / np.linalg.norm(b - a)
            v = (c - b) / np.linalg.norm(c - b)
            turn = np.arctan2(u[0] * v[1] - u[1] * v[0], u @ v)
            if abs(turn) > np.radians(150):
                raise ValueError(f"nodes_xy: U-turn at node {k} ({b.tolist()})")
            if abs(turn) < 1e-6:
                pts.append(b)
                continue
            tan_len = radius * np.tan(abs(turn) / 2)
            tan_len = min(tan_len, 0.45 * np.linalg.norm(b - a), 0.45 * np.linalg.norm(c - b))
            r = tan_len / np.tan(abs(turn) / 2)
            p0 = b - u * tan_len
            side = np.sign(turn)
            normal = np.array([-u[1], u[0]]) * side
            centre = p0 + normal * r
            a0 = np.arctan2(p0[1] - centre[1], p0[0] - centre[0])
            n = max(2, int(np.ceil(abs(turn) * r / ds)))
            ang = a0 + side * np.linspace(0, abs(turn), n)
            pts.extend(np.c_[centre[0] + r * np.cos(ang), centre[1] + r * np.sin(ang)])
        pts.append(p[-1])
        pts = np.asarray(pts)
        # Resample straight parts densely.
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.r_[0, np.cumsum(seg)]
        ss = np.arange(0, s[-1], ds)
        ss = np.r_[ss, s[-1]]
        return Route(np.c_[np.interp(ss, s, pts[:, 0]), np.interp(ss, s, pts[:, 1])])


def smooth_noise(t: np.ndarray, rng: np.random.Generator, amplitude: float, periods=(40.0, 90.0, 200.0)) -> np.ndarray:
    """A smooth random signal of ``t`` (sum of sines), roughly within +-amplitude."""
    t = np.asarray(t, np.float64)
    out = np.zeros_like(t)
    for p in periods:
        out += np.sin(2 * np.pi * t / (p * rng.uniform(0.8, 1.25)) + rng.uniform(0, 2 * np.pi))
    return amplitude * out / len(periods)
