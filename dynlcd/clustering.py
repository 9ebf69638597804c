"""k-means: the one clustering routine of the library (NetVLAD centres, bag-of-words vocabularies).

Plain numpy (no torch, no scikit-learn) so that any module can use it
cheaply; seeded, so the same seed gives the same centres.
"""

from __future__ import annotations

import numpy as np

__all__ = ["kmeans_centroids"]


def kmeans_centroids(descriptors: np.ndarray, n_clusters: int, *, seed: int | np.random.Generator = 0,
                     max_samples: int = 20000, iterations: int = 50) -> np.ndarray:
    """k-means (k-means++ initialisation, Lloyd iterations) on sampled local descriptors.

    Parameters
    ----------
    descriptors : ndarray, shape (M, D), float
        Local descriptors pooled over training frames.
    n_clusters : int
        K; at most M.
    seed : int or numpy.random.Generator
        Controls the sample and the k-means++ draws: same seed, same centres.
    max_samples : int
        At most this many descriptors (drawn without replacement) are used.
    iterations : int
        Lloyd iterations (stops early when assignments no longer change).

    Returns
    -------
    ndarray, shape (K, D), float32
    """
    x = np.asarray(descriptors, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"descriptors: expected shape (M, D), got {x.shape}")
    if len(x) < n_clusters:
        raise ValueError(f"descriptors: need at least n_clusters={n_clusters} rows, got {len(x)}")
    rng = np.random.default_rng(seed)
    if len(x) > max_samples:
        x = x[np.sort(rng.choice(len(x), max_samples, replace=False))]
    # k-means++ seeding
    centres = np.empty((n_clusters, x.shape[1]))
    centres[0] = x[rng.integers(len(x))]
    d2 = ((x - centres[0]) ** 2).sum(1)
    for k in range(1, n_clusters):
        total = d2.sum()
        idx = rng.integers(len(x)) if total <= 0 else rng.choice(len(x), p=d2 / total)
        centres[k] = x[idx]
        d2 = np.minimum(d2, ((x - centres[k]) ** 2).sum(1))
    # Lloyd iterations
    labels = None
    for _ in range(iterations):
        dist = (x**2).sum(1)[:, None] - 2 * x @ centres.T + (centres**2).sum(1)[None]
        new = dist.argmin(1)
        if labels is not None and np.array_equal(new, labels):
            break
        labels = new
        for k in range(n_clusters):
            members = x[labels == k]
            if len(members):
                centres[k] = members.mean(0)
    return centres.astype(np.float32)
