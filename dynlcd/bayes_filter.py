"""RTAB-Map-style loop-closure detection: discrete Bayes filter and memory management.

Seed 004, Eq. 3, after Labbé & Michaud (IEEE T-RO 2013) and Angeli et al. (2008):

.. math::

    p(S_t \\mid L^t) = \\eta \\, p(L_t \\mid S_t)
        \\sum_{i=-1}^{t_n} p(S_t \\mid S_{t-1} = i) \\, p(S_{t-1} = i \\mid L^{t-1})

over the hypotheses ``S_t = -1`` (a new location) and ``S_t = j`` for every
location j in Working Memory (WM).

Likelihood (:func:`likelihood`)
    With the similarities ``s_j`` of the current location to the WM locations,
    their mean ``mu`` and standard deviation ``sigma``:
    ``L_j = (s_j - mu) / sigma + 1`` if ``s_j >= mu + sigma`` else 1, and the
    new-location hypothesis gets ``mu / sigma + 1``. (All similarities equal,
    ``sigma = 0``: every likelihood is 1.)

Transition model (:class:`TransitionModel`)
    From "new": stay new with ``virtual_prior`` (RTAB-Map
    ``Bayes/VirtualPlacePriorThr`` = 0.9); the rest spread evenly over WM.
    From location j: go to "new" with ``prediction[0]`` (0.1); the rest is
    shared by j itself and its neighbours in time ``j +- k`` present in WM,
    in proportion to ``prediction[1 + k]`` (RTAB-Map ``Bayes/PredictionLC`` =
    0.1 0.36 0.30 0.16 0.062 0.0151 0.00255 ..., a Gaussian of sigma 1.6 over
    graph neighbours). Giving "new" exactly ``prediction[0]`` and renormalising
    the neighbours is our reading of how the column is normalised.

Memory (:class:`RtabmapDetector`)
    A new location enters Short-Term Memory (STM, a FIFO of ``stm_size`` = 10,
    RTAB-Map ``Mem/STMSize``), which is excluded from the loop search; the
    oldest STM location moves to WM. When an update exceeds the time budget
    (``time_budget_ms``, RTAB-Map ``Rtabmap/TimeThr``; 0/None = no limit) or
    WM exceeds ``memory_threshold`` locations (``Rtabmap/MemoryThr``), the
    WM locations of lowest weight, oldest first, move to Long-Term Memory
    (LTM); the current best hypothesis and its neighbours are protected.
    Words referenced only by LTM locations leave the vocabulary search (as
    RTAB-Map removes them from its dictionary) until a location using them is
    retrieved. When a
    loop to j is accepted, j's neighbours (up to ``max_retrieved`` = 2,
    ``Rtabmap/MaxRetrieved``) come back from LTM. Rehearsal: when a new
    location is at least ``rehearsal_similarity`` (0.6,
    ``Mem/RehearsalSimilarity``) similar to the previous one, its weight is
    the previous weight + 1 (RTAB-Map merges the two; we keep both so frame
    ids stay aligned with the ground truth).

Acceptance
    The WM location of highest posterior is the loop hypothesis; it is
    accepted when its posterior reaches ``loop_threshold`` (0.11,
    ``Rtabmap/LoopThr``) and, if given, ``verify(t, j)`` agrees (geometry).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from dynlcd.bow import Signature, Vocabulary, similarity

__all__ = [
    "likelihood",
    "TransitionModel",
    "BayesFilter",
    "RtabmapConfig",
    "RtabmapDetector",
    "LcdResult",
    "RTABMAP_PREDICTION",
    "traversals_truth",
]

log = logging.getLogger(__name__)

#: RTAB-Map's ``Bayes/PredictionLC`` default: {new, same place, neighbour 1, 2, ...}.
RTABMAP_PREDICTION = (0.1, 0.36, 0.30, 0.16, 0.062, 0.0151, 0.00255, 0.000324, 2.5e-05, 1.3e-06, 4.8e-08,
                      1.2e-09, 1.9e-11, 2.2e-13, 1.7e-15, 8.5e-18, 2.9e-20, 6.9e-23)


def likelihood(scores: np.ndarray) -> tuple[float, np.ndarray]:
    """RTAB-Map's likelihood of the new-location hypothesis and of each WM location.

    Parameters
    ----------
    scores : ndarray, shape (K,), float
        Similarities ``s_j`` of the current location to the K WM locations.

    Returns
    -------
    l_new : float
        ``mu / sigma + 1`` (1 when ``sigma = 0`` or K = 0).
    l : ndarray, shape (K,), float64
        ``(s_j - mu) / sigma + 1`` where ``s_j >= mu + sigma``, else 1.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1:
        raise ValueError(f"scores: expected shape (K,), got {s.shape}")
    if not np.isfinite(s).all():
        raise ValueError("scores: contains NaN or infinite values")
    if len(s) == 0:
        return 1.0, s.copy()
    mu, sigma = s.mean(), s.std()
    if sigma <= 1e-12 * max(1.0, abs(mu)):
        return 1.0, np.ones_like(s)
    lik = np.where(s >= mu + sigma, (s - mu) / sigma + 1.0, 1.0)
    return float(mu / sigma + 1.0), lik


@dataclass(frozen=True)
class TransitionModel:
    """``p(S_t | S_{t-1})`` (see the module docstring).

    Attributes
    ----------
    virtual_prior : float
        p(new | new) (``Bayes/VirtualPlacePriorThr`` = 0.9).
    prediction : tuple of float
        ``(p(new | j), w_0, w_1, ...)``: probability of leaving a loop for a new
        location, then the relative weight of j itself and of neighbours at
        time distance 1, 2, ...
    """

    virtual_prior: float = 0.9
    prediction: tuple = RTABMAP_PREDICTION

    def __post_init__(self):
        if not 0 <= self.virtual_prior <= 1:
            raise ValueError(f"virtual_prior: expected in [0, 1], got {self.virtual_prior}")
        p = np.asarray(self.prediction, float)
        if p.ndim != 1 or len(p) < 2 or (p < 0).any() or not 0 <= p[0] <= 1 or p[1:].sum() <= 0:
            raise ValueError(f"prediction: expected (p_new in [0, 1], w_0 >= 0, ...) with some w > 0, got {self.prediction}")

    def predict(self, p_new: float, ids: np.ndarray, posterior: np.ndarray) -> tuple[float, np.ndarray]:
        """Prior over {new} U ids from the previous posterior over the same ids.

        Parameters
        ----------
        p_new : float
            Previous posterior of "new".
        ids : ndarray, shape (K,), int
            Sorted WM location ids (frame indices) of this step.
        posterior : ndarray, shape (K,)
            Previous posterior of each id (0 for ids new to WM).

        Returns
        -------
        prior_new : float
        prior : ndarray, shape (K,)
        """
        ids = np.asarray(ids, dtype=np.int64)
        post = np.asarray(posterior, dtype=np.float64)
        k = len(ids)
        if k == 0:
            return 1.0, np.zeros(0)
        p0 = float(self.prediction[0])
        w = np.asarray(self.prediction[1:], float)
        kern = np.r_[w[:0:-1], w]  # symmetric, centre = w_0
        lo = ids[0]
        span = ids[-1] - lo + 1
        dense_mask = np.zeros(span)
        dense_mask[ids - lo] = 1.0
        dense_post = np.zeros(span)
        dense_post[ids - lo] = post
        # normaliser of each column j: total neighbour weight present in WM
        norm = _conv_same(dense_mask, kern)
        share = np.where(norm > 0, dense_post / np.where(norm > 0, norm, 1), 0.0)
        spread = (1.0 - p0) * _conv_same(share, kern) * dense_mask
        prior = spread[ids - lo] + (1.0 - self.virtual_prior) * p_new / k
        prior_new = self.virtual_prior * p_new + p0 * post.sum()
        return float(prior_new), prior


def _conv_same(a: np.ndarray, kern: np.ndarray) -> np.ndarray:
    """Centred convolution with an odd, symmetric kernel; output has len(a)."""
    h = (len(kern) - 1) // 2
    return np.convolve(a, kern)[h:h + len(a)]


class BayesFilter:
    """Discrete Bayes filter of Eq. 3 over {new} U WM, tracking a changing WM.

    Parameters
    ----------
    transition : TransitionModel, optional
    """

    def __init__(self, transition: TransitionModel | None = None):
        self.transition = transition or TransitionModel()
        self.p_new = 1.0
        self._post: dict[int, float] = {}

    @property
    def posterior(self) -> dict[int, float]:
        """Current posterior of each WM id (copy)."""
        return dict(self._post)

    def update(self, ids: np.ndarray, scores: np.ndarray) -> tuple[float, np.ndarray]:
        """One predict + update step.

        Parameters
        ----------
        ids : ndarray, shape (K,), int
            Sorted, unique WM location ids searched this step.
        scores : ndarray, shape (K,)
            Their similarities to the current location.

        Returns
        -------
        p_new : float
            Posterior of "new location".
        posterior : ndarray, shape (K,)
            Posterior of each id; ``p_new + posterior.sum() == 1``.
        """
        ids = np.asarray(ids, dtype=np.int64)
        scores = np.asarray(scores, dtype=np.float64)
        if ids.ndim != 1 or scores.shape != ids.shape:
            raise ValueError(f"ids, scores: expected equal shapes (K,), got {ids.shape} and {scores.shape}")
        if len(ids) > 1 and np.any(np.diff(ids) <= 0):
            raise ValueError("ids: expected sorted unique location ids")
        prev = np.array([self._post.get(int(i), 0.0) for i in ids])
        # mass of hypotheses that left WM is dropped; renormalise what remains
        total = self.p_new + prev.sum()
        p_new_prev = self.p_new / total if total > 0 else 1.0
        prev = prev / total if total > 0 else prev
        prior_new, prior = self.transition.predict(p_new_prev, ids, prev)
        l_new, lik = likelihood(scores)
        un_new, un = l_new * prior_new, lik * prior
        z = un_new + un.sum()
        self.p_new = float(un_new / z)
        post = un / z
        self._post = {int(i): float(p) for i, p in zip(ids, post, strict=True)}
        return self.p_new, post


@dataclass(frozen=True)
class RtabmapConfig:
    """Settings of :class:`RtabmapDetector` (RTAB-Map parameter names in brackets).

    Attributes
    ----------
    nndr : float
        NNDR ratio of the vocabulary [Kp/NndrRatio = 0.8].
    similarity : {"tfidf", "pairs", "cosine"}
        [Kp/TfIdfLikelihoodUsed = true -> "tfidf"].
    stm_size : int
        [Mem/STMSize = 10].
    loop_threshold : float
        [Rtabmap/LoopThr = 0.11].
    virtual_prior : float
        [Bayes/VirtualPlacePriorThr = 0.9].
    prediction : tuple
        [Bayes/PredictionLC].
    time_budget_ms : float or None
        [Rtabmap/TimeThr = 0, no limit].
    memory_threshold : int
        Maximum WM size, 0 = no limit [Rtabmap/MemoryThr = 0].
    max_retrieved : int
        Neighbours brought back from LTM after a loop [Rtabmap/MaxRetrieved = 2].
    rehearsal_similarity : float
        ["pairs" similarity to the previous location above which it is rehearsed;
        Mem/RehearsalSimilarity = 0.6].
    """

    nndr: float = 0.8
    similarity: str = "tfidf"
    stm_size: int = 10
    loop_threshold: float = 0.11
    virtual_prior: float = 0.9
    prediction: tuple = RTABMAP_PREDICTION
    time_budget_ms: float | None = None
    memory_threshold: int = 0
    max_retrieved: int = 2
    rehearsal_similarity: float = 0.6

    def __post_init__(self):
        if self.stm_size < 0:
            raise ValueError(f"stm_size: expected >= 0, got {self.stm_size}")
        if not 0 <= self.loop_threshold <= 1:
            raise ValueError(f"loop_threshold: expected in [0, 1], got {self.loop_threshold}")
        if self.memory_threshold < 0:
            raise ValueError(f"memory_threshold: expected >= 0, got {self.memory_threshold}")
        if self.similarity not in ("tfidf", "pairs", "cosine"):
            raise ValueError(f"similarity: expected 'tfidf', 'pairs' or 'cosine', got {self.similarity!r}")


@dataclass
class LcdResult:
    """Per-frame output of :meth:`RtabmapDetector.run`.

    Attributes
    ----------
    hypothesis : ndarray (T,), int64
        WM location of highest posterior (``-1``: WM empty).
    score : ndarray (T,), float64
        Its posterior (0 when WM is empty): the score to threshold for PR curves.
    accepted : ndarray (T,), bool
        ``score >= loop_threshold`` (and verification passed).
    p_new : ndarray (T,), float64
        Posterior of "new location".
    wm_size, ltm_size : ndarray (T,), int64
    n_words : ndarray (T,), int64
        Vocabulary size after the frame.
    seconds : ndarray (T,), float64
        Update time (quantisation + filter + memory), descriptor extraction excluded.
    """

    hypothesis: np.ndarray
    score: np.ndarray
    accepted: np.ndarray
    p_new: np.ndarray
    wm_size: np.ndarray
    ltm_size: np.ndarray
    n_words: np.ndarray
    seconds: np.ndarray
    config: RtabmapConfig = field(default_factory=RtabmapConfig)

    def __len__(self) -> int:
        return len(self.hypothesis)

    def outcome(self, truth, frames=None):
        """Per-frame metric inputs (see :mod:`dynlcd.metrics`).

        Parameters
        ----------
        truth : LoopTruth or (T, T) bool matrix
            True matches between frames of the processed sequence.
        frames : array_like of int, optional
            Frames to evaluate (e.g. a validation or test part); default all.

        Returns
        -------
        scores (F,) float64, correct (F,) bool, has_loop (F,) bool
            Scores are ``-inf`` where WM was empty.
        """
        from dynlcd import metrics

        f = np.arange(len(self)) if frames is None else np.asarray(frames, dtype=np.int64)
        return metrics.per_query(self.hypothesis[f], self.score[f], truth, queries=f)

    def evaluate(self, truth, frames=None) -> dict:
        """Precision at the acceptance threshold (the paper's measure), recall at 100 %
        precision, AP and counts over ``frames``.

        Precision counts accepted loops only: a frame whose hypothesis was
        rejected by ``verify`` does not count, whatever its score.
        """
        from dynlcd import metrics

        s, c, h = self.outcome(truth, frames)
        f = np.arange(len(self)) if frames is None else np.asarray(frames, dtype=np.int64)
        acc = self.accepted[f]
        tp, fp = int((acc & c).sum()), int((acc & ~c).sum())
        return dict(
            precision=tp / (tp + fp) if tp + fp else float("nan"),
            recall=tp / h.sum() if h.sum() else float("nan"),
            recall_at_full_precision=metrics.recall_at_full_precision(s, c, h),
            average_precision=metrics.average_precision(s, c, h),
            n_accepted=int(acc.sum()), tp=tp, fp=fp, n_frames=int(len(f)), n_loops=int(h.sum()),
        )


def traversals_truth(truth, n_ref: int | None = None):
    """Truth for one sequence made of a reference traversal followed by a query traversal.

    Parameters
    ----------
    truth : LoopTruth
        ``(n_query, n_ref)`` matches of query frame i to reference frames.
    n_ref : int, optional
        Reference length (default ``truth.shape[1]``).

    Returns
    -------
    LoopTruth
        ``(n_ref + n_query, n_ref + n_query)``: frame ``n_ref + i`` matches the
        reference frames of query i; reference frames match nothing (they
        come first, so a causal detector cannot close a loop there).
    """
    from dynlcd.groundtruth import LoopTruth

    nq, nr = truth.shape
    nr = nr if n_ref is None else int(n_ref)
    pairs = np.asarray(truth.pairs, dtype=np.int64).reshape(-1, 2).copy()
    pairs[:, 0] += nr
    n = nr + nq
    conv = dict(truth.convention)
    conv["layout"] = f"reference ({nr}) then query ({nq}) as one sequence"
    return LoopTruth.from_pairs((n, n), pairs, conv)


class RtabmapDetector:
    """Incremental BoW + Bayes-filter loop-closure detector with STM / WM / LTM.

    Parameters
    ----------
    dim : int
        Descriptor size (64 for SURF).
    config : RtabmapConfig, optional
    verify : callable, optional
        ``verify(t, j) -> bool``: geometric check of an accepted hypothesis.
    **overrides
        Fields of :class:`RtabmapConfig`.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> det = RtabmapDetector(dim=8, stm_size=1)
    >>> places = [rng.normal(size=(30, 8)).astype(np.float32) for _ in range(5)]
    >>> res = det.run(places + places)   # the route visited twice
    >>> int(res.hypothesis[7])
    2
    """

    def __init__(self, dim: int, config: RtabmapConfig | None = None,
                 verify: Callable[[int, int], bool] | None = None, **overrides):
        from dataclasses import replace

        config = config or RtabmapConfig()
        self.config = replace(config, **overrides) if overrides else config
        self.vocabulary = Vocabulary(dim, nndr=self.config.nndr)
        self.filter = BayesFilter(TransitionModel(self.config.virtual_prior, tuple(self.config.prediction)))
        self.verify = verify
        self.signatures: list[Signature] = []
        self.weights: list[int] = []
        self.stm: list[int] = []
        self.wm: list[int] = []  # kept sorted
        self.ltm: set[int] = set()
        self._rows: list[dict] = []

    # -- memory ------------------------------------------------------------

    def _to_ltm(self, n: int, protected: set[int]):
        """Move up to n WM locations of lowest weight (oldest first) to LTM."""
        cand = [j for j in self.wm if j not in protected]
        cand.sort(key=lambda j: (self.weights[j], j))
        moved = cand[:n]
        for j in moved:  # words seen only in LTM leave the search (RTAB-Map's dictionary upkeep)
            self.vocabulary.reference(self.signatures[j].words, -1)
        if moved:
            gone = set(moved)
            self.wm = [j for j in self.wm if j not in gone]
            self.ltm |= gone
        return moved

    def _retrieve(self, j: int):
        """Bring the time neighbours of j back from LTM to WM."""
        back = [i for d in range(1, self.config.max_retrieved + 1) for i in (j - d, j + d) if i in self.ltm]
        back = back[: self.config.max_retrieved]
        for i in back:
            self.ltm.discard(i)
            self.vocabulary.reference(self.signatures[i].words, +1)
        if back:
            self.wm = sorted(self.wm + back)
        return back

    # -- one frame -----------------------------------------------------------

    def process(self, descriptors: np.ndarray, *, localize: bool = False) -> dict:
        """Add one location (the descriptors of one image) and search for a loop.

        Parameters
        ----------
        descriptors : ndarray, shape (N, dim), float
        localize : bool
            Localisation mode (RTAB-Map ``Mem/IncrementalMemory = false``):
            the map is fixed. The descriptors are looked up in the vocabulary
            without adding words (those failing the NNDR test are dropped),
            the location is not stored, and the search covers the whole map
            (WM and STM; LTM stays out).

        Returns
        -------
        dict
            ``id`` of the new location (``-1`` in localisation mode),
            ``hypothesis``, ``score``, ``accepted``, ``p_new``, ``wm_size``,
            ``ltm_size``, ``n_words``, ``seconds``.
        """
        t0 = time.perf_counter()
        cfg = self.config
        if localize:
            if not self.signatures:
                raise ValueError("localize: the map is empty; process some frames with localize=False first")
            words = self.vocabulary.quantize(descriptors, add=False)
            sig = Signature.from_ids(words)
            t = -1
            ids = np.asarray(sorted(self.wm + self.stm), dtype=np.int64)
        else:
            t = len(self.signatures)
            words = self.vocabulary.quantize(descriptors)
            sig = Signature.from_ids(words)
            self.signatures.append(sig)
            self.vocabulary.reference(sig.words, +1)
            weight = 0
            if self.stm:  # rehearsal with the previous location
                prev = self.stm[-1]
                if similarity(sig, [self.signatures[prev]], "pairs")[0] >= cfg.rehearsal_similarity:
                    weight = self.weights[prev] + 1
            self.weights.append(weight)
            self.stm.append(t)
            while len(self.stm) > cfg.stm_size:
                self.wm.append(self.stm.pop(0))  # ids grow, so WM stays sorted
            ids = np.asarray(self.wm, dtype=np.int64)
        hyp, score, accepted, p_new = -1, 0.0, False, 1.0
        if len(ids):
            s = similarity(sig, [self.signatures[j] for j in ids], cfg.similarity)
            p_new, post = self.filter.update(ids, s)
            b = int(np.argmax(post))
            hyp, score = int(ids[b]), float(post[b])
            accepted = score >= cfg.loop_threshold and (self.verify is None or bool(self.verify(t, hyp)))
        else:
            self.filter.p_new, self.filter._post = 1.0, {}
        protected: set[int] = set()
        if hyp >= 0:
            protected = {hyp + d for d in range(-cfg.max_retrieved, cfg.max_retrieved + 1)}
        if accepted and not localize:
            self._retrieve(hyp)
        # memory management: size limit, then time budget
        if not localize and cfg.memory_threshold and len(self.wm) > cfg.memory_threshold:
            self._to_ltm(len(self.wm) - cfg.memory_threshold, protected)
        elapsed = time.perf_counter() - t0
        if not localize and cfg.time_budget_ms and elapsed * 1e3 > cfg.time_budget_ms and self.wm:
            excess = 1.0 - cfg.time_budget_ms / (elapsed * 1e3)
            self._to_ltm(int(np.ceil(excess * len(self.wm))), protected)
        row = dict(id=t, hypothesis=hyp, score=score, accepted=bool(accepted), p_new=float(p_new),
                   wm_size=len(self.wm), ltm_size=len(self.ltm), n_words=len(self.vocabulary),
                   seconds=time.perf_counter() - t0)
        self._rows.append(row)
        return row

    def run(self, frames: Iterable[np.ndarray], extractor=None, *, localize: bool = False) -> LcdResult:
        """Process a whole sequence.

        Parameters
        ----------
        frames : iterable of ndarray or of dataset frames
            Descriptor arrays ``(N, dim)``, or images when ``extractor`` is
            given; a loader's frame records (:class:`dynlcd.datasets.base.Frame`)
            give their ``image`` or else ``image_0``.
        extractor : Extractor, optional
            Applied to each frame (``extractor.extract(img).descriptors``).
        localize : bool
            Localisation mode against the map built so far (see :meth:`process`).

        Returns
        -------
        LcdResult
            For the frames processed by this call.
        """
        start = len(self._rows)
        for f in frames:
            if not isinstance(f, np.ndarray):  # a dataset frame record
                img = getattr(f, "image", None)
                f = img if img is not None else getattr(f, "image_0", None)
                if f is None:
                    raise ValueError("frames: a frame record without 'image' or 'image_0'")
            d = extractor.extract(f).descriptors if extractor is not None else f
            self.process(d, localize=localize)
        rows = self._rows[start:]
        col = lambda k, dt: np.array([r[k] for r in rows], dtype=dt)  # noqa: E731
        return LcdResult(col("hypothesis", np.int64), col("score", float), col("accepted", bool),
                         col("p_new", float), col("wm_size", np.int64), col("ltm_size", np.int64),
                         col("n_words", np.int64), col("seconds", float), self.config)
