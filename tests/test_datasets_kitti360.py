"""KITTI-360 loader on a tiny tree built per the published layout."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dynlcd.datasets import DatasetFormatError, Kitti360, get_dataset
from dynlcd.datasets.kitti360 import drive_name, read_kitti360_timestamps

DRIVE = "2013_05_28_drive_0003_sync"
CAM_TO_POSE = np.array([[0, 0, 1, 1.5], [-1, 0, 0, 0.1], [0, -1, 0, -0.2], [0, 0, 0, 1.0]])
CAM_TO_VELO = np.array([[0, 0, 1, 0.8], [-1, 0, 0, 0.3], [0, -1, 0, -0.1], [0, 0, 0, 1.0]])
POSED = [2, 3, 4, 7, 8, 9]  # frames 0, 1, 5, 6 have no pose


def fmt(v):
    return " ".join(f"{x:.9e}" for x in np.ravel(v))


def make_tree(root, n_raw=10, posed=POSED, cam0=True):
    rng = np.random.default_rng(0)
    velo = root / "data_3d_raw" / DRIVE / "velodyne_points"
    (velo / "data").mkdir(parents=True)
    img = root / "data_2d_raw" / DRIVE / "image_00" / "data_rect"
    img.mkdir(parents=True)
    for k in range(n_raw):
        rng.normal(size=(20, 4)).astype(np.float32).tofile(velo / "data" / f"{k:010d}.bin")
        cv2.imwrite(str(img / f"{k:010d}.png"), np.full((4, 6, 3), k, np.uint8))
    (velo / "timestamps.txt").write_text(
        "".join(f"2013-05-28 08:46:{2 + 0.1 * k:012.9f}\n" for k in range(n_raw)))
    cal = root / "calibration"
    cal.mkdir()
    (cal / "calib_cam_to_pose.txt").write_text(
        "".join(f"image_0{c}: {fmt(CAM_TO_POSE[:3])}\n" for c in range(4)))
    (cal / "calib_cam_to_velo.txt").write_text(fmt(CAM_TO_VELO[:3]) + "\n")
    (cal / "perspective.txt").write_text(
        f"image_00: 1408 376\nP_rect_00: {fmt(np.arange(12.0))}\nR_rect_00: {fmt(np.eye(3))}\n"
        f"P_rect_01: {fmt(np.arange(12.0) + 1)}\nR_rect_01: {fmt(np.eye(3))}\n")
    poses = root / "data_poses" / DRIVE
    poses.mkdir(parents=True)
    imu = np.tile(np.eye(4), (len(posed), 1, 1))
    imu[:, 0, 3] = np.asarray(posed, float) * 2.0  # 2 m per raw frame along x
    (poses / "poses.txt").write_text("".join(f"{f} {fmt(p[:3])}\n" for f, p in zip(posed, imu, strict=True)))
    if cam0:
        c0 = imu @ CAM_TO_POSE
        (poses / "cam0_to_world.txt").write_text("".join(f"{f} {fmt(p)} \n" for f, p in zip(posed, c0, strict=True)))
    return imu


def test_posed_frames_and_mapping(tmp_path):
    imu = make_tree(tmp_path)
    ds = Kitti360(tmp_path, 3)
    assert ds.drive == DRIVE and ds.n_raw == 10 and len(ds) == 6
    assert ds.frame_ids.tolist() == POSED
    assert ds.index_of(7) == 3 and ds.index_of(5) == -1 and ds.index_of([2, 0, 99]).tolist() == [0, -1, -1]
    f = ds[3]
    assert f.frame_id == 7 and f.name == "0000000007"
    assert f.image_0.shape == (4, 6, 3) and f.image_0[0, 0, 0] == 7  # the raw frame's file
    assert f.scan.shape == (20, 4) and f.scan.dtype == np.float32
    assert f.timestamp == pytest.approx(0.7)
    assert ds.pose_frame == "cam0_rect_to_world"
    np.testing.assert_allclose(ds.poses, imu @ CAM_TO_POSE, atol=1e-9)
    np.testing.assert_allclose(ds.poses_imu, imu, atol=1e-9)
    np.testing.assert_allclose(ds.poses_lidar, imu @ CAM_TO_POSE @ np.linalg.inv(CAM_TO_VELO), atol=1e-9)
    assert ds.calib["P_rect_00"].shape == (3, 4) and ds.calib["R_rect_01"].shape == (3, 3)
    assert ds.available("velodyne").tolist() == list(range(10))


def test_all_frames_mode(tmp_path):
    make_tree(tmp_path)
    ds = get_dataset("kitti-360", tmp_path, drive=DRIVE, frames="all")
    assert len(ds) == 10 and ds.poses is None
    assert ds[5].pose is None and ds[7].pose is not None and ds.index_of(5) == 5
    assert ds.times.shape == (10,)


def test_imu_poses_when_no_cam0(tmp_path):
    imu = make_tree(tmp_path, cam0=False)
    ds = Kitti360(tmp_path, 3)
    assert ds.pose_frame == "imu_to_world" and ds.poses_cam0 is None
    np.testing.assert_allclose(ds.poses, imu)


def test_frame_gap_counts_raw_frames(tmp_path):
    make_tree(tmp_path)
    ds = Kitti360(tmp_path, 3)
    # positions 2 m per raw frame: with radius 100 every pair is close; a gap of 4 raw frames
    gt = ds.loop_truth(radius=100.0, min_gap=4)
    # raw 7 sees raw 2 (gap 5 > 4) but not 3 (gap 4); dataset indices would wrongly allow 3 -> 0 only
    assert ds.frame_ids[gt.matches(3)].tolist() == [2]
    assert ds.frame_ids[gt.matches(5)].tolist() == [2, 3, 4]
    assert gt.convention["frame_ids"] is True
    gs = ds.loop_truth(radius=100.0, min_gap=0.45, gap_unit="seconds")
    assert ds.frame_ids[gs.matches(3)].tolist() == [2]


def test_malformed_files(tmp_path):
    make_tree(tmp_path)
    p = tmp_path / "data_poses" / DRIVE / "cam0_to_world.txt"
    lines = p.read_text().splitlines()
    lines[1] = " ".join(lines[1].split()[:13])
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetFormatError, match=r"cam0_to_world\.txt, line 2: expected 16 pose values after the frame number, got 12"):
        Kitti360(tmp_path, 3)
    p.unlink()
    q = tmp_path / "data_poses" / DRIVE / "poses.txt"
    q.write_text(q.read_text() + f"15 {fmt(np.eye(4)[:3])}\n")
    with pytest.raises(DatasetFormatError, match="posed frame 15 is beyond the 10 raw frames"):
        Kitti360(tmp_path, 3)
    (tmp_path / "calibration" / "calib_cam_to_velo.txt").write_text("1 2 3\n")
    with pytest.raises(DatasetFormatError, match=r"calib_cam_to_velo\.txt: expected 12 values"):
        Kitti360(tmp_path, 3)


def test_pose_files_must_agree(tmp_path):
    make_tree(tmp_path)
    p = tmp_path / "data_poses" / DRIVE / "cam0_to_world.txt"
    p.write_text("\n".join(p.read_text().splitlines()[:-1]) + "\n")
    with pytest.raises(DatasetFormatError, match="must list the same frames"):
        Kitti360(tmp_path, 3)


def test_corrupted_scan(tmp_path):
    make_tree(tmp_path)
    (tmp_path / "data_3d_raw" / DRIVE / "velodyne_points" / "data" / "0000000004.bin").write_bytes(b"\x00" * 7)
    with pytest.raises(DatasetFormatError, match=r"0000000004\.bin: corrupted scan"):
        Kitti360(tmp_path, 3)[2]


def test_helpers(tmp_path):
    assert drive_name(0) == "2013_05_28_drive_0000_sync" and drive_name(DRIVE) == DRIVE
    t = tmp_path / "t.txt"
    t.write_text("2013-05-28 08:46:02.919712740\n2013-05-28 08:46:03.019712740\n")
    np.testing.assert_allclose(read_kitti360_timestamps(t), [0, 0.1])
    t.write_text("yesterday\n")
    with pytest.raises(DatasetFormatError, match="line 1"):
        read_kitti360_timestamps(t)
    with pytest.raises(FileNotFoundError, match="frames='all'"):
        Kitti360(tmp_path, 0)
