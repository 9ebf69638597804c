"""KITTI odometry loader (also the synthetic world's layout): tiny trees in tmp_path and the real data."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dynlcd.datasets import DatasetFormatError, KittiOdometry, get_dataset
from dynlcd.datasets.base import read_pose_rows, read_scan
from dynlcd.datasets.kitti import is_moving, read_kitti_calib, split_labels

TR = np.array([[0, -1, 0, 0.1], [0, 0, -1, -0.05], [1, 0, 0, -0.3], [0, 0, 0, 1.0]])


def write_calib(path, tr=TR, drop=None, short=None):
    lines = []
    for k in ("P0", "P1", "P2", "P3", "Tr"):
        if k == drop:
            continue
        vals = (tr[:3].ravel() if k == "Tr" else np.arange(12.0) + int(k[1]) if k != "Tr" else None)
        if k == short:
            vals = vals[:11]
        lines.append(f"{k}: " + " ".join(f"{v:.12e}" for v in vals))
    path.write_text("\n".join(lines) + "\n")


def make_tree(root, n=5, seq="03", *, images=True, labels=True, dynamic=True, rng=None):
    """A complete KITTI-layout sequence of n frames with known content."""
    rng = rng or np.random.default_rng(0)
    s = root / "sequences" / seq
    for d in ("velodyne", "image_0", "image_2", "labels", "dynamic_0", "dynamic_2"):
        (s / d).mkdir(parents=True)
    write_calib(s / "calib.txt")
    (s / "times.txt").write_text("".join(f"{0.1 * i:.6e}\n" for i in range(n)))
    (root / "poses").mkdir()
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = np.arange(n) * 1.5  # camera z forward
    (root / "poses" / f"{seq}.txt").write_text(
        "".join(" ".join(f"{v:.9e}" for v in p[:3].ravel()) + "\n" for p in poses))
    scans = []
    for i in range(n):
        pts = rng.normal(size=(10 + i, 4)).astype(np.float32)
        pts.tofile(s / "velodyne" / f"{i:06d}.bin")
        scans.append(pts)
        lab = (np.arange(10 + i, dtype=np.uint32) % 3 + 250) | (np.uint32(7) << 16)
        if labels:
            lab.tofile(s / "labels" / f"{i:06d}.label")
        if images:
            g = np.full((6, 8), i * 10, np.uint8)
            cv2.imwrite(str(s / "image_0" / f"{i:06d}.png"), g)
            rgb = np.zeros((6, 8, 3), np.uint8)
            rgb[..., 0] = 200  # red channel
            cv2.imwrite(str(s / "image_2" / f"{i:06d}.png"), rgb[..., ::-1])
        if dynamic:
            m = np.zeros((6, 8), np.uint8)
            m[i % 6, :] = 255
            cv2.imwrite(str(s / "dynamic_0" / f"{i:06d}.png"), m)
            cv2.imwrite(str(s / "dynamic_2" / f"{i:06d}.png"), m)
    return poses, scans


def test_reads_every_modality(tmp_path):
    poses, scans = make_tree(tmp_path)
    ds = KittiOdometry(tmp_path, 3)
    assert len(ds) == 5 and ds.sequence == "03"
    assert set(ds.modalities) == {"velodyne", "image_0", "image_2", "labels", "dynamic_0", "dynamic_2"}
    f = ds[2]
    np.testing.assert_array_equal(f.scan, scans[2])
    assert f.scan.dtype == np.float32 and f.scan.shape == (12, 4)
    assert f.labels.dtype == np.uint32 and len(f.labels) == 12
    assert f.image_0.shape == (6, 8) and f.image_0[0, 0] == 20
    assert f.image_2.shape == (6, 8, 3) and f.image_2[0, 0].tolist() == [200, 0, 0]  # RGB order
    assert f.dynamic_0.dtype == bool and f.dynamic_0[2].all() and f.dynamic_0.sum() == 8
    assert f.timestamp == pytest.approx(0.2)
    np.testing.assert_allclose(f.pose, poses[2])
    assert ds[-1].index == 4
    with pytest.raises(IndexError):
        ds[5]


def test_poses_camera_and_lidar_frame(tmp_path):
    poses, _ = make_tree(tmp_path)
    ds = KittiOdometry(tmp_path, "03", modalities=("velodyne",))
    assert ds.poses.shape == (5, 4, 4)
    np.testing.assert_allclose(ds.calib["Tr"], TR)
    assert ds.calib["P2"].shape == (3, 4)
    pl = ds.poses_lidar
    np.testing.assert_allclose(pl, np.linalg.inv(TR) @ poses @ TR)
    # camera z forward is LiDAR x forward under this Tr: motion along +x
    assert np.allclose(pl[:, 0, 3], np.arange(5) * 1.5, atol=1e-9)
    assert ds.modalities == ("velodyne",) and ds[0].image_0 is None


def test_synthetic_factory_alias_and_truth(tmp_path):
    make_tree(tmp_path)
    ds = get_dataset("synthetic", tmp_path, sequence=3)
    gt = ds.loop_truth(radius=2.0, min_gap=1)
    assert gt.convention["dataset"] == "kitti/03"
    # frames 1.5 m apart along z: i matches j when i - j > 1 and 1.5 (i - j) <= 2 -> none
    assert not gt.has_loop.any()
    gt = ds.loop_truth(radius=3.0, min_gap=1)
    assert gt.matches(4).tolist() == [2]
    with pytest.raises(TypeError, match="sequence"):
        get_dataset("kitti", tmp_path)
    with pytest.raises(ValueError, match="unknown dataset"):
        get_dataset("kitty", tmp_path)


def test_lazy_reading_reads_only_the_frame(tmp_path, monkeypatch):
    make_tree(tmp_path, n=4)
    ds = KittiOdometry(tmp_path, 3)
    import dynlcd.datasets.kitti as K

    calls = []
    real = K.read_scan
    monkeypatch.setattr(K, "read_scan", lambda p, **kw: calls.append(p.name) or real(p, **kw))
    ds[1]
    assert calls == ["000001.bin"]


def test_corrupted_scan_names_file(tmp_path):
    make_tree(tmp_path)
    bad = tmp_path / "sequences" / "03" / "velodyne" / "000001.bin"
    bad.write_bytes(b"\x00" * 20)
    ds = KittiOdometry(tmp_path, 3)
    with pytest.raises(DatasetFormatError, match=r"000001\.bin.*multiple of 16"):
        ds[1]
    ds[0]  # other frames still read


def test_nan_points_refused(tmp_path):
    make_tree(tmp_path)
    p = tmp_path / "sequences" / "03" / "velodyne" / "000000.bin"
    pts = np.ones((3, 4), np.float32)
    pts[1, 2] = np.nan
    pts.tofile(p)
    with pytest.raises(DatasetFormatError, match=r"000000\.bin: 1 of 3 points"):
        KittiOdometry(tmp_path, 3).scan(0)
    assert np.isnan(KittiOdometry(tmp_path, 3, check_nan=False).scan(0)).sum() == 1


def test_label_count_must_match_scan(tmp_path):
    make_tree(tmp_path)
    np.zeros(3, np.uint32).tofile(tmp_path / "sequences" / "03" / "labels" / "000002.label")
    with pytest.raises(DatasetFormatError, match=r"000002\.label: 3 labels but the scan has 12"):
        KittiOdometry(tmp_path, 3)[2]


@pytest.mark.parametrize("kind", ["short", "drop"])
def test_malformed_calib(tmp_path, kind):
    make_tree(tmp_path)
    c = tmp_path / "sequences" / "03" / "calib.txt"
    write_calib(c, short="P2") if kind == "short" else write_calib(c, drop="Tr")
    msg = r"calib\.txt, line 3: P2 expected 12 values, got 11" if kind == "short" else r"calib\.txt: missing Tr"
    with pytest.raises(DatasetFormatError, match=msg):
        KittiOdometry(tmp_path, 3)


def test_missing_calib_only_blocks_lidar_poses(tmp_path):
    make_tree(tmp_path)
    (tmp_path / "sequences" / "03" / "calib.txt").unlink()
    ds = KittiOdometry(tmp_path, 3)
    assert ds.calib is None and ds.poses is not None
    with pytest.raises(FileNotFoundError, match="calib.txt"):
        _ = ds.poses_lidar


def test_malformed_poses_wrong_columns(tmp_path):
    make_tree(tmp_path)
    p = tmp_path / "poses" / "03.txt"
    lines = p.read_text().splitlines()
    lines[3] = " ".join(lines[3].split()[:11])
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetFormatError, match=r"03\.txt, line 4: expected 12 pose values, got 11"):
        KittiOdometry(tmp_path, 3)


def test_counts_disagree(tmp_path):
    make_tree(tmp_path)
    (tmp_path / "sequences" / "03" / "image_2" / "000004.png").unlink()
    with pytest.raises(DatasetFormatError, match=r"image_2: 4 files but .*times\.txt has 5 frames"):
        KittiOdometry(tmp_path, 3)
    ds = KittiOdometry(tmp_path, 3, strict=False)
    assert ds.available("image_2").tolist() == [0, 1, 2, 3]
    assert ds[4].image_2 is None and ds[4].image_0 is not None
    with pytest.raises(FileNotFoundError, match="image_2: no file for frame 000004"):
        ds.image(4, cam=2)
    # poses vs times
    (tmp_path / "sequences" / "03" / "times.txt").write_text("0\n0.1\n")
    with pytest.raises(DatasetFormatError, match=r"times\.txt has 2 frames but .*03\.txt has 5 poses"):
        KittiOdometry(tmp_path, 3, strict=False)


def test_frame_beyond_count_and_bad_names(tmp_path):
    make_tree(tmp_path)
    v = tmp_path / "sequences" / "03" / "velodyne"
    np.zeros((1, 4), np.float32).tofile(v / "000009.bin")
    with pytest.raises(DatasetFormatError, match="frame 000009 is beyond the 5 frames"):
        KittiOdometry(tmp_path, 3, strict=False)
    (v / "000009.bin").unlink()
    np.zeros((1, 4), np.float32).tofile(v / "scan.bin")
    with pytest.raises(DatasetFormatError, match="scan.bin: expected a frame-number"):
        KittiOdometry(tmp_path, 3)


def test_mask_image_shape_mismatch(tmp_path):
    make_tree(tmp_path)
    cv2.imwrite(str(tmp_path / "sequences" / "03" / "dynamic_0" / "000001.png"), np.zeros((3, 3), np.uint8))
    with pytest.raises(DatasetFormatError, match="mask shape"):
        KittiOdometry(tmp_path, 3)[1]


def test_missing_root_and_sequence(tmp_path):
    with pytest.raises(FileNotFoundError, match="sequences"):
        KittiOdometry(tmp_path, 0)
    make_tree(tmp_path)
    with pytest.raises(FileNotFoundError, match="sequences/07"):
        KittiOdometry(tmp_path, 7)
    # a parent folder holding dataset/ is accepted
    assert len(KittiOdometry(tmp_path.parent / tmp_path.name, 3)) == 5


def test_label_helpers():
    lab = np.array([252 | (3 << 16), 40, 259, 251], np.uint32)
    sem, inst = split_labels(lab)
    assert sem.tolist() == [252, 40, 259, 251] and inst.tolist() == [3, 0, 0, 0]
    assert is_moving(lab).tolist() == [True, False, True, False]


def test_read_scan_roundtrip_is_fromfile(tmp_path):
    pts = np.random.default_rng(1).normal(size=(100, 4)).astype(np.float32)
    pts.tofile(tmp_path / "a.bin")
    np.testing.assert_array_equal(read_scan(tmp_path / "a.bin"), np.fromfile(tmp_path / "a.bin", np.float32).reshape(-1, 4))
    with pytest.raises(FileNotFoundError):
        read_pose_rows(tmp_path / "nope.txt", 12)


# -- real data ----------------------------------------------------------------

def test_real_kitti_08_loop_pair(shared_data):
    ds = get_dataset("kitti", shared_data / "kitti" / "odometry" / "dataset", sequence=8, strict=False)
    assert len(ds) == 4071 and ds.available("velodyne").tolist() == [720, 1500]
    a, b = ds[720], ds[1500]
    assert a.scan.shape[1] == 4 and a.scan.dtype == np.float32 and len(a.labels) == len(a.scan)
    assert int(is_moving(b.labels).sum()) == 278  # the README's 278 moving-person points
    d = np.linalg.norm(a.pose[:3, 3] - b.pose[:3, 3])
    assert 3.0 < d < 4.0  # "about 3.6 m apart"
    # LiDAR-frame poses place the two (reverse-direction) scans on each other: above-ground
    # points are much closer than with no transform or with the camera-frame poses used as-is
    from scipy.spatial import cKDTree

    A, B = a.scan[a.scan[:, 2] > -1.0, :3], b.scan[b.scan[:, 2] > -1.0, :3][::5]

    def median_gap(poses):
        wa = A @ poses[720, :3, :3].T + poses[720, :3, 3]
        wb = B @ poses[1500, :3, :3].T + poses[1500, :3, 3]
        return np.median(cKDTree(wa).query(wb)[0])

    lidar = median_gap(ds.poses_lidar)
    assert lidar < 1.0
    assert lidar < 0.5 * median_gap(np.tile(np.eye(4), (len(ds), 1, 1)))
    assert lidar < 0.5 * median_gap(ds.poses)
    assert ds.loop_truth().is_match(1500, 720)


def test_real_kitti_00_scans_and_images(shared_data):
    ds = KittiOdometry(shared_data / "kitti" / "odometry" / "dataset", 0, strict=False)
    assert ds.available("velodyne").tolist() == [0, 1, 5, 15]
    assert ds.available("image_0").tolist() == [0, 1, 2, 3, 4]
    f = ds[0]
    assert f.image_0.shape == (376, 1241) and f.image_0.dtype == np.uint8 and f.scan.shape[1] == 4
    # LiDAR points projected into camera 0 with P0 · Tr land in the image
    P, Tr = ds.calib["P0"], ds.calib["Tr"]
    pts = f.scan[f.scan[:, 0] > 5, :3]
    cam = (Tr[:3, :3] @ pts.T).T + Tr[:3, 3]
    uvw = (P[:, :3] @ cam.T).T + P[:, 3]
    uv = uvw[:, :2] / uvw[:, 2:]
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < 1241) & (uv[:, 1] >= 0) & (uv[:, 1] < 376)
    assert inside.mean() > 0.3
    with pytest.raises(DatasetFormatError, match="strict=False"):
        KittiOdometry(shared_data / "kitti" / "odometry" / "dataset", 0)


@pytest.mark.parametrize("seq", [f"{i:02d}" for i in range(11)])
def test_real_poses_and_times_agree(shared_data, seq):
    ds = KittiOdometry(shared_data / "kitti", seq, strict=False)
    assert ds.poses.shape == (len(ds), 4, 4) and len(ds.times) == len(ds)
    assert np.allclose(ds.poses[0], np.eye(4), atol=1e-5)
    assert (ds.calib is None) == (seq == "03")


def test_real_calib_matches_file(shared_data):
    c = read_kitti_calib(shared_data / "kitti" / "odometry" / "dataset" / "sequences" / "08" / "calib.txt")
    assert c["P0"][0, 0] == pytest.approx(707.0912) and c["Tr"].shape == (4, 4)
    np.testing.assert_allclose(c["Tr"][:3, :3] @ c["Tr"][:3, :3].T, np.eye(3), atol=1e-5)


def test_point_times_of_the_synthetic_world(tmp_path):
    make_tree(tmp_path, n=2)
    d = tmp_path / "sequences" / "03" / "velodyne_time"
    d.mkdir()
    np.linspace(-0.05, 0.05, 10, dtype=np.float32).tofile(d / "000000.bin")
    np.zeros(3, np.float32).tofile(d / "000001.bin")  # frame 1 has 11 points
    ds = KittiOdometry(tmp_path, 3)
    assert "velodyne_time" in ds.modalities
    np.testing.assert_allclose(ds[0].extra["point_time"], np.linspace(-0.05, 0.05, 10), rtol=1e-6)
    assert ds.point_time(1).shape == (3,)
    with pytest.raises(DatasetFormatError, match="3 point times but the scan has 11 points"):
        ds[1]
