"""FAB-MAP 1.0: mutual information and the Chow-Liu tree on known examples, the likelihood against brute force."""

import itertools

import numpy as np
import pytest

from dynlcd.fabmap import (
    FabMap,
    FabMapConfig,
    chow_liu_tree,
    mutual_information,
    observations_from_words,
)


def _chain_data(n=3000, seed=0):
    """Words 0 -> 1 -> 2 (noisy copies), 3 a noisy copy of 1, 4 independent."""
    rng = np.random.default_rng(seed)
    z0 = rng.random(n) < 0.4
    flip = lambda z, p: z ^ (rng.random(n) < p)  # noqa: E731
    z1 = flip(z0, 0.1)
    z2 = flip(z1, 0.15)
    z3 = flip(z1, 0.2)
    z4 = rng.random(n) < 0.5
    return np.c_[z0, z1, z2, z3, z4]


def test_mutual_information_by_hand():
    Z = np.array([[1, 1, 1], [1, 1, 0], [0, 0, 1], [0, 0, 0]], bool)
    mi = mutual_information(Z, smoothing=0.0)
    assert mi[0, 1] == pytest.approx(np.log(2))   # identical fair coins: log 2 nats
    assert mi[0, 2] == pytest.approx(0.0)         # independent
    assert mi[1, 0] == mi[0, 1] and mi[0, 0] == 0.0
    # smoothed: cells (2+1, 0+1, 0+1, 2+1) / 8
    p = np.array([[3, 1], [1, 3]]) / 8
    want = np.sum(p * np.log(p / 0.25))
    assert mutual_information(Z, smoothing=1.0)[0, 1] == pytest.approx(want)


def test_chow_liu_recovers_a_known_tree_and_is_the_maximum_weight_tree():
    Z = _chain_data()
    tree = chow_liu_tree(Z, root=0)
    assert {(0, 1), (1, 2), (1, 3)} <= tree.edges and len(tree.edges) == 4
    assert tree.parent[0] == -1 and tree.parent[1] == 0 and tree.parent[2] == 1
    assert tree.order[0] == 0 and all(np.flatnonzero(tree.order == tree.parent[q])[0] < np.flatnonzero(tree.order == q)[0]
                                      for q in range(5) if tree.parent[q] >= 0)
    # brute force over every spanning tree of the 5 words: none has a larger total MI
    mi = mutual_information(Z)
    pairs = list(itertools.combinations(range(5), 2))
    best = 0.0
    for edges in itertools.combinations(pairs, 4):
        lab = list(range(5))
        ok = True
        for i, j in edges:  # union-find: 4 edges without a cycle span 5 nodes
            ri, rj = i, j
            while lab[ri] != ri:
                ri = lab[ri]
            while lab[rj] != rj:
                rj = lab[rj]
            if ri == rj:
                ok = False
                break
            lab[ri] = rj
        if ok:
            best = max(best, sum(mi[i, j] for i, j in edges))
    assert sum(mi[i, j] for i, j in tree.edges) == pytest.approx(best)
    assert tree.mi.sum() == pytest.approx(best)


def test_tree_conditionals_by_hand_and_normalised():
    # word 1 copies word 0 in 3 of 4 images
    Z = np.array([[1, 1], [1, 1], [0, 0], [0, 1]], bool)
    tree = chow_liu_tree(Z, smoothing=0.0, root=0)
    assert tree.parent.tolist() == [-1, 0]
    assert tree.marginal[0] == pytest.approx(0.5)
    assert tree.conditional[1, 1] == pytest.approx(1.0)   # z0 = 1 -> z1 = 1 twice of twice
    assert tree.conditional[1, 0] == pytest.approx(0.5)   # z0 = 0 -> z1 = 1 once of twice
    t = chow_liu_tree(_chain_data(200, seed=3))
    allz = np.array(list(itertools.product([0, 1], repeat=5)), bool)
    assert np.exp(t.log_prob(allz)).sum() == pytest.approx(1.0)


def _brute_likelihood(fm, map_z, query_z):
    """p(Z | L) by summing over every configuration of the hidden scene elements (V <= 8)."""
    tree, c = fm.tree, fm.config
    V = tree.n_words
    pe = fm.location_model(map_z[None])[0]  # p(e_i = 1 | L)
    total = 0.0
    for e in itertools.product([0, 1], repeat=V):
        pr = np.prod([pe[i] if e[i] else 1 - pe[i] for i in range(V)])
        like = 1.0
        for q in range(V):
            pz_e = c.p_detect if e[q] else c.p_false  # p(z_q = 1 | e_q)
            p = tree.parent[q]
            if p < 0:
                pz = pz_e
            else:
                m = tree.marginal[q]
                t = tree.conditional[q, int(query_z[p])]  # p(z_q = 1 | z_p)
                on = pz_e * t / m
                off = (1 - pz_e) * (1 - t) / (1 - m)
                pz = on / (on + off)
            like *= pz if query_z[q] else 1 - pz
        total += pr * like
    return total


def test_likelihood_against_brute_force_on_eight_words():
    rng = np.random.default_rng(4)
    train = rng.random((80, 8)) < rng.uniform(0.1, 0.6, 8)
    train[:, 1] = train[:, 0] ^ (rng.random(80) < 0.1)
    fm = FabMap(FabMapConfig(p_detect=0.6, p_false=0.05, new_place_samples=10)).fit(train)
    maps = rng.random((5, 8)) < 0.4
    queries = rng.random((4, 8)) < 0.4
    ll = fm.log_likelihood(maps, queries)
    for i in range(4):
        for j in range(5):
            assert ll[i, j] == pytest.approx(np.log(_brute_likelihood(fm, maps[j], queries[i])), rel=1e-10)
    # a likelihood over all 2^8 observations sums to one
    allz = np.array(list(itertools.product([0, 1], repeat=8)), bool)
    assert np.exp(fm.log_likelihood(maps[:2], allz)).sum(axis=0) == pytest.approx([1.0, 1.0])


def test_hand_computed_single_word():
    # one word, seen in 3 of 4 training images: marginal (3 + 2) / (4 + 4) = 0.625 with smoothing 1
    train = np.array([[1], [1], [1], [0]], bool)
    c = FabMapConfig(p_detect=0.4, p_false=0.1, new_place_samples=4, p_new=0.5)
    fm = FabMap(c).fit(train)
    m = 0.625
    b = 0.4 * m / (0.4 * m + 0.1 * (1 - m))         # p(e = 1 | z = 1) = 0.25 / 0.2875
    a = 0.6 * m / (0.6 * m + 0.9 * (1 - m))         # p(e = 1 | z = 0) = 0.375 / 0.7125
    assert fm.location_model(np.array([[1], [0]], bool))[:, 0] == pytest.approx([b, a])
    like_seen = 0.4 * b + 0.1 * (1 - b)             # p(z = 1 | place where the word was seen)
    like_unseen = 0.4 * a + 0.1 * (1 - a)
    ll = fm.log_likelihood(np.array([[1], [0]], bool), np.array([[1]], bool))
    assert np.exp(ll[0]) == pytest.approx([like_seen, like_unseen])
    # new place: the mean over the 4 training images (3 seen, 1 not)
    assert np.exp(fm.log_new_place(np.array([[1]], bool)))[0] == pytest.approx((3 * like_seen + like_unseen) / 4)
    loc = fm.localize(np.array([[1], [0]], bool), np.array([[1]], bool))
    prior = (1 - c.p_new) / 2
    den = prior * (like_seen + like_unseen) + c.p_new * (3 * like_seen + like_unseen) / 4
    assert loc.match[0] == 0
    assert loc.posterior[0] == pytest.approx(prior * like_seen / den)
    assert loc.score[0] == pytest.approx(np.log(loc.posterior[0] / (1 - loc.posterior[0])))


def test_default_prior_is_openfabmaps_one_over_n_plus_one():
    # openFABMAP without its motion model (FabMap::normaliseDistribution): the new place and every map place
    # are normalised together from their likelihoods alone, i.e. a prior of 1 / (N + 1) each
    from scipy.special import logsumexp

    rng = np.random.default_rng(3)
    V, N = 30, 12
    rates = rng.uniform(0.05, 0.4, V)
    train = rng.random((80, V)) < rates
    fm = FabMap(FabMapConfig(new_place_samples=20)).fit(train)
    assert fm.config.p_new is None
    places, queries = rng.random((N, V)) < rates, rng.random((7, V)) < rates
    loc = fm.localize(places, queries)
    ll, ln = fm.log_likelihood(places, queries), fm.log_new_place(queries)
    total = logsumexp(np.c_[ln, ll], axis=1)
    post = np.exp(ll - total[:, None])
    np.testing.assert_allclose(loc.p_new, np.exp(ln - total), rtol=1e-12)
    np.testing.assert_allclose(loc.posterior, post.max(axis=1), rtol=1e-12)
    np.testing.assert_array_equal(loc.match, post.argmax(axis=1))
    # the same as fixing p_new = 1 / (N + 1)
    fixed = FabMap(FabMapConfig(new_place_samples=20, p_new=1 / (N + 1))).fit(train)
    np.testing.assert_allclose(fixed.localize(places, queries).score, loc.score, rtol=1e-12)
    with pytest.raises(ValueError, match="p_new"):
        FabMapConfig(p_new=1.0)


def test_localize_finds_noisy_revisits_and_flags_new_places():
    rng = np.random.default_rng(7)
    V, N = 60, 40
    rates = rng.uniform(0.05, 0.3, V)
    places = rng.random((N, V)) < rates
    train = rng.random((200, V)) < rates
    fm = FabMap(FabMapConfig(new_place_samples=50)).fit(train)
    revisit = places ^ (rng.random((N, V)) < 0.03)
    loc = fm.localize(places, revisit)
    assert (loc.match == np.arange(N)).mean() > 0.9
    assert np.allclose(loc.posterior + loc.p_new <= 1 + 1e-9, True)
    fresh = rng.random((20, V)) < rates
    assert np.median(fm.localize(places, fresh).p_new) > np.median(loc.p_new)


def test_bad_input():
    with pytest.raises(ValueError, match="p_false"):
        FabMapConfig(p_detect=0.1, p_false=0.2)
    with pytest.raises(RuntimeError, match="fit"):
        FabMap().log_likelihood(np.zeros((1, 3), bool), np.zeros((1, 3), bool))
    fm = FabMap().fit(np.eye(3, dtype=bool))
    with pytest.raises(ValueError, match=r"map_obs: expected shape \(N, 3\)"):
        fm.log_likelihood(np.zeros((1, 4), bool), np.zeros((1, 3), bool))
    with pytest.raises(ValueError, match="0/1"):
        fm.log_likelihood(np.full((1, 3), 2), np.zeros((1, 3), bool))
    assert observations_from_words([np.array([0, 2, 2]), np.array([], int)], 3).tolist() == [[1, 0, 1], [0, 0, 0]]
    with pytest.raises(ValueError, match="ids"):
        observations_from_words([np.array([5])], 3)
