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


def test_the_reference_run_is_table3s_own_conf():
    assert table3_realtime._conf(table3_realtime.confs["full-all-towns"], "town") == table3.confs["full"]
    one = table3_realtime._conf(table3_realtime.confs["full"], "town")     # one town of Table 3: its cached town
    assert one.test_seeds == (201,) and dataclasses_replace_equal(one, table3.confs["full"], test_seeds=True)
    one = table3_realtime.RealtimeTablesConf(test_seeds=(202,))
    assert table3_realtime._conf(one, "town-realtime").test_seeds == (202,)


def test_a_pipeline_other_than_table3s_skips_the_no_traffic_world():
    c = table3_realtime._conf(table3_realtime.confs["full-all-towns"], "town-realtime")
    assert c.pipeline == "town-realtime" and c.no_traffic is False
    assert dataclasses_replace_equal(c, table3.confs["full"])


def dataclasses_replace_equal(a, b, test_seeds=False):
    import dataclasses

    extra = {"test_seeds": b.test_seeds} if test_seeds else {}
    return dataclasses.replace(a, pipeline=b.pipeline, no_traffic=b.no_traffic, **extra) == b


def test_report_names_what_is_outside_the_noise():
    rng = np.random.default_rng(4)
    ref = _result([_town(201, rng)])
    cand = copy.deepcopy(ref)
    cand["towns"][0]["rows"]["fused"]["r1"] = [False] * ref["towns"][0]["queries"]
    res = {"conf": {"reference": "town", "candidate": "town-realtime"}, "candidate": {"conf": {"test_seeds": [201]}},
           "differences": table3_realtime.paired_differences(ref, cand)}
    text = table3_realtime.report(res)
    assert "11 of 12" in text and "fused / R@1" in text and "120 queries" in text


def test_assemble_bootstraps_once_per_conf_and_towns(monkeypatch):
    rng = np.random.default_rng(5)
    towns = [_town(201, rng, thresholds=(25, 40, 60))]
    for name in table3.ROWS:
        towns[0]["rows"].setdefault(name, towns[0]["rows"]["baseline"])
    conf = table3.Table3Conf(test_seeds=(201,), n_boot=30)
    calls = []
    real = table3.differences
    monkeypatch.setattr(table3, "differences", lambda r: calls.append(1) or real(r))
    a = table3.assemble(conf, towns)
    a["differences"][0]["diff"] = 99.0                       # a caller's edit does not reach the memo
    b = table3.assemble(conf, copy.deepcopy(towns))
    assert len(calls) == 1 and b["differences"][0]["diff"] != 99.0
    other = copy.deepcopy(towns)
    other[0]["rows"]["fused"]["r1"] = [False] * len(other[0]["rows"]["fused"]["r1"])
    table3.assemble(conf, other)
    assert len(calls) == 2
