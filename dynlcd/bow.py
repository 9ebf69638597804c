"""Incremental bag of visual words, as in RTAB-Map (Labbé & Michaud).

The vocabulary starts empty and grows online: each descriptor of a new image
is compared with the existing words; if its nearest word passes the nearest-
neighbour distance-ratio (NNDR) test ``d1 < nndr * d2`` it is quantised to that
word, otherwise it becomes a new word. Words are indexed for exact nearest-
neighbour search: exact brute force with BLAS (default; in 64-D a KD-tree
visits most leaves anyway) or a :class:`scipy.spatial.cKDTree` rebuilt when the
words added since the last build exceed ``rebuild_every``, the newest words
searched by brute force meanwhile. (RTAB-Map uses FLANN's randomised
KD-trees, approximate and seeded at random; we keep the search exact so runs
are repeatable.) As with RTAB-Map's
``Kp/NewWordsComparedTogether``, the new words of one image are also compared
with each other.

A location's signature is its bag of words (word ids and counts).
:func:`similarity` scores a query signature against many signatures:

- ``"tfidf"`` (RTAB-Map's ``Kp/TfIdfLikelihoodUsed = true``, its default):
  ``s_j = sum_{w in q} (n_jw / n_j) log(N / N_w)``, with ``n_jw`` the count of
  word w in location j, ``n_j`` the size of j's signature, ``N`` the number of
  locations searched and ``N_w`` how many of them contain w;
- ``"pairs"`` (RTAB-Map's original score): ``N_pair / max(n_q, n_j)``, with
  ``N_pair = sum_w min(n_qw, n_jw)``;
- ``"cosine"``: cosine of the tf-idf vectors, in [0, 1].

RTAB-Map constants quoted here are from its ``Parameters.h`` defaults
(``Kp/NndrRatio = 0.8``, ``Kp/MaxFeatures = 500``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

__all__ = ["Vocabulary", "Signature", "similarity", "SIMILARITIES"]

log = logging.getLogger(__name__)

SIMILARITIES = ("tfidf", "pairs", "cosine")


@dataclass(frozen=True)
class Signature:
    """Bag of words of one location.

    Attributes
    ----------
    words : ndarray, shape (K,), int64
        Sorted unique word ids.
    counts : ndarray, shape (K,), int64
        How often each word occurs (>= 1).
    """

    words: np.ndarray
    counts: np.ndarray

    @classmethod
    def from_ids(cls, ids: np.ndarray) -> Signature:
        """Build from the (possibly repeated) word ids of an image's descriptors; ``-1`` is ignored."""
        ids = np.asarray(ids, dtype=np.int64)
        ids = ids[ids >= 0]
        w, c = np.unique(ids, return_counts=True)
        return cls(w, c.astype(np.int64))

    @property
    def size(self) -> int:
        """Number of words with repetition (``n_j``)."""
        return int(self.counts.sum())

    def __len__(self) -> int:
        return len(self.words)


class Vocabulary:
    """Incremental visual vocabulary with an NNDR test.

    Parameters
    ----------
    dim : int
        Descriptor size.
    nndr : float
        Ratio of the distances to the nearest and second-nearest word below
        which a descriptor is quantised to the nearest word (RTAB-Map
        ``Kp/NndrRatio`` = 0.8).
    squared : bool
        Apply the ratio to squared L2 distances. RTAB-Map compares the
        distances its FLANN index returns, which for L2 are squared, so
        ``nndr = 0.8`` there is ``sqrt(0.8) = 0.89`` on plain distances (our
        reading of its ``VWDictionary``); False tests plain distances (Lowe).
    index : {"brute", "kdtree"}
        Exact 2-NN search: BLAS brute force over all words (fast for 64-D,
        where KD-trees degrade), or a :class:`scipy.spatial.cKDTree` over the
        words present at the last rebuild plus brute force over newer ones.
    rebuild_every : int
        ("kdtree") rebuild the tree when this many words were added since.
    compare_new_together : bool
        Compare the new words of one image with each other (RTAB-Map
        ``Kp/NewWordsComparedTogether`` = true).

    Examples
    --------
    >>> import numpy as np
    >>> v = Vocabulary(dim=2)
    >>> v.quantize(np.eye(2, dtype=np.float32)).tolist()
    [0, 1]
    >>> len(v)
    2
    """

    def __init__(self, dim: int, nndr: float = 0.8, *, squared: bool = True, index: str = "brute",
                 rebuild_every: int = 1024, compare_new_together: bool = True):
        if dim < 1:
            raise ValueError(f"dim: expected >= 1, got {dim}")
        if not 0 < nndr <= 1:
            raise ValueError(f"nndr: expected in (0, 1], got {nndr}")
        if index not in ("brute", "kdtree"):
            raise ValueError(f"index: expected 'brute' or 'kdtree', got {index!r}")
        self.dim = int(dim)
        self.nndr = float(nndr)
        self.squared = bool(squared)
        self.index = index
        self.rebuild_every = int(rebuild_every)
        self.compare_new_together = bool(compare_new_together)
        self._words = np.zeros((0, self.dim), dtype=np.float32)
        self._norms = np.zeros(0, dtype=np.float32)
        self._refs = np.zeros(0, dtype=np.int64)
        self._tracking = False
        self._active: np.ndarray | None = None  # cached ids of searchable words
        self._n = 0
        self._tree = None
        self._n_indexed = 0

    def __len__(self) -> int:
        return self._n

    @property
    def words(self) -> np.ndarray:
        """All words so far, shape (n_words, dim), float32 (a view)."""
        return self._words[: self._n]

    def _check(self, descriptors: np.ndarray) -> np.ndarray:
        d = np.asarray(descriptors)
        if d.ndim != 2 or d.shape[1] != self.dim:
            raise ValueError(f"descriptors: expected shape (N, {self.dim}), got {d.shape}")
        if d.dtype.kind != "f":
            raise TypeError(f"descriptors: expected a float dtype, got {d.dtype}")
        if not np.isfinite(d).all():
            raise ValueError("descriptors: contains NaN or infinite values")
        return d.astype(np.float32, copy=False)

    def knn2(self, descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances and ids of the two nearest words of each descriptor (exact).

        Returns
        -------
        dist : ndarray, shape (N, 2), float64 (``inf`` where fewer words exist)
            Euclidean distances (not squared).
        ids : ndarray, shape (N, 2), int64 (``-1`` where fewer words exist)
        """
        d = self._check(descriptors)
        n = len(d)
        dist: np.ndarray = np.full((n, 2), np.inf)
        ids: np.ndarray = np.full((n, 2), -1, dtype=np.int64)
        if n == 0 or self._n == 0:
            return dist, ids
        if self.index == "kdtree":
            if self._tree is not None and self._n_indexed > 0:
                k = min(2, self._n_indexed)
                dd, ii = self._tree.query(d, k=k)
                dist[:, :k], ids[:, :k] = dd.reshape(n, k), ii.reshape(n, k)
            cand = np.arange(self._n_indexed, self._n)
        else:
            cand = self._active_ids()
        # brute force (BLAS) over the candidate words, in chunks
        qn = (d * d).sum(1)
        for c0 in range(0, len(cand), 16384):
            sel = cand[c0:c0 + 16384]
            contiguous = len(sel) and sel[-1] - sel[0] == len(sel) - 1
            W = self._words[sel[0]:sel[-1] + 1] if contiguous else self._words[sel]
            wn = self._norms[sel[0]:sel[-1] + 1] if contiguous else self._norms[sel]
            pd = qn[:, None] + wn[None] - 2.0 * (d @ W.T)  # squared distances
            if pd.shape[1] >= 2:
                part = np.argpartition(pd, 1, axis=1)[:, :2]
            else:
                part = np.zeros((n, 1), dtype=np.int64)
            cd = np.sqrt(np.maximum(np.take_along_axis(pd, part, axis=1), 0.0)).astype(np.float64)
            alld = np.concatenate([dist, cd], axis=1)
            alli = np.concatenate([ids, sel[part]], axis=1)
            order = np.argsort(alld, axis=1, kind="stable")[:, :2]
            dist = np.take_along_axis(alld, order, axis=1)
            ids = np.take_along_axis(alli, order, axis=1)
        return dist, ids

    def quantize(self, descriptors: np.ndarray, *, add: bool = True) -> np.ndarray:
        """Word id of each descriptor, adding new words when the NNDR test fails.

        Parameters
        ----------
        descriptors : ndarray, shape (N, dim), float
        add : bool
            False: only look up (descriptors failing the test get ``-1``).

        Returns
        -------
        ndarray, shape (N,), int64
        """
        d = self._check(descriptors)
        if not add and self._n == 0:
            raise ValueError("vocabulary is empty: nothing to look descriptors up in (quantize with add=True first)")
        dist, ids = self.knn2(d)
        matched = np.isfinite(dist[:, 1]) & self._passes(dist[:, 0], dist[:, 1])
        out = np.where(matched, ids[:, 0], -1)
        if not add:
            return out
        new = np.flatnonzero(~matched)
        if len(new) == 0:
            return out
        if not self.compare_new_together:
            out[new] = self._append(d[new])
            return out
        # compare the new words of this image with each other, in order
        cand = d[new]
        pd = _pairwise(cand, cand)
        made: list[int] = []  # positions (in cand) that became words
        made_id: list[int] = []
        for a in range(len(new)):
            d1, d2, i1 = dist[new[a], 0], dist[new[a], 1], ids[new[a], 0]
            if made:
                dm = pd[a, made]
                j = int(np.argmin(dm))
                # merge the best in-image word into the two nearest distances
                if dm[j] < d1:
                    d1, d2, i1 = dm[j], d1, made_id[j]
                    if len(made) > 1:
                        d2 = min(d2, np.partition(dm, 1)[1])
                elif dm[j] < d2:
                    d2 = dm[j]
            if np.isfinite(d2) and self._passes(d1, d2):
                out[new[a]] = i1
            else:
                wid = int(self._append(cand[a:a + 1])[0])
                out[new[a]] = wid
                made.append(a)
                made_id.append(wid)
        return out

    def reference(self, words: np.ndarray, delta: int) -> None:
        """Count references of locations in memory to words (RTAB-Map's dictionary upkeep).

        Once called, only words referenced by at least one location are
        searched by ``"brute"`` (call it right after quantising a location):
        words referenced only by locations moved to Long-Term Memory drop out
        of the search, as RTAB-Map removes them from its dictionary, and come
        back when a location referencing them is retrieved. (``"kdtree"``
        always searches every word.)

        Parameters
        ----------
        words : ndarray (K,), int
            Word ids of one signature (unique).
        delta : int
            +1 when the location enters memory or is retrieved, -1 when it
            moves to Long-Term Memory.
        """
        w = np.asarray(words, dtype=np.int64)
        if len(w) and (w.min() < 0 or w.max() >= self._n):
            raise ValueError(f"words: expected ids in [0, {self._n})")
        self._tracking = True
        np.add.at(self._refs, w, int(delta))
        if np.any(self._refs[w] < 0):
            raise ValueError("reference: a word's reference count went negative")
        self._active = None

    def _active_ids(self) -> np.ndarray:
        """Ids of the words the brute-force search visits."""
        if self._active is None:
            if self._tracking:
                self._active = np.flatnonzero(self._refs[: self._n] > 0)
            else:
                self._active = np.arange(self._n)
        return self._active

    @property
    def n_active(self) -> int:
        """Number of searchable words (all words until :meth:`reference` is used)."""
        return len(self._active_ids())

    def _passes(self, d1, d2):
        """The NNDR test on nearest / second-nearest distances."""
        if self.squared:
            return d1 * d1 < self.nndr * d2 * d2
        return d1 < self.nndr * d2

    def _append(self, d: np.ndarray) -> np.ndarray:
        n_new = len(d)
        if self._n + n_new > len(self._words):
            cap = max(2 * len(self._words), self._n + n_new, 256)
            grown = np.zeros((cap, self.dim), dtype=np.float32)
            grown[: self._n] = self._words[: self._n]
            self._words = grown
            norms = np.zeros(cap, dtype=np.float32)
            norms[: self._n] = self._norms[: self._n]
            self._norms = norms
            refs = np.zeros(cap, dtype=np.int64)
            refs[: self._n] = self._refs[: self._n]
            self._refs = refs
        self._words[self._n: self._n + n_new] = d
        self._norms[self._n: self._n + n_new] = (d * d).sum(1)
        ids = np.arange(self._n, self._n + n_new)
        self._n += n_new
        self._active = None
        if self.index == "kdtree" and self._n - self._n_indexed >= self.rebuild_every:
            self._rebuild()
        return ids

    def _rebuild(self):
        from scipy.spatial import cKDTree

        self._tree = cKDTree(self._words[: self._n])
        self._n_indexed = self._n
        log.debug("vocabulary: KD-tree rebuilt over %d words", self._n)


def _pairwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances (len(a), len(b)), float64."""
    a = np.asarray(a, dtype=np.float32)
    b = np.asarray(b, dtype=np.float32)
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None] - 2.0 * (a @ b.T)
    return np.sqrt(np.maximum(d2, 0.0)).astype(np.float64)


def _matrix(signatures, n_words: int):
    """Sparse (locations x words) count matrix, CSR."""
    from scipy.sparse import csr_matrix

    rows = np.concatenate([np.full(len(s), i) for i, s in enumerate(signatures)]) if signatures else np.zeros(0, int)
    cols = np.concatenate([s.words for s in signatures]) if signatures else np.zeros(0, int)
    vals = np.concatenate([s.counts for s in signatures]) if signatures else np.zeros(0)
    return csr_matrix((vals.astype(np.float64), (rows, cols)), shape=(len(signatures), n_words))


def similarity(query: Signature, signatures: list[Signature], method: str = "tfidf") -> np.ndarray:
    """Score one signature against many (see the module docstring for the formulas).

    Parameters
    ----------
    query : Signature
    signatures : list of Signature
        The searched locations (RTAB-Map: Working Memory without STM); they
        also define ``N`` and ``N_w`` for tf-idf.
    method : {"tfidf", "pairs", "cosine"}

    Returns
    -------
    ndarray, shape (len(signatures),), float64
    """
    if method not in SIMILARITIES:
        raise ValueError(f"method: expected one of {SIMILARITIES}, got {method!r}")
    n = len(signatures)
    if n == 0:
        return np.zeros(0)
    if len(query) == 0:
        return np.zeros(n)
    n_words = int(max(query.words.max(), max((s.words.max() for s in signatures if len(s)), default=0))) + 1
    M = _matrix(signatures, n_words)
    sizes = np.asarray(M.sum(axis=1)).ravel()
    q = np.zeros(n_words)
    q[query.words] = query.counts
    if method == "pairs":
        sub = M[:, query.words].toarray()
        n_pair = np.minimum(sub, query.counts[None]).sum(1)
        denom = np.maximum(sizes, query.size)
        return np.where(denom > 0, n_pair / np.where(denom > 0, denom, 1), 0.0)
    df = np.bincount(M.indices, minlength=n_words)
    idf = np.log(n / np.maximum(df, 1))
    tf = M.multiply(1.0 / np.where(sizes > 0, sizes, 1)[:, None]).tocsr()
    if method == "tfidf":
        w = np.zeros(n_words)
        w[query.words] = idf[query.words]
        return np.asarray(tf @ w).ravel()
    # cosine of tf-idf vectors
    V = tf.multiply(idf[None]).tocsr()
    vq = q / max(query.size, 1) * idf
    num = np.asarray(V @ vq).ravel()
    nv = np.sqrt(np.asarray(V.multiply(V).sum(axis=1)).ravel())
    nq = np.linalg.norm(vq)
    den = nv * nq
    return np.where(den > 0, num / np.where(den > 0, den, 1), 0.0)
