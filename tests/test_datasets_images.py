"""Image-folder, multi-traversal (Nordland-style) and VPR-Bench loaders."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dynlcd.datasets import (
    DatasetFormatError,
    ImageSequence,
    MultiTraversal,
    VprBench,
    convert_vpr_bench_truth,
    get_dataset,
    load_truth,
    read_vpr_bench_truth,
)
from dynlcd.datasets.imagefolder import read_positions
from dynlcd.groundtruth import LoopTruth


def write_images(folder, names, shape=(4, 5)):
    folder.mkdir(parents=True, exist_ok=True)
    for k, n in enumerate(names):
        cv2.imwrite(str(folder / n), np.full(shape, 10 * k, np.uint8))


def test_image_sequence_natural_order_and_stack(tmp_path):
    write_images(tmp_path / "seq", ["img10.png", "img2.png", "img1.png"])
    (tmp_path / "seq" / "notes.txt").write_text("x")
    ds = ImageSequence(tmp_path / "seq", gray=True)
    assert ds.names == ["img1.png", "img2.png", "img10.png"]
    assert ds[0].image[0, 0] == 20 and ds[2].name == "img10"  # img1 was written third (value 20)
    st = ds.stack(size=(10, 8))
    assert st.shape == (3, 8, 10) and st.dtype == np.uint8
    assert ds.poses is None and len(ds) == 3


def test_image_sequence_with_positions_and_truth(tmp_path):
    write_images(tmp_path / "seq", [f"{k:03d}.png" for k in range(4)])
    xy = np.array([[0, 0], [10, 0], [20, 0], [0.5, 0]])
    ds = ImageSequence(tmp_path / "seq", poses=xy)
    assert ds.poses.shape == (4, 4, 4) and ds[3].pose[0, 3] == 0.5
    gt = ds.loop_truth(radius=1.0, min_gap=1)
    assert gt.matches(3).tolist() == [0]
    m = np.zeros((4, 4), bool)
    m[3, 0] = True
    np.save(tmp_path / "gt.npy", m)
    ds2 = ImageSequence(tmp_path / "seq", truth=tmp_path / "gt.npy")
    assert ds2.loop_truth().matches(3).tolist() == [0]
    with pytest.raises(DatasetFormatError, match="4 poses|poses for"):
        ImageSequence(tmp_path / "seq", poses=xy[:3])
    with pytest.raises(DatasetFormatError, match="ground truth has 3 rows"):
        ImageSequence(tmp_path / "seq", truth=LoopTruth.from_pairs(3, []))


def test_load_truth_refuses_pickle(tmp_path):
    obj = np.empty((1, 2), dtype=object)
    obj[0, 0], obj[0, 1] = 0, [0]
    np.save(tmp_path / "obj.npy", obj, allow_pickle=True)
    with pytest.raises(DatasetFormatError, match="pickled objects"):
        load_truth(tmp_path / "obj.npy")


def test_positions_file_formats(tmp_path):
    p = tmp_path / "pos.csv"
    p.write_text("# name, x, y\na.png, 1, 2\nb.png, 3, 4\n")
    names, xyz = read_positions(p)
    assert names == ["a.png", "b.png"] and xyz.tolist() == [[1, 2], [3, 4]]
    p.write_text("0 0 0\n1 1\n")
    with pytest.raises(DatasetFormatError, match="different numbers"):
        read_positions(p)
    p.write_text("60.0 10.0\n60.0 10.001\n")
    _, xy = read_positions(p, latlon=True)
    assert np.linalg.norm(xy[1] - xy[0]) == pytest.approx(111_195 * 0.001 * np.cos(np.deg2rad(60)), rel=1e-3)


def test_multi_traversal_alignment(tmp_path):
    names = [f"images-{k:05d}.png" for k in range(10, 60, 10)]
    write_images(tmp_path / "summer", names)
    write_images(tmp_path / "winter", names[::-1])  # different content order, same names
    ds = get_dataset("nordland", tmp_path, gray=True)
    assert ds.traversals == ["summer", "winter"] and len(ds) == 5
    assert ds["winter"].names == ds["summer"].names == names
    f = ds[1]
    assert set(f.extra["images"]) == {"summer", "winter"}
    assert f.extra["images"]["summer"][0, 0] == 10 and f.extra["images"]["winter"][0, 0] == 30
    gt = ds.truth(tolerance=1)
    assert gt.shape == (5, 5) and gt.matches(0).tolist() == [0, 1]
    # a frame missing in one traversal
    (tmp_path / "winter" / names[2]).unlink()
    with pytest.raises(DatasetFormatError, match=r"summer: 5 images, 1 without a counterpart"):
        MultiTraversal(tmp_path)
    assert len(MultiTraversal(tmp_path, strict=False)) == 4


def test_multi_traversal_positions(tmp_path):
    names = [f"{k}.png" for k in range(4)]
    write_images(tmp_path / "a", names)
    write_images(tmp_path / "b", names)
    (tmp_path / "pos.txt").write_text("".join(f"{k}.png {3.0 * k} 0\n" for k in (3, 2, 1, 0)))
    ds = MultiTraversal(tmp_path, positions=tmp_path / "pos.txt")
    assert ds.poses[:, 0, 3].tolist() == [0, 3, 6, 9]  # matched by stem, not line order
    gt = ds.truth(radius=3.5)
    assert gt.matches(1).tolist() == [0, 1, 2]
    (tmp_path / "pos.txt").write_text("0.png 0 0\n")
    with pytest.raises(DatasetFormatError, match="no position for 3 frames"):
        MultiTraversal(tmp_path, positions=tmp_path / "pos.txt")


def make_vpr(root, nq=4, nr=5):
    write_images(root / "query", [f"{k:07d}.jpg" for k in range(nq)])
    write_images(root / "ref", [f"{k:07d}.jpg" for k in range(nr)])
    gt = np.empty((nq, 2), dtype=object)
    for q in range(nq):
        gt[q, 0] = q
        gt[q, 1] = [r for r in (q, q + 1) if r < nr]
    np.save(root / "ground_truth_new.npy", gt, allow_pickle=True)


def test_vpr_bench_convert_once_then_plain(tmp_path):
    make_vpr(tmp_path)
    ds = VprBench(tmp_path, ground_truth=tmp_path / "ground_truth_new.npy")  # parsed, never unpickled
    np.testing.assert_array_equal(VprBench(tmp_path).truth.to_matrix(), ds.truth.to_matrix())  # found on its own
    assert ds.truth.shape == (4, 5) and ds.truth.matches(3).tolist() == [3, 4]
    assert ds[2].extra["matches"].tolist() == [2, 3] and ds[2].image.shape[:2] == (4, 5)
    out = convert_vpr_bench_truth(tmp_path / "ground_truth_new.npy", tmp_path / "ground_truth.npz", 4, 5)
    with np.load(out, allow_pickle=False) as z:  # plain arrays only
        assert z["indices"].dtype == np.int64
    ds2 = VprBench(tmp_path)
    np.testing.assert_array_equal(ds2.truth.to_matrix(), ds.truth.to_matrix())


def test_vpr_bench_bad_truth(tmp_path):
    make_vpr(tmp_path)
    gt = np.empty((1, 2), dtype=object)
    gt[0, 0], gt[0, 1] = 0, [9]
    np.save(tmp_path / "bad.npy", gt, allow_pickle=True)
    with pytest.raises(DatasetFormatError, match="1 rows for 4 queries"):
        read_vpr_bench_truth(tmp_path / "bad.npy", 4, 5)
    with pytest.raises(DatasetFormatError, match="row 0: reference 9 outside the 5 references"):
        read_vpr_bench_truth(tmp_path / "bad.npy", 1, 5)
    np.save(tmp_path / "shape.npy", np.empty((2, 3), dtype=object), allow_pickle=True)
    with pytest.raises(DatasetFormatError, match=r"expected an \(N, 2\) array"):
        read_vpr_bench_truth(tmp_path / "shape.npy")
    LoopTruth.from_pairs((3, 5), [[0, 0]]).save(tmp_path / "small.npz")
    with pytest.raises(DatasetFormatError, match="ground truth is 3×5 but there are 4 queries"):
        VprBench(tmp_path, ground_truth=tmp_path / "small.npz")


# -- real data ----------------------------------------------------------------

def test_real_nordland(shared_data):
    ds = MultiTraversal(shared_data / "nordland", gray=True)
    assert ds.traversals == ["summer", "winter"] and len(ds) == 1788
    assert ds.names[0] == "images-00010.png" and ds.names[-1] == "images-17880.png"
    img = ds["winter"][0].image
    assert img.shape == (32, 64) and img.dtype == np.uint8
    st = ds["summer"].stack(indices=range(0, 100, 10))
    assert st.shape == (10, 32, 64)


def test_real_corridor(shared_data, tmp_path):
    root = shared_data / "corridor"
    ds = get_dataset("corridor", root, ground_truth=root / "ground_truth_new.npy")
    assert len(ds.query) == len(ds.ref) == 111 and ds.truth.shape == (111, 111)
    assert ds.truth.has_loop.all() and ds.truth.matches(0).tolist() == [0, 1, 2]
    # every query's own index is among its matches (the traversals are aligned)
    assert all(ds.truth.is_match(i, i) for i in range(111))
    out = convert_vpr_bench_truth(root / "ground_truth_new.npy", tmp_path / "gt.npz", 111, 111)
    assert load_truth(out).to_matrix().sum() == len(ds.truth.indices)


def test_real_unknown_sequence_folder(shared_data):
    ds = ImageSequence(shared_data / "kitti" / "image_0_unknown_sequence", gray=True)
    assert len(ds) == 20 and ds[0].image.shape == (376, 1241) and ds.names[0] == "000100.png"


def test_loop_truth_prefers_the_file_and_seconds_use_the_timestamps(tmp_path):
    import cv2
    import scipy.sparse

    from dynlcd.datasets.imagefolder import ImageSequence, load_truth
    from dynlcd.groundtruth import LoopTruth

    for i in range(6):
        cv2.imwrite(str(tmp_path / f"{i:03d}.png"), np.full((8, 8), 10 * i, np.uint8))
    pos = np.c_[np.zeros(6), np.zeros(6)]  # every frame at one spot: poses alone give many loops
    file_truth = LoopTruth.from_pairs((6, 6), [(5, 0)])
    seq = ImageSequence(tmp_path, poses=pos, times=np.arange(6) * 10.0, truth=file_truth)
    assert seq.loop_truth(radius=1.0, min_gap=1) is file_truth
    timed = ImageSequence(tmp_path, poses=pos, times=np.arange(6) * 10.0)
    t = timed.loop_truth(radius=1.0, min_gap=35.0, gap_unit="seconds")  # only 40 s and more apart
    assert sorted(map(tuple, t.pairs.tolist())) == [(4, 0), (5, 0), (5, 1)]
    m = np.zeros((6, 6), bool)
    m[5, 0] = m[4, 1] = True
    scipy.sparse.save_npz(tmp_path / "gt.npz", scipy.sparse.csr_matrix(m))
    loaded = load_truth(tmp_path / "gt.npz")
    assert loaded.is_match(5, 0) and loaded.is_match(4, 1) and not loaded.is_match(5, 1)


def test_loop_truth_rejects_unsorted_rows():
    from dynlcd.groundtruth import LoopTruth

    with pytest.raises(ValueError, match="increasing"):
        LoopTruth((2, 5), [0, 2, 3], [4, 1, 0])
