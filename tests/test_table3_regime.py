"""Table 3 and Fig. 7 in the paper's regime (issue 29): the confs, their loop-query counts, the trained NetVLAD."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dynlcd.experiments import baseline_diagnosis as bd
from dynlcd.experiments import fig7, table3

REGIME = ("regime-full", "regime-full-kitti-like")


@pytest.mark.parametrize("name", REGIME)
def test_the_full_regime_confs_have_at_least_200_loop_queries(name):
    # counted on the planned ego track (no sensor rendered), with the conf's own ground-truth rule
    per_town = table3.loop_queries(name)
    assert sorted(per_town) == sorted(table3.confs[name].test_seeds)
    assert sum(per_town.values()) >= 200, per_town


def test_every_fig7_regime_point_has_at_least_200_loop_queries():
    for _, c in fig7.point_confs("regime-full"):
        assert sum(table3.loop_queries(c).values()) >= 200


def test_planned_poses_are_the_rendered_poses():
    """The cheap count reads the same poses data_synth writes (a short LiDAR-only regime town)."""
    conf = dataclasses.replace(table3.confs["regime-smoke-kitti-like"], frames=12)
    ds, _ = table3.town_data(conf, 201, write_images=False)
    planned = table3.planned_poses(conf, 201)
    assert planned.shape == (12, 4, 4)
    np.testing.assert_allclose(planned, np.asarray(ds.poses, float), atol=1e-5)


def test_the_regime_confs_are_the_regime_presets_with_the_trained_netvlad():
    for name in (*REGIME, "regime-smoke", "regime-smoke-kitti-like"):
        c = table3.confs[name]
        assert c.preset in ("kitti-loops", "high-dynamic-loops")
        assert c.netvlad == "trained" and c.train in bd.train_confs
        tc = bd.train_confs[c.train]
        assert tc.preset == "kitti-loops" and not set(tc.seeds) & set(c.test_seeds + c.val_seeds)
    # the towns 28a judges against the regime bands: the same seeds, frames and spacing
    d, t = bd.confs["regime-full"], table3.confs["regime-full-kitti-like"]
    assert (d.preset, d.seeds, d.frames, d.step, d.train) == (t.preset, t.test_seeds, t.frames, t.step, t.train)
    for _, c in fig7.point_confs("regime-full"):
        assert c.preset.endswith("-loops") and c.netvlad == "trained" and c.step == 1.0


def test_conf_refuses_a_trained_netvlad_it_cannot_use():
    with pytest.raises(ValueError, match="train"):
        table3.Table3Conf(netvlad="trained")
    with pytest.raises(ValueError, match="train"):
        table3.Table3Conf(train="regime-full")                            # k-means with a training conf
    with pytest.raises(ValueError, match="expected one of"):
        table3.Table3Conf(netvlad="trained", train="no-such-conf")
    with pytest.raises(ValueError, match="pipeline"):
        table3.Table3Conf(netvlad="trained", train="regime-full", pipeline="fast")
    with pytest.raises(ValueError, match="training towns"):
        table3.Table3Conf(netvlad="trained", train="regime-full", test_seeds=(211,))


def test_a_trained_vocabulary_is_the_trained_layer_unchanged():
    from dynlcd.netvlad import NetVLADLayer

    rng = np.random.default_rng(0)
    layer = NetVLADLayer(dim=8, n_clusters=4).init_from_descriptors(rng.normal(size=(200, 8)).astype(np.float32),
                                                                    seed=0)
    conf = table3.Table3Conf(netvlad="trained", train="regime-full")

    class Pipe:
        config = type("C", (), {"extractor": "alike-t"})()

    got = table3._vocabulary(conf, Pipe(), None, {"config": {"extractor": "alike-t"},
                                                  "layers": {"bev/1": bd._layer_state(layer)}})
    x = rng.normal(size=(30, 8)).astype(np.float32)
    np.testing.assert_allclose(got.describe(x), layer.describe(x), rtol=1e-6)
    with pytest.raises(ValueError, match="trained on"):
        table3._vocabulary(conf, Pipe(), None, {"config": {"extractor": "builtin"},
                                                "layers": {"bev/1": bd._layer_state(layer)}})
    with pytest.raises(ValueError, match="bev/1"):
        table3._vocabulary(conf, Pipe(), None, None)
