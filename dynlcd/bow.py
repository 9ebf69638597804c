"""Incremental bag of visual words, as in RTAB-Map (Labbé & Michaud).

The vocabulary starts empty and grows online: each descriptor of a new image
is compared with the existing words; if its nearest word passes the nearest-
neighbour distance-ratio (NNDR) test ``d1 < nndr * d2`` it is quantised to that
word, otherwise it becomes a new word. Word lookup (``Vocabulary(index=...)``):

- ``"auto"`` (default): exact brute force with BLAS while the vocabulary is
  small (``<= brute_max`` words), then ``"flann"``;
- ``"brute"``: exact, linear in the number of words;
- ``"flann"``: OpenCV's FLANN randomised KD-trees (4 trees, ``checks``
  leaves), approximate, as RTAB-Map's ``Kp/NNStrategy`` kdTree. Words are
  added in blocks (a logarithmic method: a brute-force buffer of the newest
  words, merged into trees of doubling size), so a lookup costs
  ``O(log n)`` trees, not ``O(n)`` words; the random trees are seeded
  (``seed``), so runs repeat;
- ``"kdtree"``: :class:`scipy.spatial.cKDTree`, exact, rebuilt every
  ``rebuild_every`` new words (in 64-D it visits most leaves).

As with RTAB-Map's ``Kp/NewWordsComparedTogether``, the new words of one image
are also compared with each other.

:class:`InvertedIndex` keeps, incrementally, word -> locations with term
counts and each word's document frequency over the locations it holds (RTAB-Map:
every signature in memory), updated as locations enter or leave; it scores any
subset of them (RTAB-Map: Working Memory) and its scores equal
:func:`similarity` over that subset with the held locations as population, at a
cost that follows the query's posting lists instead of the number of locations.

A location's signature is its bag of words (word ids and counts).
:func:`similarity` scores a query signature against many signatures:

- ``"tfidf"`` (RTAB-Map's ``Kp/TfIdfLikelihoodUsed = true``, its default,
  ``Memory::computeLikelihood``): ``s_j = sum_{w in q} (n_jw / n_j) log10(N / N_w)``
  over the query's distinct words, with ``n_jw`` the count of word w in
  location j and ``n_j`` the size of j's signature. ``N`` and ``N_w`` count
  the *population*: RTAB-Map counts every signature in memory (Working
  Memory, Short-Term Memory and the current one), not only the locations
  searched (``similarity(population=)``, :class:`InvertedIndex` holding
  memory and scoring a subset);
- ``"pairs"`` (RTAB-Map's original score): ``N_pair / max(n_q, n_j)``, with
  ``N_pair = sum_w min(n_qw, n_jw)``;
- ``"cosine"``: cosine of the tf-idf vectors, in [0, 1].

RTAB-Map constants quoted here are from its ``Parameters.h`` defaults
(``Kp/NndrRatio = 0.8``, ``Kp/MaxFeatures = 500``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from dynlcd._checks import check_choice, check_int

__all__ = ["Vocabulary", "Signature", "InvertedIndex", "similarity", "SIMILARITIES", "INDEXES"]

log = logging.getLogger(__name__)

SIMILARITIES = ("tfidf", "pairs", "cosine")
INDEXES = ("auto", "brute", "flann", "kdtree")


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
    index : {"auto", "brute", "flann", "kdtree"}
        Word lookup (see the module docstring). "brute" and "kdtree" are
        exact; "flann" is approximate (sublinear); "auto" is "brute" up to
        ``brute_max`` words, then "flann".
    rebuild_every : int
        ("kdtree") rebuild the tree when this many words were added since;
        ("flann", "auto") size of the brute-force buffer of newest words.
    brute_max : int
        ("auto") largest vocabulary searched by brute force.
    checks : int
        ("flann") leaves visited per query (more: closer to exact, slower).
    seed : int
        ("flann") seed of the randomised trees.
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

    def __init__(self, dim: int, nndr: float = 0.8, *, squared: bool = True, index: str = "auto",
                 rebuild_every: int = 1024, compare_new_together: bool = True, brute_max: int = 4096,
                 checks: int = 32, seed: int = 0):
        if dim < 1:
            raise ValueError(f"dim: expected >= 1, got {dim}")
        if not 0 < nndr <= 1:
            raise ValueError(f"nndr: expected in (0, 1], got {nndr}")
        check_choice(index, "index", INDEXES)
        check_int(rebuild_every, "rebuild_every", minimum=1)
        check_int(brute_max, "brute_max", minimum=0)
        check_int(checks, "checks", minimum=1)
        self.brute_max = int(brute_max)
        self.checks = int(checks)
        self.seed = int(seed)
        self._levels: list[tuple[int, int, Any]] = []  # (first word, n words, FLANN index), oldest first
        self._n_levelled = 0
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

    def check_descriptors(self, descriptors: np.ndarray) -> np.ndarray:
        """``descriptors`` as ``(N, dim)`` float32, or a ValueError naming the expected shape."""
        from dynlcd._checks import as_array

        return as_array(descriptors, "descriptors", shape=(None, self.dim), kinds="f", dtype=np.float32)

    def knn2(self, descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances and ids of the two nearest words of each descriptor (exact).

        Returns
        -------
        dist : ndarray, shape (N, 2), float64 (``inf`` where fewer words exist)
            Euclidean distances (not squared).
        ids : ndarray, shape (N, 2), int64 (``-1`` where fewer words exist)
        """
        d = self.check_descriptors(descriptors)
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
        elif self._uses_flann():
            self._merge_levels()
            for first, size, fl in self._levels:
                k = min(2, size)
                ii, dd = fl.knnSearch(d, k, params={"checks": self.checks})
                dd = np.sqrt(np.maximum(dd.astype(np.float64), 0.0)).reshape(n, k)
                dist, ids = _best_two(dist, ids, dd, ii.reshape(n, k).astype(np.int64) + first)
            cand = np.arange(self._n_levelled, self._n)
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
            dist, ids = _best_two(dist, ids, cd, sel[part])
        return dist, ids

    def _uses_flann(self) -> bool:
        return self.index == "flann" or (self.index == "auto" and self._n > self.brute_max)

    def _merge_levels(self) -> None:
        """Move full buffers of new words into FLANN trees; equal-sized trees merge (sizes double)."""
        import cv2

        while self._n - self._n_levelled >= self.rebuild_every:
            first, size = self._n_levelled, self.rebuild_every
            while self._levels and self._levels[-1][1] <= size:
                first, prev, _ = self._levels.pop()
                size += prev
            cv2.setRNGSeed(self.seed + first)  # FLANN's random trees: same words, same trees
            fl = cv2.flann_Index(  # type: ignore[attr-defined]  # the stubs lack the FLANN binding
               np.ascontiguousarray(self._words[first:first + size]),
                                 {"algorithm": 1, "trees": 4})
            self._levels.append((first, size, fl))
            self._n_levelled = first + size
            log.debug("vocabulary: FLANN level of %d words from %d", size, first)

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
        d = self.check_descriptors(descriptors)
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
        back when a location referencing them is retrieved. (``"kdtree"`` and
        ``"flann"`` search every word: a departure from RTAB-Map, which
        removes them from its trees.)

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


def _best_two(dist, ids, cd, ci):
    """Merge candidate distances/ids (N, k) into the running two nearest (N, 2)."""
    alld = np.concatenate([dist, cd], axis=1)
    alli = np.concatenate([ids, ci], axis=1)
    order = np.argsort(alld, axis=1, kind="stable")[:, :2]
    return np.take_along_axis(alld, order, axis=1), np.take_along_axis(alli, order, axis=1)


class InvertedIndex:
    """Word -> locations with term counts, and document frequencies, kept up to date.

    Holds the searched locations (RTAB-Map: Working Memory). :meth:`add` and
    :meth:`remove` cost the size of one signature; :meth:`scores` costs the
    query's posting lists (numpy arrays), not the number of locations held.
    Words every held location contains have an idf of 0 and are skipped.

    Examples
    --------
    >>> import numpy as np
    >>> idx = InvertedIndex()
    >>> idx.add(0, Signature.from_ids([1, 2, 2])); idx.add(1, Signature.from_ids([2, 3]))
    >>> idx.scores(Signature.from_ids([3]), np.array([0, 1]), "tfidf").round(3).tolist()
    [0.0, 0.151]
    >>> idx.scores(Signature.from_ids([3]), np.array([1]), "tfidf").round(3).tolist()  # N counts both held
    [0.151]
    """

    def __init__(self):
        self._post: dict[int, list] = {}  # word -> [locations (int64), counts (float64), length]
        self._where: dict[int, dict[int, int]] = {}  # location -> {word: slot in the word's posting}
        self._size = np.zeros(0, dtype=np.float64)  # n_j by location id
        self._held = np.zeros(0, dtype=bool)  # held, by location id

    def __len__(self) -> int:
        return len(self._where)

    def __contains__(self, loc) -> bool:
        return int(loc) in self._where

    def add(self, loc: int, signature: Signature) -> None:
        """Start searching location ``loc`` (enters WM or comes back from LTM)."""
        loc = int(loc)
        if loc < 0:
            raise ValueError(f"loc: expected a location id >= 0, got {loc}")
        if loc in self._where:
            raise ValueError(f"loc: location {loc} is already in the index")
        if loc >= len(self._size):
            grown = np.zeros(max(2 * len(self._size), loc + 1, 1024))
            grown[: len(self._size)] = self._size
            self._size = grown
            held = np.zeros(len(grown), bool)
            held[: len(self._held)] = self._held
            self._held = held
        slots = {}
        for word, cnt in zip(signature.words.tolist(), signature.counts.tolist(), strict=True):
            p = self._post.get(word)
            if p is None:
                p = self._post[word] = [np.empty(4, np.int64), np.empty(4, np.float64), 0]
            n = p[2]
            if n == len(p[0]):
                p[0] = np.resize(p[0], 2 * n)
                p[1] = np.resize(p[1], 2 * n)
            p[0][n], p[1][n] = loc, cnt
            p[2] = n + 1
            slots[word] = n
        self._where[loc] = slots
        self._size[loc] = signature.size
        self._held[loc] = True

    def remove(self, loc: int) -> None:
        """Stop searching location ``loc`` (moves to LTM)."""
        loc = int(loc)
        slots = self._where.pop(loc, None)
        if slots is None:
            raise ValueError(f"loc: location {loc} is not in the index")
        self._held[loc] = False
        for word, i in slots.items():
            p = self._post[word]
            last = p[2] - 1
            if i != last:  # move the last entry into the hole
                moved = int(p[0][last])
                p[0][i], p[1][i] = moved, p[1][last]
                self._where[moved][word] = i
            p[2] = last
            if last == 0:
                del self._post[word]

    def document_frequency(self, words: np.ndarray) -> np.ndarray:
        """``N_w``: how many held locations contain each word, shape (K,), int64."""
        return np.array([self._post[w][2] if w in self._post else 0 for w in np.asarray(words).tolist()],
                        dtype=np.int64)

    def scores(self, query: Signature, ids: np.ndarray, method: str = "tfidf") -> np.ndarray:
        """Similarity of ``query`` to each held location in ``ids`` (as :func:`similarity`).

        Parameters
        ----------
        query : Signature
        ids : ndarray, shape (K,), int
            Sorted ids of some of the locations held; tf-idf's ``N`` and
            ``N_w`` count every location held (RTAB-Map: every signature in memory).
        method : {"tfidf", "pairs"}

        Returns
        -------
        ndarray, shape (K,), float64
        """
        if method not in ("tfidf", "pairs"):
            raise ValueError(f"method: expected 'tfidf' or 'pairs' (cosine needs every norm; use similarity()), "
                             f"got {method!r}")
        ids = np.asarray(ids, dtype=np.int64)
        n = len(self._where)
        if len(ids) > n or (len(ids) > 1 and np.any(np.diff(ids) <= 0)):
            raise ValueError(f"ids: expected sorted unique ids of the {n} held locations, got {len(ids)}")
        if len(ids) and (ids[0] < 0 or ids[-1] >= len(self._held) or not self._held[ids].all()):
            raise ValueError("ids: do not match the held locations")
        if len(ids) == 0 or len(query) == 0:
            return np.zeros(len(ids))
        locs, vals = [], []
        for word, qc in zip(query.words.tolist(), query.counts.tolist(), strict=True):
            p = self._post.get(word)
            if p is None or (method == "tfidf" and p[2] == n):  # absent, or idf = log(1) = 0
                continue
            k = p[2]
            locs.append(p[0][:k])
            vals.append(p[1][:k] * np.log10(n / k) if method == "tfidf" else np.minimum(p[1][:k], qc))
        if not locs:
            return np.zeros(len(ids))
        keys = np.concatenate(locs)
        v = np.concatenate(vals)
        if len(ids) < n:  # a subset: keep the postings of the locations asked for
            pos = np.searchsorted(ids, keys)
            inside = (pos < len(ids)) & (ids[np.minimum(pos, len(ids) - 1)] == keys)
            pos, v = pos[inside], v[inside]
        else:
            pos = np.searchsorted(ids, keys)
        out = np.bincount(pos, weights=v, minlength=len(ids))
        sizes = self._size[ids]
        if method == "tfidf":
            return np.where(sizes > 0, out / np.where(sizes > 0, sizes, 1.0), 0.0)
        denom = np.maximum(sizes, query.size)
        return np.where(denom > 0, out / np.where(denom > 0, denom, 1.0), 0.0)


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


def similarity(query: Signature, signatures: list[Signature], method: str = "tfidf", *,
               population: list[Signature] | None = None) -> np.ndarray:
    """Score one signature against many (see the module docstring for the formulas).

    Parameters
    ----------
    query : Signature
    signatures : list of Signature
        The searched locations (RTAB-Map: Working Memory without STM).
    method : {"tfidf", "pairs", "cosine"}
    population : list of Signature, optional
        The signatures that define tf-idf's ``N`` and ``N_w`` (RTAB-Map:
        every signature in memory, the current one included); default
        ``signatures``.

    Returns
    -------
    ndarray, shape (len(signatures),), float64
    """
    check_choice(method, "method", SIMILARITIES)
    n = len(signatures)
    if n == 0:
        return np.zeros(0)
    if len(query) == 0:
        return np.zeros(n)
    pop = signatures if population is None else population
    n_words = int(max(query.words.max(), max((s.words.max() for s in [*signatures, *pop] if len(s)), default=0))) + 1
    M = _matrix(signatures, n_words)
    sizes = np.asarray(M.sum(axis=1)).ravel()
    q = np.zeros(n_words)
    q[query.words] = query.counts
    if method == "pairs":
        sub = M[:, query.words].toarray()
        n_pair = np.minimum(sub, query.counts[None]).sum(1)
        denom = np.maximum(sizes, query.size)
        return np.where(denom > 0, n_pair / np.where(denom > 0, denom, 1), 0.0)
    P = M if population is None else _matrix(pop, n_words)
    df = np.bincount(P.indices, minlength=n_words)
    idf = np.log10(P.shape[0] / np.maximum(df, 1))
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
