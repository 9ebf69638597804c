"""dynlcd.features.matching: mutual NN and ratio test against brute force and OpenCV."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynlcd.features import matching as M


def _unit(rng, n, d):
    x = rng.standard_normal((n, d)).astype(np.float32)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def _brute_mutual(d1, d2):
    dist = np.linalg.norm(d1[:, None, :].astype(np.float64) - d2[None, :, :], axis=2)
    j = dist.argmin(1)
    i = dist.argmin(0)
    return np.array([(a, j[a]) for a in range(len(d1)) if i[j[a]] == a], np.int64).reshape(-1, 2), dist


def test_pairwise_distances_hand_computed():
    d = M.pairwise_distances(np.array([[0.0, 0.0], [3.0, 4.0]]), np.array([[0.0, 0.0], [0.0, 4.0]]))
    np.testing.assert_allclose(d, [[0, 4], [5, 3]], atol=1e-6)


def test_mutual_nn_hand_made():
    d1 = np.array([[1, 0], [0, 1], [0.7, 0.7]], np.float32)
    d2 = np.array([[0, 1], [1, 0.1]], np.float32)
    m, dist = M.mutual_nn(d1, d2, return_distances=True)
    assert m.tolist() == [[0, 1], [1, 0]]  # row 2 is nearest to d2[1] but d2[1] prefers row 0
    np.testing.assert_allclose(dist, [0.1, 0.0], atol=1e-6)
    assert M.mutual_nn(d1, d2, max_distance=0.05).tolist() == [[1, 0]]
    assert M.mutual_nn(np.zeros((0, 2)), d2).shape == (0, 2)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 40), m=st.integers(1, 40), seed=st.integers(0, 2**31 - 1))
def test_mutual_nn_equals_brute_force_and_is_symmetric(n, m, seed):
    rng = np.random.default_rng(seed)
    d1, d2 = _unit(rng, n, 8), _unit(rng, m, 8)
    ref, _ = _brute_mutual(d1, d2)
    got = M.mutual_nn(d1, d2)
    assert got.tolist() == ref.tolist()
    back = M.mutual_nn(d2, d1)[:, ::-1]
    assert sorted(map(tuple, back.tolist())) == sorted(map(tuple, got.tolist()))


def test_mutual_nn_across_chunks(monkeypatch):
    rng = np.random.default_rng(1)
    d1, d2 = _unit(rng, 50, 16), _unit(rng, 60, 16)
    whole = M.mutual_nn(d1, d2)
    monkeypatch.setattr(M, "_CHUNK", 7)
    assert M.mutual_nn(d1, d2).tolist() == whole.tolist()


def test_mutual_nn_matches_opencv_cross_check():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(2)
    d1, d2 = _unit(rng, 300, 32), _unit(rng, 250, 32)
    ref = cv2.BFMatcher(cv2.NORM_L2, crossCheck=True).match(d1, d2)
    ref = sorted((r.queryIdx, r.trainIdx) for r in ref)
    assert sorted(map(tuple, M.mutual_nn(d1, d2).tolist())) == ref


def test_ratio_test_against_opencv_knn():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(3)
    d2 = _unit(rng, 200, 32)
    d1 = d2[:100] + 0.05 * _unit(rng, 100, 32)  # half near a row of d2
    d1 = np.concatenate([d1, _unit(rng, 100, 32)]).astype(np.float32)
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(d1, d2, k=2)
    ref = sorted((a.queryIdx, a.trainIdx) for a, b in knn if a.distance < 0.8 * b.distance)
    got = M.ratio_test(d1, d2, 0.8)
    assert sorted(map(tuple, got.tolist())) == ref
    assert len(ref) >= 100  # the perturbed half passes
    with pytest.raises(ValueError, match="ratio"):
        M.ratio_test(d1, d2, 1.5)


def test_bad_descriptor_shapes():
    with pytest.raises(ValueError, match=r"d1: expected shape \(N, D\)"):
        M.mutual_nn(np.zeros(5), np.zeros((3, 5)))
    with pytest.raises(ValueError, match="descriptor sizes differ"):
        M.mutual_nn(np.zeros((2, 4)), np.zeros((3, 5)))


def test_fundamental_inliers_separate_a_two_view_scene_from_outliers():
    pytest.importorskip("cv2")
    rng = np.random.default_rng(4)
    K = np.array([[700.0, 0, 620], [0, 700, 188], [0, 0, 1]])
    X = np.column_stack([rng.uniform(-10, 10, 200), rng.uniform(-3, 2, 200), rng.uniform(5, 40, 200)])
    R = np.array([[np.cos(0.05), 0, np.sin(0.05)], [0, 1, 0], [-np.sin(0.05), 0, np.cos(0.05)]])
    t = np.array([0.3, 0.0, -1.0])

    def proj(P):
        p = (K @ P.T).T
        return p[:, :2] / p[:, 2:]

    x1 = proj(X)
    exact = proj((R @ X.T).T + t)
    # the fundamental matrix of the known motion puts exact matches on their epipolar lines
    F = M.fundamental_from_motion(K, R, t)
    assert M.epipolar_distances(x1, exact, F).max() < 1e-6
    # a point moved 3 px off the line in image 2, perpendicular to it, is 3 px away there
    l2 = F @ np.r_[x1[0], 1]
    n = l2[:2] / np.linalg.norm(l2[:2])
    assert M.epipolar_distances(x1[:1], exact[:1] + 3 * n, F)[0] == pytest.approx(3.0, rel=0.05)
    x2 = exact + rng.normal(0, 0.1, (200, 2))
    x2[150:] = rng.uniform([0, 0], [1241, 376], (50, 2))  # 50 outliers
    inl = M.fundamental_inliers(x1, x2, threshold=1.0, seed=0)
    assert inl[:150].mean() > 0.9
    assert inl[150:].mean() < 0.2
    assert np.array_equal(inl, M.fundamental_inliers(x1, x2, threshold=1.0, seed=0))
    assert not M.fundamental_inliers(x1[:5], x2[:5]).any()


def test_transfer_errors_hand_computed():
    A = np.array([[0.0, -1, 10], [1, 0, 0], [0, 0, 1]])  # rotate 90 degrees, shift 10 in x
    p1 = np.array([[1.0, 0], [0, 2]])
    p2 = np.array([[10.0, 1], [8, 3]])
    np.testing.assert_allclose(M.transfer_errors(p1, p2, A), [0.0, 3.0])
