"""dynlcd.experiments.roms_fig5.verdicts: one test per rule, on hand-made results."""

from __future__ import annotations

from dynlcd import roms
from dynlcd.experiments import roms_fig5


def _p(k, n=100, **kw):
    lo, hi = roms.wilson(k, n)
    return {"score": "paper", "r100": k / n, "k100": k, "n": n, "ci_lo": lo, "ci_hi": hi, "ap": k / n, **kw}


def _result(a=None, single=None, b=None, c=None, d=None, mods="hog+gist"):
    return {
        "a": a if a is not None else [_p(40, f1=0.1, f2=0.2, lam1=0.2, lam2=0.5)],
        "a_single": single if single is not None else [_p(20, f1=0.1, f2=0.0, lam1=0.2, lam2=0.0)],
        "b": b if b is not None else [_p(10, s=5, f1=0.1, f2=0.2), _p(20, s=10, f1=0.1, f2=0.2)],
        "c": c if c is not None else [_p(30, overlap="no overlap"), _p(31, overlap="50 % overlap")],
        "d": d if d is not None else [_p(10, modality="hog", multimodal=False),
                                      _p(20, modality=mods, multimodal="+" in mods)],
        "chosen_lambda": {"paper": [0.1, 0.2]}, "choices": {"paper": {"lam_how": "recall"}},
        "first": 0, "places": 894, "n_val": 268, "n_queries": 120, "windows": [10, 5],
        "chosen_features": {"modalities": mods, "pca": 32}, "s_ref": 10}


def _v(result, fig):
    return next(r for r in roms_fig5.verdicts(result) if r["item"].startswith(f"Fig. {fig}"))


def test_claim_rows_are_scorecard_arguments():
    rows = roms_fig5.verdicts(_result())
    assert len(rows) == 4
    assert set(rows[0]) == {"item", "paper_value", "ours", "data", "settings", "status", "why"}
    assert rows[0]["paper_value"] == "best with lam1, lam2 > 0" and "268 places, 120 queries" in rows[0]["data"]


def test_5a_needs_more_recall_than_one_regulariser_and_lam2_above_lam1():
    v = _v(_result(), "5a")
    assert v["status"] == "reproduced" and "clearly apart" in v["ours"]
    v = _v(_result(single=[_p(40, f1=0.1, f2=0.0, lam1=0.2, lam2=0.0)]), "5a")
    assert v["status"] == "differs" and "does not recall more" in v["why"]
    v = _v(_result(a=[_p(40, f1=0.3, f2=0.1, lam1=0.6, lam2=0.3)]), "5a")
    assert v["status"] == "differs" and "lam2 <= lam1" in v["why"]
    v = _v(_result(single=[_p(35, f1=0.1, f2=0.0, lam1=0.2, lam2=0.0)]), "5a")
    assert v["status"] == "reproduced" and "intervals overlap" in v["ours"]  # said, not hidden


def test_5b_recall_must_not_fall_and_must_grow():
    assert _v(_result(), "5b")["status"] == "reproduced"
    v = _v(_result(b=[_p(20, s=5, f1=0.1, f2=0.2), _p(10, s=10, f1=0.1, f2=0.2), _p(30, s=20, f1=0.1, f2=0.2)]), "5b")
    assert v["status"] == "differs" and "does not grow" in v["why"]
    v = _v(_result(b=[_p(0, s=5, f1=0.1, f2=0.2), _p(0, s=10, f1=0.1, f2=0.2)]), "5b")
    assert v["status"] == "differs" and v["why"] == "recall is zero at every s"  # flat at zero is no gain


def test_5c_overlap_within_0_05_ap():
    assert _v(_result(), "5c")["status"] == "reproduced"
    v = _v(_result(c=[_p(30, overlap="no overlap"), _p(40, overlap="50 % overlap")]), "5c")
    assert v["status"] == "differs" and "0.100 > 0.05" in v["why"]


def test_5d_the_ensemble_must_match_the_best_single_modality():
    assert _v(_result(), "5d")["status"] == "reproduced"
    v = _v(_result(d=[_p(30, modality="hog", multimodal=False), _p(20, modality="hog+gist", multimodal=True),
                      _p(25, modality="intensity+hog", multimodal=True)]), "5d")
    assert v["status"] == "differs" and v["why"] == ("the best ensemble (intensity+hog) recalls less than the best "
                                                     "single modality (hog)")
    v = _v(_result(mods="hog", d=[_p(30, modality="hog", multimodal=False)]), "5d")
    assert v["status"] == "differs" and v["why"] == "no ensemble among the feature sets studied"
