"""Ground-truth loop closures from poses.

A *true loop* of query frame ``i`` is an earlier (or, symmetric, any) frame
``j`` whose position lies within ``radius`` metres of frame ``i`` and that is
far enough away in time (``min_gap`` frames or seconds). The project's
default convention (the book's "Conventions and choices", ``book/conventions.md``)
is 4 m, more than 50 frames, causal:

.. math:: j \\text{ matches } i \\iff \\lVert p_i - p_j \\rVert \\le 4\\,\\mathrm{m}
          \\;\\wedge\\; j < i - 50 .

Every :class:`LoopTruth` carries the convention that produced it
(its ``convention`` attribute), so a number computed from it can always say
which ground truth it was scored against.

The search is vectorised with a KD-tree (:class:`scipy.spatial.cKDTree`):
KITTI 00 (4,541 frames) takes a few milliseconds.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dynlcd._checks import check_int, check_positive

__all__ = ["LoopTruth", "loop_pairs", "cross_pairs", "aligned_truth", "positions_of", "headings_of"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class LoopTruth:
    """True matches per query, stored as a sparse (CSR) boolean matrix.

    Rows are queries, columns are reference (database) frames. For a single
    sequence both are the frames of that sequence (``shape == (N, N)``); for
    two traversals rows index the query traversal and columns the reference.

    Attributes
    ----------
    shape : tuple of int
        ``(n_queries, n_references)``.
    indptr : ndarray, shape (Q + 1,), int64
        Row pointers: the matches of query ``i`` are
        ``indices[indptr[i]:indptr[i + 1]]``, sorted ascending.
    indices : ndarray, shape (M,), int64
        Reference indices of all true pairs.
    convention : dict
        How the truth was made (source, radius, gap, causal, axes, ...).
    distance : ndarray, shape (M,), float64, optional
        Distance of each pair in metres (pose-based truth only).
    reverse : ndarray, shape (M,), bool, optional
        True where the pair was traversed in opposite directions (heading
        difference above ``convention["reverse_angle_deg"]``); None when
        reverse tagging was not requested.
    """

    shape: tuple[int, int]
    indptr: np.ndarray
    indices: np.ndarray
    convention: Mapping[str, Any] = field(default_factory=dict)
    distance: np.ndarray | None = None
    reverse: np.ndarray | None = None
    #: sorted keys ``row * R + col`` for vectorised membership tests (set in __post_init__)
    _keys: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        q, r = int(self.shape[0]), int(self.shape[1])
        object.__setattr__(self, "shape", (q, r))
        indptr = np.asarray(self.indptr, dtype=np.int64)
        indices = np.asarray(self.indices, dtype=np.int64)
        if indptr.shape != (q + 1,) or indptr[0] != 0 or indptr[-1] != len(indices) or np.any(np.diff(indptr) < 0):
            raise ValueError(f"indptr: expected a non-decreasing (Q+1,)=({q + 1},) array from 0 to {len(indices)}")
        if len(indices) and (indices.min() < 0 or indices.max() >= r):
            raise ValueError(f"indices: expected values in [0, {r}), got [{indices.min()}, {indices.max()}]")
        object.__setattr__(self, "indptr", indptr)
        object.__setattr__(self, "indices", indices)
        object.__setattr__(self, "convention", dict(self.convention))
        rows = np.repeat(np.arange(q, dtype=np.int64), np.diff(indptr))
        keys = rows * max(r, 1) + indices
        if np.any(np.diff(keys) <= 0):
            raise ValueError("indices: expected strictly increasing columns within each row (sorted CSR, no repeats)")
        object.__setattr__(self, "_keys", keys)
        for name in ("distance", "reverse"):
            v = getattr(self, name)
            if v is not None and np.shape(v) != indices.shape:
                raise ValueError(f"{name}: expected shape {indices.shape}, got {np.shape(v)}")

    # -- construction -----------------------------------------------------
    @classmethod
    def from_pairs(cls, shape, pairs, convention: Mapping[str, Any] | None = None, *,
                   distance=None, reverse=None) -> LoopTruth:
        """Build from an ``(M, 2)`` array of ``(query, reference)`` index pairs.

        Duplicates are removed; ``distance``/``reverse`` (per pair) follow the
        same reordering.
        """
        if isinstance(shape, (int, np.integer)):
            shape = (int(shape), int(shape))
        q, r = int(shape[0]), int(shape[1])
        pairs = np.asarray(pairs, dtype=np.int64)
        if pairs.size == 0:
            pairs = np.zeros((0, 2), np.int64)
        if pairs.ndim != 2 or pairs.shape[1] != 2:
            raise ValueError(f"pairs: expected shape (M, 2), got {pairs.shape}")
        if len(pairs) and (pairs[:, 0].min() < 0 or pairs[:, 0].max() >= q):
            raise ValueError(f"pairs: query indices must lie in [0, {q})")
        keys = pairs[:, 0] * max(r, 1) + pairs[:, 1]
        keys, first = np.unique(keys, return_index=True)
        pairs = pairs[first]
        counts = np.bincount(pairs[:, 0], minlength=q) if q else np.zeros(0, np.int64)
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        pick = lambda v: None if v is None else np.asarray(v)[first]  # noqa: E731
        return cls((q, r), indptr, pairs[:, 1], dict(convention or {"source": "pairs"}),
                   distance=pick(distance), reverse=pick(reverse))

    @classmethod
    def from_matrix(cls, matrix, convention: Mapping[str, Any] | None = None) -> LoopTruth:
        """Build from a dense boolean matrix ``(Q, R)``: ``matrix[i, j]`` is True for a match."""
        m = np.asarray(matrix)
        if m.ndim != 2:
            raise ValueError(f"matrix: expected a 2-D boolean array, got shape {m.shape}")
        return cls.from_pairs(m.shape, np.argwhere(m.astype(bool)), convention or {"source": "matrix"})

    # -- queries ----------------------------------------------------------
    @property
    def has_loop(self) -> np.ndarray:
        """``(Q,)`` bool: the query has at least one true match."""
        return np.diff(self.indptr) > 0

    @property
    def n_loop_queries(self) -> int:
        """Number of queries with at least one true match."""
        return int(self.has_loop.sum())

    @property
    def pairs(self) -> np.ndarray:
        """``(M, 2)`` int64 array of ``(query, reference)`` pairs, sorted."""
        rows = np.repeat(np.arange(self.shape[0], dtype=np.int64), np.diff(self.indptr))
        return np.stack([rows, self.indices], axis=1)

    def __len__(self) -> int:
        return self.shape[0]

    def matches(self, i: int) -> np.ndarray:
        """True matches of query ``i``: ``(k,)`` int64 reference indices, ascending."""
        i = int(i)
        if not 0 <= i < self.shape[0]:
            raise IndexError(f"query {i} out of range [0, {self.shape[0]})")
        return self.indices[self.indptr[i]:self.indptr[i + 1]]

    def is_match(self, i, j):
        """Whether reference ``j`` is a true match of query ``i``.

        ``i`` and ``j`` broadcast against each other (scalars or arrays).
        Negative or out-of-range ``j`` (e.g. a ``-1`` "no candidate" padding)
        is never a match. Returns a bool (scalars) or a bool array.
        """
        i_arr, j_arr = np.broadcast_arrays(np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64))
        q, r = self.shape
        if np.any((i_arr < 0) | (i_arr >= q)):
            raise IndexError(f"query index out of range [0, {q})")
        valid = (j_arr >= 0) & (j_arr < r)
        keys = np.asarray(i_arr * max(r, 1) + np.where(valid, j_arr, 0), dtype=np.int64)
        pos = np.asarray(np.searchsorted(self._keys, keys))
        found = np.zeros(keys.shape, dtype=bool)
        inside = pos < len(self._keys)
        found[inside] = self._keys[pos[inside]] == keys[inside]
        found &= valid
        return bool(found) if found.ndim == 0 else found

    def to_matrix(self) -> np.ndarray:
        """Dense ``(Q, R)`` bool matrix (for small sets and plots)."""
        m = np.zeros(self.shape, dtype=bool)
        p = self.pairs
        m[p[:, 0], p[:, 1]] = True
        return m

    @property
    def reverse_only(self) -> np.ndarray | None:
        """``(Q,)`` bool: the query has a loop and every one of its matches is reverse-direction
        (None when reverse tagging was not requested)."""
        if self.reverse is None:
            return None
        rows = self.pairs[:, 0]
        n_rev = np.bincount(rows[self.reverse], minlength=self.shape[0])
        return self.has_loop & (n_rev == np.diff(self.indptr))

    def stats(self) -> dict:
        """Counts: queries, loop queries, pairs and, when tagged, queries with a reverse match
        (``n_reverse_queries``) and with only reverse matches (``n_reverse_only_queries``)."""
        out = dict(n_queries=int(self.shape[0]), n_loop_queries=self.n_loop_queries, n_pairs=int(len(self.indices)))
        if self.reverse is not None:
            rows = self.pairs[:, 0]
            out["n_reverse_queries"] = int(len(np.unique(rows[self.reverse])))
            reverse_only = self.reverse_only
            assert reverse_only is not None  # set whenever reverse is
            out["n_reverse_only_queries"] = int(reverse_only.sum())
        return out

    def describe(self) -> str:
        """One line naming the convention and the counts."""
        conv = ", ".join(f"{k}={v}" for k, v in self.convention.items())
        return f"LoopTruth({conv}; {self.n_loop_queries} of {self.shape[0]} queries have a loop, {len(self.indices)} pairs)"

    __repr__ = describe

    # -- storage ----------------------------------------------------------
    def save(self, path) -> None:
        """Write a plain ``.npz`` (index arrays + the convention as JSON); no pickle.

        Written atomically (``dynlcd._io.atomic_write``: a fresh temporary
        name in the target folder, then a rename), so a planted symlink is
        never followed and a crash never leaves half a file.
        """
        import json
        from pathlib import Path

        from dynlcd._io import atomic_write

        path = Path(path)
        arrays: dict[str, Any] = dict(shape=np.asarray(self.shape, np.int64), indptr=self.indptr,
                                      indices=self.indices,
                                      convention=np.asarray(json.dumps(self.convention, default=str)))
        if self.distance is not None:
            arrays["distance"] = np.asarray(self.distance, np.float64)
        if self.reverse is not None:
            arrays["reverse"] = np.asarray(self.reverse, bool)
        atomic_write(path, writer=lambda fh: np.savez(fh, **arrays))

    @classmethod
    def load(cls, path) -> LoopTruth:
        """Read a file written by :meth:`save` (``allow_pickle=False``), checking every array.

        Raises
        ------
        ValueError
            (``dynlcd.datasets.DatasetFormatError``) naming the file: missing
            or extra arrays, wrong dtypes/shapes, out-of-range indices, or a
            convention that is not a JSON object.
        """
        import json
        import zipfile
        from pathlib import Path

        from dynlcd.datasets.formats import DatasetFormatError
        from dynlcd.datasets.safe_npy import UnsafeNpyError, check_array_file

        path = Path(path)
        try:
            check_array_file(path)
            with np.load(path, allow_pickle=False) as z:
                files = set(z.files)
                need = {"shape", "indptr", "indices", "convention"}
                if not need <= files or not files <= need | {"distance", "reverse"}:
                    raise DatasetFormatError(
                        f"{path}: expected arrays {sorted(need)} (+ distance, reverse), got {sorted(files)}")
                a = {k: z[k] for k in files}
        except DatasetFormatError:
            raise
        except UnsafeNpyError as exc:
            raise DatasetFormatError(str(exc)) from None
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise DatasetFormatError(f"{path}: not a readable LoopTruth .npz ({exc})") from None
        for k in ("shape", "indptr", "indices"):
            if a[k].dtype.kind not in "iu":
                raise DatasetFormatError(f"{path}: {k} has dtype {a[k].dtype}; expected integers")
        if a["shape"].shape != (2,) or (a["shape"] < 0).any():
            raise DatasetFormatError(f"{path}: shape is {a['shape'].tolist()}; expected two sizes >= 0")
        if a["convention"].dtype.kind != "U" or a["convention"].ndim != 0:
            raise DatasetFormatError(f"{path}: convention is not a JSON string")
        try:
            conv = json.loads(str(a["convention"]))
        except ValueError:
            raise DatasetFormatError(f"{path}: convention is not valid JSON") from None
        if not isinstance(conv, dict):
            raise DatasetFormatError(f"{path}: convention is not a JSON object")
        if "distance" in a and (a["distance"].dtype.kind != "f" or not np.isfinite(a["distance"]).all()):
            raise DatasetFormatError(f"{path}: distance must be finite floats")
        if "reverse" in a and a["reverse"].dtype.kind != "b":
            raise DatasetFormatError(f"{path}: reverse must be booleans")
        try:
            n_rows, n_cols = (int(v) for v in a["shape"])
            return cls((n_rows, n_cols), a["indptr"], a["indices"], conv,
                       distance=a.get("distance"), reverse=a.get("reverse"))
        except ValueError as exc:
            raise DatasetFormatError(f"{path}: {exc}") from None


def positions_of(poses, axes=None) -> np.ndarray:
    """Positions from poses ``(N, 4, 4)`` / ``(N, 3, 4)`` or positions ``(N, D)``.

    Parameters
    ----------
    poses : array_like
        ``(N, 4, 4)`` or ``(N, 3, 4)`` homogeneous poses (translation in the
        last column), or ``(N, 2)`` / ``(N, 3)`` positions.
    axes : sequence of int, optional
        Coordinates to keep, e.g. ``(0, 2)`` for the ground plane of KITTI's
        camera frame (y points down) or ``(0, 1)`` for a LiDAR/world frame.

    Returns
    -------
    ndarray, shape (N, len(axes)), float64
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 3 and p.shape[1:] in ((4, 4), (3, 4)):
        xyz = p[:, :3, 3]
    elif p.ndim == 2 and p.shape[1] in (2, 3):
        xyz = p
    else:
        raise ValueError(f"poses: expected shape (N, 4, 4), (N, 3, 4), (N, 3) or (N, 2), got {p.shape}")
    if axes is not None:
        axes = tuple(int(a) for a in axes)
        if not axes or any(a < 0 or a >= xyz.shape[1] for a in axes):
            raise ValueError(f"axes: expected indices into {xyz.shape[1]} coordinates, got {axes}")
        xyz = xyz[:, axes]
    if not np.all(np.isfinite(xyz)):
        raise ValueError("poses: positions contain NaN or inf")
    if xyz.size and np.abs(xyz).max() > MAX_POSITION_M:
        k = int(np.flatnonzero((np.abs(xyz) > MAX_POSITION_M).any(axis=1))[0])
        raise ValueError(f"poses: position {k} is {xyz[k].tolist()}; expected metres within {MAX_POSITION_M:g} "
                         "(beyond the Earth's size: a misread file or wrong units)")
    return np.ascontiguousarray(xyz)


#: Largest position coordinate (m) accepted: beyond the Earth's size, the sign of a misread file.
MAX_POSITION_M = 1e8


def headings_of(poses, forward_axis: int = 2) -> np.ndarray:
    """Unit heading vectors ``(N, 3)`` (or ``(N, D)`` for positions).

    For poses, the heading is the sensor's forward axis in the world: column
    ``forward_axis`` of the rotation (2 = camera z for KITTI camera-frame
    poses, 0 = LiDAR x for LiDAR-frame poses). For positions it is the
    direction of motion (central differences); frames that do not move get a
    zero vector and are never tagged reverse.
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim == 3 and p.shape[1:] in ((4, 4), (3, 4)):
        if forward_axis not in (0, 1, 2):
            raise ValueError(f"forward_axis: expected 0, 1 or 2, got {forward_axis}")
        h = p[:, :3, forward_axis]
    else:
        x = positions_of(p)
        h = np.gradient(x, axis=0) if len(x) > 1 else np.zeros_like(x)
    n = np.linalg.norm(h, axis=1, keepdims=True)
    return np.divide(h, n, out=np.zeros_like(h), where=n > 1e-12)


def _check_number(name: str, v) -> None:
    """Refuse a non-number, bool, NaN, inf or negative value for ``name`` (:func:`dynlcd._checks.check_positive`)."""
    check_positive(v, name, allow_zero=True)


def _gap_ok(i, j, min_gap, times, causal):
    """Temporal test for pairs (i query, j reference) of one sequence."""
    if times is None:
        d = i - j
    else:
        d = times[i] - times[j]
    return d > min_gap if causal else np.abs(d) > min_gap


def loop_pairs(poses, radius: float = 4.0, min_gap: float = 50, causal: bool = True, *,
               gap_unit: str = "frames", times=None, frame_ids=None, axes=None,
               reverse_angle: float | None = None, forward_axis: int = 2) -> LoopTruth:
    """True loop pairs of one sequence from its poses.

    Parameters
    ----------
    poses : array_like
        ``(N, 4, 4)`` poses (KITTI camera frame by default), or ``(N, 3)`` /
        ``(N, 2)`` positions, in metres.
    radius : float
        Frames ``i, j`` can match when their distance is ``<= radius`` metres.
    min_gap : float
        Minimum temporal separation, strictly exceeded: in frames
        (``i - j > min_gap``) or, with ``gap_unit="seconds"``, in seconds
        (``times[i] - times[j] > min_gap``).
    causal : bool
        True (default): query ``i`` sees only earlier frames ``j`` with
        ``i - j > min_gap`` (online loop closure). False: symmetric, any
        ``j`` with ``|i - j| > min_gap``.
    gap_unit : {"frames", "seconds"}
    times : array_like, shape (N,), optional
        Timestamps in seconds; required for ``gap_unit="seconds"``.
    frame_ids : array_like, shape (N,), int, optional
        The dataset's own frame numbers, when rows skip frames (KITTI-360's
        posed frames): the frame gap is then ``frame_ids[i] - frame_ids[j]``.
    axes : sequence of int, optional
        Coordinates used for the distance; default all (3-D for poses).
        ``(0, 2)`` gives ground-plane distance for KITTI camera-frame poses.
    reverse_angle : float, optional
        When given (degrees), tag each pair whose headings differ by more
        than this angle as a reverse-direction revisit
        (``LoopTruth.reverse``).
    forward_axis : int
        Rotation column used as heading for reverse tagging (2 = camera z;
        0 = LiDAR x). Positions use the direction of motion instead.

    Returns
    -------
    LoopTruth
        ``shape == (N, N)``; ``convention`` records every parameter above.

    Examples
    --------
    >>> import numpy as np
    >>> xy = np.c_[np.cos(np.linspace(0, 2 * np.pi, 200)), np.sin(np.linspace(0, 2 * np.pi, 200))] * 30
    >>> gt = loop_pairs(xy, radius=4.0, min_gap=50)
    >>> bool(gt.has_loop[-1]), bool(gt.is_match(199, 0))
    (True, True)
    """
    if gap_unit not in ("frames", "seconds"):
        raise ValueError(f"gap_unit: expected 'frames' or 'seconds', got {gap_unit!r}")
    _check_number("radius", radius)
    _check_number("min_gap", min_gap)
    x = positions_of(poses, axes)
    n = len(x)
    t = None
    if gap_unit == "seconds":
        if times is None:
            raise ValueError("times: required when gap_unit='seconds'")
        t = np.asarray(times, dtype=np.float64)
        if t.shape != (n,):
            raise ValueError(f"times: expected shape ({n},), got {t.shape}")
        if not np.isfinite(t).all():
            raise ValueError("times: contain NaN or inf")
        if n > 1 and np.any(np.diff(t) < 0):
            k = int(np.flatnonzero(np.diff(t) < 0)[0]) + 1
            raise ValueError(f"times: expected timestamps in frame order (non-decreasing), but times[{k}] = {t[k]:g} "
                             f"< times[{k - 1}] = {t[k - 1]:g}")
    else:
        if times is not None:
            log.debug("times given but gap_unit='frames'; times ignored")
        if frame_ids is not None:
            t = np.asarray(frame_ids, dtype=np.int64)
            if t.shape != (n,):
                raise ValueError(f"frame_ids: expected shape ({n},), got {t.shape}")
            if n > 1 and np.any(np.diff(t) <= 0):
                raise ValueError("frame_ids: expected strictly increasing frame numbers")

    convention = dict(source="poses", radius=float(radius), min_gap=float(min_gap), gap_unit=gap_unit,
                      causal=bool(causal), dims=int(x.shape[1]), frame_ids=frame_ids is not None,
                      axes=None if axes is None else list(int(a) for a in axes),
                      reverse_angle_deg=None if reverse_angle is None else float(reverse_angle))

    from scipy.spatial import cKDTree

    if n > 1:
        ij = cKDTree(x).query_pairs(float(radius), output_type="ndarray").astype(np.int64)
    else:
        ij = np.zeros((0, 2), np.int64)
    # query_pairs gives a < b; the query is the later frame (b), the match the earlier (a).
    later, earlier = ij[:, 1], ij[:, 0]
    if causal:
        q, r = later, earlier
    else:
        q, r = np.concatenate([later, earlier]), np.concatenate([earlier, later])
    keep = _gap_ok(q, r, min_gap, t, causal)
    q, r = q[keep], r[keep]
    dist = np.linalg.norm(x[q] - x[r], axis=1)
    rev = None
    if reverse_angle is not None:
        h = headings_of(poses, forward_axis)
        cos = np.einsum("ij,ij->i", h[q], h[r])
        moving = (np.linalg.norm(h[q], axis=1) > 0) & (np.linalg.norm(h[r], axis=1) > 0)
        rev = moving & (cos < np.cos(np.deg2rad(reverse_angle)))
    return LoopTruth.from_pairs((n, n), np.stack([q, r], axis=1), convention, distance=dist, reverse=rev)


def cross_pairs(query_poses, reference_poses, radius: float = 4.0, *, axes=None) -> LoopTruth:
    """True matches between two traversals: reference frames within ``radius`` of each query.

    No temporal gap applies (the traversals are different runs).

    Parameters
    ----------
    query_poses, reference_poses : array_like
        Poses ``(Q, 4, 4)`` / ``(R, 4, 4)`` or positions ``(Q, D)`` / ``(R, D)``
        in one common frame.
    radius : float
        Match radius in metres (inclusive).

    Returns
    -------
    LoopTruth
        ``shape == (Q, R)``.
    """
    from scipy.spatial import cKDTree

    _check_number("radius", radius)
    xq, xr = positions_of(query_poses, axes), positions_of(reference_poses, axes)
    if xq.shape[1] != xr.shape[1]:
        raise ValueError(f"query and reference dimensions differ: {xq.shape[1]} vs {xr.shape[1]}")
    lists = cKDTree(xr).query_ball_point(xq, float(radius)) if len(xr) and len(xq) else [[] for _ in xq]
    q = np.repeat(np.arange(len(xq)), [len(m) for m in lists])
    r = np.fromiter((j for m in lists for j in m), dtype=np.int64, count=len(q))
    conv = dict(source="cross_poses", radius=float(radius), dims=int(xq.shape[1]),
                axes=None if axes is None else list(axes))
    dist = np.linalg.norm(xq[q] - xr[r], axis=1) if len(q) else np.zeros(0)
    return LoopTruth.from_pairs((len(xq), len(xr)), np.stack([q, r], axis=1), conv, distance=dist)


def aligned_truth(n_queries: int, n_references: int | None = None, tolerance: int = 0) -> LoopTruth:
    """Truth of frame-aligned traversals (Nordland-style: same index, same place).

    Query ``i`` matches references ``i - tolerance … i + tolerance``.

    Parameters
    ----------
    n_queries : int
    n_references : int, optional
        Defaults to ``n_queries``.
    tolerance : int
        Frames of slack either side (0: only the same index).
    """
    n_references = n_queries if n_references is None else n_references
    for name, v in (("n_queries", n_queries), ("n_references", n_references), ("tolerance", tolerance)):
        check_int(v, name, minimum=0)
    if tolerance < 0:
        raise ValueError(f"tolerance: expected >= 0, got {tolerance}")
    i = np.repeat(np.arange(n_queries), 2 * tolerance + 1)
    j = i + np.tile(np.arange(-tolerance, tolerance + 1), n_queries)
    ok = (j >= 0) & (j < n_references)
    conv = dict(source="aligned", tolerance=int(tolerance))
    return LoopTruth.from_pairs((n_queries, n_references), np.stack([i[ok], j[ok]], axis=1), conv)
