import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynlcd.retrieval import Candidates, allowed_mask, cosine_similarity, faiss_available, search


def test_cosine_similarity_matches_sklearn():
    from sklearn.metrics.pairwise import cosine_similarity as ref

    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(7, 5)), rng.normal(size=(9, 5))
    np.testing.assert_allclose(cosine_similarity(a, b), ref(a, b), atol=1e-12)


def test_cosine_zero_rows_and_shape_errors():
    s = cosine_similarity(np.zeros((1, 3)), np.ones((2, 3)))
    assert np.all(s == 0)
    with pytest.raises(ValueError, match="database"):
        cosine_similarity(np.ones((2, 3)), np.ones((2, 4)))


def test_allowed_mask_causal_and_symmetric():
    m = allowed_mask([10], np.arange(20), 3, True)[0]
    assert np.flatnonzero(m).tolist() == [0, 1, 2, 3, 4, 5, 6]
    m = allowed_mask([10], np.arange(20), 3, False)[0]
    assert np.flatnonzero(m).tolist() == [0, 1, 2, 3, 4, 5, 6, 14, 15, 16, 17, 18, 19]


def test_search_finds_the_revisit_and_respects_exclusion():
    rng = np.random.default_rng(1)
    places = rng.normal(size=(60, 16))
    # second lap revisits the first: frame 60 + p looks like frame p
    d = np.concatenate([places, places + 0.05 * rng.normal(size=places.shape)])
    c = search(d, k=3, exclusion=10)
    assert isinstance(c, Candidates) and c.indices.shape == (120, 3)
    best, score = c.best
    np.testing.assert_array_equal(best[60:], np.arange(60))
    assert np.all(score[60:] > 0.9)
    # causal: no candidate at or after i - exclusion; early frames have none at all
    for qi, row in zip(c.queries, c.indices, strict=True):
        valid = row[row >= 0]
        assert np.all(valid < qi - 10)
    assert np.all(c.indices[:11] == -1) and np.all(np.isneginf(c.scores[:11]))
    # ranked best first
    s = c.scores[60:]
    assert np.all(np.diff(s, axis=1) <= 0)


def test_search_matches_brute_force_on_a_subset():
    rng = np.random.default_rng(2)
    d = rng.normal(size=(80, 6))
    q = np.array([5, 40, 79])
    c = search(d, k=4, exclusion=5, causal=False, queries=q, chunk=2)
    sim = cosine_similarity(d, d)
    for row, qi in enumerate(q):
        allowed = [j for j in range(80) if abs(j - qi) > 5]
        ref = sorted(allowed, key=lambda j: -sim[qi, j])[:4]
        assert c.indices[row].tolist() == ref


@settings(max_examples=25, deadline=None)
@given(n=st.integers(1, 40), k=st.integers(1, 6), excl=st.integers(0, 10), causal=st.booleans())
def test_search_properties(n, k, excl, causal):
    d = np.random.default_rng(n).normal(size=(n, 4))
    c = search(d, k=k, exclusion=excl, causal=causal)
    assert c.indices.shape == (n, k)
    for i in range(n):
        valid = c.indices[i][c.indices[i] >= 0]
        n_allowed = int(allowed_mask([i], np.arange(n), excl, causal).sum())
        assert len(valid) == min(k, n_allowed)
        assert len(set(valid.tolist())) == len(valid)


def test_bad_arguments():
    with pytest.raises(ValueError, match="backend"):
        search(np.ones((3, 2)), backend="annoy")
    with pytest.raises(ValueError, match="queries"):
        search(np.ones((3, 2)), queries=[5])
    with pytest.raises(ValueError, match=r"k: expected an integer in \[1, inf\], got 0"):
        search(np.ones((3, 2)), k=0)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_a_nan_or_inf_descriptor_row_is_refused_not_scored_zero(bad):
    d = np.random.default_rng(0).random((60, 4))
    d[7, 2] = bad
    with pytest.raises(ValueError, match="descriptors: contains NaN or infinite values"):
        search(d, k=3, exclusion=5)
    with pytest.raises(ValueError, match="database: contains NaN"):
        cosine_similarity(d[:2] * 0 + 1, d)
    with pytest.raises(ValueError, match=r"descriptors: expected shape \(N, D\), got \(60,\)"):
        search(d[:, 0])


@pytest.mark.skipif(not faiss_available(), reason="faiss is not installed (optional)")
def test_faiss_returns_the_same_neighbours():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(300, 32)).astype(np.float32)
    a = search(d, k=5, exclusion=20)
    b = search(d, k=5, exclusion=20, backend="faiss")
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_allclose(a.scores, b.scores, atol=1e-5)


@pytest.mark.skipif(faiss_available(), reason="faiss is installed")
def test_faiss_missing_says_how_to_get_it():
    with pytest.raises(RuntimeError, match="faiss"):
        search(np.ones((3, 2)), backend="faiss")


def test_retrieval_plots_draw_and_check_shapes():
    import matplotlib

    matplotlib.use("Agg")
    from dynlcd import viz

    rng = np.random.default_rng(0)
    a, b = rng.random((20, 20, 3)), rng.random((20, 20, 3))
    ax = viz.plot_bev_pair(a, b, rng.random((5, 2)) * 19, rng.random((5, 2)) * 19, np.array([1, 0, 1, 1, 0], bool))
    assert len(ax.lines) == 3
    with pytest.raises(ValueError, match="bev_b"):
        viz.plot_bev_pair(a, b[:10])
    ax = viz.plot_gain_vs_dynamic([0.3, 0.05], {"AP": [0.02, -0.01]})
    assert len(ax.lines) == 2  # the series and the zero line
    with pytest.raises(ValueError, match="gains"):
        viz.plot_gain_vs_dynamic([0.3, 0.05], {"AP": [0.02]})
    ax = viz.plot_grouped_bars({"s1": {"base": 0.5, "ours": 0.6}, "s2": {"base": 0.4, "ours": 0.3}})
    assert len(ax.patches) == 4
    assert viz.plot_loop_gallery([]) is None
    fig = viz.plot_loop_gallery([dict(query=a, candidate=b, caption="x")] * 3, ncols=2)
    assert len(fig.axes) == 4
    viz.plot_offsets(np.array([-400.0, -399, -200]), -399.5, 5.0, np.array([True, True, False]))
    matplotlib.pyplot.close("all")
