"""Why the seed-001 baseline hardly recognises places (issue 29), and the bands of the paper's regime.

Seed 001 measures a NetVLAD baseline at AP 0.895 on KITTI-360 00 before it
asks whether dynamic-object suppression helps. A benchmark whose baseline
sits at AP 0.04-0.07 cannot answer that question, so this module asks first
*where* the baseline fails, stage by stage, on towns without traffic, and
then judges a benchmark against bands written down before it was measured.

Regime bands (:data:`REGIME_BANDS`, fixed before any regime preset was run)

- ``similarity_ap``: AP of the top-1 NetVLAD similarity, no traffic, pooled
  over the towns: at least 0.85;
- ``top5``: share of loop queries whose true place is among the first 5
  retrieved: at least 0.90;
- ``wrong_verified``: share of non-loop queries whose best candidate passes
  the geometric check at :data:`REGIME_INLIERS` inliers: at most 0.02;
- ``unrelated_inliers``: the median and the 90th percentile of the RANSAC
  inliers of unrelated synthetic pairs (more than 100 m apart) lie inside
  the range (min-max) of the real unrelated KITTI pairs
  (``dynlcd.experiments.calibration.REAL_PAIRS``);
- ``ground_roughness``: the median residual of the ground returns about their
  plane (:func:`dynlcd.experiments.calibration.ground_roughness`) is
  0.75-1.3 x the real scans' median;
- ``reverse_share``: the share of loop queries whose nearest true match was
  driven the other way is at most the largest such share among KITTI
  sequences 00, 02, 05, 06, 07 and 09 (08, almost all reverse, is the
  project's reverse-loop test case, not a street's typical revisit);
- ``spacing``: the median distance between frames is 0.75-1.3 x KITTI 00's.

The calibration bands of :data:`dynlcd.experiments.calibration.BANDS` stay
in force for every regime preset as well.
"""

from __future__ import annotations

import logging
import math

import numpy as np

__all__ = ["REAL_SEQUENCES", "REGIME_BANDS", "REGIME_INLIERS", "judge"]

log = logging.getLogger(__name__)

#: The regime bands: name -> (kind, low, high). ``"min"``: value >= low; ``"max"``: value <= high;
#: ``"ratio"``: low <= synthetic / real <= high; ``"range"``: low and high are the real min and max.
REGIME_BANDS: dict[str, tuple[str, float, float]] = {
    "similarity_ap": ("min", 0.85, math.inf),
    "top5": ("min", 0.90, math.inf),
    "wrong_verified": ("max", -math.inf, 0.02),
    "unrelated_inliers": ("range", math.nan, math.nan),
    "ground_roughness": ("ratio", 0.75, 1.3),
    "reverse_share": ("max", -math.inf, math.nan),
    "spacing": ("ratio", 0.75, 1.3),
}

#: Minimum RANSAC inliers at which ``wrong_verified`` is judged: the pipelines' own acceptance
#: (``PipelineConfig.ransac.min_inliers``) and Table 3's first threshold.
REGIME_INLIERS = 25

#: KITTI odometry sequences whose revisits bound ``reverse_share`` (08 excluded, see the module docstring).
REAL_SEQUENCES = ("00", "02", "05", "06", "07", "09")


def judge(name: str, value, real=None) -> bool | None:
    """Whether ``value`` is inside the regime band ``name`` (None: not judged, e.g. no real data).

    Parameters
    ----------
    name : str
        A key of :data:`REGIME_BANDS`.
    value : float or (float, float)
        The synthetic value; for ``"unrelated_inliers"`` the (median, 90th percentile) pair.
    real : float, (float, float) or None
        The real reference: the real median for ``"ratio"`` bands, the (min, max) of the real
        pairs for ``"range"``, the real bound for ``"reverse_share"``; unused for the others.
    """
    if name not in REGIME_BANDS:
        raise ValueError(f"name: expected one of {sorted(REGIME_BANDS)}, got {name!r}")
    kind, lo, hi = REGIME_BANDS[name]
    if kind == "range":
        if real is None:
            return None
        (rlo, rhi), vals = real, np.atleast_1d(np.asarray(value, float))
        if not (np.isfinite(vals).all() and np.isfinite([rlo, rhi]).all()):
            return None
        return bool(((vals >= rlo) & (vals <= rhi)).all())
    v = float(value)
    if not math.isfinite(v):
        return None
    if kind == "ratio":
        if real is None or not math.isfinite(float(real)) or float(real) <= 0:
            return None
        return bool(lo <= v / float(real) <= hi)
    if kind == "max" and math.isnan(hi):
        if real is None or not math.isfinite(float(real)):
            return None
        hi = float(real)
    return bool(lo <= v <= hi) if kind == "max" else bool(v >= lo)
