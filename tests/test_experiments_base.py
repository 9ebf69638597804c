"""dynlcd.experiments._base: conf resolution, the result cache, tidy tables."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from dynlcd._presets import Presets
from dynlcd.experiments import Table, cached, resolve_conf


@dataclass(frozen=True)
class Conf:
    a: int = 1
    b: str = "x"


def test_resolve_conf_by_name_and_overrides():
    confs = {"smoke": Conf(), "full": Conf(a=5)}
    assert resolve_conf("full", confs) == Conf(a=5)
    assert resolve_conf(Conf(), confs, b="y") == Conf(b="y")
    with pytest.raises(ValueError, match="unknown conf preset 'nope'"):
        resolve_conf("nope", confs)
    with pytest.raises(ValueError, match=r"unknown conf setting\(s\) \['c'\]"):
        resolve_conf("smoke", confs, c=1)
    # the one implementation: a Presets' resolve and resolve_conf answer alike, errors included
    P = Presets("demo", confs)
    assert resolve_conf("full", P, b="z") == P.resolve("full", b="z") == P.get_conf("full", b="z") == Conf(a=5, b="z")
    with pytest.raises(ValueError, match=r"unknown demo setting\(s\) \['c'\]"):
        resolve_conf(Conf(), P, c=1)
    with pytest.raises(ValueError, match="unknown demo preset 'nope'"):
        resolve_conf("nope", P)
    with pytest.raises(TypeError, match="expected a Conf or a demo preset name, got dict"):
        resolve_conf({"a": 1}, P)


def test_cache_computes_once_per_conf(tmp_path):
    calls = []

    def compute():
        calls.append(1)
        return {"v": np.float64(0.5), "arr": np.arange(3), "nan": float("nan")}

    first = cached("exp", Conf(), compute, inputs=[], cache_dir=tmp_path)
    second = cached("exp", Conf(), compute, inputs=[], cache_dir=tmp_path)
    assert first == second == {"v": 0.5, "arr": [0, 1, 2], "nan": "nan"}
    assert len(calls) == 1
    cached("exp", Conf(a=2), compute, inputs=[], cache_dir=tmp_path)
    assert len(calls) == 2
    files = sorted((tmp_path / "exp").iterdir())
    assert len(files) == 2 and all(f.suffix == ".json" for f in files)  # no temporary left behind


def test_damaged_cache_entry_is_recomputed(tmp_path):
    cached("exp", Conf(), lambda: [1], inputs=[], cache_dir=tmp_path)
    (entry,) = (tmp_path / "exp").iterdir()
    entry.write_text("{not json")
    assert cached("exp", Conf(), lambda: [2], inputs=[], cache_dir=tmp_path) == [2]
    assert json.loads(entry.read_text())["result"] == [2]


def test_use_cache_false_writes_nothing(tmp_path):
    assert cached("exp", Conf(), lambda: [3], inputs=[], cache_dir=tmp_path, use_cache=False) == [3]
    assert not (tmp_path / "exp").exists()


def test_table_columns_filter_and_markdown():
    t = Table([{"m": "a", "ap": 0.51234}, {"m": "b", "ap": float("nan"), "n": 3}])
    assert t.columns == ["m", "ap", "n"]
    assert t.column("m") == ["a", "b"]
    assert t.where(m="b")[0]["n"] == 3
    md = t.to_markdown(digits=2).splitlines()
    assert md[0] == "| m | ap | n |" and md[2] == "| a | 0.51 |  |" and md[3] == "| b | nan | 3 |"
    assert t.to_markdown(["ap", "m"], labels={"ap": "AP"}).splitlines()[:3] == ["| AP | m |", "|---|---|", "| 0.512 | a |"]
    with pytest.raises(KeyError, match="no column 'zz'"):
        t.column("zz")
