"""VPR-Bench-style datasets: ``ref/`` and ``query/`` image folders and ``ground_truth_new.npy``.

VPR-Bench stores ground truth as an ``(N, 2)`` **object** array of
``[query index, list of matching reference indices]``, i.e. a pickle inside
the ``.npy``. This module **never unpickles**: :func:`read_vpr_bench_truth`
parses that pickle as data (:mod:`dynlcd.datasets.safe_npy`: only numbers
and lists are accepted; any other object, e.g. a crafted file that asks for
``os.system``, is refused with an error naming the file). Every row is
checked: one row per query ``0 … N-1``, integer indices in range, no
repeats. :func:`convert_vpr_bench_truth` (also ``python -m
dynlcd.datasets.vprbench IN.npy OUT.npz``) writes it once as a plain ``.npz``
of index arrays (:meth:`~dynlcd.groundtruth.LoopTruth.save`).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from dynlcd.datasets.base import natural_key
from dynlcd.datasets.formats import DatasetFormatError
from dynlcd.datasets.imagefolder import IMAGE_SUFFIXES, ImageSequence, load_truth
from dynlcd.datasets.safe_npy import (
    UnsafeNpyError,
    check_array_file,
    read_npy_header,
    read_object_npy,
)

__all__ = ["VprBench", "read_vpr_bench_truth", "convert_vpr_bench_truth", "CONVERTED_NAME", "main"]

log = logging.getLogger(__name__)

#: File name of the converted, pickle-free ground truth looked for in the dataset root.
CONVERTED_NAME = "ground_truth.npz"

CONVERT_HINT = "convert it to a plain .npz with `python -m dynlcd.datasets.vprbench IN.npy OUT.npz`"


def _as_index(v, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise DatasetFormatError(f"{where}: {v!r} is not an integer index")
    if isinstance(v, (float, np.floating)) and not (np.isfinite(v) and float(v).is_integer()):
        raise DatasetFormatError(f"{where}: {v!r} is not an integer index")
    return int(v)


def _as_refs(v, where: str) -> list[int]:
    if isinstance(v, np.ndarray):
        if v.dtype.kind not in "iuf" or v.ndim > 1:
            raise DatasetFormatError(f"{where}: reference list has dtype {v.dtype}, shape {v.shape}; expected integers")
        v = v.ravel().tolist()
    elif not isinstance(v, (list, tuple)):
        v = [v]
    return [_as_index(r, where) for r in v]


def read_vpr_bench_truth(path, n_queries: int | None = None, n_references: int | None = None):
    """Read a VPR-Bench ``ground_truth_new.npy`` without unpickling it.

    Parameters
    ----------
    path : path-like
        The ``.npy`` file: an ``(N, 2)`` object array ``[query, [refs]]``
        (parsed as data), or an ``(N, 2)`` numeric array of one reference per
        query.
    n_queries, n_references : int, optional
        Sizes of the query / reference sets (default: from the indices). With
        ``n_queries``, the file must have exactly one row for each query.

    Returns
    -------
    LoopTruth
        ``shape == (n_queries, n_references)``.

    Raises
    ------
    DatasetFormatError
        A file that is not this layout, holds other pickled objects, or has a
        missing, repeated, non-integer or out-of-range index (names the row).
    """
    from dynlcd.groundtruth import LoopTruth

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: ground-truth file not found")
    try:
        header, _ = read_npy_header(path)
        if header["descr"] == np.dtype(object):
            arr = read_object_npy(path)
        else:
            check_array_file(path)
            arr = np.load(path, allow_pickle=False)
    except UnsafeNpyError as exc:
        raise DatasetFormatError(f"{exc}; {CONVERT_HINT} only if it is this layout, else export it yourself "
                                 "as a 0/1 match matrix .npy") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise DatasetFormatError(f"{path}: expected an (N, 2) array [query, [refs]], got shape {arr.shape}")
    if arr.dtype != object and arr.dtype.kind not in "iuf":
        raise DatasetFormatError(f"{path}: dtype {arr.dtype}; expected [query, [refs]] integers")
    # one row per query: the row count bounds every query index (nothing is sized by a forged index)
    if n_queries is not None and int(n_queries) != len(arr):
        raise DatasetFormatError(f"{path}: {len(arr)} rows for {int(n_queries)} queries (expected one row per query)")
    q_list: list[int] = []
    pair_list: list[tuple[int, int]] = []
    first_row: dict[int, int] = {}
    for row, (q, refs) in enumerate(arr):
        where = f"{path}, row {row}"
        q = _as_index(q, where + " (query)")
        if q in first_row:
            raise DatasetFormatError(f"{where}: query {q} appears twice (first in row {first_row[q]})")
        first_row[q] = row
        q_list.append(q)
        pair_list.extend((q, r) for r in _as_refs(refs, where + " (references)"))
    if not q_list:
        raise DatasetFormatError(f"{path}: no rows; expected one row per query")
    q_idx = np.asarray(q_list)
    pairs = np.asarray(pair_list, dtype=np.int64).reshape(-1, 2)
    nq = len(arr) if n_queries is None else int(n_queries)
    nr = (int(pairs[:, 1].max()) + 1 if len(pairs) else 0) if n_references is None else int(n_references)
    if q_idx.min() < 0 or q_idx.max() >= nq:
        bad = int(np.flatnonzero((q_idx < 0) | (q_idx >= nq))[0])
        raise DatasetFormatError(f"{path}, row {bad}: query {q_idx[bad]} outside the {nq} queries "
                                 f"(one row per query 0 .. {nq - 1})")
    if len(q_idx) != nq:  # unreachable: nq is the row count and the queries are distinct and in range
        raise DatasetFormatError(f"{path}: {len(q_idx)} rows for {nq} queries (expected one row per query)")
    if len(pairs) and (pairs[:, 1].min() < 0 or pairs[:, 1].max() >= nr):
        k = int(np.flatnonzero((pairs[:, 1] < 0) | (pairs[:, 1] >= nr))[0])
        raise DatasetFormatError(f"{path}, row {first_row[int(pairs[k, 0])]}: reference {pairs[k, 1]} outside "
                                 f"the {nr} references")
    return LoopTruth.from_pairs((nq, nr), pairs, {"source": f"VPR-Bench {path.name}"})


def _check_convert_args(path, out, n_queries, n_references) -> Path:
    """The converter's arguments, before the file is parsed: sizes >= 1, an ``.npz`` out that is not the input,
    not a folder, and not a file this project did not write."""
    from dynlcd._checks import check_int
    from dynlcd.groundtruth import LoopTruth

    for v, what in ((n_queries, "--queries (n_queries)"), (n_references, "--references (n_references)")):
        if v is not None:
            check_int(v, what, minimum=1, maximum=MAX_INDEX)
    out = Path(out)
    if out.suffix != ".npz":
        raise ValueError(f"out: {out} must end in .npz")
    if out.is_dir() or out.is_symlink():
        raise ValueError(f"out: {out} is a {'symlink' if out.is_symlink() else 'folder'}; give a new .npz file name")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"out: {out.parent} is not a folder")
    if Path(path).exists() and out.exists() and out.resolve() == Path(path).resolve():
        raise ValueError(f"out: {out} is the input file")
    if out.exists():
        try:
            LoopTruth.load(out)
        except Exception:  # anything but a readable LoopTruth file is someone else's
            raise ValueError(f"out: {out} exists and is not a ground-truth file this converter wrote; "
                             "not overwritten (give a new name)") from None
    return out


#: Largest query or reference count accepted (indices are int64; this is far beyond any dataset).
MAX_INDEX = 10**9


def convert_vpr_bench_truth(path, out, n_queries: int | None = None, n_references: int | None = None) -> Path:
    """Convert a VPR-Bench ``.npy`` once to a plain ``.npz`` (:meth:`~dynlcd.groundtruth.LoopTruth.save`), without unpickling.

    ``out`` must be a new ``.npz`` name or a ground-truth file written by this
    converter (replaced); anything else is refused before the input is read.
    """
    out = _check_convert_args(path, out, n_queries, n_references)
    truth = read_vpr_bench_truth(path, n_queries, n_references)
    truth.save(out)
    log.info("wrote %s (%d queries, %d pairs)", out, truth.shape[0], len(truth.indices))
    return out


def main(argv=None) -> int:
    """``python -m dynlcd.datasets.vprbench IN.npy OUT.npz [--queries N --references M]``."""
    ap = argparse.ArgumentParser(prog="python -m dynlcd.datasets.vprbench",
                                 description="Convert VPR-Bench ground_truth_new.npy to a plain .npz (no unpickling).")
    ap.add_argument("npy")
    ap.add_argument("out")
    ap.add_argument("--queries", type=int, default=None)
    ap.add_argument("--references", type=int, default=None)
    args = ap.parse_args(argv)
    try:
        out = convert_vpr_bench_truth(args.npy, args.out, args.queries, args.references)
    except (ValueError, OSError) as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 1
    sys.stdout.write(f"{out}\n")
    return 0


class VprBench:
    """A VPR-Bench dataset folder: query and reference traversals with index ground truth.

    Parameters
    ----------
    root : path-like
        Folder with ``query/`` and ``ref/``.
    ground_truth : path-like or LoopTruth, optional
        A plain ``.npz`` (converted), a 0/1 matrix ``.npy``, or the original
        ``ground_truth_new.npy`` (parsed without unpickling). Default:
        ``root/ground_truth.npz`` if it exists, else ``root/ground_truth_new.npy``.
    gray : bool or None
        Passed to both :class:`ImageSequence`.

    Attributes
    ----------
    query, ref : ImageSequence
    truth : LoopTruth
        ``(len(query), len(ref))``; ``truth.matches(i)`` are the reference
        indices matching query ``i``.
    poses : None
    """

    def __init__(self, root, ground_truth=None, *, gray: bool | None = None, query: str = "query", ref: str = "ref"):
        self.root = Path(root).expanduser()
        self.query = ImageSequence(self.root / query, gray=gray, names=self._names(self.root / query))
        self.ref = ImageSequence(self.root / ref, gray=gray, names=self._names(self.root / ref))
        nq, nr = len(self.query), len(self.ref)
        if ground_truth is None:
            conv = self.root / CONVERTED_NAME
            orig = self.root / "ground_truth_new.npy"
            if not conv.is_file() and not orig.is_file():
                raise FileNotFoundError(f"{conv}: no ground truth (neither {CONVERTED_NAME} nor {orig.name} in {self.root})")
            ground_truth = conv if conv.is_file() else orig
        if hasattr(ground_truth, "has_loop"):
            truth = ground_truth
        elif Path(ground_truth).suffix == ".npy" and _is_pairs_npy(Path(ground_truth)):
            truth = read_vpr_bench_truth(ground_truth, nq, nr)  # [query, [refs]] rows, never unpickled
        else:
            truth = load_truth(ground_truth)  # plain .npz or 0/1 matrix
        if truth.shape != (nq, nr):
            raise DatasetFormatError(
                f"{self.root}: ground truth is {truth.shape[0]}×{truth.shape[1]} but there are {nq} queries and {nr} references")
        self.truth = truth
        self.poses = None

    @staticmethod
    def _names(d: Path):
        if not d.is_dir():
            raise FileNotFoundError(f"{d}: folder not found")
        names = sorted((p.name for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=natural_key)
        if not names:
            raise DatasetFormatError(f"{d}: no image files ({', '.join(IMAGE_SUFFIXES)})")
        return names

    def __len__(self) -> int:
        return len(self.query)

    def __getitem__(self, i):
        """Query frame ``i`` (its true reference matches in ``extra["matches"]``)."""
        f = self.query[i]
        f.extra["matches"] = self.truth.matches(f.index)
        return f

    def __repr__(self) -> str:
        return f"VprBench({str(self.root)!r}, queries={len(self.query)}, references={len(self.ref)})"


def _is_pairs_npy(path: Path) -> bool:
    """An ``.npy`` holding VPR-Bench rows (object array, or numeric ``(N, 2)``), not a match matrix."""
    if not path.is_file():
        return False
    try:
        header, _ = read_npy_header(path)
    except UnsafeNpyError:
        return True  # let the reader name what is wrong
    return header["descr"] == np.dtype(object)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
