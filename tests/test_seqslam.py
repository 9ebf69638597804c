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
    f = seqslam.preprocess([img], size=(32, 16), patch=8, quantize=False)
    assert f.shape == (1, 512)
    # patch normalisation removes affine brightness changes
    brighter = np.clip(img.astype(float) * 0.5 + 40, 0, 255).astype(np.uint8)
    g = seqslam.preprocess([brighter], size=(32, 16), patch=8, quantize=False)
    np.testing.assert_allclose(f, g, atol=0.1)
    # the default is OpenSeqSLAM's: the 64 x 32 image kept as it is, 8-bit patches 127 + round(z)
    q = seqslam.preprocess([img])
    assert q.shape == (1, 2048) and np.array_equal(q, np.round(q)) and q.min() >= 0 and q.max() <= 255


def test_quantized_patches_match_a_per_patch_loop():
    rng = np.random.default_rng(4)
    img = rng.normal(100, 30, (16, 24))
    img[:8, :8] = 50.0  # a constant patch: OpenSeqSLAM's NaN, stored as 0
    out = seqslam.quantize_patches(img, 8)
    ref = np.empty_like(img)
    for i in range(0, 16, 8):
        for j in range(0, 24, 8):
            p = img[i:i + 8, j:j + 8]
            sd = p.std(ddof=1)
            if sd == 0:
                ref[i:i + 8, j:j + 8] = 0
                continue
            z = (p - p.mean()) / sd
            ref[i:i + 8, j:j + 8] = np.clip(127 + np.sign(z) * np.floor(np.abs(z) + 0.5), 0, 255)
    np.testing.assert_array_equal(out, ref)
    assert seqslam.quantize_patches(np.array([[0.0, 1.0], [0.0, 1.0]]), 2).tolist() == [[126.0, 128.0]] * 2


def test_difference_matrix_and_contrast():
    M = np.array([[0.0, 0.0], [1.0, 1.0], [3.0, 1.0]])
    Q = np.array([[1.0, 1.0]])
    d = seqslam.difference_matrix(M, Q)
    np.testing.assert_allclose(d[:, 0], [1.0, 0.0, 1.0])
    E = seqslam.enhance_contrast(d, window=1)
    # row 1: window rows 0..2 -> mean 2/3, sample std (MATLAB's, as OpenSeqSLAM) sqrt(1/3)
    assert E[1, 0] == pytest.approx((0 - 2 / 3) / np.sqrt(1 / 3))
    with pytest.raises(ValueError, match="query_feats: expected shape"):
        seqslam.difference_matrix(M, np.ones((1, 3)))


def test_trajectory_search_finds_the_diagonal():
    rng = np.random.default_rng(1)
    n, q = 60, 30
    E = rng.random((n, q))
    # the query frames t follow map frames 20 + t (velocity 1): low differences there
    for t in range(q):
        E[20 + t, t] = -2.0
    S = seqslam.trajectory_search(E, ds=8, vmin=0.8, vmax=1.2, n_velocities=5, trajectory="end")
    assert S.shape == (q - 7, n)
    best = np.argmin(S, axis=1)
    np.testing.assert_array_equal(best, 20 + np.arange(7, q))
    # trajectories that would leave the map are not scored
    assert np.isinf(S[0, :5]).all()
    # OpenSeqSLAM's trajectories are centred on the query: ds + 1 = 9 frames, q in [4, q - 5]
    C = seqslam.trajectory_search(E, ds=8, vmin=0.8, vmax=1.2)
    assert C.shape == (q - 8, n)
    np.testing.assert_array_equal(np.argmin(C, axis=1), 20 + np.arange(4, q - 4))
    assert np.isinf(C[:, :4]).all()  # would start before the first map frame
    with pytest.raises(ValueError, match="queries"):
        seqslam.trajectory_search(E, ds=8, vmin=0.8, vmax=1.2, queries=[3])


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


def test_openseqslam_preset_is_its_default_parameters():
    # OpenSeqSLAM's defaultParameters.m: downsample.size [32 64], sideLength 8, contrastEnhancement.R 10,
    # matching.ds 10, vmin 0.8, vskip 0.1, vmax 1.2, Rwindow 10
    c = seqslam.PRESETS["openseqslam"]
    assert c == seqslam.SeqSlamConfig()
    assert (c.size, c.patch, c.quantize, c.contrast_window, c.ds) == ((64, 32), 8, True, 5, 10)
    assert (c.vmin, c.vmax, c.uniqueness_window, c.trajectory) == (0.8, 1.2, 5, "centred")
    np.testing.assert_allclose(seqslam.velocities(c.ds, c.vmin, c.vmax, c.n_velocities), [0.8, 0.9, 1.0, 1.1, 1.2])
    # its move rule at other lengths: whole frames moved over the trajectory
    np.testing.assert_allclose(seqslam.velocities(4, 0.8, 1.2), [0.8, 1.05])
    np.testing.assert_allclose(seqslam.velocities(20, 0.8, 1.2), np.arange(16, 25) / 20)
    # the project's earlier settings keep their own names
    assert seqslam.PRESETS["causal"].trajectory == "end"
    nd = seqslam.PRESETS["nordland"]
    assert (nd.size, nd.vmax, nd.n_velocities, nd.uniqueness_window, nd.trajectory) == ((32, 16), 1.25, 10, 10, "end")
    with pytest.raises(ValueError, match="trajectory"):
        seqslam.SeqSlamConfig(trajectory="middle")


def _openseqslam_reference(D, ds=10, R=10, vmin=0.8, vmax=1.2, Rwindow=10):
    """OpenSeqSLAM's matching, step by step from its description, with plain loops (1-based indices as written).

    Contrast enhancement: rows i - R/2 .. i + R/2 (clipped), sample std; the enhanced matrix shifted to a
    minimum of 0. Matching of query N (ds/2 + 1 .. Q - ds/2): for every start row s and every whole move
    vmin ds .. vmax ds, the sum of DD over the ds + 1 points (s + floor(t v), N - ds/2 + t), a point past the
    last map row costing inf; the best start, the best start outside s* ± Rwindow/2, and the match s* + ds/2.
    """
    n, nq = D.shape
    DD = np.zeros_like(D)
    for i in range(1, n + 1):
        a, b = max(1, i - R // 2), min(n, i + R // 2)
        v = D[a - 1:b, :]
        DD[i - 1] = (D[i - 1] - v.mean(axis=0)) / v.std(axis=0, ddof=1)
    DD = DD - DD.min()
    moves = np.arange(vmin * ds, vmax * ds + 1e-9, 1.0)
    out = {}
    for N in range(ds // 2 + 1, nq - ds // 2 + 1):
        score = np.full(n + 1, np.inf)
        for s in range(1, n + 2):
            best = np.inf
            for mv in moves:
                total = 0.0
                for t in range(ds + 1):
                    y = s + int(np.floor(t * (mv / ds)))
                    x = N - ds // 2 + t
                    total += DD[y - 1, x - 1] if y <= n else np.inf
                best = min(best, total)
            score[s - 1] = best
        k = int(np.argmin(score)) + 1
        window = set(range(max(1, k - Rwindow // 2), min(len(score), k + Rwindow // 2) + 1))
        second = min(score[j - 1] for j in range(1, len(score) + 1) if j not in window)
        out[N - 1] = (k + ds // 2 - 1, score[k - 1] / second)  # 0-based query, 0-based match, ratio
    return out


def test_seqslam_matches_openseqslam_step_by_step():
    rng = np.random.default_rng(5)
    n, q, d = 45, 24, 12
    mapf = rng.standard_normal((n, d))
    query = mapf[np.clip(np.round(8 + 1.1 * np.arange(q)).astype(int), 0, n - 1)] + 0.7 * rng.standard_normal((q, d))
    r = seqslam.seqslam(mapf, query)  # the defaults are OpenSeqSLAM's
    ref = _openseqslam_reference(seqslam.difference_matrix(mapf, query))
    assert r.queries.tolist() == sorted(ref)
    assert r.match.tolist() == [ref[k][0] for k in r.queries]
    np.testing.assert_allclose(r.ratio, [ref[k][1] for k in r.queries], rtol=1e-9)
