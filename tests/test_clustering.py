"""dynlcd.clustering: scikit-learn's k-means, seeded, and the same bytes whatever the thread count."""

from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from dynlcd import clustering
from dynlcd.clustering import kmeans_centroids


def _blobs(seed=0, n=3000, d=16, k=6):
    rng = np.random.default_rng(seed)
    means = 4 * rng.standard_normal((k, d))
    return means, means[rng.integers(0, k, n)] + 0.3 * rng.standard_normal((n, d))


def test_is_scikit_learns_kmeans_with_the_documented_settings():
    from sklearn.cluster import KMeans

    _, x = _blobs()
    ours = kmeans_centroids(x, 6, seed=3, max_samples=len(x))
    # the seed handed to scikit-learn is the first draw of the caller's stream (no subsample here)
    state = int(np.random.default_rng(3).integers(2**31 - 1))
    ref = KMeans(6, init="k-means++", n_init=clustering.N_INIT, max_iter=50, tol=clustering.TOL, algorithm="lloyd",
                 random_state=state).fit(x).cluster_centers_
    np.testing.assert_array_equal(ours, ref.astype(np.float32))
    assert clustering.N_INIT == 1 and clustering.TOL == 0.0


def test_recovers_separated_clusters_and_is_seeded():
    means, x = _blobs()
    c = kmeans_centroids(x, 6, seed=0)
    assert c.shape == (6, 16) and c.dtype == np.float32
    d = np.linalg.norm(c[:, None] - means[None], axis=2)
    assert np.all(d.min(axis=1) < 0.1) and len(set(d.argmin(axis=1))) == 6
    assert np.array_equal(kmeans_centroids(x, 6, seed=0), c)
    # a Generator works like an int seed, and the subsample is seeded too
    a = kmeans_centroids(x, 6, seed=np.random.default_rng(5), max_samples=500)
    b = kmeans_centroids(x, 6, seed=np.random.default_rng(5), max_samples=500)
    assert np.array_equal(a, b)


def test_same_bytes_with_one_or_two_threads():
    _, x = _blobs(n=20000, d=32, k=12)
    with threadpool_limits(1):
        one = kmeans_centroids(x, 12, seed=1)
    with threadpool_limits(2):
        two = kmeans_centroids(x, 12, seed=1)
    assert one.tobytes() == two.tobytes()


def test_bad_input():
    _, x = _blobs(n=10)
    with pytest.raises(ValueError, match="at least n_clusters=20"):
        kmeans_centroids(x, 20)
    bad = x.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match="descriptors: contains NaN"):
        kmeans_centroids(bad, 2)
    with pytest.raises(ValueError, match=r"descriptors: expected shape \(N, D\)"):
        kmeans_centroids(x[0], 2)
