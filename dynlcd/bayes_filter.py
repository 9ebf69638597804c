"""RTAB-Map-style loop-closure detection: discrete Bayes filter and memory management.

Seed 004, Eq. 3, after Labbé & Michaud (IEEE T-RO 2013) and Angeli et al. (2008):

.. math::

    p(S_t \\mid L^t) = \\eta \\, p(L_t \\mid S_t)
        \\sum_{i=-1}^{t_n} p(S_t \\mid S_{t-1} = i) \\, p(S_{t-1} = i \\mid L^{t-1})

over the hypotheses ``S_t = -1`` (a new location, RTAB-Map's "virtual place")
and ``S_t = j`` for every location j in Working Memory (WM). RTAB-Map's rules
are the defaults; each earlier rule of this module stays as a named
alternative, labelled a departure.

Likelihood (:func:`likelihood`)
    ``"rtabmap"`` (RTAB-Map's ``adjustLikelihood``): the mean ``mu`` and the
    (n - 1) standard deviation ``sigma`` of the *non-zero* similarities (zero
    scores are ignored, ``Rtabmap/LikelihoodNullValuesIgnored``);
    ``L_j = (s_j - sigma + eps) / mu`` where ``s_j > mu + sigma`` (eps = 1e-4),
    else 1; the new place gets ``mu / sigma + 1`` when some location stood out
    and ``sigma > eps``, else 2. ``"zscore"`` (departure, this module's former
    rule): ``(s_j - mu) / sigma + 1`` above ``mu + sigma`` over all scores,
    zeros included, new place ``mu / sigma + 1``.

Transition model (:class:`TransitionModel`)
    From "new": stay new with ``virtual_prior`` (``Bayes/VirtualPlacePriorThr``
    = 0.9); the rest spread evenly over WM. From location j (``"rtabmap"``):
    go to "new" with ``prediction[0]`` (0.1); a neighbour at graph distance d
    (neighbour links in time and loop-closure links, traversed through the
    locations in memory, depth up to ``len(prediction) - 2``) that is in WM
    receives ``prediction[1 + d]`` (``Bayes/PredictionLC`` = 0.1 0.36 0.30
    0.16 0.062 ...); if these sum to less than ``sum(prediction) -
    prediction[0]`` the missing neighbours' mass goes to j itself, and the
    column is then scaled to ``1 - prediction[0]``. ``"proportional"``
    (departure, the former rule): neighbours in time only, the column
    renormalised over the neighbours present.

Memory (:class:`RtabmapDetector`)
    A new location enters Short-Term Memory (STM, a FIFO of ``stm_size`` = 10,
    RTAB-Map ``Mem/STMSize``), which is excluded from the loop search; the
    oldest STM location moves to WM. When an update exceeds the time budget
    (``time_budget_ms`` = 700, ``Rtabmap/TimeThr`` in the RTAB-Map releases of
    Labbé & Michaud 2013; today's releases default to 0, no limit) or WM
    exceeds ``memory_threshold`` locations (``Rtabmap/MemoryThr``), the WM
    locations of lowest weight, oldest first, move to Long-Term Memory (LTM);
    the current best hypothesis and its neighbours are protected. Words
    referenced only by LTM locations leave the vocabulary search (as RTAB-Map
    removes them from its dictionary) until a location using them is
    retrieved. When a loop to j is accepted, j's neighbours (up to
    ``max_retrieved`` = 2, ``Rtabmap/MaxRetrieved``) come back from LTM and a
    loop link joins the two locations. Rehearsal: when a new location is at
    least ``rehearsal_similarity`` (0.6, ``Mem/RehearsalSimilarity``) similar
    to the previous one, its weight is the previous weight + 1 (RTAB-Map
    merges the two; we keep both so frame ids stay aligned with the ground
    truth). WM is scored through an incremental inverted index
    (:class:`dynlcd.bow.InvertedIndex`), so a frame costs its posting lists,
    not a rebuild over WM.

Acceptance
    ``"rtabmap"``: the loop hypothesis is the WM location of highest
    posterior, and it is accepted when the sum of all loop hypotheses,
    ``1 - p(new)``, reaches ``loop_threshold`` (0.11, ``Rtabmap/LoopThr``),
    there are at least two WM locations, and, if given, ``verify(t, j)``
    agrees (geometry). ``"max"`` (departure, the former rule): the highest
    single posterior must reach the threshold.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from dynlcd._checks import as_1d, check_choice, check_fraction, check_int
from dynlcd.bow import InvertedIndex, Signature, Vocabulary, similarity

__all__ = [
    "likelihood",
    "TransitionModel",
    "BayesFilter",
    "RtabmapConfig",
    "RtabmapDetector",
    "LcdResult",
    "RTABMAP_PREDICTION",
    "LIKELIHOODS",
    "TRANSITIONS",
    "ACCEPTANCES",
    "traversals_truth",
]

log = logging.getLogger(__name__)

#: RTAB-Map's ``Bayes/PredictionLC`` default: {new, same place, neighbour 1, 2, ...}.
RTABMAP_PREDICTION = (0.1, 0.36, 0.30, 0.16, 0.062, 0.0151, 0.00255, 0.000324, 2.5e-05, 1.3e-06, 4.8e-08,
                      1.2e-09, 1.9e-11, 2.2e-13, 1.7e-15, 8.5e-18, 2.9e-20, 6.9e-23)

#: Likelihood rules: RTAB-Map's (default) and the former z-score rule (a departure).
LIKELIHOODS = ("rtabmap", "zscore")
#: Transition rules: RTAB-Map's graph model (default) and the former proportional one (a departure).
TRANSITIONS = ("rtabmap", "proportional")
#: Acceptance rules: RTAB-Map's 1 - p(new) (default) and the former highest posterior (a departure).
ACCEPTANCES = ("rtabmap", "max")

_EPS = 1e-4  # RTAB-Map's epsilon in adjustLikelihood


def likelihood(scores: np.ndarray, method: str = "rtabmap") -> tuple[float, np.ndarray]:
    """Likelihood of the new-location hypothesis and of each WM location.

    Parameters
    ----------
    scores : ndarray, shape (K,), float
        Similarities ``s_j`` of the current location to the K WM locations.
    method : {"rtabmap", "zscore"}
        See the module docstring ("zscore" is a departure from RTAB-Map).

    Returns
    -------
    l_new : float
    l : ndarray, shape (K,), float64
    """
    check_choice(method, "method", LIKELIHOODS)
    s = as_1d(scores, "scores", dtype=np.float64)
    if method == "zscore":
        if len(s) == 0:
            return 1.0, s.copy()
        mu, sigma = s.mean(), s.std()
        if sigma <= 1e-12 * max(1.0, abs(mu)):
            return 1.0, np.ones_like(s)
        lik = np.where(s >= mu + sigma, (s - mu) / sigma + 1.0, 1.0)
        return float(mu / sigma + 1.0), lik
    v = s[s > 0]
    mu = float(v.mean()) if len(v) else 0.0
    sigma = float(np.sqrt(((v - mu) ** 2).sum() / (len(v) - 1))) if len(v) > 1 else 0.0
    lik = np.ones_like(s)
    stand_out = (s > mu + sigma) & (mu != 0)
    lik[stand_out] = (s[stand_out] - (sigma - _EPS)) / mu
    some = bool(stand_out.any()) or bool(np.any((s == 1.0) & (sigma == 0)))
    l_new = mu / sigma + 1.0 if (sigma > _EPS and some) else 2.0
    return float(l_new), lik


@dataclass(frozen=True)
class TransitionModel:
    """``p(S_t | S_{t-1})`` (see the module docstring).

    Attributes
    ----------
    virtual_prior : float
        p(new | new) (``Bayes/VirtualPlacePriorThr`` = 0.9).
    prediction : tuple of float
        ``(p(new | j), w_0, w_1, ...)``: probability of leaving a loop for a new
        location, then the weight of j itself and of neighbours at graph
        distance 1, 2, ...
    method : {"rtabmap", "proportional"}
        RTAB-Map's column (missing neighbours' mass to j itself, loop links
        followed), or the former proportional renormalisation over time
        neighbours (a departure).
    """

    virtual_prior: float = 0.9
    prediction: tuple = RTABMAP_PREDICTION
    method: str = "rtabmap"

    def __post_init__(self):
        check_fraction(self.virtual_prior, "virtual_prior")
        p = np.asarray(self.prediction, float)
        if p.ndim != 1 or len(p) < 2 or (p < 0).any() or not 0 <= p[0] <= 1 or p[1:].sum() <= 0:
            raise ValueError(f"prediction: expected (p_new in [0, 1], w_0 >= 0, ...) with some w > 0, got {self.prediction}")
        check_choice(self.method, "method", TRANSITIONS)

    @property
    def depth(self) -> int:
        """Deepest graph distance that gets a weight (``len(prediction) - 2``)."""
        return len(self.prediction) - 2

    def predict(self, p_new: float, ids: np.ndarray, posterior: np.ndarray, *,
                memory: np.ndarray | None = None, links: dict | None = None) -> tuple[float, np.ndarray]:
        """Prior over {new} U ids from the previous posterior over the same ids.

        Parameters
        ----------
        p_new : float
            Previous posterior of "new".
        ids : ndarray, shape (K,), int
            Sorted WM location ids (frame indices) of this step.
        posterior : ndarray, shape (K,)
            Previous posterior of each id (0 for ids new to WM).
        memory : ndarray, int, optional
            Sorted ids of every location the graph can be walked through (WM
            and STM; default ``ids``). Neighbour links join consecutive ids.
        links : dict, optional
            Loop-closure links: ``{id: set of ids}`` (both directions).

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
        prior_new = self.virtual_prior * p_new + p0 * post.sum()
        base = (1.0 - self.virtual_prior) * p_new / k
        if self.method == "proportional":
            lo = ids[0]
            span = ids[-1] - lo + 1
            dense_mask = np.zeros(span)
            dense_mask[ids - lo] = 1.0
            dense_post = np.zeros(span)
            dense_post[ids - lo] = post
            norm = _conv_same(dense_mask, kern)
            share = np.where(norm > 0, dense_post / np.where(norm > 0, norm, 1), 0.0)
            spread = (1.0 - p0) * _conv_same(share, kern) * dense_mask
            return float(prior_new), spread[ids - lo] + base
        mem = ids if memory is None else np.union1d(np.asarray(memory, dtype=np.int64), ids)
        depth = self.depth
        target = float(np.sum(self.prediction)) - p0  # what a column's neighbours should add up to
        # chain-only columns, vectorised: walk the dense id range, a gap (not in memory) of the
        # chain stops the walk, so each gap is widened to more than `depth` empty slots
        lo = mem[0]
        gap = np.zeros(mem[-1] - lo + 1, dtype=np.int64)
        gap[mem - lo] = 1
        missing = np.cumsum(1 - gap)  # ids not in memory up to each id
        pos = (mem - lo) + depth * missing[mem - lo]
        n_slots = int(pos[-1]) + 1
        in_wm = np.zeros(n_slots)
        ids_pos = pos[np.searchsorted(mem, ids)]
        in_wm[ids_pos] = 1.0
        raw_sum = _conv_same(in_wm, kern)[ids_pos]  # sum of weights each column gives to WM
        deficit = np.maximum(target - raw_sum, 0.0)
        total = raw_sum + deficit
        scale = np.where(np.abs(total - (1.0 - p0)) > 1e-4, (1.0 - p0) / np.where(total > 0, total, 1.0), 1.0)
        exact = _loop_columns(ids, mem, links, depth) if links else {}
        weight = post * scale
        self_part = weight * deficit
        if exact:
            ex = np.searchsorted(ids, np.fromiter(exact, np.int64, len(exact)))
            weight = weight.copy()
            weight[ex] = 0.0
            self_part = self_part.copy()
            self_part[ex] = 0.0
        dense_w = np.zeros(n_slots)
        dense_w[ids_pos] = weight
        prior = _conv_same(dense_w, kern)[ids_pos] + self_part + base
        for j, (rows, vals) in exact.items():
            c = _rtabmap_column(vals, rows, j, ids, w, target, p0)
            prior += post[np.searchsorted(ids, j)] * c
        return float(prior_new), prior

    def matrix(self, ids: np.ndarray, *, memory: np.ndarray | None = None, links: dict | None = None) -> np.ndarray:
        """The full (K + 1) x (K + 1) transition matrix (row/column 0: "new"), from the definition.

        Column i is ``p(S_t = . | S_{t-1} = i)``; for tests and small examples
        (it walks the graph from every location).
        """
        ids = np.asarray(ids, dtype=np.int64)
        k = len(ids)
        p0 = float(self.prediction[0])
        w = np.asarray(self.prediction[1:], float)
        T = np.zeros((k + 1, k + 1))
        T[0, 0] = self.virtual_prior
        T[1:, 0] = (1.0 - self.virtual_prior) / k
        T[0, 1:] = p0
        mem = ids if memory is None else np.union1d(np.asarray(memory, dtype=np.int64), ids)
        if self.method == "proportional":
            d = np.abs(ids[:, None] - ids[None, :])
            W = np.where(d < len(w), w[np.minimum(d, len(w) - 1)], 0.0)
            T[1:, 1:] = (1 - p0) * W / W.sum(0, keepdims=True)
            return T
        target = float(np.sum(self.prediction)) - p0
        in_mem = set(mem.tolist())
        for i, j in enumerate(ids):
            rows, vals = _walk(int(j), in_mem, links or {}, self.depth, ids)
            T[1:, 1 + i] = _rtabmap_column(vals, rows, int(j), ids, w, target, p0)
        return T


def _conv_same(a: np.ndarray, kern: np.ndarray) -> np.ndarray:
    """Centred convolution with an odd, symmetric kernel; output has len(a)."""
    h = (len(kern) - 1) // 2
    return np.convolve(a, kern)[h:h + len(a)]


def _walk(j: int, in_mem: set, links: dict, depth: int, ids: np.ndarray):
    """Graph distance from j to the WM locations within ``depth`` (BFS through the ids in ``in_mem``).

    Returns positions in ``ids`` and distances (int arrays).
    """
    seen = {j: 0}
    frontier = deque([j])
    while frontier:
        u = frontier.popleft()
        d = seen[u]
        if d == depth:
            continue
        for v in (u - 1, u + 1, *links.get(u, ())):
            if v in in_mem and v not in seen:
                seen[v] = d + 1
                frontier.append(v)
    nodes = np.fromiter(seen, np.int64, len(seen))
    dist = np.fromiter(seen.values(), np.int64, len(seen))
    pos = np.searchsorted(ids, nodes)
    ok = (pos < len(ids)) & (ids[np.minimum(pos, len(ids) - 1)] == nodes)
    return pos[ok], dist[ok]


def _rtabmap_column(dist: np.ndarray, rows: np.ndarray, j: int, ids: np.ndarray, w: np.ndarray,
                    target: float, p0: float) -> np.ndarray:
    """One column of RTAB-Map's prediction over WM (the "new" entry, p0, excluded)."""
    col = np.zeros(len(ids))
    col[rows] = w[dist]
    total = col.sum()
    if total < target:  # missing neighbours: their mass to the location itself
        col[np.searchsorted(ids, j)] += target - total
        total = target
    if abs(total - (1.0 - p0)) > 1e-4:
        col *= (1.0 - p0) / total
    return col


def _loop_columns(ids: np.ndarray, mem: np.ndarray, links: dict, depth: int) -> dict:
    """Exact columns (walked) of the WM locations whose walk may use a loop link.

    A walk of ``depth`` steps can only use a loop link if it reaches one of
    its ends along the chain first, so only ids within ``depth - 1`` of an
    end need walking; the rest are chain-only columns.
    """
    ends = np.fromiter((u for u, vs in links.items() if vs), np.int64)
    if len(ends) == 0:
        return {}
    near = np.unique((ends[:, None] + np.arange(-depth + 1, depth)[None]).ravel())
    near = near[np.isin(near, ids)]
    if len(near) == 0:
        return {}
    in_mem = set(mem.tolist())
    return {int(j): _walk(int(j), in_mem, links, depth, ids) for j in near}


class BayesFilter:
    """Discrete Bayes filter of Eq. 3 over {new} U WM, tracking a changing WM.

    Parameters
    ----------
    transition : TransitionModel, optional
    likelihood : {"rtabmap", "zscore"}
        See :func:`likelihood`.
    """

    def __init__(self, transition: TransitionModel | None = None, likelihood: str = "rtabmap"):
        check_choice(likelihood, "likelihood", LIKELIHOODS)
        self.transition = transition or TransitionModel()
        self.likelihood = likelihood
        self.p_new = 1.0
        self._ids: np.ndarray = np.zeros(0, dtype=np.int64)
        self._vals: np.ndarray = np.zeros(0)

    @property
    def posterior(self) -> dict[int, float]:
        """Current posterior of each WM id (copy)."""
        return dict(zip(self._ids.tolist(), self._vals.tolist(), strict=True))

    def reset(self) -> None:
        """Forget the posterior (WM emptied)."""
        self.p_new, self._ids, self._vals = 1.0, np.zeros(0, dtype=np.int64), np.zeros(0)

    def update(self, ids: np.ndarray, scores: np.ndarray, *, memory: np.ndarray | None = None,
               links: dict | None = None) -> tuple[float, np.ndarray]:
        """One predict + update step.

        Parameters
        ----------
        ids : ndarray, shape (K,), int
            Sorted, unique WM location ids searched this step.
        scores : ndarray, shape (K,)
            Their similarities to the current location.
        memory, links
            The graph (see :meth:`TransitionModel.predict`).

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
        if len(self._ids) == 0 and self.transition.method == "rtabmap":
            prev = np.ones(len(ids))  # RTAB-Map's first posterior is uniform (the new place too)
        else:
            prev = np.zeros(len(ids))
            pos = np.searchsorted(self._ids, ids)
            ok = pos < len(self._ids)
            ok[ok] = self._ids[pos[ok]] == ids[ok]
            prev[ok] = self._vals[pos[ok]]
        # mass of hypotheses that left WM is dropped; renormalise what remains
        total = self.p_new + prev.sum()
        p_new_prev = self.p_new / total if total > 0 else 1.0
        prev = prev / total if total > 0 else prev
        prior_new, prior = self.transition.predict(p_new_prev, ids, prev, memory=memory, links=links)
        l_new, lik = likelihood(scores, self.likelihood)
        un_new, un = l_new * prior_new, lik * prior
        z = un_new + un.sum()
        self.p_new = float(un_new / z)
        post = un / z
        self._ids, self._vals = ids.copy(), post
        return self.p_new, post


@dataclass(frozen=True)
class RtabmapConfig:
    """Settings of :class:`RtabmapDetector` (RTAB-Map parameter names in brackets).

    Attributes
    ----------
    nndr : float
        NNDR ratio of the vocabulary [Kp/NndrRatio = 0.8].
    similarity : {"tfidf", "pairs", "cosine"}
        [Kp/TfIdfLikelihoodUsed = true -> "tfidf"]; "cosine" rebuilds the
        scores over WM every frame (no incremental form).
    stm_size : int
        [Mem/STMSize = 10].
    loop_threshold : float
        [Rtabmap/LoopThr = 0.11].
    virtual_prior : float
        [Bayes/VirtualPlacePriorThr = 0.9].
    prediction : tuple
        [Bayes/PredictionLC].
    time_budget_ms : float or None
        [Rtabmap/TimeThr = 700 ms in the releases of Labbé & Michaud 2013;
        0 or None: no limit, today's default].
    memory_threshold : int
        Maximum WM size, 0 = no limit [Rtabmap/MemoryThr = 0].
    max_retrieved : int
        Neighbours brought back from LTM after a loop [Rtabmap/MaxRetrieved = 2].
    rehearsal_similarity : float
        ["pairs" similarity to the previous location above which it is rehearsed;
        Mem/RehearsalSimilarity = 0.6].
    likelihood : {"rtabmap", "zscore"}
        RTAB-Map's adjustLikelihood, or the former rule (a departure).
    acceptance : {"rtabmap", "max"}
        1 - p(new) against the threshold (RTAB-Map), or the highest single
        posterior (a departure).
    transition : {"rtabmap", "proportional"}
        RTAB-Map's graph transition model, or the former one (a departure).
    index : {"auto", "brute", "flann", "kdtree"}
        Word lookup of the vocabulary (:class:`dynlcd.bow.Vocabulary`).
    """

    nndr: float = 0.8
    similarity: str = "tfidf"
    stm_size: int = 10
    loop_threshold: float = 0.11
    virtual_prior: float = 0.9
    prediction: tuple = RTABMAP_PREDICTION
    time_budget_ms: float | None = 700.0
    memory_threshold: int = 0
    max_retrieved: int = 2
    rehearsal_similarity: float = 0.6
    likelihood: str = "rtabmap"
    acceptance: str = "rtabmap"
    transition: str = "rtabmap"
    index: str = "auto"

    def __post_init__(self):
        check_int(self.stm_size, "stm_size", minimum=0)
        check_fraction(self.loop_threshold, "loop_threshold")
        check_int(self.memory_threshold, "memory_threshold", minimum=0)
        check_int(self.max_retrieved, "max_retrieved", minimum=0)
        if self.time_budget_ms is not None and not self.time_budget_ms >= 0:
            raise ValueError(f"time_budget_ms: expected >= 0 or None, got {self.time_budget_ms}")
        check_choice(self.similarity, "similarity", ("tfidf", "pairs", "cosine"))
        for name, allowed in (("likelihood", LIKELIHOODS), ("acceptance", ACCEPTANCES),
                              ("transition", TRANSITIONS)):
            check_choice(getattr(self, name), name, allowed)

    def departures(self) -> list[str]:
        """The settings that depart from RTAB-Map's rules (empty for the defaults)."""
        return [f"{n}={getattr(self, n)!r}" for n in ("likelihood", "acceptance", "transition")
                if getattr(self, n) != "rtabmap"]


@dataclass
class LcdResult:
    """Per-frame output of :meth:`RtabmapDetector.run`.

    Attributes
    ----------
    hypothesis : ndarray (T,), int64
        WM location of highest posterior (``-1``: WM empty).
    score : ndarray (T,), float64
        The acceptance statistic (``"rtabmap"``: 1 - p(new); ``"max"``: the
        hypothesis' posterior; 0 when WM is empty): the score to threshold
        for PR curves.
    accepted : ndarray (T,), bool
        ``score >= loop_threshold`` (and the other checks passed).
    p_new : ndarray (T,), float64
        Posterior of "new location".
    wm_size, ltm_size : ndarray (T,), int64
    n_words : ndarray (T,), int64
        Vocabulary size after the frame.
    seconds : ndarray (T,), float64
        Update time (quantisation + filter + memory), descriptor extraction excluded.
    p_best : ndarray (T,), float64
        Posterior of the hypothesis alone.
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
    p_best: np.ndarray | None = None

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
        self.vocabulary = Vocabulary(dim, nndr=self.config.nndr, index=self.config.index)
        self.filter = BayesFilter(TransitionModel(self.config.virtual_prior, tuple(self.config.prediction),
                                                  self.config.transition), self.config.likelihood)
        self.verify = verify
        self.signatures: list[Signature] = []
        self.weights: list[int] = []
        self.stm: list[int] = []
        self.wm: list[int] = []  # kept sorted
        self.ltm: set[int] = set()
        self.links: dict[int, set[int]] = {}  # loop-closure links (both directions)
        self.index = InvertedIndex()  # holds WM (and STM while localising)
        self._index_has_stm = False
        self._rows: list[dict] = []

    # -- memory ------------------------------------------------------------

    def _to_ltm(self, n: int, protected: set[int]):
        """Move up to n WM locations of lowest weight (oldest first) to LTM."""
        cand = [j for j in self.wm if j not in protected]
        cand.sort(key=lambda j: (self.weights[j], j))
        moved = cand[:n]
        for j in moved:  # words seen only in LTM leave the search (RTAB-Map's dictionary upkeep)
            self.vocabulary.reference(self.signatures[j].words, -1)
            self.index.remove(j)
        if moved:
            gone = set(moved)
            self.wm = [j for j in self.wm if j not in gone]
            self.ltm |= gone
        return moved

    def _retrieve(self, j: int):
        """Bring the graph neighbours of j (time, then loop links) back from LTM to WM."""
        near = [i for d in range(1, self.config.max_retrieved + 1) for i in (j - d, j + d)]
        near += sorted(self.links.get(j, ()))
        back = list(dict.fromkeys(i for i in near if i in self.ltm))[: self.config.max_retrieved]
        for i in back:
            self.ltm.discard(i)
            self.vocabulary.reference(self.signatures[i].words, +1)
            self.index.add(i, self.signatures[i])
        if back:
            self.wm = sorted(self.wm + back)
        return back

    def _scores(self, sig: Signature, ids: np.ndarray) -> np.ndarray:
        if self.config.similarity == "cosine":
            return similarity(sig, [self.signatures[j] for j in ids], "cosine")
        return self.index.scores(sig, ids, self.config.similarity)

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
            ``hypothesis``, ``score``, ``p_best``, ``accepted``, ``p_new``,
            ``wm_size``, ``ltm_size``, ``n_words``, ``seconds``.
        """
        t0 = time.perf_counter()
        cfg = self.config
        if localize:
            if not self.signatures:
                raise ValueError("localize: the map is empty; process some frames with localize=False first")
            if not self._index_has_stm:
                for j in self.stm:
                    self.index.add(j, self.signatures[j])
                self._index_has_stm = True
            words = self.vocabulary.quantize(descriptors, add=False)
            sig = Signature.from_ids(words)
            t = -1
            ids = np.asarray(sorted(self.wm + self.stm), dtype=np.int64)
        else:
            if self._index_has_stm:
                for j in self.stm:
                    self.index.remove(j)
                self._index_has_stm = False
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
                j = self.stm.pop(0)
                self.wm.append(j)  # ids grow, so WM stays sorted
                self.index.add(j, self.signatures[j])
            ids = np.asarray(self.wm, dtype=np.int64)
        hyp, score, p_best, accepted, p_new = -1, 0.0, 0.0, False, 1.0
        if len(ids):
            s = self._scores(sig, ids)
            memory = ids if localize else np.asarray(self.wm + self.stm, dtype=np.int64)
            p_new, post = self.filter.update(ids, s, memory=memory, links=self.links)
            b = int(np.argmax(post))
            hyp, p_best = int(ids[b]), float(post[b])
            if cfg.acceptance == "rtabmap":
                score = 1.0 - p_new
                accepted = score >= cfg.loop_threshold and len(ids) > 1
            else:
                score = p_best
                accepted = score >= cfg.loop_threshold
            accepted = accepted and (self.verify is None or bool(self.verify(t, hyp)))
        else:
            self.filter.reset()
        protected: set[int] = set()
        if hyp >= 0:
            protected = {hyp + d for d in range(-cfg.max_retrieved, cfg.max_retrieved + 1)}
        if accepted and not localize:
            self._retrieve(hyp)
            self.links.setdefault(t, set()).add(hyp)
            self.links.setdefault(hyp, set()).add(t)
        # memory management: size limit, then time budget
        if not localize and cfg.memory_threshold and len(self.wm) > cfg.memory_threshold:
            self._to_ltm(len(self.wm) - cfg.memory_threshold, protected)
        elapsed = time.perf_counter() - t0
        if not localize and cfg.time_budget_ms and elapsed * 1e3 > cfg.time_budget_ms and self.wm:
            excess = 1.0 - cfg.time_budget_ms / (elapsed * 1e3)
            self._to_ltm(int(np.ceil(excess * len(self.wm))), protected)
        row = dict(id=t, hypothesis=hyp, score=score, p_best=p_best, accepted=bool(accepted), p_new=float(p_new),
                   wm_size=len(self.wm), ltm_size=len(self.ltm), n_words=len(self.vocabulary),
                   seconds=time.perf_counter() - t0)
        self._rows.append(row)
        return row

    def run(self, frames: Iterable[np.ndarray], extractor=None, *, localize: bool = False,
            progress: bool = False) -> LcdResult:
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
        progress : bool
            Show a progress bar (tqdm).

        Returns
        -------
        LcdResult
            For the frames processed by this call.
        """
        start = len(self._rows)
        if progress:
            from tqdm.auto import tqdm

            frames = tqdm(frames, desc="rtabmap", leave=False)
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
                         col("n_words", np.int64), col("seconds", float), self.config,
                         p_best=col("p_best", float))
