"""Evaluating a detector / descriptor under a known homography (repeatability, matching score).

One protocol for every extractor: points are mapped with
:func:`dynlcd.features.matching.apply_homography` (the mapping that
:func:`~dynlcd.features.matching.transfer_errors` measures against), only
points whose image falls inside the other image count (the common region),
and a score is a count over ``min(n1, n2)`` in that region (a simplified
version of Mikolajczyk et al.'s criterion, position only).
"""

from __future__ import annotations

import numpy as np

from dynlcd.features.base import Features
from dynlcd.features.matching import apply_homography, mutual_nn

__all__ = ["warp_homography", "apply_homography", "repeatability", "matching_score"]


def warp_homography(kind: str, value: float, shape: tuple[int, int]) -> np.ndarray:
    """A 3x3 homography about the image centre for a named change.

    Parameters
    ----------
    kind : {"rotation", "scale", "viewpoint", "identity"}
        ``value`` is degrees for "rotation", a zoom factor for "scale", and for
        "viewpoint" the perspective strength (fraction of the width by which
        the top edge shrinks, e.g. 0.2).
    shape : (H, W)

    Returns
    -------
    ndarray, shape (3, 3), float64
        Maps ``(x, y, 1)`` of the original to the warped image.
    """
    h, w = shape[:2]
    cx, cy = (w - 1) / 2, (h - 1) / 2
    T = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1.0]])
    Ti = np.array([[1, 0, cx], [0, 1, cy], [0, 0, 1.0]])
    if kind == "identity":
        M = np.eye(3)
    elif kind == "rotation":
        a = np.deg2rad(value)
        M = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    elif kind == "scale":
        if value <= 0:
            raise ValueError(f"value: a scale factor must be > 0, got {value}")
        M = np.diag([value, value, 1.0])
    elif kind == "viewpoint":
        # shrink the top edge by `value` of the width: a camera turning about a horizontal axis
        import cv2

        src = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=np.float32)
        d = value * w / 2
        dst = np.array([[d, 0], [w - 1 - d, 0], [w - 1, h - 1], [0, h - 1]], dtype=np.float32)
        return cv2.getPerspectiveTransform(src, dst).astype(np.float64)
    else:
        raise ValueError(f"kind: expected 'rotation', 'scale', 'viewpoint' or 'identity', got {kind!r}")
    return Ti @ M @ T


def _inside(xy, shape):
    h, w = shape[:2]
    return (xy[:, 0] >= 0) & (xy[:, 0] <= w - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= h - 1)


def repeatability(kp1: np.ndarray, kp2: np.ndarray, H: np.ndarray, shape1, shape2, tol: float = 2.5) -> float:
    """Fraction of keypoints re-detected under a known homography.

    Keypoints of image 1 are mapped by ``H`` into image 2; the score is the
    number of points of image 1 (in the common region) with a point of image 2
    within ``tol`` pixels, over ``min(n1, n2)`` in the common region. NaN if
    either image has no keypoint there.

    Parameters
    ----------
    kp1 : ndarray, shape (N1, 2)
    kp2 : ndarray, shape (N2, 2)
    H : ndarray, shape (3, 3)
        Image 1 -> image 2.
    shape1, shape2 : (H, W)
    tol : float
        Pixels.
    """
    kp1, kp2 = np.asarray(kp1, np.float64).reshape(-1, 2), np.asarray(kp2, np.float64).reshape(-1, 2)
    in1 = kp1[_inside(apply_homography(H, kp1), shape2)]
    in2 = kp2[_inside(apply_homography(np.linalg.inv(H), kp2), shape1)]
    n = min(len(in1), len(in2))
    if n == 0:
        return float("nan")
    from scipy.spatial import cKDTree

    d, _ = cKDTree(in2).query(apply_homography(H, in1), k=1)
    return float(min((d <= tol).sum(), n) / n)


def matching_score(f1: Features, f2: Features, H: np.ndarray, shape1, shape2, tol: float = 2.5) -> float:
    """Fraction of keypoints whose mutual-nearest descriptor match is geometrically correct.

    Mutual nearest neighbours in descriptor space between the keypoints of
    the common region; a match is correct when the mapped position of the
    first lies within ``tol`` pixels of the second. Score = correct matches
    over ``min(n1, n2)`` in the common region (NaN if empty).
    """
    k1, k2 = f1.keypoints.astype(np.float64), f2.keypoints.astype(np.float64)
    s1 = _inside(apply_homography(H, k1), shape2)
    s2 = _inside(apply_homography(np.linalg.inv(H), k2), shape1)
    n = min(s1.sum(), s2.sum())
    if n == 0:
        return float("nan")
    d1, d2 = f1.descriptors[s1], f2.descriptors[s2]
    if d1.shape[1] != d2.shape[1]:
        raise ValueError("f1, f2: descriptors of different sizes")
    pairs = mutual_nn(d1, d2)
    m = apply_homography(H, k1[s1][pairs[:, 0]])
    ok = np.linalg.norm(m - k2[s2][pairs[:, 1]], axis=1) <= tol
    return float(ok.sum() / n)
