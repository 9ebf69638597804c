"""RTAB-Map-style loop-closure detector: incremental words, the Bayes filter, STM / WM / LTM.

Seed 004 runs its descriptors through RTAB-Map (Labbé & Michaud, IEEE T-RO
2013). :class:`RtabmapDetector` follows RTAB-Map's own rules, read from its
public source (``corelib/src/Rtabmap.cpp``, ``Memory.cpp``,
``BayesFilter.cpp``), with the defaults of its ``Parameters.h``; every field
of :class:`RtabmapConfig` names the RTAB-Map parameter it stands for
(:data:`RTABMAP_PARAMETERS`, :meth:`RtabmapConfig.from_parameters`), in its
units. Where this detector departs from RTAB-Map it says so here.

A frame, step by step (:meth:`RtabmapDetector.process`)
    1. **Features.** At most ``max_features`` descriptors are kept, the
       strongest first when scores are given (``Kp/MaxFeatures`` = 500).
    2. **Bad signature** (``Kp/BadSignRatio`` = 0.5): an image with fewer
       than ``int(bad_sign_ratio * max_features)`` descriptors (with
       ``max_features = 0``: ``bad_sign_ratio`` times the mean number of
       words per location in memory) gets no words and no loop search; it
       still becomes a location (``Mem/BadSignaturesIgnored`` = false). With
       RTAB-Map's defaults that is any image with fewer than 250 descriptors.
    3. **Words.** Descriptors are quantised to the incremental vocabulary
       (:class:`dynlcd.bow.Vocabulary`, ``Kp/NndrRatio`` = 0.8); the location
       enters Short-Term Memory (STM, ``Mem/STMSize`` = 10), linked in time to
       the previous location.
    4. **Rehearsal** (``Mem/RehearsalSimilarity`` = 0.6): when the new
       location's "pairs" similarity to the previous one (RTAB-Map's
       ``Signature::compareTo``) reaches the threshold, the new location is
       merged into the previous one (``Mem/RehearsalIdUpdatedToNewOne`` =
       false): the previous one keeps its words, its weight grows by one, and
       the frame now belongs to it. ``rehearsal="weight"`` (a departure, this
       module's former rule) keeps both and only passes the weight on. The
       oldest STM location moves to Working Memory (WM) when STM is full.
    5. **Likelihood** over WM (:func:`dynlcd.bayes_filter.likelihood`):
       tf-idf (``Kp/TfIdfLikelihoodUsed`` = true) with ``N`` and the word
       counts over every signature in memory, STM and the current one
       included (:class:`dynlcd.bow.InvertedIndex`), then ``adjustLikelihood``.
    6. **Eq. 3**, the discrete Bayes filter (:class:`dynlcd.bayes_filter.BayesFilter`;
       ``Bayes/VirtualPlacePriorThr`` = 0.9, ``Bayes/PredictionLC``,
       ``Bayes/FullPredictionUpdate`` = false: the prediction is updated
       incrementally).
    7. **Acceptance.** The hypothesis is the WM location of highest
       posterior (the highest id among ties, as RTAB-Map walks its map
       backwards); it is accepted when the sum of all loop hypotheses,
       ``1 - p(new)``, reaches ``Rtabmap/LoopThr`` = 0.11, WM holds at least
       two locations, and ``verify(t, j)`` (geometry, optional) agrees. An
       accepted loop adds a loop-closure link. ``acceptance="max"``
       (departure, the former rule): the highest single posterior must reach
       the threshold.
    8. **Retrieval** (when memory is managed): on every frame, the
       neighbours of the highest hypothesis in time, then through loop
       links, nearest first (within a margin, the newest first), are
       immunised from transfer, and up to ``Rtabmap/MaxRetrieved`` = 2 of
       them come back from Long-Term Memory (LTM).
    9. **Transfer.** When an update exceeds the time budget
       (``Rtabmap/TimeThr``, 0 = none, today's default; 700 ms in the releases
       of Labbé & Michaud 2013) or WM exceeds ``Rtabmap/MemoryThr`` (0 =
       none), the WM locations of lowest weight, oldest first, that are not
       immunised move to LTM; words referenced only by LTM locations leave
       the vocabulary search until a location using them is retrieved.

Localisation mode (``Mem/IncrementalMemory`` = false, ``process(localize=True)``)
    The map is fixed: the descriptors are looked up without adding words,
    the current signature counts in tf-idf's ``N`` while it is scored and is
    then dropped, and the search covers the whole map (WM and STM).

Frames and locations
    A location is named by its first frame. With rehearsal several
    consecutive frames share a location; :class:`dynlcd.rtabmap_eval.LcdResult`
    records which, and a hypothesis is right when any frame of its location
    is a true match.

Departures kept as named settings: ``likelihood="standout"`` / ``"zscore"``,
``acceptance="max"``, ``transition="proportional"``, ``rehearsal="weight"``
(the ``"former"`` preset). RTAB-Map features that are not modelled: the
metric parts (odometry, proximity detection, graph optimisation),
intermediate nodes, ``Rtabmap/LoopRatio`` (0 by default), ``Mem/RecentWmRatio``
and the other transfer protections of ``Memory::getRemovableSignatures``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from dynlcd._checks import check_choice, check_fraction, check_int
from dynlcd._presets import Presets
from dynlcd.bayes_filter import (
    LIKELIHOODS,
    RTABMAP_PREDICTION,
    TRANSITIONS,
    BayesFilter,
    TransitionModel,
    likelihood,
)
from dynlcd.bow import InvertedIndex, Signature, Vocabulary, similarity
from dynlcd.rtabmap_eval import LcdResult

__all__ = ["RtabmapConfig", "RtabmapDetector", "PRESETS", "RTABMAP_PARAMETERS", "ACCEPTANCES", "REHEARSALS"]

log = logging.getLogger(__name__)

#: Acceptance rules: RTAB-Map's 1 - p(new) (default) and the former highest posterior (a departure).
ACCEPTANCES = ("rtabmap", "max")
#: Rehearsal rules: RTAB-Map's merge (default) and the former weight-only update (a departure).
REHEARSALS = ("merge", "weight")

#: RTAB-Map parameter -> :class:`RtabmapConfig` field (values in RTAB-Map's units; see ``from_parameters``).
RTABMAP_PARAMETERS = {
    "Kp/NndrRatio": "nndr",
    "Kp/TfIdfLikelihoodUsed": "similarity",
    "Kp/MaxFeatures": "max_features",
    "Kp/BadSignRatio": "bad_sign_ratio",
    "Mem/STMSize": "stm_size",
    "Mem/RehearsalSimilarity": "rehearsal_similarity",
    "Rtabmap/LoopThr": "loop_threshold",
    "Rtabmap/TimeThr": "time_budget_ms",
    "Rtabmap/MemoryThr": "memory_threshold",
    "Rtabmap/MaxRetrieved": "max_retrieved",
    "Bayes/VirtualPlacePriorThr": "virtual_prior",
    "Bayes/PredictionLC": "prediction",
    "Bayes/FullPredictionUpdate": "full_prediction_update",
}


def _as_bool(v: Any, name: str) -> bool:
    if isinstance(v, str):
        if v.strip().lower() in ("true", "1"):
            return True
        if v.strip().lower() in ("false", "0"):
            return False
        raise ValueError(f"{name}: expected true or false, got {v!r}")
    return bool(v)


@dataclass(frozen=True)
class RtabmapConfig:
    """Settings of :class:`RtabmapDetector` (the RTAB-Map parameter and its default in brackets).

    Attributes
    ----------
    nndr : float
        NNDR ratio of the vocabulary [Kp/NndrRatio = 0.8].
    similarity : {"tfidf", "pairs", "cosine"}
        [Kp/TfIdfLikelihoodUsed = true -> "tfidf"; false -> "pairs"]; "cosine"
        (not RTAB-Map's) rebuilds the scores over WM every frame.
    max_features : int
        Descriptors kept per image, strongest first; 0 = all [Kp/MaxFeatures = 500].
    bad_sign_ratio : float
        An image with fewer than ``int(bad_sign_ratio * max_features)``
        descriptors (``max_features = 0``: times the mean words per location
        in memory) is a bad signature: no words, no search [Kp/BadSignRatio = 0.5].
    stm_size : int
        [Mem/STMSize = 10].
    rehearsal_similarity : float
        "pairs" similarity to the previous location from which the two merge;
        1 turns rehearsal off [Mem/RehearsalSimilarity = 0.6].
    loop_threshold : float
        [Rtabmap/LoopThr = 0.11].
    time_budget_ms : float or None
        [Rtabmap/TimeThr = 0: None, no limit; 700 in the releases of Labbé & Michaud 2013].
        A budget makes results depend on the machine's speed.
    memory_threshold : int
        Maximum WM size, 0 = no limit [Rtabmap/MemoryThr = 0].
    max_retrieved : int
        Locations brought back from LTM per frame [Rtabmap/MaxRetrieved = 2].
    virtual_prior : float
        [Bayes/VirtualPlacePriorThr = 0.9].
    prediction : tuple
        [Bayes/PredictionLC].
    full_prediction_update : bool
        Rebuild the whole prediction each frame [Bayes/FullPredictionUpdate = false]; same numbers.
    likelihood : {"rtabmap", "standout", "zscore"}
        RTAB-Map's adjustLikelihood, or a former rule (a departure).
    acceptance : {"rtabmap", "max"}
        1 - p(new) against the threshold (RTAB-Map), or the highest single
        posterior (a departure).
    transition : {"rtabmap", "proportional"}
        RTAB-Map's graph transition model, or the former one (a departure).
    rehearsal : {"merge", "weight"}
        Rehearsal merges (RTAB-Map) or only passes the weight on (a departure).
    index : {"auto", "brute", "flann", "kdtree"}
        Word lookup of the vocabulary (:class:`dynlcd.bow.Vocabulary`).
    """

    nndr: float = 0.8
    similarity: str = "tfidf"
    max_features: int = 500
    bad_sign_ratio: float = 0.5
    stm_size: int = 10
    rehearsal_similarity: float = 0.6
    loop_threshold: float = 0.11
    time_budget_ms: float | None = None
    memory_threshold: int = 0
    max_retrieved: int = 2
    virtual_prior: float = 0.9
    prediction: tuple = RTABMAP_PREDICTION
    full_prediction_update: bool = False
    likelihood: str = "rtabmap"
    acceptance: str = "rtabmap"
    transition: str = "rtabmap"
    rehearsal: str = "merge"
    index: str = "auto"

    def __post_init__(self):
        check_int(self.stm_size, "stm_size", minimum=0)
        check_int(self.max_features, "max_features", minimum=0)
        check_fraction(self.bad_sign_ratio, "bad_sign_ratio")
        check_fraction(self.rehearsal_similarity, "rehearsal_similarity")
        check_fraction(self.loop_threshold, "loop_threshold")
        check_int(self.memory_threshold, "memory_threshold", minimum=0)
        check_int(self.max_retrieved, "max_retrieved", minimum=0)
        if self.time_budget_ms is not None and not self.time_budget_ms >= 0:
            raise ValueError(f"time_budget_ms: expected >= 0 or None, got {self.time_budget_ms}")
        check_choice(self.similarity, "similarity", ("tfidf", "pairs", "cosine"))
        for name, allowed in (("likelihood", LIKELIHOODS), ("acceptance", ACCEPTANCES),
                              ("transition", TRANSITIONS), ("rehearsal", REHEARSALS)):
            check_choice(getattr(self, name), name, allowed)
        object.__setattr__(self, "prediction", tuple(float(p) for p in self.prediction))

    def departures(self) -> list[str]:
        """The settings that depart from RTAB-Map's rules (empty for the defaults)."""
        rules = {"likelihood": "rtabmap", "acceptance": "rtabmap", "transition": "rtabmap", "rehearsal": "merge"}
        return [f"{n}={getattr(self, n)!r}" for n, v in rules.items() if getattr(self, n) != v]

    def parameters(self) -> dict[str, Any]:
        """The settings as RTAB-Map parameters (``{"Kp/MaxFeatures": 500, ...}``), in RTAB-Map's units."""
        out: dict[str, Any] = {}
        for name, f in RTABMAP_PARAMETERS.items():
            v = getattr(self, f)
            if f == "similarity":
                v = v == "tfidf"
            elif f == "time_budget_ms":
                v = 0.0 if v is None else float(v)
            elif f == "prediction":
                v = " ".join(f"{p:g}" for p in v)
            out[name] = v
        return out

    @classmethod
    def from_parameters(cls, params: Mapping[str, Any], base: RtabmapConfig | str | None = None) -> RtabmapConfig:
        """A config from RTAB-Map parameters (values as numbers or as RTAB-Map's strings).

        Parameters
        ----------
        params : mapping
            ``{"Rtabmap/LoopThr": "0.15", "Kp/MaxFeatures": 0, ...}``; keys of
            :data:`RTABMAP_PARAMETERS`.
        base : RtabmapConfig or str, optional
            The config (or preset name) the parameters change; default RTAB-Map's defaults.

        Examples
        --------
        >>> c = RtabmapConfig.from_parameters({"Rtabmap/TimeThr": "0", "Kp/TfIdfLikelihoodUsed": "false"})
        >>> c.time_budget_ms, c.similarity
        (None, 'pairs')
        """
        unknown = sorted(set(params) - set(RTABMAP_PARAMETERS))
        if unknown:
            raise ValueError(f"params: unknown RTAB-Map parameter(s) {unknown}; expected some of {sorted(RTABMAP_PARAMETERS)}")
        kinds = {f.name: f.type for f in fields(cls)}
        changes: dict[str, Any] = {}
        for name, v in params.items():
            f = RTABMAP_PARAMETERS[name]
            if f == "similarity":
                changes[f] = "tfidf" if _as_bool(v, name) else "pairs"
            elif f == "full_prediction_update":
                changes[f] = _as_bool(v, name)
            elif f == "time_budget_ms":
                changes[f] = float(v) or None
            elif f == "prediction":
                changes[f] = tuple(float(x) for x in (v.split() if isinstance(v, str) else v))
            elif "int" in str(kinds[f]):
                changes[f] = int(v)
            else:
                changes[f] = float(v)
        return replace(PRESETS.resolve(base or "rtabmap"), **changes)


#: Named settings. ``"rtabmap"``: RTAB-Map's ``Parameters.h`` defaults (the
#: rules above). ``"paper"``: what seed 004 plausibly ran (RTAB-Map's releases
#: of 2016-2024 with their defaults compared an image's descriptors with half
#: the *mean* words per location in memory, ``Kp/MaxFeatures`` only for the
#: very first image; here ``Kp/MaxFeatures = 0``, the same rule, since no
#: image of this book holds 500 descriptors). ``"former"``: this module's
#: earlier rules (every departure) on top of ``"paper"``.
PRESETS: Presets[RtabmapConfig] = Presets("RTAB-Map detector", {
    "rtabmap": RtabmapConfig(),
    "paper": RtabmapConfig(max_features=0),
    "former": RtabmapConfig(max_features=0, likelihood="zscore", acceptance="max", transition="proportional",
                            rehearsal="weight"),
})


class RtabmapDetector:
    """Incremental BoW + Bayes-filter loop-closure detector with STM / WM / LTM (see the module docstring).

    Parameters
    ----------
    dim : int
        Descriptor size (64 for SURF).
    config : RtabmapConfig or str, optional
        Settings, or a preset name of :data:`PRESETS` (default ``"rtabmap"``).
    verify : callable, optional
        ``verify(t, j) -> bool``: geometric check of an accepted hypothesis
        (frame t, location j named by its first frame).
    **overrides
        Fields of :class:`RtabmapConfig`.

    Attributes
    ----------
    signatures : list of Signature
        Words of each location (index = location, in order of creation).
    stm, wm, ltm
        Locations in Short-Term, Working and Long-Term Memory.
    links : dict
        Loop-closure links between locations (both directions).
    last : dict
        What the last search saw: ``ids`` (first frames of the locations
        searched), ``locations`` (their indices), ``scores``, ``likelihood``,
        ``l_new``, ``posterior``, ``signature`` (of the current location).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> det = RtabmapDetector(dim=8, config="paper", stm_size=1)
    >>> places = [rng.normal(size=(30, 8)).astype(np.float32) for _ in range(5)]
    >>> res = det.run(places + places)   # the route visited twice
    >>> int(res.hypothesis[7])
    2
    """

    def __init__(self, dim: int, config: RtabmapConfig | str | None = None,
                 verify: Callable[[int, int], bool] | None = None, **overrides):
        self.config = PRESETS.resolve(config if config is not None else "rtabmap", **overrides)
        cfg = self.config
        self.vocabulary = Vocabulary(dim, nndr=cfg.nndr, index=cfg.index)
        self.filter = BayesFilter(TransitionModel(cfg.virtual_prior, tuple(cfg.prediction), cfg.transition),
                                  cfg.likelihood, full_prediction_update=cfg.full_prediction_update)
        self.verify = verify
        self.signatures: list[Signature] = []  # per location
        self.weights: list[int] = []
        self.bad: list[bool] = []
        self._first_frame: list[int] = []  # per location
        self._frame_location: list[int] = []  # per mapped frame
        self.stm: list[int] = []
        self.wm: list[int] = []  # kept sorted
        self.ltm: set[int] = set()
        self.links: dict[int, set[int]] = {}  # loop-closure links (both directions)
        self.index = InvertedIndex()  # every location in memory (WM and STM), for tf-idf's N
        self._words_in_memory = 0  # words (with repetition) of the locations in WM and STM
        self._n_frames = 0
        self._rows: list[dict] = []
        self._last: dict = {}

    # -- frames and locations -------------------------------------------------

    @property
    def last(self) -> dict:
        """What the last search saw (see the class docstring); empty when nothing was searched."""
        return self._last

    @property
    def location_frames(self) -> np.ndarray:
        """First frame of each location, shape (L,), int64."""
        return np.asarray(self._first_frame, np.int64)

    @property
    def frame_locations(self) -> np.ndarray:
        """For each mapped frame, the first frame of its location, shape (M,), int64."""
        return self.location_frames[np.asarray(self._frame_location, np.int64)] if self._frame_location \
            else np.zeros(0, np.int64)

    def location_of(self, frame: int) -> int:
        """The location (index into :attr:`signatures`) a mapped frame belongs to."""
        return self._frame_location[int(frame)]

    # -- memory ----------------------------------------------------------------

    def _to_ltm(self, n: int, protected: set[int]):
        """Move up to n WM locations of lowest weight (oldest first) to LTM."""
        cand = [j for j in self.wm if j not in protected]
        cand.sort(key=lambda j: (self.weights[j], j))
        moved = cand[:n]
        for j in moved:  # words seen only in LTM leave the search (RTAB-Map's dictionary upkeep)
            self.vocabulary.reference(self.signatures[j].words, -1)
            self.index.remove(j)
            self._words_in_memory -= self.signatures[j].size
        if moved:
            gone = set(moved)
            self.wm = [j for j in self.wm if j not in gone]
            self.ltm |= gone
        return moved

    def _neighbourhood(self, j: int) -> tuple[list[int], set[int]]:
        """RTAB-Map's retrieval order around location j, and the time neighbours it immunises.

        Time links first, then loop links (margin + 1 each), nearest first and
        within a margin the newest first, over memory and up to
        ``max_retrieved`` LTM locations; STM is left out.
        """
        cfg = self.config
        depth = len(cfg.prediction) - 1  # RTAB-Map's neighborhoodSize: margins 0 .. depth - 1
        in_memory = set(self.wm) | set(self.stm)
        stm = set(self.stm)
        order: list[int] = []
        immune: set[int] = set()
        for use_loops in (False, True):
            margin = {j: 0}
            level, loaded = [j], 0
            for m in range(depth):
                nxt: list[int] = []
                for u in sorted(level, reverse=True):
                    if u not in in_memory:
                        if u not in self.ltm or loaded >= cfg.max_retrieved:
                            continue
                        loaded += 1
                    if u not in stm and u not in order:
                        order.append(u)
                        if not use_loops:
                            immune.add(u)
                    near = [u - 1, u + 1] + (sorted(self.links.get(u, ())) if use_loops else [])
                    for v in near:
                        if 0 <= v < len(self.signatures) and v not in margin:
                            margin[v] = m + 1
                            nxt.append(v)
                level = nxt
        return order, immune

    def _retrieve(self, order: list[int]) -> list[int]:
        """Bring the first ``max_retrieved`` LTM locations of ``order`` back to WM."""
        back = [i for i in order if i in self.ltm][: self.config.max_retrieved]
        for i in back:
            self.ltm.discard(i)
            self.vocabulary.reference(self.signatures[i].words, +1)
            self.index.add(i, self.signatures[i])
            self._words_in_memory += self.signatures[i].size
        if back:
            self.wm = sorted(self.wm + back)
        return back

    def _scores(self, sig: Signature, ids: np.ndarray) -> np.ndarray:
        """Similarity of ``sig`` to the locations ``ids`` (tf-idf population: every location in memory)."""
        if self.config.similarity == "cosine":
            pop = [self.signatures[j] for j in sorted(set(self.wm) | set(self.stm))]
            return similarity(sig, [self.signatures[j] for j in ids], "cosine", population=pop)
        return self.index.scores(sig, ids, self.config.similarity)

    def _cap(self, descriptors: np.ndarray, scores) -> np.ndarray:
        """At most ``max_features`` descriptors, the strongest first when ``scores`` are given."""
        n = self.config.max_features
        d = self.vocabulary.check_descriptors(descriptors)
        if not n or len(d) <= n:
            return d
        if scores is None:
            return d[:n]
        s = np.asarray(scores, np.float64).ravel()
        if s.shape != (len(d),):
            raise ValueError(f"scores: expected shape ({len(d)},), got {s.shape}")
        return d[np.sort(np.argsort(-s, kind="stable")[:n])]

    def is_bad(self, n_descriptors: int) -> bool:
        """Whether an image with ``n_descriptors`` descriptors (after the cap) is a bad signature now."""
        cfg = self.config
        if cfg.max_features > 0:
            mean = cfg.max_features
        else:
            n_mem = len(self.wm) + len(self.stm)
            mean = self._words_in_memory // n_mem if n_mem else 0
        return n_descriptors == 0 or n_descriptors < int(cfg.bad_sign_ratio * float(mean))

    # -- one frame ---------------------------------------------------------------

    def process(self, descriptors: np.ndarray, *, scores: np.ndarray | None = None, localize: bool = False) -> dict:
        """Add one location (the descriptors of one image) and search for a loop.

        Parameters
        ----------
        descriptors : ndarray, shape (N, dim), float
        scores : ndarray, shape (N,), optional
            Detector responses, for keeping the strongest ``max_features``.
        localize : bool
            Localisation mode (RTAB-Map ``Mem/IncrementalMemory = false``):
            the map is fixed (see the module docstring).

        Returns
        -------
        dict
            ``id`` (the frame, ``-1`` in localisation mode), ``location``
            (first frame of its location, ``-1`` in localisation mode),
            ``hypothesis`` (first frame of the hypothesis' location, ``-1``:
            none), ``score``, ``p_best``, ``accepted``, ``p_new``, ``bad``,
            ``merged``, ``n_descriptors`` (after the cap), ``wm_size``, ``ltm_size``, ``n_words``, ``seconds``.
        """
        t0 = time.perf_counter()
        cfg = self.config
        d = self._cap(descriptors, scores)
        bad = self.is_bad(len(d))
        merged = False
        self._last = {}
        if localize:
            if not self.signatures:
                raise ValueError("localize: the map is empty; process some frames with localize=False first")
            sig = Signature.from_ids(np.zeros(0, np.int64) if bad else self.vocabulary.quantize(d, add=False))
            t, k = -1, len(self.signatures)  # the current signature counts in tf-idf while it is scored
            ids = np.asarray(sorted(self.wm + self.stm), dtype=np.int64)
            memory = ids
        else:
            t = self._n_frames
            self._n_frames += 1
            sig = Signature.from_ids(np.zeros(0, np.int64) if bad else self.vocabulary.quantize(d))
            k = self._new_location(t, sig, bad)
            if not bad and cfg.rehearsal_similarity < 1.0 and len(self.stm) > 1:
                k, merged = self._rehearse(k)
            self._frame_location.append(k)
            while len(self.stm) > cfg.stm_size:
                self.wm.append(self.stm.pop(0))  # ids grow, so WM stays sorted
            ids = np.asarray(self.wm, dtype=np.int64)
            memory = np.asarray(sorted(self.wm + self.stm), dtype=np.int64)
        hyp, score, p_best, accepted, p_new = -1, 0.0, 0.0, False, 1.0
        if bad:
            pass  # RTAB-Map: no likelihood, no hypothesis for a signature without enough features
        elif len(ids):
            cur = sig if localize else self.signatures[k]
            if localize:
                self.index.add(k, cur)
            try:
                s = self._scores(cur, ids)
            finally:
                if localize:
                    self.index.remove(k)
            p_new, post = self.filter.update(ids, s, memory=memory, links=self.links)
            b = len(post) - 1 - int(np.argmax(post[::-1]))  # the highest id among ties
            hyp, p_best = int(ids[b]), float(post[b])
            if cfg.acceptance == "rtabmap":
                score = 1.0 - p_new
                accepted = score >= cfg.loop_threshold and len(ids) > 1
            else:
                score = p_best
                accepted = score >= cfg.loop_threshold
            frame_of = self._first_frame
            accepted = accepted and (self.verify is None or bool(self.verify(t, frame_of[hyp])))
            l_new, lik = likelihood(s, cfg.likelihood)
            self._last = dict(ids=np.asarray([frame_of[j] for j in ids.tolist()], np.int64), scores=s,
                             likelihood=lik, l_new=l_new, posterior=post, signature=cur, locations=ids)
        else:
            self.filter.reset()
        managed = bool(cfg.time_budget_ms) or bool(cfg.memory_threshold)
        immune: set[int] = set()
        if not localize:
            if hyp >= 0 and managed:  # retrieval around the highest hypothesis, every frame
                order, immune = self._neighbourhood(hyp)
                immune |= set(self._retrieve(order))
            if accepted:
                self.links.setdefault(k, set()).add(hyp)
                self.links.setdefault(hyp, set()).add(k)
            # memory management: size limit, then time budget
            if cfg.memory_threshold and len(self.wm) > cfg.memory_threshold:
                self._to_ltm(len(self.wm) - cfg.memory_threshold, immune)
            elapsed = time.perf_counter() - t0
            if cfg.time_budget_ms and elapsed * 1e3 > cfg.time_budget_ms and self.wm:
                excess = 1.0 - cfg.time_budget_ms / (elapsed * 1e3)
                self._to_ltm(int(np.ceil(excess * len(self.wm))), immune)
        row = dict(id=t, location=-1 if localize else self._first_frame[k],
                   hypothesis=self._first_frame[hyp] if hyp >= 0 else -1, score=score, p_best=p_best,
                   accepted=bool(accepted), p_new=float(p_new), bad=bool(bad), merged=merged, n_descriptors=len(d),
                   wm_size=len(self.wm), ltm_size=len(self.ltm), n_words=len(self.vocabulary),
                   seconds=time.perf_counter() - t0)
        self._rows.append(row)
        return row

    def _new_location(self, t: int, sig: Signature, bad: bool) -> int:
        """A new location from frame t in STM (linked in time to the previous location)."""
        k = len(self.signatures)
        self.signatures.append(sig)
        self.weights.append(0)
        self.bad.append(bool(bad))
        self._first_frame.append(t)
        self.vocabulary.reference(sig.words, +1)
        self.index.add(k, sig)
        self._words_in_memory += sig.size
        self.stm.append(k)
        return k

    def _rehearse(self, k: int) -> tuple[int, bool]:
        """RTAB-Map's rehearsal of location k with the previous STM location; returns (location, merged)."""
        cfg = self.config
        prev = self.stm[-2]
        if self.bad[prev] or similarity(self.signatures[k], [self.signatures[prev]], "pairs")[0] < cfg.rehearsal_similarity:
            return k, False
        if cfg.rehearsal == "weight":  # departure: both kept, the weight passed on
            self.weights[k] = self.weights[prev] + 1
            return k, False
        # merge k into prev (RTAB-Map without Mem/RehearsalIdUpdatedToNewOne): prev keeps its words
        self.weights[prev] += self.weights[k] + 1
        sig = self.signatures.pop()
        self.stm.pop()
        self.index.remove(k)
        self.vocabulary.reference(sig.words, -1)
        self._words_in_memory -= sig.size
        self.weights.pop()
        self.bad.pop()
        self._first_frame.pop()
        return prev, True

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
            Applied to each frame (its descriptors, and its scores for ``Kp/MaxFeatures``).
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
            if extractor is not None:
                feat = extractor.extract(f)
                self.process(feat.descriptors, scores=getattr(feat, "scores", None), localize=localize)
            else:
                self.process(f, localize=localize)
        rows = self._rows[start:]
        col = lambda k, dt: np.array([r[k] for r in rows], dtype=dt)  # noqa: E731
        return LcdResult(col("hypothesis", np.int64), col("score", float), col("accepted", bool),
                         col("p_new", float), col("wm_size", np.int64), col("ltm_size", np.int64),
                         col("n_words", np.int64), col("seconds", float), self.config,
                         p_best=col("p_best", float), bad=col("bad", bool), merged=col("merged", bool),
                         location=col("location", np.int64), map_location=self.frame_locations,
                         n_descriptors=col("n_descriptors", np.int64))

