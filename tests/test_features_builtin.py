"""dynlcd.features.builtin: corners + dense gradient histograms, no weights."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynlcd.features import Features, get_extractor
from dynlcd.features.builtin import PRESETS, Builtin, BuiltinConfig, orientation_maps, shi_tomasi


def _texture(seed=0, h=120, w=160):
    """Smoothed noise: corners and gradients everywhere."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    img = ndimage.gaussian_filter(rng.random((h, w)), 2.0)
    return ((img - img.min()) / np.ptp(img)).astype(np.float32)


def test_factory_shapes_and_unit_descriptors():
    ex = get_extractor("builtin")
    assert isinstance(ex, Builtin) and ex.name == "builtin" and ex.dim == 128
    f = ex.extract(_texture())
    assert isinstance(f, Features) and len(f) > 20
    assert f.keypoints.dtype == np.float32 and f.descriptors.shape == (len(f), 128)
    np.testing.assert_allclose(np.linalg.norm(f.descriptors, axis=1), 1.0, atol=1e-5)
    assert (np.diff(f.scores) <= 0).all(), "strongest first"
    assert (f.descriptors >= 0).all()  # histograms are non-negative


def test_describe_at_agrees_with_extract_and_is_deterministic():
    img = _texture(1)
    f = Builtin().extract(img)
    np.testing.assert_allclose(Builtin().describe_at(img, f.keypoints), f.descriptors, atol=1e-6)
    g = Builtin().extract(img)
    assert f.keypoints.tobytes() == g.keypoints.tobytes() and f.descriptors.tobytes() == g.descriptors.tobytes()
    assert Builtin().describe_at(img, np.zeros((0, 2))).shape == (0, 128)


def test_orientation_bins_of_ramps():
    y, x = np.mgrid[0:40, 0:40].astype(np.float32)
    # gradient along +x: bin 0; along +y (down): bin 2 of 8 (90 degrees)
    for img, k in ((x / 40, 0), (y / 40, 2), (-x / 40, 4)):
        m = orientation_maps(img, n_bins=8, sigma_d=1.0, cell=5)[:, 20, 20]
        assert m.argmax() == k and m[k] == pytest.approx(m.sum(), rel=1e-4)
        # magnitude 1/40 per pixel, summed over 5 x 5 pixels
        assert m.sum() == pytest.approx(25 / 40, rel=1e-3)
    # 22.5 degrees: split evenly between bins 0 and 1
    img = (x * np.cos(np.pi / 8) + y * np.sin(np.pi / 8)) / 40
    m = orientation_maps(img, n_bins=8, cell=5)[:, 20, 20]
    assert m[0] == pytest.approx(m[1], rel=1e-3) and m[0] + m[1] == pytest.approx(m.sum(), rel=1e-4)


def test_corners_of_a_square():
    img = np.zeros((60, 80), np.float32)
    img[20:40, 30:55] = 1.0
    resp = shi_tomasi(img)
    assert resp.shape == img.shape and (resp >= 0).all()
    kp, _ = Builtin(max_keypoints=4).detect(img)
    # the square's corners lie between pixels 19|20, 39|40 and 29|30, 54|55
    want = np.array([[29.5, 19.5], [54.5, 19.5], [29.5, 39.5], [54.5, 39.5]])
    # the smallest-eigenvalue peak of a right-angle corner sits ~sigma_i inside it
    # (a known bias of structure-tensor detectors), the same for all four corners
    for w in want:
        assert np.linalg.norm(kp - w, axis=1).min() < 2.5, (w, kp)
    np.testing.assert_allclose(kp.mean(0), want.mean(0), atol=1e-3)


@settings(max_examples=15, deadline=None)
@given(dx=st.integers(-6, 6), dy=st.integers(-6, 6), seed=st.integers(0, 1000))
def test_descriptors_move_with_the_image(dx, dy, seed):
    img = _texture(seed, 100, 100)
    shifted = np.roll(img, (dy, dx), axis=(0, 1))
    pts = np.array([[40.0, 45.5], [55.25, 60.0], [50.0, 50.0]], np.float32)
    a = Builtin().describe_at(img, pts)
    b = Builtin().describe_at(shifted, pts + np.float32([dx, dy]))
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_flat_image_gives_no_corners_and_uniform_descriptors():
    img = np.full((50, 50), 0.5, np.float32)
    f = Builtin().extract(img)
    assert len(f) == 0 and f.descriptors.shape == (0, 128)
    d = Builtin().describe_at(img, np.array([[10.0, 10.0]]))
    np.testing.assert_allclose(d, np.full((1, 128), 1 / np.sqrt(128)), atol=1e-4)


def test_presets_overrides_and_bad_config():
    assert Builtin("bev").config == PRESETS["bev"]
    ex = Builtin(n_bins=6, grid=3)
    assert ex.dim == 54 and ex.extract(_texture()).descriptors.shape[1] == 54
    with pytest.raises(ValueError, match="cell"):
        BuiltinConfig(cell=0)
    with pytest.raises(ValueError, match="preset|one of"):
        Builtin("nope")


def test_bad_images():
    ex = Builtin()
    with pytest.raises(ValueError, match=r"expected shape \(H, W\) or \(H, W, 3\)"):
        ex.extract(np.zeros((4, 4, 4, 4), np.float32))
    with pytest.raises(TypeError, match="uint8 or float"):
        ex.extract(np.zeros((20, 20), np.int16))
