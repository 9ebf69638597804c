"""VPR-Bench-style datasets: ``ref/`` and ``query/`` image folders and ``ground_truth_new.npy``.

VPR-Bench stores ground truth as an ``(N, 2)`` **object** array of
``[query index, list of matching reference indices]``. Reading it needs
``allow_pickle=True``, and unpickling runs code from the file: **only load a
file you trust, from a path you give explicitly.** This module never looks
for the ``.npy`` on its own; it reads it only from ``ground_truth=`` /
:func:`read_vpr_bench_truth`, and :func:`convert_vpr_bench_truth` writes it
once as a plain ``.npz`` of index arrays (:meth:`~dynlcd.groundtruth.LoopTruth.save`) that the
rest of the project reads with ``allow_pickle=False``.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from dynlcd.datasets.base import DatasetFormatError, natural_key
from dynlcd.datasets.imagefolder import IMAGE_SUFFIXES, ImageSequence, load_truth

__all__ = ["VprBench", "read_vpr_bench_truth", "convert_vpr_bench_truth", "CONVERTED_NAME"]

log = logging.getLogger(__name__)

#: File name of the converted, pickle-free ground truth looked for in the dataset root.
CONVERTED_NAME = "ground_truth.npz"


def read_vpr_bench_truth(path, n_queries: int | None = None, n_references: int | None = None):
    """Read a VPR-Bench ``ground_truth_new.npy`` (UNTRUSTED: unpickles; pass only files you trust).

    Parameters
    ----------
    path : path-like
        The ``.npy`` file, given explicitly by the user.
    n_queries, n_references : int, optional
        Sizes of the query / reference sets (default: from the indices).

    Returns
    -------
    LoopTruth
        ``shape == (n_queries, n_references)``.
    """
    from dynlcd.groundtruth import LoopTruth

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: ground-truth file not found")
    arr = np.load(path, allow_pickle=True)  # explicit user path: see the module docstring
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise DatasetFormatError(f"{path}: expected an (N, 2) array [query, [refs]], got shape {arr.shape}")
    q_list: list[int] = []
    pair_list: list[tuple[int, int]] = []
    for row, (q, refs) in enumerate(arr):
        try:
            q = int(q)
            refs = np.atleast_1d(np.asarray(refs, dtype=np.int64)).ravel()
        except (TypeError, ValueError):
            raise DatasetFormatError(f"{path}, row {row}: expected an integer and a list of integers") from None
        q_list.append(q)
        pair_list.extend((q, int(r)) for r in refs)
    q_idx = np.asarray(q_list)
    if len(np.unique(q_idx)) != len(q_idx):
        raise DatasetFormatError(f"{path}: a query index appears twice")
    pairs = np.asarray(pair_list, dtype=np.int64).reshape(-1, 2)
    nq = int(q_idx.max()) + 1 if n_queries is None else int(n_queries)
    nr = (int(pairs[:, 1].max()) + 1 if len(pairs) else 0) if n_references is None else int(n_references)
    if len(pairs) and (pairs.min() < 0 or pairs[:, 0].max() >= nq or pairs[:, 1].max() >= nr):
        raise DatasetFormatError(f"{path}: indices outside {nq} queries × {nr} references")
    return LoopTruth.from_pairs((nq, nr), pairs, {"source": f"VPR-Bench {path.name}"})


def convert_vpr_bench_truth(path, out, n_queries: int | None = None, n_references: int | None = None) -> Path:
    """Convert a trusted VPR-Bench ``.npy`` once to a plain ``.npz`` (:meth:`~dynlcd.groundtruth.LoopTruth.save`)."""
    truth = read_vpr_bench_truth(path, n_queries, n_references)
    out = Path(out)
    truth.save(out)
    log.info("wrote %s (%d queries, %d pairs)", out, truth.shape[0], len(truth.indices))
    return out


class VprBench:
    """A VPR-Bench dataset folder: query and reference traversals with index ground truth.

    Parameters
    ----------
    root : path-like
        Folder with ``query/`` and ``ref/``.
    ground_truth : path-like or LoopTruth, optional
        A plain ``.npz`` (converted, read without pickle), or the original
        ``ground_truth_new.npy`` (unpickled: pass only a file you trust).
        Default: ``root/ground_truth.npz`` if it exists; otherwise an error
        that says how to convert.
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
            if not conv.is_file():
                raise FileNotFoundError(
                    f"{conv}: no converted ground truth. Pass ground_truth=<path to ground_truth_new.npy> "
                    "(unpickled: only a file you trust) or convert it once with convert_vpr_bench_truth")
            ground_truth = conv
        if hasattr(ground_truth, "has_loop"):
            truth = ground_truth
        elif Path(ground_truth).suffix == ".npy":
            try:
                truth = load_truth(ground_truth)  # a plain matrix needs no pickle
            except DatasetFormatError:
                truth = read_vpr_bench_truth(ground_truth, nq, nr)
        else:
            truth = load_truth(ground_truth)
        if truth.shape != (nq, nr):
            raise DatasetFormatError(
                f"{self.root}: ground truth is {truth.shape[0]}×{truth.shape[1]} but there are {nq} queries and {nr} references")
        self.truth = truth
        self.poses = None

    @staticmethod
    def _names(d: Path):
        if not d.is_dir():
            raise FileNotFoundError(f"{d}: folder not found")
        return sorted((p.name for p in d.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=natural_key)

    def __len__(self) -> int:
        return len(self.query)

    def __getitem__(self, i):
        """Query frame ``i`` (its true reference matches in ``extra["matches"]``)."""
        f = self.query[i]
        f.extra["matches"] = self.truth.matches(f.index)
        return f

    def __repr__(self) -> str:
        return f"VprBench({str(self.root)!r}, queries={len(self.query)}, references={len(self.ref)})"
