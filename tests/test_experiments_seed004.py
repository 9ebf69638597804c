"""Seed 004 experiments (partition_surface, place_cv, table1): protocol pieces by hand, the verdict rules, a tiny run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dynlcd.experiments import partition_surface, place_cv, table1
from dynlcd.experiments._base import Table


def test_wilson_by_hand():
    lo, hi = table1.wilson(17, 18)
    assert lo == pytest.approx(0.7421, abs=1e-3) and hi == pytest.approx(0.9901, abs=1e-3)
    assert table1.wilson(0, 5)[0] == 0.0 and table1.wilson(0, 0) == (0.0, 1.0)  # no accepted loop: vacuous
    assert place_cv.wilson_lower(17, 18) == pytest.approx(lo, abs=1e-8)  # scipy's Wilson interval


def test_precision_at_recall():
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    correct = np.array([True, False, True, True])
    has = np.ones(4, bool)
    assert table1.precision_at_recall(scores, correct, has, 0.25) == 1.0
    assert table1.precision_at_recall(scores, correct, has, 0.5) == pytest.approx(3 / 4)  # interpolated
    assert np.isnan(table1.precision_at_recall(scores, correct, has, float("nan")))


def _m(tp, n, ap, desc=16.0):
    return dict(tp=tp, accepted=n, average_precision=ap, recall_at_full_precision=0.0, descriptors=desc)


def test_choose_needs_enough_true_loops_and_precision_above_chance_then_ranks_by_ap():
    cand = [_m(5, 10, 0.2), _m(2, 2, 0.9), _m(4, 5, 0.5)]
    assert place_cv.choose(cand, 0.05) == 2  # 8x8 w2 (4/5) beats 4x4 (5/10) on AP; 2/2 has too few loops
    assert place_cv.choose(cand, 0.05, min_true_loops=5) == 0
    assert place_cv.choose([_m(0, 1, 0.1)], 0.05) is None
    # the bar on precision: 3 right of 81 accepted at a chance of 1.6 % (Wilson lower bound 1.27 %) does not pass,
    # 13 of 32 does
    assert not place_cv.qualifies(_m(3, 81, 0.1), 0.016) and place_cv.qualifies(_m(13, 32, 0.1), 0.016)
    assert place_cv.choose([_m(3, 81, 0.9), _m(13, 32, 0.2)], 0.016) == 1


def test_grid_configs_cover_grid_times_window():
    c = partition_surface.Conf(counts=(4, 8), cells=(20,), coverages=(1.0, 2.0))
    g = partition_surface.grid_configs(c)
    assert len(g) == 6 and {x.coverage for x in g} == {1.0, 2.0} and g[-1].cell == (20, 20)
    assert partition_surface.Conf().cells == ()  # "20 x 20" read as the paper reads it: a grid


def test_place_folds_are_contiguous_and_disjoint_in_place():
    # a route seen twice: frame i and frame 100 + i are the same place; each frame touches 3 places
    places = [frozenset({(i % 100) - 1, i % 100, (i % 100) + 1}) for i in range(200)]
    order = np.array([i % 100 for i in range(200)])
    fold = place_cv.place_folds(places, 4, order)
    assert place_cv.disjoint(places, fold)
    assert set(fold.tolist()) == {-1, 0, 1, 2, 3} and 0.85 < np.mean(fold >= 0) < 1.0
    assert np.all(fold[:100] == fold[100:])  # both visits of a place in the same fold
    # without the route order the two visits fall in different folds, and nearly every frame is at a seam
    plain = place_cv.place_folds(places, 4)
    assert place_cv.disjoint(places, plain) and np.mean(plain >= 0) < 0.5
    assert not place_cv.disjoint(places, np.arange(200) % 4)
    with pytest.raises(ValueError, match="n_folds"):
        place_cv.place_folds(places, 1)


def _row(setting, accepted, correct, has, scores=None, bad=None, desc=16.0):
    n = len(accepted)
    return dict(setting=setting, descriptors=desc, accepted=np.asarray(accepted, bool), correct=np.asarray(correct, bool),
                has_loop=np.asarray(has, bool), scores=np.asarray(scores if scores is not None else np.linspace(1, 0, n)),
                bad=np.zeros(n, bool) if bad is None else np.asarray(bad, bool))


def test_cross_validate_chooses_on_the_other_folds_and_pools_the_test():
    n = 40
    fold = np.repeat([0, 1], 20)
    has = np.ones(n, bool)
    good = _row("good", np.ones(n), np.ones(n), has, scores=np.ones(n))
    bad = _row("bad", np.ones(n), np.zeros(n), has, scores=np.ones(n))
    ch, test = place_cv.cross_validate([bad, good], fold, np.full(n, 0.05), min_true_loops=3)
    assert ch.column("setting") == ["good", "good"] and all(ch.column("chosen"))
    assert test["frames"].tolist() == list(range(20)) + list(range(20, 40))
    assert test["accepted"].all() and test["correct"].all() and (test["setting"] == 1).all()
    # nothing passes: the fallback is scored, marked not chosen
    ch, test = place_cv.cross_validate([bad], fold, np.full(n, 0.05), fallback=0)
    assert ch.column("chosen") == [False, False] and ch.column("setting") == ["bad", "bad"] and len(test["frames"]) == n
    assert np.isnan(place_cv.spearman([1, 2], [2, 1])) and place_cv.spearman([1, 2, 3], [1, 2, 3]) == pytest.approx(1)


def test_paired_difference_on_the_same_frames():
    n = 200
    rng = np.random.default_rng(0)
    acc = rng.random(n) < 0.5
    a = dict(accepted=acc, correct=rng.random(n) < 0.8, has_loop=np.ones(n, bool), scores=rng.random(n))
    d, lo, hi = place_cv.paired_difference(a, a, n_boot=200)
    assert d == 0 and lo == 0 and hi == 0
    worse = dict(a, correct=np.zeros(n, bool))
    d, lo, hi = place_cv.paired_difference(a, worse, n_boot=200)
    assert d > 0 and lo > 0 and lo <= d <= hi
    none = dict(a, accepted=np.zeros(n, bool))
    assert np.isnan(place_cv.paired_difference(a, none, n_boot=50)[0])
    with pytest.raises(ValueError, match="measure"):
        place_cv.paired_difference(a, a, "f1")


# -- the verdict rules of Table I, one test each -----------------------------------------------------------------

def _result(*, fixed=(6, 20), salient=(6, 20), cmp=(0.1, 0.05, 0.2), chosen=("20x20", "20x20", "8x8"), rules=("rtabmap", "paper")):
    def trow(rules_, method, tp, n):
        lo, hi = table1.wilson(tp, n)
        return dict(rules=rules_, dataset="real corridor", method=method, setting="x", main_setting="x", chosen_folds=3,
                    folds=3, precision=tp / n if n else float("nan"), tp=tp, accepted=n, wilson_lo=lo, wilson_hi=hi,
                    average_precision=0.1, recall_at_full_precision=0.0, n_frames=80, n_loops=80, n_bad=0,
                    descriptors=64.0, spearman_median=0.5, paper=table1.PAPER[("Lip6 Indoor", method)])
    table = [trow(r, m, *(fixed if m == "fixed" else salient)) for r in rules for m in ("salient", "fixed")]
    d, lo, hi = cmp
    comparison = [dict(rules=r, dataset="real corridor", precision_diff=d, precision_lo=lo, precision_hi=hi,
                       average_precision_diff=0.0, average_precision_lo=-0.1, average_precision_hi=0.1) for r in rules]
    for c in comparison:
        c["verdict"] = table1._order_verdict(c)
    choices = [dict(rules=r, dataset="real corridor", method="fixed", fold=k, setting=s, chosen=s is not None,
                    spearman=0.3) for r in rules for k, s in enumerate(chosen)]
    data = Table([dict(dataset="real corridor", describe="corridor", frames=111, dropped=24, folds=3, chance=0.04,
                       disjoint=True)])
    return table1.Result(Table(table), Table(choices), Table(comparison), {}, data, table1.Conf(n_folds=3))


def _status(result, item):
    return next(v for v in table1.verdicts(result) if v["item"].startswith(item))


def test_verdict_a_cell_is_reproduced_when_the_paper_lies_in_our_interval():
    assert _status(_result(salient=(6, 20)), "Table I, L6I, salient")["status"] == "reproduced"  # 23.47 in [14, 52] %
    v = _status(_result(salient=(18, 20)), "Table I, L6I, salient")
    assert v["status"] == "differs" and "other data" in v["why"]
    assert _status(_result(fixed=(0, 0)), "Table I, L6I, fixed")["status"] == "differs"


def test_verdict_fixed_ahead_only_when_the_interval_of_the_difference_excludes_zero():
    assert _status(_result(cmp=(0.1, 0.05, 0.2)), "Table I, L6I: fixed")["status"] == "reproduced"
    assert _status(_result(cmp=(-0.1, -0.2, -0.05)), "Table I, L6I: fixed")["status"] == "differs"
    v = _status(_result(cmp=(0.08, -0.1, 0.3)), "Table I, L6I: fixed")
    assert v["status"] == "inconclusive" and "spans 0" in v["why"]
    assert _status(_result(cmp=(float("nan"),) * 3), "Table I, L6I: fixed")["status"] == "inconclusive"


def test_verdict_the_heuristic_reproduces_20x20_only_when_most_folds_choose_it():
    assert _status(_result(chosen=("20x20", "20x20, window 2x", "8x8")), "Sec. 4")["status"] == "reproduced"
    v = _status(_result(chosen=("8x8", "8x8", "20x20")), "Sec. 4")
    assert v["status"] == "differs" and "8x8" in v["why"] and "Spearman" in v["why"]
    assert _status(_result(chosen=(None, None, None)), "Sec. 4")["status"] == "inconclusive"


def test_verdict_new_college_and_city_centre_are_not_reproducible_here():
    vs = [v for v in table1.verdicts(_result()) if v["item"].startswith(("Table I, NC", "Table I, CiC"))]
    assert len(vs) == 4 and {v["status"] for v in vs} == {"not reproducible here"}
    from dynlcd import scorecard

    for v in table1.verdicts(_result()):  # every verdict is a valid claim
        scorecard.Claim(v["paper"], v["item"], str(v["paper_value"]), str(v["ours"]), v["data"], v["settings"],
                        v["status"], v["why"])
    assert "Result" in table1.result_box(_result())


def _tiny_folder(tmp_path):
    import cv2

    rng = np.random.default_rng(0)
    seq = tmp_path / "sequences" / "00" / "image_0"
    seq.mkdir(parents=True)
    places = [np.uint8(255 * cv2.GaussianBlur(rng.random((60, 80)), (0, 0), 1.5)) for _ in range(12)]
    frames = places + places  # the route twice
    poses = np.tile(np.eye(4), (24, 1, 1))
    poses[:, 0, 3] = np.r_[np.arange(12), np.arange(12)] * 10.0
    for i, im in enumerate(frames):
        cv2.imwrite(str(seq / f"{i:06d}.png"), im)
    (tmp_path / "poses").mkdir()
    np.savetxt(tmp_path / "poses" / "00.txt", poses[:, :3, :].reshape(24, 12))
    (tmp_path / "sequences" / "00" / "times.txt").write_text("".join(f"{i:.1f}\n" for i in range(24)))
    (tmp_path / "empty").mkdir()  # a data root without the corridor: real rows skipped
    return partition_surface.Conf(data_root=str(tmp_path / "empty"), counts=(4,), coverages=(1.0, 2.0),
                                  surf_thresholds=(100.0,), synthetic=str(tmp_path), synth_scale=1.0,
                                  synth_radius=1.0, synth_min_gap=5, detector="paper")


def test_surface_and_table_on_a_tiny_synthetic_folder(tmp_path, request):
    conf = _tiny_folder(tmp_path)
    rows = partition_surface.main(conf, cache_dir=tmp_path / "cache")
    assert {r["setting"] for r in rows} == {"SURF 100", "4x4", "4x4, window 2x"}
    assert all(r["has_loop"].sum() > 0 and len(r["scores"]) == 24 for r in rows)
    again = partition_surface.main(conf, cache_dir=tmp_path / "cache")  # from the cache: same numbers
    assert [r["accepted"].tolist() for r in again] == [r["accepted"].tolist() for r in rows]
    # the surface's points as Dask tasks (no cache): the serial rows, in the serial order
    pytest.importorskip("distributed")
    dask = partition_surface.main(conf, client=request.getfixturevalue("dask_threads"), use_cache=False)
    assert json.dumps(dask, default=str) == json.dumps(rows, default=str)
    res = table1.main(table1.Conf(surface=conf, rules=("rtabmap", "paper"), n_folds=2, min_true_loops=1, n_boot=50),
                      cache_dir=tmp_path / "cache")
    assert {r["method"] for r in res.table} <= {"salient", "fixed"} and {r["rules"] for r in res.table} == {"rtabmap", "paper"}
    for r in res.table:
        assert r["tp"] <= r["accepted"] and (r["accepted"] == 0 or r["wilson_lo"] <= r["precision"] <= r["wilson_hi"])
    assert all(r["disjoint"] for r in res.data)
    # RTAB-Map's defaults: 16 or ~100 descriptors an image, all bad signatures (fewer than 250), nothing accepted
    assert all(r["n_bad"] == r["n_frames"] and r["accepted"] == 0 for r in res.table if r["rules"] == "rtabmap")
    assert len(table1.bad_signatures(res)) == 2 * len(rows)
    with pytest.raises(ValueError, match="synthetic"):
        partition_surface.main(partition_surface.Conf(synthetic=str(tmp_path / "nope"), data_root=str(tmp_path / "empty")),
                               use_cache=False)
    with pytest.raises(ValueError, match="rules"):
        table1.main(table1.Conf(surface=conf, rules=("nope",)))
    with pytest.raises(ValueError, match="detector"):
        partition_surface.main(conf, detector="nope", use_cache=False)


# -- the verdict rules of the SURF page and of the detector page -------------------------------------------------

def _surf_result(det=324.0, sigma27=3.7, ours45=0.6, up45=0.2, ours=0.1, sift=0.2):
    from dynlcd.experiments import surf_checks

    curves = Table([dict(change="rotation", value=v, method=m, repeatability=0.5, matching_score=s)
                    for v in (0.0, 45.0) for m, s in (("ours SURF", ours45), ("ours U-SURF", up45))])
    return surf_checks.Result(dict(det=det, by_hand=324.0, spread=0.0),
                              Table([dict(L=9, nominal=1.2, second_moment_sigma=1.25),
                                     dict(L=27, nominal=3.6, second_moment_sigma=sigma27)]),
                              Table([]), Table([dict(frame=0, ours_100=100, ours_500=50, ours_2900=5, sift=120)]), curves,
                              dict(ours=ours, sift=sift, shape=[376, 640], clock="CPU", load=1.0), "test frames")


def test_surf_page_rules():
    from dynlcd.experiments import surf_checks

    def status(r, item):
        return next(v["status"] for v in surf_checks.verdicts(r) if v["item"].startswith(item))

    assert status(_surf_result(), "Eq. 2") == "reproduced" and status(_surf_result(det=323.0), "Eq. 2") == "differs"
    assert status(_surf_result(sigma27=3.9), "Sec. 3.2, 27x27") == "reproduced"  # 8 % off
    assert status(_surf_result(sigma27=4.1), "Sec. 3.2, 27x27") == "differs"  # 14 % off
    assert status(_surf_result(), "Sec. 3.2, orientation") == "reproduced"
    assert status(_surf_result(ours45=0.3), "Sec. 3.2, orientation") == "differs"
    assert status(_surf_result(), "Sec. 3.2, SURF finds") == "reproduced"
    assert status(_surf_result(ours=0.3), "Sec. 3.2, SURF finds") == "not reproducible here"
    assert "Result" in surf_checks.result_box(_surf_result())


def test_detector_page_rules():
    from dynlcd.experiments import bayes_memory
    from dynlcd.rtabmap_eval import LcdResult

    def result(err=1e-16, max_wm=60, hyp=None, hand=None):
        n = 40
        h = np.full(n, -1) if hyp is None else hyp
        run = LcdResult(h, np.zeros(n), np.zeros(n, bool), np.ones(n), np.zeros(n, int), np.zeros(n, int),
                        np.zeros(n, int), np.zeros(n))
        memory = Table([dict(run="no limit", max_wm=200, tp=1, accepted=2, median_update_ms=5.0),
                        dict(run="WM <= 60", max_wm=max_wm, tp=0, accepted=1, median_update_ms=4.0),
                        dict(run="budget 700 ms (2013 default)", max_wm=200, tp=1, accepted=2, median_update_ms=5.0)])
        return bayes_memory.Result("toy", {}, dict(err_pred=err, err_incremental=err, err_sum=err, columns_sum=0.0),
                                   {"no limit": run}, memory, None, hand if hand is not None else bayes_memory._hand(),
                                   bayes_memory.Conf())

    def status(r, item):
        return next(v for v in bayes_memory.verdicts(r) if v["item"].startswith(item))

    assert status(result(), "Eq. 3")["status"] == "reproduced" and status(result(err=1e-9), "Eq. 3")["status"] == "differs"
    v = status(result(), "Sec. 3.3")
    assert v["status"] == "reproduced" and "nothing stands out" in v["why"]  # the example where the rules differ
    wrong = Table([dict(r, rtabmap=r["standout"]) for r in bayes_memory._hand()])
    assert status(result(hand=wrong), "Sec. 3.3")["status"] == "differs"
    assert status(result(), "Sec. 3.1")["status"] == "reproduced"
    assert status(result(max_wm=60 + 2 * 17 + 1), "Sec. 3.1")["status"] == "differs"  # beyond the immunised 2 x 17
    inside_stm = np.full(40, -1)
    inside_stm[30] = 25
    assert status(result(hyp=inside_stm), "Sec. 3.1")["status"] == "differs"
    assert "Result" in bayes_memory.result_box(result())
