"""Read ``.npy`` files without ever unpickling them.

A numeric ``.npy`` is read with ``np.load(allow_pickle=False)``. An object
array (``descr '|O'``) stores a *pickle* after the header, and unpickling
runs whatever code the file asks for. :func:`read_object_npy` instead
*parses* that pickle as data: ``pickletools`` disassembles the opcode
stream (it executes nothing) and a small interpreter builds only plain
values — ints, floats, strings, bytes, lists, tuples and numeric numpy
arrays/scalars. Global names are only recognised, never imported, and only
numpy's array-reconstruction names are accepted; any other global, any
dict/set/object-building opcode, or a malformed stream is refused with an
:class:`UnsafeNpyError` naming the file and the opcode.

This is enough for the files the project meets (VPR-Bench's
``ground_truth_new.npy``: an ``(N, 2)`` object array of
``[query index, list of reference indices]``).
"""

from __future__ import annotations

import io
import pickletools
from pathlib import Path

import numpy as np

__all__ = ["UnsafeNpyError", "read_npy_header", "read_object_npy", "check_array_file", "MAX_NPY_BYTES"]

#: Largest object ``.npy`` parsed (the interpreter is pure Python).
MAX_NPY_BYTES = 64 * 1024 * 1024

# numpy names that rebuild an ndarray / dtype / scalar in a pickle, by module
_ARRAY_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"): "reconstruct",
    ("numpy._core.multiarray", "_reconstruct"): "reconstruct",
    ("numpy", "ndarray"): "ndarray",
    ("numpy", "dtype"): "dtype",
    ("numpy.core.multiarray", "scalar"): "scalar",
    ("numpy._core.multiarray", "scalar"): "scalar",
}


class UnsafeNpyError(ValueError):
    """A ``.npy`` file cannot be read as plain data without unpickling it."""


class _Global:
    def __init__(self, kind: str):
        self.kind = kind


class _DType:
    def __init__(self, name: str):
        self.name, self.order = name, "|"

    def numpy(self, where: str) -> np.dtype:
        if self.name.startswith("O"):
            return np.dtype(object)
        try:
            dt = np.dtype(self.name).newbyteorder("<" if self.order == "<" else ">" if self.order == ">" else "=")
        except TypeError:
            raise UnsafeNpyError(f"{where}: unsupported dtype {self.name!r} in the pickle") from None
        if dt.kind not in "biuf":
            raise UnsafeNpyError(f"{where}: dtype {self.name!r} in the pickle is not numeric")
        return dt


class _Array:
    def __init__(self):
        self.value = None


_MARK = object()


def read_npy_header(path) -> tuple[dict, int]:
    """The header of a ``.npy`` file (``descr``, ``shape``, ``fortran_order``) and the data offset.

    The header is a Python literal parsed by numpy with ``ast.literal_eval``
    (no code runs).

    Raises
    ------
    UnsafeNpyError
        Not a ``.npy`` file, or a malformed header.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        return _header_of(fh, str(path))


def _header_of(fh, where: str) -> tuple[dict, int]:
    from numpy.lib import format as npformat

    try:
        major, _minor = npformat.read_magic(fh)
        if major == 1:
            shape, fortran, dtype = npformat.read_array_header_1_0(fh)
        elif major in (2, 3):
            shape, fortran, dtype = npformat.read_array_header_2_0(fh)
        else:
            raise ValueError(f"unsupported .npy version {major}")
    except ValueError as exc:
        raise UnsafeNpyError(f"{where}: not a valid .npy file ({exc})") from None
    return {"descr": dtype, "shape": shape, "fortran_order": fortran}, fh.tell()


def _check_declared(header: dict, offset: int, size: int, where: str) -> None:
    if header["descr"].hasobject:
        return
    n = 1
    for s in header["shape"]:
        n *= int(s)
    need = n * header["descr"].itemsize
    if need > size - offset:
        raise UnsafeNpyError(f"{where}: header declares shape {header['shape']} ({need} bytes) but only "
                             f"{max(size - offset, 0)} bytes follow; the file is truncated or forged")


def check_array_file(path) -> None:
    """Refuse a ``.npy`` / ``.npz`` whose headers declare more data than the file holds.

    ``np.load`` allocates the declared array before reading it, so a small
    forged file could ask for terabytes; this reads only the headers.
    """
    import zipfile

    path = Path(path)
    if path.suffix == ".npz":
        try:
            with zipfile.ZipFile(path) as z:
                for info in z.infolist():
                    with z.open(info) as fh:
                        head = io.BytesIO(fh.read(65536 + 16))
                    header, offset = _header_of(head, f"{path} ({info.filename})")
                    _check_declared(header, offset, info.file_size, f"{path} ({info.filename})")
        except (zipfile.BadZipFile, OSError, EOFError) as exc:
            raise UnsafeNpyError(f"{path}: not a readable .npz ({exc})") from None
        return
    with open(path, "rb") as fh:
        header, offset = _header_of(fh, str(path))
    _check_declared(header, offset, path.stat().st_size, str(path))


def read_object_npy(path) -> np.ndarray:
    """Read an object ``.npy`` as plain data, without unpickling (see the module docstring).

    Returns
    -------
    ndarray of dtype object
        Elements are ints, floats, strings, lists/tuples of those, or numeric ndarrays.

    Raises
    ------
    UnsafeNpyError
        The file holds anything else (the message names the opcode or global).
    """
    path = Path(path)
    size = path.stat().st_size
    if size > MAX_NPY_BYTES:
        raise UnsafeNpyError(f"{path}: {size} bytes is above the {MAX_NPY_BYTES} bytes parsed without unpickling")
    header, offset = read_npy_header(path)
    if header["descr"] != np.dtype(object):
        raise UnsafeNpyError(f"{path}: not an object array (dtype {header['descr']}); read it with np.load")
    payload = path.read_bytes()[offset:]
    value = _interpret(payload, str(path))
    if isinstance(value, _Array):
        value = value.value
    if not isinstance(value, np.ndarray) or value.dtype != object:
        raise UnsafeNpyError(f"{path}: the pickle does not hold an object array")
    if value.shape != tuple(header["shape"]):
        raise UnsafeNpyError(f"{path}: header says shape {header['shape']}, the data has {value.shape}")
    return value


def _interpret(payload: bytes, where: str):
    """Evaluate a pickle stream as plain data (never imports or calls anything)."""
    stack: list = []
    memo: dict = {}

    def pop_mark():
        for k in range(len(stack) - 1, -1, -1):
            if stack[k] is _MARK:
                items = stack[k + 1:]
                del stack[k:]
                return items
        raise UnsafeNpyError(f"{where}: malformed pickle (no MARK)")

    try:
        ops = list(pickletools.genops(io.BytesIO(payload)))
    except Exception as exc:  # pickletools raises ValueError and others on a damaged stream
        raise UnsafeNpyError(f"{where}: malformed pickle data ({type(exc).__name__}: {exc})") from None
    for op, arg, pos_ in ops:
        pos = int(pos_ or 0)
        name = op.name
        try:
            if name in ("PROTO", "FRAME"):
                continue
            if name == "STOP":
                if len(stack) != 1:
                    raise UnsafeNpyError(f"{where}: malformed pickle (stack of {len(stack)} at STOP)")
                return stack[0]
            if name == "MARK":
                stack.append(_MARK)
            elif name in ("GLOBAL", "STACK_GLOBAL"):
                if name == "GLOBAL":
                    module, _, qual = str(arg).partition(" ")
                else:
                    qual, module = stack.pop(), stack.pop()
                kind = _ARRAY_GLOBALS.get((module, qual))
                if kind is None:
                    raise UnsafeNpyError(
                        f"{where}: the pickle asks for {module}.{qual} (byte {pos}); only plain numbers and "
                        "lists are read, nothing is ever unpickled")
                stack.append(_Global(kind))
            elif name in ("BININT", "BININT1", "BININT2", "LONG1", "LONG4", "INT", "LONG", "BINFLOAT", "FLOAT",
                          "SHORT_BINSTRING", "BINSTRING", "STRING", "BINUNICODE", "SHORT_BINUNICODE",
                          "BINUNICODE8", "UNICODE", "SHORT_BINBYTES", "BINBYTES", "BINBYTES8"):
                stack.append(arg)
            elif name == "NONE":
                stack.append(None)
            elif name in ("NEWTRUE", "NEWFALSE"):
                stack.append(name == "NEWTRUE")
            elif name == "EMPTY_LIST":
                stack.append([])
            elif name == "EMPTY_TUPLE":
                stack.append(())
            elif name == "LIST":
                stack.append(pop_mark())
            elif name == "TUPLE":
                stack.append(tuple(pop_mark()))
            elif name in ("TUPLE1", "TUPLE2", "TUPLE3"):
                n = int(name[-1])
                items = stack[-n:]
                if len(items) != n or any(i is _MARK for i in items):
                    raise UnsafeNpyError(f"{where}: malformed pickle ({name})")
                del stack[-n:]
                stack.append(tuple(items))
            elif name == "APPEND":
                v = stack.pop()
                if not isinstance(stack[-1], list):
                    raise UnsafeNpyError(f"{where}: APPEND to a non-list (byte {pos})")
                stack[-1].append(v)
            elif name == "APPENDS":
                items = pop_mark()
                if not isinstance(stack[-1], list):
                    raise UnsafeNpyError(f"{where}: APPENDS to a non-list (byte {pos})")
                stack[-1].extend(items)
            elif name in ("BINPUT", "LONG_BINPUT", "PUT"):
                memo[arg] = stack[-1]
            elif name == "MEMOIZE":
                memo[len(memo)] = stack[-1]
            elif name in ("BINGET", "LONG_BINGET", "GET"):
                if arg not in memo:
                    raise UnsafeNpyError(f"{where}: malformed pickle (memo {arg} unset)")
                stack.append(memo[arg])
            elif name == "REDUCE":
                args, fn = stack.pop(), stack.pop()
                stack.append(_reduce(fn, args, where, pos))
            elif name == "BUILD":
                state = stack.pop()
                _build(stack[-1], state, where, pos)
            else:
                raise UnsafeNpyError(f"{where}: the pickle uses opcode {name} (byte {pos}); only plain numbers "
                                     "and lists are read, nothing is ever unpickled")
        except IndexError:
            raise UnsafeNpyError(f"{where}: malformed pickle (empty stack at {name}, byte {pos})") from None
    raise UnsafeNpyError(f"{where}: malformed pickle (no STOP)")


def _reduce(fn, args, where: str, pos: int):
    if not isinstance(fn, _Global) or not isinstance(args, tuple):
        raise UnsafeNpyError(f"{where}: the pickle calls something other than numpy's array rebuild (byte {pos})")
    if fn.kind == "reconstruct":
        return _Array()
    if fn.kind == "dtype":
        if not args or not isinstance(args[0], str):
            raise UnsafeNpyError(f"{where}: malformed dtype in the pickle (byte {pos})")
        return _DType(args[0])
    if fn.kind == "scalar":
        if len(args) != 2 or not isinstance(args[0], _DType) or not isinstance(args[1], (bytes, str)):
            raise UnsafeNpyError(f"{where}: malformed numpy scalar in the pickle (byte {pos})")
        dt = args[0].numpy(where)
        raw = args[1].encode("latin-1") if isinstance(args[1], str) else args[1]
        if len(raw) != dt.itemsize:
            raise UnsafeNpyError(f"{where}: numpy scalar of {len(raw)} bytes for dtype {dt} (byte {pos})")
        return np.frombuffer(raw, dtype=dt)[0].item()
    raise UnsafeNpyError(f"{where}: unexpected call of numpy.{fn.kind} in the pickle (byte {pos})")


def _plain(v, where: str):
    """Placeholders resolved to their values, recursively; anything unexpected refused."""
    if isinstance(v, _Array):
        if v.value is None:
            raise UnsafeNpyError(f"{where}: an array in the pickle has no data")
        return v.value
    if isinstance(v, list):
        return [_plain(x, where) for x in v]
    if isinstance(v, tuple):
        return tuple(_plain(x, where) for x in v)
    if v is None or isinstance(v, (bool, int, float, str, bytes)):
        return v
    raise UnsafeNpyError(f"{where}: unexpected {type(v).__name__} value in the pickle")


def _build(obj, state, where: str, pos: int):
    if isinstance(obj, _DType):
        if isinstance(state, tuple) and len(state) > 1 and isinstance(state[1], str):
            obj.order = state[1]
        return
    if not isinstance(obj, _Array) or not isinstance(state, tuple) or len(state) != 5:
        raise UnsafeNpyError(f"{where}: the pickle sets the state of something other than an array (byte {pos})")
    _version, shape, dtype, fortran, raw = state
    if not (isinstance(shape, tuple) and all(isinstance(s, int) and s >= 0 for s in shape)) or not isinstance(dtype, _DType):
        raise UnsafeNpyError(f"{where}: malformed array state in the pickle (byte {pos})")
    dt = dtype.numpy(where)
    n = int(np.prod(shape, dtype=np.int64))
    if dt.kind == "O":
        if not isinstance(raw, list) or len(raw) != n:
            raise UnsafeNpyError(f"{where}: object array of shape {shape} with {len(raw) if isinstance(raw, list) else '?'} "
                                 f"elements (byte {pos})")
        arr: np.ndarray = np.empty(n, dtype=object)
        for i, v in enumerate(raw):
            arr[i] = _plain(v, where)
    else:
        data = raw.encode("latin-1") if isinstance(raw, str) else raw
        if not isinstance(data, bytes) or len(data) != n * dt.itemsize:
            raise UnsafeNpyError(f"{where}: numeric array of shape {shape} with the wrong byte count (byte {pos})")
        arr = np.frombuffer(data, dtype=dt).copy()
    obj.value = arr.reshape(shape, order="F" if fortran else "C")
