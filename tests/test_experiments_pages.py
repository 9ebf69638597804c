"""The experiment modules of the book's pages: cached numbers, figures on request, the Result box, the default extractor."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from dynlcd.experiments import _pages


@dataclass(frozen=True)
class Conf:
    a: int = 1


def test_run_page_caches_numbers_and_returns_figures_only_on_request(tmp_path):
    calls = []

    def compute(keep):
        calls.append(keep)
        return {"v": 0.5, "nan": float("nan"), "rows": [{"x": np.float64(2.0)}]}, ({"arr": np.arange(3)} if keep else {})

    first = _pages.run_page("exp", Conf(), compute, inputs=[], cache_dir=tmp_path, figures=True)
    assert calls == [True] and np.array_equal(first["figures"]["arr"], np.arange(3))
    again = _pages.run_page("exp", Conf(), compute, inputs=[], cache_dir=tmp_path)
    assert calls == [True]  # served from the cache written by the figures run
    assert "figures" not in again and again["v"] == 0.5 and math.isnan(again["nan"]) and again["rows"] == [{"x": 2.0}]
    _pages.run_page("exp", Conf(a=2), compute, inputs=[], cache_dir=tmp_path)
    assert calls == [True, False]


def test_run_page_is_keyed_by_the_content_of_its_inputs(tmp_path):
    """A data file rewritten with its old size and time stamp is new content (not served the old numbers)."""
    import os

    (tmp_path / "seq").mkdir()
    f = tmp_path / "seq" / "a.bin"
    f.write_bytes(b"12")

    def compute(keep):
        return {"data": f.read_text()}, {}

    assert _pages.run_page("exp", Conf(), compute, inputs=[tmp_path / "seq"], cache_dir=tmp_path / "c")["data"] == "12"
    st = f.stat()
    f.write_bytes(b"34")
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert _pages.run_page("exp", Conf(), compute, inputs=[tmp_path / "seq"], cache_dir=tmp_path / "c")["data"] == "34"


def test_paper_value_and_result_box(tmp_path):
    from dynlcd import scorecard

    inv = tmp_path / "claims.yml"
    inv.write_text('- {paper: "001", item: "Table 3, baseline AP (KITTI-360-00)", paper_value: "0.895", match: "x"}\n'
                   '- {paper: "001", item: "Table 3, fused AP (KITTI-360-00)", paper_value: "0.945", match: "y"}\n')
    assert scorecard.paper_value("001", "Table 3, fused", path=inv) == "0.945"
    with pytest.raises(ValueError, match="found 2"):
        scorecard.paper_value("001", "Table 3", path=inv)
    with pytest.raises(ValueError, match="found 0"):
        scorecard.paper_value("002", "Table 3, fused", path=inv)
    assert scorecard.paper_value("001", "Table 3, baseline AP") == "0.895"  # the project's own inventory
    c = scorecard.Claim("001", "Table 3, fused, AP", "0.945", "0.91", "d", "s", "differs", "synthetic data")
    box = scorecard.result_box([c], note="more")
    assert box.startswith(":::{admonition} Result") and box.rstrip().endswith(":::")
    assert "0.945" in box and "0.91" in box and "differs" in box and "synthetic data" in box and "more" in box


def test_default_extractor_falls_back_to_builtin_without_weights(tmp_path, monkeypatch):
    from dynlcd.features import default_extractor

    monkeypatch.delenv("DYNLCD_ALIKE_WEIGHTS", raising=False)
    assert default_extractor("auto", tmp_path).name == "builtin"
    assert default_extractor("builtin", tmp_path, max_keypoints=10).config.max_keypoints == 10


def test_metric_readings_main_matches_the_metrics_module(tmp_path):
    from dynlcd import metrics
    from dynlcd.experiments import metric_readings as exp

    conf = exp.Conf(frames=300, k_max=20)
    res = exp.main(conf, cache_dir=tmp_path)
    truth, queries, ranked, s, c, h = exp.retrieval_example(300, 0.25, 20, 0)
    rows = {r["metric"]: r["value"] for r in res["rows"]}
    assert rows["average precision (step-wise)"] == pytest.approx(metrics.average_precision(s, c, h))
    assert res["recall_at_k"][-1] == pytest.approx(metrics.recall_at_top_k(ranked, truth, 20, queries=queries))
    assert res["subsets"][1]["queries_scored"] == "only queries with a loop"
    assert exp.main(conf, cache_dir=tmp_path) == res
    with pytest.raises(ValueError, match="unknown metric_readings experiment preset 'nope'; expected one of"):
        exp.main("nope")


def test_ground_truth_falls_back_to_a_synthetic_trajectory(tmp_path):
    from dynlcd.experiments import ground_truth as exp

    res = exp.main(exp.Conf(data_root=str(tmp_path), synth_frames=400), cache_dir=tmp_path / "cache", figures=True)
    assert res["synthetic"] and len(res["rows"]) == 1
    row = res["rows"][0]
    assert row["frames"] == 400 and row["loop queries, 4 m"] > 0 and row["pairs, 5 m"] >= row["pairs, 4 m"]
    assert res["convention"]["radius"] == 4.0
    assert ("synthetic figure-eight", 4.0) in res["figures"]["truths"]


def test_our_ransac_and_opencv_recover_the_motion():
    from dynlcd.experiments import verification as exp

    rows = exp.ransac_vs_opencv(trials=2, seed=0)
    assert len(rows) == 2 * len(exp.OUTLIERS)
    assert all(r["max_yaw_deg"] < 0.5 and r["median_t"] < 0.3 for r in rows)


def test_netvlad_with_weighting_is_a_view():
    from dynlcd.netvlad import NetVLADLayer

    rng = np.random.default_rng(0)
    layer = NetVLADLayer(dim=8, n_clusters=4).init_from_descriptors(rng.normal(size=(200, 8)), seed=0)
    view = layer.with_weighting("contribution")
    assert layer.config.weighting == "scale" and view.config.weighting == "contribution"
    assert layer.with_weighting("scale") is layer and view.centroids is layer.centroids
    d, w = rng.normal(size=(30, 8)).astype(np.float32), rng.uniform(0, 1, 30)
    assert not np.allclose(view.describe(d, w), layer.describe(d, w))
    np.testing.assert_allclose(view.describe(d), layer.describe(d), rtol=1e-6)  # equal without weights


def _verification_page(verified=True, t_err=0.3, yaw_err=1.0, false=(False, False)):
    loop = dict(verified=verified, n_inliers=40, t_err=t_err, yaw_err_deg=yaw_err)
    rej = [dict(verified=v, inliers=30 if v else 5) for v in false]
    return dict(kitti=dict(loop=loop, rejections=rej, settings="preset s"))


def test_verification_verdict_true_loop_needs_the_pose_within_tolerance():
    from dynlcd.experiments import verification as exp

    t_tol, yaw_tol = exp.LOOP_TOLERANCE
    assert exp.verdicts(_verification_page())[0]["status"] == "reproduced"
    for page in (_verification_page(verified=False), _verification_page(t_err=t_tol),
                 _verification_page(yaw_err=yaw_tol + 0.1)):
        v = exp.verdicts(page)[0]
        assert v["status"] == "differs" and f"{t_tol:g} m" in v["why"]
    assert exp.verdicts(_verification_page(verified=False))[0]["ours"].startswith("not verified")


def test_verification_verdict_one_false_verification_is_a_difference():
    from dynlcd.experiments import verification as exp

    assert exp.verdicts(_verification_page())[1]["status"] == "reproduced"
    v = exp.verdicts(_verification_page(false=(False, True)))[1]
    assert v["status"] == "differs" and v["ours"].startswith("1 of 2") and "max 30 inliers" in v["ours"]
    assert exp.false_verifications(_verification_page(false=(True, True))["kitti"]) == (2, 30)
    assert exp.verdicts(dict(kitti=None)) == []


def test_detection_verdict_is_the_auc_bar_on_the_fov_rows():
    from dynlcd.experiments import detection as exp

    row = dict(exposure="fov", extractor="builtin", ratio=0.1, reading="literal", s1=0.5, s2=0.6,
               q=exp.Q_AUC_BAR, n_moving=3, n_static=40)
    rows = [row, dict(row, q=exp.Q_AUC_BAR - 1e-3, ratio=0.3), dict(row, exposure="lidar", q=0.99)]
    res = dict(rows=rows, test_frames={"0.1": 12, "0.3": 12})
    v = exp.verdicts(res, exp.Conf(ridge=0.05), train_seed=11, test_seeds={0.1: 21, 0.3: 22})
    assert [x["status"] for x in v] == ["reproduced", "differs"]  # the lidar-exposure row makes no claim
    assert "seed 22" in v[1]["data"] and "ridge 0.05" in v[1]["settings"] and "12 frames" in v[1]["settings"]
    assert str(exp.Q_AUC_BAR) in v[1]["why"]
    assert exp.value_range([0.2, 0.75]) == "0.20–0.75"
    with pytest.raises(ValueError, match="at least one"):
        exp.value_range([])


def test_fusion_verdict_is_the_kitti08_auc_bar():
    from dynlcd.experiments import fusion

    k8 = dict(auc_q=fusion.KITTI08_AUC_BAR, n_moving_cells=12, n_cells=900)
    assert [v["status"] for v in fusion.verdicts(dict(kitti08=k8))] == ["reproduced"]
    v = fusion.verdicts(dict(kitti08=dict(k8, auc_q=fusion.KITTI08_AUC_BAR - 1e-3)))
    assert v[0]["status"] == "differs" and "12 moving-person cells among 900" in v[0]["ours"]
    assert fusion.verdicts(dict(kitti08=None)) == []


def test_cross_path_agreement_gap_is_paired_and_its_interval_covers_it():
    from dynlcd.experiments import cross_path

    rng = np.random.default_rng(0)
    sh = rng.normal(0.0, 0.1, 400)
    g = cross_path.agreement_gap(sh + 0.3, sh, n_boot=200)
    assert g["gap"] == pytest.approx(0.3) and g["gap_low"] == pytest.approx(0.3) == g["gap_high"]  # paired: no spread
    g = cross_path.agreement_gap(rng.normal(0.05, 0.2, 400), sh, n_boot=200)
    assert g["gap_low"] < g["gap"] < g["gap_high"]
    with pytest.raises(ValueError, match="u_aligned, u_shuffled"):
        cross_path.agreement_gap(sh, sh[:-1])


def test_cross_path_agreement_rule_needs_a_strong_cosine_and_a_gap_above_zero():
    from dynlcd.experiments import cross_path

    row = dict(extractor="alike-t", n=900, u_aligned=0.62, u_shuffled=0.10, gap=0.52, gap_low=0.48, gap_high=0.56,
               n_boot=1000)
    assert cross_path.verdicts(dict(agreement=[row]))[0]["status"] == "reproduced"
    weak = cross_path.verdicts(dict(agreement=[dict(row, u_aligned=0.45)]))[0]
    assert weak["status"] == "differs" and "below 0.5" in weak["why"]
    flat = cross_path.verdicts(dict(agreement=[dict(row, gap_low=-0.01)]))[0]
    assert flat["status"] == "differs" and "reaches 0" in flat["why"]


def test_cross_path_verdicts_agreement_differs_and_alignment_must_beat_every_rotation():
    from dynlcd.experiments import cross_path

    agree = [dict(extractor="builtin", n=900, u_aligned=0.11, u_shuffled=0.10, gap=0.01, gap_low=-0.01,
                  gap_high=0.03, n_boot=1000)]
    al = dict(true_ratio=1.5, best_wrong=1.5, valid_share=0.4)
    v = cross_path.verdicts(dict(agreement=agree, alignment=al))
    assert [x["status"] for x in v] == ["differs", "differs"]  # a tie is not a win
    assert "builtin" in v[0]["item"] and "rotated calibration" in v[1]["why"]
    v = cross_path.verdicts(dict(agreement=None, alignment=dict(al, true_ratio=1.6)))
    assert [x["status"] for x in v] == ["reproduced"]
    assert cross_path.verdicts(dict(agreement=[], alignment=None)) == []


def test_local_features_verdicts_realtime_bar_and_bev_check():
    from dynlcd.experiments import local_features as exp

    bar = exp.REALTIME_S_PER_FRAME
    rows = [dict(method="alike-t", s_per_frame=bar, gt_epipolar_2px=0.9), dict(method="OpenCV SIFT", s_per_frame=0.2)]
    chk = dict(extractor="alike-t", ok=False, verified=True, n_inliers=30, n_matches=90, worst_m=0.8, threshold=0.5,
               min_inliers=12)
    res = dict(kitti=dict(rows=rows, n_frames=2), bev_check=chk, bev=[dict(extractor="alike-t", within_1_5px=0.5)])
    v = exp.verdicts(res, exp.Conf())
    assert [x["status"] for x in v] == ["reproduced", "differs"]
    assert "off by more than the RANSAC threshold" in v[1]["why"]
    rows[0]["s_per_frame"] = bar * 1.01
    chk.update(ok=False, verified=False)
    v = exp.verdicts(res, exp.Conf())
    assert v[0]["status"] == "differs" and "10 Hz" in v[0]["why"] and "too few BEV matches" in v[1]["why"]
    assert exp.verdicts(dict(kitti=None, bev_check=None), exp.Conf()) == []
