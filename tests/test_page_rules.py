"""Claim rules moved out of pages 21-26 into their experiment modules: each rule on a case that passes and one that fails."""

from __future__ import annotations

import pytest

from dynlcd import scorecard
from dynlcd.experiments import _pages, cross_path, fusion, netvlad_readings, persistence, rank_ema


def _valid(claims):
    return [scorecard.claim(**v).status for v in claims]  # every dict is a valid claim


def test_hand_claim_reproduced_within_the_tolerance_and_differs_beyond():
    kw = dict(paper_value="p", ours="o", data="d", settings="s")
    assert _pages.hand_claim("001", "Eq. 1", err=1e-13, tol=1e-12, **kw)["status"] == "reproduced"
    bad = _pages.hand_claim("001", "Eq. 1", err=1e-6, tol=1e-12, **kw)
    assert bad["status"] == "differs" and "1.0e-06" in bad["why"]
    assert _pages.hand_claim("001", "Eq. 1", err=float("nan"), tol=1e-12, **kw)["status"] == "differs"


def test_the_hand_worked_examples_hold_on_the_code():
    for hx in (cross_path.hand_examples(), persistence.hand_examples(), rank_ema.hand_examples()):
        assert _valid(hx["claims"]) == ["reproduced"] * len(hx["claims"])
    assert cross_path.hand_examples()["error"] <= cross_path.HAND_TOL


def test_a_wrong_s1_fails_its_hand_example(monkeypatch):
    from dynlcd import dynamics

    real = dynamics.cross_path_score
    monkeypatch.setattr(dynamics, "cross_path_score", lambda a, b: real(a, b) + 1e-6)
    assert [c["status"] for c in cross_path.hand_examples()["claims"]] == ["reproduced", "differs"]


def test_persistence_prior_is_unbiased_only_when_a_fresh_cell_reads_one_half(monkeypatch):
    v = persistence.verdicts({"score_map": None})
    assert [c["status"] for c in v] == ["differs"]  # H0 = M0 = 0.5: S2 = 0, p = 1
    assert persistence.fresh_cell_s2() == pytest.approx((0.0, 0.5), abs=1e-7)
    monkeypatch.setattr(persistence, "fresh_cell_s2", lambda: (0.5, 0.5))
    assert [c["status"] for c in persistence.verdicts({})] == ["reproduced"]


@pytest.mark.parametrize("share, status", [(1.0, "differs"), (0.6, "reproduced")])
def test_persistence_hit_test_separates_cells_or_not(share, status):
    sm = dict(share_positive=share, min=1e-3 if share == 1 else 0.0, extractor="alike-t")
    v = persistence.verdicts({"score_map": sm})
    assert _valid(v)[1] == status


def test_fusion_hand_examples_and_the_data_driven_span(monkeypatch):
    hx = fusion.hand_examples()
    assert [c["status"] for c in hx["claims"]] == ["reproduced", "reproduced", "differs"]
    lo, hi = hx["ranges"][1.0]
    assert hi - lo < fusion.DATA_DRIVEN_SPAN <= hx["ranges"][10.0][1] - hx["ranges"][10.0][0]
    assert hx["Q"][1.0].shape == (101, 101)
    monkeypatch.setattr(fusion, "DATA_DRIVEN_SPAN", (hi - lo) / 2)
    assert fusion.hand_examples()["claims"][2]["status"] == "reproduced"


def _real(contribution, scale):
    rows = [dict(reading=r, weights=w, change_vs_none=(0.0 if w == "none" else c))
            for r, c in (("scale", scale), ("contribution", contribution)) for w in ("none", "uniform 0.5")]
    return {"real": dict(rows=rows, scans=[dict(scan="08/000720"), dict(scan="00/000000")], extractor="builtin")}


@pytest.mark.parametrize("contribution, scale, status", [
    (1e-7, 0.05, "reproduced"),
    (1e-3, 0.05, "differs"),   # uniform weights moved the contribution reading
    (1e-7, 1e-7, "differs"),   # ... or left the scale reading alone
])
def test_netvlad_readings_separate_under_uniform_weights(contribution, scale, status):
    v = netvlad_readings.verdicts(_real(contribution, scale), "smoke")
    assert _valid(v) == [status] and "builtin on BEV" in v[0]["data"]
    assert netvlad_readings.verdicts({"real": None}) == []


def test_detection_summary_counts_literal_s1_below_chance():
    from dynlcd.experiments import detection

    def row(reading, s1, ratio):
        return dict(exposure="fov", extractor="builtin", ratio=ratio, reading=reading, s1=s1, s2=0.6, q=0.55,
                    u_static=0.2, u_shuffled=0.1)

    rows = [row("literal", 0.4, 0.1), row("projected", 0.7, 0.1), row("literal", 0.5, 0.3), row("projected", 0.7, 0.3)]
    s = detection.summary(rows)
    assert s["n"] == 2 and s["n_s1_literal_below_chance"] == 1  # 0.5 is chance, not below it
