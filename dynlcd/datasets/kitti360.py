"""KITTI-360 (Liao et al., 2022): raw Velodyne scans, rectified perspective images, poses.

Layout read (``root`` is the KITTI-360 folder; ``<drive>`` is e.g.
``2013_05_28_drive_0000_sync``)::

    data_3d_raw/<drive>/velodyne_points/data/0000000000.bin   float32 x y z reflectance
    data_3d_raw/<drive>/velodyne_points/timestamps.txt        one date-time per raw frame
    data_2d_raw/<drive>/image_00/data_rect/0000000000.png      rectified left perspective
    data_2d_raw/<drive>/image_01/data_rect/0000000000.png      rectified right perspective
    data_poses/<drive>/poses.txt           frame + 12 values: IMU/GPS ("pose") -> world, 3x4
    data_poses/<drive>/cam0_to_world.txt   frame + 16 values: rectified camera 0 -> world, 4x4
    calibration/calib_cam_to_pose.txt      image_00..03: 12 values, camera -> pose (IMU)
    calibration/calib_cam_to_velo.txt      12 values, camera 0 -> velodyne
    calibration/perspective.txt            P_rect_00, R_rect_00, ... (intrinsics)

**Frame numbers.** Raw sensor frames are numbered ``0 … N_raw-1`` (file
names). The pose files list only *some* frames (each line starts with its raw
frame number; frames where the car is still or the localisation failed are
missing), so the posed frames have gaps. By default the dataset indexes the
posed frames only: ``ds[i]`` is raw frame ``ds.frame_ids[i]``, and
``ds.poses[i]`` its pose. :meth:`Kitti360.index_of` maps raw frame numbers
back (−1 for unposed frames). ``frames="all"`` indexes every raw frame
instead (``poses`` is then None; per-frame poses are None where unposed).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from dynlcd.datasets.base import Frame, poses_loop_truth
from dynlcd.datasets.formats import (
    DatasetFormatError,
    _text_lines,
    check_frame_sizes,
    check_projection,
    check_rigid,
    nonempty_text_file,
    read_image,
    read_key_values,
    read_pose_rows,
    read_scan,
    to_homogeneous,
)

__all__ = ["Kitti360", "drive_name", "read_kitti360_timestamps", "read_kitti360_calib"]

log = logging.getLogger(__name__)

#: Largest raw frame number accepted (KITTI-360 drives have under 20,000 frames).
MAX_FRAMES = 10_000_000


def drive_name(drive) -> str:
    """``0`` or ``"0000"`` → ``"2013_05_28_drive_0000_sync"``; full names pass through."""
    if isinstance(drive, bool) or not isinstance(drive, (int, np.integer, str)):
        raise ValueError(f"drive: expected a number like 0 or a drive name, got {drive!r}")
    s = str(drive).strip()
    if s.isascii() and s.isdigit():
        return f"2013_05_28_drive_{int(s):04d}_sync"
    if not s or s in (".", "..") or "/" in s or "\\" in s or "\0" in s or s.startswith("-"):
        raise ValueError(f"drive: expected a number like 0 or a folder name like 2013_05_28_drive_0000_sync, got {drive!r}")
    return s


def read_kitti360_timestamps(path) -> np.ndarray:
    """``timestamps.txt`` (``YYYY-MM-DD HH:MM:SS.fffffffff`` per line) → seconds since the first, float64."""
    path = nonempty_text_file(path, "timestamps file")
    stamps, lines = [], []
    for ln, line in _text_lines(path):
        s = line.strip()
        if not s:
            continue
        try:
            stamps.append(np.datetime64(s.replace(" ", "T"), "ns"))
        except ValueError:
            raise DatasetFormatError(f"{path}, line {ln}: {s[:40]!r} is not a date-time") from None
        if np.isnat(stamps[-1]):
            raise DatasetFormatError(f"{path}, line {ln}: {s[:40]!r} is not a date-time")
        lines.append(ln)
    if not stamps:
        raise DatasetFormatError(f"{path}: no timestamps; expected one date-time per raw frame")
    t = np.array(stamps, dtype="datetime64[ns]")
    sec = (t - t[0]).astype(np.int64) / 1e9
    worse = np.flatnonzero(np.diff(t) <= np.timedelta64(0, "ns"))
    if len(worse):
        i = int(worse[0]) + 1
        what = "repeats" if t[i] == t[i - 1] else "is earlier than"
        raise DatasetFormatError(f"{path}, line {lines[i]}: timestamp {what} the one on line {lines[i - 1]}; "
                                 "expected sorted, unique times")
    return sec


def read_kitti360_calib(calib_dir) -> dict[str, np.ndarray]:
    """Read the calibration files that exist in ``calib_dir``.

    Returns
    -------
    dict
        ``"cam_to_pose"``: dict camera name → ``(4, 4)``; ``"cam0_to_velo"``:
        ``(4, 4)``; ``"P_rect_00"``, ``"P_rect_01"``: ``(3, 4)``;
        ``"R_rect_00"``, ``"R_rect_01"``: ``(3, 3)`` — each only if its file exists.
    """
    calib_dir = Path(calib_dir)
    out: dict = {}
    f = calib_dir / "calib_cam_to_pose.txt"
    if f.is_file():
        kv = read_key_values(f, {f"image_0{k}": 12 for k in range(4)}, required=("image_00",))
        out["cam_to_pose"] = {k: check_rigid(to_homogeneous(v), f"{f} ({k})")
                              for k, v in kv.items() if k.startswith("image_")}
    f = calib_dir / "calib_cam_to_velo.txt"
    if f.is_file():
        vals = [v for _, line in _text_lines(nonempty_text_file(f, "calibration file")) for v in line.split()]
        if len(vals) != 12:
            raise DatasetFormatError(f"{f}: expected 12 values (3x4 camera 0 -> velodyne), got {len(vals)}")
        try:
            T = to_homogeneous(np.array(vals, dtype=np.float64))
        except ValueError:
            raise DatasetFormatError(f"{f}: not all values are numbers") from None
        out["cam0_to_velo"] = check_rigid(T, f"{f} (camera 0 -> velodyne)")
    f = calib_dir / "perspective.txt"
    if f.is_file():
        kv = read_key_values(f, {"P_rect_00": 12, "P_rect_01": 12, "R_rect_00": 9, "R_rect_01": 9})
        for k in ("P_rect_00", "P_rect_01"):
            if k in kv:
                out[k] = check_projection(kv[k], f"{f} ({k})")
        for k in ("R_rect_00", "R_rect_01"):
            if k in kv:
                T = np.eye(4)
                T[:3, :3] = kv[k].reshape(3, 3)
                out[k] = check_rigid(T, f"{f} ({k})")[:3, :3]
    return out


class Kitti360:
    """One KITTI-360 drive.

    Parameters
    ----------
    root : path-like
        The KITTI-360 folder (holding ``data_3d_raw``, ``data_poses``, ...).
    drive : int or str
        Drive number (``0`` → ``2013_05_28_drive_0000_sync``) or full name.
    frames : {"posed", "all"}
        Index the frames that have a pose (default) or every raw frame.
    modalities : sequence of str, optional
        Subset of ``("velodyne", "image_00", "image_01")`` that ``ds[i]`` reads.
    check_nan : bool
        Refuse scans with NaN/inf points.

    Attributes
    ----------
    frame_ids : ndarray (N,) int64
        Raw frame number of each dataset index.
    poses : ndarray (N, 4, 4) float64 or None
        With ``frames="posed"``: rectified camera-0 → world from
        ``cam0_to_world.txt`` if present, else IMU → world from ``poses.txt``;
        ``pose_frame`` says which. None with ``frames="all"``.
    poses_imu, poses_cam0 : ndarray (N, 4, 4) or None
        Each pose file on its own (posed frames).
    times : ndarray (N,) float64 or None
        Seconds since the drive's first raw frame (Velodyne timestamps).
    calib : dict
        See :func:`read_kitti360_calib`.

    Raises
    ------
    DatasetFormatError
        Malformed pose/calibration files, pose files that list different
        frames, posed frames without a raw file, unparseable file names.
    """

    FOLDERS = {
        "velodyne": ("data_3d_raw", "velodyne_points/data", ".bin"),
        "image_00": ("data_2d_raw", "image_00/data_rect", ".png"),
        "image_01": ("data_2d_raw", "image_01/data_rect", ".png"),
    }

    def __init__(self, root, drive, *, frames: str = "posed", modalities=None, check_nan: bool = True):
        if frames not in ("posed", "all"):
            raise ValueError(f"frames: expected 'posed' or 'all', got {frames!r}")
        self.root = Path(root).expanduser()
        if not self.root.is_dir():
            raise FileNotFoundError(f"{self.root}: KITTI-360 root not found")
        self.drive = drive_name(drive)
        self.check_nan = bool(check_nan)
        self.calib = read_kitti360_calib(self.root / "calibration")

        wanted = tuple(self.FOLDERS) if modalities is None else tuple(modalities)
        unknown = [m for m in wanted if m not in self.FOLDERS]
        if unknown:
            raise ValueError(f"modalities: unknown {unknown}; expected some of {list(self.FOLDERS)}")
        self._files: dict[str, dict[int, Path]] = {}
        for mod in wanted:
            top, sub, suffix = self.FOLDERS[mod]
            d = self.root / top / self.drive / sub
            if d.is_dir():
                self._files[mod] = self._list(d, suffix)
        self.modalities = tuple(self._files)

        # raw frames and their timestamps
        tfile = self.root / "data_3d_raw" / self.drive / "velodyne_points" / "timestamps.txt"
        raw_times = read_kitti360_timestamps(tfile) if tfile.is_file() else None
        n_raw = max([len(raw_times)] if raw_times is not None else [0])
        for files in self._files.values():
            if files:
                n_raw = max(n_raw, max(files) + 1)

        # pose files (frame numbers with gaps)
        pdir = self.root / "data_poses" / self.drive
        imu = cam0 = None
        idx_imu = idx_cam0 = None
        if (pdir / "poses.txt").is_file():
            imu, idx_imu = read_pose_rows(pdir / "poses.txt", 12, first_is_index=True)
        if (pdir / "cam0_to_world.txt").is_file():
            cam0, idx_cam0 = read_pose_rows(pdir / "cam0_to_world.txt", 16, first_is_index=True)
        if idx_imu is not None and idx_cam0 is not None and not np.array_equal(idx_imu, idx_cam0):
            raise DatasetFormatError(
                f"{pdir / 'poses.txt'} lists {len(idx_imu)} frames, {pdir / 'cam0_to_world.txt'} "
                f"{len(idx_cam0)}; they must list the same frames")
        posed = idx_imu if idx_imu is not None else idx_cam0
        if posed is not None and len(posed):
            if posed.min() < 0:
                raise DatasetFormatError(f"{pdir}: negative frame number in the pose files")
            if posed.max() >= MAX_FRAMES:
                raise DatasetFormatError(
                    f"{pdir}: posed frame number {posed.max()} is implausible (>= {MAX_FRAMES}); expected raw frame numbers")
            if n_raw and posed.max() >= n_raw:
                raise DatasetFormatError(
                    f"{pdir}: posed frame {posed.max()} is beyond the {n_raw} raw frames of {self.drive}")
            n_raw = max(n_raw, int(posed.max()) + 1)
        self.n_raw = int(n_raw)
        self.posed_frames = posed

        self.frames = frames
        if frames == "posed":
            if posed is None:
                raise FileNotFoundError(f"{pdir}: no poses.txt or cam0_to_world.txt (use frames='all')")
            self.frame_ids = posed.copy()
            self.poses_imu, self.poses_cam0 = imu, cam0
            self.poses = cam0 if cam0 is not None else imu
            self.pose_frame: str | None = "cam0_rect_to_world" if cam0 is not None else "imu_to_world"
        else:
            self.frame_ids = np.arange(self.n_raw, dtype=np.int64)
            self.poses = self.poses_imu = self.poses_cam0 = None
            self.pose_frame = None
        self._posed_imu, self._posed_cam0 = imu, cam0
        self.times = None if raw_times is None else raw_times[self.frame_ids[self.frame_ids < len(raw_times)]]
        if raw_times is not None and self.times is not None and len(self.times) != len(self.frame_ids):
            raise DatasetFormatError(f"{tfile}: {len(raw_times)} timestamps do not cover the {self.n_raw} raw frames")
        self._row = np.full(self.n_raw, -1, dtype=np.int64)
        if posed is not None:
            self._row[posed] = np.arange(len(posed))
        self._index_of = np.full(self.n_raw, -1, dtype=np.int64)
        self._index_of[self.frame_ids] = np.arange(len(self.frame_ids))

    @staticmethod
    def _list(d: Path, suffix: str) -> dict[int, Path]:
        files: dict[int, Path] = {}
        for p in d.iterdir():
            if p.suffix != suffix:
                continue
            if not (p.stem.isascii() and p.stem.isdigit()):
                raise DatasetFormatError(f"{p}: expected a 10-digit frame-number file name")
            if not p.is_file():
                raise DatasetFormatError(f"{p}: expected a file, got a folder or special file")
            k = int(p.stem)
            if k >= MAX_FRAMES:
                raise DatasetFormatError(f"{p}: frame number {k} is implausible (>= {MAX_FRAMES})")
            if k in files:
                raise DatasetFormatError(f"{d}: frame {k} appears twice ({files[k].name}, {p.name}); "
                                         "expected one file per frame number")
            files[k] = p
        return dict(sorted(files.items()))

    def __len__(self) -> int:
        return len(self.frame_ids)

    def __repr__(self) -> str:
        return (f"Kitti360({str(self.root)!r}, {self.drive!r}, frames={self.frames!r}: {len(self)} of "
                f"{self.n_raw} raw frames, modalities={list(self.modalities)})")

    def index_of(self, frame_id) -> np.ndarray | int:
        """Dataset index of raw frame number(s) ``frame_id`` (−1 when not indexed, e.g. unposed)."""
        f = np.asarray(frame_id, dtype=np.int64)
        out = np.full(f.shape, -1, dtype=np.int64)
        ok = (f >= 0) & (f < self.n_raw)
        out[ok] = self._index_of[f[ok]]
        return int(out) if out.ndim == 0 else out

    def check_files(self, frames=None) -> None:
        """Stat the files of raw frames ``frames`` (default all); refuse empty or truncated ones up front."""
        keep = None if frames is None else {int(f) for f in np.ravel(frames)}
        check_frame_sizes({m: {k: p for k, p in fs.items() if keep is None or k in keep}
                           for m, fs in self._files.items()})

    def available(self, modality: str) -> np.ndarray:
        """Raw frame numbers with a file in ``modality``."""
        return np.fromiter(self._files.get(modality, {}), dtype=np.int64)

    @property
    def poses_lidar(self) -> np.ndarray | None:
        """Velodyne → world per posed frame: ``poses_imu · cam_to_pose[image_00] · cam0_to_velo^-1``."""
        if self.frames != "posed" or self._posed_imu is None:
            return None
        if "cam_to_pose" not in self.calib or "cam0_to_velo" not in self.calib:
            raise FileNotFoundError(
                f"{self.root / 'calibration'}: calib_cam_to_pose.txt and calib_cam_to_velo.txt are needed")
        t = self.calib["cam_to_pose"]["image_00"] @ np.linalg.inv(self.calib["cam0_to_velo"])
        return self._posed_imu @ t

    def __getitem__(self, i) -> Frame:
        i = int(i)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} out of range [0, {len(self)})")
        fid = int(self.frame_ids[i])
        f = Frame(index=i, frame_id=fid, name=f"{fid:010d}")
        if self.times is not None:
            f.timestamp = float(self.times[i])
        row = self._row[fid]
        if row >= 0:
            src = self._posed_cam0 if self._posed_cam0 is not None else self._posed_imu
            assert src is not None  # a posed row implies a pose file
            f.pose = src[row].copy()
        p = self._files.get("velodyne", {}).get(fid)
        if p is not None:
            f.scan = read_scan(p, check_nan=self.check_nan)
        p = self._files.get("image_00", {}).get(fid)
        if p is not None:
            f.image_0 = read_image(p, gray=None)
        p = self._files.get("image_01", {}).get(fid)
        if p is not None:
            f.extra["image_1"] = read_image(p, gray=None)
        return f

    def loop_truth(self, radius: float = 4.0, min_gap: float = 50, causal: bool = True, **kw):
        """Ground-truth loops over the posed frames.

        The frame gap counts *raw* frame numbers (``frame_ids``), so a gap of
        50 means 50 sensor frames even across the pose files' gaps;
        ``gap_unit="seconds"`` uses the Velodyne timestamps.
        """
        if self.poses is None:
            raise ValueError("loop_truth needs frames='posed'")
        if kw.get("gap_unit", "frames") == "frames":
            kw.setdefault("frame_ids", self.frame_ids)
        truth = poses_loop_truth(self.poses, self.times, radius, min_gap, causal, **kw)
        truth.convention["dataset"] = f"kitti360/{self.drive}"
        return truth
