"""Named score variants for a solved A, and a calibrated confidence.

The paper's decision (Sec. III-B) scores each template *group* by
``sum_i ||a_i^j||_1 / s``: it credits a query frame for any template of the
group, whatever its position, so it ignores the order of the frames. Two
alternatives are reported beside it, never instead of it:

``"paper"``
    As written: one candidate per group, value ``sum_i ||a_i^j||_1 / s``,
    predicted centre the ``|A|``-weighted mean template index inside the group.
``"diagonal"``
    Order-aware: one candidate per starting template ``o``; query frame i is
    credited only for template ``o + round(v i)`` (a straight trajectory of
    velocity v, as in SeqSLAM), value ``sum_i |A[o + round(v i), i]| / s``,
    maximised over the velocities (``velocities=(1.0,)`` is the plain
    diagonal; a ±band gives SeqSLAM's range). Candidates cross group borders,
    so an unaligned query is not penalised.

Either can be turned into a confidence in two ways:

``"raw"``
    The best candidate's value (what the paper thresholds with τ).
``"calibrated"``
    Best minus second best, the second taken outside a window around the
    best (the neighbouring groups for ``"paper"``, ``±window`` templates for
    ``"diagonal"``), as SeqSLAM's uniqueness test does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SCORES", "CONFIDENCES", "Decision", "velocity_band", "candidate_scores", "decide"]

#: Score variants (see the module docstring).
SCORES = ("paper", "diagonal")
#: Confidence variants.
CONFIDENCES = ("raw", "calibrated")


def velocity_band(band: float = 0.0, n: int = 5) -> tuple[float, ...]:
    """Velocities ``1 - band … 1 + band`` (n values; ``band = 0``: just 1)."""
    if not (0 <= band < 1):
        raise ValueError(f"band: expected 0 <= band < 1, got {band}")
    if band == 0:
        return (1.0,)
    return tuple(float(v) for v in np.linspace(1 - band, 1 + band, max(2, int(n))))


@dataclass(frozen=True)
class Decision:
    """Best candidate of one query.

    Attributes
    ----------
    centre : float
        Predicted map position (template index) of the query's centre frame.
    value : float
        The best candidate's score.
    second : float
        Best score outside the exclusion window (0 if none).
    confidence : float
        ``value`` (raw) or ``value - second`` (calibrated).
    """

    centre: float
    value: float
    second: float
    confidence: float


def candidate_scores(absA: np.ndarray, starts: np.ndarray, sizes: np.ndarray, score: str = "paper",
                     velocities=(1.0,)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every candidate's value and predicted centre.

    Parameters
    ----------
    absA : ndarray, shape (n, s), float
        ``|A|``.
    starts, sizes : ndarray, shape (k,), int
        Template groups.
    score : {"paper", "diagonal"}
    velocities : sequence of float
        Trajectory velocities of ``"diagonal"`` (templates per query frame).

    Returns
    -------
    value : ndarray, shape (K,), float64
        K = k groups (``"paper"``) or n starting templates (``"diagonal"``).
    centre : ndarray, shape (K,), float64
        Predicted template index of the query's centre frame.
    anchor : ndarray, shape (K,), float64
        Where the candidate sits, for the exclusion window (group middle, or
        the trajectory's centre).
    """
    n, s = absA.shape
    if score == "paper":
        per_t = absA.sum(axis=1)  # (n,)
        value = np.add.reduceat(per_t, starts) / s
        pos = np.arange(n, dtype=float)
        wsum = np.add.reduceat(per_t * pos, starts)
        mid = starts + (sizes - 1) / 2.0
        centre = np.where(value > 0, wsum / np.maximum(value * s, 1e-300), mid)
        return value, centre, mid.astype(float)
    if score == "diagonal":
        vs = np.asarray(list(velocities), dtype=float)
        if vs.size == 0 or np.any(vs <= 0):
            raise ValueError(f"velocities: expected positive values, got {list(velocities)}")
        i = np.arange(s)
        o = np.arange(n)
        best = np.full(n, -np.inf)
        centre = np.zeros(n)
        padded = np.vstack([absA, np.zeros((1, s))])
        for v in vs:
            rows = o[:, None] + np.rint(v * i)[None, :].astype(np.intp)  # (n, s)
            rows = np.where(rows < n, rows, n)
            val = padded[rows, i[None, :]].sum(axis=1) / s
            better = val > best
            best = np.where(better, val, best)
            centre = np.where(better, o + v * (s - 1) / 2.0, centre)
        return best, centre, centre.copy()
    raise ValueError(f"score: expected one of {SCORES}, got {score!r}")


def decide(value: np.ndarray, centre: np.ndarray, anchor: np.ndarray, confidence: str = "raw", *,
           window: float) -> Decision:
    """The best candidate and its confidence.

    Parameters
    ----------
    value, centre, anchor : ndarray, shape (K,)
        From :func:`candidate_scores`.
    confidence : {"raw", "calibrated"}
    window : float
        Candidates whose anchor is within ``window`` templates of the best
        one's are neighbours, not rivals (calibrated confidence only): use
        ``1.5 * group_len`` for ``"paper"`` (the adjacent groups) and the
        sequence length for ``"diagonal"``.
    """
    if confidence not in CONFIDENCES:
        raise ValueError(f"confidence: expected one of {CONFIDENCES}, got {confidence!r}")
    j = int(np.argmax(value))
    best, c = float(value[j]), float(centre[j])
    rest = np.abs(anchor - anchor[j]) > window
    second = float(value[rest].max()) if rest.any() else 0.0
    second = max(second, 0.0)
    conf = best if confidence == "raw" else best - second
    return Decision(c, best, second, conf)
