"""Scan Context (Kim & Kim, IROS 2018), our implementation.

A scan becomes an ``N_r x N_s`` polar image: ring ``r`` (radial bin out to
``max_range``), sector ``s`` (azimuth bin), value = the maximum point height
in the bin (heights offset by ``lidar_height`` so the ground is about 0;
empty bins are 0). Retrieval has two steps, as in the paper:

1. the rotation-invariant **ring key** (per ring, the fraction of occupied
   sectors) pre-selects ``n_candidates`` earlier frames by L2 distance;
2. the **column-shift distance**
   :math:`d(I_q, I_c) = \\min_n \\frac{1}{N_s}\\sum_j (1 - \\cos(c^q_j, c^c_{j+n}))`
   over the columns (sectors) that are non-empty in both, minimised over
   the ``N_s`` cyclic shifts, ranks them. The score is ``1 - d``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from dynlcd.baselines import scans_of
from dynlcd.retrieval import Candidates, allowed_mask

__all__ = ["ScanContextConfig", "ScanContext", "scan_context", "ring_key", "column_shift_distance"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ScanContextConfig:
    """Scan Context settings (the paper's: 20 rings, 60 sectors, 80 m; 10 ring-key candidates).

    ``n_candidates`` is raised to the retrieval ``k`` when that is larger, so
    the top-k list is ranked by the column-shift distance throughout.
    """

    n_rings: int = 20
    n_sectors: int = 60
    max_range: float = 80.0
    lidar_height: float = 2.0
    n_candidates: int = 10
    k: int = 100
    exclusion: int = 50
    causal: bool = True


def scan_context(scan: np.ndarray, config: ScanContextConfig = ScanContextConfig()) -> np.ndarray:
    """The ``(n_rings, n_sectors)`` float32 Scan Context of one scan ``(N, 3|4)``."""
    p = np.asarray(scan, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (3, 4):
        raise ValueError(f"scan: expected shape (N, 3) or (N, 4), got {p.shape}")
    r = np.hypot(p[:, 0], p[:, 1])
    keep = (r < config.max_range) & (r > 0)
    r, p = r[keep], p[keep]
    theta = np.mod(np.arctan2(p[:, 1], p[:, 0]), 2 * np.pi)
    ring = np.minimum((r / config.max_range * config.n_rings).astype(np.int64), config.n_rings - 1)
    sector = np.minimum((theta / (2 * np.pi) * config.n_sectors).astype(np.int64), config.n_sectors - 1)
    z = np.maximum(p[:, 2] + config.lidar_height, 0.0)
    out = np.zeros(config.n_rings * config.n_sectors)
    np.maximum.at(out, ring * config.n_sectors + sector, z)
    return out.reshape(config.n_rings, config.n_sectors).astype(np.float32)


def ring_key(sc: np.ndarray) -> np.ndarray:
    """Ring key: occupied fraction of each ring, ``(n_rings,)`` (rotation invariant)."""
    sc = np.asarray(sc)
    if sc.ndim != 2:
        raise ValueError(f"sc: expected shape (n_rings, n_sectors), got {sc.shape}")
    return (sc > 0).mean(axis=1).astype(np.float32)


def column_shift_distance(query: np.ndarray, cands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column-shift distance of a query Scan Context to each candidate.

    Parameters
    ----------
    query : ndarray, shape (R, S)
    cands : ndarray, shape (C, R, S)

    Returns
    -------
    distance : ndarray, shape (C,), in [0, 1] (1 when no column is shared)
    shift : ndarray, shape (C,), int
        The best cyclic shift n (candidate column j + n matches query column j).
    """
    q = np.asarray(query, dtype=np.float64)
    c = np.asarray(cands, dtype=np.float64)
    if q.ndim != 2 or c.ndim != 3 or c.shape[1:] != q.shape:
        raise ValueError(f"cands: expected shape (C, {q.shape[0]}, {q.shape[1]}), got {c.shape}")
    if len(c) > 16:
        parts = [column_shift_distance(q, c[a:a + 16]) for a in range(0, len(c), 16)]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])
    s = q.shape[1]
    qn = np.linalg.norm(q, axis=0)  # (S,)
    cn = np.linalg.norm(c, axis=1)  # (C, S)
    shifts = np.arange(s)
    # candidate columns rolled by every shift: (C, n, R, S)
    idx = (np.arange(s)[None, :] + shifts[:, None]) % s  # (n, S)
    cr = c[:, :, idx]  # (C, R, n, S)
    crn = cn[:, idx]  # (C, n, S)
    dots = np.einsum("rj,crnj->cnj", q, cr)
    both = (qn[None, None] > 0) & (crn > 0)
    cos = np.where(both, dots / np.where(both, qn[None, None] * crn, 1.0), 0.0)
    n_both = both.sum(-1)
    d = np.where(n_both > 0, (both * (1.0 - cos)).sum(-1) / np.maximum(n_both, 1), 1.0)  # (C, n)
    best = d.argmin(1)
    return d[np.arange(len(c)), best], best


class ScanContext:
    """Scan Context retrieval over a sequence of scans."""

    name = "Scan Context"

    def __init__(self, config: ScanContextConfig = ScanContextConfig()):
        self.config = config

    def describe(self, scans) -> np.ndarray:
        """Scan Contexts of every scan: ``(F, n_rings, n_sectors)`` float32."""
        src = scans_of(scans)
        return np.stack([scan_context(src[i], self.config) for i in range(len(src))]) if len(src) else \
            np.zeros((0, self.config.n_rings, self.config.n_sectors), np.float32)

    def retrieve(self, scans=None, *, contexts: np.ndarray | None = None) -> Candidates:
        """Top-k candidates of every frame (causal, with the exclusion window).

        Parameters
        ----------
        scans : dataset or sequence of (N, 3|4) arrays
        contexts : ndarray (F, R, S), optional
            Precomputed :meth:`describe` output.
        """
        cfg = self.config
        sc = self.describe(scans) if contexts is None else np.asarray(contexts)
        n = len(sc)
        keys = np.stack([ring_key(x) for x in sc]) if n else np.zeros((0, cfg.n_rings))
        n_pre = max(cfg.n_candidates, cfg.k)
        idx = np.full((n, cfg.k), -1, np.int64)
        scores = np.full((n, cfg.k), -np.inf)
        ids = np.arange(n)
        for i in range(n):
            allowed = allowed_mask(np.array([i]), ids, cfg.exclusion, cfg.causal)[0]
            pool = np.flatnonzero(allowed)
            if not len(pool):
                continue
            kd = np.linalg.norm(keys[pool] - keys[i], axis=1)
            pre = pool[np.argsort(kd, kind="stable")[:n_pre]]
            d, _ = column_shift_distance(sc[i], sc[pre])
            order = np.lexsort((pre, d))[:cfg.k]
            idx[i, :len(order)] = pre[order]
            scores[i, :len(order)] = 1.0 - d[order]
        return Candidates(idx, scores, ids)
