"""Candidate retrieval over global descriptors: cosine similarity, temporal exclusion, top-k.

The search follows the book's evaluation convention: query ``i`` may match
database frame ``j`` only when the two are more than ``exclusion`` frames
apart; with ``causal=True`` (the default, an online robot) only earlier frames
are searched, ``j < i - exclusion``.

Exact search is plain numpy. ``backend="faiss"`` uses a FAISS inner-product
index when the ``faiss`` package is installed; it returns the same neighbours
(the exclusion is applied by over-fetching and filtering).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from dynlcd._checks import as_1d, as_2d, check_choice, check_int

__all__ = ["Candidates", "cosine_similarity", "allowed_mask", "search", "faiss_available"]

log = logging.getLogger(__name__)


@dataclass
class Candidates:
    """Ranked candidates of every query.

    Attributes
    ----------
    indices : ndarray, shape (Q, K), int64
        Database frame of each candidate, best first; ``-1`` pads queries
        with fewer than K allowed frames.
    scores : ndarray, shape (Q, K), float64
        Their scores (larger is more similar); ``-inf`` where padded.
    queries : ndarray, shape (Q,), int64
        Frame index of each query.
    """

    indices: np.ndarray
    scores: np.ndarray
    queries: np.ndarray

    def __post_init__(self):
        self.indices = np.asarray(self.indices, dtype=np.int64)
        self.scores = np.asarray(self.scores, dtype=np.float64)
        self.queries = np.asarray(self.queries, dtype=np.int64)
        if self.indices.ndim != 2 or self.scores.shape != self.indices.shape:
            raise ValueError(f"indices/scores: expected equal (Q, K) shapes, got {self.indices.shape}, {self.scores.shape}")
        if self.queries.shape != (len(self.indices),):
            raise ValueError(f"queries: expected shape ({len(self.indices)},), got {self.queries.shape}")

    def __len__(self) -> int:
        return len(self.queries)

    @property
    def best(self) -> tuple[np.ndarray, np.ndarray]:
        """Best candidate and its score per query: ``(Q,)`` int, ``(Q,)`` float."""
        if self.indices.shape[1] == 0:
            return np.full(len(self), -1), np.full(len(self), -np.inf)
        return self.indices[:, 0].copy(), self.scores[:, 0].copy()


def faiss_available() -> bool:
    """Whether the optional ``faiss`` package can be imported."""
    try:
        import faiss  # noqa: F401
    except ImportError:
        return False
    return True


def cosine_similarity(queries: np.ndarray, database: np.ndarray) -> np.ndarray:
    """Cosine similarity of every query row with every database row.

    Parameters
    ----------
    queries : ndarray, shape (Q, D)
    database : ndarray, shape (M, D)

    Returns
    -------
    ndarray, shape (Q, M), float64
        Zero rows have similarity 0 with everything.
    """
    q = as_2d(queries, "queries", dtype=np.float64)
    d = as_2d(database, "database", dtype=np.float64)
    if q.shape[1] != d.shape[1]:
        raise ValueError(f"database: expected {q.shape[1]} columns like queries, got {d.shape[1]}")
    return _unit_rows(q) @ _unit_rows(d).T


def _unit_rows(x: np.ndarray) -> np.ndarray:
    """Rows scaled to unit norm; zero rows stay zero."""
    norms = np.linalg.norm(x, axis=1, keepdims=True)
    return np.divide(x, norms, out=np.zeros_like(x), where=norms > 0)


def allowed_mask(query_ids: np.ndarray, db_ids: np.ndarray, exclusion: int, causal: bool) -> np.ndarray:
    """Which (query, database) pairs may be candidates.

    Returns
    -------
    ndarray, shape (Q, M), bool
        ``j < i - exclusion`` if causal, else ``|i - j| > exclusion``.
    """
    i = np.asarray(query_ids, dtype=np.int64)[:, None]
    j = np.asarray(db_ids, dtype=np.int64)[None, :]
    if causal:
        return j < i - exclusion
    return np.abs(i - j) > exclusion


def _topk(sim: np.ndarray, allowed: np.ndarray, k: int):
    s = np.where(allowed, sim, -np.inf)
    k_eff = min(k, s.shape[1])
    if k_eff == 0:
        return np.full((len(s), k), -1, np.int64), np.full((len(s), k), -np.inf)
    part = np.argpartition(-s, k_eff - 1, axis=1)[:, :k_eff]
    ps = np.take_along_axis(s, part, 1)
    # stable order: score descending, then index ascending
    order = np.lexsort((part, -ps), axis=1)
    idx = np.take_along_axis(part, order, 1)
    sc = np.take_along_axis(ps, order, 1)
    idx = np.where(np.isfinite(sc), idx, -1)
    if k_eff < k:
        idx = np.pad(idx, ((0, 0), (0, k - k_eff)), constant_values=-1)
        sc = np.pad(sc, ((0, 0), (0, k - k_eff)), constant_values=-np.inf)
    return idx.astype(np.int64), sc


def search(descriptors: np.ndarray, *, k: int = 10, exclusion: int = 50, causal: bool = True,
           queries: np.ndarray | None = None, backend: str = "numpy", chunk: int = 2048) -> Candidates:
    """Top-k candidates of each frame of one sequence among the others.

    Parameters
    ----------
    descriptors : ndarray, shape (N, D)
        Global descriptor of every frame, in frame order.
    k : int
        Candidates per query.
    exclusion : int
        Temporal exclusion window (frames).
    causal : bool
        Search only earlier frames (``j < i - exclusion``).
    queries : ndarray of int, optional
        Frame indices to query (default: all frames).
    backend : str
        ``"numpy"`` (exact) or ``"faiss"`` (requires ``faiss``).
    chunk : int
        Queries per block of the similarity matrix (bounds memory).

    Returns
    -------
    Candidates
    """
    d = as_2d(descriptors, "descriptors")  # NaN / inf rows refused: they would score 0.0 silently
    n = len(d)
    qids = np.arange(n) if queries is None else as_1d(queries, "queries", dtype=np.int64)
    if len(qids) and (qids.min() < 0 or qids.max() >= n):
        raise ValueError(f"queries: expected frame indices in [0, {n}), got {qids}")
    k = check_int(k, "k", minimum=1)
    check_choice(backend, "backend", ("numpy", "faiss"))
    if backend == "faiss":
        return _search_faiss(d, qids, k, exclusion, causal)
    all_ids = np.arange(n)
    unit = _unit_rows(d.astype(np.float64))  # once, not per chunk
    idx_out, sc_out = [], []
    for s in range(0, len(qids), chunk):
        q = qids[s:s + chunk]
        sim = unit[q] @ unit.T
        idx, sc = _topk(sim, allowed_mask(q, all_ids, exclusion, causal), k)
        idx_out.append(idx)
        sc_out.append(sc)
    if not idx_out:
        return Candidates(np.zeros((0, k), np.int64), np.zeros((0, k)), qids)
    return Candidates(np.concatenate(idx_out), np.concatenate(sc_out), qids)


def _search_faiss(d: np.ndarray, qids: np.ndarray, k: int, exclusion: int, causal: bool) -> Candidates:
    try:
        import faiss
    except ImportError as exc:
        raise RuntimeError("backend='faiss' needs the faiss package (pip install faiss-cpu)") from exc
    x = _unit_rows(d.astype(np.float32))
    index = faiss.IndexFlatIP(x.shape[1])
    index.add(x)
    n = len(x)
    # over-fetch so that after dropping excluded frames k remain
    fetch = min(n, k + 2 * exclusion + 1)
    idx_out = np.full((len(qids), k), -1, np.int64)
    sc_out = np.full((len(qids), k), -np.inf)
    pending: np.ndarray = np.arange(len(qids))
    while len(pending):
        sims, ids = index.search(x[qids[pending]], fetch)
        still = []
        for row, p in enumerate(pending):
            ok = ids[row] >= 0
            ok &= allowed_mask(qids[p:p + 1], np.maximum(ids[row], 0), exclusion, causal)[0]
            kept_i, kept_s = ids[row][ok], sims[row][ok].astype(np.float64)
            if len(kept_i) >= k or fetch >= n:
                order = np.lexsort((kept_i, -kept_s))[:k]
                idx_out[p, :len(order)] = kept_i[order]
                sc_out[p, :len(order)] = kept_s[order]
            else:
                still.append(p)
        pending = np.array(still, dtype=np.int64)
        fetch = min(n, fetch * 2)
    return Candidates(idx_out, sc_out, qids)
