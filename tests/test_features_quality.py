"""Matching quality on real data: KITTI 00 frames 000000 -> 000001 (grey, 1241 x 376).

Mutual-nearest-neighbour matches are verified by a fundamental matrix
(OpenCV RANSAC, 1 px epipolar distance, seed 0); the inlier ratio is the
fraction of matches that agree with one epipolar geometry.

Floors, and why. The car moves 0.86 m forward between the two frames (ground
truth poses), a small baseline on a static scene, so a good descriptor
should match most keypoints correctly. OpenCV SIFT with the same matcher and
RANSAC, the classical reference, is at about 0.7 on this pair (see
notebooks/20_features); we expect ALIKE (a learnt descriptor) to do at least
as well and set its floor at 0.65 (0.05 of margin below SIFT for RANSAC
randomness and float differences across machines). The built-in extractor
(single-scale corners + gradient histograms) is expected at about ORB's level
(0.6 here) and gets a floor of 0.55. A control with shuffled matches,
measured alongside, must stay below 0.1 (a random pair lies within 1 px of
an epipolar line a few percent of the time): the metric must tell correct
matches from chance. Measured when the floors were set: ALIKE-t 0.84,
ALIKE-n 0.86, builtin 0.84, shuffled about 0.02.
"""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd.features import alike_available, get_extractor
from dynlcd.features.matching import fundamental_inliers, verified_matches

ALIKE_FLOOR = 0.65
BUILTIN_FLOOR = 0.55
CHANCE_CEILING = 0.1


@pytest.fixture(scope="module")
def pair(shared_data):
    import cv2

    d = shared_data / "kitti/odometry/dataset/sequences/00/image_0"
    if not (d / "000001.png").is_file():
        pytest.skip(f"KITTI frames not found in {d}")
    a = cv2.imread(str(d / "000000.png"), cv2.IMREAD_GRAYSCALE)
    b = cv2.imread(str(d / "000001.png"), cv2.IMREAD_GRAYSCALE)
    assert a.shape == b.shape == (376, 1241)
    return a, b


def _check(ex, pair, floor):
    a, b = pair
    f1, f2 = ex.extract(a), ex.extract(b)
    m, inl = verified_matches(f1, f2, threshold=1.0, seed=0)
    assert len(m) >= 300, f"{ex.name}: only {len(m)} mutual-NN matches"
    ratio = inl.mean()
    # chance: the same keypoints paired at random
    rng = np.random.default_rng(0)
    shuffled = fundamental_inliers(f1.keypoints[m[:, 0]], f2.keypoints[rng.permutation(m[:, 1])], seed=0).mean()
    assert shuffled < CHANCE_CEILING, f"{ex.name}: shuffled matches give {shuffled:.3f}"
    assert ratio >= floor, f"{ex.name}: inlier ratio {ratio:.3f} below the floor {floor}"
    return ratio


@pytest.mark.parametrize("variant", ["alike-t", "alike-n"])
def test_alike_inlier_ratio_on_kitti_pair(variant, pair, shared_data):
    w = shared_data / "weights" / "alike"
    if not alike_available(variant, w):
        pytest.skip(f"{variant} weights not in {w}")
    _check(get_extractor(variant, weights=w), pair, ALIKE_FLOOR)


def test_builtin_inlier_ratio_on_kitti_pair(pair):
    _check(get_extractor("builtin"), pair, BUILTIN_FLOOR)
