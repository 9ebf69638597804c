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

The work is bounded by the file: at most :data:`MAX_NPY_BYTES` are parsed
(in one pass over the opcodes, never more than the file holds); the header's
shape may not declare more elements than the bytes that follow; and the
structure built may not be larger than the file either — a pickle that
re-uses memo entries to expand into more values than it has bytes ("billion
laughs"), a list that contains itself, or lists nested deeper than
:data:`MAX_DEPTH` are refused. Every refusal is one line naming the file and
the byte offset in it.
"""

from __future__ import annotations

import io
import math
import pickletools
from pathlib import Path

import numpy as np

__all__ = ["UnsafeNpyError", "read_npy_header", "read_object_npy", "check_array_file", "MAX_NPY_BYTES",
           "MAX_DEPTH"]

#: Largest object ``.npy`` parsed (the interpreter is pure Python; VPR-Bench's largest ground truth is well
#: under 1 MB, and 4 MiB parse in a few CPU seconds).
MAX_NPY_BYTES = 4 * 1024 * 1024
#: Deepest nesting of lists and tuples accepted (VPR-Bench needs 3: array, row, reference list).
MAX_DEPTH = 32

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
    declared = math.prod(int(n) for n in header["shape"])
    if declared > len(payload):  # every element takes at least one byte of pickle
        raise UnsafeNpyError(f"{path}: header declares shape {header['shape']} ({declared} elements) but only "
                             f"{len(payload)} bytes follow (byte {offset}); the file is forged or truncated")
    where = str(path)
    value = _interpret(payload, where, offset)
    if not isinstance(value, _Array) or value.dtype is None or value.dtype.kind != "O":
        raise UnsafeNpyError(f"{path}: the pickle does not hold an object array")
    out = _Resolver(where, budget=len(payload) + 16).array(value)
    if out.shape != tuple(header["shape"]):
        raise UnsafeNpyError(f"{path}: header says shape {header['shape']}, the data has {out.shape}")
    return out


class _Array:
    """An ndarray being rebuilt: ``_reconstruct(...)`` then ``BUILD`` with its state."""

    def __init__(self, pos: int):
        self.pos = pos
        self.shape: tuple[int, ...] | None = None
        self.dtype: np.dtype | None = None
        self.fortran = False
        self.items: list | None = None      # object arrays: the elements, resolved at the end
        self.value: np.ndarray | None = None  # numeric arrays


def _interpret(payload: bytes, where: str, base: int = 0):
    """Evaluate a pickle stream as plain data (never imports or calls anything).

    One pass over the opcodes (read lazily, so memory stays proportional to
    the file); ``base`` is the payload's offset in the file, for messages.
    """
    stack: list = []
    memo: dict = {}

    def at(pos: int) -> str:
        return f"byte {base + pos}"

    def pop_mark(pos: int):
        for k in range(len(stack) - 1, -1, -1):
            if stack[k] is _MARK:
                items = stack[k + 1:]
                del stack[k:]
                return items
        raise UnsafeNpyError(f"{where}: malformed pickle (no MARK, {at(pos)})")

    ops = pickletools.genops(io.BytesIO(payload))
    pos, name = 0, "?"
    while True:
        try:
            op, arg, pos_ = next(ops)
        except StopIteration:
            break
        except Exception as exc:  # pickletools raises ValueError and others on a damaged stream
            raise UnsafeNpyError(f"{where}: malformed pickle data after {at(pos)} ({type(exc).__name__}: "
                                 f"{str(exc)[:120]})") from None
        pos = int(pos_ or 0)
        name = op.name
        try:
            if name in ("PROTO", "FRAME"):
                continue
            if name == "STOP":
                if len(stack) != 1:
                    raise UnsafeNpyError(f"{where}: malformed pickle (stack of {len(stack)} at STOP, {at(pos)})")
                return stack[0]
            if name == "MARK":
                stack.append(_MARK)
            elif name in ("GLOBAL", "STACK_GLOBAL"):
                if name == "GLOBAL":
                    module, _, qual = str(arg).partition(" ")
                else:
                    qual, module = stack.pop(), stack.pop()
                kind = _ARRAY_GLOBALS.get((module, qual)) if isinstance(module, str) and isinstance(qual, str) else None
                if kind is None:
                    raise UnsafeNpyError(
                        f"{where}: the pickle asks for {module}.{qual} ({at(pos)}); only plain numbers and "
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
                stack.append(_List(pos))
            elif name == "EMPTY_TUPLE":
                stack.append(_Tuple((), pos))
            elif name == "LIST":
                stack.append(_List(pos, pop_mark(pos)))
            elif name == "TUPLE":
                stack.append(_Tuple(pop_mark(pos), pos))
            elif name in ("TUPLE1", "TUPLE2", "TUPLE3"):
                n = int(name[-1])
                items = stack[-n:]
                if len(items) != n or any(i is _MARK for i in items):
                    raise UnsafeNpyError(f"{where}: malformed pickle ({name}, {at(pos)})")
                del stack[-n:]
                stack.append(_Tuple(items, pos))
            elif name == "APPEND":
                v = stack.pop()
                if not isinstance(stack[-1], _List):
                    raise UnsafeNpyError(f"{where}: APPEND to a non-list ({at(pos)})")
                stack[-1].append(v)
            elif name == "APPENDS":
                items = pop_mark(pos)
                if not isinstance(stack[-1], _List):
                    raise UnsafeNpyError(f"{where}: APPENDS to a non-list ({at(pos)})")
                stack[-1].extend(items)
            elif name in ("BINPUT", "LONG_BINPUT", "PUT"):
                if stack[-1] is _MARK:
                    raise UnsafeNpyError(f"{where}: malformed pickle (memo of a MARK, {at(pos)})")
                memo[arg] = stack[-1]
            elif name == "MEMOIZE":
                if stack[-1] is _MARK:
                    raise UnsafeNpyError(f"{where}: malformed pickle (memo of a MARK, {at(pos)})")
                memo[len(memo)] = stack[-1]
            elif name in ("BINGET", "LONG_BINGET", "GET"):
                if arg not in memo:
                    raise UnsafeNpyError(f"{where}: malformed pickle (memo {arg} unset, {at(pos)})")
                stack.append(memo[arg])
            elif name == "REDUCE":
                args, fn = stack.pop(), stack.pop()
                stack.append(_reduce(fn, args, where, base + pos))
            elif name == "BUILD":
                state = stack.pop()
                _build(stack[-1], state, where, base + pos)
            else:
                raise UnsafeNpyError(f"{where}: the pickle uses opcode {name} ({at(pos)}); only plain numbers "
                                     "and lists are read, nothing is ever unpickled")
        except IndexError:
            raise UnsafeNpyError(f"{where}: malformed pickle (empty stack at {name}, {at(pos)})") from None
    raise UnsafeNpyError(f"{where}: malformed pickle (no STOP after {at(pos)})")


class _List(list):
    """A list being built, with the byte offset of the opcode that made it (for messages)."""

    def __init__(self, pos: int, items=()):
        super().__init__(items)
        self.pos = pos


class _Tuple(tuple):
    pos: int

    def __new__(cls, items, pos: int):
        t = super().__new__(cls, items)
        t.pos = pos
        return t


def _reduce(fn, args, where: str, pos: int):
    if not isinstance(fn, _Global) or not isinstance(args, tuple):
        raise UnsafeNpyError(f"{where}: the pickle calls something other than numpy's array rebuild (byte {pos})")
    if fn.kind == "reconstruct":
        return _Array(pos)
    if fn.kind == "dtype":
        if not args or not isinstance(args[0], str):
            raise UnsafeNpyError(f"{where}: malformed dtype in the pickle (byte {pos})")
        return _DType(args[0])
    if fn.kind == "scalar":
        if len(args) != 2 or not isinstance(args[0], _DType) or not isinstance(args[1], (bytes, str)):
            raise UnsafeNpyError(f"{where}: malformed numpy scalar in the pickle (byte {pos})")
        dt = args[0].numpy(where)
        raw = args[1].encode("latin-1") if isinstance(args[1], str) else args[1]
        if dt.kind == "O" or len(raw) != dt.itemsize:
            raise UnsafeNpyError(f"{where}: numpy scalar of {len(raw)} bytes for dtype {dt} (byte {pos})")
        return np.frombuffer(raw, dtype=dt)[0].item()
    raise UnsafeNpyError(f"{where}: unexpected call of numpy.{fn.kind} in the pickle (byte {pos})")


def _build(obj, state, where: str, pos: int):
    if isinstance(obj, _DType):
        if isinstance(state, tuple) and len(state) > 1 and isinstance(state[1], str):
            obj.order = state[1]
        return
    if not isinstance(obj, _Array) or not isinstance(state, tuple) or len(state) != 5:
        raise UnsafeNpyError(f"{where}: the pickle sets the state of something other than an array (byte {pos})")
    if obj.shape is not None:
        raise UnsafeNpyError(f"{where}: an array's state is set twice (byte {pos})")
    _version, shape, dtype, fortran, raw = state
    if not (isinstance(shape, tuple) and len(shape) <= 32
            and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape)) \
            or not isinstance(dtype, _DType):
        raise UnsafeNpyError(f"{where}: malformed array state in the pickle (byte {pos})")
    dt = dtype.numpy(where)
    n = math.prod(shape)  # Python ints: a forged shape cannot overflow
    if dt.kind == "O":
        if not isinstance(raw, list) or len(raw) != n:
            got = len(raw) if isinstance(raw, list) else "no list of"
            raise UnsafeNpyError(f"{where}: object array of shape {shape} with {got} elements (byte {pos})")
        obj.items = raw
    else:
        data = raw.encode("latin-1") if isinstance(raw, str) else raw
        if not isinstance(data, bytes) or len(data) != n * dt.itemsize:
            raise UnsafeNpyError(f"{where}: numeric array of shape {shape} with the wrong byte count (byte {pos})")
        obj.value = np.frombuffer(data, dtype=dt).copy().reshape(shape, order="F" if fortran else "C")
    obj.shape, obj.dtype, obj.fortran = shape, dt, bool(fortran)


class _Resolver:
    """Placeholders resolved to plain values, with the structure's size bounded by the file's.

    ``budget`` counts every element of every list, tuple and object array
    visited: a memo entry referenced twice is counted twice, so a pickle that
    re-uses entries to expand beyond its own size is refused, as are a list
    that contains itself and nesting deeper than :data:`MAX_DEPTH`.
    """

    def __init__(self, where: str, budget: int):
        self.where, self.budget = where, budget
        self.path: set[int] = set()

    def _spend(self, n: int, pos) -> None:
        self.budget -= n
        if self.budget < 0:
            raise UnsafeNpyError(f"{self.where}: memo references at byte {pos} expand the data beyond the file's "
                                 "size (a 'billion laughs' pickle); refused")

    def array(self, a: _Array) -> np.ndarray:
        return self._value(a, 0)

    def _value(self, v, depth: int):
        if v is None or isinstance(v, (bool, int, float, str, bytes)):
            return v
        pos = getattr(v, "pos", "?")
        if not isinstance(v, (_List, _Tuple, _Array)):
            raise UnsafeNpyError(f"{self.where}: unexpected {type(v).__name__} value in the pickle")
        if depth >= MAX_DEPTH:
            raise UnsafeNpyError(f"{self.where}: lists nested deeper than {MAX_DEPTH} (byte {pos}); expected "
                                 "[query, [references]] rows")
        if id(v) in self.path:
            raise UnsafeNpyError(f"{self.where}: a list contains itself (byte {pos}); refused")
        if isinstance(v, _Array):
            if v.shape is None:
                raise UnsafeNpyError(f"{self.where}: an array in the pickle has no data (byte {pos})")
            if v.items is None:
                self._spend(1, pos)
                assert v.value is not None
                return v.value
            self._spend(len(v.items), pos)
            self.path.add(id(v))
            arr: np.ndarray = np.empty(len(v.items), dtype=object)
            for i, x in enumerate(v.items):
                arr[i] = self._value(x, depth + 1)
            self.path.discard(id(v))
            return arr.reshape(v.shape, order="F" if v.fortran else "C")
        self._spend(len(v), pos)
        self.path.add(id(v))
        out = [self._value(x, depth + 1) for x in v]
        self.path.discard(id(v))
        return tuple(out) if isinstance(v, _Tuple) else out
