"""The single-image experiment: Wilson intervals, and the protocol on a tiny easy Nordland-like folder."""

import numpy as np
import pytest

from dynlcd.experiments import single_image as si


def test_wilson_interval_known_values():
    lo, hi = si.wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(3.8415 / 13.8415, abs=1e-4)   # z^2 / (n + z^2)
    lo, hi = si.wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert si.wilson_interval(0, 0) == (0.0, 1.0)  # no trials: every proportion (dynlcd.metrics.wilson_interval)


def _nordland_like(root, n=80, seed=0):
    """Two 'seasons' of smooth random scenes: winter = summer darker, with noise (an easy revisit)."""
    import cv2

    rng = np.random.default_rng(seed)
    for season in ("summer", "winter"):
        (root / "nordland" / season).mkdir(parents=True)
    for i in range(n):
        base = cv2.resize(rng.random((8, 16)).astype(np.float32), (64, 32), interpolation=cv2.INTER_CUBIC)
        s = np.clip(base * 255, 0, 255).astype(np.uint8)
        w = np.clip(base * 200 + 20 + rng.normal(0, 4, base.shape), 0, 255).astype(np.uint8)
        for season, im in (("summer", s), ("winter", w)):
            cv2.imwrite(str(root / "nordland" / season / f"images-{(i + 1) * 10:05d}.png"), np.dstack([im] * 3))


def test_easy_data_gives_recall_and_the_protocol_holds(tmp_path):
    _nordland_like(tmp_path)
    t = si.main("smoke", data_root=str(tmp_path), datasets=("nordland",), places=80, seq_len=5, words=(16,),
                fit_images=20, kmeans_descriptors=500, new_place_samples=10, use_cache=False)
    test = t.where(part="test")
    assert [r["method"] for r in test] == ["BRIEF-GIST", "FAB-MAP", si.SANITY]
    brief = test.where(method="BRIEF-GIST")[0]
    # 56 test places in sequences of 5: 11 centre-frame queries, every one with a true match
    assert brief["n"] == 11 and len(brief["match"]) == 11
    assert brief["acc"] > 0.8 and brief["r100"] > 0.5           # an easy revisit is found
    assert brief["r100_low"] <= brief["r100"] <= brief["r100_high"]
    assert brief["r100_k"] == round(brief["r100"] * brief["n"])
    # exactly one chosen setting per method on validation, and the test row reuses it
    for m in si.METHODS:
        val = t.where(part="validation", method=m)
        assert sum(r["chosen"] for r in val) == 1
        assert [r for r in val if r["chosen"]][0]["settings"] == test.where(method=m)[0]["settings"]
    curves = si.pr_curves(t, "nordland")
    assert set(curves) == {*si.METHODS, si.SANITY} and curves["BRIEF-GIST"].n_loops == 11


def test_missing_data_and_bad_names(tmp_path):
    assert len(si.main("smoke", data_root=str(tmp_path), use_cache=False)) == 0
    with pytest.raises(ValueError, match="datasets"):
        si.main("smoke", datasets=("kitti",), use_cache=False)
    with pytest.raises(ValueError, match="unknown single-image experiment preset 'nope'; expected one of"):
        si.main("nope")


def test_on_table2_split_uses_the_sequence_matchers_test_queries(tmp_path, monkeypatch):
    """BRIEF-GIST / FAB-MAP on Table II's split: its test offsets' centre frames, scored within s places."""
    from dynlcd.datasets import get_dataset
    from dynlcd.experiments import roms_table2

    _nordland_like(tmp_path, n=60)
    ds = get_dataset("nordland", tmp_path / "nordland")
    maps = [ds["summer"].image(i) for i in range(60)]
    queries = [ds["winter"].image(i) for i in range(60)]
    starts = [0, 7, 13, 22, 30]  # test-part offsets (random in Table II)
    t2 = {"column": "Nordland", "places": 60, "n_val": 18, "starts": {"validation": [0, 5], "test": starts},
          "test": [{"row": "single image (NN)", "s": 4}]}
    seen = {}

    def fake_main(conf, **kw):
        seen["conf"] = conf
        return t2

    monkeypatch.setattr(roms_table2, "main", fake_main)
    monkeypatch.setattr(roms_table2, "load_images", lambda conf: (maps, queries))
    rows = si.on_table2_split("smoke", "smoke", data_root=str(tmp_path), use_cache=False)
    assert seen["conf"].data_root == str(tmp_path)
    brief = rows.where(part="test", method="BRIEF-GIST")[0]
    assert brief["n"] == len(starts) and brief["dataset"] == "Nordland"
    # correct means: the match (a test-part map index) within s = 4 places of start + s // 2
    truth = np.array(starts) + 2
    np.testing.assert_array_equal(brief["correct"], np.abs(np.array(brief["match"]) - truth) <= 4)
    assert brief["acc"] >= 0.8  # an easy revisit: the split is aligned (query i ~ map i of the test part)
    # validation: centre frames of the non-overlapping sequences of s in the first 18 places
    val = rows.where(part="validation", method="BRIEF-GIST")
    assert all(r["n"] == len(range(0, 18 - 4 + 1, 4)) for r in val)
    assert set(si.stored_curves(rows)) == set(si.METHODS)


def _row(r100, low, method="BRIEF-GIST", part="test", k=None, n=100):
    return dict(method=method, dataset="nordland", part=part, r100=r100, r100_low=low, r100_high=min(1.0, r100 + 0.05),
                r100_k=round(r100 * n) if k is None else k, n=n, ap=0.1, data="Nordland test", settings="tiles 1")


def test_near_zero_rule_passes_at_or_below_the_bar_and_fails_above():
    # the rule: point estimate or lower Wilson bound at most NEAR_ZERO_PCT points
    assert si.NEAR_ZERO_PCT == 5.0
    assert si.near_zero(_row(0.0, 0.0)) and si.near_zero(_row(0.05, 0.02))
    assert si.near_zero(_row(0.09, 0.049))  # the interval reaches 5 %: the data cannot tell it from ~0
    assert not si.near_zero(_row(0.09, 0.051))
    v = si.verdicts([_row(0.01, 0.0), _row(0.2, 0.15, method="FAB-MAP"), _row(0.5, 0.4, method=si.SANITY),
                     _row(0.5, 0.4, part="validation")])
    assert [(c["item"].rsplit(", ", 2)[1], c["status"]) for c in v] == [("BRIEF-GIST", "reproduced"),
                                                                         ("FAB-MAP", "differs")]
    assert "1/100" in v[0]["ours"] and v[1]["why"]
    assert "Verdict: differs" in si.summary([_row(0.2, 0.15)]) and "Verdict: reproduced" in si.summary([_row(0.0, 0.0)])


def test_without_test_rows_the_claim_is_not_reproducible_here():
    v = si.verdicts([_row(0.0, 0.0, part="validation")])
    assert [c["status"] for c in v] == ["not reproducible here"]
    assert "not measured" in si.summary([])
    from dynlcd import scorecard

    assert scorecard.claim(**v[0]).status == "not reproducible here"  # a valid claim
