"""The one set of array and argument validators every module uses.

Each check raises with the argument's name, what was expected and what was
given, e.g. ``ValueError("D: expected shape (m, n), got (3,)")``. A wrong
dtype kind is a ``TypeError``; everything else is a ``ValueError``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

__all__ = [
    "as_array",
    "as_1d",
    "as_2d",
    "as_transform",
    "check_rigid",
    "check_positive",
    "check_fraction",
    "check_int",
    "check_choice",
]


def _shape_text(shape: Sequence[int | None] | None, ndim: int | None, letters: str = "NDKLM") -> str:
    if shape is not None:
        names = iter(letters)
        return "(" + ", ".join(str(s) if s is not None else next(names, "?") for s in shape) + ("," if len(shape) == 1 else "") + ")"
    return f"{ndim}-D"


def as_array(x: Any, name: str, *, ndim: int | None = None, shape: Sequence[int | None] | None = None,
             dtype: Any = None, kinds: str = "fiub", finite: bool = True, letters: str = "NDKLM") -> np.ndarray:
    """``x`` as an array after checking its shape, dtype kind and values.

    Parameters
    ----------
    x : array_like
    name : str
        The argument's name, for the error message.
    ndim : int, optional
        Required number of dimensions (implied by ``shape``).
    shape : sequence of int or None, optional
        Required shape; ``None`` entries match any length.
    dtype : numpy dtype, optional
        Convert to this dtype after the checks (``None`` keeps the input's).
    kinds : str
        Allowed ``dtype.kind`` letters of the input (default numeric or bool).
    finite : bool
        Refuse NaN and infinite values.
    letters : str
        Names of the free axes in the message, in order (``"P"`` gives
        ``expected shape (P, 2)``).

    Returns
    -------
    ndarray
    """
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as e:  # ragged nested sequences
        raise ValueError(f"{name}: expected an array, got {type(x).__name__} ({e})") from None
    if arr.dtype.kind not in kinds:
        kind_text = {"f": "a float dtype", "b": "a bool dtype", "u": "an unsigned integer dtype",
                     "iu": "an integer dtype", "ui": "an integer dtype"}.get(kinds, "a numeric dtype")
        raise TypeError(f"{name}: expected {kind_text}, got {arr.dtype}")
    if shape is not None:
        ndim = len(shape)
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name}: expected shape {_shape_text(shape, ndim, letters)}, got {arr.shape}")
    if shape is not None:
        for want, got in zip(shape, arr.shape, strict=True):
            if want is not None and want != got:
                raise ValueError(f"{name}: expected shape {_shape_text(shape, ndim, letters)}, got {arr.shape}")
    if finite and arr.dtype.kind in "fc" and not np.isfinite(arr).all():
        raise ValueError(f"{name}: contains NaN or infinite values")
    if dtype is not None:
        arr = arr.astype(dtype, copy=False)
    return arr


def as_1d(x: Any, name: str, *, n: int | None = None, dtype: Any = None, finite: bool = True) -> np.ndarray:
    """A 1-D array, of length ``n`` when given (see :func:`as_array`)."""
    return as_array(x, name, shape=(n,), dtype=dtype, finite=finite)


def as_2d(x: Any, name: str, *, rows: int | None = None, cols: int | None = None, dtype: Any = None,
          finite: bool = True) -> np.ndarray:
    """A 2-D array of shape ``(rows, cols)`` (``None`` matches any; see :func:`as_array`)."""
    return as_array(x, name, shape=(rows, cols), dtype=dtype, finite=finite)


def as_transform(T: Any, name: str, *, error: type[Exception] = ValueError) -> np.ndarray:
    """A finite ``(4, 4)`` float64 homogeneous transform; a ``(3, 4)`` one gets the row ``[0, 0, 0, 1]``.

    ``error`` is the exception raised (a subclass of ``ValueError``, e.g. a
    file-format error naming the file and line in ``name``).
    """
    try:
        M = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{name}: expected a (4, 4) or (3, 4) numeric transform, got {type(T).__name__}") from None
    if M.shape == (3, 4):
        M = np.vstack([M, [0.0, 0.0, 0.0, 1.0]])
    if M.shape != (4, 4):
        raise error(f"{name}: expected shape (4, 4) or (3, 4), got {M.shape}")
    if not np.isfinite(M).all():
        raise error(f"{name}: contains NaN or infinite values")
    return M


def check_rigid(T: Any, name: str, *, tol: float = 1e-5, error: type[Exception] = ValueError) -> np.ndarray:
    """A rigid transform (rotation with det +1 and a translation), as ``(4, 4)`` float64.

    Parameters
    ----------
    T : array_like, shape (4, 4) or (3, 4)
    name : str
        The argument (or file and line) for the message.
    tol : float
        Tolerance on the last row ``[0, 0, 0, 1]`` and on ``max |R^T R - I|``.
    error : exception class
        Raised instead of ``ValueError`` (e.g. ``DatasetFormatError``).

    Examples
    --------
    >>> check_rigid(np.eye(4)[:3], "pose").shape
    (4, 4)
    """
    M = as_transform(T, name, error=error)
    if np.abs(M[3] - [0.0, 0.0, 0.0, 1.0]).max() > tol:
        raise error(f"{name}: last row is {M[3].tolist()}, expected [0, 0, 0, 1]")
    R = M[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    if err > tol:
        kind = "singular" if abs(det) < 1e-9 else "not orthonormal"
        raise error(f"{name}: not a rigid transform: the rotation is {kind} (max |R^T R - I| = {err:.3g} > {tol:g}, "
                    f"det R = {det:.6f}); expected a rotation")
    if det < 0:
        raise error(f"{name}: not a rigid transform: the rotation is a reflection (det R = {det:.3g}); "
                    "expected det R = +1")
    return M


def _real(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}: expected a real number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: expected a finite number, got {v}")
    return v


def check_positive(value: Any, name: str, *, allow_zero: bool = False) -> float:
    """A finite real ``> 0`` (``>= 0`` with ``allow_zero``), as float."""
    v = _real(value, name)
    if v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name}: expected a finite number {'>=' if allow_zero else '>'} 0, got {v}")
    return v


def check_fraction(value: Any, name: str, *, open_low: bool = False, open_high: bool = False) -> float:
    """A finite real in ``[0, 1]`` (ends excluded on request), as float."""
    v = _real(value, name)
    lo_ok = v > 0 if open_low else v >= 0
    hi_ok = v < 1 if open_high else v <= 1
    if not (lo_ok and hi_ok):
        interval = ("(" if open_low else "[") + "0, 1" + (")" if open_high else "]")
        raise ValueError(f"{name}: expected a number in {interval}, got {v}")
    return v


def check_int(value: Any, name: str, *, minimum: int | None = None, maximum: int | None = None) -> int:
    """An integer (bool refused) within the optional bounds, as int."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name}: expected an integer, got {type(value).__name__} {value!r}")
    v = int(value)
    if (minimum is not None and v < minimum) or (maximum is not None and v > maximum):
        lo = "-inf" if minimum is None else minimum
        hi = "inf" if maximum is None else maximum
        raise ValueError(f"{name}: expected an integer in [{lo}, {hi}], got {v}")
    return v


def check_choice(value: Any, name: str, choices: Iterable[Any]) -> Any:
    """``value`` if it is one of ``choices``."""
    options = list(choices)
    if value not in options:
        raise ValueError(f"{name}: expected one of {options}, got {value!r}")
    return value
