"""Seed 004 experiments (dynlcd.experiments.partition_surface, table1): protocol on a tiny synthetic set."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dynlcd.experiments import partition_surface, table1


def test_wilson_by_hand():
    lo, hi = table1.wilson(17, 18)
    assert lo == pytest.approx(0.7421, abs=1e-3) and hi == pytest.approx(0.9901, abs=1e-3)
    assert table1.wilson(0, 5)[0] == 0.0 and table1.wilson(0, 0) == (0.0, 1.0)  # no accepted loop: vacuous


def test_precision_at_recall():
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    correct = np.array([True, False, True, True])
    has = np.ones(4, bool)
    assert table1.precision_at_recall(scores, correct, has, 0.25) == 1.0
    assert table1.precision_at_recall(scores, correct, has, 0.5) == pytest.approx(3 / 4)  # interpolated
    assert np.isnan(table1.precision_at_recall(scores, correct, has, float("nan")))


def _rows():
    def row(method, setting, split, tp, n, ap):
        return dict(dataset="d", method=method, setting=setting, split=split, tp=tp, n_accepted=n, average_precision=ap,
                    recall_at_full_precision=0.0, descriptors=16.0)
    return [row("fixed", "4x4", "val", 5, 10, 0.2), row("fixed", "8x8", "val", 2, 2, 0.9),
            row("fixed", "8x8, window 2x", "val", 4, 5, 0.5), row("salient", "SURF 100", "val", 0, 1, 0.1)]


def test_choose_needs_enough_true_loops_then_ranks_by_ap():
    rows = _rows()
    assert partition_surface.choose(rows, "d", "fixed")["setting"] == "8x8, window 2x"
    assert partition_surface.choose(rows, "d", "fixed", min_true_loops=5)["setting"] == "4x4"
    assert partition_surface.choose(rows, "d", "salient") is None


def test_grid_configs_cover_grid_times_window():
    c = partition_surface.Conf(counts=(4, 8), cells=(20,), coverages=(1.0, 2.0))
    g = partition_surface.grid_configs(c)
    assert len(g) == 6 and {x.coverage for x in g} == {1.0, 2.0} and g[-1].cell == (20, 20)


def test_surface_and_table_on_a_tiny_synthetic_folder(tmp_path):
    rng = np.random.default_rng(0)
    seq = tmp_path / "sequences" / "00" / "image_0"
    seq.mkdir(parents=True)
    import cv2

    places = [np.uint8(255 * cv2.GaussianBlur(rng.random((60, 80)), (0, 0), 1.5)) for _ in range(12)]
    frames = places + places  # the route twice
    poses = np.tile(np.eye(4), (24, 1, 1))
    poses[:, 0, 3] = np.r_[np.arange(12), np.arange(12)] * 10.0
    for i, im in enumerate(frames):
        cv2.imwrite(str(seq / f"{i:06d}.png"), im)
    (tmp_path / "poses").mkdir()
    np.savetxt(tmp_path / "poses" / "00.txt", poses[:, :3, :].reshape(24, 12))
    (tmp_path / "sequences" / "00" / "times.txt").write_text("".join(f"{i:.1f}\n" for i in range(24)))
    (tmp_path / "empty").mkdir()  # a data root without the corridor: real rows skipped
    conf = partition_surface.Conf(data_root=str(tmp_path / "empty"), counts=(4,), cells=(), coverages=(1.0, 2.0),
                                  surf_thresholds=(100.0,), synthetic=str(tmp_path), synth_scale=1.0,
                                  synth_radius=1.0, synth_min_gap=5, block_frames=3, min_true_loops=1)
    rows = partition_surface.main(conf, cache_dir=tmp_path / "cache")
    assert {r["setting"] for r in rows} == {"SURF 100", "4x4", "4x4, window 2x"}
    assert {r["split"] for r in rows} == {"val", "test"}
    assert all(r["n_loops"] > 0 for r in rows)  # both splits hold loops
    again = partition_surface.main(conf, cache_dir=tmp_path / "cache")  # from the cache: same numbers
    assert [r["tp"] for r in again] == [r["tp"] for r in rows]
    # the surface's points as Dask tasks (no cache): the serial rows, in the serial order
    pytest.importorskip("distributed")
    from dynlcd.parallel import client

    with client(workers=2, processes=False) as c:
        dask = partition_surface.main(conf, client=c, use_cache=False)
    assert json.dumps(dask, default=str) == json.dumps(rows, default=str)
    res = table1.main(table1.Conf(surface=conf), cache_dir=tmp_path / "cache")
    assert {r["method"] for r in res.table} <= {"salient", "fixed"}
    for r in res.table:
        assert r["tp"] <= r["accepted"] and (r["accepted"] == 0 or r["wilson_lo"] <= r["precision"] <= r["wilson_hi"])
    with pytest.raises(ValueError, match="synthetic"):
        partition_surface.main(partition_surface.Conf(synthetic=str(tmp_path / "nope"), data_root=str(tmp_path / "empty")),
                               use_cache=False)
    with pytest.raises(ValueError, match="rules"):
        table1.main(table1.Conf(surface=conf, rules=("nope",)))
