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
* **Owned files.** A command that replaces or removes single files of its
  folder (``dynlcd gallery``, ``dynlcd book execute``) goes through
  :class:`OwnedFolder`: the marker lists every file the command wrote, a
  name is resolved and checked to stay inside the folder (no absolute
  path, no ``..``, no symlink on the way), and only a listed file is
  replaced or removed. Names are listed *before* they are written, so an
  interrupted run leaves a folder the next run recognises as its own; the
  fresh temporary files of a killed run (``.NAME.PID.*.tmp``, its process
  gone) are removed by the next one (:meth:`OwnedFolder.clean_stale`).
* **Images on any path.** OpenCV's ``imread``/``imwrite`` take a C string
  and misbehave (up to a crash) on file names that are not valid UTF-8.
  :func:`read_image_file` / :func:`write_image_file` do the file I/O in
  Python (bytes, ``os.fsencode``-safe) and only decode/encode with OpenCV.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "MARKER_NAME",
    "OutputFolderError",
    "OwnedFolder",
    "atomic_write",
    "atomic_write_path",
    "mark_owned",
    "owner_of",
    "read_marker",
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


#: Largest marker file read (a marker lists the files of its folder).
MARKER_MAX_BYTES = 1 << 20


def _temp_in(folder: Path, name: str, suffix: str = "") -> tuple[int, Path]:
    # fresh (O_CREAT | O_EXCL), in the target folder, and named after its writer's pid, so the
    # next run can tell a killed run's leftovers (.NAME.PID.XXXXXXXX.tmp) from a live one's
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}.{os.getpid()}.", suffix=".tmp" + suffix)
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


def read_marker(folder: str | os.PathLike) -> dict | None:
    """``folder``'s marker as a dict, or None (no marker, unreadable, too large, or a symlink)."""
    m = Path(folder) / MARKER_NAME
    try:
        if m.is_symlink() or not m.is_file() or m.stat().st_size > MARKER_MAX_BYTES:
            return None
        data = json.loads(m.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("owner"), str) else None


def owner_of(folder: str | os.PathLike) -> str | None:
    """The tool named by ``folder``'s marker, or None (no marker, unreadable, or a symlink)."""
    data = read_marker(folder)
    return None if data is None else data["owner"]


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


class OwnedFolder:
    """An output folder of one tool, and the files that tool wrote into it (listed in its marker).

    Every command that replaces or removes single files of its output folder
    goes through this class, so the rules hold everywhere:

    * the folder itself is checked as by :func:`check_output_dir` (absent,
      empty, marked by ``tool``, or ``legacy``; never a symlink or a file);
    * a file name is resolved inside the folder (:meth:`child`): an absolute
      name, ``..``, or a symlink on the way is refused, so a hand-edited list
      can never reach outside;
    * a file is replaced or removed only when the marker lists it (or, in a
      ``legacy`` folder written before markers listed files, ``adopt(name)``
      says it is ours); an existing file the tool did not write is refused;
    * names are listed (:meth:`claim`) before they are written, so an
      interrupted run leaves a folder the next run still recognises.

    Parameters
    ----------
    folder : path-like
    tool : str
        Owner name in the marker (e.g. ``"dynlcd gallery"``).
    what : str
        How the folder is named in error messages (an argument such as ``"--out"``).
    legacy : callable, optional
        ``legacy(folder)``: an unmarked, non-empty folder that is an older
        output of ``tool``.
    adopt : callable, optional
        ``adopt(name)``: in such a legacy folder, whether an existing file of
        that name counts as the tool's (default: no file does).

    Raises
    ------
    OutputFolderError
        From the constructor when the folder may not be written into.
    """

    def __init__(self, folder: str | os.PathLike, tool: str, *, what: str = "out",
                 legacy: Callable[[Path], bool] | None = None, adopt: Callable[[str], bool] | None = None):
        self.path = Path(folder)
        self.tool, self.what = tool, what
        check_output_dir(self.path, tool, what=what, replace=False, legacy=legacy)
        info = read_marker(self.path) if self.path.is_dir() else None
        ours = info is not None and info["owner"] == tool
        listed = info.get("files", []) if ours and info is not None else []
        listed = listed if isinstance(listed, list) else []
        bad = [f for f in listed if not (isinstance(f, str) and _plain_name(f))]
        if bad:  # a hand-edited marker: such an entry is never followed
            log.warning("%s: the marker lists %r, not a file name inside the folder; ignored", self.path / MARKER_NAME,
                        bad[0])
        self.files: set[str] = {f for f in listed if isinstance(f, str) and _plain_name(f)}
        self.host = info.get("host") if ours and info is not None else None
        self.legacy = not ours and self.path.is_dir() and next(os.scandir(self.path), None) is not None
        self._adopt = adopt

    # -- names -------------------------------------------------------------
    def child(self, name: str) -> Path:
        """``folder / name``, checked to stay inside the folder (relative, no ``..``, no symlink on the way).

        Raises
        ------
        OutputFolderError
            The name is absolute, climbs out, crosses a symlink, or names a
            symlink or a folder.
        """
        text = str(name)
        if not _plain_name(text):
            raise OutputFolderError(f"{self.what}: {text!r} is not a file name inside {self.path} "
                                    "(absolute, empty or climbing out); refused")
        parts = text.split("/")
        p = self.path
        for k, part in enumerate(parts):
            p = p / part
            if p.is_symlink():
                raise OutputFolderError(f"{self.what}: {p} is a symlink; {self.tool} writes and removes only its own "
                                        "files inside the folder, never through a link")
            if k < len(parts) - 1 and p.exists() and not p.is_dir():
                raise OutputFolderError(f"{self.what}: {p} is a file, so {text!r} cannot be written under it")
        if p.exists() and not p.is_file():
            raise OutputFolderError(f"{self.what}: {p} is a folder, not a file {self.tool} wrote")
        try:
            p.resolve().relative_to(self.path.resolve())
        except ValueError:
            raise OutputFolderError(f"{self.what}: {text!r} resolves outside {self.path}; refused") from None
        return p

    def owns(self, name: str) -> bool:
        """Whether ``name`` is the tool's: listed in the marker, or adopted in a legacy folder."""
        if name in self.files:
            return True
        return bool(self.legacy and self._adopt is not None and self._adopt(name))

    # -- marker ------------------------------------------------------------
    def _save(self) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        self.host = socket.gethostname()
        mark_owned(self.path, self.tool, files=sorted(self.files), host=self.host)
        self.legacy = False

    def check(self, names: Iterable[str]) -> None:
        """Refuse, before any work, names that are not inside the folder or exist and are not the tool's."""
        for n in names:
            p = self.child(n)
            if (p.exists() or p.is_symlink()) and not self.owns(n):
                raise OutputFolderError(f"{self.what}: {p} exists and was not written by {self.tool}; not overwritten "
                                        "(move it away or choose another folder)")

    def claim(self, names: Iterable[str]) -> None:
        """List ``names`` as the tool's before writing them; refuse any that exists and is not the tool's.

        Nothing is listed (and the marker is not touched) when one name is
        refused, and a call whose names are all listed writes nothing.
        """
        names = list(names)
        self.check(names)
        adopted = {n for n in names if n not in self.files}
        if adopted or self.legacy or not (self.path / MARKER_NAME).is_file():
            self.files |= set(names)
            self._save()

    def release(self, names: Iterable[str]) -> None:
        """Remove ``names`` (already deleted) from the marker."""
        names = set(names) & self.files
        if names:
            self.files -= names
            self._save()

    # -- files -------------------------------------------------------------
    def _prepare(self, name: str) -> Path:
        if name not in self.files:
            self.claim([name])
        p = self.child(name)
        p.parent.mkdir(parents=True, exist_ok=True)
        self.child(name)  # the sub-folders just made are still inside and no links
        return p

    def write(self, name: str, data: bytes | str | None = None, *,
              writer: Callable[[IO[bytes]], Any] | None = None) -> Path:
        """:func:`atomic_write` to ``name`` (listed first; refused if it exists and is not the tool's)."""
        return atomic_write(self._prepare(name), data, writer=writer)

    def write_path(self, name: str, fill: Callable[[Path], Any]) -> Path:
        """:func:`atomic_write_path` to ``name`` (listed first)."""
        return atomic_write_path(self._prepare(name), fill)

    @contextlib.contextmanager
    def temp(self, name: str, suffix: str = "") -> Iterator[Path]:
        """A fresh temporary file beside ``name`` (``.NAME.PID.XXXXXXXX.tmp`` + ``suffix``), removed on exit
        unless committed.

        For writers that need a path and may fail half-way (papermill, which
        wants a ``.ipynb`` suffix): write to the yielded path, then
        :meth:`commit` it to a listed name.
        """
        p = self._prepare(name)
        fd, tmp = _temp_in(p.parent, p.name, suffix)
        os.close(fd)
        try:
            yield tmp
        finally:
            tmp.unlink(missing_ok=True)

    def commit(self, tmp: Path, name: str) -> Path:
        """Rename a temporary file from :meth:`temp` over ``name`` (which must be the tool's or absent)."""
        p = self._prepare(name)
        if Path(tmp).parent.resolve() != p.parent.resolve():
            raise ValueError(f"commit: {tmp} is not beside {p}")
        os.chmod(tmp, 0o644 & ~_umask())  # mkstemp made it private; the result is an ordinary file
        os.replace(tmp, p)
        return p

    def remove(self, name: str) -> bool:
        """Delete ``name`` if it is the tool's (True when a file was removed).

        Refused (:class:`OutputFolderError`) when the file exists and is not
        the tool's; a listed name that is absent is fine.
        """
        p = self.child(name)
        if not p.exists():
            return False
        if not self.owns(name):
            raise OutputFolderError(f"{self.what}: {p} was not written by {self.tool}; not removed")
        p.unlink()
        return True

    def clean_stale(self) -> list[Path]:
        """Remove the temporary files a killed run of the tool left beside its listed files.

        Only ``.NAME.PID.XXXXXXXX.tmp`` files next to a listed ``NAME``, whose
        process is gone, on this host (a marker written elsewhere on a shared
        disk is left alone).
        """
        if not self.path.is_dir() or (self.host is not None and self.host != socket.gethostname()):
            return []
        removed = []
        by_dir: dict[str, set[str]] = {}
        for n in self.files:
            head, _, base = n.rpartition("/")
            by_dir.setdefault(head, set()).add(base)
        for head, bases in sorted(by_dir.items()):
            folder = self.path / head if head else self.path
            if folder.is_symlink() or not folder.is_dir():
                continue
            for entry in listdir_names(folder, "."):
                m = _TEMP_RE.match(entry)
                if not m or m.group(1) not in bases or pid_alive(int(m.group(2))):
                    continue
                p = folder / entry
                if p.is_file() and not p.is_symlink():
                    p.unlink()
                    removed.append(p)
        if removed:
            log.info("%s: removed %d temporary file(s) of an interrupted run in %s", self.tool, len(removed), self.path)
        return removed


def _plain_name(text: str) -> bool:
    """A relative POSIX file name without ``..``, ``.``, empty parts, backslashes or NUL (syntax only)."""
    if not text or text.startswith("/") or "\\" in text or "\0" in text or text == MARKER_NAME:
        return False
    return not any(p in ("", ".", "..") for p in text.split("/"))


_TEMP_RE = re.compile(r"^\.(.+)\.(\d+)\.[A-Za-z0-9_]{6,}\.tmp(?:\.[A-Za-z0-9]{1,8})?$")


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
