"""dynlcd.experiments.roms_table2: the protocol that chooses (grids, edges, ties), cache keys, and one test per verdict rule."""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd import roms
from dynlcd.experiments import roms_table2 as t2

# ---------------------------------------------------------------- grids and choices


def test_fraction_grid_is_log_spaced_and_checked():
    g = t2.fraction_grid(0.01, 0.5, 6)
    assert g[0] == 0.01 and g[-1] == 0.5 and len(g) == 6
    r = np.diff(np.log(g))
    np.testing.assert_allclose(r, r[0], rtol=1e-3)
    with pytest.raises(ValueError, match="lo, hi, steps"):
        t2.fraction_grid(0.5, 0.1)


def test_lambda_scale_is_the_median_lambda_max_and_zero_above_it():
    rng = np.random.default_rng(3)
    M = rng.standard_normal((40, 12))
    Q = M + 0.2 * rng.standard_normal(M.shape)
    starts = np.array([0, 7, 15, 22, 30])
    l1, l2 = t2.lambda_scale(M, Q, starts, 5)
    g = roms.contiguous_groups(40, 5)
    each = np.array([roms.lambda_max(M.T, Q[t:t + 5].T, g) for t in starts])
    assert (l1, l2) == (np.median(each[:, 0]), np.median(each[:, 1]))
    with pytest.raises(ValueError, match="starts"):
        t2.lambda_scale(M, Q, [38], 5)


def test_summary_counts_both_windows_and_the_certified_solves_alone():
    starts = np.arange(0, 40, 4)
    truth = starts + 2.0
    centre = truth + np.array([0, 1, 2, 7, 0, 12, 0, 0, 3, 0], float)
    conf = np.linspace(1, 0.1, 10)
    gap = np.array([1e-5] * 8 + [1e-2, 1e-5])
    out = t2._summary(centre, conf, starts, 5, (10, 5), gap, 1e-4)
    assert out["n"] == 10 and out["n_correct"] == 9 and out["k100"] == 5  # ±10: the 6th query (off by 12) is wrong
    assert out["alt_k100"] == 3  # ±5: the 4th (off by 7) is wrong already
    assert out["certified"] == 9 and out["n_solves"] == 10 and out["gap_max"] == 1e-2
    assert out["cert_n"] == 9 and out["cert_k100"] == 5
    lo, hi = roms.wilson(5, 10)
    assert (out["ci_lo"], out["ci_hi"]) == (lo, hi)


# ---------------------------------------------------------------- verdict rules

PAPER = {"SeqSLAM": 16.26, "ROMS (l2,1 only)": 4.83, "ROMS (G1 only)": 36.92, "ROMS (full)": 57.36}


def _r(label, k, n=100, *, alt=None, cert=None, certified=None, ap=None, acc=0.9):
    lo, hi = roms.wilson(k, n)
    a = k if alt is None else alt
    alo, ahi = roms.wilson(a, n)
    row = {"row": label, "r100": k / n, "k100": k, "n": n, "ci_lo": lo, "ci_hi": hi, "ap": k / n if ap is None else ap,
           "acc": acc, "alt_r100": a / n, "alt_k100": a, "alt_ci_lo": alo, "alt_ci_hi": ahi}
    if label.startswith("ROMS"):
        c, cn = (k, n) if cert is None else cert
        clo, chi = roms.wilson(c, cn)
        row.update(certified=n if certified is None else certified, n_solves=n, cert_r100=c / cn, cert_k100=c,
                   cert_n=cn, cert_ci_lo=clo, cert_ci_hi=chi)
    return row


def _result(**rows):
    """A Table II result: every row at k = 5/100 unless given (label suffix → k or a row)."""
    base = {"SeqSLAM (own images)": 16, "SeqSLAM (same features)": 16, "single image (NN)": 1,
            "single image (NN)+calibrated": 1}
    for v in t2.VARIANT_ROWS.values():
        for sc in roms.score_names():
            base[f"{v}, {sc}"] = 5
    test = []
    for label, k in base.items():
        got = rows.get(label, k)
        test.append(got if isinstance(got, dict) else _r(label, got))
    return {"column": "Nordland", "test": test, "windows": [10, 5], "choices": []}


def _v(result, cell):
    return next(r for r in t2.verdicts(result, PAPER) if r["cell"] == cell)


def test_rule_reproduced_when_the_paper_is_inside_our_interval():
    v = _v(_result(**{"ROMS (full), paper": 50}), "ROMS (full)")  # 50 % [40.4, 59.6] holds 57.36
    assert v["status"] == "reproduced" and v["ours_n"] == "50/100" and v["stable"]


def test_rule_reproduced_within_the_margin_of_a_tight_interval():
    r = _r("ROMS (l2,1 only), paper", 1000, 10000)  # 10 % ± 0.6: 4.83 is outside the interval, 5.2 points away
    v = _v(_result(**{"ROMS (l2,1 only), paper": r}), "ROMS (l2,1 only)")
    assert v["status"] == "differs"
    r = _r("ROMS (l2,1 only), paper", 900, 10000)  # 9 %: within 5 points
    assert _v(_result(**{"ROMS (l2,1 only), paper": r}), "ROMS (l2,1 only)")["status"] == "reproduced"


def test_rule_the_papers_rule_when_an_alternative_score_is_clearly_above():
    v = _v(_result(**{"ROMS (full), paper": 5, "ROMS (full), diagonal": 40}), "ROMS (full)")
    assert v["status"] == "differs" and v["explained_by"] == "the paper's rule (order-free score)"
    assert v["backing_row"] == "ROMS (full), diagonal" and v["order_aware"] == 40.0


def test_rule_the_method_when_seqslam_on_the_same_features_is_clearly_above():
    v = _v(_result(**{"SeqSLAM (same features)": 80}), "ROMS (G1 only)")
    assert v["explained_by"].startswith("the method") and v["backing_row"] == "SeqSLAM (same features)"


def test_rule_the_features_when_single_image_matching_is_weak():
    nn = _r("single image (NN)", 1, acc=0.2)
    v = _v(_result(**{"single image (NN)": nn}), "ROMS (G1 only)")
    assert v["explained_by"] == "the features" and v["backing_row"] == "single image (NN)"


def test_rule_the_data_otherwise():
    assert _v(_result(), "ROMS (G1 only)")["explained_by"] == "the data"


def test_rule_seqslam_features_or_data():
    v = _v(_result(**{"SeqSLAM (own images)": 90, "SeqSLAM (same features)": 40}), "SeqSLAM")
    assert v["explained_by"] == "the features" and v["status"] == "differs"
    v = _v(_result(**{"SeqSLAM (own images)": 90, "SeqSLAM (same features)": 88}), "SeqSLAM")
    assert v["explained_by"] == "the data"


def test_rule_second_window_stability():
    v = _v(_result(**{"ROMS (full), paper": _r("ROMS (full), paper", 50, alt=10)}), "ROMS (full)")
    assert v["status"] == "reproduced" and v["alt_status"] == "differs" and not v["stable"]
    assert v["alt_n"] == "10/100" and v["window"] == 10 and v["alt_window"] == 5


def test_rule_uncertified_solves_that_change_the_verdict():
    # all 100 queries: 50 % (reproduced); the 60 certified ones alone: 3/60 → not the same verdict
    r = _r("ROMS (full), paper", 50, cert=(3, 60), certified=60)
    v = _v(_result(**{"ROMS (full), paper": r}), "ROMS (full)")
    assert v["status"] == "not reproducible here" and v["certified"] == "60/100"
    assert "uncertified" in v["explained_by"] and "60/100 solves certified" in v["notes"]
    # certified subset agreeing: the verdict stands, the note stays
    r = _r("ROMS (full), paper", 50, cert=(30, 60), certified=60)
    v = _v(_result(**{"ROMS (full), paper": r}), "ROMS (full)")
    assert v["status"] == "reproduced" and "on those only 50.0 %" in v["notes"]


def test_rule_notes_tie_breaks_zero_recall_and_edges():
    res = _result(**{"ROMS (G1 only), paper": 0})
    res["choices"] = [{"row": "ROMS (G1 only), paper", "lam_how": "plateau middle (recall and AP tied over 6)",
                       "lam_zero_everywhere": True, "s_how": "recall", "lam_edge": "f2: 2 steps inside",
                       "s_edge": "at the upper edge (the limit)"}]
    v = _v(res, "ROMS (G1 only)")
    assert "λ chosen by plateau middle (recall and AP tied over 6) (every λ scored 0 on validation)" in v["notes"]
    assert "zero recall: 0/100" in v["notes"] and "s at the upper edge (the limit)" in v["notes"]
    assert "λ f2" not in v["notes"]  # an inside choice is not flagged


# ---------------------------------------------------------------- the protocol end to end


def _folders(root, n=60, seed=0, noise=0.05):
    import cv2

    rng = np.random.default_rng(seed)
    world = cv2.GaussianBlur(rng.random((48, 48 * (n + 10))).astype(np.float32), (0, 0), 3)
    for name, nz in (("map", 0.0), ("query", noise)):
        (root / name).mkdir(parents=True)
        for i in range(n):
            img = world[:, 48 * i:48 * i + 48] + nz * rng.standard_normal((48, 48))
            cv2.imwrite(str(root / name / f"{i:06d}.png"), np.clip(255 * img, 0, 255).astype(np.uint8))
    return root


def _tiny_conf(root, **kw):
    base = dict(source="images", map_dir=str(root / "map"), query_dir=str(root / "query"), column="St Lucia",
                places=60, val_fraction=0.5, modality_sets=(("hog",),), pca_grid=(8,), seq_lens=(3, 5), s_ref=5,
                s_limit=10, lambda_fractions=(0.05, 0.2), max_extensions=1, windows=(4, 2), n_val_queries=8,
                n_test_queries=8, max_iter=5000)
    base.update(kw)
    return t2.Conf(**base)


def test_protocol_end_to_end_on_tiny_image_folders(tmp_path):
    conf = _tiny_conf(_folders(tmp_path / "data"))
    out = t2.main(conf, cache_dir=tmp_path / "cache")
    labels = set(out["test"].column("row"))
    for v in t2.VARIANT_ROWS.values():
        assert {f"{v}, {name}" for name in roms.score_names()} <= labels
    assert {"SeqSLAM (own images)", "SeqSLAM (same features)", "single image (NN)"} <= labels
    n_val = out["n_val"]
    assert n_val == 30 and max(out["starts"]["validation"]) + conf.s_limit <= n_val  # validation never reaches test
    for r in out["test"]:
        assert r["n"] == 8 and r["ci_lo"] <= r["r100"] <= r["ci_hi"] and r["k100"] == round(r["r100"] * 8)
        assert r["alt_k100"] <= r["k100"] or r["kind"] != "roms"  # a tighter window recalls no more (same ranking)
        if r["kind"] == "roms":
            assert r["certified"] == r["n_solves"] == 8 and r["gap_max"] <= conf.gap_tol
    sv = out["solves"]
    assert sv["validation"]["certified"] == sv["validation"]["n"] >= 8 * (2 + 2 + 4)
    assert sv["test"]["certified"] == sv["test"]["n"] > 0
    # λ grids: fractions of λ_max (the full version searches the square), extended where a choice hit an edge
    assert {(r["s"]) for r in out["lambda_max"]} >= {5}
    for c in out["choices"].where(kind="roms"):
        assert c["lam_how"] in ("recall", "AP (recall tied)") or c["lam_how"].startswith("plateau middle")
        assert ("edge" in c["lam_edge"]) == (c["lam_steps"] == 0)
        if c["variant"] == "l21":
            assert c["f2"] == 0 and c["f1"] > 0
        # λ is the fraction times λ_max at the chosen s, on validation
        lm = next(r for r in out["lambda_max"] if r["s"] == c["s"])
        assert c["lam1"] == pytest.approx(c["f1"] * lm["lam1_max"]) and c["lam2"] == pytest.approx(c["f2"] * lm["lam2_max"])
    grown = [x for v in out["lambda_grids"].values() for vals in v.values() for x in vals if x not in (0.05, 0.2)]
    logs = [c["lam_extended"] for c in out["choices"].where(kind="roms")]
    assert bool(grown) == any(e != "none" for e in logs)
    v = t2.verdicts(out)
    assert len(v) == 4 and all(r["status"] in ("reproduced", "differs", "not reproducible here") for r in v)
    assert "Result (St Lucia, places 0–59)" in t2.result_box(out)
    assert f"**{sv['validation']['n'] + sv['test']['n']}/{sv['validation']['n'] + sv['test']['n']}**" in \
        t2.result_box(out)
    # cached by conf and inputs: the second call reads the same result
    assert t2.main(conf, cache_dir=tmp_path / "cache")["test"] == out["test"]


def test_bad_confs_fail_before_any_work(tmp_path):
    conf = _tiny_conf(tmp_path)
    for field, value, match in (("s_ref", 7, "s_ref"), ("s_limit", 4, "s_limit"), ("windows", (4,), "windows"),
                                ("lambda_fractions", (0.2, 0.1), "lambda_fractions"), ("solver", "x", "solver"),
                                ("lambda_floor", 0.5, "lambda_floor"), ("val_fraction", 1.0, "val_fraction")):
        with pytest.raises(ValueError, match=match):
            t2.main(conf, use_cache=False, **{field: value})
    with pytest.raises(ValueError, match="map_dir"):
        t2.main(conf, map_dir=None, use_cache=False)


def test_cache_keys_follow_the_files_read_and_the_stretch(tmp_path):
    """Two folders with the same names and conf, or another stretch: never each other's features or results."""
    import shutil

    a = _folders(tmp_path / "a", n=30, seed=1)
    b = _folders(tmp_path / "b", n=30, seed=2)
    ca = _tiny_conf(a, places=30)
    assert t2.inputs(ca) == [(a / "map").resolve(), (a / "query").resolve()]
    fa = t2.raw_features(ca, "hog", *t2.load_images(ca), cache_dir=tmp_path / "c")
    # another stretch of the same folder: its own entry
    c5 = _tiny_conf(a, places=25, first=5)
    f5 = t2.raw_features(c5, "hog", *t2.load_images(c5), cache_dir=tmp_path / "c")
    np.testing.assert_array_equal(f5[0], fa[0][5:])
    # b's files copied over a's (same paths, same names): the content changes, the features follow
    for sub in ("map", "query"):
        shutil.rmtree(a / sub)
        shutil.copytree(b / sub, a / sub)
    fb = t2.raw_features(ca, "hog", *t2.load_images(ca), cache_dir=tmp_path / "c")
    assert not np.array_equal(fa[0], fb[0])
    assert len(list((tmp_path / "c" / "roms_features").glob("*.npz"))) == 3
    with pytest.raises(ValueError, match="first"):
        t2.inputs(_tiny_conf(a, places=30, first=30))
