"""An ordered folder of images, optionally with poses, timestamps and a ground-truth loop matrix.

Frames are the image files in natural order (``img2`` before ``img10``).
Ground truth can come from poses (:func:`dynlcd.groundtruth.loop_pairs`) or
from a file: a plain ``.npz`` written by :meth:`dynlcd.groundtruth.LoopTruth.save`,
or a numeric ``.npy`` / ``.npz`` boolean matrix ``(N, N)``. Object (pickled)
arrays are refused here; see :mod:`dynlcd.datasets.vprbench` for those.
"""

from __future__ import annotations

import logging
import zipfile
from pathlib import Path

import numpy as np

from dynlcd._checks import as_1d, check_int
from dynlcd.datasets.base import Frame, natural_key, poses_loop_truth
from dynlcd.datasets.formats import (
    DatasetFormatError,
    _text_lines,
    check_match_matrix,
    check_rigid,
    check_times,
    read_image,
    read_pose_rows,
)
from dynlcd.datasets.safe_npy import UnsafeNpyError, check_array_file

__all__ = ["ImageSequence", "IMAGE_SUFFIXES", "load_truth", "read_positions", "positions_to_poses"]

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp", ".tif", ".tiff")


def load_truth(path):
    """Read ground truth from a plain file (never unpickles), checking every cell.

    Parameters
    ----------
    path : path-like
        ``.npz`` from :meth:`~dynlcd.groundtruth.LoopTruth.save`, a ``scipy.sparse.save_npz``
        file, or a ``.npy``/``.npz`` holding one boolean/0-1 matrix ``(Q, R)``.

    Returns
    -------
    LoopTruth

    Raises
    ------
    DatasetFormatError
        Not one of those files; a pickled (object) array (the message says
        how to convert it); a matrix with NaN, strings or values other than
        0/1.
    """
    from dynlcd.groundtruth import LoopTruth

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: ground-truth file not found")
    try:
        if path.suffix in (".npz", ".npy"):
            check_array_file(path)  # headers vs file size, before numpy allocates anything
        if path.suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                files = set(z.files)
                if {"shape", "indptr", "indices", "convention"} <= files:
                    return LoopTruth.load(path)
                if "format" in files:  # scipy.sparse.save_npz
                    import scipy.sparse

                    m = scipy.sparse.load_npz(path).toarray()
                elif len(z.files) != 1:
                    raise DatasetFormatError(f"{path}: expected a LoopTruth file or one matrix, got arrays {z.files}")
                else:
                    m = z[z.files[0]]
        elif path.suffix == ".npy":
            m = np.load(path, allow_pickle=False)
        else:
            raise DatasetFormatError(f"{path}: expected a .npz or .npy ground-truth file")
    except DatasetFormatError:
        raise
    except UnsafeNpyError as e:
        raise DatasetFormatError(str(e)) from None
    except ValueError as e:
        if "pickle" in str(e).lower():
            raise DatasetFormatError(
                f"{path}: holds pickled objects, which this project never unpickles; a VPR-Bench "
                "[query, [refs]] file converts with `python -m dynlcd.datasets.vprbench IN.npy OUT.npz`") from None
        raise DatasetFormatError(f"{path}: not a readable ground-truth file ({e})") from None
    except (OSError, EOFError, KeyError, TypeError, zipfile.BadZipFile) as e:
        raise DatasetFormatError(f"{path}: not a readable .npy/.npz ground-truth file ({type(e).__name__}: {e})") from None
    m = check_match_matrix(m, str(path))
    return LoopTruth.from_matrix(m, {"source": f"matrix file {path.name}"})


def read_positions(path, *, latlon: bool = False):
    """Read a positions file: ``[name] x y [z]`` per line (whitespace or commas; ``#`` comments).

    Parameters
    ----------
    latlon : bool
        Columns are latitude, longitude in degrees: converted to local metres
        (equirectangular around the mean; fine over a few tens of km).

    Returns
    -------
    names : list of str or None
        First-column names, when the first column is not numeric.
    xyz : ndarray (N, 2) or (N, 3) float64
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: positions file not found")
    names, rows, line_of = [], [], []
    for ln, line in _text_lines(path):
        line = line.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        parts = line.split()
        try:
            float(parts[0])
        except ValueError:
            names.append(parts[0])
            parts = parts[1:]
        if len(parts) not in (2, 3):
            raise DatasetFormatError(f"{path}, line {ln}: expected 2 or 3 coordinates, got {len(parts)}")
        try:
            rows.append([float(v) for v in parts])
            line_of.append(ln)
        except ValueError:
            raise DatasetFormatError(f"{path}, line {ln}: not a number in {line[:60]!r}") from None
        if not np.isfinite(rows[-1]).all():
            raise DatasetFormatError(f"{path}, line {ln}: NaN or inf coordinate")
    if not rows:
        raise DatasetFormatError(f"{path}: no positions (empty file)")
    if names and len(names) != len(rows):
        raise DatasetFormatError(f"{path}: some lines have a name and some do not")
    if len({len(r) for r in rows}) > 1:
        raise DatasetFormatError(f"{path}: lines have different numbers of coordinates")
    if names and len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise DatasetFormatError(f"{path}: name {dup!r} appears twice; expected one position per frame")
    xyz = np.asarray(rows, dtype=np.float64).reshape(len(rows), -1)
    if latlon:
        for col, name, lim in ((0, "latitude", 90.0), (1, "longitude", 180.0)):
            bad = np.flatnonzero(np.abs(xyz[:, col]) > lim)
            if len(bad):
                raise DatasetFormatError(f"{path}, line {line_of[bad[0]]}: {name} {xyz[bad[0], col]:g} is outside "
                                         f"[-{lim:g}, {lim:g}] degrees (latlon=True expects latitude, longitude)")
    else:
        from dynlcd.groundtruth import MAX_POSITION_M

        bad = np.flatnonzero((np.abs(xyz) > MAX_POSITION_M).any(axis=1))
        if len(bad):
            raise DatasetFormatError(f"{path}, line {line_of[bad[0]]}: {xyz[bad[0]].tolist()} is beyond "
                                     f"{MAX_POSITION_M:g} m; expected metres (or pass latlon=True for degrees)")
    if latlon:
        lat0 = np.deg2rad(xyz[:, 0].mean())
        r_earth = 6_371_000.0
        x = np.deg2rad(xyz[:, 1] - xyz[:, 1].mean()) * r_earth * np.cos(lat0)
        y = np.deg2rad(xyz[:, 0] - xyz[:, 0].mean()) * r_earth
        xyz = np.c_[x, y, xyz[:, 2:]]
    return (names or None), xyz


def positions_to_poses(xyz) -> np.ndarray:
    """Positions ``(N, 2|3)`` → poses ``(N, 4, 4)`` with identity rotation (orientation unknown)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 2 or xyz.shape[1] not in (2, 3):
        raise ValueError(f"xyz: expected shape (N, 2) or (N, 3), got {xyz.shape}")
    poses = np.tile(np.eye(4), (len(xyz), 1, 1))
    poses[:, : xyz.shape[1], 3] = xyz
    return poses


def _first_columns(path: Path) -> int:
    for _, line in _text_lines(path):
        line = line.split("#", 1)[0].replace(",", " ").strip()
        if line:
            return len(line.split())
    return 0


def _as_poses(poses, n, what):
    if poses is None:
        return None
    if isinstance(poses, (str, Path)):
        p = Path(poses)
        if not p.is_file():
            raise FileNotFoundError(f"{p}: pose/positions file not found")
        if _first_columns(p) == 12:
            arr = read_pose_rows(p, 12)
        else:
            _, xyz = read_positions(p)
            arr = positions_to_poses(xyz)
        what = str(p)
    else:
        try:
            arr = np.asarray(poses, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("poses: expected a numeric array or a file path") from None
        if arr.ndim == 2:
            arr = positions_to_poses(arr)
        elif arr.ndim == 3 and arr.shape[1:] == (3, 4):
            arr = np.concatenate([arr, np.tile([[[0, 0, 0, 1.0]]], (len(arr), 1, 1))], axis=1)
        elif not (arr.ndim == 3 and arr.shape[1:] == (4, 4)):
            raise ValueError(f"poses: expected (N, 4, 4), (N, 3, 4) or positions (N, 2|3), got {arr.shape}")
        if not np.isfinite(arr).all():
            raise ValueError("poses: contain NaN or inf")
        for k, T in enumerate(arr):
            check_rigid(T, f"poses[{k}]")
    if len(arr) != n:
        raise DatasetFormatError(f"{what}: {len(arr)} poses for {n} images")
    return arr


class ImageSequence:
    """Images of one folder as a dataset.

    Parameters
    ----------
    folder : path-like
    names : sequence of str, optional
        File names to use, in this order (default: every image file, natural order).
    gray : bool or None
        True: ``(H, W)`` grey; False: RGB ``(H, W, 3)``; None: as stored.
    poses : array_like or path-like, optional
        ``(N, 4, 4)`` / ``(N, 3, 4)`` poses, ``(N, 2|3)`` positions, or a file
        (KITTI 12-value rows, or a positions file, see :func:`read_positions`).
    times : array_like (N,), optional
        Timestamps in seconds.
    truth : LoopTruth or path-like, optional
        Ground truth (see :func:`load_truth`).

    Attributes
    ----------
    names : list of str
    paths : list of pathlib.Path
    poses : ndarray (N, 4, 4) or None
    times : ndarray (N,) or None
    truth : LoopTruth or None
    """

    def __init__(self, folder, *, names=None, gray: bool | None = None, poses=None, times=None, truth=None):
        self.folder = Path(folder).expanduser()
        if not self.folder.is_dir():
            raise FileNotFoundError(f"{self.folder}: image folder not found")
        if names is None:
            names = sorted((p.name for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES),
                           key=natural_key)
            if not names:
                raise DatasetFormatError(f"{self.folder}: no image files ({', '.join(IMAGE_SUFFIXES)})")
        self.names = [str(n) for n in names]
        if len(set(self.names)) != len(self.names):
            dup = next(n for n in self.names if self.names.count(n) > 1)
            raise ValueError(f"names: {dup!r} appears twice; expected each image once")
        self.paths = [self.folder / n for n in self.names]
        for n, p in zip(self.names, self.paths, strict=True):
            if Path(n).name != n or not p.is_file():
                raise FileNotFoundError(f"{p}: image not found (names must be file names in {self.folder})")
        self.gray = gray
        self.poses = _as_poses(poses, len(self.names), str(self.folder))
        if times is None:
            self.times = None
        else:
            self.times = as_1d(times, "times", n=len(self.names), dtype=np.float64)
            check_times(self.times, "times")
        src = self.folder
        if truth is not None and not hasattr(truth, "has_loop"):
            src = truth
            truth = load_truth(truth)
        if truth is not None and truth.shape[0] != len(self.names):
            raise DatasetFormatError(f"{src}: ground truth has {truth.shape[0]} rows for {len(self.names)} images "
                                     f"in {self.folder}")
        self.truth = truth

    def __len__(self) -> int:
        return len(self.names)

    def __repr__(self) -> str:
        return f"ImageSequence({str(self.folder)!r}, {len(self)} images)"

    def image(self, i: int) -> np.ndarray:
        """Image ``i`` (uint8)."""
        return read_image(self.paths[self._index(i)], gray=self.gray)

    def _index(self, i) -> int:
        i = int(i)
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} out of range [0, {len(self)})")
        return i

    def __getitem__(self, i) -> Frame:
        i = self._index(i)
        f = Frame(index=i, name=Path(self.names[i]).stem, image=self.image(i))
        if self.poses is not None:
            f.pose = self.poses[i].copy()
        if self.times is not None:
            f.timestamp = float(self.times[i])
        return f

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def stack(self, indices=None, *, size=None, gray: bool | None = None) -> np.ndarray:
        """All (or the selected) images as one array.

        Parameters
        ----------
        indices : array_like of int, optional
        size : (width, height), optional
            Resize each image (area interpolation).
        gray : bool or None
            Override the dataset's ``gray`` setting.

        Returns
        -------
        ndarray, shape (N, H, W) or (N, H, W, 3), uint8
        """
        import cv2

        if size is not None:
            if len(tuple(size)) != 2:
                raise ValueError(f"size: expected (width, height), got {size!r}")
            size = tuple(check_int(v, f"size[{k}]", minimum=1, maximum=1 << 15) for k, v in enumerate(size))
        idx = range(len(self)) if indices is None else [self._index(i) for i in indices]
        g = self.gray if gray is None else gray
        out: list[np.ndarray] = []
        for i in idx:
            img = read_image(self.paths[i], gray=g)
            if size is not None:
                img = cv2.resize(img, tuple(int(s) for s in size), interpolation=cv2.INTER_AREA)
            if out and img.shape != out[0].shape:
                raise DatasetFormatError(f"{self.paths[i]}: shape {img.shape} differs from {out[0].shape}; pass size=")
            out.append(img)
        return np.stack(out) if out else np.zeros((0, 0, 0), np.uint8)

    def loop_truth(self, radius: float = 4.0, min_gap: float = 50, causal: bool = True, **kw):
        """The file ground truth if one was given, else loops from ``poses``."""
        if self.truth is not None:
            return self.truth
        if self.poses is None:
            raise ValueError(f"{self.folder}: no poses and no ground-truth file")
        return poses_loop_truth(self.poses, self.times, radius, min_gap, causal, **kw)
