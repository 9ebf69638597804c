"""Issue 17's check of the seed-001 tables: paired differences between two pipelines on the same queries."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from dynlcd.experiments import table3, table3_realtime


def _town(seed: int, rng: np.random.Generator, n: int = 120, thresholds=(25,)) -> dict:
    has = rng.random(n) < 0.5
    rows = {}
    for name in ("baseline", "fused", table3.ORACLE):
        c = has & (rng.random(n) < 0.8)
        r = {"sim_s": rng.random(n) + c, "sim_c": c, "has": has, "r1": c & has, "rk": has}
        for t in thresholds:
            r[f"ver{t}_s"], r[f"ver{t}_c"], r[f"ver{t}_tier"] = rng.random(n) + c, c, np.ones(n, int)
        rows[name] = {k: np.asarray(v).tolist() for k, v in r.items()}
    return {"seed": seed, "frames": n + 10, "queries": n, "loop_queries": int(has.sum()), "rows": rows}


def _result(towns):
    return {"conf": {"thresholds": (25,), "n_boot": 200}, "towns": towns}


def test_identical_runs_differ_by_nothing():
    rng = np.random.default_rng(1)
    ref = _result([_town(201, rng), _town(202, rng)])
    d = table3_realtime.paired_differences(ref, copy.deepcopy(ref))
    assert len(d) == 3 * 4 and all(r["diff"] == 0 and r["within noise"] for r in d)
    assert d[0]["queries"] == 240 and d[0]["loop queries"] == sum(t["loop_queries"] for t in ref["towns"])


def test_a_worse_candidate_is_outside_the_noise():
    rng = np.random.default_rng(2)
    ref = _result([_town(201, rng)])
    cand = copy.deepcopy(ref)
    r = cand["towns"][0]["rows"]["fused"]
    r["r1"] = [False] * len(r["r1"])              # R@1 collapses to 0 for the fused row only
    d = table3_realtime.paired_differences(ref, cand)
    bad = d.where(row="fused", metric="R@1")[0]
    assert bad["diff"] < -0.5 and bad["high"] < 0 and not bad["within noise"]
    assert d.where(row="baseline", metric="R@1")[0]["within noise"]


def test_other_towns_are_refused():
    rng = np.random.default_rng(3)
    ref = _result([_town(201, rng)])
    with pytest.raises(ValueError, match=r"candidate: expected the reference's towns"):
        table3_realtime.paired_differences(ref, _result([_town(202, rng)]))


def test_the_runs_share_towns_frames_and_rows_and_differ_where_they_should():
    cs = table3_realtime.run_confs("full")
    ref, gt, odo = cs["reference"], cs["candidate"], cs["candidate, odometry"]
    assert ref.pipeline == table3.confs["full"].pipeline and gt.pipeline == odo.pipeline == "fused-realtime"
    assert ref.test_seeds == gt.test_seeds == odo.test_seeds == (201,)
    assert ref.odometry is None and gt.odometry is None and odo.odometry == table3_realtime.OdometryNoise()
    assert dict(ref.overrides)["camera.width"] == 1241 and dict(ref.overrides)["camera.height"] == 376
    assert ref.overrides == gt.overrides == odo.overrides and ref.rows == table3_realtime.ROWS
    base = table3_realtime.run_confs("smoke")["reference"]        # camera="base": the base conf's camera
    assert dict(base.overrides)["camera.width"] == 310


def test_rows_that_need_other_towns_are_refused():
    with pytest.raises(ValueError, match="towns of their own"):
        table3_realtime.RealtimeTablesConf(rows=("baseline", "constant"))
    with pytest.raises(ValueError, match="camera"):
        table3_realtime.RealtimeTablesConf(camera="huge")


def test_report_names_what_is_outside_the_noise():
    rng = np.random.default_rng(4)
    ref = _result([_town(201, rng)])
    cand = copy.deepcopy(ref)
    cand["towns"][0]["rows"]["fused"]["r1"] = [False] * ref["towns"][0]["queries"]
    ref["conf"] |= {"pipeline": "town", "overrides": []}
    res = {"conf": {"candidate": "fused-realtime"}, "runs": {"reference": ref},
           "differences": {"candidate": table3_realtime.paired_differences(ref, cand)}}
    text = table3_realtime.report(res)
    assert "11 of 12" in text and "fused / R@1" in text and "120 queries" in text and "620 x 188" in text


def test_assemble_bootstraps_once_per_conf_and_towns(monkeypatch):
    rng = np.random.default_rng(5)
    towns = [_town(201, rng, thresholds=(25, 40, 60))]
    for name in table3.ROWS:
        towns[0]["rows"].setdefault(name, towns[0]["rows"]["baseline"])
    conf = table3.Table3Conf(test_seeds=(201,), n_boot=150, val_seeds=(101,))
    calls = []
    real = table3.differences
    monkeypatch.setattr(table3, "differences", lambda r, *a: calls.append(1) or real(r, *a))
    a = table3.assemble(conf, towns)
    a["differences"][0]["diff"] = 99.0                       # a caller's edit does not reach the memo
    b = table3.assemble(conf, copy.deepcopy(towns))
    assert len(calls) == 1 and b["differences"][0]["diff"] != 99.0
    other = copy.deepcopy(towns)
    other[0]["rows"]["fused"]["r1"] = [False] * len(other[0]["rows"]["fused"]["r1"])
    table3.assemble(conf, other)
    assert len(calls) == 2
