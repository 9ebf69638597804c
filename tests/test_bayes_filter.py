"""Discrete Bayes filter (Eq. 3) and the RTAB-Map-style detector (dynlcd.bayes_filter)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynlcd.bayes_filter import (
    RTABMAP_PREDICTION,
    BayesFilter,
    LcdResult,
    RtabmapConfig,
    RtabmapDetector,
    TransitionModel,
    likelihood,
    traversals_truth,
)


def test_likelihood_by_hand():
    s = np.array([0.0, 0.0, 0.0, 3.0])
    mu, sigma = 0.75, np.sqrt(((s - 0.75) ** 2).mean())
    l_new, lik = likelihood(s)
    np.testing.assert_allclose(l_new, mu / sigma + 1)
    np.testing.assert_allclose(lik, [1, 1, 1, (3 - mu) / sigma + 1])
    # all equal: nothing stands out
    l_new, lik = likelihood(np.full(5, 0.3))
    assert l_new == 1.0 and np.all(lik == 1.0)
    assert likelihood(np.zeros(0))[0] == 1.0
    with pytest.raises(ValueError, match="scores"):
        likelihood(np.zeros((2, 2)))


def test_transition_from_new_and_from_a_loop_by_hand():
    tm = TransitionModel()
    ids = np.arange(100, 121)
    pn, prior = tm.predict(1.0, ids, np.zeros(21))
    assert pn == pytest.approx(0.9)
    np.testing.assert_allclose(prior, 0.1 / 21)
    post = np.zeros(21)
    post[10] = 1.0  # a loop on id 110
    pn, prior = tm.predict(0.0, ids, post)
    assert pn == pytest.approx(0.1)
    w = np.asarray(RTABMAP_PREDICTION[1:])
    norm = w[0] + 2 * w[1:11].sum()  # neighbours 1..10 on both sides are present
    np.testing.assert_allclose(prior[10], 0.9 * w[0] / norm)
    np.testing.assert_allclose(prior[9], 0.9 * w[1] / norm)
    np.testing.assert_allclose(prior[12], 0.9 * w[2] / norm)
    assert pn + prior.sum() == pytest.approx(1.0)
    # missing neighbours (in LTM) do not receive mass; the rest is renormalised
    ids2 = np.array([108, 110, 111])
    pn, prior = tm.predict(0.0, ids2, np.array([0.0, 1.0, 0.0]))
    norm2 = w[0] + w[1] + w[2]
    np.testing.assert_allclose(prior, 0.9 * np.array([w[2], w[0], w[1]]) / norm2)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(0, 1), min_size=1, max_size=30), st.floats(0, 1))
def test_filter_posterior_is_a_distribution(scores, p_prev):
    bf = BayesFilter()
    ids = np.arange(len(scores)) * 2
    bf.update(ids, np.zeros(len(scores)))
    p_new, post = bf.update(ids, np.asarray(scores))
    assert p_new >= 0 and np.all(post >= 0)
    assert p_new + post.sum() == pytest.approx(1.0)


def test_filter_accumulates_evidence_and_drops_departed_hypotheses():
    bf = BayesFilter()
    ids = np.arange(20)
    s = np.zeros(20)
    s[7] = 1.0
    history = []
    for _ in range(12):
        p_new, post = bf.update(ids, s)
        history.append(post[7])
    # the virtual place starts with all the mass; evidence for 7 builds up step by
    # step, towards a plateau where the transition keeps spreading it to 6 and 8
    assert np.all(np.diff(history) > 0) and history[-1] > 0.3 and history[0] < 0.05
    assert post[6] == pytest.approx(post[8], rel=0.01) and post[6] < post[7]
    assert np.argmax(post) == 7
    # id 7 leaves WM: its mass is dropped, the rest renormalised
    keep = ids[ids != 7]
    p_new, post = bf.update(keep, np.zeros(19))
    assert p_new + post.sum() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="sorted"):
        bf.update(np.array([3, 1]), np.zeros(2))


def route(rng, n_places=12, n_desc=40, dim=16, noise=0.02):
    places = [rng.normal(size=(n_desc, dim)).astype(np.float32) for _ in range(n_places)]
    return [p + noise * rng.normal(size=p.shape).astype(np.float32) for p in places]


def test_detector_finds_the_revisit_and_respects_stm():
    rng = np.random.default_rng(0)
    places = route(rng)
    first = places
    second = [p + 0.02 * rng.normal(size=p.shape).astype(np.float32) for p in places]
    det = RtabmapDetector(dim=16, stm_size=3)
    res = det.run(first + second)
    n = len(places)
    # first lap: no loop accepted (nothing seen twice)
    assert not res.accepted[:n].any()
    # second lap: most frames close a loop with the right place (+-1)
    hits = [abs(res.hypothesis[n + i] - i) <= 1 and res.accepted[n + i] for i in range(n)]
    assert np.mean(hits) > 0.7
    # STM is never searched
    t = np.arange(len(res.hypothesis))
    has = res.hypothesis >= 0
    assert np.all(t[has] - res.hypothesis[has] >= 3)  # STM = {t-2, t-1, t}
    assert len(det.stm) == 3 and res.wm_size[-1] == 2 * n - 3
    assert res.n_words[-1] >= 1 and np.all(np.diff(res.n_words) >= 0)


def test_memory_threshold_transfers_to_ltm_and_a_loop_retrieves_neighbours():
    rng = np.random.default_rng(1)
    places = route(rng, n_places=15)
    det = RtabmapDetector(dim=16, stm_size=2, memory_threshold=6, max_retrieved=2)
    det.run(places)
    assert len(det.wm) <= 6 and len(det.ltm) == 15 - 2 - len(det.wm)
    assert 0 in det.ltm and 1 in det.ltm  # oldest first (equal weights), unless protected
    # revisit place 1 (now in LTM): no loop to it is possible, but a loop to a
    # WM place retrieves that place's neighbours from LTM
    old = sorted(det.ltm)[-1]
    row = det.process(places[old + 1] + 0.01)
    if row["accepted"] and row["hypothesis"] == old + 1:
        assert old in det.wm
    # every location is in exactly one memory
    all_ids = set(det.stm) | set(det.wm) | det.ltm
    assert all_ids == set(range(len(det.signatures)))
    assert not (set(det.wm) & det.ltm)


def test_time_budget_moves_locations_to_ltm():
    rng = np.random.default_rng(2)
    det = RtabmapDetector(dim=16, stm_size=1, time_budget_ms=1e-6)
    res = det.run(route(rng, n_places=8))
    assert res.ltm_size[-1] > 0
    det2 = RtabmapDetector(dim=16, stm_size=1)
    assert det2.run(route(np.random.default_rng(2), n_places=8)).ltm_size[-1] == 0


def test_detector_runs_on_images_through_an_extractor():
    from dynlcd.features.grid import GridSurf

    rng = np.random.default_rng(3)
    imgs = [rng.random((48, 64)).astype(np.float32) for _ in range(6)]
    g = GridSurf(rows=4, cols=4)
    res = RtabmapDetector(dim=g.dim, stm_size=1).run(imgs + imgs, extractor=g)
    assert res.hypothesis.shape == (12,)
    assert res.hypothesis[6:].tolist() == list(range(6))
    # a small WM gives weak evidence (the likelihood is relative to mean and std),
    # so the posterior of the right place grows over the second lap until accepted
    assert res.score[-1] > res.score[6]
    assert res.accepted[-1] and not res.accepted[:6].any()


def test_bad_configuration_and_input():
    with pytest.raises(ValueError, match="loop_threshold"):
        RtabmapConfig(loop_threshold=2.0)
    with pytest.raises(ValueError, match="similarity"):
        RtabmapConfig(similarity="jaccard")
    with pytest.raises(ValueError, match="prediction"):
        TransitionModel(prediction=(0.1,))
    det = RtabmapDetector(dim=8)
    with pytest.raises(ValueError, match=r"expected shape \(N, 8\)"):
        det.process(np.zeros((3, 5), np.float32))


def test_localization_mode_leaves_the_map_alone():
    rng = np.random.default_rng(4)
    places = route(rng, n_places=10)
    det = RtabmapDetector(dim=16, stm_size=2)
    det.run(places)
    n_words, n_sig, wm, stm = len(det.vocabulary), len(det.signatures), list(det.wm), list(det.stm)
    queries = [p + 0.02 * rng.normal(size=p.shape).astype(np.float32) for p in places]
    res = det.run(queries, localize=True)
    assert len(det.vocabulary) == n_words and len(det.signatures) == n_sig
    assert det.wm == wm and det.stm == stm
    # the whole map (STM included) is searched: late queries find their place
    assert np.mean(np.abs(res.hypothesis[3:] - np.arange(3, 10)) <= 1) > 0.7
    assert res.hypothesis[-1] in stm or res.hypothesis[-1] in wm
    with pytest.raises(ValueError, match="map is empty"):
        RtabmapDetector(dim=16).process(places[0], localize=True)


def test_traversals_truth_and_evaluate():
    from dynlcd.groundtruth import LoopTruth

    t = LoopTruth.from_pairs((3, 4), [(0, 0), (0, 1), (2, 3)])
    seq = traversals_truth(t)
    assert seq.shape == (7, 7)
    assert seq.matches(4).tolist() == [0, 1] and seq.matches(6).tolist() == [3] and not seq.has_loop[:4].any()
    res = LcdResult(hypothesis=np.array([-1, 0, 3, 2]), score=np.array([0.0, 0.5, 0.2, 0.05]),
                    accepted=np.array([False, True, True, False]), p_new=np.zeros(4), wm_size=np.zeros(4, int),
                    ltm_size=np.zeros(4, int), n_words=np.zeros(4, int), seconds=np.zeros(4))
    truth = LoopTruth.from_pairs((4, 4), [(1, 0), (2, 1), (3, 2)])
    e = res.evaluate(truth)
    # frame 1 accepted right, frame 2 accepted wrong (3 is not a match of 2)
    assert (e["tp"], e["fp"], e["n_accepted"], e["n_loops"]) == (1, 1, 2, 3)
    assert e["precision"] == 0.5 and e["recall"] == pytest.approx(1 / 3)
    s, c, h = res.outcome(truth, frames=[1, 3])
    assert c.tolist() == [True, True] and h.tolist() == [True, True]
    assert res.evaluate(truth, frames=[0])["precision"] != res.evaluate(truth, frames=[0])["precision"]  # NaN


def test_vectorised_prediction_equals_the_dense_transition_matrix():
    tm = TransitionModel()
    rng = np.random.default_rng(5)
    ids = np.sort(rng.choice(300, size=80, replace=False))
    post = rng.random(80)
    post *= 0.6 / post.sum()
    k = len(ids)
    w = np.asarray(tm.prediction[1:])
    T = np.zeros((k + 1, k + 1))
    T[0, 0], T[1:, 0] = 0.9, 0.1 / k
    d = np.abs(ids[:, None] - ids[None, :])
    W = np.where(d < len(w), w[np.minimum(d, len(w) - 1)], 0.0)
    T[1:, 1:] = 0.9 * W / W.sum(0, keepdims=True)
    T[0, 1:] = 0.1
    ref = T @ np.r_[0.4, post]
    pn, prior = tm.predict(0.4, ids, post)
    np.testing.assert_allclose(np.r_[pn, prior], ref, atol=1e-14)


def test_runs_on_loader_frames(tmp_path):
    import cv2

    from dynlcd.datasets.imagefolder import ImageSequence
    from dynlcd.features.grid import GridSurf

    rng = np.random.default_rng(6)
    imgs = [np.uint8(255 * rng.random((40, 48))) for _ in range(5)]
    for i, im in enumerate(imgs + imgs):
        cv2.imwrite(str(tmp_path / f"{i:03d}.png"), im)
    seq = ImageSequence(tmp_path, gray=True)
    res = RtabmapDetector(dim=64, stm_size=1).run(seq, extractor=GridSurf(rows=4, cols=4))
    assert len(res) == 10 and res.hypothesis[-1] == 4


def test_ltm_words_leave_the_vocabulary_search():
    rng = np.random.default_rng(7)
    det = RtabmapDetector(dim=16, stm_size=2, memory_threshold=4)
    det.run(route(rng, n_places=12))
    in_memory = set(det.wm) | set(det.stm)
    active = set(np.concatenate([det.signatures[j].words for j in in_memory]).tolist())
    assert det.vocabulary.n_active == len(active) < len(det.vocabulary)
