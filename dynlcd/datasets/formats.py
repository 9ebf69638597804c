"""One validation layer per file format, used by every loader.

Each reader checks the whole file before returning and raises
:class:`DatasetFormatError` with one line naming the file (and the line or
row, where there is one) and what was expected::

    .../velodyne/000007.bin: corrupted scan, 1000 bytes is not a multiple of 16 (4 float32 per point)
    .../calib.txt, line 6: Tr appears twice (first on line 5)
    .../poses/00.txt, line 12: rotation is not orthonormal (|R^T R - I| = 0.31 > 0.001)

Formats: LiDAR scans (:func:`read_scan`), per-point labels and times
(:func:`read_labels`, :func:`read_point_times`), key-value calibration files
(:func:`read_key_values`, :func:`check_rigid`, :func:`check_projection`),
pose rows (:func:`read_pose_rows`), timestamps (:func:`read_times`,
:func:`check_times`), masks (:func:`read_mask`), images (:func:`read_image`)
and ground-truth match matrices (:func:`check_match_matrix`).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

__all__ = [
    "DatasetFormatError",
    "MAX_ABS_COORD",
    "RIGID_TOL",
    "read_scan",
    "read_labels",
    "read_point_times",
    "read_image",
    "read_mask",
    "read_pose_rows",
    "read_times",
    "check_times",
    "read_key_values",
    "check_rigid",
    "check_projection",
    "check_match_matrix",
    "to_homogeneous",
    "nonempty_text_file",
    "check_frame_sizes",
]

log = logging.getLogger(__name__)

#: Largest plausible LiDAR coordinate in metres; beyond it a scan is misread (e.g. float64 as float32).
MAX_ABS_COORD = 1e4
#: Tolerance on ``|R^T R - I|`` and ``|det R - 1|`` of a rigid transform (KITTI files are within 3e-7).
RIGID_TOL = 1e-3


class DatasetFormatError(ValueError):
    """A dataset file is missing, malformed or inconsistent with another file."""


def _need_file(path: Path, what: str) -> Path:
    if not path.exists():
        raise FileNotFoundError(f"{path}: {what} not found")
    if not path.is_file():
        raise DatasetFormatError(f"{path}: expected a {what} file, got a folder or special file")
    return path


def nonempty_text_file(path, what: str) -> Path:
    """``path`` as a Path, refusing a missing, non-regular or empty file."""
    path = _need_file(Path(path), what)
    if path.stat().st_size == 0:
        raise DatasetFormatError(f"{path}: empty {what} (0 bytes)")
    return path


def _text_lines(path: Path):
    """``(line number, text)`` of a UTF-8 text file, refusing binary content with the file named."""
    try:
        with open(path, encoding="utf-8") as f:
            yield from enumerate(f, 1)
    except UnicodeDecodeError as exc:
        raise DatasetFormatError(f"{path}: not a UTF-8 text file (byte {exc.start} of a line is {exc.object[exc.start]:#x})") from None


# --------------------------------------------------------------------------- LiDAR


def read_scan(path, *, check_nan: bool = True) -> np.ndarray:
    """Read a KITTI ``.bin`` scan: float32 x, y, z, reflectance.

    Parameters
    ----------
    path : path-like
    check_nan : bool
        Refuse scans with NaN or inf values (and coordinates beyond
        ``MAX_ABS_COORD``, the sign of a misread file).

    Returns
    -------
    ndarray, shape (N, 4), float32
        ``N >= 1``.

    Raises
    ------
    DatasetFormatError
        Empty file, byte size not a multiple of 16 (4 float32 per point),
        NaN/inf points, implausible coordinates, or a file that looks like
        float64 values.
    FileNotFoundError
        The file does not exist.
    """
    path = _need_file(Path(path), "LiDAR scan")
    size = path.stat().st_size
    if size == 0:
        raise DatasetFormatError(f"{path}: empty scan (0 bytes); expected float32 x y z reflectance, 16 bytes per point")
    if size % 16:
        raise DatasetFormatError(
            f"{path}: corrupted scan, {size} bytes is not a multiple of 16 (4 float32 per point)")
    raw = np.fromfile(path, dtype=np.float32)
    pts = raw.reshape(-1, 4)
    if not check_nan:
        return pts
    # fast screen: min and max over all values (NaN propagates); exact tests only when it fails
    lo, hi = float(raw.min()), float(raw.max())
    if not (np.isfinite(lo) and np.isfinite(hi)):
        bad = ~np.isfinite(pts).all(axis=1)
        raise DatasetFormatError(
            f"{path}: {int(bad.sum())} of {len(pts)} points contain NaN or inf{_float64_hint(path, size)}")
    far = max(-lo, hi)
    if far > MAX_ABS_COORD:
        far = float(np.abs(pts[:, :3]).max())  # reflectance may be large; only x, y, z are bounded
    if far > MAX_ABS_COORD:
        raise DatasetFormatError(
            f"{path}: a coordinate of {far:.3g} m is beyond {MAX_ABS_COORD:g} m; expected float32 x y z "
            f"reflectance in metres{_float64_hint(path, size)}")
    if len(pts) >= 2 and not pts[:2, 0].any() and not pts[:, 0].any() and not pts[:, 2].any() and pts[:, 1].any():
        raise DatasetFormatError(
            f"{path}: every x and z is exactly 0, the pattern of float64 values read as float32{_float64_hint(path, size, force=True)}")
    return pts


def _float64_hint(path: Path, size: int, force: bool = False) -> str:
    """A conversion hint when the bytes read as float64 are a plausible scan."""
    if size % 32:
        return ""
    v = np.fromfile(path, dtype=np.float64)
    if force or (np.isfinite(v).all() and np.abs(v).max(initial=0.0) <= MAX_ABS_COORD):
        return ("; the file looks like float64 values: convert it with "
                "np.fromfile(path, np.float64).astype(np.float32).tofile(path)")
    return ""


def read_labels(path, n_points: int | None = None) -> np.ndarray:
    """Read a SemanticKITTI ``.label`` file: one uint32 per point.

    Raises
    ------
    DatasetFormatError
        Empty file, size not a multiple of 4 bytes, or a point count
        different from ``n_points``.
    """
    path = _need_file(Path(path), "label file")
    size = path.stat().st_size
    if size == 0:
        raise DatasetFormatError(f"{path}: empty label file (0 bytes); expected one uint32 per point")
    if size % 4:
        raise DatasetFormatError(f"{path}: {size} bytes is not a multiple of 4 (one uint32 per point)")
    if n_points is not None and size // 4 != n_points:
        raise DatasetFormatError(f"{path}: {size // 4} labels but the scan has {n_points} points")
    return np.fromfile(path, dtype=np.uint32)


def read_point_times(path, n_points: int | None = None) -> np.ndarray:
    """Read per-point firing times (float32 seconds, synthetic world's ``velodyne_time``)."""
    path = _need_file(Path(path), "point-time file")
    size = path.stat().st_size
    if size % 4:
        raise DatasetFormatError(f"{path}: {size} bytes is not a multiple of 4 (one float32 per point)")
    if n_points is not None and size // 4 != n_points:
        raise DatasetFormatError(f"{path}: {size // 4} point times but the scan has {n_points} points")
    t = np.fromfile(path, dtype=np.float32)
    if not np.isfinite(t).all():
        raise DatasetFormatError(f"{path}: point times contain NaN or inf")
    return t


#: Byte size a per-frame file must be a multiple of, by modality (0: only non-empty).
FRAME_UNITS = {"velodyne": 16, "labels": 4, "velodyne_time": 4}


def check_frame_sizes(files: dict[str, dict[int, Path]]) -> None:
    """Stat every per-frame file up front (cheap): empty files, sizes that are not whole
    points, and label / point-time counts that differ from their scan are refused before
    any frame is read."""
    sizes = {mod: {k: p.stat().st_size for k, p in fs.items()} for mod, fs in files.items()}
    for mod, fs in sizes.items():
        unit = FRAME_UNITS.get(mod, 1)
        for k, size in fs.items():
            p = files[mod][k]
            if size == 0:
                raise DatasetFormatError(f"{p}: empty file (0 bytes)")
            if size % unit:
                what = "4 float32 per point" if mod == "velodyne" else "one 4-byte value per point"
                raise DatasetFormatError(f"{p}: {size} bytes is not a multiple of {unit} ({what})")
    scans = sizes.get("velodyne", {})
    for mod in ("labels", "velodyne_time"):
        for k, size in sizes.get(mod, {}).items():
            if k in scans and size // 4 != scans[k] // 16:
                what = "labels" if mod == "labels" else "point times"
                raise DatasetFormatError(f"{files[mod][k]}: {size // 4} {what} but the scan has {scans[k] // 16} "
                                         f"points ({files['velodyne'][k]})")


# --------------------------------------------------------------------------- images


def read_image(path, *, gray: bool | None = None) -> np.ndarray:
    """Read an image file (any file name: bytes read in Python, decoded by OpenCV).

    Parameters
    ----------
    gray : bool or None
        True: ``(H, W) uint8``; False: ``(H, W, 3) uint8`` RGB; None: as stored
        (grey files stay ``(H, W)``, colour files become RGB).

    Raises
    ------
    FileNotFoundError, DatasetFormatError
        Missing, empty or undecodable file.
    """
    import cv2

    from dynlcd._io import read_image_file

    path = _need_file(Path(path), "image")
    flag = cv2.IMREAD_GRAYSCALE if gray else (cv2.IMREAD_COLOR if gray is False else cv2.IMREAD_UNCHANGED)
    img = read_image_file(path, flag)
    if img is None or img.size == 0:
        raise DatasetFormatError(f"{path}: not a decodable image ({path.stat().st_size} bytes)")
    if img.dtype != np.uint8:
        img = img.astype(np.float32)
        img = np.clip(img / max(float(np.nanmax(img)), 1.0) * 255.0, 0, 255).astype(np.uint8)
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = img[:, :, :3]
        elif img.shape[2] == 1:
            img = img[:, :, 0]
        if img.ndim == 3:
            img = np.ascontiguousarray(img[:, :, ::-1])  # BGR -> RGB
    return img


def read_mask(path) -> np.ndarray:
    """Read a per-pixel mask (``.png``: nonzero = True; ``.npy``: bool/0-1 array, no pickle)."""
    path = _need_file(Path(path), "mask")
    if path.suffix == ".npy":
        from dynlcd.datasets.safe_npy import UnsafeNpyError, check_array_file

        try:
            check_array_file(path)
            m = np.load(path, allow_pickle=False)
        except UnsafeNpyError as exc:
            raise DatasetFormatError(str(exc)) from None
        except ValueError as exc:
            raise DatasetFormatError(f"{path}: not a plain numeric .npy mask ({exc})") from None
        except (OSError, EOFError) as exc:
            raise DatasetFormatError(f"{path}: unreadable .npy mask ({exc})") from None
        if m.dtype.kind not in "biuf":
            raise DatasetFormatError(f"{path}: mask dtype {m.dtype} is not boolean or numeric")
        if m.dtype.kind == "f" and not np.isfinite(m).all():
            raise DatasetFormatError(f"{path}: mask contains NaN or inf")
    else:
        m = read_image(path, gray=True)
    if m.ndim != 2:
        raise DatasetFormatError(f"{path}: expected a 2-D mask, got shape {m.shape}")
    return m != 0


# --------------------------------------------------------------------------- poses, calibration, times


def check_rigid(T, where: str, *, tol: float = RIGID_TOL) -> np.ndarray:
    """Refuse a 4×4 (or 3×4) transform that is not finite and rigid (rotation + translation).

    :func:`dynlcd._checks.check_rigid` raising :class:`DatasetFormatError`.
    Returns the ``(4, 4)`` float64 matrix; ``where`` names the file and line.
    """
    from dynlcd._checks import check_rigid as _check_rigid

    return _check_rigid(T, where, tol=tol, error=DatasetFormatError)


def _non_rigid(T: np.ndarray, tol: float = RIGID_TOL) -> np.ndarray:
    """Indices of the ``(N, 4, 4)`` transforms :func:`check_rigid` would refuse (vectorised screen)."""
    R = T[:, :3, :3]
    err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    last = np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
    det = np.linalg.det(R)
    return np.flatnonzero((err > tol) | (last > tol) | (det < 0))


def check_projection(P, where: str) -> np.ndarray:
    """Refuse a projection matrix that is not 12 finite values; returns it as ``(3, 4)``."""
    P = np.asarray(P, dtype=np.float64)
    if P.size != 12:
        raise DatasetFormatError(f"{where}: expected 12 values (3x4 projection), got {P.size}")
    P = P.reshape(3, 4)
    if not np.isfinite(P).all():
        raise DatasetFormatError(f"{where}: projection contains NaN or inf")
    return P


def to_homogeneous(values) -> np.ndarray:
    """12 values (row-major 3×4) or 16 values (4×4) → ``(4, 4)`` float64."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 12:
        return np.vstack([v.reshape(3, 4), [0.0, 0.0, 0.0, 1.0]])
    if v.size == 16:
        return v.reshape(4, 4)
    raise ValueError(f"values: expected 12 or 16 numbers, got {v.size}")


def _floats(parts, where: str) -> np.ndarray:
    try:
        v = np.array(parts, dtype=np.float64)
    except ValueError:
        bad = next((p for p in parts if not _is_float(p)), parts[0])
        raise DatasetFormatError(f"{where}: {bad[:30]!r} is not a number") from None
    if not np.isfinite(v).all():
        raise DatasetFormatError(f"{where}: NaN or inf value")
    return v


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def read_pose_rows(path, n_values: int | tuple[int, ...], *, first_is_index: bool = False, rigid: bool = True,
                   allow_empty: bool = False):
    """Read a text file of poses, one per line, checking every line.

    Parameters
    ----------
    path : path-like
    n_values : int or tuple of int
        Accepted numbers of matrix values per line (12 for 3×4, 16 for 4×4).
    first_is_index : bool
        The first column is an integer frame number (KITTI-360 ``data_poses``);
        frame numbers must be unique and strictly increasing.
    rigid : bool
        Every pose must be a rigid transform (:func:`check_rigid`).
    allow_empty : bool
        Accept a file without poses (default: refuse it).

    Returns
    -------
    poses : ndarray, shape (N, 4, 4), float64
    index : ndarray, shape (N,), int64 (only when ``first_is_index``)

    Raises
    ------
    DatasetFormatError
        Wrong number of columns, a non-number, NaN/inf, a non-rigid pose, an
        empty file or repeated/decreasing frame numbers (each names the line).
    """
    path = _need_file(Path(path), "pose file")
    accepted = (n_values,) if isinstance(n_values, int) else tuple(n_values)
    rows: list[list[str]] = []
    lines: list[int] = []
    idx: list[int] = []
    prev_line = None
    for ln, line in _text_lines(path):
        parts = line.split()
        if not parts:
            continue
        where = f"{path}, line {ln}"
        if first_is_index:
            head, parts = parts[0], parts[1:]
            try:
                k = int(head)
            except ValueError:
                raise DatasetFormatError(f"{where}: frame number {head!r} is not an integer") from None
            if k < 0:
                raise DatasetFormatError(f"{where}: frame number {k} is negative")
            if idx and k <= idx[-1]:
                what = "repeats" if k == idx[-1] else "is smaller than"
                raise DatasetFormatError(f"{where}: frame number {k} {what} frame {idx[-1]} on line {prev_line}; "
                                         "expected strictly increasing frame numbers")
            idx.append(k)
            prev_line = ln
        if len(parts) not in accepted:
            want = " or ".join(str(a) for a in accepted)
            raise DatasetFormatError(
                f"{where}: expected {want} pose values{' after the frame number' if first_is_index else ''}, "
                f"got {len(parts)}")
        rows.append(parts)
        lines.append(ln)
    if not rows and not allow_empty:
        raise DatasetFormatError(f"{path}: no poses (empty file); expected one pose per line")
    poses = np.zeros((len(rows), 4, 4))
    for n in set(len(r) for r in rows):  # parse all lines of one width at once; a bad one is found after
        sel = [i for i, r in enumerate(rows) if len(r) == n]
        try:
            vals = np.array([rows[i] for i in sel], dtype=np.float64)
        except ValueError:
            vals = np.stack([_floats(rows[i], f"{path}, line {lines[i]}") for i in sel])
        if not np.isfinite(vals).all():
            i = sel[int(np.flatnonzero(~np.isfinite(vals).all(axis=1))[0])]
            raise DatasetFormatError(f"{path}, line {lines[i]}: NaN or inf value")
        if n == 12:
            poses[sel, :3, :] = vals.reshape(-1, 3, 4)
            poses[sel, 3, 3] = 1.0
        else:
            poses[sel] = vals.reshape(-1, 4, 4)
    if rigid and len(poses):
        bad = _non_rigid(poses)
        if len(bad):
            check_rigid(poses[bad[0]], f"{path}, line {lines[bad[0]]}")  # raises with the reason
    if first_is_index:
        return poses, np.asarray(idx, dtype=np.int64)
    return poses


def check_times(t, where: str, *, strictly_increasing: bool = True) -> np.ndarray:
    """Refuse timestamps that are not finite and (strictly) increasing; names the first offender."""
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1:
        raise DatasetFormatError(f"{where}: expected a 1-D list of timestamps, got shape {t.shape}")
    bad = np.flatnonzero(~np.isfinite(t))
    if len(bad):
        raise DatasetFormatError(f"{where}: timestamp {bad[0]} is {float(t[bad[0]])}; expected finite seconds")
    if len(t) > 1:
        d = np.diff(t)
        worse = np.flatnonzero(d <= 0 if strictly_increasing else d < 0)
        if len(worse):
            i = int(worse[0]) + 1
            what = "repeats" if d[i - 1] == 0 else "is earlier than"
            raise DatasetFormatError(f"{where}: timestamp {i} ({float(t[i])}) {what} timestamp {i - 1} ({float(t[i - 1])}); "
                                     "expected sorted, unique times")
    return t


def read_times(path) -> np.ndarray:
    """Read ``times.txt``: one finite float per line, strictly increasing → ``(N,) float64`` (N >= 1)."""
    path = _need_file(Path(path), "timestamps file")
    vals, lines = [], []
    for ln, line in _text_lines(path):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 1:
            raise DatasetFormatError(f"{path}, line {ln}: expected 1 timestamp, got {len(parts)} values")
        vals.append(parts[0])
        lines.append(ln)
    if not vals:
        raise DatasetFormatError(f"{path}: no timestamps (empty file); expected one number per line")
    try:
        t = np.array(vals, dtype=np.float64)
    except ValueError:  # name the first bad line
        t = np.array([_floats([v], f"{path}, line {ln}")[0] for v, ln in zip(vals, lines, strict=True)])
    if not np.isfinite(t).all():
        k = int(np.flatnonzero(~np.isfinite(t))[0])
        raise DatasetFormatError(f"{path}, line {lines[k]}: NaN or inf value")
    d = np.diff(t)
    worse = np.flatnonzero(d <= 0)
    if len(worse):
        i = int(worse[0]) + 1
        what = "repeats" if d[i - 1] == 0 else "is earlier than"
        raise DatasetFormatError(f"{path}, line {lines[i]}: timestamp {float(t[i])} {what} the previous one "
                                 f"({float(t[i - 1])}, line {lines[i - 1]}); expected sorted, unique times")
    return t


def read_key_values(path, expected: dict[str, int | tuple[int, ...]] | None = None, *,
                    required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Read ``key: v1 v2 ...`` lines (KITTI calib files) into float64 arrays.

    Every key must appear at most once. Keys in ``expected`` must have one
    of the accepted value counts and only finite numbers; other keys with
    non-numeric values (e.g. ``calib_time``) are skipped.

    Parameters
    ----------
    expected : dict, optional
        Accepted value counts per key; a key with another count is an error.
    required : tuple of str
        Keys that must be present.

    Raises
    ------
    FileNotFoundError, DatasetFormatError
    """
    path = nonempty_text_file(path, "calibration file")
    out: dict[str, np.ndarray] = {}
    seen: dict[str, int] = {}
    for ln, line in _text_lines(path):
        if not line.strip():
            continue
        where = f"{path}, line {ln}"
        if ":" not in line:
            raise DatasetFormatError(f"{where}: expected 'key: values', got {line.strip()[:60]!r}")
        key, rest = line.split(":", 1)
        key = key.strip()
        if key in seen:
            raise DatasetFormatError(f"{where}: {key} appears twice (first on line {seen[key]}); expected exactly one")
        seen[key] = ln
        parts = rest.split()
        if expected and key in expected:
            acc = expected[key]
            acc = (acc,) if isinstance(acc, int) else tuple(acc)
            if len(parts) not in acc:
                raise DatasetFormatError(f"{where}: {key} expected {' or '.join(map(str, acc))} values, got {len(parts)}")
            out[key] = _floats(parts, f"{where} ({key})")
            continue
        try:
            out[key] = np.array(parts, dtype=np.float64)
        except ValueError:
            continue  # non-numeric entries (e.g. calib_time in KITTI raw) are not used
    missing = [k for k in required if k not in out]
    if missing:
        raise DatasetFormatError(f"{path}: missing {', '.join(missing)} (expected a line '{missing[0]}: values')")
    return out


# --------------------------------------------------------------------------- ground truth


def check_match_matrix(m, where: str) -> np.ndarray:
    """A ground-truth match matrix as ``(Q, R)`` bool, refusing anything but numeric 0/1 values.

    NaN, inf, strings, objects, complex numbers, other values than 0 and 1,
    and shapes other than 2-D are errors (``where`` names the file).
    """
    m = np.asarray(m)
    if m.ndim != 2:
        raise DatasetFormatError(f"{where}: expected a 2-D match matrix (queries x references), got shape {m.shape}")
    if m.dtype.kind not in "biuf":
        raise DatasetFormatError(f"{where}: match matrix has dtype {m.dtype}; expected bool or 0/1 numbers")
    if m.dtype.kind == "b":
        return m
    if m.dtype.kind == "f" and not np.isfinite(m).all():
        n = int((~np.isfinite(m)).sum())
        raise DatasetFormatError(f"{where}: match matrix has {n} NaN/inf cells; expected 0/1 only")
    bad = (m != 0) & (m != 1)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DatasetFormatError(f"{where}: cell ({r}, {c}) is {m[r, c]!r}; expected 0 or 1 only")
    return m == 1
