"""dynlcd.features.alike: the published weights load strictly, shapes, norms, errors."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from dynlcd.features import get_extractor  # noqa: E402
from dynlcd.features.alike import (  # noqa: E402
    ARCHS,
    WEIGHTS_ENV,
    Alike,
    ALNet,
    detect_keypoints,
    load_state_dict,
)

VARIANTS = sorted(ARCHS)


@pytest.fixture(scope="module")
def weights_dir(shared_data):
    d = shared_data / "weights" / "alike"
    if not (d / "alike-t.pth").is_file():
        pytest.skip(f"ALIKE weights not found in {d}")
    return d


@pytest.fixture(scope="module")
def frame(shared_data):
    import cv2

    p = shared_data / "kitti/odometry/dataset/sequences/00/image_0/000000.png"
    if not p.is_file():
        pytest.skip(f"{p} not found")
    return cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)


@pytest.fixture(scope="module")
def crop(frame):
    # not a multiple of 32 on either side, to exercise padding and cropping back
    return frame[:170, 300:539]


@pytest.mark.parametrize("variant", VARIANTS)
def test_published_dicts_load_strict_and_give_unit_descriptors(variant, weights_dir, crop):
    ex = get_extractor(variant, weights=weights_dir)
    # the dict itself matches our module key for key, shape for shape
    sd = torch.load(weights_dir / f"{variant}.pth", weights_only=True, map_location="cpu")
    assert ALNet(ARCHS[variant]).load_state_dict(sd, strict=True).missing_keys == []
    assert ex.dim == ARCHS[variant].dim and ex.name == variant
    f = ex.extract(crop)
    n = len(f)
    assert n > 20, "a textured street crop should give keypoints"
    assert f.keypoints.shape == (n, 2) and f.keypoints.dtype == np.float32
    assert f.descriptors.shape == (n, ex.dim) and f.descriptors.dtype == np.float32
    assert f.scores.shape == (n,) and f.scores.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f.descriptors, axis=1), 1.0, atol=1e-5)
    h, w = crop.shape
    # maxima at least r + 1 = 3 px inside, refined by at most r = 2
    assert (f.keypoints[:, 0] >= 1).all() and (f.keypoints[:, 0] <= w - 1).all()
    assert (f.keypoints[:, 1] >= 1).all() and (f.keypoints[:, 1] <= h - 1).all()
    assert (f.scores > 0).all() and (f.scores < 1).all()
    scores, desc = ex.dense(crop)
    assert scores.shape == (h, w) and desc.shape == (ex.dim, h, w)
    np.testing.assert_allclose(np.linalg.norm(desc, axis=0), 1.0, atol=1e-5)


def test_describe_at_agrees_with_extract_at_keypoints(weights_dir, crop):
    f = Alike("alike-t", weights_dir).extract(crop)
    # a fresh instance: no cache shared with the extract above
    d = Alike("alike-t", weights_dir).describe_at(crop, f.keypoints)
    np.testing.assert_allclose(d, f.descriptors, atol=1e-5)
    # between pixels it interpolates the dense map, then re-normalises
    ex = Alike("alike-t", weights_dir)
    _, desc = ex.dense(crop)
    mid = ex.describe_at(crop, np.array([[10.5, 20.0]]))[0]
    ref = desc[:, 20, 10] + desc[:, 20, 11]
    np.testing.assert_allclose(mid, ref / np.linalg.norm(ref), atol=1e-5)
    assert ex.describe_at(crop, np.zeros((0, 2))).shape == (0, ex.dim)
    # the dense maps are read-only views of the cache
    with pytest.raises(ValueError, match="read-only"):
        desc[0, 0, 0] = 0
    g = Alike("alike-t", weights_dir, keep_dense=True).extract(crop)
    assert g.dense["descriptors"].shape == (ex.dim, *crop.shape) and g.dense["scores"].shape == crop.shape


def test_deterministic_and_grey_equals_three_equal_channels(weights_dir, crop):
    ex = Alike("alike-t", weights_dir)
    a = ex.extract(crop)
    b = Alike("alike-t", weights_dir).extract(crop)
    assert a.keypoints.tobytes() == b.keypoints.tobytes()
    assert a.descriptors.tobytes() == b.descriptors.tobytes()
    rgb = Alike("alike-t", weights_dir).extract(np.repeat(crop[:, :, None], 3, axis=2))
    assert rgb.keypoints.tobytes() == a.keypoints.tobytes()
    flt = Alike("alike-t", weights_dir).extract(crop.astype(np.float32) / 255)
    np.testing.assert_allclose(flt.descriptors, a.descriptors, atol=1e-5)


def test_padding_does_not_leak_into_the_image(weights_dir, crop):
    # scores near the top-left corner are the same whether the image is padded by 22 or by 0 rows
    ex = Alike("alike-t", weights_dir)
    s_pad, _ = ex.dense(crop[:160, :224])  # 160 = 5*32, 224 = 7*32: no padding
    s_big, _ = ex.dense(crop)  # 170 x 239 -> padded to 192 x 256
    assert s_big.shape == crop.shape
    # the receptive field is large, so compare only far from the padded border
    np.testing.assert_allclose(s_pad[:40, :40], s_big[:40, :40], atol=0.05)


def test_top_k_and_subpixel_options(weights_dir, crop):
    f = Alike("alike-t", weights_dir, top_k=50).extract(crop)
    assert len(f) == 50
    g = Alike("alike-t", weights_dir, top_k=50, subpixel=False).extract(crop)
    assert np.array_equal(g.keypoints, np.round(g.keypoints))
    # refinement moves each maximum by less than the NMS radius
    d = np.abs(f.keypoints - g.keypoints)
    assert d.max() <= 2.0 and d.max() > 0


def test_detector_on_a_hand_made_score_map():
    s = torch.full((20, 30), 0.01)
    s[5, 5] = 0.9
    s[5, 7] = 0.8  # within radius 2 of a stronger peak: suppressed
    s[12, 20] = 0.7
    s[12, 23] = 0.6  # 3 px away: kept
    s[1, 15] = 0.95  # in the border: dropped
    kp, sc = detect_keypoints(s, radius=2, score_threshold=0.2, subpixel=False)
    assert kp.tolist() == [[5.0, 5.0], [20.0, 12.0], [23.0, 12.0]]
    np.testing.assert_allclose(sc.numpy(), [0.9, 0.7, 0.6], atol=1e-6)
    # a symmetric neighbourhood does not move the peak; a stronger right neighbour pulls it right
    s2 = torch.zeros((15, 15))
    s2[7, 7], s2[7, 6], s2[7, 8] = 1.0, 0.5, 0.5
    kp2, _ = detect_keypoints(s2, radius=2, score_threshold=0.2)
    np.testing.assert_allclose(kp2.numpy(), [[7.0, 7.0]], atol=1e-6)
    s2[7, 8] = 0.9
    kp3, _ = detect_keypoints(s2, radius=2, score_threshold=0.2)
    # soft-argmax with T = 0.1: weights exp(-5), 1, exp(-1) at x = 6, 7, 8 and exp(-10) at
    # the 22 zeros of the 5 x 5 window (whose x offsets sum to 0)
    e = np.exp([-5.0, 0.0, -1.0])
    expect = 7 + (e[2] - e[0]) / (e.sum() + 22 * np.exp(-10.0))
    assert kp3[0, 0].item() == pytest.approx(expect, abs=1e-5)
    assert kp3[0, 1].item() == pytest.approx(7.0, abs=1e-6)


def test_wrong_weights_name_the_file_and_the_mismatch(weights_dir, tmp_path):
    other = weights_dir / "alike-n.pth"
    with pytest.raises(ValueError, match=r"alike-n\.pth.*not the alike-t weights.*weights of alike-n"):
        Alike("alike-t", other)
    bad = tmp_path / "alike-t.pth"
    bad.write_bytes((weights_dir / "alike-t.pth").read_bytes()[:5000])  # truncated
    with pytest.raises(ValueError, match=r"alike-t\.pth: cannot be read"):
        Alike("alike-t", bad)
    sd = torch.load(weights_dir / "alike-t.pth", weights_only=True)
    del sd["convhead2.weight"]
    miss = tmp_path / "missing.pth"
    torch.save(sd, miss)
    with pytest.raises(ValueError, match=r"missing\.pth.*missing keys \['convhead2.weight'\]"):
        load_state_dict(miss, "alike-t")
    torch.save({"x": 1}, tmp_path / "notdict.pth")
    with pytest.raises(ValueError, match=r"notdict\.pth.*dict of tensors"):
        load_state_dict(tmp_path / "notdict.pth", "alike-t")


def test_weights_from_env_and_missing_weights(weights_dir, monkeypatch, tmp_path):
    monkeypatch.setenv(WEIGHTS_ENV, str(weights_dir))
    assert get_extractor("alike-s").weights_path.name == "alike-s.pth"
    monkeypatch.setenv(WEIGHTS_ENV, str(weights_dir / "alike-t.pth"))
    assert get_extractor("alike-t").dim == 64
    monkeypatch.delenv(WEIGHTS_ENV)
    with pytest.raises(FileNotFoundError, match=WEIGHTS_ENV):
        get_extractor("alike-t")
    with pytest.raises(FileNotFoundError, match="alike-l.pth"):
        get_extractor("alike-l", weights=tmp_path)


def test_bad_images_are_rejected_with_the_expected_shape(weights_dir):
    ex = Alike("alike-t", weights_dir)
    with pytest.raises(ValueError, match=r"expected shape \(H, W\) or \(H, W, 3\), got \(2, 32, 32, 3\)"):
        ex.extract(np.zeros((2, 32, 32, 3), np.uint8))
    with pytest.raises(ValueError, match=r"\(H, W\) or \(H, W, 3\), got \(64,\)"):
        ex.extract(np.zeros(64, np.uint8))
    with pytest.raises(TypeError, match="uint8 or float, got int32"):
        ex.extract(np.zeros((32, 32), np.int32))
    with pytest.raises(ValueError, match=r"points: expected shape \(P, 2\)"):
        ex.describe_at(np.zeros((32, 32), np.uint8), np.zeros((3, 3)))


@pytest.mark.parametrize("variant", ["alike-t", "alike-l"])
def test_sparse_head_equals_the_dense_map_at_pixels(variant, weights_dir, crop):
    dense = Alike(variant, weights_dir)
    sparse = Alike(variant, weights_dir, head="sparse")
    _, desc = dense.dense(crop)
    rng = np.random.default_rng(0)
    h, w = crop.shape
    ij = np.c_[rng.integers(0, w, 300), rng.integers(0, h, 300)].astype(np.float32)
    ij = np.r_[ij, [[0, 0], [w - 1, h - 1]]]  # the corners, next to the zero padding
    got = sparse.describe_at(crop, ij)
    want = desc[:, ij[:, 1].astype(int), ij[:, 0].astype(int)].T
    np.testing.assert_allclose(got, want, atol=2e-5)
    # between pixels: features are interpolated instead of descriptors
    sub = ij[:-2] + rng.uniform(0, 1, (300, 2)).astype(np.float32)
    sub = np.minimum(sub, [w - 1, h - 1]).astype(np.float32)
    cos = np.sum(sparse.describe_at(crop, sub) * dense.describe_at(crop, sub), axis=1)
    assert np.quantile(cos, 0.01) > 0.99 and np.median(cos) > 0.999
    # outside the image both paths take the border value
    out = np.array([[-5.0, 3.0], [w + 10.0, h + 10.0]], np.float32)
    np.testing.assert_allclose(sparse.describe_at(crop, out), dense.describe_at(crop, out), atol=2e-5)
    assert sparse.describe_at(crop, np.zeros((0, 2))).shape == (0, sparse.dim)
    with pytest.raises(ValueError, match="head: expected 'dense' or 'sparse', got 'half'"):
        Alike(variant, weights_dir, head="half")


@pytest.mark.parametrize("head", ["dense", "sparse"])
def test_prefetch_fills_the_cache_the_next_call_reads(head, weights_dir, crop):
    # the public warm-up OnlineDetector runs on its worker thread (it read _encoded / _dense before)
    ex = Alike("alike-t", weights_dir, head=head)
    ref = Alike("alike-t", weights_dir, head=head)
    assert ex._cache is None and ex._enc_cache is None
    ex.prefetch(crop)
    assert (ex._enc_cache if head == "sparse" else ex._cache) is not None
    pts = np.array([[10.0, 12.0], [100.5, 40.25]], np.float32)
    np.testing.assert_array_equal(ex.describe_at(crop, pts), ref.describe_at(crop, pts))
    np.testing.assert_array_equal(ex.extract(crop).descriptors, ref.extract(crop).descriptors)
    with pytest.raises(ValueError, match="image"):
        ex.prefetch(np.zeros((4,), np.uint8))
