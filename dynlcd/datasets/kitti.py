"""KITTI odometry (and the synthetic world, which writes the same layout).

Layout read (``root`` is the folder holding ``sequences/`` and ``poses/``)::

    sequences/NN/velodyne/000000.bin     float32 x y z reflectance
    sequences/NN/image_0/000000.png      left grey camera
    sequences/NN/image_2/000000.png      left colour camera
    sequences/NN/labels/000000.label     SemanticKITTI uint32 labels
    sequences/NN/dynamic_0/000000.png    per-pixel dynamic masks (synthetic world)
    sequences/NN/dynamic_2/000000.png
    sequences/NN/velodyne_time/000000.bin  float32 firing time of each point minus the frame time
                                         (synthetic world; ``frame.extra["point_time"]``)
    sequences/NN/calib.txt               P0..P3 (3x4) and Tr (velodyne -> camera 0)
    sequences/NN/times.txt               one timestamp (s) per frame
    poses/NN.txt                         12 values per frame: camera-0 pose, row-major 3x4

Poses are given in the camera-0 frame of the first frame (KITTI's
convention). Through ``Tr`` they convert to the LiDAR frame:
``T_lidar_i = Tr^-1 · T_cam_i · Tr`` (world = LiDAR frame of frame 0, as in
SemanticKITTI).

Frames are read lazily: ``ds[i]`` reads only frame ``i``'s files.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from dynlcd.datasets.base import Frame, poses_loop_truth
from dynlcd.datasets.formats import (
    DatasetFormatError,
    check_frame_sizes,
    check_projection,
    check_rigid,
    read_image,
    read_key_values,
    read_labels,
    read_mask,
    read_point_times,
    read_pose_rows,
    read_scan,
    read_times,
    to_homogeneous,
)

__all__ = ["KittiOdometry", "MODALITIES", "MOVING_CLASSES", "split_labels", "is_moving", "read_times",
           "read_kitti_calib", "find_kitti_root", "sequence_name"]

log = logging.getLogger(__name__)

#: Per-frame folders and their file suffixes (masks may also be ``.npy``).
MODALITIES = {
    "velodyne": (".bin",),
    "image_0": (".png",),
    "image_2": (".png",),
    "labels": (".label",),
    "dynamic_0": (".png", ".npy"),
    "dynamic_2": (".png", ".npy"),
    "velodyne_time": (".bin",),
}

#: SemanticKITTI classes of moving objects (moving-car ... moving-other-vehicle).
MOVING_CLASSES = tuple(range(252, 260))


def split_labels(labels):
    """SemanticKITTI labels → ``(semantic, instance)``, both ``(N,) uint16``."""
    lab = np.asarray(labels, dtype=np.uint32)
    return (lab & 0xFFFF).astype(np.uint16), (lab >> 16).astype(np.uint16)


def is_moving(labels) -> np.ndarray:
    """``(N,) bool``: the point's SemanticKITTI class is a moving class (252–259)."""
    sem, _ = split_labels(labels)
    return (sem >= MOVING_CLASSES[0]) & (sem <= MOVING_CLASSES[-1])


def read_kitti_calib(path) -> dict[str, np.ndarray]:
    """Read and check a KITTI odometry ``calib.txt``.

    Returns
    -------
    dict
        ``"P0"`` … ``"P3"``: ``(3, 4)`` projection matrices (those present; P0
        and Tr are required); ``"Tr"``: ``(4, 4)`` velodyne → camera-0.

    Raises
    ------
    FileNotFoundError, DatasetFormatError
        Missing or empty file, missing P0/Tr, a key given twice, a count other
        than 12, NaN/inf, a projection with a singular left 3×3, or a ``Tr``
        that is not a rigid transform (each names the file and line).
    """
    path = Path(path)
    kv = read_key_values(path, {k: 12 for k in ("P0", "P1", "P2", "P3", "Tr")}, required=("P0", "Tr"))
    out: dict[str, np.ndarray] = {k: check_projection(kv[k], f"{path} ({k})") for k in ("P0", "P1", "P2", "P3") if k in kv}
    out["Tr"] = check_rigid(to_homogeneous(kv["Tr"]), f"{path} (Tr, velodyne -> camera 0)")
    return out


def sequence_name(sequence) -> str:
    """``8`` / ``"8"`` / ``"08"`` → ``"08"``; another plain folder name passes through.

    Raises ValueError for a negative number, a bool, or a name with a path
    separator or ``..`` (a sequence is a folder under ``sequences/``).
    """
    if isinstance(sequence, bool) or not isinstance(sequence, (int, np.integer, str)):
        raise ValueError(f"sequence: expected a number like 8 or '08', got {sequence!r}")
    s = str(sequence).strip()
    if s.isascii() and s.isdigit():
        return f"{int(s):02d}"
    if not s or s in (".", "..") or "/" in s or "\\" in s or "\0" in s or s.startswith("-"):
        raise ValueError(f"sequence: expected a number like 8 or '08' or a folder name, got {sequence!r}")
    return s


def find_kitti_root(root) -> Path:
    """The folder holding ``sequences/``: ``root`` itself, ``root/dataset`` or ``root/odometry/dataset``."""
    root = Path(root).expanduser()
    for cand in (root, root / "dataset", root / "odometry" / "dataset", root / "kitti" / "odometry" / "dataset"):
        if (cand / "sequences").is_dir():
            return cand
    raise FileNotFoundError(f"{root}: no 'sequences' folder (expected KITTI odometry layout)")


class KittiOdometry:
    """One KITTI-odometry-layout sequence (real KITTI or the synthetic world).

    Parameters
    ----------
    root : path-like
        Folder with ``sequences/`` and ``poses/`` (also accepted: its parent
        ``.../odometry`` or a folder holding ``dataset/``).
    sequence : int or str
        Sequence number, e.g. ``8`` or ``"08"``.
    modalities : sequence of str, optional
        Which per-frame folders ``ds[i]`` reads (default: all present, see
        :data:`MODALITIES`). Reading only ``("velodyne",)`` is fastest.
    strict : bool
        True (default): every present folder must hold exactly one file per
        frame ``0 … N-1``; a disagreeing count is an error. False: folders
        may hold a subset (e.g. a few real scans); missing frames give None
        fields, see :meth:`available`.
    check_nan : bool
        Refuse scans containing NaN/inf points.

    Attributes
    ----------
    sequence : str
        Two-digit sequence name.
    path : pathlib.Path
        The sequence folder.
    times : ndarray (N,) float64 or None
        ``times.txt``.
    poses : ndarray (N, 4, 4) float64 or None
        Camera-0 poses from ``poses/NN.txt`` (None when the file is absent,
        e.g. KITTI test sequences 11–21).
    calib : dict or None
        ``P0``…``P3`` ``(3, 4)``, ``Tr`` ``(4, 4)``; None without ``calib.txt``.
    modalities : tuple of str
        Per-frame folders present (and selected).

    Raises
    ------
    DatasetFormatError
        Malformed calib/poses/times, counts that disagree (poses vs times,
        or a folder vs the frame count when ``strict``), unparseable file names.
    """

    def __init__(self, root, sequence, *, modalities=None, strict: bool = True, check_nan: bool = True):
        self.root = find_kitti_root(root)
        self.sequence = sequence_name(sequence)
        self.path = self.root / "sequences" / self.sequence
        if not self.path.is_dir():
            raise FileNotFoundError(f"{self.path}: sequence folder not found")
        self.strict = bool(strict)
        self.check_nan = bool(check_nan)

        tfile = self.path / "times.txt"
        self.times = read_times(tfile) if tfile.is_file() else None
        pfile = self.root / "poses" / f"{self.sequence}.txt"
        self.poses = read_pose_rows(pfile, 12) if pfile.is_file() else None
        cfile = self.path / "calib.txt"
        self.calib = read_kitti_calib(cfile) if cfile.is_file() else None
        if self.calib is None:
            log.info("%s: no calib.txt; LiDAR-frame poses unavailable", self.path)
        if self.times is not None and self.poses is not None and len(self.times) != len(self.poses):
            raise DatasetFormatError(
                f"{tfile} has {len(self.times)} frames but {pfile} has {len(self.poses)} poses")

        # per-frame folders: frame number -> file
        wanted = tuple(MODALITIES) if modalities is None else tuple(modalities)
        unknown = [m for m in wanted if m not in MODALITIES]
        if unknown:
            raise ValueError(f"modalities: unknown {unknown}; expected some of {list(MODALITIES)}")
        self._files: dict[str, dict[int, Path]] = {}
        for mod in wanted:
            d = self.path / mod
            if d.is_dir():
                self._files[mod] = self._list_folder(d, MODALITIES[mod])
        self.modalities = tuple(self._files)

        if self.times is not None:
            n, src = len(self.times), str(tfile)
        elif self.poses is not None:
            n, src = len(self.poses), str(pfile)
        elif self._files:
            n = max((max(f) + 1 if f else 0) for f in self._files.values())
            src = "the frame files"
        else:
            raise FileNotFoundError(f"{self.path}: no times.txt, no poses and no frame folders")
        self._n = int(n)
        for mod, files in self._files.items():
            if files and max(files) >= n:
                raise DatasetFormatError(
                    f"{self.path / mod}: frame {max(files):06d} is beyond the {n} frames of {src}")
            if self.strict and len(files) != n:
                raise DatasetFormatError(
                    f"{self.path / mod}: {len(files)} files but {src} has {n} frames "
                    "(pass strict=False to read a subset)")

    @staticmethod
    def _list_folder(d: Path, suffixes) -> dict[int, Path]:
        files: dict[int, Path] = {}
        for p in d.iterdir():
            if p.suffix not in suffixes:
                continue
            if not (p.stem.isascii() and p.stem.isdigit()):
                raise DatasetFormatError(f"{p}: expected a frame-number file name like 000000{p.suffix}")
            if not p.is_file():
                raise DatasetFormatError(f"{p}: expected a file, got a folder or special file")
            k = int(p.stem)
            if k in files:
                raise DatasetFormatError(f"{d}: frame {k} appears twice ({files[k].name}, {p.name})")
            files[k] = p
        return dict(sorted(files.items()))

    # -- protocol ---------------------------------------------------------
    def __len__(self) -> int:
        return self._n

    def __repr__(self) -> str:
        return f"KittiOdometry({str(self.path)!r}, frames={self._n}, modalities={list(self.modalities)})"

    def _index(self, i) -> int:
        i = int(i)
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError(f"frame {i} out of range [0, {self._n})")
        return i

    def check_files(self, frames=None) -> None:
        """Stat the per-frame files of ``frames`` (default all) and refuse empty or truncated ones.

        Frames are read lazily (a bad file fails when its frame is read); call
        this before a long job to refuse bad files up front (``dynlcd run`` does).
        """
        keep = None if frames is None else {int(f) for f in np.ravel(frames)}
        check_frame_sizes({m: {k: p for k, p in fs.items() if keep is None or k in keep}
                           for m, fs in self._files.items()})

    def available(self, modality: str) -> np.ndarray:
        """Frame numbers that have a file in ``modality``: ``(k,) int64`` (empty if the folder is absent)."""
        return np.fromiter(self._files.get(modality, {}), dtype=np.int64)

    def frame_path(self, modality: str, i: int) -> Path | None:
        """The file of frame ``i`` in ``modality``, or None."""
        return self._files.get(modality, {}).get(self._index(i))

    def _need(self, modality, i) -> Path:
        p = self.frame_path(modality, i)
        if p is None:
            raise FileNotFoundError(f"{self.path / modality}: no file for frame {self._index(i):06d}")
        return p

    def scan(self, i: int) -> np.ndarray:
        """LiDAR scan of frame ``i``: ``(N, 4) float32`` (x, y, z, reflectance)."""
        return read_scan(self._need("velodyne", i), check_nan=self.check_nan)

    def labels(self, i: int, n_points: int | None = None) -> np.ndarray:
        """SemanticKITTI labels of frame ``i``: ``(N,) uint32``; checked against ``n_points`` if given."""
        return read_labels(self._need("labels", i), n_points)

    @staticmethod
    def _point_time(path: Path, n_points: int | None) -> np.ndarray:
        return read_point_times(path, n_points)

    def point_time(self, i: int) -> np.ndarray:
        """Per-point firing time minus the frame time, ``(N,) float32`` (synthetic world's ``velodyne_time``)."""
        return self._point_time(self._need("velodyne_time", i), None)

    def image(self, i: int, cam: int = 0) -> np.ndarray:
        """Camera image ``cam`` (0: grey ``(H, W)``, 2: RGB ``(H, W, 3)``), uint8."""
        if cam not in (0, 2):
            raise ValueError(f"cam: expected 0 or 2, got {cam}")
        return read_image(self._need(f"image_{cam}", i), gray=cam == 0)

    def dynamic_mask(self, i: int, cam: int = 0) -> np.ndarray:
        """Per-pixel dynamic mask of camera ``cam``: ``(H, W) bool``."""
        return read_mask(self._need(f"dynamic_{cam}", i))

    def __getitem__(self, i) -> Frame:
        i = self._index(i)
        f = Frame(index=i, name=f"{i:06d}")
        if self.times is not None:
            f.timestamp = float(self.times[i])
        if self.poses is not None:
            f.pose = self.poses[i].copy()
        files = {m: fs.get(i) for m, fs in self._files.items()}
        if files.get("velodyne") is not None:
            f.scan = read_scan(files["velodyne"], check_nan=self.check_nan)
        if files.get("labels") is not None:
            f.labels = read_labels(files["labels"], None if f.scan is None else len(f.scan))
        point_time = files.get("velodyne_time")
        if point_time is not None:
            f.extra["point_time"] = self._point_time(point_time, None if f.scan is None else len(f.scan))
        for cam in (0, 2):
            if files.get(f"image_{cam}") is not None:
                setattr(f, f"image_{cam}", read_image(files[f"image_{cam}"], gray=cam == 0))
            if files.get(f"dynamic_{cam}") is not None:
                m = read_mask(files[f"dynamic_{cam}"])
                img = getattr(f, f"image_{cam}")
                if img is not None and m.shape != img.shape[:2]:
                    raise DatasetFormatError(
                        f"{files[f'dynamic_{cam}']}: mask shape {m.shape} differs from image_{cam} {img.shape[:2]}")
                setattr(f, f"dynamic_{cam}", m)
        return f

    def __iter__(self):
        for i in range(self._n):
            yield self[i]

    # -- poses ------------------------------------------------------------
    @property
    def poses_lidar(self) -> np.ndarray | None:
        """LiDAR-frame poses ``Tr^-1 · T_cam · Tr``: ``(N, 4, 4)`` float64 (None without poses)."""
        if self.poses is None:
            return None
        if self.calib is None:
            raise FileNotFoundError(f"{self.path / 'calib.txt'}: needed for LiDAR-frame poses (Tr)")
        tr = self.calib["Tr"]
        return np.linalg.inv(tr) @ self.poses @ tr

    def loop_truth(self, radius: float = 4.0, min_gap: float = 50, causal: bool = True, **kw):
        """Ground-truth loops of this sequence (:func:`dynlcd.groundtruth.loop_pairs` on ``poses``).

        ``gap_unit="seconds"`` uses ``times`` automatically.
        """
        if self.poses is None:
            raise FileNotFoundError(f"{self.root / 'poses' / (self.sequence + '.txt')}: no poses for this sequence")
        truth = poses_loop_truth(self.poses, self.times, radius, min_gap, causal, **kw)
        truth.convention["dataset"] = f"kitti/{self.sequence}"
        return truth
