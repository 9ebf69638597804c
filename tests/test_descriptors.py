"""dynlcd.descriptors: shapes, hand-computed values, invariances, the multimodal concatenation."""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd import descriptors as dd
from dynlcd.descriptors.handcrafted import _cell_stats


def _images(n=6, seed=0, shape=(32, 64)):
    rng = np.random.default_rng(seed)
    base = rng.random((shape[0] // 4, shape[1] // 4))
    out = []
    for k in range(n):
        img = np.kron(np.roll(base, k, axis=1), np.ones((4, 4))) + 0.05 * rng.random(shape)
        out.append(np.clip(img * 255, 0, 255).astype(np.uint8))
    return out


@pytest.mark.parametrize("name", ["intensity", "ldb", "gist", "hog"])
def test_shapes_and_determinism(name):
    d = dd.get_descriptor(name)
    ims = _images()
    X = d.describe(ims)
    assert X.shape == (len(ims), d.dim) and X.dtype == np.float64
    assert np.isfinite(X).all()
    np.testing.assert_array_equal(X, d.describe(ims))
    # RGB with three equal channels gives the same as grey
    rgb = [np.repeat(im[..., None], 3, axis=2) for im in ims]
    np.testing.assert_allclose(d.describe(rgb), X, atol=1e-6)


def test_ldb_cell_statistics_and_bits():
    g = np.zeros((4, 4))
    g[:, 2:] = 1.0  # right half bright
    st = _cell_stats(g, 2)
    np.testing.assert_allclose(st[:, 0], [0, 1, 0, 1])
    d = dd.Ldb(size=(4, 4), levels=(2,))
    assert d.dim == 3 * 6
    bits = d.describe([g])[0]
    assert set(np.unique(bits)) <= {-1.0, 1.0}
    # pair (0, 1): left cell darker -> intensity bit is -1
    assert bits[0] == -1.0


def test_intensity_is_brightness_invariant():
    ims = _images(2)
    d = dd.Intensity()
    a = d.describe(ims)
    b = d.describe([np.clip(im.astype(float) * 0.6 + 30, 0, 255).astype(np.uint8) for im in ims])
    np.testing.assert_allclose(a, b, atol=0.1)


def test_hog_vertical_edge_votes_horizontal_gradient_bin():
    g = np.zeros((16, 16))
    g[:, 8:] = 1.0
    h = dd.Hog(size=(16, 16), cell=8, block=2, bins=9).histograms(g)
    assert h.shape == (2, 2, 9)
    # a vertical edge has a horizontal gradient: orientation 0 deg, split between bins 0 and 8
    assert h[..., [0, 8]].sum() == pytest.approx(h.sum())
    assert h.sum() > 0
    with pytest.raises(ValueError, match="multiple of cell"):
        _ = dd.Hog(size=(20, 16)).dim


def test_gist_responds_to_orientation():
    x = np.arange(128)
    stripes_v = np.tile((np.sin(2 * np.pi * x / 8) > 0).astype(float), (64, 1))
    stripes_h = stripes_v[:, :64].T.repeat(2, axis=1)[:64, :128]
    d = dd.Gist()
    a, b = d.describe([stripes_v, stripes_h])
    e_a = a.reshape(3, 4, -1).sum(axis=2)[1]  # scale with wavelength 8, per orientation
    e_b = b.reshape(3, 4, -1).sum(axis=2)[1]
    assert np.argmax(e_a) != np.argmax(e_b)


def test_orb_bow_fit_and_describe():
    rng = np.random.default_rng(0)
    ims = [(rng.random((32, 64)) * 255).astype(np.uint8) for _ in range(6)]
    d = dd.OrbBow(words=8)
    with pytest.raises(RuntimeError, match="fit"):
        d.describe(ims)
    d.fit(ims, seed=0)
    X = d.describe(ims)
    assert X.shape == (6, 8) and (X >= 0).all()
    np.testing.assert_array_equal(X, dd.OrbBow(words=8).fit(ims, seed=0).describe(ims))


def test_multimodal_unit_rows_and_pca():
    ims = _images(8)
    mm = dd.Multimodal([dd.Intensity(), dd.Ldb(levels=(2, 3))]).fit(ims)
    X = mm.describe(ims)
    assert X.shape == (8, mm.dim)
    np.testing.assert_allclose(np.linalg.norm(X, axis=1), 1.0)
    # each modality carries 1/sqrt(r) of the norm
    np.testing.assert_allclose(np.linalg.norm(X[:, :512], axis=1), 1 / np.sqrt(2))
    mp = dd.Multimodal([dd.Intensity(), dd.Gist()], pca=4).fit(ims)
    Y = mp.describe(ims)
    assert Y.shape == (8, 4)
    with pytest.raises(ValueError, match="pca"):
        dd.Multimodal([dd.Intensity()], pca=50).fit(ims)
    with pytest.raises(RuntimeError, match="fit"):
        dd.Multimodal([dd.Intensity()]).describe(ims)


def test_bad_images_and_names():
    with pytest.raises(ValueError, match="images"):
        dd.Intensity().describe([np.zeros((4, 4, 2))])
    with pytest.raises(ValueError, match="non-finite"):
        dd.Intensity().describe([np.full((16, 32), np.nan)])
    with pytest.raises(ValueError, match="name"):
        dd.get_descriptor("sift")


def test_alike_pooled(shared_data):
    from dynlcd.features import alike_available

    weights = shared_data / "weights" / "alike"
    if not alike_available("alike-t", weights):
        pytest.skip(f"ALIKE weights not found under {weights}")
    d = dd.AlikePooled(weights=str(weights))
    X = d.describe(_images(2))
    assert X.shape == (2, 64 * 8)
    # each pooled cell is unit norm
    np.testing.assert_allclose(np.linalg.norm(X.reshape(2, 8, 64), axis=2), 1.0, atol=1e-5)
