"""BEV rasterisation and BEV-to-camera alignment (dynlcd.bev)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynlcd.bev import (
    BevConfig,
    align_to_camera,
    edge_alignment_ratio,
    point_cloud_to_bev,
    project_points,
)
from dynlcd.datasets.kitti import read_kitti_calib


def test_default_geometry():
    cfg = BevConfig()
    assert cfg.shape == (200, 200)
    # the centre of the top-left pixel is 0.2 m inside the front-left corner
    np.testing.assert_allclose(cfg.pixel_to_metric([[0, 0]]), [[39.8, 39.8]])
    # the sensor origin sits on the corner shared by the four central pixels
    np.testing.assert_allclose(cfg.metric_to_pixel([[0.0, 0.0]]), [[99.5, 99.5]])
    # forward is up (smaller row), left is left (smaller column)
    ahead, left = cfg.metric_to_pixel([[10.0, 0.0], [0.0, 10.0]])
    assert ahead[1] < 99.5 and left[0] < 99.5


@settings(max_examples=50, deadline=None)
@given(st.floats(-40, 40), st.floats(-40, 40), st.floats(0.05, 2.0))
def test_pixel_metric_round_trip(x, y, res):
    cfg = BevConfig(resolution=res)
    xy = np.array([[x, y]])
    np.testing.assert_allclose(cfg.pixel_to_metric(cfg.metric_to_pixel(xy)), xy, atol=1e-9)


def test_rasterise_hand_example():
    pts = np.array([
        [10.2, 5.05, 0.0, 0.2],  # row (40 - 10.2) / 0.4 = 74.5, column 87.375
        [10.1, 5.1, 1.0, 0.6],   # row 74.75, column 87.25: the same cell (74, 87)
        [-39.9, -39.9, -1.0, 1.0],
        [50.0, 0.0, 0.0, 1.0],   # outside the extent
        [0.0, 0.0, 5.0, 1.0],    # above z_range
    ])
    b = point_cloud_to_bev(pts)
    r, c = 74, 87
    assert b.count[r, c] == 2 and b.count.sum() == 3
    assert b.max_height[r, c] == pytest.approx(1.0)
    assert b.mean_height[r, c] == pytest.approx(0.5)
    assert b.image[r, c, 2] == pytest.approx(0.4)  # mean reflectance
    assert b.image[r, c, 1] == pytest.approx((1.0 + 2.5) / 4.0)  # height scaled to z_range
    assert b.image[r, c, 0] == pytest.approx(np.log(3) / np.log(17))
    assert b.count[199, 199] == 1
    np.testing.assert_array_equal(b.cell_of_point[3:], [-1, -1])
    assert b.image.dtype == np.float32 and b.image.min() >= 0 and b.image.max() <= 1
    assert np.isnan(b.mean_height[0, 0])
    lab = b.labels_per_cell(np.array([False, True, False, False, False]))
    assert lab.sum() == 1 and lab[r, c]


def test_rasterise_empty_and_bad_input():
    b = point_cloud_to_bev(np.zeros((0, 4)))
    assert b.image.shape == (200, 200, 3) and b.image.max() == 0
    with pytest.raises(ValueError, match=r"points: expected shape \(N, 3\) or \(N, 4\)"):
        point_cloud_to_bev(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="resolution"):
        BevConfig(resolution=0)
    with pytest.raises(ValueError, match="x_range"):
        BevConfig(x_range=(1, -1))


def test_project_points_hand_example():
    P = np.array([[100.0, 0, 50, 0], [0, 100.0, 40, 0], [0, 0, 1, 0]])
    Tr = np.eye(4)
    xyz = np.array([[0.0, 0.0, 10.0], [1.0, -2.0, 10.0], [0.0, 0.0, -5.0], [10.0, 0.0, 10.0]])
    uv, depth, valid = project_points(xyz, P, Tr, (80, 100))
    np.testing.assert_allclose(uv[0], [50, 40])
    np.testing.assert_allclose(uv[1], [60, 20])
    np.testing.assert_array_equal(valid, [True, True, False, False])  # behind; right of the image
    assert np.isnan(uv[2]).all()
    np.testing.assert_allclose(depth, [10, 10, -5, 10])
    with pytest.raises(ValueError, match=r"P: expected shape \(3, 4\)"):
        project_points(xyz, np.eye(3), Tr, (80, 100))


def test_align_to_camera_synthetic():
    # camera looking along LiDAR +x: the KITTI axes swap (x_cam = -y, y_cam = -z, z_cam = x)
    Tr = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])
    P = np.array([[100.0, 0, 50, 0], [0, 100.0, 40, 0], [0, 0, 1, 0]])
    pts = np.array([[20.0, 0.0, 0.0, 0.5], [-20.0, 0.0, 0.0, 0.5]])
    b = point_cloud_to_bev(pts)
    a = align_to_camera(b, P, Tr, (80, 100))
    assert len(a.valid) == 2 and a.valid.sum() == 1  # the point behind the car is invalid
    k = np.flatnonzero(a.valid)[0]
    assert a.xyz[k, 0] == pytest.approx(19.8)  # cell centre
    assert abs(a.uv[k, 0] - 50) < 2 and abs(a.uv[k, 1] - 40) < 1


@pytest.fixture(scope="module")
def kitti00(shared_data):
    import cv2

    seq = shared_data / "kitti" / "odometry" / "dataset" / "sequences" / "00"
    calib = read_kitti_calib(seq / "calib.txt")
    scan = np.fromfile(seq / "velodyne" / "000000.bin", dtype=np.float32).reshape(-1, 4)
    image = cv2.imread(str(seq / "image_0" / "000000.png"), cv2.IMREAD_GRAYSCALE)
    assert image is not None
    return calib, scan, image


def test_real_scan_projects_onto_structure(kitti00):
    from scipy.spatial.transform import Rotation

    calib, scan, image = kitti00
    uv, depth, valid = project_points(scan[:, :3], calib["P0"], calib["Tr"], image.shape)
    # about the front camera's share of a 360-degree scan
    assert 0.10 < valid.mean() < 0.25
    # depth edges of the scan fall on image edges: the true calibration scores
    # clearly above 1 and above every 2-degree rotation of it
    true = edge_alignment_ratio(scan, image, calib["P0"], calib["Tr"])
    assert true > 1.8
    for axis in "xyz":
        for sign in (1, -1):
            Tr = calib["Tr"].copy()
            Tr[:3, :3] = Rotation.from_euler(axis, 2 * sign, degrees=True).as_matrix() @ Tr[:3, :3]
            assert edge_alignment_ratio(scan, image, calib["P0"], Tr) < true


def test_real_bev_alignment(kitti00):
    calib, scan, image = kitti00
    b = point_cloud_to_bev(scan)
    a = align_to_camera(b, calib["P0"], calib["Tr"], image.shape)
    assert a.valid.sum() > 1000
    # valid cells lie ahead of the car, inside the camera's horizontal field of view
    xy = a.xyz[a.valid, :2]
    assert (xy[:, 0] > 0).all()
    half_fov = np.arctan(image.shape[1] / 2 / calib["P0"][0, 0])
    assert (np.abs(np.arctan2(xy[:, 1], xy[:, 0])) < half_fov + 0.05).all()


def test_cell_points_search_borrows_neighbour_height():
    b = point_cloud_to_bev(np.array([[10.2, 5.05, 0.5, 0.1]]))  # cell (row 74, col 87)
    empty_neighbour = np.array([[88.0, 74.0]])  # column 88: empty, next to it
    far = np.array([[120.0, 74.0]])
    assert np.isnan(b.cell_points(empty_neighbour)[0, 2])
    assert b.cell_points(empty_neighbour, search=1)[0, 2] == pytest.approx(0.5)
    assert np.isnan(b.cell_points(far, search=1)[0, 2])
