"""Matching local descriptors: mutual nearest neighbours, the ratio test,
and the fundamental-matrix check used to measure matching quality.

Distances are Euclidean between descriptor rows (for unit rows,
``d^2 = 2 - 2 cos``). Everything works on float descriptors ``(N, D)``;
binary descriptors (ORB) are matched by OpenCV in the notebooks.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "pairwise_distances",
    "mutual_nn",
    "ratio_test",
    "fundamental_inliers",
    "verified_matches",
    "fundamental_from_motion",
    "epipolar_distances",
    "transfer_errors",
    "apply_homography",
]

# Rows of d1 handled at a time, so a 20k x 20k problem never builds the full matrix.
_CHUNK = 4096


def _check_desc(d1, d2):
    from dynlcd._checks import as_array

    d1 = as_array(d1, "d1", shape=(None, None), kinds="fiu")
    d2 = as_array(d2, "d2", shape=(None, None), kinds="fiu")
    if d1.shape[1] != d2.shape[1]:
        raise ValueError(f"d1, d2: descriptor sizes differ, got {d1.shape} and {d2.shape}")
    return d1.astype(np.float32, copy=False), d2.astype(np.float32, copy=False)


def pairwise_distances(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Euclidean distances between the rows of ``d1 (N, D)`` and ``d2 (M, D)``: ``(N, M)`` float32."""
    d1, d2 = _check_desc(d1, d2)
    sq = (d1 * d1).sum(1)[:, None] + (d2 * d2).sum(1)[None, :] - 2.0 * (d1 @ d2.T)
    return np.sqrt(np.maximum(sq, 0.0, out=sq), out=sq)


def _two_nearest(d1, d2, second_needed: bool = True):
    """For each row of d1: index and distance of its nearest and second-nearest row of d2.

    With ``second_needed=False`` the second distances are left at inf (no partition: mutual NN alone).
    """
    n = len(d1)
    idx = np.empty(n, np.int64)
    best = np.empty(n, np.float32)
    second = np.full(n, np.inf, np.float32)
    col_best = np.full(len(d2), np.inf, np.float32)
    col_idx = np.zeros(len(d2), np.int64)
    for s in range(0, n, _CHUNK):
        dist = pairwise_distances(d1[s : s + _CHUNK], d2)
        rows = np.arange(len(dist))
        j = np.argmin(dist, axis=1)
        idx[s : s + _CHUNK] = j
        best[s : s + _CHUNK] = dist[rows, j]
        if second_needed and dist.shape[1] > 1:
            part = np.partition(dist, 1, axis=1)
            second[s : s + _CHUNK] = part[:, 1]
        # nearest row of d1 for every column, over all chunks (first index wins ties)
        i = np.argmin(dist, axis=0)
        v = dist[i, np.arange(dist.shape[1])]
        better = v < col_best
        col_best[better] = v[better]
        col_idx[better] = i[better] + s
    return idx, best, second, col_idx


def mutual_nn(
    d1: np.ndarray,
    d2: np.ndarray,
    *,
    max_distance: float | None = None,
    ratio: float | None = None,
    return_distances: bool = False,
):
    """Mutual nearest-neighbour matches.

    ``(i, j)`` is a match when row j of ``d2`` is the nearest to row i of
    ``d1`` and row i is the nearest to row j.

    Parameters
    ----------
    d1 : ndarray, shape (N, D)
    d2 : ndarray, shape (M, D)
    max_distance : float, optional
        Also drop matches farther than this.
    ratio : float, optional
        Also apply Lowe's ratio test (nearest / second nearest < ratio).
    return_distances : bool
        Also return the distance of each match.

    Returns
    -------
    matches : ndarray, shape (K, 2), int64
        Index pairs ``(i, j)``, sorted by i.
    distances : ndarray, shape (K,), float32
        Only when ``return_distances``.
    """
    d1, d2 = _check_desc(d1, d2)
    if len(d1) == 0 or len(d2) == 0:
        out = np.zeros((0, 2), np.int64)
        return (out, np.zeros(0, np.float32)) if return_distances else out
    j, best, second, back = _two_nearest(d1, d2, ratio is not None)
    keep = back[j] == np.arange(len(d1))
    if max_distance is not None:
        keep &= best <= max_distance
    if ratio is not None:
        keep &= best < ratio * second
    i = np.nonzero(keep)[0]
    matches = np.stack([i, j[i]], axis=1).astype(np.int64)
    return (matches, best[i]) if return_distances else matches


def ratio_test(d1: np.ndarray, d2: np.ndarray, ratio: float = 0.8, *, return_distances: bool = False):
    """Lowe's ratio test: keep ``(i, nn(i))`` when nearest < ``ratio`` x second nearest.

    Parameters
    ----------
    d1 : ndarray, shape (N, D)
    d2 : ndarray, shape (M, D), M >= 2 for any match to pass
    ratio : float in (0, 1]

    Returns
    -------
    matches : ndarray, shape (K, 2), int64 (and distances (K,) float32 if asked)
    """
    if not 0 < ratio <= 1:
        raise ValueError(f"ratio: expected a value in (0, 1], got {ratio}")
    d1, d2 = _check_desc(d1, d2)
    if len(d1) == 0 or len(d2) < 2:
        out = np.zeros((0, 2), np.int64)
        return (out, np.zeros(0, np.float32)) if return_distances else out
    j, best, second, _ = _two_nearest(d1, d2)
    i = np.nonzero(best < ratio * second)[0]
    matches = np.stack([i, j[i]], axis=1).astype(np.int64)
    return (matches, best[i]) if return_distances else matches


def fundamental_inliers(
    pts1: np.ndarray,
    pts2: np.ndarray,
    *,
    threshold: float = 1.0,
    confidence: float = 0.999,
    seed: int = 0,
) -> np.ndarray:
    """Which matched points agree with one fundamental matrix (OpenCV RANSAC).

    Parameters
    ----------
    pts1, pts2 : ndarray, shape (K, 2)
        Matched pixel locations in the two images.
    threshold : float
        Maximum distance in pixels from a point to its epipolar line.
    confidence : float
        RANSAC confidence.
    seed : int
        Seeds OpenCV's RNG, so the result is repeatable.

    Returns
    -------
    ndarray, shape (K,), bool
        All False when fewer than 8 matches or no model is found.
    """
    import cv2

    pts1 = np.asarray(pts1, np.float64)
    pts2 = np.asarray(pts2, np.float64)
    if pts1.ndim != 2 or pts1.shape[1] != 2 or pts1.shape != pts2.shape:
        raise ValueError(f"pts1, pts2: expected two arrays of shape (K, 2), got {pts1.shape} and {pts2.shape}")
    if len(pts1) < 8:
        return np.zeros(len(pts1), bool)
    cv2.setRNGSeed(int(seed))
    F, mask = cv2.findFundamentalMat(pts1, pts2, cv2.FM_RANSAC, float(threshold), float(confidence))
    if F is None or mask is None:
        return np.zeros(len(pts1), bool)
    return mask.ravel().astype(bool)


def verified_matches(f1, f2, *, threshold: float = 1.0, ratio: float | None = None, seed: int = 0):
    """Mutual-NN matches between two :class:`~dynlcd.features.base.Features`, checked by a fundamental matrix.

    The inlier ratio ``inliers.mean()`` measures matching quality on an
    image pair of a static scene.

    Parameters
    ----------
    f1, f2 : Features
    threshold : float
        Epipolar distance in pixels (see :func:`fundamental_inliers`).
    ratio : float, optional
        Also apply the ratio test in :func:`mutual_nn`.

    Returns
    -------
    matches : ndarray, shape (K, 2), int64
    inliers : ndarray, shape (K,), bool
    """
    m = mutual_nn(f1.descriptors, f2.descriptors, ratio=ratio)
    inl = fundamental_inliers(f1.keypoints[m[:, 0]], f2.keypoints[m[:, 1]], threshold=threshold, seed=seed)
    return m, inl


# ------------------------------------------------- checks against known geometry


def fundamental_from_motion(K: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Fundamental matrix of a camera ``K`` moved by ``X2 = R X1 + t``.

    Parameters
    ----------
    K : ndarray, shape (3, 3)
        Intrinsics of both views.
    R : ndarray, shape (3, 3); t : ndarray, shape (3,)
        Maps points from camera 1 coordinates to camera 2 coordinates.

    Returns
    -------
    ndarray, shape (3, 3), float64
        ``F`` with ``x2^T F x1 = 0`` for homogeneous pixels, scaled to unit
        Frobenius norm.
    """
    K = np.asarray(K, float)
    R = np.asarray(R, float)
    t = np.asarray(t, float).reshape(-1)
    if K.shape != (3, 3) or R.shape != (3, 3) or t.shape != (3,):
        raise ValueError(f"K, R, t: expected shapes (3, 3), (3, 3), (3,), got {K.shape}, {R.shape}, {t.shape}")
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    Kinv = np.linalg.inv(K)
    F = Kinv.T @ tx @ R @ Kinv
    return F / np.linalg.norm(F)


def epipolar_distances(pts1: np.ndarray, pts2: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Distance in pixels of each match to its epipolar lines, the larger of the two images.

    Parameters
    ----------
    pts1, pts2 : ndarray, shape (K, 2)
    F : ndarray, shape (3, 3), with ``x2^T F x1 = 0``

    Returns
    -------
    ndarray, shape (K,), float64
    """
    pts1 = np.asarray(pts1, float)
    pts2 = np.asarray(pts2, float)
    if pts1.ndim != 2 or pts1.shape[1] != 2 or pts1.shape != pts2.shape:
        raise ValueError(f"pts1, pts2: expected two arrays of shape (K, 2), got {pts1.shape} and {pts2.shape}")
    x1 = np.c_[pts1, np.ones(len(pts1))]
    x2 = np.c_[pts2, np.ones(len(pts2))]
    l2 = x1 @ np.asarray(F, float).T  # lines in image 2
    l1 = x2 @ np.asarray(F, float)  # lines in image 1
    alg = np.abs((x2 * l2).sum(1))
    d2 = alg / np.maximum(np.hypot(l2[:, 0], l2[:, 1]), 1e-300)
    d1 = alg / np.maximum(np.hypot(l1[:, 0], l1[:, 1]), 1e-300)
    return np.maximum(d1, d2)


def transfer_errors(pts1: np.ndarray, pts2: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Pixel distance between ``A`` applied to ``pts1`` and ``pts2`` (e.g. BEV images under a known motion).

    Parameters
    ----------
    pts1, pts2 : ndarray, shape (K, 2)
    A : ndarray, shape (3, 3)
        Homogeneous 2-D transform from image 1 pixels to image 2 pixels.

    Returns
    -------
    ndarray, shape (K,), float64
    """
    pts1 = np.asarray(pts1, float)
    pts2 = np.asarray(pts2, float)
    A = np.asarray(A, float)
    if pts1.ndim != 2 or pts1.shape[1] != 2 or pts1.shape != pts2.shape or A.shape != (3, 3):
        raise ValueError(f"pts1, pts2, A: expected (K, 2), (K, 2), (3, 3), got {pts1.shape}, {pts2.shape}, {A.shape}")
    return np.linalg.norm(apply_homography(A, pts1) - pts2, axis=1)


def apply_homography(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Map points by a 3x3 homogeneous 2-D transform.

    Parameters
    ----------
    H : ndarray, shape (3, 3)
    xy : ndarray, shape (N, 2)

    Returns
    -------
    ndarray, shape (N, 2), float64
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    H = np.asarray(H, dtype=np.float64)
    if H.shape != (3, 3):
        raise ValueError(f"H: expected shape (3, 3), got {H.shape}")
    p = np.c_[xy, np.ones(len(xy))] @ H.T
    return p[:, :2] / p[:, 2:3]
