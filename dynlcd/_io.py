"""Safe file output: atomic writes, owned output folders, images on any path.

Three rules every writer of the project follows (``dynlcd`` and ``data_synth``):

* **Atomic writes.** :func:`atomic_write` writes to a *fresh* temporary name
  in the target folder (``tempfile.mkstemp``: ``O_CREAT | O_EXCL``, so a
  symlink planted at a predictable ``<file>.tmp`` is never followed) and
  then ``os.replace``-s it over the target. A crash leaves the old file or
  the new one, never half of one, and nothing outside the target folder is
  touched. A target that is a symlink is replaced by the file, not followed.
* **Owned folders.** A folder the project creates for its output holds a
  marker file (:data:`MARKER_NAME`, naming the tool). A command asked to
  replace or clean a folder (``data_synth generate --overwrite``,
  ``dynlcd book run --out``, ``dynlcd run --out``) does so only if the
  folder is absent, empty, or carries the marker of that tool
  (:func:`check_output_dir`); anything else is refused with an error that
  names the folder. :func:`remove_owned` deletes only a marked folder.
* **Images on any path.** OpenCV's ``imread``/``imwrite`` take a C string
  and misbehave (up to a crash) on file names that are not valid UTF-8.
  :func:`read_image_file` / :func:`write_image_file` do the file I/O in
  Python (bytes, ``os.fsencode``-safe) and only decode/encode with OpenCV.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "MARKER_NAME",
    "OutputFolderError",
    "atomic_write",
    "atomic_write_path",
    "mark_owned",
    "owner_of",
    "check_output_dir",
    "remove_owned",
    "read_image_file",
    "write_image_file",
    "encode_image",
    "pid_alive",
    "printable",
]

log = logging.getLogger(__name__)

#: File that marks a folder as written by a tool of this project.
MARKER_NAME = ".dynlcd-owner.json"


class OutputFolderError(FileExistsError):
    """An output folder exists and was not written by this project (or is a file)."""


def _temp_in(folder: Path, name: str) -> tuple[int, Path]:
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.", suffix=".tmp")
    return fd, Path(tmp)


def _check_target(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        raise IsADirectoryError(f"{path}: is a folder; expected a file path to write")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path.parent}: folder not found (cannot write {path.name})")


def atomic_write(path: str | os.PathLike, data: bytes | str | None = None, *,
                 writer: Callable[[IO[bytes]], Any] | None = None, mode: int = 0o644) -> Path:
    """Write ``data`` (or whatever ``writer(fileobj)`` writes) to ``path`` atomically.

    Parameters
    ----------
    path : path-like
        The file to (re)place. Its folder must exist.
    data : bytes or str, optional
        Content (str is UTF-8 encoded).
    writer : callable, optional
        Called with a binary file object open on the temporary file.
    mode : int
        Permission bits of the new file (before the umask).

    Returns
    -------
    pathlib.Path
    """
    path = Path(path)
    if (data is None) == (writer is None):
        raise TypeError("atomic_write: pass exactly one of data= or writer=")
    _check_target(path)
    fd, tmp = _temp_in(path.parent, path.name)
    try:
        with os.fdopen(fd, "wb") as fh:
            if writer is not None:
                writer(fh)
            else:
                assert data is not None
                fh.write(data.encode() if isinstance(data, str) else bytes(data))
        os.chmod(tmp, mode & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def atomic_write_path(path: str | os.PathLike, fill: Callable[[Path], Any], *, mode: int = 0o644) -> Path:
    """Like :func:`atomic_write`, for writers that want a file *name* (``fill(tmp_path)``).

    The temporary file already exists (created with ``O_EXCL``) when ``fill``
    runs; ``fill`` must write to exactly that name (e.g. ``open(tmp, "w")``,
    ``torch.save(obj, tmp)``; not ``np.savez(tmp)``, which appends ``.npz``).
    """
    path = Path(path)
    _check_target(path)
    fd, tmp = _temp_in(path.parent, path.name)
    os.close(fd)
    try:
        fill(tmp)
        os.chmod(tmp, mode & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


# --------------------------------------------------------------------------- owned folders


def mark_owned(folder: str | os.PathLike, tool: str, **info: Any) -> Path:
    """Write the ownership marker of ``tool`` into ``folder`` (which must exist)."""
    folder = Path(folder)
    payload = {"owner": tool, "note": "written by the dynlcd project; safe for it to replace", **info}
    return atomic_write(folder / MARKER_NAME, json.dumps(payload, sort_keys=True) + "\n")


def owner_of(folder: str | os.PathLike) -> str | None:
    """The tool named by ``folder``'s marker, or None (no marker, unreadable, or a symlink)."""
    m = Path(folder) / MARKER_NAME
    try:
        if m.is_symlink() or not m.is_file() or m.stat().st_size > 4096:
            return None
        owner = json.loads(m.read_text()).get("owner")
    except (OSError, ValueError, AttributeError):
        return None
    return owner if isinstance(owner, str) else None


def check_output_dir(folder: str | os.PathLike, tool: str, *, what: str = "out", replace: bool = True,
                     legacy: Callable[[Path], bool] | None = None) -> Path:
    """Refuse an output folder the project may not write into or replace.

    Accepted: a path that does not exist (its parent may not exist either),
    an empty folder, or a folder marked by ``tool`` (:func:`mark_owned`), or
    one ``legacy(folder)`` recognises as an older output of ``tool``.

    Parameters
    ----------
    folder : path-like
    tool : str
        Owner name, e.g. ``"data_synth"``, ``"dynlcd book run"``.
    what : str
        Argument name for the message (``"--out"``).
    replace : bool
        Only for the message: whether the folder would be replaced or written into.

    Raises
    ------
    OutputFolderError
        An existing file, a symlink, or a non-empty folder that is not ``tool``'s.
    """
    folder = Path(folder)
    verb = "replace" if replace else "write into"
    if folder.is_symlink():
        raise OutputFolderError(f"{what}: {folder} is a symlink; give the real folder")
    if not folder.exists():
        return folder
    if not folder.is_dir():
        raise OutputFolderError(f"{what}: {folder} is an existing file, not a folder")
    if owner_of(folder) == tool:
        return folder
    try:
        empty = next(os.scandir(folder), None) is None
    except OSError as exc:
        raise OutputFolderError(f"{what}: {folder} cannot be listed ({exc.strerror})") from None
    if empty or (legacy is not None and legacy(folder)):
        return folder
    other = owner_of(folder)
    whose = f"it belongs to {other!r}" if other else f"it has no {MARKER_NAME} marker"
    raise OutputFolderError(
        f"{what}: {folder} is a non-empty folder that {tool} did not write ({whose}); refusing to {verb} it; "
        "choose a new or empty folder")


def remove_owned(folder: str | os.PathLike, tool: str, *, legacy: Callable[[Path], bool] | None = None) -> None:
    """Delete ``folder`` only if it is ``tool``'s (see :func:`check_output_dir`); absent is fine."""
    folder = Path(folder)
    if not folder.exists() and not folder.is_symlink():
        return
    check_output_dir(folder, tool, legacy=legacy)
    shutil.rmtree(folder)  # does not follow symlinks inside the folder


def printable(text: str) -> str:
    """``text`` safe to print on any terminal: undecodable path bytes shown as ``\\xff``."""
    return str(text).encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` exists (POSIX; elsewhere assume it does)."""
    if pid <= 0:
        return False
    if os.name != "posix":
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def listdir_names(folder: Path, prefix: str = "") -> Iterable[str]:
    """Entry names of ``folder`` starting with ``prefix`` (empty when it cannot be listed)."""
    try:
        return [e.name for e in os.scandir(folder) if e.name.startswith(prefix)]
    except OSError:
        return []


# --------------------------------------------------------------------------- images


def read_image_file(path: str | os.PathLike, flags: int | None = None) -> np.ndarray | None:
    """Decode an image file with OpenCV, reading its bytes in Python (any file name).

    Returns None when OpenCV cannot decode the bytes (like ``cv2.imread``).
    """
    import cv2

    with open(path, "rb") as fh:
        buf = np.frombuffer(fh.read(), dtype=np.uint8)
    if buf.size == 0:
        return None
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED if flags is None else flags)


def encode_image(suffix: str, image: np.ndarray, params: list[int] | None = None) -> bytes:
    """Encode ``image`` (OpenCV channel order) as ``suffix`` (``".png"``); same bytes as ``cv2.imwrite``."""
    import cv2

    ok, buf = cv2.imencode(suffix, image, params or [])
    if not ok:
        raise ValueError(f"image: OpenCV could not encode a {image.shape} {image.dtype} array as {suffix}")
    return buf.tobytes()


def write_image_file(path: str | os.PathLike, image: np.ndarray, params: list[int] | None = None, *,
                     atomic: bool = True) -> Path:
    """Encode and write an image (format from the suffix), on any file name.

    ``atomic=False`` writes in place (for files inside a fresh, private folder).
    """
    path = Path(path)
    data = encode_image(path.suffix, image, params)
    if atomic:
        return atomic_write(path, data)
    with open(path, "wb") as fh:
        fh.write(data)
    return path
