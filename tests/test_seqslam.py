"""dynlcd.seqslam: patch normalisation, difference matrix, contrast enhancement, trajectory search."""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd import seqslam


def test_patch_normalize_hand_computed():
    img = np.array([[0, 2, 5, 5], [0, 2, 5, 5]], dtype=float)
    out = seqslam.patch_normalize(img, 2)
    np.testing.assert_allclose(out[:, :2], [[-1, 1], [-1, 1]])
    np.testing.assert_allclose(out[:, 2:], 0.0)  # constant patch -> 0
    with pytest.raises(ValueError, match="multiple of patch"):
        seqslam.patch_normalize(np.zeros((3, 4)), 2)


def test_preprocess_shape_and_invariance():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 255, size=(32, 64, 3)).astype(np.uint8)
    f = seqslam.preprocess([img], size=(32, 16), patch=8)
    assert f.shape == (1, 512)
    # patch normalisation removes affine brightness changes
    brighter = np.clip(img.astype(float) * 0.5 + 40, 0, 255).astype(np.uint8)
    g = seqslam.preprocess([brighter], size=(32, 16), patch=8)
    np.testing.assert_allclose(f, g, atol=0.1)


def test_difference_matrix_and_contrast():
    M = np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 1.0]])
    Q = np.array([[1.0, 1.0]])
    d = seqslam.difference_matrix(M, Q)
    np.testing.assert_allclose(d[:, 0], [1.0, 0.0, 1.0])
    E = seqslam.enhance_contrast(d, window=1)
    # row 1: window rows 0..2 -> mean 2/3, std sqrt(2/9)
    assert E[1, 0] == pytest.approx((0 - 2 / 3) / np.sqrt(2 / 9))
    with pytest.raises(ValueError, match="query_feats: expected shape"):
        seqslam.difference_matrix(M, np.ones((1, 3)))


def test_trajectory_search_finds_the_diagonal():
    rng = np.random.default_rng(1)
    n, q = 60, 30
    E = rng.random((n, q))
    # the query frames t follow map frames 20 + t (velocity 1): low differences there
    for t in range(q):
        E[20 + t, t] = -2.0
    S = seqslam.trajectory_search(E, ds=8, vmin=0.8, vmax=1.2, n_velocities=5)
    assert S.shape == (q - 7, n)
    best = np.argmin(S, axis=1)
    np.testing.assert_array_equal(best, 20 + np.arange(7, q))
    # trajectories that would leave the map are not scored
    assert np.isinf(S[0, :5]).all()


def test_seqslam_end_to_end_on_shifted_sequence():
    rng = np.random.default_rng(2)
    n, d = 80, 64
    mapf = rng.standard_normal((n, d))
    query = mapf[10:50] + 0.8 * rng.standard_normal((40, d))  # noisy, single frames ambiguous
    cfg = seqslam.SeqSlamConfig(ds=10, contrast_window=5, uniqueness_window=5)
    r = seqslam.seqslam(mapf, query, cfg)
    assert r.match.shape == r.queries.shape == r.confidence.shape
    np.testing.assert_array_equal(r.match, r.queries + 10)
    assert np.all(r.ratio < 1) and np.all(r.confidence > 0)


def test_single_image_match():
    M = np.eye(4)
    Q = np.array([[0.0, 0.9, 0.1, 0.0], [1.0, 0.0, 0.0, 0.2]])
    m, s = seqslam.single_image_match(M, Q)
    assert m.tolist() == [1, 0]
    assert s[0] == pytest.approx(0.9 / np.linalg.norm(Q[0]))
    m2, _ = seqslam.single_image_match(M, Q, metric="l1")
    assert m2.tolist() == [1, 0]
    with pytest.raises(ValueError, match="metric"):
        seqslam.single_image_match(M, Q, metric="hamming")


def test_no_confidence_when_the_uniqueness_window_covers_the_map():
    rng = np.random.default_rng(3)
    mapf, query = rng.standard_normal((20, 16)), rng.standard_normal((40, 16))
    r = seqslam.seqslam(mapf, query, seqslam.SeqSlamConfig(ds=10, contrast_window=5, uniqueness_window=10))
    assert np.all(r.confidence < 1.0)
    assert np.all(r.confidence[r.ratio == 1.0] == 0.0)
