"""k-means: the one clustering routine of the library (NetVLAD centres, bag-of-words vocabularies).

A thin, seeded call of scikit-learn's :class:`sklearn.cluster.KMeans` (a hard
dependency): greedy k-means++ seeding, then Lloyd iterations. It replaced a
hand-written k-means++/Lloyd loop that was slower and stopped at a higher
inertia (see ``benchmarks/kmeans_speed.py``).
"""

from __future__ import annotations

import numpy as np

from dynlcd._checks import as_2d, check_int

__all__ = ["kmeans_centroids", "N_INIT", "TOL"]

#: k-means++ restarts. One: the greedy k-means++ seeding already reaches a
#: lower inertia than the former hand-written k-means with one start, and
#: every restart costs a full fit (NetVLAD centres are fitted per town).
N_INIT = 1
#: scikit-learn's convergence tolerance (relative change of the centres);
#: ``0`` stops only when the assignment no longer changes, as the former
#: hand-written loop did.
TOL = 0.0


def kmeans_centroids(descriptors: np.ndarray, n_clusters: int, *, seed: int | np.random.Generator = 0,
                     max_samples: int = 20000, iterations: int = 50) -> np.ndarray:
    """k-means centres of sampled local descriptors (scikit-learn's ``KMeans``).

    ``KMeans(n_clusters, init="k-means++", n_init=N_INIT, max_iter=iterations,
    tol=TOL, algorithm="lloyd", random_state=...)`` on float64 data.

    Parameters
    ----------
    descriptors : ndarray, shape (M, D), float
        Local descriptors pooled over training frames (finite).
    n_clusters : int
        K; at most M.
    seed : int or numpy.random.Generator
        Controls the sample and the k-means++ draws: same seed, same centres
        (the same bytes whatever the number of threads).
    max_samples : int
        At most this many descriptors (drawn without replacement) are used.
    iterations : int
        Lloyd iterations at most (stops earlier once the assignment no longer
        changes).

    Returns
    -------
    ndarray, shape (K, D), float32

    Examples
    --------
    >>> x = np.r_[np.zeros((20, 2)), np.full((20, 2), 5.0)]
    >>> np.sort(kmeans_centroids(x, 2, seed=0)[:, 0]).tolist()
    [0.0, 5.0]
    """
    from sklearn.cluster import KMeans

    x = as_2d(descriptors, "descriptors", dtype=np.float64)
    n_clusters = check_int(n_clusters, "n_clusters", minimum=1)
    check_int(max_samples, "max_samples", minimum=1)
    check_int(iterations, "iterations", minimum=1)
    if len(x) < n_clusters:
        raise ValueError(f"descriptors: need at least n_clusters={n_clusters} rows, got {len(x)}")
    rng = np.random.default_rng(seed)
    if len(x) > max_samples:
        x = x[np.sort(rng.choice(len(x), max_samples, replace=False))]
    # scikit-learn takes a legacy seed; draw it from the caller's stream so an int and a Generator both work
    state = int(rng.integers(2**31 - 1))
    km = KMeans(n_clusters=n_clusters, init="k-means++", n_init=N_INIT, max_iter=iterations, tol=TOL,
                algorithm="lloyd", random_state=state)
    km.fit(np.ascontiguousarray(x))
    return km.cluster_centers_.astype(np.float32)
