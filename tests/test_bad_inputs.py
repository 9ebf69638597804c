"""Bad-input campaign: every entry point refuses bad input up front, in one line naming the file.

Table-driven: each entry point has a list of (name, build) cases; ``build(tmp)``
plants one kind of bad input in a tiny dataset under ``tmp`` and returns the
call to make and a fragment the error must name (the file or argument). Every
case asserts

* a clear error: the expected exception type, one line, naming the file;
* nothing outside the output folder changed (a snapshot of ``tmp`` before
  and after; command-line cases also check the output folder was not made);
* the expensive step was never reached (command-line cases).

The numbered examples of issue 16 are regression tests (``test_issue16_*``).
Segfault-prone paths (non-UTF-8 bytes) run in a subprocess so a crash fails
the test instead of killing pytest.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dynlcd._io import MARKER_NAME, OutputFolderError, atomic_write, check_output_dir, mark_owned
from dynlcd.datasets import (
    DatasetFormatError,
    ImageSequence,
    Kitti360,
    KittiOdometry,
    MultiTraversal,
    VprBench,
)
from dynlcd.datasets.formats import read_key_values, read_pose_rows, read_scan
from dynlcd.datasets.imagefolder import load_truth
from dynlcd.datasets.safe_npy import UnsafeNpyError, read_object_npy
from dynlcd.datasets.vprbench import read_vpr_bench_truth
from dynlcd.groundtruth import LoopTruth, loop_pairs

ROOT = Path(__file__).resolve().parents[1]
COUNTS: dict[str, int] = {}  # kinds of bad input per entry point (reported by test_campaign_size)


# --------------------------------------------------------------------------- helpers


def snapshot(root: Path, exclude: Path | None = None) -> dict:
    """Every entry under ``root`` (but ``exclude``): kind, size, content hash, symlink target."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        d = Path(dirpath)
        if exclude is not None and (d == exclude or exclude in d.parents):
            dirnames[:] = []
            continue
        for n in dirnames + filenames:
            p = d / n
            if exclude is not None and p == exclude:
                continue
            if p.is_symlink():
                out[p] = ("link", os.readlink(p))
            elif p.is_file():
                out[p] = ("file", hashlib.sha256(p.read_bytes()).hexdigest())
            else:
                out[p] = ("dir",)
    return out


def decoy(tmp: Path) -> Path:
    """A user's folder beside the command's: files, a sub-folder and a symlink that must never change."""
    d = tmp / "decoy"
    (d / "sub").mkdir(parents=True, exist_ok=True)
    (d / "notes.txt").write_text("the user's notes")
    (d / "sub" / "data.bin").write_bytes(bytes(range(256)))
    if not (d / "link").is_symlink():
        (d / "link").symlink_to(d / "notes.txt")
    return d


def assert_clear(message: str, *names: str) -> None:
    """One line, names one of ``names``, no traceback."""
    text = message.strip()
    assert text, "empty error message"
    assert "\n" not in text, f"not one line: {text!r}"
    assert "Traceback" not in text
    assert any(n in text for n in names), f"{text!r} names none of {names}"


def check_case(tmp_path, build, exc=(ValueError, OSError)):
    """Run one table case: build, snapshot, call, assert a clear error and an untouched tree."""
    call, name = build(tmp_path)
    before = snapshot(tmp_path)
    with pytest.raises(exc) as info:
        call()
    assert_clear(str(info.value), name)
    assert snapshot(tmp_path) == before, "the refused call changed files"
    return info.value


def fmt(v) -> str:
    return " ".join(f"{x:.9e}" for x in np.ravel(v))


# --------------------------------------------------------------------------- a tiny KITTI tree

TR = np.array([[0, -1, 0, 0.1], [0, 0, -1, -0.05], [1, 0, 0, -0.3], [0, 0, 0, 1.0]])
P0 = np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]])


def kitti_tree(root: Path, n: int = 4, seq: str = "00") -> Path:
    s = root / "sequences" / seq
    for d in ("velodyne", "image_0", "labels"):
        (s / d).mkdir(parents=True)
    (s / "calib.txt").write_text("".join(f"P{k}: {fmt(P0)}\n" for k in range(4)) + f"Tr: {fmt(TR[:3])}\n")
    (s / "times.txt").write_text("".join(f"{0.1 * i:.6e}\n" for i in range(n)))
    (root / "poses").mkdir(parents=True)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 2, 3] = np.arange(n) * 1.5
    (root / "poses" / f"{seq}.txt").write_text("".join(fmt(p[:3]) + "\n" for p in poses))
    rng = np.random.default_rng(0)
    for i in range(n):
        rng.normal(size=(10, 4)).astype(np.float32).tofile(s / "velodyne" / f"{i:06d}.bin")
        (np.arange(10, dtype=np.uint32) % 3).tofile(s / "labels" / f"{i:06d}.label")
        cv2.imwrite(str(s / "image_0" / f"{i:06d}.png"), np.full((6, 8), i * 10, np.uint8))
    return s


def _kitti(edit, access=lambda ds: ds[1], name=None):
    """A case: build the tree, apply ``edit(seq_folder, root)`` (returns the named file), then open and read."""

    def build(tmp):
        root = tmp / "kitti"
        s = kitti_tree(root)
        named = edit(s, root)
        return (lambda: access(KittiOdometry(root, 0))), name or str(named)

    return build


def _write(rel, data):
    def edit(s, root):
        p = (s / rel) if not rel.startswith("/") else root / rel[1:]
        if isinstance(data, bytes):
            p.write_bytes(data)
        else:
            p.write_text(data)
        return p

    return edit


def _calib(extra="", tr=None, drop=None):
    def edit(s, root):
        tr_ = TR[:3] if tr is None else tr
        lines = [f"P{k}: {fmt(P0)}" for k in range(4) if f"P{k}" != drop]
        if drop != "Tr":
            lines.append(f"Tr: {fmt(tr_) if not isinstance(tr_, str) else tr_}")
        (s / "calib.txt").write_text("\n".join(lines) + "\n" + extra)
        return s / "calib.txt"

    return edit


def _poses_lines(lines):
    return _write("/poses/00.txt", "".join(line + "\n" for line in lines))


def _good_pose(z=0.0):
    T = np.eye(4)
    T[2, 3] = z
    return fmt(T[:3])


def _scan(data):
    return _write("velodyne/000001.bin", data)


def _scaled():
    T = np.eye(4)
    T[:3, :3] *= 2.0
    return fmt(T[:3])


def _dup_frame(s, root):
    (s / "velodyne" / "000001.bin").rename(s / "velodyne" / "1.bin")
    np.zeros((3, 4), np.float32).tofile(s / "velodyne" / "000001.bin")
    return s / "velodyne"


def _folder_frame(s, root):
    (s / "velodyne" / "000002.bin").unlink()
    (s / "velodyne" / "000002.bin").mkdir()
    return s / "velodyne" / "000002.bin"


KITTI_CASES = {
    "empty scan": _kitti(_scan(b"")),
    "truncated scan": _kitti(_scan(b"\0" * 1000)),
    "float64 scan": _kitti(_scan(np.random.default_rng(1).normal(size=(10, 4)).astype(np.float64).tobytes())),
    "float64 scan, round values": _kitti(_scan(np.arange(40, dtype=np.float64).tobytes())),
    "NaN point": _kitti(_scan(np.array([[1, 2, 3, 0], [np.nan, 0, 0, 0]], np.float32).tobytes())),
    "inf point": _kitti(_scan(np.array([[1, 2, np.inf, 0]], np.float32).tobytes())),
    "implausible coordinates": _kitti(_scan(np.array([[1e9, 0, 0, 0]], np.float32).tobytes())),
    "calib NaN Tr": _kitti(_calib(tr=np.full((3, 4), np.nan))),
    "calib singular Tr": _kitti(_calib(tr=np.zeros((3, 4)))),
    "calib non-rigid Tr": _kitti(_calib(tr=np.hstack([np.eye(3) * 3, np.zeros((3, 1))]))),
    "calib reflection Tr": _kitti(_calib(tr=np.hstack([np.diag([1.0, 1, -1]), np.zeros((3, 1))]))),
    "calib second Tr": _kitti(_calib(extra=f"Tr: {fmt(np.eye(4)[:3])}\n")),
    "calib missing Tr": _kitti(_calib(drop="Tr")),
    "calib missing P0": _kitti(_calib(drop="P0")),
    "calib 11 values": _kitti(_calib(tr=" ".join(["1"] * 11))),
    "calib non-numeric": _kitti(_calib(tr="1 0 0 0 0 1 0 0 0 0 one 0")),
    "calib empty file": _kitti(_write("calib.txt", "")),
    "calib binary": _kitti(_write("calib.txt", b"\xff\xfe\x00garbage")),
    "poses 11 values": _kitti(_poses_lines([_good_pose()] * 3 + [" ".join(["0"] * 11)])),
    "poses NaN": _kitti(_poses_lines([_good_pose()] * 3 + [_good_pose().replace("0.000000000e+00", "nan", 1)])),
    "poses non-rigid": _kitti(_poses_lines([_good_pose()] * 3 + [_scaled()])),
    "poses text": _kitti(_poses_lines([_good_pose()] * 3 + ["a b c d e f g h i j k l"])),
    "poses empty file": _kitti(_write("/poses/00.txt", "")),
    "poses fewer than times": _kitti(_poses_lines([_good_pose()] * 3), name="poses"),
    "times unsorted": _kitti(_write("times.txt", "0\n0.2\n0.1\n0.3\n")),
    "times duplicate": _kitti(_write("times.txt", "0\n0.1\n0.1\n0.3\n")),
    "times NaN": _kitti(_write("times.txt", "0\nnan\n0.2\n0.3\n")),
    "times two columns": _kitti(_write("times.txt", "0\n0.1 5\n0.2\n0.3\n")),
    "times empty": _kitti(_write("times.txt", "")),
    "labels wrong count": _kitti(_write("labels/000001.label", np.zeros(7, np.uint32).tobytes())),
    "labels odd size": _kitti(_write("labels/000001.label", b"\0" * 41)),
    "image garbage": _kitti(_write("image_0/000001.png", b"not a png at all")),
    "image empty": _kitti(_write("image_0/000001.png", b"")),
    "frame name not a number": _kitti(_write("velodyne/abc.bin", b"\0" * 16), name="abc.bin"),
    "frame name unicode digits": _kitti(_write("velodyne/\u0663.bin", b"\0" * 16), name="\u0663.bin"),
    "duplicate frame number": _kitti(_dup_frame),
    "folder as frame": _kitti(_folder_frame, access=lambda ds: ds[2]),
    "sequence path traversal": _kitti(lambda s, r: "sequence", access=lambda ds: ds,
                                      name="sequence"),
}


def _traversal_build(tmp):
    root = tmp / "kitti"
    kitti_tree(root)
    return (lambda: KittiOdometry(root, "../00")), "sequence"


KITTI_CASES["sequence path traversal"] = _traversal_build
COUNTS["KittiOdometry"] = len(KITTI_CASES)


@pytest.mark.parametrize("data", [b"", b"\0" * 20])
def test_kitti_check_files_refuses_up_front(tmp_path, data):
    s = kitti_tree(tmp_path)
    (s / "velodyne" / "000003.bin").write_bytes(data)
    ds = KittiOdometry(tmp_path, 0)
    ds.check_files([0, 1, 2])  # other frames are fine
    with pytest.raises(DatasetFormatError, match="000003.bin"):
        ds.check_files()


@pytest.mark.parametrize("case", list(KITTI_CASES))
def test_kitti_loader_refuses(tmp_path, case):
    check_case(tmp_path, KITTI_CASES[case])


def test_kitti_tree_itself_is_fine(tmp_path):
    kitti_tree(tmp_path)
    ds = KittiOdometry(tmp_path, 0)
    assert len(ds) == 4 and ds[3].scan.shape == (10, 4) and ds.calib["Tr"].shape == (4, 4)


# --------------------------------------------------------------------------- KITTI-360

DRIVE = "2013_05_28_drive_0003_sync"
POSED = [1, 2, 4]


def k360_tree(root: Path, n_raw: int = 5) -> dict:
    velo = root / "data_3d_raw" / DRIVE / "velodyne_points"
    (velo / "data").mkdir(parents=True)
    for k in range(n_raw):
        np.ones((4, 4), np.float32).tofile(velo / "data" / f"{k:010d}.bin")
    (velo / "timestamps.txt").write_text("".join(f"2013-05-28 08:46:{2 + 0.1 * k:012.9f}\n" for k in range(n_raw)))
    cal = root / "calibration"
    cal.mkdir()
    (cal / "calib_cam_to_pose.txt").write_text("".join(f"image_0{c}: {fmt(np.eye(4)[:3])}\n" for c in range(4)))
    (cal / "calib_cam_to_velo.txt").write_text(fmt(np.eye(4)[:3]) + "\n")
    (cal / "perspective.txt").write_text(f"P_rect_00: {fmt(P0)}\nR_rect_00: {fmt(np.eye(3))}\n")
    pdir = root / "data_poses" / DRIVE
    pdir.mkdir(parents=True)
    (pdir / "poses.txt").write_text("".join(f"{f} {fmt(np.eye(4)[:3])}\n" for f in POSED))
    (pdir / "cam0_to_world.txt").write_text("".join(f"{f} {fmt(np.eye(4))}\n" for f in POSED))
    return {"velo": velo, "cal": cal, "pdir": pdir}


def _k360(edit, access=lambda ds: ds[0], drive=3):
    def build(tmp):
        root = tmp / "k360"
        d = k360_tree(root)
        named = edit(d)
        return (lambda: access(Kitti360(root, drive))), str(named)

    return build


def _k360_write(key, rel, data):
    def edit(d):
        p = d[key] / rel
        p.write_bytes(data) if isinstance(data, bytes) else p.write_text(data)
        return p

    return edit


def _k360_dup(d):
    np.ones((4, 4), np.float32).tofile(d["velo"] / "data" / "1.bin")
    return d["velo"] / "data"


def _rot_bad():
    return fmt(np.eye(3) * 2)


K360_CASES = {
    "duplicate frame names": _k360(_k360_dup),
    "empty poses.txt": _k360(_k360_write("pdir", "poses.txt", "")),
    "empty cam0_to_world.txt": _k360(_k360_write("pdir", "cam0_to_world.txt", "\n\n")),
    "unsorted frame numbers": _k360(_k360_write("pdir", "poses.txt", "".join(
        f"{f} {fmt(np.eye(4)[:3])}\n" for f in (2, 1, 4)))),
    "repeated frame number": _k360(_k360_write("pdir", "poses.txt", "".join(
        f"{f} {fmt(np.eye(4)[:3])}\n" for f in (1, 1, 4)))),
    "non-integer frame number": _k360(_k360_write("pdir", "poses.txt", f"1.5 {fmt(np.eye(4)[:3])}\n")),
    "non-rigid pose": _k360(_k360_write("pdir", "poses.txt", "".join(
        f"{f} {fmt(np.eye(4)[:3] * 2)}\n" for f in POSED))),
    "pose files disagree": _k360(_k360_write("pdir", "cam0_to_world.txt", f"1 {fmt(np.eye(4))}\n")),
    "cam_to_velo NaN": _k360(_k360_write("cal", "calib_cam_to_velo.txt", "nan " * 12)),
    "cam_to_velo 11 values": _k360(_k360_write("cal", "calib_cam_to_velo.txt", "0 " * 11)),
    "cam_to_pose twice": _k360(_k360_write("cal", "calib_cam_to_pose.txt",
                                           f"image_00: {fmt(np.eye(4)[:3])}\nimage_00: {fmt(np.eye(4)[:3])}\n")),
    "R_rect not a rotation": _k360(_k360_write("cal", "perspective.txt", f"R_rect_00: {_rot_bad()}\n")),
    "timestamps unsorted": _k360(_k360_write("velo", "timestamps.txt", "".join(
        f"2013-05-28 08:46:0{k}.000000000\n" for k in (0, 2, 1, 3, 4)))),
    "timestamps garbage": _k360(_k360_write("velo", "timestamps.txt", "yesterday\n")),
    "timestamps empty": _k360(_k360_write("velo", "timestamps.txt", "")),
    "truncated scan": _k360(_k360_write("velo", "data/0000000001.bin", b"\0" * 20)),
    "frame number 10^11": _k360(_k360_write("velo", "data/99999999999.bin", b"\0" * 16), access=lambda ds: ds),
    "posed frame beyond raw": _k360(_k360_write("pdir", "poses.txt", f"9 {fmt(np.eye(4)[:3])}\n")),
    "drive path traversal": lambda tmp: ((lambda: Kitti360(tmp, "../../etc")), "drive"),
}
COUNTS["Kitti360"] = len(K360_CASES)


@pytest.mark.parametrize("case", list(K360_CASES))
def test_kitti360_loader_refuses(tmp_path, case):
    tmp_path.joinpath("k360").mkdir(exist_ok=True)
    check_case(tmp_path, K360_CASES[case])


# --------------------------------------------------------------------------- image folders


def images(folder: Path, names) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for k, n in enumerate(names):
        cv2.imwrite(str(folder / n), np.full((4, 5), k, np.uint8))
    return folder


def _imgs(call, plant=None):
    def build(tmp):
        f = images(tmp / "imgs", [f"{k}.png" for k in range(4)])
        named = plant(tmp, f) if plant else f
        return (lambda: call(tmp, f)), str(named)

    return build


def _file(rel, data):
    def plant(tmp, f):
        p = tmp / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data) if isinstance(data, bytes) else p.write_text(data)
        return p

    return plant


def _npy(rel, arr, allow_pickle=False):
    def plant(tmp, f):
        np.save(tmp / rel, arr, allow_pickle=allow_pickle)
        return tmp / rel

    return plant


def _mt(tmp):
    images(tmp / "mt" / "a", ["0.png", "1.png"])
    images(tmp / "mt" / "b", ["0.png", "1.png"])


def _multi(tmp, _f, **kw):
    return MultiTraversal(tmp / "mt", **kw)


def _and_mt(plant):
    def both(tmp, f):
        _mt(tmp)
        return plant(tmp, f)

    return both


IMAGE_CASES = {
    "empty folder": lambda tmp: ((tmp / "e").mkdir(), (lambda: ImageSequence(tmp / "e")), "e")[1:],
    "undecodable image": _imgs(lambda t, f: ImageSequence(f)[2], _file("imgs/2.png", b"garbage")),
    "empty image file": _imgs(lambda t, f: ImageSequence(f)[2], _file("imgs/2.png", b"")),
    "name not in folder": _imgs(lambda t, f: ImageSequence(f, names=["0.png", "9.png"]), lambda t, f: "9.png"),
    "name with a path": _imgs(lambda t, f: ImageSequence(f, names=["../imgs/0.png"]), lambda t, f: "imgs"),
    "duplicate names": _imgs(lambda t, f: ImageSequence(f, names=["0.png", "0.png"]), lambda t, f: "names"),
    "times unsorted": _imgs(lambda t, f: ImageSequence(f, times=[0, 2, 1, 3]), lambda t, f: "times"),
    "times NaN": _imgs(lambda t, f: ImageSequence(f, times=[0, np.nan, 1, 3]), lambda t, f: "times"),
    "times wrong length": _imgs(lambda t, f: ImageSequence(f, times=[0, 1]), lambda t, f: "times"),
    "poses file 11 columns": _imgs(lambda t, f: ImageSequence(f, poses=t / "p.txt"),
                                   _file("p.txt", ("0 " * 11 + "\n") * 4)),
    "poses file non-rigid": _imgs(lambda t, f: ImageSequence(f, poses=t / "p.txt"),
                                  _file("p.txt", (fmt(np.eye(4)[:3] * 2) + "\n") * 4)),
    "positions NaN": _imgs(lambda t, f: ImageSequence(f, poses=t / "p.txt"), _file("p.txt", "0 0\nnan 1\n2 2\n3 3\n")),
    "positions count": _imgs(lambda t, f: ImageSequence(f, poses=t / "p.txt"), _file("p.txt", "0 0\n1 1\n")),
    "poses array NaN": _imgs(lambda t, f: ImageSequence(f, poses=np.full((4, 2), np.nan)), lambda t, f: "poses"),
    "truth NaN matrix": _imgs(lambda t, f: ImageSequence(f, truth=t / "gt.npy"), _npy("gt.npy", np.full((4, 4), np.nan))),
    "truth wrong rows": _imgs(lambda t, f: ImageSequence(f, truth=t / "gt.npy"), _npy("gt.npy", np.eye(3))),
    "stack size zero": _imgs(lambda t, f: ImageSequence(f).stack(size=(0, 4)), lambda t, f: "size"),
    "stack size negative": _imgs(lambda t, f: ImageSequence(f).stack(size=(5, -1)), lambda t, f: "size"),
    "multi: names differ": _imgs(_multi, _and_mt(lambda t, f: (images(t / "mt" / "b", ["2.png"]), "mt")[1])),
    "multi: positions duplicate names": _imgs(lambda t, f: _multi(t, f, positions=t / "pos.txt"),
                                              _and_mt(_file("pos.txt", "0.png 0 0\n0.png 1 1\n1.png 2 2\n"))),
    "multi: positions binary": _imgs(lambda t, f: _multi(t, f, positions=t / "pos.txt"),
                                     _and_mt(_file("pos.txt", b"\x89PNG\xff\xfe"))),
}
COUNTS["ImageSequence / MultiTraversal"] = len(IMAGE_CASES)


@pytest.mark.parametrize("case", list(IMAGE_CASES))
def test_image_folders_refuse(tmp_path, case):
    check_case(tmp_path, IMAGE_CASES[case])


# --------------------------------------------------------------------------- ground-truth files


class _Evil:
    """Unpickling this would create the file ``target`` (stands in for any code)."""

    def __init__(self, target):
        self.target = str(target)

    def __reduce__(self):
        return (Path.touch, (Path(self.target),))


def _evil_npy(path: Path, marker: Path, rows=True) -> Path:
    arr = np.empty((2, 2), dtype=object)
    arr[0] = [0, [0]]
    arr[1] = [1, _Evil(marker)] if rows else [1, [1]]
    np.save(path, arr, allow_pickle=True)
    assert not marker.exists()
    return path


def _truth_npz(path: Path, **over) -> Path:
    good = dict(shape=np.array([2, 2]), indptr=np.array([0, 1, 2]), indices=np.array([0, 1]),
                convention=np.asarray(json.dumps({"source": "t"})))
    good.update(over)
    np.savez(path, **{k: v for k, v in good.items() if v is not None})
    return path


def _gt(make, reader=load_truth):
    def build(tmp):
        p = make(tmp)
        return (lambda: reader(p)), str(p)

    return build


def _obj_rows(rows):
    arr = np.empty((len(rows), 2), dtype=object)
    for i, r in enumerate(rows):
        arr[i, 0], arr[i, 1] = r
    return arr


def _save(name, arr, allow_pickle=True):
    def make(tmp):
        np.save(tmp / name, arr, allow_pickle=allow_pickle)
        return tmp / name

    return make


def _bytes(name, data):
    def make(tmp):
        (tmp / name).write_bytes(data)
        return tmp / name

    return make


def _forged(name):
    """A small file whose .npy header declares a (10^6, 10^6) float64 array."""

    def make(tmp):
        np.save(tmp / "small.npy", np.zeros((2, 2)))
        raw = (tmp / "small.npy").read_bytes().replace(b"(2, 2)", b"(1000000, 1000000)")
        (tmp / "small.npy").unlink()
        if name.endswith(".npz"):
            import zipfile

            with zipfile.ZipFile(tmp / name, "w") as z:
                z.writestr("m.npy", raw)
        else:
            (tmp / name).write_bytes(raw)
        return tmp / name

    return make


GT_CASES = {
    "NaN cells": _gt(_save("a.npy", np.array([[0, np.nan], [1, 0]]))),
    "string cells": _gt(_save("a.npy", np.array([["1", "0"], ["0", "x"]]))),
    "value 2": _gt(_save("a.npy", np.array([[0, 2], [1, 0]]))),
    "complex cells": _gt(_save("a.npy", np.ones((2, 2), complex))),
    "1-D array": _gt(_save("a.npy", np.ones(4))),
    "pickled object array": _gt(_save("a.npy", _obj_rows([(0, [0]), (1, [1])]))),
    "npz with two arrays": _gt(lambda t: (np.savez(t / "a.npz", a=np.eye(2), b=np.eye(2)), t / "a.npz")[1]),
    "LoopTruth missing indptr": _gt(lambda t: _truth_npz(t / "a.npz", indptr=None)),
    "LoopTruth index out of range": _gt(lambda t: _truth_npz(t / "a.npz", indices=np.array([0, 7]))),
    "LoopTruth float indices": _gt(lambda t: _truth_npz(t / "a.npz", indices=np.array([0.0, 1.0]))),
    "LoopTruth convention not JSON": _gt(lambda t: _truth_npz(t / "a.npz", convention=np.asarray("{oops"))),
    "LoopTruth negative shape": _gt(lambda t: _truth_npz(t / "a.npz", shape=np.array([-2, 2]))),
    "LoopTruth.load on a matrix": _gt(lambda t: (np.savez(t / "a.npz", m=np.eye(2)), t / "a.npz")[1], LoopTruth.load),
    "truncated npz": _gt(_bytes("a.npz", b"PK\x03\x04" + b"\0" * 30)),
    "npy header declares 10^12 cells": _gt(_forged("a.npy")),
    "npz member declares 10^12 cells": _gt(_forged("a.npz")),
    "garbage npy": _gt(_bytes("a.npy", b"\x93NUMPY garbage")),
    "wrong suffix": _gt(_bytes("a.txt", b"1 0\n0 1\n")),
}
COUNTS["ground-truth files (load_truth, LoopTruth.load)"] = len(GT_CASES)


@pytest.mark.parametrize("case", list(GT_CASES))
def test_ground_truth_files_refused(tmp_path, case):
    check_case(tmp_path, GT_CASES[case])


def _evil_case(tmp):
    p = _evil_npy(tmp / "gt.npy", tmp / "PWNED")
    return (lambda: read_vpr_bench_truth(p, 2, 2)), str(p)


def _raw_pickle_npy(name, obj):
    """A .npy with an object header and an arbitrary pickle after it."""

    def make(tmp):
        p = tmp / name
        np.save(p, _obj_rows([(0, [0]), (1, [1])]), allow_pickle=True)
        head = p.read_bytes()[:128]
        p.write_bytes(head + (pickle.dumps(obj, protocol=2) if not isinstance(obj, bytes) else obj))
        return p

    return make


VPR_CASES = {
    "crafted pickle runs code": _evil_case,
    "half the rows missing": _gt(_save("a.npy", _obj_rows([(0, [0]), (1, [1])])),
                                 lambda p: read_vpr_bench_truth(p, 4, 4)),
    "query twice": _gt(_save("a.npy", _obj_rows([(0, [0]), (0, [1])])), read_vpr_bench_truth),
    "query a string": _gt(_save("a.npy", _obj_rows([("zero", [0]), (1, [1])])), read_vpr_bench_truth),
    "query NaN": _gt(_save("a.npy", _obj_rows([(float("nan"), [0]), (1, [1])])), read_vpr_bench_truth),
    "query negative": _gt(_save("a.npy", _obj_rows([(-1, [0]), (1, [1])])), read_vpr_bench_truth),
    "reference a string": _gt(_save("a.npy", _obj_rows([(0, ["x"]), (1, [1])])), read_vpr_bench_truth),
    "reference a float": _gt(_save("a.npy", _obj_rows([(0, [0.5]), (1, [1])])), read_vpr_bench_truth),
    "reference out of range": _gt(_save("a.npy", _obj_rows([(0, [0]), (1, [9])])),
                                  lambda p: read_vpr_bench_truth(p, 2, 2)),
    "shape (N, 3)": _gt(_save("a.npy", np.empty((2, 3), object)), read_vpr_bench_truth),
    "a dict inside": _gt(_raw_pickle_npy("a.npy", {"a": 1}), read_vpr_bench_truth),
    "a set inside": _gt(_raw_pickle_npy("a.npy", {1, 2}), read_vpr_bench_truth),
    "truncated pickle": _gt(_raw_pickle_npy("a.npy", b"\x80\x02cnumpy.core.multiarray\n_reconstruct\nq\x01"),
                            read_vpr_bench_truth),
    "not an npy": _gt(_bytes("a.npy", b"just text"), read_vpr_bench_truth),
    "empty file": _gt(_bytes("a.npy", b""), read_vpr_bench_truth),
}
COUNTS["VPR-Bench ground truth (read_vpr_bench_truth)"] = len(VPR_CASES)


@pytest.mark.parametrize("case", list(VPR_CASES))
def test_vpr_bench_truth_refused(tmp_path, case):
    check_case(tmp_path, VPR_CASES[case])
    assert not (tmp_path / "PWNED").exists()


# --------------------------------------------------------------------------- ALIKE weights


@pytest.fixture(scope="module")
def alike_sd():
    from dynlcd.features.alike import ARCHS, ALNet

    return ALNet(ARCHS["alike-t"]).state_dict()


def _weights(make):
    def build(tmp, sd):
        import torch

        p = tmp / "w.pth"
        obj = make(dict(sd), tmp)
        if isinstance(obj, bytes):
            p.write_bytes(obj)
        elif isinstance(obj, Path):
            p = obj
        else:
            torch.save(obj, p)
        return p

    return build


def _half_file(sd, tmp):
    import io

    import torch

    buf = io.BytesIO()
    torch.save(sd, buf)
    return buf.getvalue()[: len(buf.getvalue()) // 2]


def _nan_weight(sd, tmp):
    k = next(iter(sd))
    sd[k] = sd[k].clone().fill_(float("nan"))
    return sd


def _wrong_shape(sd, tmp):
    import torch

    k = next(iter(sd))
    sd[k] = torch.zeros(3)
    return sd


def _other_variant(sd, tmp):
    from dynlcd.features.alike import ARCHS, ALNet

    return ALNet(ARCHS["alike-s"]).state_dict()


def _folder(sd, tmp):
    (tmp / "w_dir.pth").mkdir()
    return tmp / "w_dir.pth"


WEIGHT_CASES = {
    "empty file": _weights(lambda sd, t: b""),
    "garbage bytes": _weights(lambda sd, t: b"\x00garbage" * 10),
    "pickled code": _weights(lambda sd, t: pickle.dumps(_Evil(t / "PWNED"))),
    "torch-saved code": _weights(lambda sd, t: {"x": _Evil(t / "PWNED")}),
    "not a dict": _weights(lambda sd, t: [1, 2, 3]),
    "dict of non-tensors": _weights(lambda sd, t: {"a": 1}),
    "missing keys": _weights(lambda sd, t: dict(list(sd.items())[:3])),
    "extra key": _weights(lambda sd, t: {**sd, "extra.weight": sd[next(iter(sd))]}),
    "wrong shape": _weights(_wrong_shape),
    "NaN weights": _weights(_nan_weight),
    "another variant": _weights(_other_variant),
    "truncated file": _weights(_half_file),
}
COUNTS["ALIKE weights (load_state_dict)"] = len(WEIGHT_CASES)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
@pytest.mark.parametrize("case", list(WEIGHT_CASES))
def test_alike_weights_refused(tmp_path, alike_sd, case):
    from dynlcd.features.alike import load_state_dict

    p = WEIGHT_CASES[case](tmp_path, alike_sd)
    before = snapshot(tmp_path)
    with pytest.raises(ValueError) as info:
        load_state_dict(p, "alike-t")
    assert_clear(str(info.value), str(p))
    assert snapshot(tmp_path) == before and not (tmp_path / "PWNED").exists()


# --------------------------------------------------------------------------- NetVLAD layers


def _layer_payload(dim=4, k=2):
    import torch

    from dynlcd.netvlad import NetVLADLayer

    layer = NetVLADLayer(dim=dim, n_clusters=k)
    return {"config": {"dim": dim, "n_clusters": k, "alpha": 1.0, "weighting": "scale", "normalize_input": True},
            "state_dict": {n: v.detach().clone() for n, v in layer.state_dict().items()}}, torch


def _nv(edit):
    def build(tmp):
        payload, torch = _layer_payload()
        obj = edit(payload, tmp)
        p = tmp / "layer.pt"
        if isinstance(obj, bytes):
            p.write_bytes(obj)
        else:
            torch.save(obj, p)
        from dynlcd.netvlad import load_layer

        return (lambda: load_layer(p)), str(p)

    return build


def _set_conf(**kw):
    def edit(payload, tmp):
        payload["config"].update(kw)
        return payload

    return edit


def _set_state(name, fn):
    def edit(payload, tmp):
        payload["state_dict"][name] = fn(payload["state_dict"][name])
        return payload

    return edit


NETVLAD_CASES = {
    "16 GB declared in a small file": _nv(_set_conf(dim=200000, n_clusters=20000)),
    "NaN weights": _nv(_set_state("centroids", lambda t: t.fill_(float("nan")))),
    "inf bias": _nv(_set_state("assign_bias", lambda t: t.fill_(float("inf")))),
    "shape mismatch": _nv(_set_state("assign_weight", lambda t: t[:1])),
    "integer tensor": _nv(_set_state("centroids", lambda t: t.long())),
    "missing tensor": _nv(lambda p, t: (p["state_dict"].pop("alpha"), p)[1]),
    "unknown config key": _nv(_set_conf(depth=3)),
    "negative dim": _nv(_set_conf(dim=-1)),
    "bool dim": _nv(_set_conf(dim=True)),
    "string n_clusters": _nv(_set_conf(n_clusters="16")),
    "NaN alpha": _nv(_set_conf(alpha=float("nan"))),
    "unknown weighting": _nv(_set_conf(weighting="magic")),
    "extra top-level key": _nv(lambda p, t: {**p, "code": "x"}),
    "pickled code": _nv(lambda p, t: pickle.dumps(_Evil(t / "PWNED"))),
    "garbage": _nv(lambda p, t: b"\x00" * 100),
    "empty file": _nv(lambda p, t: b""),
}
COUNTS["NetVLAD layers (load_layer)"] = len(NETVLAD_CASES)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
@pytest.mark.parametrize("case", list(NETVLAD_CASES))
def test_netvlad_layers_refused(tmp_path, case):
    check_case(tmp_path, NETVLAD_CASES[case], exc=ValueError)
    assert not (tmp_path / "PWNED").exists()


# --------------------------------------------------------------------------- dynlcd run / eval


@pytest.fixture
def no_pipeline(monkeypatch):
    """Fail the test if a command reaches feature extraction."""
    from dynlcd import pipeline

    def boom(*a, **k):
        raise AssertionError("the expensive step was reached before the bad input was refused")

    monkeypatch.setattr(pipeline.LoopPipeline, "run", boom)
    monkeypatch.setattr(pipeline.LoopPipeline, "extract", boom)
    monkeypatch.setattr(pipeline.LoopPipeline, "__init__", boom)


def cli_case(tmp_path, capsys, argv, name, out=None):
    """Run ``dynlcd ARGV``: exit code 1, one line naming ``name``, nothing outside ``out`` changed (a decoy
    folder of the user's beside it included), ``out`` not created."""
    from dynlcd.cli import main

    decoy(tmp_path)
    before = snapshot(tmp_path, exclude=out)
    out_existed = out is not None and (out.exists() or out.is_symlink())
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 1, f"exit code {rc} (expected 1, a refusal): {argv}"
    assert_clear(err, name)
    assert snapshot(tmp_path, exclude=out) == before, "files outside the output folder changed"
    if out is not None and not out_existed:
        assert not out.exists(), "a refused run created its output folder"


def _run_args(tmp, **over):
    root = tmp / "kitti"
    if not root.exists():
        kitti_tree(root, n=4)
    args = {"--dataset": "kitti", "--root": str(root), "--sequence": "00", "--config": "fast",
            "--out": str(tmp / "run"), "--no-progress": None}
    args.update(over)
    argv = ["run"]
    for k, v in args.items():
        if v is False:
            continue
        argv += [k] if v is None else [k, v]
    return argv


def _user_folder(tmp):
    d = tmp / "thesis"
    d.mkdir(exist_ok=True)
    (d / "thesis.tex").write_text("\\documentclass{article}\n")
    return d


def _nan_calib(tmp):
    root = tmp / "kitti"
    kitti_tree(root, n=4)
    (root / "sequences" / "00" / "calib.txt").write_text(
        "".join(f"P{k}: {fmt(P0)}\n" for k in range(4)) + "Tr: " + " ".join(["nan"] * 12) + "\n")
    return root / "sequences" / "00" / "calib.txt"


RUN_CASES = {
    "--out an existing file": lambda t: (_run_args(t, **{"--out": str((t / "f.txt").write_text("x") and t / "f.txt")}),
                                         "f.txt", t / "f.txt"),
    "--out a user's folder": lambda t: (_run_args(t, **{"--out": str(_user_folder(t))}), "thesis", t / "thesis"),
    "--radius nan": lambda t: (_run_args(t, **{"--radius": "nan"}), "--radius", None),
    "--radius inf": lambda t: (_run_args(t, **{"--radius": "inf"}), "--radius", None),
    "--radius negative": lambda t: (_run_args(t, **{"--radius": "-1"}), "--radius", None),
    "--min-gap negative": lambda t: (_run_args(t, **{"--min-gap": "-5"}), "--min-gap", None),
    "--threads 0": lambda t: (_run_args(t, **{"--threads": "0"}), "--threads", None),
    "--root missing": lambda t: (_run_args(t, **{"--root": str(t / "nope")}), "nope", None),
    "--root with a \\xff byte": lambda t: (_run_args(t, **{"--root": os.fsdecode(bytes(t / "x") + b"\xff")}),
                                           "--root", None),
    "--weights missing": lambda t: (_run_args(t, **{"--weights": str(t / "w.pth")}), "w.pth", None),
    "--vocabulary garbage": lambda t: (_run_args(t, **{"--vocabulary": str((t / "v.pt").write_bytes(b"x") and t / "v.pt")}),
                                       "v.pt", None),
    "--vocabulary missing": lambda t: (_run_args(t, **{"--vocabulary": str(t / "v.pt")}), "v.pt", None),
    "NaN calibration": lambda t: (_nan_calib(t) and _run_args(t), "calib.txt", None),
    "a truncated scan": lambda t: (kitti_tree(t / "kitti").joinpath("velodyne", "000002.bin").write_bytes(b"\0" * 20)
                                   and _run_args(t), "000002.bin", None),
    "an empty label file": lambda t: (kitti_tree(t / "kitti").joinpath("labels", "000001.label").write_bytes(b"")
                                      or _run_args(t), "000001.label", None),
    "--frames reversed": lambda t: (_run_args(t, **{"--frames": "3:1"}), "--frames", None),
    "--sequence traversal": lambda t: (_run_args(t, **{"--sequence": "../00"}), "sequence", None),
    "--workers 0": lambda t: (_run_args(t, **{"--workers": "0"}), "--workers", None),
    "--scheduler not an address": lambda t: (_run_args(t, **{"--scheduler": "localhost"}), "--scheduler", None),
    "--config unknown": lambda t: (_run_args(t, **{"--config": "nope"}), "nope", None),
    "--dataset unknown": lambda t: (_run_args(t, **{"--dataset": "nope"}), "--dataset", None),
}
COUNTS["dynlcd run"] = len(RUN_CASES)


@pytest.mark.parametrize("case", list(RUN_CASES))
def test_dynlcd_run_refuses_before_extraction(tmp_path, capsys, no_pipeline, case):
    argv, name, out = RUN_CASES[case](tmp_path)
    cli_case(tmp_path, capsys, argv, name, out=out or tmp_path / "run")
    if case == "--out a user's folder":
        assert (tmp_path / "thesis" / "thesis.tex").read_text().startswith("\\documentclass")


def fake_run_folder(d: Path, *, config="fast", layout: int = 2) -> Path:
    from dynlcd.pipeline import PIPELINE_PRESETS, RUN_FILES
    from dynlcd.runs import _seal

    d.mkdir()
    files = {}
    for n in RUN_FILES:
        (d / n).write_text(f"{n}\n")
        files[n] = hashlib.sha256((d / n).read_bytes()).hexdigest()
    conv = {"radius": 4.0}
    if layout == 1:  # the first layout: the hashes inside run.json, nothing covering run.json
        rec = dict(status="complete", config=PIPELINE_PRESETS[config].to_dict(), meta={"convention": conv}, files=files)
        (d / "run.json").write_text(json.dumps(rec))
        return d
    rec = dict(status="complete", layout=2, config=PIPELINE_PRESETS[config].to_dict(), meta={"convention": conv})
    (d / "run.json").write_text(json.dumps(rec))
    _seal(d)
    return d


def _edit_radius(d: Path) -> str:
    """What issue 31 did by hand: run.json's radius from 4 to 400 (dynlcd eval then reported AP 1.0)."""
    rec = json.loads((d / "run.json").read_text())
    rec["meta"]["convention"]["radius"] = 400.0
    (d / "run.json").write_text(json.dumps(rec))
    return "run.json"


def _eval(t, edit=None, extra=()):
    d = fake_run_folder(t / "run")
    named = edit(d) if edit else str(d)
    return ["eval", str(d), *extra], named


EVAL_CASES = {
    "run_dir missing": lambda t: (["eval", str(t / "nope")], "nope"),
    "run_dir a file": lambda t: (["eval", str((t / "f").write_text("x") and t / "f")], "f"),
    "empty folder": lambda t: (["eval", str((t / "e").mkdir() or t / "e")], "e"),
    "--radius nan": lambda t: _eval(t, extra=("--radius", "nan"), edit=lambda d: "--radius"),
    "--radius zero": lambda t: _eval(t, extra=("--radius", "0"), edit=lambda d: "--radius"),
    "--min-gap negative": lambda t: _eval(t, extra=("--min-gap", "-1"), edit=lambda d: "--min-gap"),
    "no run.json": lambda t: _eval(t, lambda d: ((d / "run.json").unlink(), str(d))[1]),
    "run.json not JSON": lambda t: _eval(t, lambda d: ((d / "run.json").write_text("{"), "run.json")[1]),
    "status not complete": lambda t: _eval(t, lambda d: ((d / "run.json").write_text('{"status": "running"}'),
                                                         "run.json")[1]),
    "a changed file": lambda t: _eval(t, lambda d: ((d / "closures.csv").write_text("tampered"), "closures.csv")[1]),
    "run.json edited (radius 4 -> 400)": lambda t: _eval(t, _edit_radius),
    "no SHA256SUMS": lambda t: _eval(t, lambda d: ((d / "SHA256SUMS").unlink(), "SHA256SUMS")[1]),
    "SHA256SUMS edited": lambda t: _eval(t, lambda d: ((d / "SHA256SUMS").write_text("junk\n"), "SHA256SUMS")[1]),
    "an older layout": lambda t: (["eval", str(fake_run_folder(t / "old", layout=1))], "run.json"),
    "a missing file": lambda t: _eval(t, lambda d: ((d / "metrics.json").unlink(), "metrics.json")[1]),
    "another config": lambda t: _eval(t, extra=("--config", "fused"), edit=lambda d: "fused"),
}
COUNTS["dynlcd eval"] = len(EVAL_CASES)


@pytest.mark.parametrize("case", list(EVAL_CASES))
def test_dynlcd_eval_refuses(tmp_path, capsys, case):
    argv, name = EVAL_CASES[case](tmp_path)
    cli_case(tmp_path, capsys, argv, name)


# --------------------------------------------------------------------------- dynlcd book run


def mini_book(root: Path) -> Path:
    (root / "notebooks" / "params").mkdir(parents=True)
    (root / "_config.yml").write_text("title: t\n")
    (root / "intro.md").write_text("# intro\n")
    (root / "_toc.yml").write_text("format: jb-book\nroot: intro\nchapters:\n  - file: notebooks/nb\n")
    (root / "notebooks" / "params" / "smoke.yml").write_text("n: 3\n")
    (root / "notebooks" / "nb.ipynb").write_text(json.dumps({"cells": [], "metadata": {}, "nbformat": 4,
                                                              "nbformat_minor": 5}))
    return root


@pytest.fixture
def no_execute(monkeypatch):
    from dynlcd import book

    def boom(*a, **k):
        raise AssertionError("a notebook was executed before the bad input was refused")

    monkeypatch.setattr(book, "execute_notebooks", boom)
    monkeypatch.setattr(book, "execute_notebook", boom)


def _book(t, *extra, out=None):
    root = mini_book(t / "proj")
    argv = ["book", "run", "--root", str(root), "--profile", "smoke", *extra]
    if out is not None:
        argv += ["--out", str(out)]
    return argv


def _symlink_out(t):
    target = _user_folder(t)
    (t / "link").symlink_to(target)
    return t / "link"


BOOK_CASES = {
    "--out an existing file": lambda t: (_book(t, "nb", out=(t / "f.txt").write_text("x") and t / "f.txt"),
                                         "f.txt", t / "f.txt"),
    "--out a user's folder": lambda t: (_book(t, "nb", out=_user_folder(t)), "thesis", t / "thesis"),
    "--out a user's folder with src/": lambda t: (_book(t, "nb", out=(_user_folder(t) / "src").mkdir()
                                                        or t / "thesis"), "thesis", t / "thesis"),
    "--out a symlink": lambda t: (_book(t, "nb", out=_symlink_out(t)), "link", t / "link"),
    "unknown notebook": lambda t: (_book(t, "nope"), "nope", None),
    "no notebook": lambda t: (_book(t), "NOTEBOOK", None),
    "--all with a notebook": lambda t: (_book(t, "nb", "--all"), "--all", None),
    "unknown profile": lambda t: (_book(t, "nb", "--profile", "nope"), "nope", None),
    "profile not a mapping": lambda t: (_book(t, "nb", "--profile", str((t / "p.yml").write_text("- 1\n")
                                                                       and t / "p.yml")), "p.yml", None),
    "profile with a python tag": lambda t: (_book(t, "nb", "--profile", str(
        (t / "q.yml").write_text("n: !!python/object/apply:os.system ['touch PWNED']\n") and t / "q.yml")),
        "q.yml", None),
    "profile not YAML": lambda t: (_book(t, "nb", "--profile", str((t / "r.yml").write_text("a: [1\n") and t / "r.yml")),
                                   "r.yml", None),
    "bad -p YAML": lambda t: (_book(t, "nb", "-p", "n", "[1, 2"), "-p", None),
    "--root not a project": lambda t: (["book", "run", "nb", "--root", str((t / "np").mkdir() or t / "np")], "np", None),
}
COUNTS["dynlcd book run"] = len(BOOK_CASES)


@pytest.mark.parametrize("case", list(BOOK_CASES))
def test_book_run_refuses(tmp_path, capsys, no_execute, case):
    argv, name, out = BOOK_CASES[case](tmp_path)
    cli_case(tmp_path, capsys, argv, name, out=out)
    assert not (tmp_path / "PWNED").exists() and not Path("PWNED").exists()
    if (tmp_path / "thesis").exists():
        assert (tmp_path / "thesis" / "thesis.tex").is_file()


# --------------------------------------------------------------------------- data_synth generate

SMALL = ["--preset", "town-loop", "--frames", "1", "--dynamic-ratio", "0", "--no-progress",
         "--set", "camera.width=48", "--set", "camera.height=16", "--set", "lidar.azimuth_resolution=4.0",
         "--set", "lidar.beams=8"]


@pytest.fixture
def no_render(monkeypatch):
    import data_synth.build as build

    def boom(*a, **k):
        raise AssertionError("rendering started before the bad input was refused")

    monkeypatch.setattr(build, "plan", boom)


def synth_case(tmp_path, capsys, argv, name, out):
    from data_synth.cli import main

    decoy(tmp_path)
    before = snapshot(tmp_path, exclude=out)
    existed = out.exists() or out.is_symlink()
    inner = snapshot(out) if existed and out.is_dir() and not out.is_symlink() else None
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 1, f"exit code {rc} (expected 1, a refusal): {argv}"
    assert_clear(err, name)
    assert snapshot(tmp_path, exclude=out) == before
    if not existed:
        assert not out.exists()
    elif inner is not None:
        assert snapshot(out) == inner, "a refused run changed its --out folder"


def _gen(t, *extra, out=None):
    out = out or t / "ds"
    return ["generate", *SMALL, "--out", str(out), *extra], out


SYNTH_CASES = {
    "--overwrite a user's folder": lambda t: (*_gen(t, "--overwrite", out=_user_folder(t)), "thesis"),
    "--overwrite a symlink to a user's folder": lambda t: (*_gen(t, "--overwrite", out=_symlink_out(t)), "link"),
    "--out an existing file": lambda t: (*_gen(t, "--overwrite", out=(t / "f").write_text("x") and t / "f"), "f"),
    "--out under a file": lambda t: (*_gen(t, out=((t / "g").write_text("x") and t / "g") / "ds"), "g"),
    "--set frame_rate=Infinity": lambda t: (*_gen(t, "--set", "frame_rate=Infinity"), "frame_rate"),
    "--set step=NaN": lambda t: (*_gen(t, "--set", "step=NaN"), "step"),
    "--set sequence=true": lambda t: (*_gen(t, "--set", "sequence=true"), "sequence"),
    "--set camera.width=abc": lambda t: (*_gen(t, "--set", "camera.width=abc"), "camera.width"),
    "--set camera.width=3.5": lambda t: (*_gen(t, "--set", "camera.width=3.5"), "camera.width"),
    "--set write_lidar=1": lambda t: (*_gen(t, "--set", "write_lidar=1"), "write_lidar"),
    "--set unknown field": lambda t: (*_gen(t, "--set", "nope=1"), "nope"),
    "--set unknown sub-field": lambda t: (*_gen(t, "--set", "camera.nope=1"), "camera.nope"),
    "--set without =": lambda t: (*_gen(t, "--set", "step"), "--set"),
    "--set a bad condition": lambda t: (*_gen(t, "--set", 'conditions=[{"hour": "noon"}]'), "hour"),
    "--dynamic-ratio nan": lambda t: (*_gen(t, "--dynamic-ratio", "nan"), "dynamic"),
    "--set camera.width=10^6": lambda t: (*_gen(t, "--set", "camera.width=1000000"), "camera.width"),
    "--set lidar.beams=10^5": lambda t: (*_gen(t, "--set", "lidar.beams=100000"), "lidar.beams"),
    "--frames 0": lambda t: (*_gen(t, "--frames", "0"), "--frames"),
    "--workers 0": lambda t: (*_gen(t, "--workers", "0"), "--workers"),
    "--poses missing": lambda t: (["generate", "--preset", "kitti-trajectory", "--poses", str(t / "p.txt"),
                                   "--out", str(t / "ds")], t / "ds", "p.txt"),
    "--poses with NaN": lambda t: (["generate", "--preset", "kitti-trajectory", "--frames", "1", "--poses",
                                    str((t / "p.txt").write_text("nan " + "0 " * 11 + "\n") and t / "p.txt"),
                                    "--out", str(t / "ds")], t / "ds", "p.txt"),
    "--poses 11 columns": lambda t: (["generate", "--preset", "kitti-trajectory", "--frames", "1", "--poses",
                                      str((t / "p.txt").write_text("0 " * 11 + "\n") and t / "p.txt"),
                                      "--out", str(t / "ds")], t / "ds", "p.txt"),
    "unknown preset": lambda t: (["generate", "--preset", "nope", "--out", str(t / "ds")], t / "ds", "nope"),
}
COUNTS["data_synth generate"] = len(SYNTH_CASES)


@pytest.mark.parametrize("case", list(SYNTH_CASES))
def test_data_synth_generate_refuses(tmp_path, capsys, no_render, case):
    argv, out, name = SYNTH_CASES[case](tmp_path)
    synth_case(tmp_path, capsys, argv, name, out)


# --------------------------------------------------------------------------- issue 16, one by one


def test_issue16_1_overwrite_keeps_a_thesis_and_replaces_own_output(tmp_path, capsys):
    from data_synth.cli import main

    thesis = _user_folder(tmp_path)
    assert main(["generate", *SMALL, "--out", str(thesis), "--overwrite"]) == 1
    assert "did not write" in capsys.readouterr().err and (thesis / "thesis.tex").is_file()
    ds = tmp_path / "ds"
    assert main(["generate", *SMALL, "--out", str(ds)]) == 0
    assert (ds / MARKER_NAME).is_file()
    first = snapshot(ds)
    assert main(["generate", *SMALL, "--out", str(ds), "--overwrite"]) == 0  # its own output: replaced
    assert {p.relative_to(ds): v for p, v in snapshot(ds).items()} == {p.relative_to(ds): v for p, v in first.items()}
    assert not list(tmp_path.glob(".ds.*")), "no hidden partial/old folders left"
    for extra in (ds / "notes.txt", ds / "sequences" / "00" / "my_labels.txt"):  # a user's file inside ours
        extra.write_text("mine")
        assert main(["generate", *SMALL, "--out", str(ds), "--overwrite"]) == 1
        assert "did not write" in capsys.readouterr().err and extra.read_text() == "mine"
        extra.unlink()


def test_issue16_2_book_run_never_removes_a_users_src(tmp_path):
    from dynlcd import book

    root = mini_book(tmp_path / "proj")
    user = _user_folder(tmp_path)
    (user / "src").mkdir()
    (user / "src" / "chapter1.tex").write_text("x")
    with pytest.raises(OutputFolderError, match="thesis"):
        book.prepare_run_dir(root, user, "nb")
    with pytest.raises(OutputFolderError, match="src"):
        book.render_page(root, tmp_path / "x.ipynb", user)  # even called directly
    assert (user / "src" / "chapter1.tex").read_text() == "x"
    out = book.prepare_run_dir(root, tmp_path / "fresh", "nb")  # a new folder becomes ours
    assert book.prepare_run_dir(root, out, "nb") == out  # and may be reused


@pytest.mark.parametrize("writer", ["atomic_write", "LoopTruth.save", "save_layer", "write_run"])
def test_issue16_3_atomic_writes_ignore_planted_symlinks(tmp_path, writer):
    victim = tmp_path / "outside" / "victim.txt"
    victim.parent.mkdir()
    victim.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    names = {"atomic_write": "f.txt", "LoopTruth.save": "gt.npz", "save_layer": "layer.pt", "write_run": "run"}
    target = out / names[writer]
    if writer == "write_run":
        target.mkdir()
        mark_owned(target, "dynlcd run")  # our own run folder, with links planted at the old fixed names
        plant = [target / f"{n}.tmp" for n in ("candidates.npz", "candidates.csv", "closures.csv", "metrics.json",
                                                "run.json", "closures.g2o", "closures_tum.txt")]
    else:
        plant = [target.with_name(target.name + s) for s in (".tmp", ".tmp.npz")]
    for p in plant:
        p.symlink_to(victim)
    if writer == "atomic_write":
        atomic_write(target, "new")
    elif writer == "LoopTruth.save":
        LoopTruth.from_pairs((3, 3), [[1, 0]]).save(target)
        assert LoopTruth.load(target).pairs.tolist() == [[1, 0]]
    elif writer == "save_layer":
        from dynlcd.netvlad import NetVLADLayer, load_layer, save_layer

        save_layer(NetVLADLayer(dim=4, n_clusters=2), target)
        assert load_layer(target).config.dim == 4
    else:
        _write_tiny_run(target)
    assert victim.read_text() == "precious"
    assert all(p.is_symlink() for p in plant)  # untouched, not followed
    assert not [p for p in out.rglob("*.tmp") if not p.is_symlink()]


def _write_tiny_run(out):
    from dynlcd.pipeline import PIPELINE_PRESETS, RunResult, write_run
    from dynlcd.retrieval import Candidates

    q = np.array([2, 3])
    c = Candidates(queries=q, indices=np.array([[0], [1]]), scores=np.array([[0.9], [0.8]]))
    z = np.zeros((2, 1))
    res = RunResult(candidates=c, ranked=np.array([[0], [1]]), tiers=np.zeros((2, 1), int), translation=z,
                    inliers=np.zeros((2, 1), int), best=np.array([0, 1]), score=np.array([0.9, 0.8]), closures=[],
                    stage_seconds={})
    write_run(out, res, PIPELINE_PRESETS["fast"], metrics={"ap": 1.0}, positions=np.zeros((4, 2)), meta={})


def test_issue16_4_crafted_vpr_bench_file_never_runs_code(tmp_path):
    root = tmp_path / "vpr"
    images(root / "query", ["0.png", "1.png"])
    images(root / "ref", ["0.png", "1.png"])
    p = _evil_npy(root / "ground_truth_new.npy", tmp_path / "PWNED")
    for call in (lambda: VprBench(root), lambda: VprBench(root, ground_truth=p), lambda: read_object_npy(p),
                 lambda: load_truth(p)):
        with pytest.raises(ValueError) as info:
            call()
        assert_clear(str(info.value), str(p))
        assert not (tmp_path / "PWNED").exists()
    with pytest.raises(ValueError, match="dynlcd.datasets.vprbench"):  # says how to convert
        load_truth(p)


def test_issue16_4_real_corridor_reads_without_pickle(shared_data, monkeypatch):
    import pickle as pickle_module

    def no_unpickling(*a, **k):
        raise AssertionError("unpickled")

    monkeypatch.setattr(pickle_module, "loads", no_unpickling)
    monkeypatch.setattr(pickle_module, "load", no_unpickling)
    ds = VprBench(shared_data / "corridor", ground_truth=shared_data / "corridor" / "ground_truth_new.npy", gray=True)
    assert ds.truth.shape == (111, 111) and ds.truth.n_loop_queries == 111
    assert ds.truth.matches(0).tolist() == [0, 1, 2] and ds.truth.matches(1).tolist() == [0, 1, 2, 3]


def test_issue16_4_converter_cli(tmp_path, shared_data):
    out = tmp_path / "gt.npz"
    r = subprocess.run([sys.executable, "-m", "dynlcd.datasets.vprbench",
                        str(shared_data / "corridor" / "ground_truth_new.npy"), str(out)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    with np.load(out, allow_pickle=False) as z:
        assert z["indices"].dtype.kind == "i"
    assert load_truth(out).shape == (111, 111)


XFF_SCRIPT = r"""
import os, sys, numpy as np, cv2
from pathlib import Path
base = Path(os.fsdecode(sys.argv[1].encode() + b"/\xff-data"))
base.mkdir()
cv2.imencode(".png", np.zeros((4, 5), np.uint8))[1].tofile(os.fsencode(base / "\udcff.png"))
from dynlcd.datasets import ImageSequence
seq = ImageSequence(base)
assert seq.names == ["\udcff.png"] and seq[0].image.shape == (4, 5)
(base / "bad.png").write_bytes(b"junk")
try:
    ImageSequence(base, names=["bad.png"])[0]
except ValueError as e:
    print("refused:", e)
from data_synth.cli import main
rc = main(["generate", "--preset", "town-loop", "--frames", "1", "--dynamic-ratio", "0", "--no-progress",
           "--set", "camera.width=48", "--set", "camera.height=16", "--set", "lidar.azimuth_resolution=4.0",
           "--set", "lidar.beams=8", "--out", str(base / "ds")])
assert rc == 0
from dynlcd.datasets import KittiOdometry
ds = KittiOdometry(base / "ds", 0)
assert ds[0].image_0.shape == (16, 48) and ds[0].scan.shape[1] == 4
assert not [p for p in base.iterdir() if ".partial" in p.name]
print("ok")
"""


def test_issue16_5_non_utf8_paths_do_not_crash(tmp_path):
    r = subprocess.run([sys.executable, "-c", XFF_SCRIPT, str(tmp_path)], capture_output=True, timeout=600,
                       env={**os.environ, "OMP_NUM_THREADS": "1"})
    out, err = (b.decode("utf-8", "backslashreplace") for b in (r.stdout, r.stderr))
    assert r.returncode == 0, f"exit {r.returncode} (negative = killed by a signal): {err[-2000:]}"
    assert "refused:" in out and out.strip().endswith("ok")


@pytest.mark.parametrize("data,match", [
    (b"", "empty scan"),
    (b"\0" * 100, "not a multiple of 16"),
    (np.ones((8, 4), np.float64).tobytes(), "float64"),
])
def test_issue16_6_scans_count_bytes(tmp_path, data, match):
    p = tmp_path / "000000.bin"
    p.write_bytes(data)
    with pytest.raises(DatasetFormatError, match=match):
        read_scan(p)


def test_issue16_7_calibration_checked_at_open(tmp_path):
    for tr, match in ((" ".join(["nan"] * 12), "NaN"), (fmt(np.zeros((3, 4))), "singular")):
        s = kitti_tree(tmp_path / match)
        (s / "calib.txt").write_text(f"P0: {fmt(P0)}\nTr: {tr}\n")
        with pytest.raises(DatasetFormatError, match=f"calib.txt.*{match}"):
            KittiOdometry(tmp_path / match, 0)
    s = kitti_tree(tmp_path / "twice")
    (s / "calib.txt").write_text(f"P0: {fmt(P0)}\nTr: {fmt(TR[:3])}\nTr: {fmt(np.eye(4)[:3])}\n")
    with pytest.raises(DatasetFormatError, match="line 3: Tr appears twice"):
        KittiOdometry(tmp_path / "twice", 0)


def test_issue16_8_matrices_with_nan_or_strings_and_half_rows(tmp_path):
    np.save(tmp_path / "nan.npy", np.array([[np.nan, 0], [0, 1]]))
    np.save(tmp_path / "str.npy", np.array([["a", "0"], ["0", "1"]]))
    for n in ("nan", "str"):
        with pytest.raises(DatasetFormatError, match=f"{n}.npy"):
            load_truth(tmp_path / f"{n}.npy")
    np.save(tmp_path / "half.npy", _obj_rows([(q, [q]) for q in range(5)]), allow_pickle=True)
    with pytest.raises(DatasetFormatError, match="5 rows for 10 queries"):
        read_vpr_bench_truth(tmp_path / "half.npy", 10, 10)


def test_issue16_9_set_values_type_checked(tmp_path):
    from data_synth.cli import ArgumentError, check_override

    assert check_override("camera.width", "64") == ("camera.width", 64)
    assert check_override("step", "1") == ("step", 1.0)
    assert check_override("preset", "123") == ("preset", "123")
    assert check_override("frames", "null") == ("frames", None)
    for key, text in (("frame_rate", "Infinity"), ("sequence", "true"), ("camera.width", "abc"),
                      ("write_images", "0"), ("frames", "2.5")):
        with pytest.raises(ArgumentError, match=key):
            check_override(key, text)


def test_issue16_9_config_rejects_non_finite_and_bool(tmp_path):
    from data_synth import presets

    for over in ({"frame_rate": float("inf")}, {"sequence": True}, {"camera_time_offset": float("nan")},
                 {"lateral_jitter": float("inf")}):
        with pytest.raises(ValueError, match=next(iter(over))):
            presets.get("town-loop", **over)


def test_issue16_10_cache_verifies_files_and_cleans_dead_partials(tmp_path, monkeypatch):
    import data_synth.build as build
    from data_synth import presets

    monkeypatch.setenv("DATA_SYNTH_CACHE", str(tmp_path))
    over = {"frames": 1, "dynamic_ratio": 0.0, "camera.width": 48, "camera.height": 16,
            "lidar.azimuth_resolution": 4.0, "lidar.beams": 8}
    p = build.generate(presets.get("town-loop", seed=11, **over))
    scan = p / "sequences" / "00" / "velodyne" / "000000.bin"
    good = scan.read_bytes()
    assert build.verify_dataset(p) is None
    bad = bytearray(good)
    bad[0] ^= 0xFF  # same size, other content
    scan.write_bytes(bytes(bad))
    assert "SHA-256" in build.verify_dataset(p)
    assert build.generate(presets.get("town-loop", seed=11, **over)) == p
    assert scan.read_bytes() == good  # re-rendered, not reused
    scan.write_bytes(good[:-16])
    assert "bytes" in build.verify_dataset(p)
    # a killed run's partial folder (dead pid, our marker) is cleaned; others are left alone
    dead = 2 ** 22 + 12345
    while build.pid_alive(dead):
        dead += 1
    stale = tmp_path / f".x.partial-{dead}"
    stale.mkdir()
    mark_owned(stale, build.OWNER)
    (stale / "big.bin").write_bytes(b"\0" * 1000)
    alive = tmp_path / f".y.partial-{os.getpid()}"
    alive.mkdir()
    mark_owned(alive, build.OWNER)
    foreign = tmp_path / f".z.partial-{dead}"
    foreign.mkdir()
    (foreign / "mine.txt").write_text("not data_synth's")
    remote = tmp_path / f".w.partial-{dead}"  # another machine's run on a shared disk
    remote.mkdir()
    mark_owned(remote, build.OWNER)
    (remote / build.PARTIAL_INFO).write_text(json.dumps({"host": "elsewhere.example", "pid": dead}))
    build.generate(presets.get("town-loop", seed=11, **over))
    assert not stale.exists() and alive.exists() and (foreign / "mine.txt").exists() and remote.exists()


def test_issue16_11_netvlad_header_checked_before_allocating(tmp_path):
    import torch

    from dynlcd.netvlad import load_layer

    payload, _ = _layer_payload()
    payload["config"].update(dim=200000, n_clusters=20000)
    torch.save(payload, tmp_path / "big.pt")
    assert (tmp_path / "big.pt").stat().st_size < 10_000
    import tracemalloc

    tracemalloc.start()
    with pytest.raises(ValueError, match="declares dim=200000, n_clusters=20000"):
        load_layer(tmp_path / "big.pt")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50_000_000


def test_issue16_12_times_gaps_names_and_empty_pose_files(tmp_path):
    s = kitti_tree(tmp_path / "k")
    (s / "times.txt").write_text("0\n0.1\n0.1\n0.2\n")
    with pytest.raises(DatasetFormatError, match=r"times.txt, line 3: timestamp 0.1 repeats the previous one"):
        KittiOdometry(tmp_path / "k", 0)
    with pytest.raises(ValueError, match="min_gap"):
        loop_pairs(np.zeros((5, 3)), 4.0, float("nan"))
    with pytest.raises(ValueError, match="radius"):
        loop_pairs(np.zeros((5, 3)), float("nan"), 5)
    d = k360_tree(tmp_path / "k360")
    np.ones((4, 4), np.float32).tofile(d["velo"] / "data" / "00002.bin")
    with pytest.raises(DatasetFormatError, match="frame 2 appears twice"):
        Kitti360(tmp_path / "k360", 3)
    (d["velo"] / "data" / "00002.bin").unlink()
    (d["pdir"] / "poses.txt").write_text("")
    with pytest.raises(DatasetFormatError, match="poses.txt: no poses"):
        Kitti360(tmp_path / "k360", 3)


def test_issue16_13_out_file_radius_nan_nan_calib_refused_before_pipeline(tmp_path, capsys, no_pipeline):
    for key in ("--out an existing file", "--radius nan", "NaN calibration"):
        sub = tmp_path / key.replace(" ", "_")
        sub.mkdir()
        argv, name, out = RUN_CASES[key](sub)
        cli_case(sub, capsys, argv, name, out=out or sub / "run")


def test_run_folder_is_marked_and_reusable(tmp_path):
    from dynlcd._preflight import RUN_OWNER, check_run_args

    class A:
        radius, min_gap, threads, weights, vocabulary = 4.0, 50, None, None, None
        root = str(tmp_path)
        out = str(tmp_path / "run")

    assert check_run_args(A) == tmp_path / "run"
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "x").write_text("user")
    with pytest.raises(OutputFolderError, match="run"):
        check_run_args(A)
    mark_owned(tmp_path / "run", RUN_OWNER)
    assert check_run_args(A) == tmp_path / "run"


def test_output_folder_rules(tmp_path):
    assert check_output_dir(tmp_path / "new", "t") == tmp_path / "new"
    (tmp_path / "empty").mkdir()
    check_output_dir(tmp_path / "empty", "t")
    (tmp_path / "other").mkdir()
    mark_owned(tmp_path / "other", "someone-else")
    with pytest.raises(OutputFolderError, match="belongs to 'someone-else'"):
        check_output_dir(tmp_path / "other", "t")


# --------------------------------------------------------------------------- properties


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=300))
def test_property_any_bytes_scan(tmp_path, data):
    p = tmp_path / "s.bin"
    p.write_bytes(data)
    try:
        pts = read_scan(p)
    except DatasetFormatError as e:
        assert_clear(str(e), str(p))
    else:
        assert pts.dtype == np.float32 and pts.shape[1] == 4 and len(pts) >= 1 and np.isfinite(pts).all()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(alphabet="0123456789.-e naNif\n:PTr", max_size=200))
def test_property_any_text_pose_and_calib_files(tmp_path, text):
    p = tmp_path / "f.txt"
    p.write_text(text)
    for call in (lambda: read_pose_rows(p, 12), lambda: read_key_values(p, {"Tr": 12}, required=("Tr",))):
        try:
            out = call()
        except (DatasetFormatError, FileNotFoundError) as e:
            assert_clear(str(e), str(p))
        else:
            vals = out if isinstance(out, np.ndarray) else np.concatenate([np.ravel(v) for v in out.values()])
            assert np.isfinite(vals).all()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=st.binary(max_size=200))
def test_property_object_npy_never_unpickles(tmp_path, payload):
    p = tmp_path / "o.npy"
    np.save(p, _obj_rows([(0, [0])]), allow_pickle=True)
    p.write_bytes(p.read_bytes()[:128] + payload)
    try:
        read_object_npy(p)
    except UnsafeNpyError as e:
        assert_clear(str(e), str(p))


@settings(max_examples=80, deadline=None)
@given(key=st.sampled_from(["step", "frames", "sequence", "camera.width", "write_images", "preset", "conditions",
                            "appearance.hour", "lidar.beams"]),
       text=st.text(max_size=20))
def test_property_set_values(key, text):
    from data_synth.cli import ArgumentError, check_override

    try:
        _, v = check_override(key, text)
    except ArgumentError as e:
        assert_clear(str(e), key)
    else:
        if isinstance(v, float):
            assert np.isfinite(v)


# --------------------------------------------------------------------------- issue 26: the newer commands
#
# Every case plants one bad input next to a decoy folder (a user's files and a symlink) and asserts the exact
# refusal: exit code 1 (or the exception), one line, the argument or file named, and the decoy's listing and
# hashes unchanged (``snapshot`` of the whole tmp folder, outside the command's own output folder).


def _real_run(d: Path, *, frames: int = 14) -> Path:
    """A small but complete run folder written by ``write_run`` (frames 10..13 revisit 0..3)."""
    from dynlcd.pipeline import PIPELINE_PRESETS, RunResult, write_run
    from dynlcd.retrieval import Candidates

    pos = np.c_[np.arange(frames) * 30.0, np.zeros(frames)]
    pos[10:14] = pos[0:4] + [2.0, 0.0]
    q = np.arange(5, frames)
    idx = np.array([[(i + 1) % 5, (i + 2) % 5, (i + 3) % 5] for i in range(len(q))])
    sims = np.tile([0.9, 0.8, 0.7], (len(q), 1))
    best = idx[:, 0].copy()
    score = np.linspace(0.2, 0.9, len(q))
    ranked = np.c_[best, np.full(len(q), -1)]
    tiers = np.c_[np.full(len(q), 2), np.full(len(q), -1)].astype(np.int8)
    res = RunResult(Candidates(idx, sims, q), ranked, tiers, np.zeros((len(q), 2)), np.full((len(q), 2), 12), best,
                    score, [])
    meta = dict(dataset="kitti", root="", sequence="00", frames=[0, frames], top_k=3,
                convention=dict(radius=4.0, min_gap=3, causal=True))
    return write_run(d, res, PIPELINE_PRESETS["fast"], metrics={}, positions=pos, meta=meta)


def _rehash(run: Path, edit=None, raw=None) -> None:
    """Re-seal a hand-edited run folder after ``edit(record)`` (``SHA256SUMS`` lists every file, run.json too).

    Resealed, the folder passes the checksums, so what is tried is the contents check behind them.
    """
    from dynlcd.runs import _seal

    rec = json.loads((run / "run.json").read_text())
    if edit is not None:
        edit(rec)
    (run / "run.json").write_bytes(raw(rec) if raw else json.dumps(rec).encode())
    _seal(run)


def _edit_npz(run: Path, fn) -> Path:
    with np.load(run / "candidates.npz") as z:
        a = {k: z[k] for k in z.files}
    fn(a)
    with open(run / "candidates.npz", "wb") as fh:
        np.savez(fh, **a)
    _rehash(run)
    return run / "candidates.npz"


def _set(a, key, index, value):
    arr = a[key].astype(np.float64) if isinstance(value, float) and a[key].dtype.kind != "f" else a[key]
    arr[index] = value
    a[key] = arr


def _run_edit(edit=None, raw=None, npz=None, name="run.json"):
    """A run folder with one hand edit of ``run.json`` (``edit``/``raw``) or ``candidates.npz`` (``npz``)."""

    def build(tmp):
        run = _real_run(tmp / "run")
        if npz is not None:
            _edit_npz(run, npz)
        else:
            _rehash(run, edit, raw)
        return run, name

    return build


RUN_FOLDER_EDITS = {
    "candidate index out of range": _run_edit(npz=lambda a: _set(a, "indices", (0, 0), 999), name="indices"),
    "candidate index -5": _run_edit(npz=lambda a: _set(a, "indices", (1, 2), -5), name="indices"),
    "best out of range": _run_edit(npz=lambda a: _set(a, "best", 3, 14), name="best"),
    "query out of range": _run_edit(npz=lambda a: _set(a, "queries", 0, 20), name="queries"),
    "re-ranked out of range": _run_edit(npz=lambda a: _set(a, "ranked", (0, 0), 10**6), name="ranked"),
    "an older layout (no 'ranked')": _run_edit(npz=lambda a: a.pop("ranked"), name="candidates.npz"),
    "positions of 1e308": _run_edit(npz=lambda a: _set(a, "positions", (3, 0), 1e308), name="positions"),
    "positions NaN": _run_edit(npz=lambda a: _set(a, "positions", (2, 1), float("nan")), name="positions"),
    "indices as floats": _run_edit(npz=lambda a: a.__setitem__("indices", a["indices"] + 0.5), name="indices"),
    "scores of another length": _run_edit(npz=lambda a: a.__setitem__("score", a["score"][:-1]), name="score"),
    "run.json without meta": _run_edit(lambda r: r.pop("meta")),
    "run.json with a non-UTF-8 byte": _run_edit(raw=lambda r: json.dumps(r).encode().replace(b'"kitti"', b'"kit\xfft"')),
    "run.json not an object": _run_edit(raw=lambda r: b"[1, 2]"),
    "radius 'four'": _run_edit(lambda r: r["meta"]["convention"].__setitem__("radius", "four"), name="radius"),
    "radius 0": _run_edit(lambda r: r["meta"]["convention"].__setitem__("radius", 0), name="radius"),
    "min_gap -3": _run_edit(lambda r: r["meta"]["convention"].__setitem__("min_gap", -3), name="min_gap"),
    "causal 'yes'": _run_edit(lambda r: r["meta"]["convention"].__setitem__("causal", "yes"), name="causal"),
    "top_k 0": _run_edit(lambda r: r["meta"].__setitem__("top_k", 0), name="top_k"),
    "frames ['a', 'b']": _run_edit(lambda r: r["meta"].__setitem__("frames", ["a", "b"]), name="frames"),
    "frames of another length": _run_edit(lambda r: r["meta"].__setitem__("frames", [0, 99]), name="frames"),
    "root a number": _run_edit(lambda r: r["meta"].__setitem__("root", 5), name="meta.root"),
    "no config name": _run_edit(lambda r: r["config"].pop("name"), name="config"),
}


def _eval_of(edit):
    def build(t):
        run, name = edit(t)
        return ["eval", str(run)], name

    return build


EVAL26_CASES = {k: _eval_of(v) for k, v in RUN_FOLDER_EDITS.items()}
COUNTS["dynlcd eval"] = len(EVAL_CASES) + len(EVAL26_CASES)


@pytest.mark.parametrize("case", list(EVAL26_CASES))
def test_dynlcd_eval_refuses_hand_edited_run_folders(tmp_path, capsys, case):
    decoy(tmp_path)
    argv, name = EVAL26_CASES[case](tmp_path)
    cli_case(tmp_path, capsys, argv, name)


def forbid(monkeypatch, target, name: str, what: str) -> None:
    """Make ``target.name`` fail the test: the expensive step ``what`` must not be reached."""

    def boom(*a, **k):
        raise AssertionError(f"{what} before the bad input was refused")

    monkeypatch.setattr(target, name, boom)


@pytest.fixture
def no_figures(monkeypatch):
    from dynlcd.viz import gallery

    forbid(monkeypatch, gallery, "_figure", "a figure was drawn")


def _gal(*extra, edit=None, plant=None):
    def build(t):
        if edit is not None:
            run, name = edit(t)
        else:
            run, name = _real_run(t / "run"), None
        named = plant(run) if plant is not None else None
        return ["gallery", str(run), *extra], named or name or str(run), run / "gallery"

    return build


def _user_file_at_our_name(run):
    g = run / "gallery"
    g.mkdir()
    (g / "gallery.json").write_text("{}")  # an older gallery's folder (no marker) ...
    (g / "index.html").symlink_to(run.parent / "decoy" / "notes.txt")  # ... with a symlink at a name we write
    return "index.html"


def _gallery_symlink(run):
    (run / "gallery").symlink_to(run.parent / "decoy")
    return "gallery"


def _gallery_file(run):
    (run / "gallery").write_text("a file of the user's")
    return "gallery"


def _foreign_gallery(run):
    (run / "gallery").mkdir()
    (run / "gallery" / "thesis.tex").write_text("x")
    return "gallery"


def _marked_by_other(run):
    (run / "gallery").mkdir()
    mark_owned(run / "gallery", "someone-else")
    (run / "gallery" / "index.html").write_text("theirs")
    return "someone-else"


GALLERY_CASES = {
    "--dpi 100000": _gal("--dpi", "100000", plant=lambda r: "--dpi"),
    "--dpi 0": _gal("--dpi", "0", plant=lambda r: "--dpi"),
    "--false -1": _gal("--false", "-1", plant=lambda r: "--false"),
    "--misses 10^6": _gal("--misses", "1000000", plant=lambda r: "--misses"),
    "run_dir missing": lambda t: (["gallery", str(t / "nope")], "nope", None),
    "run_dir a file": lambda t: (["gallery", str((t / "f").write_text("x") and t / "f")], "f", None),
    "gallery/ a symlink to a user's folder": _gal(plant=_gallery_symlink),
    "gallery/ a file": _gal(plant=_gallery_file),
    "gallery/ a user's folder": _gal(plant=_foreign_gallery),
    "gallery/ marked by another tool": _gal(plant=_marked_by_other),
    "a symlink at a name the gallery writes": _gal(plant=_user_file_at_our_name),
    **{f"{k}": _gal(edit=v) for k, v in RUN_FOLDER_EDITS.items()
       if k in ("candidate index out of range", "an older layout (no 'ranked')", "positions of 1e308",
                "run.json without meta", "run.json with a non-UTF-8 byte", "radius 'four'", "frames ['a', 'b']",
                "root a number")},
}
COUNTS["dynlcd gallery"] = len(GALLERY_CASES)


@pytest.mark.parametrize("case", list(GALLERY_CASES))
def test_dynlcd_gallery_refuses_before_drawing(tmp_path, capsys, no_figures, case):
    decoy(tmp_path)
    argv, name, out = GALLERY_CASES[case](tmp_path)
    inner = snapshot(out) if out is not None and out.is_dir() and not out.is_symlink() else None
    cli_case(tmp_path, capsys, argv, name, out=out)
    if inner is not None:
        assert snapshot(out) == inner, "a refused gallery changed its folder"
    assert (tmp_path / "decoy" / "notes.txt").read_text() == "the user's notes"


def test_issue26_1_gallery_never_follows_its_manifest_outside(tmp_path, capsys):
    """gallery.json naming ../../notes.txt or an absolute path: both stay; only our own PNGs are replaced."""
    from dynlcd.cli import main

    d = decoy(tmp_path)
    run = _real_run(tmp_path / "run")
    (tmp_path / "notes.txt").write_text("beside the run folder")
    assert main(["gallery", str(run), "--false", "2", "--misses", "1", "--dpi", "20"]) == 0
    g = run / "gallery"
    for forged in (g / "gallery.json", g / MARKER_NAME):  # the old list, then the marker itself, hand-edited
        data = json.loads(forged.read_text())
        data["files"] = [*data.get("files", []), "../../notes.txt", str(d / "notes.txt"), "sub/../../../x"]
        forged.write_text(json.dumps(data))
        before = snapshot(tmp_path, exclude=g)
        assert main(["gallery", str(run), "--false", "1", "--misses", "0", "--dpi", "20"]) == 0
        capsys.readouterr()
        assert snapshot(tmp_path, exclude=g) == before
        assert (tmp_path / "notes.txt").read_text() == "beside the run folder"
        assert (d / "notes.txt").read_text() == "the user's notes"
    assert sorted(p.name for p in g.iterdir()) == [MARKER_NAME, "fp_00_q13.png", "gallery.json", "index.html"]


def test_issue26_1_an_older_gallery_folder_is_adopted_by_name_only(tmp_path):
    """A gallery folder from before the marker: our own file names are replaced, a user's file is kept."""
    from dynlcd.viz.gallery import write_gallery

    run = _real_run(tmp_path / "run")
    g = run / "gallery"
    g.mkdir()
    (g / "gallery.json").write_text(json.dumps({"files": ["../../../etc/passwd", "fp_09_q1.png"]}))
    (g / "fp_09_q1.png").write_bytes(b"an old png of ours")
    (g / "notes.txt").write_text("mine")
    write_gallery(run, n_false=1, n_miss=0, dpi=20)
    assert not (g / "fp_09_q1.png").exists() and (g / "notes.txt").read_text() == "mine"
    assert json.loads((g / MARKER_NAME).read_text())["owner"] == "dynlcd gallery"


def test_issue26_6_gallery_interrupted_is_completed_by_the_next_run(tmp_path, monkeypatch):
    """SIGINT after the first PNG: the next gallery run completes the folder (no manual deletion)."""
    import dynlcd._io as io_
    from dynlcd.viz.gallery import write_gallery

    run = _real_run(tmp_path / "run")
    real = io_.atomic_write
    calls = {"n": 0}

    def interrupted(path, *a, **k):
        out = real(path, *a, **k)
        calls["n"] += 1
        if str(path).endswith(".png"):
            raise KeyboardInterrupt
        return out

    monkeypatch.setattr(io_, "atomic_write", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_gallery(run, n_false=2, n_miss=1, dpi=20)
    monkeypatch.setattr(io_, "atomic_write", real)
    g = run / "gallery"
    assert not (g / "index.html").exists()
    dead = 2 ** 22 + 4321
    while io_.pid_alive(dead):
        dead += 1
    (g / f".fp_01_q12.png.{dead}.abcdefgh.tmp").write_bytes(b"half")      # a killed run's temporary file
    (g / f".fp_01_q12.png.{os.getpid()}.zyxwvuts.tmp").write_bytes(b"live")  # a running one's: kept
    (g / ".notes.txt.1.abcdefgh.tmp").write_text("not a name the gallery lists")
    page = write_gallery(run, n_false=2, n_miss=1, dpi=20)
    assert page.is_file() and not (g / f".fp_01_q12.png.{dead}.abcdefgh.tmp").exists()
    assert (g / f".fp_01_q12.png.{os.getpid()}.zyxwvuts.tmp").exists() and (g / ".notes.txt.1.abcdefgh.tmp").exists()


def test_issue26_6_run_folder_interrupted_is_reused_by_the_next_run(tmp_path, monkeypatch):
    """SIGINT half-way through writing a run folder: it is marked first, so the next dynlcd run --out takes it."""
    import dynlcd.runs as runs
    from dynlcd._preflight import check_run_args

    real = runs._atomic_write

    def interrupted(path, write):
        if path.name == "closures.csv":
            raise KeyboardInterrupt
        return real(path, write)

    monkeypatch.setattr(runs, "_atomic_write", interrupted)
    with pytest.raises(KeyboardInterrupt):
        _real_run(tmp_path / "run")
    monkeypatch.setattr(runs, "_atomic_write", real)
    assert (tmp_path / "run" / "candidates.npz").is_file() and not (tmp_path / "run" / "run.json").exists()

    class A:
        radius, min_gap, threads, weights, vocabulary = 4.0, 50, None, None, None
        root, out = str(tmp_path), str(tmp_path / "run")

    assert check_run_args(A) == tmp_path / "run"
    runs.read_run(_real_run(tmp_path / "run"))


def test_write_run_refuses_a_users_folder(tmp_path):
    d = decoy(tmp_path)
    before = snapshot(tmp_path)
    with pytest.raises(OutputFolderError) as info:
        _real_run(d)
    assert_clear(str(info.value), str(d))
    assert snapshot(tmp_path) == before


# --------------------------------------------------------------------------- issue 26: dynlcd run


@pytest.fixture
def dead_address():
    """A local TCP port nothing listens on."""
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return f"tcp://127.0.0.1:{port}"


def _env_case(env, *over_args):
    def build(t, monkeypatch, address):
        for k, v in env.items():
            monkeypatch.setenv(k, v.format(address=address))
        return _run_args(t, **dict(over_args))

    return build


RUN26_CASES = {
    "--workers 1000": (_env_case({}, ("--workers", "1000")), "--workers"),
    "--workers -1": (_env_case({}, ("--workers", "-1")), "--workers"),
    "--threads 1000": (_env_case({}, ("--threads", "1000")), "--threads"),
    "--workers and --scheduler": (_env_case({}, ("--workers", "1"), ("--scheduler", "{address}")), "--workers"),
    "--scheduler without a port": (_env_case({}, ("--scheduler", "tcp://127.0.0.1")), "--scheduler"),
    "--scheduler a malformed host": (_env_case({}, ("--scheduler", "tcp://[::1")), "--scheduler"),
    "--scheduler port 99999": (_env_case({}, ("--scheduler", "tcp://127.0.0.1:99999")), "--scheduler"),
    "--scheduler ucx:// without its library": (_env_case({}, ("--scheduler", "ucx://127.0.0.1:1")), "--scheduler"),
    "--scheduler an unknown scheme": (_env_case({}, ("--scheduler", "gopher://127.0.0.1:1")), "--scheduler"),
    "--scheduler dead address": (_env_case({}, ("--scheduler", "{address}")), "--scheduler"),
    "$DYNLCD_SCHEDULER dead address": (_env_case({"DYNLCD_SCHEDULER": "{address}"}), "$DYNLCD_SCHEDULER"),
    "$DYNLCD_SCHEDULER not an address": (_env_case({"DYNLCD_SCHEDULER": "localhost"}), "$DYNLCD_SCHEDULER"),
    "--stream without --vocabulary": (_env_case({}, ("--stream", None)), "--stream"),
    "--weights with a config that reads none": (_env_case({}, ("--weights", "{weights}")), "--weights"),
    "--stream with --workers": (_env_case({}, ("--stream", None), ("--workers", "1"), ("--vocabulary", "v.pt")),
                                "--stream"),
}
COUNTS["dynlcd run (issue 26: workers, scheduler, stream)"] = len(RUN26_CASES)


@pytest.mark.parametrize("case", list(RUN26_CASES))
def test_dynlcd_run_refuses_workers_and_schedulers_at_once(tmp_path, capsys, monkeypatch, no_pipeline, dead_address,
                                                           case):
    import socket

    import distributed

    from dynlcd._preflight import CONNECT_TIMEOUT

    decoy(tmp_path)
    build, name = RUN26_CASES[case]
    (tmp_path / "w.pth").write_bytes(b"weights")
    argv = [a.format(address=dead_address, weights=tmp_path / "w.pth") for a in build(tmp_path, monkeypatch,
                                                                                        dead_address)]
    if "--vocabulary" in argv:
        argv[argv.index("--vocabulary") + 1] = str(tmp_path / "v.pt")
        (tmp_path / "v.pt").write_bytes(b"x")
    waits: list = []  # the timeout of every connection tried (no wall-clock bound: the machine may be busy)
    real = socket.create_connection

    def probe(address, timeout=None, *a, **k):
        waits.append(timeout)
        return real(address, timeout, *a, **k)

    monkeypatch.setattr(socket, "create_connection", probe)
    forbid(monkeypatch, distributed, "Client", "a Dask client was started (it waits 30 s on a dead address)")
    cli_case(tmp_path, capsys, argv, name, out=tmp_path / "run")
    assert all(w is not None and w <= CONNECT_TIMEOUT for w in waits), f"waited {waits} s on a scheduler address"


def test_issue26_2_scheduler_env_is_the_default_only_without_workers(monkeypatch, dead_address):
    """--help: $DYNLCD_SCHEDULER is the default when --workers is not given; with --workers a local cluster."""
    import distributed

    from dynlcd._preflight import run_scheduler
    from dynlcd.parallel import client

    monkeypatch.setenv("DYNLCD_SCHEDULER", dead_address)
    assert run_scheduler(None, None) == (dead_address, "$DYNLCD_SCHEDULER")
    assert run_scheduler(None, 2) == (None, "")
    assert run_scheduler("tcp://h:1", None) == ("tcp://h:1", "--scheduler")
    started = {}

    class Started(Exception):
        pass

    def local(*a, **k):
        started.update(k)
        raise Started

    monkeypatch.setattr(distributed, "LocalCluster", local)
    with pytest.raises(Started):
        client(workers=1)  # the environment's dead address is not contacted
    assert started["n_workers"] == 1


@pytest.mark.parametrize("extra,expected", [((), "env"), (("--workers", "1"), None)])
def test_issue26_2_dynlcd_run_joins_the_scheduler_env_only_without_workers(tmp_path, capsys, monkeypatch, extra,
                                                                          expected):
    """The command itself (not only the helper): $DYNLCD_SCHEDULER is the default; --workers starts a local one."""
    import socket

    from dynlcd import parallel, pipeline
    from dynlcd.cli import main

    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)  # answers the up-front check; the run never gets further than the client below
    address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    monkeypatch.setenv("DYNLCD_SCHEDULER", address)
    monkeypatch.setattr(pipeline.LoopPipeline, "__init__", lambda self, *a, **k: None)
    asked = {}

    class Asked(Exception):
        pass

    def client(scheduler=None, workers=None, **k):
        asked.update(scheduler=scheduler, workers=workers)
        raise Asked

    monkeypatch.setattr(parallel, "client", client)
    argv = _run_args(tmp_path, **dict(zip(extra[::2], extra[1::2], strict=True)))
    try:
        with pytest.raises(Asked):
            main(["--debug", *argv])
    finally:
        listener.close()
    assert asked == {"scheduler": address if expected == "env" else None, "workers": 1 if extra else None}
    assert not (tmp_path / "run").exists()


def test_issue26_4_vocabulary_of_another_dimension_refused_before_the_first_frame(tmp_path, capsys, monkeypatch):
    from dynlcd import pipeline
    from dynlcd.netvlad import NetVLADLayer, save_layer

    for name in ("run", "run_stream", "extract"):
        forbid(monkeypatch, pipeline.LoopPipeline, name, "frames were extracted")
    decoy(tmp_path)
    save_layer(NetVLADLayer(dim=7, n_clusters=2), tmp_path / "v.pt")
    for extra in ((), ("--stream", None)):
        argv = _run_args(tmp_path, **{"--vocabulary": str(tmp_path / "v.pt")}, **dict([extra] if extra else []))
        cli_case(tmp_path, capsys, argv, "--vocabulary", out=tmp_path / "run")
    from dynlcd.pipeline import LoopPipeline

    with pytest.raises(ValueError, match="7-D descriptors"):  # the library refuses it too
        LoopPipeline("fast", netvlad=NetVLADLayer(dim=7, n_clusters=2))


# --------------------------------------------------------------------------- issue 26: dynlcd book execute


def mini_book_nb(root: Path) -> Path:
    """``mini_book`` whose notebook declares ``n`` and prints it (really executable)."""
    mini_book(root)
    cells = [{"cell_type": "code", "metadata": {"tags": ["parameters"]}, "source": "n = 1", "outputs": [],
              "execution_count": None, "id": "p"},
             {"cell_type": "code", "metadata": {}, "source": "print(n)", "outputs": [], "execution_count": None,
              "id": "q"}]
    nb = {"cells": cells, "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3",
                                                      "language": "python"}}, "nbformat": 4, "nbformat_minor": 5}
    (root / "notebooks" / "nb.ipynb").write_text(json.dumps(nb))
    return root


@pytest.fixture
def no_papermill(monkeypatch):
    import papermill

    forbid(monkeypatch, papermill, "execute_notebook", "a notebook ran")


def _exe(*extra, plant=None, name=None):
    def build(t):
        root = mini_book_nb(t / "proj")
        named = plant(root, t) if plant is not None else None
        return ["book", "execute", "--root", str(root), "--profile", "smoke", *extra], named or name, \
            root / "_build" / "executed"

    return build


def _executed_symlink(root, t):
    (root / "_build").mkdir()
    (root / "_build" / "executed").symlink_to(t / "decoy")
    return "executed"


def _output_symlink(root, t):
    ex = root / "_build" / "executed" / "notebooks"
    ex.mkdir(parents=True)
    (ex / "nb.ipynb").symlink_to(t / "decoy" / "notes.txt")
    return "nb.ipynb"


def _timings_folder(root, t):
    (root / "_build" / "executed" / "timings.json").mkdir(parents=True)
    return "timings.json"


def _users_file_in_marked(root, t):
    ex = root / "_build" / "executed"
    (ex / "notebooks").mkdir(parents=True)
    mark_owned(ex, "dynlcd book execute", files=["timings.json"])
    (ex / "notebooks" / "nb.ipynb").write_text("the user's own notebook")
    return "nb.ipynb"


BOOK_EXECUTE_CASES = {
    "-j 0": _exe("-j", "0", name="-j"),
    "-j -1": _exe("-j", "-1", name="-j"),
    "-j 1000": _exe("-j", "1000", name="-j"),
    "--timeout 0": _exe("--timeout", "0", name="--timeout"),
    "--timeout -5": _exe("--timeout", "-5", name="--timeout"),
    "--timeout 10^9": _exe("--timeout", "1000000000", name="--timeout"),
    "-p a typo": _exe("-p", "nn", "5", name="-p nn"),
    "-p a name of no notebook": _exe("-p", "quick_frames", "5", name="quick_frames"),
    "--notebook unknown": _exe("--notebook", "nope", name="nope"),
    "profile not YAML": _exe("--profile", "x", plant=lambda r, t: (r / "notebooks" / "params" / "x.yml").write_text(
        "a: [1\n") and "x.yml"),
    "executed folder a symlink": _exe(plant=_executed_symlink),
    "a symlink at the executed copy": _exe(plant=_output_symlink),
    "timings.json a folder": _exe(plant=_timings_folder),
    "a user's file at an output name": _exe(plant=_users_file_in_marked),
}
COUNTS["dynlcd book execute"] = len(BOOK_EXECUTE_CASES)


@pytest.mark.parametrize("case", list(BOOK_EXECUTE_CASES))
def test_book_execute_refuses_before_any_notebook_runs(tmp_path, capsys, no_papermill, case):
    decoy(tmp_path)
    argv, name, out = BOOK_EXECUTE_CASES[case](tmp_path)
    if case in ("executed folder a symlink", "a symlink at the executed copy"):
        out = None  # the planted link itself is the input: nothing may change anywhere
    inner = snapshot(out) if out is not None and out.is_dir() else None
    cli_case(tmp_path, capsys, argv, name, out=out)
    if inner is not None:
        assert snapshot(out) == inner


def test_book_run_refuses_a_parameter_no_notebook_declares(tmp_path, capsys, no_execute):
    decoy(tmp_path)
    root = mini_book_nb(tmp_path / "proj")
    argv = ["book", "run", "nb", "--root", str(root), "--profile", "smoke", "-p", "nn", "5"]
    cli_case(tmp_path, capsys, argv, "-p nn", out=root / "_build")
    assert not (root / "_build").exists()


COUNTS["dynlcd book run"] = len(BOOK_CASES) + 1


def test_issue26_1_book_execute_never_follows_a_planted_partial_symlink(tmp_path, capsys):
    """The old fixed name NAME.partial.ipynb, planted as a symlink: untouched, the notebook runs, the victim stays."""
    from dynlcd.cli import main

    d = decoy(tmp_path)
    root = mini_book_nb(tmp_path / "proj")
    ex = root / "_build" / "executed" / "notebooks"
    ex.mkdir(parents=True)
    (ex / "nb.partial.ipynb").symlink_to(d / "notes.txt")
    before = snapshot(d)
    assert main(["book", "execute", "--root", str(root), "--profile", "smoke"]) == 0
    assert snapshot(d) == before and (ex / "nb.partial.ipynb").is_symlink()
    assert json.loads((ex / "nb.ipynb").read_text())["cells"]
    assert not [p for p in ex.iterdir() if p.name.endswith(".tmp")]
    marker = json.loads((root / "_build" / "executed" / MARKER_NAME).read_text())
    assert "notebooks/nb.ipynb" in marker["files"] and "notebooks/nb.partial.ipynb" not in marker["files"]


def test_issue26_6_book_execute_interrupted_is_completed_by_the_next_run(tmp_path, monkeypatch):
    """Ctrl-C inside papermill, and a killed run's temporary copy: the next book execute runs and cleans up."""
    import papermill

    import dynlcd._io as io_
    from dynlcd import book

    root = mini_book_nb(tmp_path / "proj")
    ex = root / "_build" / "executed"

    def interrupted(src, dst, **k):
        Path(dst).write_text("half a notebook")
        raise KeyboardInterrupt

    def fake(src, dst, **k):  # what papermill leaves: the notebook, executed
        Path(dst).write_text(Path(src).read_text())

    monkeypatch.setattr(papermill, "execute_notebook", interrupted)
    with pytest.raises(KeyboardInterrupt):
        book.execute_notebooks(root, "smoke", jobs=1)
    assert not [p for p in ex.rglob("*.tmp*")], "an interrupted run left its temporary copy"
    dead = 2 ** 22 + 4321
    while io_.pid_alive(dead):
        dead += 1
    killed = ex / "notebooks" / f".nb.ipynb.{dead}.abcdefgh.tmp.ipynb"  # what a SIGKILL leaves
    killed.write_text("half")
    monkeypatch.setattr(papermill, "execute_notebook", fake)
    (res,) = book.execute_notebooks(root, "smoke", jobs=1)
    assert res.ok and (ex / "notebooks" / "nb.ipynb").is_file() and not killed.exists()
    assert "notebooks/nb.ipynb" in book.read_timings(ex, "smoke")


def test_issue26_4_hand_edited_timings_is_only_a_hint(tmp_path, capsys, caplog):
    """A timings.json of the wrong shape: a warning, the notebooks run, the file is rewritten."""
    from dynlcd import book

    root = mini_book_nb(tmp_path / "proj")
    ex = root / "_build" / "executed"
    ex.mkdir(parents=True)
    for bad in ({"profiles": {"smoke": []}}, {"profiles": []}, [1, 2], {"profiles": {"smoke": {"x": 5}}}):
        (ex / book.TIMINGS_FILE).write_text(json.dumps(bad))
        with caplog.at_level("WARNING"):
            results = book.execute_notebooks(root, "smoke", jobs=1)
        assert all(r.ok for r in results)
        assert "notebooks/nb.ipynb" in book.read_timings(ex, "smoke")


# --------------------------------------------------------------------------- issue 26: data_synth generate


def _synth_cache(t, *extra):
    return ["generate", *SMALL, *extra], t / "cache"


SYNTH26_CASES = {
    "--set preset=../escaped": lambda t: (*_synth_cache(t, "--set", "preset=../escaped"), "preset"),
    "--set preset=/absolute": lambda t: (*_synth_cache(t, "--set", f"preset={t}/abs"), "preset"),
    "--set preset=.hidden": lambda t: (*_synth_cache(t, "--set", "preset=.hidden"), "preset"),
    **{f"--set {kv}{note}": (lambda t, kv=kv: (*_gen(t, "--set", kv), kv.split("=")[0])) for kv, note in (
        # what each asked for on main, where the validator let it through
        ("camera.blur_sigma=1e9", " (a 17 GB kernel)"), ("lidar.azimuth_resolution=1e-9", " (2.6 TiB)"),
        ("world.lamp_spacing=1e-9", " (179 GiB)"), ("world.pole_spacing=1e-9", " (238 GiB)"),
        ("world.margin_blocks=1000000", " (1.7 EiB)"), ("world.block_max=1e9", " (array is too big)"),
        ("world.block_max=900", " (a 4.6 km town)"), ("world.lot_trees=1e300", " (lam value too large)"),
        ("world.garden_shrubs=1e9", " (ran until killed)"), ("traffic.crowd_size=1e30", ""),
        ("camera.noise_sigma=1e300", " (OverflowError)"), ("step=1e-9", " (a 1e9-frame route)"))},
    "--set camera.width x height 16384^2": lambda t: (*_gen(t, "--set", "camera.width=16384", "--set",
                                                            "camera.height=16384"), "camera.width"),
    "--set lidar.beams=1024 at 0.05 deg": lambda t: (*_gen(t, "--set", "lidar.beams=1024", "--set",
                                                           "lidar.azimuth_resolution=0.05"), "lidar.beams"),
    "--frames 10^9": lambda t: (*_gen(t, "--frames", "1000000000"), "frames"),
    "--seed 10^30 (OverflowError while rendering)": lambda t: (*_gen(t, "--seed", str(10**30)), "seed"),
    "$DATA_SYNTH_CACHE a file": lambda t: (["generate", *SMALL], (t / "cache").write_text("x") and t / "cache",
                                           "DATA_SYNTH_CACHE"),
    "--workers 1000": lambda t: (*_gen(t, "--workers", "1000"), "--workers"),
}
COUNTS["data_synth generate (issue 26: sizes, preset names)"] = len(SYNTH26_CASES)


@pytest.mark.parametrize("case", list(SYNTH26_CASES))
def test_data_synth_bounds_every_size_up_front(tmp_path, capsys, monkeypatch, no_render, case):
    monkeypatch.setenv("DATA_SYNTH_CACHE", str(tmp_path / "cache"))
    decoy(tmp_path)
    argv, out, name = SYNTH26_CASES[case](tmp_path)
    synth_case(tmp_path, capsys, argv, name, out)


def test_issue26_5_set_traffic_fields_accepted(tmp_path):
    from data_synth import presets
    from data_synth.cli import check_override

    assert check_override("traffic.cars", "2") == ("traffic.cars", 2.0)
    assert presets.get("town-loop", **{"traffic.cars": 2.0}).traffic.cars == 2.0


def test_every_numeric_config_field_has_a_bound():
    """No number of a data_synth config is unbounded (a bound on the work it asks for)."""
    import typing

    from data_synth.config import NESTED, SynthConfig

    for cls in (SynthConfig, *NESTED.values()):
        hints = typing.get_type_hints(cls)
        numeric = {f.name for f in dataclasses.fields(cls) if hints[f.name] in (int, float)}
        exempt = {"seed", "sequence", "traversals", "width", "height", "beams"}  # checked by their own rules
        assert numeric - exempt <= set(cls.LIMITS), (cls.__name__, sorted(numeric - exempt - set(cls.LIMITS)))


# --------------------------------------------------------------------------- issue 26: the VPR-Bench converter


def _laughs_wide(p: Path) -> Path:
    """Ten lists of ten references to one list, nine deep: 10^9 values from a 1 KB file."""
    x = list(range(10))
    for _ in range(9):
        x = [x] * 10
    np.save(p, _obj_rows([(0, x)]), allow_pickle=True)
    return p


def _self_list(p: Path) -> Path:
    x: list = [0]
    x.append(x)
    np.save(p, _obj_rows([(0, x)]), allow_pickle=True)
    return p


def _raw_element(p: Path, opcodes: bytes) -> Path:
    """A (1, 2) object .npy whose second element is whatever ``opcodes`` push."""
    tag = "PLACEHOLDER_0123456789"
    np.save(p, _obj_rows([(0, tag)]), allow_pickle=True)
    data = p.read_bytes()
    k = data.index(tag.encode())
    start = k - 2 if data[k - 2:k - 1] == b"\x8c" else k - 5
    p.write_bytes(data[:start] + opcodes + data[k + len(tag):])
    return p


def _declares_more(p: Path) -> Path:
    """A valid header declaring a (10^7, 2) object array, followed by a two-row pickle."""
    import io

    from numpy.lib import format as npformat

    np.save(p, _obj_rows([(0, [0]), (1, [1])]), allow_pickle=True)
    with open(p, "rb") as fh:
        npformat.read_magic(fh)
        npformat.read_array_header_1_0(fh)
        body = fh.read()
    head = io.BytesIO()
    npformat.write_array_header_1_0(head, {"descr": "|O", "fortran_order": False, "shape": (10**7, 2)})
    p.write_bytes(head.getvalue() + body)
    return p


def _vpr(make, *extra, name=None):
    def build(t):
        p = make(t / "gt.npy") if make is not None else None
        args = [str(p if p is not None else t / "gt.npy"), str(t / "out.npz"), *extra]
        return args, name or "gt.npy"

    return build


def _existing_out(p: Path) -> Path:
    np.save(p, _obj_rows([(0, [0]), (1, [1])]), allow_pickle=True)
    (p.parent / "out.npz").write_bytes(b"the user's own npz")
    return p


VPR_CLI_CASES = {
    "billion laughs (memo reuse)": _vpr(_laughs_wide, name="billion laughs"),
    "billion laughs, deep": _vpr(lambda p: _raw_element(p, b"]\x94" + b"".join(
        bytes([0x68, k, 0x68, k]) + b"\x86\x94" for k in range(40))), name="gt.npy"),
    "one row [[1e9, 0]]": _vpr(lambda p: np.save(p, _obj_rows([(10**9, [0])]), allow_pickle=True) or p),
    "--queries 1e12": _vpr(lambda p: np.save(p, _obj_rows([(0, [0]), (1, [1])]), allow_pickle=True) or p,
                           "--queries", str(10**12), name="--queries"),
    "--queries 0": _vpr(lambda p: np.save(p, _obj_rows([(0, [0])]), allow_pickle=True) or p, "--queries", "0",
                        name="--queries"),
    "--references -1": _vpr(lambda p: np.save(p, _obj_rows([(0, [0])]), allow_pickle=True) or p, "--references",
                            "-1", name="--references"),
    "a self-containing list": _vpr(_self_list, name="contains itself"),
    "300,000-deep nested list": _vpr(lambda p: _raw_element(p, b"]" * 300_000 + b"a" * 299_999), name="deeper"),
    "a file above the size cap": _vpr(lambda p: (np.save(p, _obj_rows([(0, [0])]), allow_pickle=True),
                                                 p.write_bytes(p.read_bytes() + b"\0" * (5 << 20)), p)[2]),
    "a huge declared byte count": _vpr(lambda p: _raw_element(p, b"\x8e" + (2 ** 62).to_bytes(8, "little"))),
    "a huge declared string": _vpr(lambda p: _raw_element(p, b"X" + (2 ** 31).to_bytes(4, "little"))),
    "header declares more elements than bytes": _vpr(_declares_more, name="declares"),
    "a global of another module": _vpr(lambda p: _raw_element(p, b"cos\nsystem\n"), name="os.system"),
    "out not .npz": lambda t: ([str(np.save(t / "gt.npy", _obj_rows([(0, [0])]), allow_pickle=True) or t / "gt.npy"),
                                str(t / "out.txt")], "out.txt"),
    "out is the user's file": _vpr(_existing_out, name="out.npz"),
    "out is a folder": lambda t: ([str(np.save(t / "gt.npy", _obj_rows([(0, [0])]), allow_pickle=True) or t / "gt.npy"),
                                   str((t / "o.npz").mkdir() or t / "o.npz")], "o.npz"),
}
COUNTS["python -m dynlcd.datasets.vprbench"] = len(VPR_CLI_CASES)
PARSER_CASES = {"billion laughs (memo reuse)", "billion laughs, deep", "a self-containing list",
                "300,000-deep nested list", "a huge declared byte count", "a huge declared string",
                "header declares more elements than bytes", "a global of another module"}


@pytest.mark.parametrize("case", list(VPR_CLI_CASES))
def test_vprbench_converter_refuses_with_bounded_work(tmp_path, capsys, case):
    import time
    import tracemalloc

    from dynlcd.datasets.vprbench import main

    decoy(tmp_path)
    argv, name = VPR_CLI_CASES[case](tmp_path)
    before = snapshot(tmp_path)
    existed = (tmp_path / "out.npz").exists()
    tracemalloc.start()
    t0 = time.process_time()
    rc = main(argv)
    cpu = time.process_time() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    err = capsys.readouterr().err
    assert rc == 1, f"accepted: {argv}"
    assert_clear(err, name)
    assert snapshot(tmp_path) == before and (tmp_path / "out.npz").exists() == existed
    assert cpu < 10 and peak < 200 * 2**20, f"{cpu:.1f} CPU s, {peak / 2**20:.0f} MiB before refusing"
    if case in PARSER_CASES:  # the pickle parser names where in the file it stopped
        assert "byte" in err, f"no byte offset: {err}"


def test_vprbench_converter_program_refuses_in_one_line(tmp_path):
    """``python -m dynlcd.datasets.vprbench`` as a user types it: exit 1 and one line on stderr (no runpy warning)."""
    argv, name = VPR_CLI_CASES["one row [[1e9, 0]]"](tmp_path)
    r = subprocess.run([sys.executable, "-m", "dynlcd.datasets.vprbench", *argv], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 1
    assert_clear(r.stderr, name)


# --------------------------------------------------------------------------- issue 26: the experiment cache


def _cache(call_dir=None, env=None, experiment="x", plant=None, name=None):
    def build(t, monkeypatch):
        if env is not None:
            monkeypatch.setenv("DYNLCD_EXPERIMENT_CACHE", str(env(t)))
        named = plant(t) if plant is not None else None
        return (call_dir(t) if call_dir else None), experiment, named or name

    return build


def _file(t, rel="cachefile"):
    (t / rel).write_text("a file of the user's")
    return t / rel


def _digest() -> str:
    from dynlcd.cache import key

    return key("x", {"n": 1}, inputs=()).digest


def _entry_folder(t):
    (t / "c" / "x" / f"{_digest()}.json").mkdir(parents=True)
    return "json"


CACHE_CASES = {
    "$DYNLCD_EXPERIMENT_CACHE a file": _cache(env=_file, name="cachefile"),
    "cache_dir a file": _cache(call_dir=_file, name="cachefile"),
    "cache_dir under a file": _cache(call_dir=lambda t: _file(t) / "deeper", name="cachefile"),
    "the experiment's folder a file": _cache(call_dir=lambda t: t / "c",
                                             plant=lambda t: ((t / "c").mkdir(), _file(t, "c/x"))[1] and "c/x"),
    "the entry a folder": _cache(call_dir=lambda t: t / "c", plant=_entry_folder),
    "experiment '../escape'": _cache(call_dir=lambda t: t / "c", experiment="../escape", name="experiment"),
    "experiment 'a/b'": _cache(call_dir=lambda t: t / "c", experiment="a/b", name="experiment"),
    "experiment ''": _cache(call_dir=lambda t: t / "c", experiment="", name="experiment"),
    "experiment '.hidden'": _cache(call_dir=lambda t: t / "c", experiment=".hidden", name="experiment"),
    "experiment with a NUL": _cache(call_dir=lambda t: t / "c", experiment="a\0b", name="experiment"),
    "experiment '..'": _cache(call_dir=lambda t: t / "c", experiment="..", name="experiment"),
}
COUNTS["experiment cache (experiments._base.cached)"] = len(CACHE_CASES)


@pytest.mark.parametrize("case", list(CACHE_CASES))
def test_experiment_cache_refuses_before_computing(tmp_path, monkeypatch, case):
    from dynlcd.experiments._base import cached

    decoy(tmp_path)
    cache_dir, experiment, name = CACHE_CASES[case](tmp_path, monkeypatch)
    calls = []
    before = snapshot(tmp_path)
    with pytest.raises((ValueError, OSError)) as info:
        cached(experiment, {"n": 1}, lambda: calls.append(1) or {"a": 1}, inputs=(), cache_dir=cache_dir)
    assert_clear(str(info.value), name)
    assert not calls, "the result was computed although it could not be cached"
    assert snapshot(tmp_path) == before


def test_experiment_cache_never_reads_through_a_symlinked_entry(tmp_path):
    from dynlcd.experiments._base import cached

    d = decoy(tmp_path)
    (d / "forged.json").write_text('{"a": "forged"}')
    entry = tmp_path / "c" / "x" / f"{_digest()}.json"
    entry.parent.mkdir(parents=True)
    entry.symlink_to(d / "forged.json")
    assert cached("x", {"n": 1}, lambda: {"a": 1}, inputs=(), cache_dir=tmp_path / "c") == {"a": 1}
    assert (d / "forged.json").read_text() == '{"a": "forged"}' and not entry.is_symlink()


def _link_family(t):
    """``<cache>/x`` (the family folder the cache makes) planted as a symlink to the user's folder."""
    (t / "c").mkdir()
    (t / "c" / "x").symlink_to(t / "decoy")


def _link_entry_dir(t):
    """``<cache>/x/<digest>`` (a cached_file entry folder) planted as a symlink to the user's folder."""
    (t / "c" / "x").mkdir(parents=True)
    (t / "c" / "x" / _digest()).symlink_to(t / "decoy")


def _cache_call(kind):
    from dynlcd import cache

    def call(t, calls):
        def compute():
            calls.append(1)
            return {"a": np.arange(3)} if kind == "cached_arrays" else {"a": 1}

        if kind == "cached":
            return cache.cached("x", {"n": 1}, compute, inputs=(), cache_dir=t / "c")
        if kind == "cached_arrays":
            return cache.cached_arrays("x", {"n": 1}, compute, inputs=(), cache_dir=t / "c")
        if kind == "cached_file":
            return cache.cached_file("x", {"n": 1}, lambda p: (calls.append(1), p.write_text("ours")), "notes.txt",
                                     inputs=(), cache_dir=t / "c")
        return cache.entry_dir(cache.key("x", {"n": 1}, inputs=()), t / "c")

    return call


def _cache_file(t):
    """The cache folder itself a file of the user's."""
    (t / "c").write_text("a file of the user's")


CACHE_LINK_CASES = {
    "cached_arrays: the cache folder a file": (_cache_file, "cached_arrays"),
    "cached_file: the cache folder a file": (_cache_file, "cached_file"),
    "entry_dir: the cache folder a file": (_cache_file, "entry_dir"),
    "cached: the family folder a symlink": (_link_family, "cached"),
    "cached_arrays: the family folder a symlink": (_link_family, "cached_arrays"),
    "cached_file: the family folder a symlink": (_link_family, "cached_file"),
    "cached_file: the entry folder a symlink": (_link_entry_dir, "cached_file"),
    "entry_dir: the entry folder a symlink": (_link_entry_dir, "entry_dir"),
}
COUNTS["experiment cache (experiments._base.cached)"] += len(CACHE_LINK_CASES)


@pytest.mark.parametrize("case", list(CACHE_LINK_CASES))
def test_experiment_cache_refuses_a_planted_link_or_file_before_computing(tmp_path, case):
    """A link planted where the cache makes its folders, or a file where its folder goes: refused before computing,
    naming it; the user's files unchanged."""
    decoy(tmp_path)
    plant, kind = CACHE_LINK_CASES[case]
    plant(tmp_path)
    calls: list = []
    before = snapshot(tmp_path)
    with pytest.raises(OSError) as info:
        _cache_call(kind)(tmp_path, calls)
    assert_clear(str(info.value), "symlink" if plant is not _cache_file else str(tmp_path / "c"))
    assert not calls and snapshot(tmp_path) == before


@pytest.mark.parametrize("kind", ["cached_arrays", "cached_file"])
def test_experiment_cache_never_serves_an_entry_through_a_symlink(tmp_path, kind):
    """An entry file replaced by a link to the user's file (its record forged to match): recomputed, the link
    replaced by our own file, the user's file unchanged."""
    import hashlib as _h

    from dynlcd import cache

    d = decoy(tmp_path)
    calls: list = []
    _cache_call(kind)(tmp_path, calls)  # a real entry first
    k = cache.key("x", {"n": 1}, inputs=())
    if kind == "cached_arrays":
        entry, rec = tmp_path / "c" / "x" / f"{k.digest}.npz", tmp_path / "c" / "x" / f"{k.digest}.json"
        body = {"npz_sha256": _h.sha256((d / "notes.txt").read_bytes()).hexdigest(), "arrays": {}}
    else:
        entry, rec = tmp_path / "c" / "x" / k.digest / "notes.txt", tmp_path / "c" / "x" / k.digest / ".entry.json"
        body = {"file": "notes.txt", "sha256": _h.sha256((d / "notes.txt").read_bytes()).hexdigest()}
    entry.unlink()
    entry.symlink_to(d / "notes.txt")
    rec.write_bytes(cache._json_entry(k, body))  # the record vouches for the user's file
    before = snapshot(d)
    calls.clear()
    out = _cache_call(kind)(tmp_path, calls)
    assert calls == [1], "an entry was served through a symlink"
    assert not entry.is_symlink() and snapshot(d) == before
    if kind == "cached_file":
        assert out.read_text() == "ours"


# --------------------------------------------------------------------------- issue 26: library arguments


def _alike_edit(fn):
    def build(tmp, sd):
        import torch

        p = tmp / "w.pth"
        torch.save(fn({k: v.clone() for k, v in sd.items()}), p)
        return (lambda: __import__("dynlcd.features.alike", fromlist=["x"]).load_state_dict(p, "alike-t")), "w.pth"

    return build


def _scaled_sd(sd):
    return {k: v * 1e30 if v.is_floating_point() else v for k, v in sd.items()}


def _neg_var(sd):
    k = next(k for k in sd if k.endswith("running_var"))
    sd[k] = -sd[k].abs() - 1
    return sd


def _positions_file(text, latlon):
    def build(tmp, sd):
        from dynlcd.datasets.imagefolder import read_positions

        p = tmp / "pos.txt"
        p.write_text(text)
        return (lambda: read_positions(p, latlon=latlon)), "pos.txt"

    return build


def _lib(call, name):
    return lambda tmp, sd: (call, name)


LIB_CASES = {
    "loop_pairs: unsorted times": _lib(lambda: loop_pairs(np.zeros((20, 2)), 4.0, 3, gap_unit="seconds",
                                                          times=np.arange(20.0)[::-1]), "times"),
    "loop_pairs: positions of 1e308": _lib(lambda: loop_pairs(np.r_[np.zeros((5, 2)), [[1e308, 0]]], 4.0, 2), "poses"),
    "loop_pairs: positions of -1e9 m": _lib(lambda: loop_pairs(np.r_[np.zeros((5, 2)), [[-1e9, 0]]], 4.0, 2), "poses"),
    "positions file: latitude 1000": _positions_file("1000 10\n45 10\n", True),
    "positions file: latitude -91": _positions_file("45 10\n-91 10\n", True),
    "positions file: longitude 500": _positions_file("45 500\n45 10\n", True),
    "positions file: 1e9 m": _positions_file("0 0\n1e9 0\n", False),
    "ALIKE weights scaled by 1e30": _alike_edit(_scaled_sd),
    "ALIKE weights: negative variances": _alike_edit(_neg_var),
    "NetVLAD layer of another dimension": _lib(lambda: __import__("dynlcd.netvlad", fromlist=["x"]).check_layer_for(
        __import__("dynlcd.netvlad", fromlist=["x"]).NetVLADLayer(dim=7, n_clusters=2),
        type("E", (), {"dim": 64, "name": "alike-t"})()), "7-D"),
}
COUNTS["library arguments (loop_pairs, read_positions, ALIKE, NetVLAD)"] = len(LIB_CASES)


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
@pytest.mark.parametrize("case", list(LIB_CASES))
def test_library_arguments_refused(tmp_path, alike_sd, case):
    decoy(tmp_path)
    call, name = LIB_CASES[case](tmp_path, alike_sd)
    before = snapshot(tmp_path)
    with pytest.raises((ValueError, OSError)) as info:
        call()
    assert_clear(str(info.value), name)
    assert snapshot(tmp_path) == before


def test_published_alike_weights_still_load(shared_data):
    from dynlcd.features.alike import load_state_dict

    for v in ("alike-t", "alike-s", "alike-n", "alike-l"):
        load_state_dict(shared_data / "weights" / "alike" / f"{v}.pth", v)


# --------------------------------------------------------------------------- issue 26: the owned-folder rules


def test_owned_folder_names_stay_inside(tmp_path):
    from dynlcd._io import OwnedFolder

    d = decoy(tmp_path)
    f = OwnedFolder(tmp_path / "out", "t")
    for bad in ("../x", "/etc/passwd", "", ".", "a/../../x", "a//b", "a\\b", MARKER_NAME, str(d / "notes.txt")):
        with pytest.raises(OutputFolderError):
            f.child(bad)
    f.claim(["a/b.txt"])
    f.write("a/b.txt", "ours")
    (tmp_path / "out" / "a" / "c.txt").write_text("theirs")
    with pytest.raises(OutputFolderError, match="not written by t"):
        f.remove("a/c.txt")
    with pytest.raises(OutputFolderError, match="not written by t"):
        f.claim(["a/c.txt"])
    (tmp_path / "out" / "link").symlink_to(d)
    with pytest.raises(OutputFolderError, match="symlink"):
        f.child("link/notes.txt")
    assert f.remove("a/b.txt") and (tmp_path / "out" / "a" / "c.txt").read_text() == "theirs"
    assert (d / "notes.txt").read_text() == "the user's notes"
    again = OwnedFolder(tmp_path / "out", "t")  # the marker lists what was claimed
    assert again.files == {"a/b.txt"}


def test_owned_folder_temp_names_are_fresh(tmp_path):
    from dynlcd._io import OwnedFolder, _umask

    d = decoy(tmp_path)
    f = OwnedFolder(tmp_path / "out", "t")
    f.claim(["x.txt"])
    (tmp_path / "out" / "x.txt.partial").symlink_to(d / "notes.txt")
    with f.temp("x.txt") as tmp:
        assert tmp.parent == tmp_path / "out" and tmp.name.startswith(f".x.txt.{os.getpid()}.")
        tmp.write_text("new")
        f.commit(tmp, "x.txt")
    assert (tmp_path / "out" / "x.txt").read_text() == "new" and (d / "notes.txt").read_text() == "the user's notes"
    assert (tmp_path / "out" / "x.txt").stat().st_mode & 0o777 == 0o644 & ~_umask()
    with pytest.raises(RuntimeError):
        with f.temp("x.txt") as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed half-way")
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [MARKER_NAME, "x.txt", "x.txt.partial"]


# --------------------------------------------------------------------------- issue 26: the pickle parser, fuzzed

#: Opcodes (with arguments) a random stream is made of: every kind the parser reads, and some it refuses.
_OPS = [b"(", b"]", b")", b"l", b"t", b"\x85", b"\x86", b"\x87", b"a", b"e", b"\x94", b"N", b"\x88", b"\x89",
        b"K\x01", b"K\x07", b"M\x00\x01", b"J\xff\xff\xff\x7f", b"G?\xf0\x00\x00\x00\x00\x00\x00", b"\x8c\x01a",
        b"X\x01\x00\x00\x00b", b"C\x02ab", b"q\x00", b"q\x01", b"h\x00", b"h\x01", b"h\x02", b"0", b"2", b"R", b"b",
        b"\x8a\x01\x05", b"cnumpy\nndarray\n", b"cnumpy.core.multiarray\n_reconstruct\n", b"cnumpy\ndtype\n",
        b"cos\nsystem\n", b"}", b"s", b"\x93", b"\x80\x04", b"."]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=st.lists(st.sampled_from(_OPS), max_size=120), reps=st.integers(0, 12))
def test_property_random_opcode_streams_bounded(tmp_path, ops, reps):
    """Any opcode stream: an object array or one clear line, within 1 CPU s and 50 MiB, never unpickled."""
    import time
    import tracemalloc

    p = tmp_path / "o.npy"
    np.save(p, _obj_rows([(0, [0])]), allow_pickle=True)
    body = b"".join(ops)
    body = body + (b"h\x00" * (reps * 20)) + b"."
    p.write_bytes(p.read_bytes()[:128] + b"\x80\x02" + body)
    tracemalloc.start()
    t0 = time.process_time()
    try:
        out = read_object_npy(p)
    except UnsafeNpyError as e:
        assert_clear(str(e), str(p))
    else:
        assert isinstance(out, np.ndarray) and out.dtype == object
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert time.process_time() - t0 < 1.0 and peak < 50 * 2**20
    assert not (tmp_path / "PWNED").exists()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(width=st.integers(2, 12), depth=st.integers(1, 12))
def test_property_memo_reuse_never_expands_beyond_the_file(tmp_path, width, depth):
    """Shared references: accepted while the structure is no larger than the file, refused beyond, fast either way."""
    import time

    x: list = [0]
    for _ in range(depth):
        x = [x] * width
    p = tmp_path / "m.npy"
    np.save(p, _obj_rows([(0, x)]), allow_pickle=True)
    size = p.stat().st_size
    t0 = time.process_time()
    try:
        read_object_npy(p)
        accepted = True
    except UnsafeNpyError as e:
        assert_clear(str(e), str(p))
        accepted = False
    assert time.process_time() - t0 < 1.0
    expanded = sum(width ** k for k in range(1, depth + 1)) + 1
    if expanded > size:
        assert not accepted


def test_issue26_3_real_corridor_parses_in_well_under_a_second(shared_data):
    import time

    t0 = time.process_time()
    arr = read_object_npy(shared_data / "corridor" / "ground_truth_new.npy")
    assert arr.shape == (111, 2) and time.process_time() - t0 < 1.0


def test_campaign_size():
    """At least 10 kinds of bad input per entry point (the counts are printed for the report)."""
    for name, n in COUNTS.items():
        print(f"{name}: {n} kinds")
        assert n >= 10, name
