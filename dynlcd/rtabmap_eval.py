"""The per-frame result of the RTAB-Map-style detector and how it is scored against a ground truth.

:class:`LcdResult` holds one row per processed frame (:meth:`dynlcd.rtabmap.RtabmapDetector.run`).
A hypothesis is a *location*, named by its first frame. With rehearsal
(``Mem/RehearsalSimilarity``) a location can stand for several consecutive
frames merged into it; ``map_location`` says which location every mapped
frame belongs to, and a hypothesis counts as a true loop when any frame of
its location is a true match of the query (:meth:`LcdResult.outcome`).
:func:`traversals_truth` writes the truth of a reference traversal followed
by a query traversal as one sequence.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["LcdResult", "traversals_truth"]


def _default_config():
    from dynlcd.rtabmap import RtabmapConfig

    return RtabmapConfig()


@dataclass
class LcdResult:
    """Per-frame output of :meth:`dynlcd.rtabmap.RtabmapDetector.run`.

    Attributes
    ----------
    hypothesis : ndarray (T,), int64
        First frame of the WM location of highest posterior (``-1``: no
        search, e.g. WM empty or a bad signature).
    score : ndarray (T,), float64
        The acceptance statistic (``"rtabmap"``: 1 - p(new); ``"max"``: the
        hypothesis' posterior; 0 when nothing was searched): the score to
        threshold for PR curves.
    accepted : ndarray (T,), bool
        ``score >= loop_threshold`` (and the other checks passed).
    p_new : ndarray (T,), float64
        Posterior of "new location".
    wm_size, ltm_size : ndarray (T,), int64
    n_words : ndarray (T,), int64
        Vocabulary size after the frame.
    seconds : ndarray (T,), float64
        Update time (quantisation + filter + memory), descriptor extraction excluded.
    p_best : ndarray (T,), float64
        Posterior of the hypothesis alone.
    bad : ndarray (T,), bool
        Bad signature (``Kp/BadSignRatio``): too few descriptors, no words, no search.
    merged : ndarray (T,), bool
        Rehearsed into the previous location (``Mem/RehearsalSimilarity``).
    location : ndarray (T,), int64
        First frame of the location the frame belongs to (``-1`` in localisation mode).
    map_location : ndarray (M,), int64
        For every frame the map holds after the run, the first frame of its location.
    n_descriptors : ndarray (T,), int64
        Descriptors of each image after ``Kp/MaxFeatures``.
    """

    hypothesis: np.ndarray
    score: np.ndarray
    accepted: np.ndarray
    p_new: np.ndarray
    wm_size: np.ndarray
    ltm_size: np.ndarray
    n_words: np.ndarray
    seconds: np.ndarray
    config: Any = field(default_factory=_default_config)
    p_best: np.ndarray | None = None
    bad: np.ndarray | None = None
    merged: np.ndarray | None = None
    location: np.ndarray | None = None
    map_location: np.ndarray | None = None
    n_descriptors: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.hypothesis)

    def _representative(self, truth, f: np.ndarray) -> np.ndarray:
        """Per evaluated frame, the frame of its hypothesis' location that is a true match if any, else the hypothesis."""
        h = self.hypothesis[f].copy()
        ml = self.map_location
        if ml is None or len(ml) == 0 or np.all(ml == np.arange(len(ml))):
            return h  # one frame per location
        members: dict[int, np.ndarray] = {}
        for k, (q, loc) in enumerate(zip(f.tolist(), h.tolist(), strict=True)):
            if loc < 0:
                continue
            m = members.get(loc)
            if m is None:
                m = members[loc] = np.flatnonzero(ml == loc)
            if len(m) > 1:
                hit = m[np.asarray(truth.is_match(np.full(len(m), q), m), bool)] if hasattr(truth, "is_match") else \
                    m[np.asarray(truth, bool)[q, m]]
                if len(hit):
                    h[k] = hit[0]
        return h

    def outcome(self, truth, frames=None):
        """Per-frame metric inputs (see :mod:`dynlcd.metrics`).

        Parameters
        ----------
        truth : LoopTruth or (T, R) bool matrix
            True matches of the processed frames (rows) among the map's frames (columns).
        frames : array_like of int, optional
            Frames to evaluate (e.g. a validation or test part); default all.

        Returns
        -------
        scores (F,) float64, correct (F,) bool, has_loop (F,) bool
            Scores are ``-inf`` where nothing was searched. ``correct``: some
            frame of the hypothesis' location is a true match.
        """
        from dynlcd import metrics

        f = np.arange(len(self)) if frames is None else np.asarray(frames, dtype=np.int64)
        return metrics.per_query(self._representative(truth, f), self.score[f], truth, queries=f)

    def evaluate(self, truth, frames=None) -> dict:
        """Precision at the acceptance threshold (the paper's measure), recall at 100 %
        precision, AP and counts over ``frames``.

        Precision counts accepted loops only: a frame whose hypothesis was
        rejected by ``verify`` does not count, whatever its score.
        """
        from dynlcd import metrics

        s, c, h = self.outcome(truth, frames)
        f = np.arange(len(self)) if frames is None else np.asarray(frames, dtype=np.int64)
        acc = self.accepted[f]
        tp, fp = int((acc & c).sum()), int((acc & ~c).sum())
        bad = int(self.bad[f].sum()) if self.bad is not None else 0
        return dict(
            precision=tp / (tp + fp) if tp + fp else float("nan"),
            recall=tp / h.sum() if h.sum() else float("nan"),
            recall_at_full_precision=metrics.recall_at_full_precision(s, c, h),
            average_precision=metrics.average_precision(s, c, h),
            n_accepted=int(acc.sum()), tp=tp, fp=fp, n_frames=int(len(f)), n_loops=int(h.sum()), n_bad=bad,
        )


def traversals_truth(truth, n_ref: int | None = None):
    """Truth for one sequence made of a reference traversal followed by a query traversal.

    Parameters
    ----------
    truth : LoopTruth
        ``(n_query, n_ref)`` matches of query frame i to reference frames.
    n_ref : int, optional
        Reference length (default ``truth.shape[1]``).

    Returns
    -------
    LoopTruth
        ``(n_ref + n_query, n_ref + n_query)``: frame ``n_ref + i`` matches the
        reference frames of query i; reference frames match nothing (they
        come first, so a causal detector cannot close a loop there).
    """
    from dynlcd.groundtruth import LoopTruth

    nq, nr = truth.shape
    nr = nr if n_ref is None else int(n_ref)
    pairs = np.asarray(truth.pairs, dtype=np.int64).reshape(-1, 2).copy()
    pairs[:, 0] += nr
    n = nr + nq
    conv = dict(truth.convention)
    conv["layout"] = f"reference ({nr}) then query ({nq}) as one sequence"
    return LoopTruth.from_pairs((n, n), pairs, conv)
