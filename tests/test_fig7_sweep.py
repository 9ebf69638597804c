"""Fig. 7 as a sweep of (level, town) tasks: on a LocalCluster it equals the serial run; Table 3 shares its cache."""

from __future__ import annotations

import dataclasses
import json

import pytest

from dynlcd.experiments import fig7, table3

pytest.importorskip("distributed")

#: the test conf of Table 3 without its no-traffic world (one rendering less per level)
TINY = dataclasses.replace(table3.confs["test"], no_traffic=False, n_boot=50)


@pytest.fixture
def tiny(monkeypatch):
    monkeypatch.setitem(table3.confs, "tiny", TINY)
    return fig7.Fig7Conf(base="tiny")


def _plain(result):
    return json.loads(json.dumps({"levels": list(result["levels"]),
                                  "results": {k: {"towns": r["towns"], "summary": list(r["summary"]),
                                                  "differences": list(r["differences"])}
                                              for k, r in result["results"].items()}}, default=str))


def test_sweep_on_a_local_cluster_equals_the_serial_run(tiny, tmp_path, dask_processes, load):
    serial = fig7.main(tiny, cache_dir=tmp_path / "serial")
    dask = fig7.main(tiny, cache_dir=tmp_path / "dask", client=dask_processes)
    assert [r["level"] for r in serial["levels"]] == ["kitti-like", "high-dynamic"]
    assert serial["results"]["kitti-like"]["towns"][0]["moving_share_points"] < \
        serial["results"]["high-dynamic"]["towns"][0]["moving_share_points"]
    assert _plain(dask) == _plain(serial)
    # each (level, town) task is cached: the top level is Table 3 itself, read back without recomputing
    t3 = table3.main(TINY, cache_dir=tmp_path / "dask")
    assert t3["towns"] == dask["results"]["high-dynamic"]["towns"]
    cached = sorted(p.name for p in (tmp_path / "dask").rglob("*.json"))
    assert len(cached) == 2, cached


def test_level_confs_top_level_is_table3s_conf(tiny):
    levels = fig7.level_confs(tiny)
    assert levels[-1][1] == TINY                      # same conf, so the same cached towns
    assert levels[0][1].preset == "kitti-like" and levels[0][1].no_traffic is False


def test_assemble_refuses_towns_out_of_order():
    with pytest.raises(ValueError, match=r"towns: expected the seeds \[201\]"):
        table3.assemble(TINY, [{"seed": 202}])
