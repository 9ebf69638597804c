"""Incremental vocabulary and signature similarities (dynlcd.bow)."""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd.bow import Signature, Vocabulary, similarity


def unit(rng, n, d=16):
    x = rng.normal(size=(n, d)).astype(np.float32)
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def test_first_image_makes_words_and_repeats_map_to_them():
    d = np.eye(16, dtype=np.float32)  # all pairs equidistant: every ratio is 1, all new words
    v = Vocabulary(16)
    ids = v.quantize(d)
    assert ids.tolist() == list(range(16)) and len(v) == 16
    again = v.quantize(d + 1e-3)
    assert again.tolist() == ids.tolist() and len(v) == 16
    np.testing.assert_array_equal(v.words, d)


def test_nndr_test_by_hand_plain_and_squared():
    words = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]], np.float32)
    # query at distance 1 from word 0 and 1.15 from a word placed for the test
    for second, plain_ok, squared_ok in ((2.0, True, True), (1.1, False, False), (1.15, False, True)):
        for squared, ok in ((False, plain_ok), (True, squared_ok)):
            v = Vocabulary(2, nndr=0.8, squared=squared, compare_new_together=False)
            v.quantize(np.r_[words, [[1.0 + second, 0.0]]].astype(np.float32))
            got = v.quantize(np.array([[1.0, 0.0]], np.float32), add=False)[0]
            assert (got == 0) == ok, (second, squared)


def test_new_words_of_one_image_are_compared_together():
    a, b = np.array([1.0, 0.0], np.float32), np.array([0.0, 1.0], np.float32)
    img = np.stack([a, b, a + np.float32([0.01, 0.0])])
    v = Vocabulary(2)
    assert v.quantize(img).tolist() == [0, 1, 0]
    v2 = Vocabulary(2, compare_new_together=False)
    assert v2.quantize(img).tolist() == [0, 1, 2]


def test_kdtree_and_brute_force_agree():
    rng = np.random.default_rng(1)
    frames = [unit(rng, 40) for _ in range(6)]
    frames += [f + 0.05 * unit(rng, 40) for f in frames[:3]]
    a = Vocabulary(16, index="brute")
    b = Vocabulary(16, index="kdtree", rebuild_every=50)
    for f in frames:
        assert a.quantize(f).tolist() == b.quantize(f).tolist()
    dist, ids = a.knn2(frames[0])
    assert np.all(dist[:, 0] <= dist[:, 1])
    d_all = np.linalg.norm(frames[0][:, None] - a.words[None], axis=2)
    np.testing.assert_allclose(dist[:, 0], d_all.min(1), atol=1e-3)  # float32 BLAS


def test_empty_vocabulary_and_bad_descriptors_are_clear_errors():
    v = Vocabulary(8)
    with pytest.raises(ValueError, match="vocabulary is empty"):
        v.quantize(np.zeros((3, 8), np.float32), add=False)
    with pytest.raises(ValueError, match=r"expected shape \(N, 8\)"):
        v.quantize(np.zeros((3, 4), np.float32))
    with pytest.raises(TypeError, match="float"):
        v.quantize(np.zeros((3, 8), np.int64))
    with pytest.raises(ValueError, match="index"):
        Vocabulary(8, index="lsh")
    assert v.quantize(np.zeros((0, 8), np.float32)).shape == (0,)


def test_signature_from_ids():
    s = Signature.from_ids(np.array([3, 1, 3, -1, 3]))
    assert s.words.tolist() == [1, 3] and s.counts.tolist() == [1, 3] and s.size == 4


def test_similarities_by_hand():
    q = Signature.from_ids(np.array([0, 1, 1]))
    a = Signature.from_ids(np.array([0, 1, 2, 3]))  # shares words 0, 1
    b = Signature.from_ids(np.array([1, 4]))  # shares word 1
    c = Signature.from_ids(np.array([5]))  # nothing
    sigs = [a, b, c]
    # tf-idf (RTAB-Map): sum over query words of n_jw / n_j * log10(N / N_w); N = 3, N_0 = 1, N_1 = 2
    expect_a = 1 / 4 * np.log10(3 / 1) + 1 / 4 * np.log10(3 / 2)
    expect_b = 1 / 2 * np.log10(3 / 2)
    np.testing.assert_allclose(similarity(q, sigs, "tfidf"), [expect_a, expect_b, 0.0])
    # RTAB-Map's N and N_w count every signature in memory, the query's own included: N = 4, N_0 = 2, N_1 = 3
    got = similarity(q, sigs, "tfidf", population=sigs + [q])
    np.testing.assert_allclose(got, [1 / 4 * np.log10(4 / 2) + 1 / 4 * np.log10(4 / 3), 1 / 2 * np.log10(4 / 3), 0.0])
    # pairs: sum_w min(n_qw, n_jw) / max(n_q, n_j)
    np.testing.assert_allclose(similarity(q, sigs, "pairs"), [2 / 4, 1 / 3, 0.0])
    cos = similarity(q, sigs, "cosine")
    assert cos[2] == 0 and 0 < cos[1] < 1 and 0 < cos[0] < 1
    np.testing.assert_allclose(similarity(a, [a, c], "cosine")[0], 1.0)
    assert similarity(q, [], "tfidf").shape == (0,)
    with pytest.raises(ValueError, match="method"):
        similarity(q, sigs, "bm25")


def test_reference_counts_decide_which_words_are_searched():
    v = Vocabulary(2, compare_new_together=False)
    w = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [10.0, 10.0]], np.float32)
    ids = v.quantize(w)
    assert v.n_active == 4  # no tracking yet: everything is searched
    v.reference(ids[:2], +1)  # only words 0 and 1 belong to a location in memory
    assert v.n_active == 2
    d, i = v.knn2(np.array([[0.0, 9.0]], np.float32))
    assert set(i[0].tolist()) == {0, 1}  # word 2 (nearest) is out of the search
    v.reference(ids[2:3], +1)
    assert v.knn2(np.array([[0.0, 9.0]], np.float32))[1][0, 0] == 2
    v.reference(ids[:2], -1)
    assert v.n_active == 1
    with pytest.raises(ValueError, match="negative"):
        v.reference(ids[:1], -1)
    with pytest.raises(ValueError, match="words"):
        v.reference(np.array([99]), +1)


def test_inverted_index_scores_equal_the_rebuild_as_locations_come_and_go():
    from dynlcd.bow import InvertedIndex

    rng = np.random.default_rng(9)
    sigs = {j: Signature.from_ids(rng.zipf(1.5, size=rng.integers(0, 40)) % 300) for j in range(60)}
    idx = InvertedIndex()
    held: set[int] = set()
    for step in range(120):
        j = int(rng.integers(60))
        if j in held:
            idx.remove(j)
            held.discard(j)
        else:
            idx.add(j, sigs[j])
            held.add(j)
        ids = np.array(sorted(held), dtype=np.int64)
        q = sigs[int(rng.integers(60))]
        for method in ("tfidf", "pairs"):
            got = idx.scores(q, ids, method)
            ref = similarity(q, [sigs[i] for i in ids], method) if len(ids) else np.zeros(0)
            np.testing.assert_allclose(got, ref, atol=1e-12, err_msg=f"step {step} {method}")
            # a subset scored with every held location as tf-idf's population (RTAB-Map: WM within memory)
            sub = ids[::2]
            got = idx.scores(q, sub, method)
            ref = similarity(q, [sigs[i] for i in sub], method, population=[sigs[i] for i in ids]) if len(sub) \
                else np.zeros(0)
            np.testing.assert_allclose(got, ref, atol=1e-12, err_msg=f"step {step} {method} subset")
    assert len(idx) == len(held)
    w = np.array([1, 2, 299, 5000])
    ref_df = [sum(int(x in sigs[i].words) for i in held) for x in w]
    assert idx.document_frequency(w).tolist() == ref_df
    with pytest.raises(ValueError, match="already"):
        idx.add(next(iter(held)), sigs[0])
    with pytest.raises(ValueError, match="not in the index"):
        idx.remove(10_000)
    with pytest.raises(ValueError, match="cosine"):
        idx.scores(sigs[0], np.array(sorted(held)), "cosine")


def test_flann_lookup_is_nearly_exact_and_repeatable():
    rng = np.random.default_rng(10)
    words = unit(rng, 3000, 32)
    q = words[:200] + 0.01 * unit(rng, 200, 32)
    a = Vocabulary(32, index="brute", compare_new_together=False)
    b = Vocabulary(32, index="flann", rebuild_every=256, compare_new_together=False)
    c = Vocabulary(32, index="flann", rebuild_every=256, compare_new_together=False)
    for v in (a, b, c):
        v.quantize(words)
    ia, ib, ic = a.knn2(q)[1], b.knn2(q)[1], c.knn2(q)[1]
    assert (ia[:, 0] == ib[:, 0]).mean() > 0.95
    assert ib.tobytes() == ic.tobytes()  # seeded trees: same words, same answers
    # the trees double in size (a logarithmic method): few levels, all words covered
    sizes = [lv[1] for lv in b._levels]
    assert sum(sizes) + (len(b) - b._n_levelled) == len(b) and len(sizes) <= 5
    auto = Vocabulary(32, brute_max=1000, compare_new_together=False)
    auto.quantize(words[:900])
    assert not auto._uses_flann()
    auto.quantize(words[900:])
    assert auto._uses_flann()
    with pytest.raises(ValueError, match="index"):
        Vocabulary(8, index="annoy")
