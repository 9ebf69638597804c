"""SURF (dynlcd.features.surf): integral image, box filters, detector, descriptor."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynlcd.features.base import Extractor
from dynlcd.features.surf import (
    Surf,
    SurfConfig,
    box_sum,
    describe,
    filter_boxes,
    filter_size,
    hessian_responses,
    integral_image,
)


def blob(h=96, w=96, cx=48.0, cy=40.0, sigma=4.0, dark=False):
    y, x = np.mgrid[0:h, 0:w]
    g = np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * sigma ** 2))
    img = 0.2 + 0.6 * g if not dark else 0.8 - 0.6 * g
    return img.astype(np.float32)


def textured(seed=0, h=120, w=160):
    """Smooth random texture (sum of blobs), float in [0, 1]."""
    import cv2

    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 2.0)
    img = (img - img.min()) / (img.max() - img.min())
    return img


def test_integral_image_and_box_sum_by_hand():
    img = np.arange(12, dtype=float).reshape(3, 4)
    ii = integral_image(img)
    assert ii.shape == (4, 5)
    assert ii[0].sum() == 0 and ii[:, 0].sum() == 0
    assert ii[3, 4] == img.sum()
    assert box_sum(ii, 1, 1, 3, 3) == img[1:3, 1:3].sum()
    # indices outside the image are clipped: pixels outside count as zero
    assert box_sum(ii, -5, -5, 2, 2) == img[:2, :2].sum()
    assert box_sum(ii, np.array([0, 1]), 0, np.array([1, 3]), 4).tolist() == [img[:1].sum(), img[1:].sum()]


def test_filter_sizes_follow_opencv():
    # OpenCV's SURF: (9 + 6 l) << o (Bay et al.'s 15, 27, ... for the second octave was the former layout)
    assert [filter_size(0, i) for i in range(5)] == [9, 15, 21, 27, 33]
    assert [filter_size(1, i) for i in range(5)] == [18, 30, 42, 54, 66]
    assert [filter_size(2, i) for i in range(4)] == [36, 60, 84, 108]
    # the boxes: OpenCV's 9 x 9 patterns scaled and rounded; 9 and 15 as Bay's, 21 not
    assert filter_boxes(9) == {"third": 3, "band": (2, 7), "xy": (1, 4, 5, 8)}
    assert filter_boxes(15) == {"third": 5, "band": (3, 12), "xy": (2, 7, 8, 13)}
    assert filter_boxes(21) == {"third": 7, "band": (5, 16), "xy": (2, 9, 12, 19)}
    assert SurfConfig().n_octave_layers == 3 and SurfConfig().n_intervals == 5
    assert Surf("rtabmap").config.n_octave_layers == 2  # RTAB-Map's SURF/OctaveLayers
    with pytest.raises(ValueError, match="multiple of 3"):
        filter_boxes(10)


def test_box_filter_hessian_on_a_quadratic_by_hand():
    # I = x^2 + y^2: 9x9 Dxx = (5 rows * sum_{u=-4..4} u^2 - 3 * 5 * sum_{u=-1..1} u^2) = 270,
    # each 3 x 5 lobe divided by its own area 15 (OpenCV's units): 270 / 15
    y, x = np.mgrid[0:64, 0:64].astype(float)
    img = (x - 30.0) ** 2 + (y - 30.0) ** 2
    out = hessian_responses(img, SurfConfig(n_octaves=1, n_octave_layers=1))
    det = out[0]["det"][0]
    dxx = 270.0 / 15.0
    np.testing.assert_allclose(det[20:44, 20:44], dxx * dxx, rtol=1e-9)  # Dxy = 0
    assert out[0]["sizes"].tolist() == [9, 15, 21]


def test_detects_a_blob_at_its_centre_and_scale():
    found = []
    for sigma in (4.0, 6.0, 8.0):
        f = Surf(hessian_threshold=1.0).extract(blob(h=128, w=128, cx=64, cy=60, sigma=sigma))
        best = np.argmax(f.scores)
        np.testing.assert_allclose(f.keypoints[best], [64.0, 60.0], atol=1.0)
        found.append(f.scales[best] / sigma)
    # Gaussian det(H) peaks at s = sigma; SURF's box filters (nominal s = 1.2 L / 9)
    # peak lower, at s ~ 0.7 sigma, the same for every blob size (scale covariance)
    assert all(0.6 < r < 0.9 for r in found), found
    assert max(found) - min(found) < 0.1
    f = Surf(hessian_threshold=1.0).extract(blob(sigma=4.0))
    best = np.argmax(f.scores)
    # bright blob: negative Laplacian; dark blob: positive
    assert f.dense["laplacian"][best] == -1
    g = Surf(hessian_threshold=1.0).extract(blob(sigma=4.0, dark=True))
    assert g.dense["laplacian"][np.argmax(g.scores)] == 1


def test_extractor_protocol_shapes_and_unit_rows():
    img = textured()
    for surf, dim in ((Surf(), 64), (Surf("usurf"), 64), (Surf("surf128"), 128)):
        assert isinstance(surf, Extractor)
        f = surf.extract(img)
        assert surf.dim == dim and f.descriptors.shape == (len(f), dim)
        assert f.descriptors.dtype == np.float32 and f.keypoints.dtype == np.float32
        assert len(f) > 10
        np.testing.assert_allclose(np.linalg.norm(f.descriptors, axis=1), 1.0, atol=1e-5)
    assert np.all(Surf("usurf").extract(img).dense["angle"] == 0)
    assert Surf("usurf").name == "usurf" and Surf("surf128").name == "surf128"


def test_threshold_and_max_features():
    img = textured()
    n_low = len(Surf(hessian_threshold=10).extract(img))
    n_high = len(Surf(hessian_threshold=200).extract(img))
    assert n_low > n_high
    f = Surf(hessian_threshold=10, max_features=7).extract(img)
    assert len(f) == 7 and np.all(np.diff(f.scores) <= 0)


def test_describe_at_matches_extract():
    img = textured(1)
    surf = Surf()
    f = surf.extract(img)
    d = surf.describe_at(img, f.keypoints, scales=f.scales, angles=f.dense["angle"])
    # keypoints, scales and angles come back as float32, so a sample sitting on a pixel
    # boundary may round to the other pixel: nearly every row is the same to 1e-5
    close = np.abs(d - f.descriptors).max(1) < 1e-5
    assert close.mean() > 0.95 and np.abs(d - f.descriptors).max() < 0.05
    # without scales/angles: default scale, estimated orientation
    assert surf.describe_at(img, f.keypoints[:3]).shape == (3, 64)


def test_rotation_by_90_degrees_is_repeatable_and_matchable():
    img = textured(2, 128, 128)
    surf = Surf()
    f = surf.extract(img)
    g = surf.extract(np.ascontiguousarray(np.rot90(img)))  # (x, y) -> (y, W - 1 - x)
    w = img.shape[1]
    mapped = np.c_[f.keypoints[:, 1], w - 1 - f.keypoints[:, 0]]
    dist = np.linalg.norm(mapped[:, None] - g.keypoints[None], axis=2)
    assert (dist.min(1) < 1.5).mean() > 0.9
    # descriptors: integer Haar boxes are not exactly rotation-symmetric, and this
    # blurred-noise texture is self-similar, so the bar is lower than on real images
    nn = np.argmin(((f.descriptors[:, None] - g.descriptors[None]) ** 2).sum(2), axis=1)
    assert (np.linalg.norm(g.keypoints[nn] - mapped, axis=1) < 2.0).mean() > 0.6


def test_upright_descriptor_changes_under_rotation_but_oriented_one_does_not():
    img = textured(3, 128, 128)
    rot = np.ascontiguousarray(np.rot90(img))
    pts = np.array([[64.0, 64.0]])
    pts_rot = np.c_[pts[:, 1], 127 - pts[:, 0]]
    for upright, expect_same in ((False, True), (True, False)):
        s = Surf(upright=upright)
        a = s.describe_at(img, pts, scales=3.0)
        b = s.describe_at(rot, pts_rot, scales=3.0)
        assert (float((a @ b.T)[0, 0]) > 0.95) == expect_same


@settings(max_examples=15, deadline=None)
@given(gain=st.floats(0.3, 2.0), offset=st.floats(-0.2, 0.2))
def test_descriptor_invariant_to_affine_intensity(gain, offset):
    img = textured(4).astype(np.float64)
    pts = np.array([[80.0, 60.0], [50.0, 50.0], [110.0, 70.0]])
    s = np.full(3, 2.0)
    a = np.zeros(3)
    d0 = describe(integral_image(img * 255), pts, s, a)
    d1 = describe(integral_image((gain * img + offset) * 255), pts, s, a)
    np.testing.assert_allclose(d0, d1, atol=1e-4)


def test_extended_descriptor_sums_back_to_the_64d_one():
    img = textured(5).astype(np.float64) * 255
    ii = integral_image(img)
    pts, s, a = np.array([[80.0, 60.0]]), np.array([2.5]), np.array([0.3])
    # un-normalised sums are not exposed; compare directions of sum dx and sum |dx| per region
    d64 = describe(ii, pts, s, a).reshape(16, 4)
    d128 = describe(ii, pts, s, a, extended=True).reshape(16, 8)
    sx = d128[:, 0] + d128[:, 2]
    ax = d128[:, 1] + d128[:, 3]
    ratio = sx / d64[:, 0]
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-3)
    np.testing.assert_allclose(ax / d64[:, 2], ratio[0], rtol=1e-3)


def test_same_input_same_bytes():
    img = textured(6)
    a, b = Surf().extract(img), Surf().extract(img)
    assert a.descriptors.tobytes() == b.descriptors.tobytes()


def test_real_kitti_frame(shared_data):
    import cv2

    path = shared_data / "kitti/odometry/dataset/sequences/00/image_0/000000.png"
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    f = Surf().extract(img)
    # OpenCV's default threshold 100 in OpenCV's units: SIFT's order of magnitude (OpenCV SIFT
    # finds 3,206 here); the old whole-filter normalisation found 712 at the same number
    n_sift = len(cv2.SIFT_create().detect(img, None))
    assert 2500 < len(f) < 4000 and 0.5 < len(f) / n_sift < 1.5, (len(f), n_sift)  # OpenCV's 3 layers: 3,235
    # at 2 layers (the layout before, and RTAB-Map's SURF/OctaveLayers): 2,687, an OpenCV-geometry port's count
    assert 2000 < len(Surf(n_octave_layers=2).extract(img)) < 3000
    assert 1200 < len(Surf(hessian_threshold=500, n_octave_layers=2).extract(img)) < 1800  # RTAB-Map's default
    assert len(Surf("rtabmap").extract(img)) == 500  # Kp/MaxFeatures
    assert f.keypoints[:, 0].max() < img.shape[1] and f.keypoints[:, 1].max() < img.shape[0]


def test_fast_path_gives_the_reference_bytes(shared_data):
    import cv2

    path = shared_data / "kitti/odometry/dataset/sequences/00/image_0/000000.png"
    img = cv2.resize(cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), (640, 480), interpolation=cv2.INTER_AREA)
    for kw in ({}, {"upright": True}, {"extended": True, "hessian_threshold": 500}):
        a = Surf(**kw).extract(img)
        b = Surf(fast=False, **kw).extract(img)
        assert len(a) > 500
        for name in ("keypoints", "descriptors", "scores", "scales"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), (kw, name)
        assert a.dense["angle"].tobytes() == b.dense["angle"].tobytes()
        assert a.dense["laplacian"].tobytes() == b.dense["laplacian"].tobytes()


def test_float_images_are_used_as_8_bit():
    img = textured(7)
    q = np.rint(img * 255).astype(np.uint8)
    a, b = Surf().extract(img), Surf().extract(q)
    assert a.descriptors.tobytes() == b.descriptors.tobytes()


def test_bad_input_is_a_clear_error():
    surf = Surf()
    with pytest.raises(ValueError, match="expected shape"):
        surf.extract(np.zeros(10, np.uint8))
    with pytest.raises(ValueError, match="expected shape"):
        surf.extract(np.zeros((4, 4, 4, 4), np.uint8))
    with pytest.raises(TypeError, match="dtype"):
        surf.extract(np.zeros((32, 32), np.int32))
    with pytest.raises(ValueError, match="points"):
        surf.describe_at(np.zeros((32, 32)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="SURF preset 'nope'"):
        Surf("nope")
    with pytest.raises(ValueError, match="n_octave_layers"):
        SurfConfig(n_octave_layers=0)
    # an image too small for any filter gives no keypoints, not an error
    assert len(surf.extract(np.zeros((8, 8), np.float32))) == 0


def test_homographies_and_evaluation_helpers():
    from dynlcd.features.evaluation import (
        apply_homography,
        matching_score,
        repeatability,
        warp_homography,
    )

    shape = (120, 160)
    c = np.array([[79.5, 59.5]])
    for kind, v in (("rotation", 30.0), ("scale", 1.5), ("identity", 0.0)):
        np.testing.assert_allclose(apply_homography(warp_homography(kind, v, shape), c), c, atol=1e-9)
    R = warp_homography("rotation", 90.0, shape)
    np.testing.assert_allclose(apply_homography(R, [[89.5, 59.5]]), [[79.5, 69.5]], atol=1e-9)
    Hv = warp_homography("viewpoint", 0.2, shape)
    np.testing.assert_allclose(apply_homography(Hv, [[0.0, 0.0]]), [[16.0, 0.0]], atol=1e-4)
    with pytest.raises(ValueError, match="kind"):
        warp_homography("shear", 1.0, shape)
    img = textured(7)
    f = Surf().extract(img)
    assert repeatability(f.keypoints, f.keypoints, np.eye(3), shape, shape) == 1.0
    assert matching_score(f, f, np.eye(3), shape, shape) == 1.0
    # a shifted copy of the keypoints is not repeated
    assert repeatability(f.keypoints, f.keypoints + 10, np.eye(3), shape, shape) < 0.2
