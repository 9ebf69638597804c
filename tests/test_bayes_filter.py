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


def test_likelihood_rtabmap_by_hand():
    # RTAB-Map's adjustLikelihood: zeros ignored, (n - 1) std, (s - (sigma - eps)) / mu above mu + sigma
    s = np.array([0.0, 0.0, 1.0, 2.0, 6.0])
    mu, sigma = 3.0, np.sqrt(7.0)
    l_new, lik = likelihood(s)
    np.testing.assert_allclose(lik, [1, 1, 1, 1, (6 - sigma + 1e-4) / mu])
    np.testing.assert_allclose(l_new, mu / sigma + 1)
    # nothing stands out (all equal, or all zero): the new place gets 2
    l_new, lik = likelihood(np.full(5, 0.3))
    assert l_new == 2.0 and np.all(lik == 1.0)
    assert likelihood(np.zeros(4)) == (2.0, pytest.approx(np.ones(4)))
    assert likelihood(np.zeros(0))[0] == 2.0
    with pytest.raises(ValueError, match="scores"):
        likelihood(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="method"):
        likelihood(s, "nope")


def test_likelihood_zscore_departure_by_hand():
    s = np.array([0.0, 0.0, 0.0, 3.0])
    mu, sigma = 0.75, np.sqrt(((s - 0.75) ** 2).mean())
    l_new, lik = likelihood(s, "zscore")
    np.testing.assert_allclose(l_new, mu / sigma + 1)
    np.testing.assert_allclose(lik, [1, 1, 1, (3 - mu) / sigma + 1])
    l_new, lik = likelihood(np.full(5, 0.3), "zscore")
    assert l_new == 1.0 and np.all(lik == 1.0)


def test_transition_rtabmap_by_hand():
    tm = TransitionModel()
    w = np.asarray(RTABMAP_PREDICTION[1:])
    ids = np.arange(100, 141)
    pn, prior = tm.predict(1.0, ids, np.zeros(41))
    assert pn == pytest.approx(0.9)
    np.testing.assert_allclose(prior, 0.1 / 41)
    post = np.zeros(41)
    post[20] = 1.0  # a loop on id 120, all 16 neighbours on both sides in WM
    pn, prior = tm.predict(0.0, ids, post)
    assert pn == pytest.approx(0.1)
    raw = w[0] + 2 * w[1:].sum()  # more than 0.9: the column is scaled to 0.9
    np.testing.assert_allclose(prior[20], 0.9 * w[0] / raw)
    np.testing.assert_allclose(prior[[19, 21]], 0.9 * w[1] / raw)
    assert pn + prior.sum() == pytest.approx(1.0)
    # a missing neighbour (109 in LTM) stops the walk; the missing mass goes to 110 itself
    ids2 = np.array([108, 110, 111])
    pn, prior = tm.predict(0.0, ids2, np.array([0.0, 1.0, 0.0]))
    target = sum(RTABMAP_PREDICTION) - 0.1
    np.testing.assert_allclose(prior, [0.0, target - w[1], w[1]])
    # a neighbour in STM is walked through but gets nothing
    pn, prior = tm.predict(0.0, np.array([110]), np.array([1.0]), memory=np.array([110, 111, 112]))
    np.testing.assert_allclose(prior, [0.9], atol=1e-6)
    # a loop link puts 130 at 110's own margin (RTAB-Map walks loop links without adding to the margin)
    ids3 = np.array([110, 111, 130])
    pn, prior = tm.predict(0.0, ids3, np.array([1.0, 0.0, 0.0]), links={110: {130}, 130: {110}})
    np.testing.assert_allclose(prior, 0.9 * np.array([w[0], w[1], w[0]]) / (2 * w[0] + w[1]))  # > 0.9: scaled
    # ... and 130's neighbours at margin 1, through the link
    ids4 = np.array([110, 129, 130, 131])
    pn, prior = tm.predict(0.0, ids4, np.array([1.0, 0.0, 0.0, 0.0]), links={110: {130}, 130: {110}})
    np.testing.assert_allclose(prior, 0.9 * np.array([w[0], w[1], w[0], w[1]]) / (2 * w[0] + 2 * w[1]))
    with pytest.raises(ValueError, match="method"):
        TransitionModel(method="nope")


def test_transition_proportional_departure_by_hand():
    tm = TransitionModel(method="proportional")
    ids = np.arange(100, 121)
    post = np.zeros(21)
    post[10] = 1.0
    pn, prior = tm.predict(0.0, ids, post)
    w = np.asarray(RTABMAP_PREDICTION[1:])
    norm = w[0] + 2 * w[1:11].sum()
    np.testing.assert_allclose(prior[10], 0.9 * w[0] / norm)
    ids2 = np.array([108, 110, 111])
    pn, prior = tm.predict(0.0, ids2, np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(prior, 0.9 * np.array([w[2], w[0], w[1]]) / (w[0] + w[1] + w[2]))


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
    s = np.full(20, 0.1)  # RTAB-Map's likelihood ignores zeros: a lone non-zero score stands out from nothing
    s[7] = 1.0
    history = []
    for _ in range(12):
        p_new, post = bf.update(ids, s)
        history.append(post[7])
    # the first posterior is uniform (RTAB-Map); evidence for 7 builds up over the
    # first steps, towards a plateau where the transition keeps spreading it to 6 and 8
    assert np.all(np.diff(history[:6]) > 0) and history[-1] > 0.25 and history[0] < 0.2
    assert abs(history[-1] - history[-2]) < 1e-3
    assert post[6] == pytest.approx(post[8], rel=0.01) and post[6] < post[7]
    assert np.argmax(post) == 7
    # id 7 leaves WM: its mass is dropped, the rest renormalised
    keep = ids[ids != 7]
    p_new, post = bf.update(keep, np.zeros(19))
    assert p_new + post.sum() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="sorted"):
        bf.update(np.array([3, 1]), np.zeros(2))


# A short Bayes/PredictionLC for the memory tests: with memory management on, RTAB-Map immunises the
# highest hypothesis' time neighbours up to len(PredictionLC) - 2 margins (16 by default, more than these
# toy routes hold); with this one, +-1.
SHORT = (0.1, 0.36, 0.30)


def route(rng, n_places=12, n_desc=40, dim=16, noise=0.02):
    places = [rng.normal(size=(n_desc, dim)).astype(np.float32) for _ in range(n_places)]
    return [p + noise * rng.normal(size=p.shape).astype(np.float32) for p in places]


def test_detector_finds_the_revisit_and_respects_stm():
    rng = np.random.default_rng(0)
    places = route(rng)
    first = places
    second = [p + 0.02 * rng.normal(size=p.shape).astype(np.float32) for p in places]
    det = RtabmapDetector(dim=16, config="paper", stm_size=3)
    res = det.run(first + second)
    n = len(places)
    # first lap: no loop accepted (nothing seen twice) once the filter has warmed up: RTAB-Map's
    # first posterior is uniform, so 1 - p(new) needs a few frames to fall below LoopThr
    assert not res.accepted[6:n].any()
    assert np.all(res.score[8:n] < 0.11)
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
    det = RtabmapDetector(dim=16, config="paper", stm_size=2, memory_threshold=6, max_retrieved=2,
                          prediction=SHORT)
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
    det = RtabmapDetector(dim=16, config="paper", stm_size=1, time_budget_ms=1e-6, prediction=SHORT)
    res = det.run(route(rng, n_places=8))
    assert res.ltm_size[-1] > 0
    # RTAB-Map's default Rtabmap/TimeThr is 0 (no budget); 700 ms (Labbe & Michaud 2013) is never reached here
    assert RtabmapDetector(dim=16).config.time_budget_ms is None
    det2 = RtabmapDetector(dim=16, config="paper", stm_size=1, time_budget_ms=700.0)
    assert det2.run(route(np.random.default_rng(2), n_places=8)).ltm_size[-1] == 0


def test_detector_runs_on_images_through_an_extractor():
    from dynlcd.features.grid import GridSurf

    rng = np.random.default_rng(3)
    imgs = [rng.random((48, 64)).astype(np.float32) for _ in range(6)]
    g = GridSurf(rows=4, cols=4)
    res = RtabmapDetector(dim=g.dim, config="paper", stm_size=1).run(imgs + imgs, extractor=g)
    assert res.hypothesis.shape == (12,)
    assert res.hypothesis[6:].tolist() == list(range(6))
    # a small WM gives weak evidence (the likelihood is relative to mean and std),
    # so the posterior of the right place grows over the second lap until accepted
    assert res.score[-1] > res.score[6]
    # (the first lap is the filter's warm-up: RTAB-Map's uniform first posterior)
    assert res.accepted[6:].all() and res.score[5] < 0.11 < res.score[-1]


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
    det = RtabmapDetector(dim=16, config="paper", stm_size=2)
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


def test_vectorised_prediction_equals_the_transition_matrix():
    rng = np.random.default_rng(5)
    ids = np.sort(rng.choice(300, size=80, replace=False))
    memory = np.union1d(ids, rng.choice(300, size=40, replace=False))  # some STM-like walkable ids
    post = rng.random(80)
    post *= 0.6 / post.sum()
    links = {int(ids[3]): {int(ids[60])}, int(ids[60]): {int(ids[3]), int(ids[70])}, int(ids[70]): {int(ids[60])}}
    for method in ("rtabmap", "proportional"):
        tm = TransitionModel(method=method)
        for kw in ({}, {"memory": memory}, {"memory": memory, "links": links}):
            if method == "proportional" and kw:
                continue
            T = tm.matrix(ids, **kw)
            np.testing.assert_allclose(T.sum(0), 1.0, atol=1e-6)
            ref = T @ np.r_[0.4, post]
            pn, prior = tm.predict(0.4, ids, post, **kw)
            np.testing.assert_allclose(np.r_[pn, prior], ref, atol=1e-12)


def test_acceptance_rtabmap_sums_the_loop_hypotheses():
    rng = np.random.default_rng(8)
    places = route(rng, n_places=10)
    second = [p + 0.02 * rng.normal(size=p.shape).astype(np.float32) for p in places]
    a = RtabmapDetector(dim=16, config="paper", stm_size=2).run(places + second)
    b = RtabmapDetector(dim=16, config="paper", stm_size=2, acceptance="max").run(places + second)
    np.testing.assert_allclose(a.score, np.where(a.wm_size > 0, 1 - a.p_new, 0.0))
    assert np.all(a.p_best <= a.score + 1e-12)
    np.testing.assert_allclose(b.score, b.p_best)
    assert RtabmapConfig().departures() == []
    assert RtabmapConfig(acceptance="max", likelihood="zscore").departures() == ["likelihood='zscore'", "acceptance='max'"]


def test_runs_on_loader_frames(tmp_path):
    import cv2

    from dynlcd.datasets.imagefolder import ImageSequence
    from dynlcd.features.grid import GridSurf

    rng = np.random.default_rng(6)
    imgs = [np.uint8(255 * rng.random((40, 48))) for _ in range(5)]
    for i, im in enumerate(imgs + imgs):
        cv2.imwrite(str(tmp_path / f"{i:03d}.png"), im)
    seq = ImageSequence(tmp_path, gray=True)
    res = RtabmapDetector(dim=64, config="paper", stm_size=1).run(seq, extractor=GridSurf(rows=4, cols=4))
    assert len(res) == 10 and res.hypothesis[-1] == 4


def test_ltm_words_leave_the_vocabulary_search():
    rng = np.random.default_rng(7)
    det = RtabmapDetector(dim=16, config="paper", stm_size=2, memory_threshold=4, prediction=SHORT)
    det.run(route(rng, n_places=12))
    in_memory = set(det.wm) | set(det.stm)
    active = set(np.concatenate([det.signatures[j].words for j in in_memory]).tolist())
    assert det.vocabulary.n_active == len(active) < len(det.vocabulary)


def test_old_names_are_re_exported_from_bayes_filter():
    import dynlcd.bayes_filter as bf
    import dynlcd.rtabmap as rm
    import dynlcd.rtabmap_eval as ev

    for name, mod in (("RtabmapDetector", rm), ("RtabmapConfig", rm), ("ACCEPTANCES", rm), ("LcdResult", ev),
                      ("traversals_truth", ev)):
        assert getattr(bf, name) is getattr(mod, name)
    with pytest.raises(AttributeError, match="nope"):
        bf.nope  # noqa: B018


def test_defaults_are_rtabmaps_parameters_h():
    # introlab/rtabmap corelib/include/rtabmap/core/Parameters.h (2026), each parameter's default
    parameters_h = {"Kp/NndrRatio": 0.8, "Kp/TfIdfLikelihoodUsed": True, "Kp/MaxFeatures": 500, "Kp/BadSignRatio": 0.5,
                    "Mem/STMSize": 10, "Mem/RehearsalSimilarity": 0.6, "Rtabmap/LoopThr": 0.11, "Rtabmap/TimeThr": 0.0,
                    "Rtabmap/MemoryThr": 0, "Rtabmap/MaxRetrieved": 2, "Bayes/VirtualPlacePriorThr": 0.9,
                    "Bayes/PredictionLC": "0.1 0.36 0.3 0.16 0.062 0.0151 0.00255 0.000324 2.5e-05 1.3e-06 4.8e-08 "
                                          "1.2e-09 1.9e-11 2.2e-13 1.7e-15 8.5e-18 2.9e-20 6.9e-23",
                    "Bayes/FullPredictionUpdate": False}
    assert RtabmapConfig().parameters() == parameters_h
    c = RtabmapConfig.from_parameters({"Rtabmap/LoopThr": "0.15", "Kp/TfIdfLikelihoodUsed": "false", "Rtabmap/TimeThr": "700",
                                       "Bayes/PredictionLC": "0.1 0.36 0.30", "Bayes/FullPredictionUpdate": "true"})
    assert (c.loop_threshold, c.similarity, c.time_budget_ms, c.prediction, c.full_prediction_update) == \
        (0.15, "pairs", 700.0, (0.1, 0.36, 0.3), True)
    assert RtabmapConfig.from_parameters(RtabmapConfig().parameters()) == RtabmapConfig()
    with pytest.raises(ValueError, match="Kp/Nope"):
        RtabmapConfig.from_parameters({"Kp/Nope": 1})
    with pytest.raises(ValueError, match="true or false"):
        RtabmapConfig.from_parameters({"Bayes/FullPredictionUpdate": "maybe"})


def test_likelihood_rules_differ_where_nothing_stands_out():
    # the example of the detector page: non-zero scores 1 and 3, mu = 2, sigma = sqrt(2); nothing is above
    # mu + sigma = 3.41, yet the largest score is not zero: RTAB-Map gives the new place mu / sigma + 1
    s = np.array([0.0, 1.0, 3.0])
    l_new, lik = likelihood(s)
    assert l_new == pytest.approx(2 / np.sqrt(2) + 1) and np.all(lik == 1.0)
    l_new_former, lik_former = likelihood(s, "standout")
    assert l_new_former == 2.0 and np.all(lik_former == 1.0)
    # where a location stands out they agree
    s5 = np.array([0.0, 0.0, 1.0, 2.0, 6.0])
    assert likelihood(s5)[0] == pytest.approx(likelihood(s5, "standout")[0])


def test_bad_signatures_get_no_words_and_no_search():
    rng = np.random.default_rng(11)
    places = route(rng, n_desc=40)
    # RTAB-Map's defaults: 40 descriptors < int(0.5 * 500): every image is a bad signature
    det = RtabmapDetector(dim=16)
    res = det.run(places + places)
    assert res.bad.all() and np.all(res.hypothesis == -1) and not res.accepted.any()
    assert len(det.vocabulary) == 0 and len(det.signatures) == 24 and det.is_bad(249) and not det.is_bad(250)
    # Kp/MaxFeatures = 0: against half the mean words per location in memory (40 here)
    det = RtabmapDetector(dim=16, config="paper")
    assert not det.is_bad(1)  # empty memory: mean 0
    det.run(places[:3])
    assert det.is_bad(19) and not det.is_bad(20)
    res = det.run([places[3][:10]])
    assert res.bad.tolist() == [True] and res.hypothesis.tolist() == [-1]
    # Kp/MaxFeatures caps an image at its strongest descriptors
    det = RtabmapDetector(dim=16, max_features=30, bad_sign_ratio=0.0)
    d = places[0]
    det.process(d, scores=np.arange(40.0))
    assert det.signatures[0].size == 30
    kept = {tuple(x) for x in d[10:].tolist()}
    assert all(tuple(w) in kept for w in det.vocabulary.words.tolist())


def test_rehearsal_merges_consecutive_similar_frames():
    rng = np.random.default_rng(12)
    places = route(rng, n_places=8)
    frames = [p for p in places for _ in range(2)]  # every place seen twice in a row
    det = RtabmapDetector(dim=16, config="paper", stm_size=2)
    res = det.run(frames + frames)
    # the second frame of each pair merges into the first: one location per place, weight 1
    assert res.merged[1:16:2].all() and not res.merged[0:16:2].any()
    assert res.location[:16].tolist() == [2 * (i // 2) for i in range(16)]
    assert len(det.signatures) < len(frames) + 8 and det.weights[0] >= 1
    np.testing.assert_array_equal(res.map_location, det.frame_locations)
    # the former rule keeps both locations and passes the weight on
    d2 = RtabmapDetector(dim=16, config="paper", stm_size=2, rehearsal="weight")
    r2 = d2.run(frames)
    assert not r2.merged.any() and len(d2.signatures) == 16 and d2.weights[1] == 1
    # a hypothesis is right when any frame of its location is a true match
    from dynlcd.groundtruth import LoopTruth

    truth = LoopTruth.from_pairs((32, 32), [(16 + i, i) for i in range(16)])
    s, c, h = res.outcome(truth, frames=np.arange(20, 32))
    hits = res.accepted[20:32] & (res.hypothesis[20:32] == 2 * ((np.arange(20, 32) - 16) // 2))
    assert np.all(c[hits])
    with pytest.raises(ValueError, match="rehearsal"):
        RtabmapConfig(rehearsal="nope")


def test_tfidf_counts_every_signature_in_memory():
    from dynlcd.bow import similarity

    rng = np.random.default_rng(13)
    det = RtabmapDetector(dim=16, config="paper", stm_size=3)
    for p in route(rng, n_places=9):
        row = det.process(p)
    last = det.last
    sigs = det.signatures
    pop = [sigs[j] for j in sorted(det.wm + det.stm)]  # WM, STM and the current location
    assert det.stm[-1] == len(sigs) - 1 and row["id"] == 8
    ref = similarity(sigs[-1], [sigs[j] for j in det.wm], "tfidf", population=pop)
    np.testing.assert_allclose(last["scores"], ref, atol=1e-12)
    assert not np.allclose(ref, similarity(sigs[-1], [sigs[j] for j in det.wm], "tfidf"))


def test_retrieval_around_the_highest_hypothesis_on_every_frame():
    rng = np.random.default_rng(14)
    places = route(rng, n_places=14)
    det = RtabmapDetector(dim=16, config="paper", stm_size=1, memory_threshold=5, prediction=SHORT)
    det.run(places)
    assert det.ltm and len(det.wm) <= 5
    # the order: time neighbours first, nearest first (within a margin the newest), STM left out
    p = next(j for j in det.wm if j - 1 in det.ltm or j + 1 in det.ltm)
    order, immune = det._neighbourhood(p)
    assert order[0] == p and set(order[1:3]) <= {p - 1, p + 1} and p in immune
    assert not set(order) & set(det.stm)
    # revisit p: whether or not the loop is accepted, the hypothesis' neighbours come back from LTM
    row = det.process(places[p] + 0.001)
    assert row["hypothesis"] == p
    assert (p - 1 not in det.ltm) and (p + 1 not in det.ltm)
    all_ids = set(det.stm) | set(det.wm) | det.ltm
    assert all_ids == set(range(len(det.signatures))) and not (set(det.wm) & det.ltm)


def test_incremental_prediction_equals_the_full_one():
    from dynlcd.bayes_filter import IncrementalPrediction

    rng = np.random.default_rng(15)
    tm = TransitionModel()
    inc = IncrementalPrediction(tm)
    wm, stm, ltm, links = [], [], set(), {}
    worst, recomputed = 0.0, []
    for step in range(250):
        stm.append(step)
        if len(stm) > 5:
            wm.append(stm.pop(0))
        if rng.random() < 0.1 and len(wm) > 10:  # to LTM and back
            j = int(rng.choice(wm))
            wm.remove(j)
            ltm.add(j)
        if rng.random() < 0.1 and ltm:
            j = int(rng.choice(sorted(ltm)))
            ltm.discard(j)
            wm = sorted(wm + [j])
        if step > 120 and len(wm) > 20:  # a revisit: loop links along the route
            a, b = stm[-1], step - 120
            if b in wm:
                links.setdefault(a, set()).add(b)
                links.setdefault(b, set()).add(a)
        if not wm:
            continue
        ids, mem = np.array(sorted(wm)), np.array(sorted(wm + stm))
        post = rng.random(len(ids))
        post *= 0.7 / post.sum()
        a = tm.predict(0.3, ids, post, memory=mem, links=links)
        b = inc.predict(0.3, ids, post, memory=mem, links=links)
        worst = max(worst, abs(a[0] - b[0]), float(np.abs(a[1] - b[1]).max()))
        recomputed.append(inc.recomputed)
    assert worst < 1e-12
    assert np.median(recomputed) < 0.3 * len(wm)  # only the columns a change reaches
    # the detector gives the same run either way
    places = route(np.random.default_rng(16), n_places=10)
    second = [p + 0.02 * rng.normal(size=p.shape).astype(np.float32) for p in places]
    r1 = RtabmapDetector(dim=16, config="paper", stm_size=2).run(places + second + places)
    r2 = RtabmapDetector(dim=16, config="paper", stm_size=2, full_prediction_update=True).run(places + second + places)
    np.testing.assert_allclose(r1.p_new, r2.p_new, atol=1e-12)
    np.testing.assert_array_equal(r1.hypothesis, r2.hypothesis)
    with pytest.raises(ValueError, match="incremental"):
        IncrementalPrediction(TransitionModel(method="proportional"))
