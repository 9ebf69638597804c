"""Discrete Bayes filter of seed 004's Eq. 3, with RTAB-Map's likelihood and prediction.

After Labbé & Michaud (IEEE T-RO 2013) and Angeli et al. (2008):

.. math::

    p(S_t \\mid L^t) = \\eta \\, p(L_t \\mid S_t)
        \\sum_{i=-1}^{t_n} p(S_t \\mid S_{t-1} = i) \\, p(S_{t-1} = i \\mid L^{t-1})

over the hypotheses ``S_t = -1`` (a new location, RTAB-Map's "virtual place")
and ``S_t = j`` for every location j in Working Memory (WM). RTAB-Map's rules
are the defaults; each earlier rule of this module stays as a named
alternative, labelled a departure. The detector around the filter (words,
memory, acceptance) is :mod:`dynlcd.rtabmap`, its per-frame result and
evaluation :mod:`dynlcd.rtabmap_eval`; their names stay importable from here.

Likelihood (:func:`likelihood`)
    ``"rtabmap"`` (RTAB-Map's ``Rtabmap::adjustLikelihood``): the mean ``mu``
    and the (n - 1) standard deviation ``sigma`` of the *non-zero*
    similarities (zero scores are ignored); ``L_j = (s_j - (sigma - eps)) / mu``
    where ``s_j > mu + sigma`` (eps = 1e-4), else 1; the new place gets
    ``mu / sigma + 1`` when ``sigma > eps`` and the largest similarity is
    non-zero, else 2. Departures: ``"standout"`` (this module's reading before:
    the new place gets ``mu / sigma + 1`` only when some location stood out
    above ``mu + sigma``, else 2) and ``"zscore"`` (``(s_j - mu) / sigma + 1``
    above ``mu + sigma`` over all scores, zeros included, new place
    ``mu / sigma + 1``).

Transition model (:class:`TransitionModel`)
    From "new": stay new with ``virtual_prior`` (``Bayes/VirtualPlacePriorThr``
    = 0.9); the rest spreads evenly over WM. From location j (``"rtabmap"``,
    RTAB-Map's ``BayesFilter::generatePrediction``): go to "new" with
    ``prediction[0]`` (0.1); a location at *margin* m of j that is in WM
    receives ``prediction[1 + m]`` (``Bayes/PredictionLC`` = 0.1 0.36 0.30
    0.16 0.062 ...), for m up to ``len(prediction) - 2``. The margin counts
    neighbour links in time (consecutive ids) walked through the locations in
    memory (WM and STM); a loop-closure link does **not** add to it (RTAB-Map
    walks the graph with ``incrementMarginOnLoop = false``), so j and the
    location it closed a loop with share margin 0. If the weights given sum
    to less than ``sum(prediction) - prediction[0]``, the missing neighbours'
    mass goes to j itself, and the column is then scaled to
    ``1 - prediction[0]``. ``"proportional"`` (departure, the former rule):
    neighbours in time only, the column renormalised over the neighbours
    present.

Prediction (``Bayes/FullPredictionUpdate``)
    :meth:`TransitionModel.predict` builds the whole prediction every step
    (``full_prediction_update=True``). The default, like RTAB-Map's, keeps the
    columns of the last step and recomputes only those a change can reach
    (:class:`IncrementalPrediction`): a location entering or leaving WM or
    memory, or a new loop link, changes the columns of the locations within
    ``len(prediction) - 2`` margins of it. RTAB-Map caches each location's
    neighbours when it enters WM and does not revisit them when a later loop
    link joins two older locations; here every column the change can reach is
    recomputed, so the incremental prediction equals the full one (tested).
"""

from __future__ import annotations

import logging
from collections import deque
from dataclasses import dataclass

import numpy as np

from dynlcd._checks import as_1d, check_choice, check_fraction

__all__ = [
    "likelihood",
    "TransitionModel",
    "IncrementalPrediction",
    "BayesFilter",
    "RTABMAP_PREDICTION",
    "LIKELIHOODS",
    "TRANSITIONS",
]

log = logging.getLogger(__name__)

#: RTAB-Map's ``Bayes/PredictionLC`` default: {new, same place, neighbour 1, 2, ...}.
RTABMAP_PREDICTION = (0.1, 0.36, 0.30, 0.16, 0.062, 0.0151, 0.00255, 0.000324, 2.5e-05, 1.3e-06, 4.8e-08,
                      1.2e-09, 1.9e-11, 2.2e-13, 1.7e-15, 8.5e-18, 2.9e-20, 6.9e-23)

#: Likelihood rules: RTAB-Map's (default), then two departures (this module's earlier readings).
LIKELIHOODS = ("rtabmap", "standout", "zscore")
#: Transition rules: RTAB-Map's graph model (default) and the former proportional one (a departure).
TRANSITIONS = ("rtabmap", "proportional")

_EPS = 1e-4  # RTAB-Map's epsilon in adjustLikelihood
_LOOP_STEP = 1e-7  # length of a loop link in the shortest-path search (margins are whole time steps)


def likelihood(scores: np.ndarray, method: str = "rtabmap") -> tuple[float, np.ndarray]:
    """Likelihood of the new-location hypothesis and of each WM location.

    Parameters
    ----------
    scores : ndarray, shape (K,), float
        Similarities ``s_j`` of the current location to the K WM locations.
    method : {"rtabmap", "standout", "zscore"}
        See the module docstring ("standout" and "zscore" are departures).

    Returns
    -------
    l_new : float
    l : ndarray, shape (K,), float64

    Examples
    --------
    Nothing stands out above mu + sigma, yet the largest score is not zero:
    RTAB-Map gives the new place mu / sigma + 1, the "standout" reading 2.

    >>> round(likelihood([0.0, 1.0, 3.0])[0], 4), likelihood([0.0, 1.0, 3.0], "standout")[0]
    (2.4142, 2.0)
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
    if method == "rtabmap":
        informative = bool(len(s)) and float(s.max()) > 0  # RTAB-Map: the largest raw score is not 0
    else:  # "standout": some location stood out above mu + sigma
        informative = bool(stand_out.any())
    l_new = mu / sigma + 1.0 if (sigma > _EPS and informative) else 2.0
    return float(l_new), lik


@dataclass(frozen=True)
class TransitionModel:
    """``p(S_t | S_{t-1})`` (see the module docstring).

    Attributes
    ----------
    virtual_prior : float
        p(new | new) (``Bayes/VirtualPlacePriorThr`` = 0.9).
    prediction : tuple of float
        ``(p(new | j), w_0, w_1, ...)`` (``Bayes/PredictionLC``): probability
        of leaving a loop for a new location, then the weight of the locations
        at margin 0 (j itself and its loop-closure partners), 1, 2, ...
    method : {"rtabmap", "proportional"}
        RTAB-Map's column (graph margins, missing neighbours' mass to j
        itself), or the former proportional renormalisation over time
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
        """Largest margin that gets a weight (``len(prediction) - 2``)."""
        return len(self.prediction) - 2

    @property
    def target(self) -> float:
        """What a column's neighbour weights add up to before scaling (``sum(prediction) - prediction[0]``)."""
        return float(np.sum(self.prediction)) - float(self.prediction[0])

    def predict(self, p_new: float, ids: np.ndarray, posterior: np.ndarray, *,
                memory: np.ndarray | None = None, links: dict | None = None) -> tuple[float, np.ndarray]:
        """Prior over {new} U ids from the previous posterior over the same ids (the whole prediction).

        Parameters
        ----------
        p_new : float
            Previous posterior of "new".
        ids : ndarray, shape (K,), int
            Sorted WM location ids of this step.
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
        target = self.target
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
        for j, (rows, margins) in exact.items():
            c = _rtabmap_column(margins, rows, j, ids, w, target, p0)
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
        in_mem = set(mem.tolist())
        for i, j in enumerate(ids):
            rows, margins = _walk(int(j), in_mem, links or {}, self.depth, ids)
            T[1:, 1 + i] = _rtabmap_column(margins, rows, int(j), ids, w, self.target, p0)
        return T


def _conv_same(a: np.ndarray, kern: np.ndarray) -> np.ndarray:
    """Centred convolution with an odd, symmetric kernel; output has len(a)."""
    h = (len(kern) - 1) // 2
    return np.convolve(a, kern)[h:h + len(a)]


def _walk(j: int, in_mem: set, links: dict, depth: int, ids: np.ndarray):
    """Margins from j to the WM locations within ``depth`` (0-1 breadth-first search through ``in_mem``).

    A neighbour link in time (``u - 1``, ``u + 1``) adds one to the margin, a
    loop link none (RTAB-Map's ``Memory::getNeighborsId`` with
    ``incrementMarginOnLoop = false``).

    Returns positions in ``ids`` and margins (int arrays).
    """
    seen = {j: 0}
    queue = deque([j])
    done: set[int] = set()
    while queue:
        u = queue.popleft()
        if u in done:
            continue
        done.add(u)
        d = seen[u]
        for v in links.get(u, ()):  # same margin: to the front
            if v in in_mem and seen.get(v, depth + 1) > d:
                seen[v] = d
                queue.appendleft(v)
        if d == depth:
            continue
        for v in (u - 1, u + 1):
            if v in in_mem and seen.get(v, depth + 1) > d + 1:
                seen[v] = d + 1
                queue.append(v)
    nodes = np.fromiter(seen, np.int64, len(seen))
    margin = np.fromiter(seen.values(), np.int64, len(seen))
    pos = np.searchsorted(ids, nodes)
    ok = (pos < len(ids)) & (ids[np.minimum(pos, len(ids) - 1)] == nodes)
    return pos[ok], margin[ok]


def _rtabmap_column(margins: np.ndarray, rows: np.ndarray, j: int, ids: np.ndarray, w: np.ndarray,
                    target: float, p0: float) -> np.ndarray:
    """One column of RTAB-Map's prediction over WM (the "new" entry, p0, excluded)."""
    col = np.zeros(len(ids))
    col[rows] = w[margins]
    total = col.sum()
    if total < target:  # missing neighbours: their mass to the location itself
        col[np.searchsorted(ids, j)] += target - total
        total = target
    if abs(total - (1.0 - p0)) > 1e-4:
        col *= (1.0 - p0) / total
    return col


def _loop_columns(ids: np.ndarray, mem: np.ndarray, links: dict, depth: int) -> dict:
    """Exact columns (walked) of the WM locations whose walk may use a loop link.

    A walk reaches a loop link only through one of its ends, within ``depth``
    time steps along the chain, so only ids that near an end need walking;
    the rest are chain-only columns.
    """
    ends = np.fromiter((u for u, vs in links.items() if vs), np.int64)
    if len(ends) == 0:
        return {}
    near = np.unique((ends[:, None] + np.arange(-depth, depth + 1)[None]).ravel())
    near = near[np.isin(near, ids)]
    if len(near) == 0:
        return {}
    in_mem = set(mem.tolist())
    return {int(j): _walk(int(j), in_mem, links, depth, ids) for j in near}


class IncrementalPrediction:
    """RTAB-Map's prediction kept between steps, recomputing only the columns a change reaches.

    The columns (``p(S_t = . | S_{t-1} = j)`` over WM, "new" excluded) are
    kept as sparse (row id, column id, value) triples. At each call the WM
    ids, the memory and the loop links are compared with the previous call's;
    the columns of the WM locations within ``model.depth`` margins of a
    changed location (in the old or the new graph) are recomputed from
    shortest margins (:func:`scipy.sparse.csgraph.dijkstra` over the memory
    graph, a loop link of length ~0), the others are kept. The prior is then
    one sparse product. :meth:`predict` returns what
    :meth:`TransitionModel.predict` returns for the same inputs.

    Parameters
    ----------
    model : TransitionModel
        ``method="rtabmap"`` (the proportional departure has no incremental form).
    """

    def __init__(self, model: TransitionModel | None = None):
        self.model = model or TransitionModel()
        if self.model.method != "rtabmap":
            raise ValueError(f"model: expected method 'rtabmap' (incremental), got {self.model.method!r}")
        self.reset()

    def reset(self) -> None:
        """Forget every column."""
        self._wm: np.ndarray = np.zeros(0, np.int64)
        self._mem: np.ndarray = np.zeros(0, np.int64)
        self._links: dict[int, set[int]] = {}
        self._graph = None
        self._n = 0
        self._rows = np.zeros(0, np.int64)  # COO store: row id, column id, value per slot
        self._cols = np.zeros(0, np.int64)
        self._vals = np.zeros(0)
        self._slot: dict[int, tuple[int, int]] = {}  # column id -> (start, capacity)
        self._end = 0
        self.recomputed = 0  # columns recomputed by the last call (for benchmarks and tests)

    # -- the graph ---------------------------------------------------------------

    def _build_graph(self, mem: np.ndarray, links: dict[int, set[int]], n: int):
        from scipy.sparse import coo_matrix

        chain = mem[:-1][np.diff(mem) == 1]
        in_mem = np.zeros(n, bool)
        in_mem[mem] = True
        lu = [(u, v) for u, vs in links.items() for v in vs if u < v]
        la = np.asarray(lu, np.int64).reshape(-1, 2)
        if len(la):  # links walk only between locations in memory
            la = la[(la.min(1) >= 0) & (la.max(1) < n)]
            la = la[in_mem[la[:, 0]] & in_mem[la[:, 1]]]
        r = np.r_[chain, chain + 1, la[:, 0], la[:, 1]]
        c = np.r_[chain + 1, chain, la[:, 1], la[:, 0]]
        v = np.r_[np.ones(2 * len(chain)), np.full(2 * len(la), _LOOP_STEP)]
        return coo_matrix((v, (r, c)), shape=(n, n)).tocsr()

    def _ball(self, graph, sources: np.ndarray, radius: int, n: int) -> np.ndarray:
        """Ids within ``radius`` margins of any of ``sources`` (bool mask over 0..n-1)."""
        from scipy.sparse.csgraph import dijkstra

        out = np.zeros(n, bool)
        if graph is None or len(sources) == 0:
            return out
        src = sources[sources < graph.shape[0]]
        if len(src) == 0:
            return out
        d = dijkstra(graph, directed=False, indices=src, limit=radius + 0.5, min_only=True)
        out[: len(d)] = np.isfinite(d)
        out[src] = True
        return out

    # -- columns -----------------------------------------------------------------

    def _compute(self, graph, cols: np.ndarray, in_wm: np.ndarray) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """(column id, row ids, values) of each column in ``cols``, from shortest margins."""
        from scipy.sparse.csgraph import dijkstra

        m = self.model
        p0 = float(m.prediction[0])
        w = np.asarray(m.prediction[1:], float)
        out = []
        for c0 in range(0, len(cols), 256):
            src = cols[c0:c0 + 256]
            d = dijkstra(graph, directed=False, indices=src, limit=m.depth + 0.5)
            r, c = np.nonzero(np.isfinite(d) & in_wm[None, :])
            vals = w[np.rint(d[r, c]).astype(np.int64)]
            total = np.bincount(r, vals, minlength=len(src))
            own = np.flatnonzero(c == src[r])  # the diagonal entry of each column
            deficit = np.maximum(m.target - total, 0.0)  # missing neighbours: their mass to the location itself
            vals[own] += deficit[r[own]]
            total = total + deficit
            scale = np.where(np.abs(total - (1.0 - p0)) > 1e-4, (1.0 - p0) / np.where(total > 0, total, 1.0), 1.0)
            vals *= scale[r]
            bounds = np.searchsorted(r, np.arange(len(src) + 1))
            for k, j in enumerate(src.tolist()):
                out.append((j, c[bounds[k]:bounds[k + 1]], vals[bounds[k]:bounds[k + 1]]))
        return out

    def _store(self, j: int, rows: np.ndarray, vals: np.ndarray) -> None:
        start, cap = self._slot.get(j, (0, 0))
        if len(rows) > cap:
            if cap:
                self._vals[start:start + cap] = 0.0
            cap = len(rows) + 8
            start = self._end
            if start + cap > len(self._vals):
                grow = max(2 * len(self._vals), start + cap, 1024)
                self._rows = np.resize(self._rows, grow)
                self._cols = np.resize(self._cols, grow)
                self._vals = np.r_[self._vals, np.zeros(grow - len(self._vals))]
            self._end = start + cap
            self._slot[j] = (start, cap)
        n = len(rows)
        self._rows[start:start + n] = rows
        self._cols[start:start + cap] = j
        self._vals[start:start + n] = vals
        self._vals[start + n:start + cap] = 0.0
        self._rows[start + n:start + cap] = j

    def _drop(self, j: int) -> None:
        start, cap = self._slot.pop(j)
        self._vals[start:start + cap] = 0.0

    def _compact(self) -> None:
        live = sum(cap for _, cap in self._slot.values())
        if self._end < 1024 or live > self._end // 2:
            return
        keep = np.concatenate([np.arange(s, s + c) for s, c in self._slot.values()]) if self._slot else np.zeros(0, int)
        rows, cols, vals = self._rows[keep], self._cols[keep], self._vals[keep]
        pos = 0
        for j, (_, cap) in list(self._slot.items()):
            self._slot[j] = (pos, cap)
            pos += cap
        self._rows, self._cols, self._vals, self._end = rows, cols, vals, pos

    # -- the step ----------------------------------------------------------------

    def predict(self, p_new: float, ids: np.ndarray, posterior: np.ndarray, *,
                memory: np.ndarray | None = None, links: dict | None = None) -> tuple[float, np.ndarray]:
        """As :meth:`TransitionModel.predict`, from the columns kept since the last call."""
        m = self.model
        ids = np.asarray(ids, dtype=np.int64)
        post = np.asarray(posterior, dtype=np.float64)
        if len(ids) == 0:
            self.reset()
            return 1.0, np.zeros(0)
        mem = ids if memory is None else np.union1d(np.asarray(memory, dtype=np.int64), ids)
        links = links or {}
        self._n = n = max(self._n, int(mem[-1]) + 1)
        changed: np.ndarray
        if np.array_equal(mem, self._mem) and np.array_equal(ids, self._wm):
            changed = np.zeros(0, np.int64)
        else:
            changed = np.union1d(np.setxor1d(mem, self._mem), np.setxor1d(ids, self._wm))
        frozen = self._links
        if links != self._links:  # compared as dicts of sets; copied only when they changed
            frozen = {int(u): {int(v) for v in vs} for u, vs in links.items() if vs}
            ends = {u for u in set(frozen) | set(self._links) if frozen.get(u) != self._links.get(u)}
            ends |= {v for u in ends for v in frozen.get(u, set()) | self._links.get(u, set())}
            changed = np.union1d(changed, np.fromiter(ends, np.int64, len(ends)))
        self.recomputed = 0
        if len(changed):
            graph = self._build_graph(mem, frozen, n)
            in_wm = np.zeros(n, bool)
            in_wm[ids] = True
            todo: np.ndarray
            if not self._slot:
                todo = ids
            else:
                old = self._graph
                if old is not None and old.shape[0] < n:
                    from scipy.sparse import csr_matrix

                    old = csr_matrix((old.data, old.indices, np.r_[old.indptr, np.full(n - old.shape[0], old.indptr[-1])]),
                                     shape=(n, n))
                reach = self._ball(graph, changed, m.depth, n) | self._ball(old, changed, m.depth, n)
                todo = ids[reach[ids]]
            for j in [j for j in self._slot if not in_wm[j]]:
                self._drop(j)
            for j, rows, vals in self._compute(graph, todo, in_wm):
                self._store(j, rows, vals)
            self.recomputed = len(todo)
            self._compact()
            self._graph, self._links = graph, frozen
            self._mem, self._wm = np.asarray(mem, np.int64), np.asarray(ids, np.int64).copy()
        # the prior: "new" by hand, the WM part as one sparse product
        p0 = float(m.prediction[0])
        dense = np.zeros(n)
        dense[ids] = post
        e = self._end
        prior_dense = np.bincount(self._rows[:e], self._vals[:e] * dense[self._cols[:e]], minlength=n)
        prior_new = m.virtual_prior * p_new + p0 * post.sum()
        return float(prior_new), prior_dense[ids] + (1.0 - m.virtual_prior) * p_new / len(ids)


class BayesFilter:
    """Discrete Bayes filter of Eq. 3 over {new} U WM, tracking a changing WM.

    Parameters
    ----------
    transition : TransitionModel, optional
    likelihood : {"rtabmap", "standout", "zscore"}
        See :func:`likelihood`.
    full_prediction_update : bool
        ``Bayes/FullPredictionUpdate`` (RTAB-Map's default False): rebuild the
        whole prediction every step instead of updating the columns a change
        reaches (:class:`IncrementalPrediction`; same numbers). The
        proportional transition (a departure) is always rebuilt.
    """

    def __init__(self, transition: TransitionModel | None = None, likelihood: str = "rtabmap", *,
                 full_prediction_update: bool = False):
        check_choice(likelihood, "likelihood", LIKELIHOODS)
        self.transition = transition or TransitionModel()
        self.likelihood = likelihood
        self.full_prediction_update = bool(full_prediction_update) or self.transition.method != "rtabmap"
        self._incremental = None if self.full_prediction_update else IncrementalPrediction(self.transition)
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
        if self._incremental is not None:
            self._incremental.reset()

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
        predict = self.transition.predict if self._incremental is None else self._incremental.predict
        prior_new, prior = predict(p_new_prev, ids, prev, memory=memory, links=links)
        l_new, lik = likelihood(scores, self.likelihood)
        un_new, un = l_new * prior_new, lik * prior
        z = un_new + un.sum()
        self.p_new = float(un_new / z)
        post = un / z
        self._ids, self._vals = ids.copy(), post
        return self.p_new, post


# the detector and its evaluation moved to their own modules; their names stay importable from here
_MOVED = {"RtabmapConfig": "dynlcd.rtabmap", "RtabmapDetector": "dynlcd.rtabmap", "ACCEPTANCES": "dynlcd.rtabmap",
          "LcdResult": "dynlcd.rtabmap_eval", "traversals_truth": "dynlcd.rtabmap_eval"}


def __getattr__(name: str):
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
