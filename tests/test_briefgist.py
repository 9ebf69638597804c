"""BRIEF-GIST: the vectorised Hamming distance against a naive loop, the pattern's seed, place recognition."""

import numpy as np
import pytest

from dynlcd.descriptors import DESCRIPTORS, BriefGist, get_descriptor
from dynlcd.descriptors.briefgist import hamming, hamming_naive, nearest


def _images(n=6, seed=0, shape=(32, 64)):
    rng = np.random.default_rng(seed)
    return [(rng.random(shape) * 255).astype(np.uint8) for _ in range(n)]


def test_hamming_matches_a_naive_loop():
    rng = np.random.default_rng(1)
    a = rng.integers(0, 256, size=(7, 5), dtype=np.uint8)
    b = rng.integers(0, 256, size=(4, 5), dtype=np.uint8)
    np.testing.assert_array_equal(hamming(a, b, chunk=3), hamming_naive(a, b))
    # hand example: 0xFF vs 0x0F differ in 4 bits, 0x01 vs 0x00 in one
    assert hamming(np.array([[0xFF, 0x01]], np.uint8), np.array([[0x0F, 0x00]], np.uint8))[0, 0] == 5


def test_codes_and_signs_agree():
    g = BriefGist(tiles=(2, 1), bits=64)
    ims = _images(5)
    codes = g.codes(ims)
    assert codes.shape == (5, 16) and codes.dtype == np.uint8
    x = g.describe(ims)
    assert x.shape == (5, g.dim) and set(np.unique(x)) <= {-1.0, 1.0}
    # ±1 vectors: Hamming = (dim - x.y) / 2
    np.testing.assert_allclose((g.dim - x @ x.T) / 2, hamming(codes, codes))


def test_pattern_depends_on_the_seed_only():
    a, b, c = BriefGist(seed=3), BriefGist(seed=3), BriefGist(seed=4)
    np.testing.assert_array_equal(a.pairs, b.pairs)
    assert not np.array_equal(a.pairs, c.pairs)
    tw, th = a.tile_shape
    assert a.pairs[:, [0, 2]].max() < tw and a.pairs[:, [1, 3]].max() < th and a.pairs.min() >= 0
    ims = _images(3)
    np.testing.assert_array_equal(a.codes(ims), b.codes(ims))


def test_a_changed_image_is_still_nearest_to_itself():
    ims = _images(20, seed=2)
    rng = np.random.default_rng(5)
    g = BriefGist(size=(64, 32), tiles=(2, 2), blur=2.0)
    noisy = [np.clip(im.astype(float) * 0.8 + 20 + rng.normal(0, 10, im.shape), 0, 255).astype(np.uint8) for im in ims]
    match, dist, score = nearest(g.codes(ims), g.codes(noisy))
    np.testing.assert_array_equal(match, np.arange(20))
    assert np.all(score > 0.5) and np.all(dist < g.dim / 2)


def test_registered_and_bad_input():
    assert DESCRIPTORS["brief-gist"] is BriefGist
    assert isinstance(get_descriptor("brief-gist", bits=32), BriefGist)
    with pytest.raises(ValueError, match="bits"):
        BriefGist(bits=12)
    with pytest.raises(ValueError, match="divisible"):
        BriefGist(size=(63, 32), tiles=(2, 1))
    with pytest.raises(TypeError, match="a: expected uint8 packed bits, got float64"):
        hamming(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"b: expected shape \(N, D\), got \(3,\)"):
        hamming(np.zeros((2, 3), np.uint8), np.zeros(3, np.uint8))
    with pytest.raises(ValueError, match="bytes"):
        hamming(np.zeros((2, 3), np.uint8), np.zeros((2, 4), np.uint8))
