"""The Bayes-filter gallery: the replay's evidence, which frames are shown, the page, and the folders it refuses."""

import json

import numpy as np
import pytest

from dynlcd._io import MARKER_NAME, OutputFolderError
from dynlcd.experiments.gallery_bayes import Replay, replay, select_cases
from dynlcd.groundtruth import LoopTruth
from dynlcd.rtabmap import RtabmapDetector
from dynlcd.viz.gallery_bayes import write_bayes_gallery


def _route():
    rng = np.random.default_rng(0)
    places = [rng.normal(size=(30, 8)).astype(np.float32) for _ in range(12)]
    frames = places + [p + 0.02 * rng.normal(size=p.shape).astype(np.float32) for p in places]
    truth = LoopTruth.from_pairs((24, 24), [(12 + i, i) for i in range(12)])
    return frames, truth


def test_replay_keeps_the_detectors_decisions_and_their_evidence():
    frames, truth = _route()
    # 30 descriptors an image: the "paper" preset (RTAB-Map's Kp/MaxFeatures 500 would make them bad signatures)
    rep = replay(RtabmapDetector(8, "paper", stm_size=1), frames, truth)
    ref = RtabmapDetector(8, "paper", stm_size=1).run(frames)
    np.testing.assert_array_equal(rep.hypothesis, ref.hypothesis)
    np.testing.assert_allclose(rep.score, ref.score)
    np.testing.assert_array_equal(rep.accepted, ref.accepted)
    # second lap: the revisit's words are the first visit's, so the hypothesis shares most of them
    k = 20
    assert rep.hypothesis[k] == 8 and rep.true_match[k] == 8 and rep.true_rank[k] == 1
    assert rep.shared[k] == rep.true_shared[k] and rep.shared[k] >= 0.5 * rep.n_words[k]
    assert rep.posterior[k] == pytest.approx(rep.true_posterior[k]) and rep.likelihood[k] > rep.l_new[k] - 1e-9
    # first lap: no true match exists
    assert rep.true_match[5] == -1 and rep.true_rank[5] == -1
    with pytest.raises(ValueError, match="time_budget_ms"):
        replay(RtabmapDetector(8, time_budget_ms=700.0), frames, truth)


def _hand_replay():
    T = 8
    z = np.zeros(T)
    return Replay(hypothesis=np.array([-1, 0, 0, 1, 2, 0, 4, 1]),
                  score=np.array([0.0, 0.5, 0.9, 0.2, 0.05, 0.8, 0.3, 0.01]),
                  accepted=np.array([False, True, True, True, False, True, True, False]),
                  p_new=1 - z, posterior=z, likelihood=z, shared=np.zeros(T, int), true_match=np.zeros(T, int),
                  true_posterior=z, true_likelihood=z, true_shared=np.zeros(T, int),
                  true_rank=np.array([-1, 1, 1, 5, 0, 2, 3, 1]), l_new=z, n_words=np.zeros(T, int),
                  n_searched=np.zeros(T, int))


def test_false_positives_are_accepted_wrong_loops_and_misses_the_worst_unrecovered():
    rep = _hand_replay()
    frames = np.arange(1, 8)
    #                 1     2     3     4      5     6     7
    correct = np.array([True, False, False, False, True, False, True])
    has = np.array([True, True, True, True, True, False, True])
    fp, miss = select_cases(rep, correct, has, frames, n_false=2, n_miss=10)
    # accepted and wrong: 2 (0.9), 6 (0.3), 3 (0.2); the two most confident shown
    assert fp == [2, 6]
    # loops not accepted with a right hypothesis, not shown: 3 (rank 5), 4 (true match not searched: worst),
    # 7 (right but not accepted, rank 1); worst first
    assert miss == [4, 3, 7]
    fp, miss = select_cases(rep, correct, has, frames, n_false=0, n_miss=2)
    assert fp == [] and miss == [4, 3]
    with pytest.raises(ValueError, match="n_false"):
        select_cases(rep, correct, has, frames, n_false=-1, n_miss=0)


def _case(kind, frame, hyp, true):
    return dict(kind=kind, frame=frame, hypothesis=hyp, true_match=true, correct=False, accepted=kind != "miss",
                score=0.4, score_rank=1, n_frames=10, p_new=0.6, posterior=0.2, likelihood=3.0, shared=4,
                true_posterior=0.01, true_likelihood=1.0, true_shared=2, true_rank=3, l_new=1.5, n_words=20,
                n_searched=9, pos=frame)


@pytest.fixture
def tiny():
    imgs = [np.full((6, 8), 20 * i, np.uint8) for i in range(12)]
    summary = dict(data="toy", mode="mapping", frames=10, n_loops=5, accepted=3, tp=1, threshold=0.11, r100=0.0,
                   n_false_total=2, n_miss_total=4)
    return [_case("false positive", 10, 2, 5), _case("miss", 11, 3, -1)], summary, imgs


def test_page_pngs_and_marker(tiny, tmp_path):
    cases, summary, imgs = tiny
    page = write_bayes_gallery(tmp_path / "g", cases, summary, imgs, dpi=30)
    names = sorted(p.name for p in page.parent.iterdir())
    assert names == [MARKER_NAME, "fp_00_f10.png", "gallery.json", "index.html", "miss_00_f11.png"]
    text = page.read_text()
    assert "shared visual words" in text and "4 / 2 (20)" in text and "3 of 9 searched" in text
    man = json.loads((page.parent / "gallery.json").read_text())
    assert man["cases"][1]["section"] == "Worst misses"
    # without images (toy route) the page still has the numbers
    page = write_bayes_gallery(tmp_path / "g", cases, summary, None, dpi=30)
    assert "posterior: hypothesis / true match / new place" in page.read_text()


def test_refuses_a_folder_it_did_not_create(tiny, tmp_path):
    cases, summary, imgs = tiny
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "keep.png").write_bytes(b"mine")
    with pytest.raises(OutputFolderError, match="did not write"):
        write_bayes_gallery(tmp_path / "x", cases, summary, imgs, dpi=30)
    assert (tmp_path / "x" / "keep.png").read_bytes() == b"mine"


def test_main_on_the_toy_route_matches_the_detectors_own_counts(tmp_path):
    from dynlcd.experiments import bayes_memory, gallery_bayes

    out = gallery_bayes.main("smoke", page="memory", experiment="smoke", data_root=str(tmp_path),
                             cache_dir=tmp_path / "cache", out_dir=tmp_path / "g")
    descs, truth, data = bayes_memory.load_sequence(bayes_memory.Conf(data_root=str(tmp_path)))
    assert data.startswith("toy route")
    e = RtabmapDetector(64, bayes_memory.Conf().detector).run(descs).evaluate(truth)
    sm = out["summary"]
    assert (sm["tp"], sm["accepted"], sm["n_loops"]) == (e["tp"], e["n_accepted"], e["n_loops"])
    assert len([c for c in out["cases"] if c["kind"] == "false positive"]) == min(4, sm["n_false_total"])
    assert out["page"].is_file()
    # the cached cases come back the same (NaN stored as None on both paths)
    again = gallery_bayes.main("smoke", page="memory", experiment="smoke", data_root=str(tmp_path),
                               cache_dir=tmp_path / "cache", write=False)
    assert again["cases"] == out["cases"] and again["page"] is None
    with pytest.raises(ValueError, match="page"):
        gallery_bayes.main("smoke", page="nope")
