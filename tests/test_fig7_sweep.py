"""Fig. 7 as a sweep of (point, town) tasks: on a LocalCluster it equals the serial run; Table 3 shares its cache."""

from __future__ import annotations

import dataclasses
import json

import pytest

from dynlcd._presets import Presets
from dynlcd.experiments import fig7, table3

pytest.importorskip("distributed")

#: the test conf of Table 3 with the curve's rows only (no validation towns, no no-traffic world)
TINY = dataclasses.replace(table3.confs["test"], rows=fig7.ROWS, n_boot=150)


#: the curve of the tests: the tiny Table 3 point and the no-traffic density
CURVE = fig7.Fig7Conf(base="tiny", tables=("tiny",), points=fig7.DENSITIES[:1])


def _with_preset(name, conf):
    """Table 3's presets with one more (``Presets`` is read-only, so the tests swap the whole mapping)."""
    return Presets(table3.confs.kind, {**table3.confs, name: conf})


@pytest.fixture
def tiny(monkeypatch):
    monkeypatch.setattr(table3, "confs", _with_preset("tiny", TINY))
    return CURVE


def _plain(result):
    return json.loads(json.dumps({"points": list(result["points"]), "rule": result["rule"],
                                  "results": {k: {"towns": r["towns"], "summary": list(r["summary"]),
                                                  "differences": list(r["differences"])}
                                              for k, r in result["results"].items()}}, default=str))


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The serial sweep, once for the module (the Dask runs, quiet and beside a CPU hog, compare with it)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(table3, "confs", _with_preset("tiny", TINY))
        return fig7.main(CURVE, cache_dir=tmp_path_factory.mktemp("serial"))


def test_sweep_on_a_local_cluster_equals_the_serial_run(tiny, serial, tmp_path, dask_processes, load):
    dask = fig7.main(tiny, cache_dir=tmp_path / "dask", client=dask_processes)
    pts = serial["points"]
    assert [r["point"] for r in pts] == ["no traffic", "high-dynamic (Table 3)"]     # sorted by the dynamic share
    assert pts[0]["dynamic keypoints"] == 0.0 < pts[1]["dynamic keypoints"]
    assert _plain(dask) == _plain(serial)
    # each (point, town) task is cached: the Table 3 point is Table 3 itself, read back without recomputing
    t3 = table3.main(TINY, cache_dir=tmp_path / "dask")
    assert t3["towns"] == dask["results"]["high-dynamic (Table 3)"]["towns"]
    cached = sorted(p.name for p in (tmp_path / "dask").rglob("*.json"))
    assert len(cached) == 2, cached


def test_points_are_the_tables_then_the_densities(tiny):
    pcs = fig7.point_confs(tiny)
    assert pcs[0][1] == TINY                      # same conf, so the same cached towns
    assert pcs[1][1].preset == "kitti-like" and ("dynamic_ratio", 0.0) in pcs[1][1].overrides
    assert pcs[1][1].rows == fig7.ROWS and pcs[1][1].test_seeds == TINY.test_seeds


def test_a_table_on_other_towns_is_refused(monkeypatch):
    monkeypatch.setattr(table3, "confs", _with_preset("other", dataclasses.replace(TINY, test_seeds=(205,))))
    with pytest.raises(ValueError, match="points must share towns"):
        fig7.point_confs(fig7.Fig7Conf(base="test", tables=("other",)))


def test_assemble_refuses_towns_out_of_order():
    with pytest.raises(ValueError, match=r"towns: expected the seeds \[201\]"):
        table3.assemble(TINY, [{"seed": 202}])
