"""FAB-MAP 1.0 (Cummins & Newman, IJRR 2008): appearance-only place recognition over visual words.

An image is a binary observation ``Z = (z_1 … z_V)``: word ``i`` of the
vocabulary is present or not. The model has four parts, all in this module:

1. **Chow–Liu tree** (:func:`chow_liu_tree`): the tree-structured
   distribution closest (in KL divergence) to the word co-occurrence
   statistics of training images, i.e. the maximum-weight spanning tree of
   the pairwise mutual information (:func:`mutual_information`), found with
   :func:`scipy.sparse.csgraph.minimum_spanning_tree` on ``max(MI) + 1 - MI``.
   ``p(Z) ≈ p(z_r) ∏_q p(z_q | z_{p_q})``.
2. **Detector model**: a hidden scene element ``e_i`` per word;
   ``p(z_i = 1 | e_i = 1)`` (one minus the false-negative rate) and
   ``p(z_i = 1 | e_i = 0)`` (the false-positive rate), the same for every word.
3. **Location model**: ``p(e_i = 1 | L)`` per word, from the prior
   ``p(e_i = 1)`` (the training marginal of ``z_i``) updated by the one
   observation the place was created from (Bayes' rule per word).
4. **Observation likelihood** ``p(Z | L) = ∏_q Σ_{s∈{0,1}} p(z_q | e_q = s, z_{p_q}) p(e_q = s | L)``
   with the paper's approximation
   ``p(z_q | e_q, z_p) ∝ p(z_q | e_q) p(z_q | z_p) / p(z_q)`` (normalised over
   ``z_q``; for the root ``p(z_r | e_r)``). The **new place** likelihood is the
   mean of ``p(Z | L_k)`` over location models built from sampled training
   images (the paper's sampling approximation of ``p(Z | L_new)``).

:meth:`FabMap.localize` turns likelihoods into the posterior over the map
places and "a new place" and scores each query by the log-odds of its best
map place. The prior is openFABMAP's (without its motion model): every one
of the ``N`` map places and the new place gets ``1 / (N + 1)``;
``FabMapConfig(p_new=...)`` fixes the new place's share instead.

Every likelihood is in log space. Our own code, written from the paper's
equations; the default detector rates are the values the paper reports
(``p(z|e) = 0.39``, ``p(z|ē) = 0.005``), and the notebook checks the choice
on validation data.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from dynlcd._checks import as_2d, check_fraction, check_int, check_positive

__all__ = ["FabMapConfig", "ChowLiuTree", "FabMap", "Localization", "mutual_information", "chow_liu_tree",
           "as_observations", "observations_from_words"]

log = logging.getLogger(__name__)


def as_observations(Z, name: str = "Z", n_words: int | None = None) -> np.ndarray:
    """Validate binary observations: ``(n, V)`` 0/1 or bool → bool."""
    z = as_2d(Z, name, cols=n_words)
    if z.dtype != bool:
        if not np.all((z == 0) | (z == 1)):
            raise ValueError(f"{name}: expected 0/1 word presences")
        z = z.astype(bool)
    return z


def observations_from_words(word_ids, n_words: int) -> np.ndarray:
    """Word ids per image (a list of int arrays) → ``(n, n_words)`` bool presence matrix."""
    out = np.zeros((len(word_ids), int(n_words)), bool)
    for k, w in enumerate(word_ids):
        w = np.asarray(w, np.int64)
        if len(w) and (w.min() < 0 or w.max() >= n_words):
            raise ValueError(f"word_ids[{k}]: expected ids in [0, {n_words})")
        out[k, w] = True
    return out


def _pair_tables(Z: np.ndarray, smoothing: float) -> np.ndarray:
    """Smoothed joint probabilities ``P[a, b, i, j] = p(z_i = a, z_j = b)``: (2, 2, V, V)."""
    x = Z.astype(np.float64)
    n = len(x)
    n11 = x.T @ x
    c = x.sum(0)
    n10 = c[:, None] - n11
    n01 = c[None, :] - n11
    n00 = n - n11 - n10 - n01
    counts = np.stack([np.stack([n00, n01]), np.stack([n10, n11])])  # [a][b]
    return (counts + smoothing) / (n + 4.0 * smoothing)


def mutual_information(Z, *, smoothing: float = 1.0) -> np.ndarray:
    """Pairwise mutual information (nats) of binary word occurrences.

    Parameters
    ----------
    Z : array_like, shape (n, V), bool
        Training observations.
    smoothing : float
        Laplace pseudo-count added to each of the four cells of every pair's
        2 × 2 table (keeps every probability positive).

    Returns
    -------
    ndarray, shape (V, V), float64
        Symmetric, zero diagonal.
    """
    Z = as_observations(Z)
    smoothing = check_positive(smoothing, "smoothing", allow_zero=True)
    P = _pair_tables(Z, smoothing)
    pi = P.sum(axis=1)  # p(z_i = a): (2, V, V), same for every j
    pj = P.sum(axis=0)  # p(z_j = b)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = P * (np.log(P) - np.log(pi[:, None]) - np.log(pj[None, :]))
    mi = np.nansum(terms, axis=(0, 1))
    np.fill_diagonal(mi, 0.0)
    return np.maximum(mi, 0.0)


@dataclass(frozen=True)
class ChowLiuTree:
    """A Chow–Liu tree over V binary words.

    Attributes
    ----------
    parent : ndarray, shape (V,), int64
        Parent word of each word (``-1`` for the root).
    order : ndarray, shape (V,), int64
        Words root first (every parent before its children).
    marginal : ndarray, shape (V,), float64
        ``p(z_i = 1)`` from the training data (smoothed).
    conditional : ndarray, shape (V, 2), float64
        ``conditional[q, b] = p(z_q = 1 | z_{parent q} = b)`` (root: the marginal).
    mi : ndarray, shape (V,), float64
        Mutual information of each word with its parent (0 for the root).
    """

    parent: np.ndarray
    order: np.ndarray
    marginal: np.ndarray
    conditional: np.ndarray
    mi: np.ndarray

    @property
    def n_words(self) -> int:
        return len(self.parent)

    @property
    def edges(self) -> set[tuple[int, int]]:
        """Undirected edges as sorted ``(i, j)`` pairs."""
        return {(min(int(q), int(p)), max(int(q), int(p))) for q, p in enumerate(self.parent) if p >= 0}

    def log_prob(self, Z) -> np.ndarray:
        """``log p(Z)`` of each row under the tree: ``(n,)`` float64."""
        Z = as_observations(Z, n_words=self.n_words)
        x = Z.astype(np.float64)
        root = self.parent < 0
        par = np.where(root, 0, self.parent)
        p1 = np.where(root[None, :], self.marginal[None, :], self.conditional[np.arange(self.n_words)[None, :],
                                                                              Z[:, par].astype(np.int64)])
        return np.sum(x * np.log(p1) + (1 - x) * np.log1p(-p1), axis=1)


def chow_liu_tree(Z, *, smoothing: float = 1.0, root: int | None = None) -> ChowLiuTree:
    """Learn the Chow–Liu tree of binary observations.

    Parameters
    ----------
    Z : array_like, shape (n, V), bool
        Training observations (images × words), ``V >= 1``.
    smoothing : float
        Laplace pseudo-count of the pair tables (see :func:`mutual_information`).
    root : int, optional
        Root word (default: the most frequent word).

    Returns
    -------
    ChowLiuTree
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree

    Z = as_observations(Z)
    n, V = Z.shape
    if n < 1 or V < 1:
        raise ValueError(f"Z: expected at least one image and one word, got shape {Z.shape}")
    P = _pair_tables(Z, smoothing)
    mi = mutual_information(Z, smoothing=smoothing)
    marginal = (Z.sum(0) + 2.0 * smoothing) / (n + 4.0 * smoothing)  # consistent with the pair tables
    root = int(np.argmax(marginal)) if root is None else int(root)
    if not 0 <= root < V:
        raise ValueError(f"root: expected a word in [0, {V}), got {root}")
    parent = np.full(V, -1, np.int64)
    order = np.array([root], np.int64)
    if V > 1:
        # maximum-weight spanning tree = minimum spanning tree of (max + 1 - MI); every weight > 0, so no
        # edge disappears as an implicit zero of the sparse graph
        w = mi.max() + 1.0 - mi
        np.fill_diagonal(w, 0.0)
        mst = minimum_spanning_tree(csr_matrix(np.triu(w)))
        sym = mst + mst.T
        order, pred = breadth_first_order(sym, root, directed=False, return_predecessors=True)
        if len(order) != V:
            raise RuntimeError("Chow-Liu tree: the spanning tree is not connected")
        parent = np.where(pred < 0, -1, pred).astype(np.int64)
        parent[root] = -1
    cond = np.empty((V, 2))
    cond[:] = marginal[:, None]
    q = np.flatnonzero(parent >= 0)
    p = parent[q]
    # p(z_q = 1 | z_p = b) = P[z_q = 1, z_p = b] / p(z_p = b)
    for b in (0, 1):
        joint = P[1, b, q, p]
        cond[q, b] = joint / (P[0, b, q, p] + joint)
    edge_mi = np.where(parent >= 0, mi[np.arange(V), np.maximum(parent, 0)], 0.0)
    return ChowLiuTree(parent, np.asarray(order, np.int64), marginal, cond, edge_mi)


@dataclass(frozen=True)
class FabMapConfig:
    """FAB-MAP 1.0 settings.

    Attributes
    ----------
    p_detect : float
        ``p(z = 1 | e = 1)``: a present scene element's word is detected
        (one minus the false-negative rate). Paper: 0.39.
    p_false : float
        ``p(z = 1 | e = 0)``: the false-positive rate. Paper: 0.005.
    p_new : float or None
        Prior probability that a query is a new place, the rest spread
        uniformly over the map. ``None`` (default) is openFABMAP's rule
        without a motion model: the new place and each of the ``N`` map
        places get ``1 / (N + 1)`` (its ``normaliseDistribution`` normalises
        the likelihoods over all ``N + 1`` hypotheses).
    new_place_samples : int
        Training images sampled for the new-place likelihood.
    smoothing : float
        Laplace pseudo-count of the Chow–Liu statistics.
    seed : int
        Sampling of the new-place images.
    """

    p_detect: float = 0.39
    p_false: float = 0.005
    p_new: float | None = None
    new_place_samples: int = 100
    smoothing: float = 1.0
    seed: int = 0

    def __post_init__(self):
        for name in ("p_detect", "p_false"):
            check_fraction(getattr(self, name), name, open_low=True, open_high=True)
        if self.p_new is not None:
            check_fraction(self.p_new, "p_new", open_low=True, open_high=True)
        if self.p_false >= self.p_detect:
            raise ValueError(f"p_false: expected below p_detect ({self.p_detect}), got {self.p_false}")
        check_int(self.new_place_samples, "new_place_samples", minimum=1)
        check_positive(self.smoothing, "smoothing", allow_zero=True)


@dataclass
class Localization:
    """FAB-MAP's answer for a batch of queries against a map.

    Attributes
    ----------
    match : ndarray, shape (Q,), int64
        Most probable map place.
    posterior : ndarray, shape (Q,), float64
        Its posterior probability.
    p_new : ndarray, shape (Q,), float64
        Posterior probability of "a new place".
    score : ndarray, shape (Q,), float64
        Log-odds of the best map place, ``log p / (1 - p)`` (computed in log
        space, so it keeps ranking queries where ``p`` rounds to 1).
    log_likelihood : ndarray, shape (Q, N), float64
        ``log p(Z_q | L_j)``.
    log_new : ndarray, shape (Q,), float64
        ``log p(Z_q | L_new)``.
    """

    match: np.ndarray
    posterior: np.ndarray
    p_new: np.ndarray
    score: np.ndarray
    log_likelihood: np.ndarray
    log_new: np.ndarray


class FabMap:
    """FAB-MAP 1.0 with a Chow–Liu tree learnt on training observations.

    Parameters
    ----------
    config : FabMapConfig, optional

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> train = rng.random((50, 6)) < 0.3
    >>> fm = FabMap().fit(train)
    >>> fm.localize(train[:5], train[:3]).match.tolist()
    [0, 1, 2]
    """

    def __init__(self, config: FabMapConfig | None = None):
        self.config = FabMapConfig() if config is None else config
        self.tree: ChowLiuTree | None = None
        self.new_place_models: np.ndarray | None = None

    def fit(self, train, *, progress: bool = False) -> FabMap:
        """Learn the Chow–Liu tree and draw the new-place sample from training observations ``(n, V)``."""
        train = as_observations(train, "train")
        self.tree = chow_liu_tree(train, smoothing=self.config.smoothing)
        rng = np.random.default_rng(self.config.seed)
        k = min(self.config.new_place_samples, len(train))
        pick = np.sort(rng.choice(len(train), k, replace=False))
        self.new_place_models = train[pick]
        log.debug("fabmap: tree over %d words from %d images, %d new-place samples", train.shape[1], len(train), k)
        return self

    def _need_fit(self) -> ChowLiuTree:
        if self.tree is None:
            raise RuntimeError("FabMap: call fit(train) first")
        return self.tree

    def location_model(self, Z) -> np.ndarray:
        """``p(e_i = 1 | L)`` of places created from one observation each: ``(n, V)`` float64."""
        tree = self._need_fit()
        Z = as_observations(Z, n_words=tree.n_words)
        a, b = self._e_given_z(tree)
        return np.where(Z, b[None, :], a[None, :])

    def _e_given_z(self, tree) -> tuple[np.ndarray, np.ndarray]:
        """``p(e = 1 | z = 0)`` and ``p(e = 1 | z = 1)`` per word, prior = the training marginal."""
        c, m = self.config, tree.marginal
        on = c.p_detect * m / (c.p_detect * m + c.p_false * (1 - m))
        off = (1 - c.p_detect) * m / ((1 - c.p_detect) * m + (1 - c.p_false) * (1 - m))
        return off, on

    def factors(self, Z) -> np.ndarray:
        """``p(z_q | e_q = s, z_{p_q})`` of each query word for ``s = 0, 1``: ``(Q, V, 2)`` float64."""
        tree = self._need_fit()
        Z = as_observations(Z, n_words=tree.n_words)
        c = self.config
        V = tree.n_words
        det1 = np.array([c.p_false, c.p_detect])  # p(z = 1 | e = s)
        root = tree.parent < 0
        zp = Z[:, np.maximum(tree.parent, 0)].astype(np.int64)
        t1 = np.where(root[None, :], tree.marginal[None, :], tree.conditional[np.arange(V)[None, :], zp])
        m = tree.marginal[None, :, None]
        # unnormalised weights of z_q = 1 and z_q = 0 for e = s: p(z|e) p(z|z_p) / p(z)
        w1 = det1[None, None, :] * t1[..., None] / m
        w0 = (1 - det1)[None, None, :] * (1 - t1[..., None]) / (1 - m)
        p1 = w1 / (w1 + w0)
        p1 = np.where(root[None, :, None], det1[None, None, :], p1)
        return np.where(Z[..., None], p1, 1 - p1)

    def log_likelihood(self, map_obs, query_obs) -> np.ndarray:
        """``log p(Z_q | L_j)`` of every query against places built from ``map_obs``: ``(Q, N)``.

        Parameters
        ----------
        map_obs : array_like, shape (N, V), bool
            One observation per map place.
        query_obs : array_like, shape (Q, V), bool
        """
        tree = self._need_fit()
        M = as_observations(map_obs, "map_obs", tree.n_words)
        f = self.factors(as_observations(query_obs, "query_obs", tree.n_words))
        a, b = self._e_given_z(tree)
        # per query word: log Σ_s p(z | e = s, z_p) p(e = s | L) for the two values p(e = 1 | L) takes
        la = np.log(f[..., 0] * (1 - a) + f[..., 1] * a)  # map word absent
        lb = np.log(f[..., 0] * (1 - b) + f[..., 1] * b)  # map word present
        return la.sum(1)[:, None] + (lb - la) @ M.T.astype(np.float64)

    def log_new_place(self, query_obs) -> np.ndarray:
        """``log p(Z_q | L_new)``: mean likelihood over the sampled training places, ``(Q,)``."""
        from scipy.special import logsumexp

        self._need_fit()
        ll = self.log_likelihood(self.new_place_models, query_obs)
        return logsumexp(ll, axis=1) - np.log(ll.shape[1])

    def localize(self, map_obs, query_obs) -> Localization:
        """Posterior over the map places and a new place, for every query.

        Prior ``1 / (N + 1)`` for each of the ``N`` map places and the new
        place (openFABMAP's), or ``(1 - p_new) / N`` and ``p_new`` when the
        config sets ``p_new``.
        """
        from scipy.special import logsumexp

        ll = self.log_likelihood(map_obs, query_obs)
        N = ll.shape[1]
        if N == 0:
            raise ValueError("map_obs: the map has no places")
        ln = self.log_new_place(query_obs)
        p_new = 1.0 / (N + 1) if self.config.p_new is None else self.config.p_new
        lp = ll + np.log((1 - p_new) / N)
        lnew = ln + np.log(p_new)
        total = logsumexp(np.c_[lp, lnew], axis=1)
        match = np.argmax(lp, axis=1)
        rows = np.arange(len(lp))
        best = lp[rows, match]
        rest = lp.copy()
        rest[rows, match] = -np.inf
        others = logsumexp(np.c_[rest, lnew], axis=1)
        return Localization(match.astype(np.int64), np.exp(best - total), np.exp(lnew - total), best - others,
                            ll, ln)
