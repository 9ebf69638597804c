"""The decision of Sec. III-B and the template update."""

from __future__ import annotations

import numpy as np

from dynlcd.roms.core import _as_matrix, check_groups

__all__ = ["group_scores", "detect_loop", "update_templates"]




def group_scores(A, groups) -> np.ndarray:
    """The decision statistic of Sec. III-B: ``sum_i ||a_i^j||_1 / s`` for every group j.

    Parameters
    ----------
    A : array_like, shape (n, s), float
    groups : array_like, shape (n,), int

    Returns
    -------
    ndarray, shape (k,), float64
        One score per group, groups in order of appearance.
    """
    A = _as_matrix(A, "A")
    starts, _ = check_groups(groups, A.shape[0])
    return _group_scores(np.abs(A), starts)


def _group_scores(absA: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """:func:`group_scores` on ``|A|`` with checked group starts (no validation, for loops)."""
    return np.add.reduceat(absA, starts, axis=0).sum(axis=1) / absA.shape[1]


def detect_loop(A, groups, tau: float) -> tuple[int, float]:
    """Apply the decision rule: the best group if its score reaches ``tau``.

    Returns
    -------
    group : int
        Id (value in ``groups``) of the best-scoring group, or -1 when its
        score is below ``tau`` (no loop).
    score : float
        The best group's score.
    """
    scores = group_scores(A, groups)
    starts, _ = check_groups(groups, np.asarray(A).shape[0])
    j = int(np.argmax(scores))
    gid = int(np.asarray(groups)[starts[j]])
    return (gid if scores[j] >= tau else -1), float(scores[j])


def update_templates(D, groups, B, group_id: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Template update ``D <- [D, B]``: the processed query becomes a new group.

    Parameters
    ----------
    D : array_like, shape (m, n), float
    groups : array_like, shape (n,), int
    B : array_like, shape (m, s), float
    group_id : int, optional
        Id of the new group (default: max existing id + 1).

    Returns
    -------
    D : ndarray, shape (m, n + s), float64
    groups : ndarray, shape (n + s,), int64
    """
    D = _as_matrix(D, "D")
    B = _as_matrix(B, "B")
    if B.shape[0] != D.shape[0]:
        raise ValueError(f"B: expected {D.shape[0]} rows, got shape {B.shape}")
    check_groups(groups, D.shape[1])
    g = np.asarray(groups, dtype=np.int64)
    new = int(g.max()) + 1 if group_id is None else int(group_id)
    if new in set(g.tolist()):
        raise ValueError(f"group_id: {new} is already used by an existing group")
    return np.hstack([D, B]), np.concatenate([g, np.full(B.shape[1], new, dtype=np.int64)])

