"""Integer hashing and value noise for procedural textures.

Everything here is a pure function of its inputs (no global state), so a
texture looks the same from any viewpoint and in any frame.
"""

from __future__ import annotations

import numpy as np

_M1 = np.uint32(0x7FEB352D)
_M2 = np.uint32(0x846CA68B)
_K = (np.uint32(0x9E3779B1), np.uint32(0x85EBCA77), np.uint32(0xC2B2AE3D), np.uint32(0x27D4EB2F))


def _u32(a) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype.kind == "f":
        a = np.floor(a).astype(np.int64)
    return a.astype(np.int64).astype(np.uint32)


def hash_u32(*keys, seed: int = 0) -> np.ndarray:
    """Hash integer arrays (broadcast together) to uint32.

    Parameters
    ----------
    *keys : array_like of int (floats are floored)
    seed : int or array of int (broadcast with the keys)
    """
    h = ((np.asarray(seed, np.int64) * 0x9E3779B1) & 0xFFFFFFFF).astype(np.uint32) ^ np.uint32(0x1B873593)
    for i, k in enumerate(keys):
        h = h ^ (_u32(k) * _K[i % 4])
        h = h ^ (h >> np.uint32(16))
        h = h * _M1
        h = h ^ (h >> np.uint32(15))
        h = h * _M2
        h = h ^ (h >> np.uint32(16))
    return h


def hash01(*keys, seed: int = 0) -> np.ndarray:
    """Hash to float32 in [0, 1)."""
    return (hash_u32(*keys, seed=seed) >> np.uint32(8)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def value_noise(x, y, seed: int = 0) -> np.ndarray:
    """Smooth 2-D value noise in [0, 1) at unit lattice spacing (float32)."""
    x = np.asarray(x, dtype=np.float32)
    y = np.asarray(y, dtype=np.float32)
    xi = np.floor(x)
    yi = np.floor(y)
    fx = x - xi
    fy = y - yi
    fx = fx * fx * (3 - 2 * fx)
    fy = fy * fy * (3 - 2 * fy)
    xi = xi.astype(np.int64)
    yi = yi.astype(np.int64)
    a = hash01(xi, yi, seed=seed)
    b = hash01(xi + 1, yi, seed=seed)
    c = hash01(xi, yi + 1, seed=seed)
    d = hash01(xi + 1, yi + 1, seed=seed)
    return (a + (b - a) * fx) * (1 - fy) + (c + (d - c) * fx) * fy


def fbm(x, y, seed: int = 0, octaves: int = 2) -> np.ndarray:
    """Sum of ``octaves`` value-noise layers, each twice finer, in [0, 1)."""
    total = np.zeros(np.broadcast(np.asarray(x), np.asarray(y)).shape, dtype=np.float32)
    amp, norm, f = 1.0, 0.0, 1.0
    for o in range(octaves):
        total += np.float32(amp) * value_noise(np.asarray(x) * f, np.asarray(y) * f, seed=seed + 101 * o)
        norm += amp
        amp *= 0.5
        f *= 2.0
    return total / np.float32(norm)
