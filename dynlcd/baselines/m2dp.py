"""M2DP (He, Wang & Zhang, IROS 2016) through the ``m2dp`` PyPI package.

The package's ``M2DP(cloud)`` returns the 192-D descriptor ``[u_0, v_0]``
(first left and right singular vectors of the 64 x 128 signature matrix).
An SVD fixes ``u_0, v_0`` only up to a joint sign, so two scans of the same
place can come out as ``d`` and ``-d``; with ``fix_sign=True`` (our default)
we flip the pair so that the entry of ``u_0`` largest in magnitude is
positive. Scans are randomly subsampled (seeded) to ``max_points`` for
speed. Retrieval is cosine similarity (the descriptor has a fixed norm
sqrt(2), so this ranks like the paper's L2 distance).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dynlcd.baselines import scans_of
from dynlcd.retrieval import Candidates, search

__all__ = ["M2DPConfig", "M2DPBaseline", "m2dp_descriptor"]


@dataclass(frozen=True)
class M2DPConfig:
    """M2DP settings (the package fixes the paper's 4 x 16 planes, 16 x 8 bins)."""

    max_points: int = 20000
    fix_sign: bool = True
    seed: int = 0
    k: int = 100
    exclusion: int = 50
    causal: bool = True


def m2dp_descriptor(scan: np.ndarray, config: M2DPConfig = M2DPConfig()) -> np.ndarray:
    """The 192-D M2DP descriptor of one scan ``(N, 3|4)`` (float64)."""
    from m2dp import M2DP

    p = np.asarray(scan, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (3, 4):
        raise ValueError(f"scan: expected shape (N, 3) or (N, 4), got {p.shape}")
    p = p[:, :3]
    if len(p) < 10:
        raise ValueError(f"scan: M2DP needs at least 10 points, got {len(p)}")
    if len(p) > config.max_points:
        rng = np.random.default_rng(config.seed)
        p = p[np.sort(rng.choice(len(p), config.max_points, replace=False))]
    d, _ = M2DP(p)
    d = np.asarray(d, dtype=np.float64)
    if config.fix_sign:
        u = d[:64]
        if u[np.argmax(np.abs(u))] < 0:
            d = -d
    return d


class M2DPBaseline:
    """M2DP descriptors and cosine retrieval over a sequence of scans."""

    name = "M2DP"

    def __init__(self, config: M2DPConfig = M2DPConfig()):
        self.config = config

    def describe(self, scans) -> np.ndarray:
        """``(F, 192)`` float64."""
        src = scans_of(scans)
        return np.stack([m2dp_descriptor(src[i], self.config) for i in range(len(src))])

    def retrieve(self, scans=None, *, descriptors: np.ndarray | None = None) -> Candidates:
        d = self.describe(scans) if descriptors is None else descriptors
        c = self.config
        return search(d, k=c.k, exclusion=c.exclusion, causal=c.causal)
