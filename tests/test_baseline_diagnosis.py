"""The seed-001 baseline diagnosis and the regime bands of issue 29."""

import math

import pytest

from dynlcd.experiments import baseline_diagnosis as B


def test_regime_bands_are_the_ones_fixed_before_the_run():
    # written down before any regime preset was measured (issue 29); a change here is a change of the claim
    assert B.REGIME_BANDS["similarity_ap"][:2] == ("min", 0.85)
    assert B.REGIME_BANDS["top5"][:2] == ("min", 0.90)
    assert B.REGIME_BANDS["wrong_verified"][0] == "max" and B.REGIME_BANDS["wrong_verified"][2] == 0.02
    assert B.REGIME_BANDS["ground_roughness"] == ("ratio", 0.75, 1.3)
    assert B.REGIME_BANDS["spacing"] == ("ratio", 0.75, 1.3)
    assert B.REGIME_INLIERS == 25
    assert "08" not in B.REAL_SEQUENCES and "00" in B.REAL_SEQUENCES


def test_judge_each_kind_of_band():
    assert B.judge("similarity_ap", 0.85) and not B.judge("similarity_ap", 0.849)
    assert B.judge("top5", 0.95) and not B.judge("top5", 0.5)
    assert B.judge("wrong_verified", 0.02) and not B.judge("wrong_verified", 0.021)
    assert B.judge("ground_roughness", 0.065, 0.065) and not B.judge("ground_roughness", 0.01, 0.065)
    assert B.judge("ground_roughness", 0.065, None) is None
    assert B.judge("unrelated_inliers", (8, 14), (6, 16)) and not B.judge("unrelated_inliers", (12, 23), (6, 16))
    assert B.judge("unrelated_inliers", (8, 14), None) is None
    assert B.judge("reverse_share", 0.10, 0.16) and not B.judge("reverse_share", 0.77, 0.16)
    assert B.judge("similarity_ap", math.nan) is None
    with pytest.raises(ValueError, match="expected one of"):
        B.judge("ap", 0.9)


def _poses(xy, yaw):
    """KITTI camera-frame poses (y down, z forward) at ground positions ``xy`` (x, z) with headings ``yaw``."""
    import numpy as np

    P = np.tile(np.eye(4), (len(xy), 1, 1))
    for k, ((x, z), a) in enumerate(zip(xy, yaw, strict=True)):
        c, s = np.cos(a), np.sin(a)
        P[k, :3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]   # forward (column 2) = (sin a, 0, cos a)
        P[k, :3, 3] = (x, 0.0, z)
    return P


def test_directions_and_ranks_on_a_hand_made_drive():
    import numpy as np

    from dynlcd.groundtruth import loop_pairs
    from dynlcd.retrieval import Candidates

    # 0..59 drive north along x = 0; 60..119 come back south along x = 1 (reverse); 120..179 north again at x = 0.5
    z = np.r_[np.arange(60.0), np.arange(60.0)[::-1], np.arange(60.0)]
    x = np.r_[np.zeros(60), np.ones(60), np.full(60, 0.5)]
    yaw = np.r_[np.zeros(60), np.full(60, np.pi), np.zeros(60)]
    P = _poses(np.c_[x, z], yaw)
    truth = loop_pairs(P, radius=2.0, min_gap=50, causal=True)
    d = B._directions(P, truth)
    assert set(d[:60]) == {-1}
    assert (d[120:170] == 0).all()          # same way as the first pass (its nearest match)
    rev = d[60:120]
    assert (rev[rev >= 0] == 2).all() and (rev >= 0).sum() > 20
    # ranks: query 150's true matches are frames near z = 30 of the first pass (and the return)
    cands = Candidates(np.array([[5, 30, 31], [1, 2, 3]]), np.zeros((2, 3)), np.array([150, 10]))
    assert B._ranks(cands, truth, 3).tolist() == [1, -1]
    assert B._ranks(cands, truth, 1).tolist() == [-1, -1]


def test_subset_keeps_each_frames_rotations_and_poses():
    import numpy as np

    from dynlcd.pipeline import FrameFeatures, SequenceFeatures

    def ff(k):
        return FrameFeatures(np.full((2, 2), k, float), np.zeros((2, 2), np.float32), np.zeros((2, 4), np.float32),
                             np.zeros((2, 4), np.float32), np.ones(2, bool))

    frames = [ff(k) for k in range(9)]
    sf = SequenceFeatures(frames, rotated={k: [frames[k], ff(100 + k)] for k in range(3, 9)}, angles=np.array([0, 180.0]),
                          poses_lidar=np.tile(np.eye(4), (9, 1, 1)) * np.arange(9)[:, None, None])
    sub = B._subset(sf, 4)
    assert len(sub) == 3 and [f.xy[0, 0] for f in sub] == [0, 4, 8]
    assert sorted(sub.rotated) == [1, 2] and sub.rotated[2][1].xy[0, 0] == 108
    assert sub.poses_lidar[1][0, 0] == 4
    assert B._subset(sf, 1) is sf


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("diag")


@pytest.fixture(scope="module")
def small_run(cache):
    return B.main("test", cache_dir=cache)


def test_small_run_tables_are_consistent(small_run):
    r = small_run
    rt = B.retrieval_table(r)
    assert {row["vocabulary"] for row in rt} == {"kmeans", "trained"}
    t = r["towns"][0]["levels"]["1"]
    n = int(sum(t["has"]))
    assert n == t["loop_queries"] > 0
    for row in rt:
        assert row["loop queries"] == n
        assert row["top1_value"] <= row["top5_value"] <= row["top25_value"]
        assert row["top1_low"] <= row["top1_value"] <= row["top1_high"]
    # every retrieved pair is right or wrong, and near/far split the wrong ones
    groups = B.inlier_groups(r)
    pairs = r["towns"][0]["levels"]["1"]["pairs"]["kmeans"]
    assert sum(len(groups[k]) for k in list(groups)[:3]) == len(pairs)
    assert len(B.regime(r)) == len(B.REGIME_BANDS)
    wp = B.wrong_places(r)
    assert [row["min inliers"] for row in wp if row["vocabulary"] == "kmeans"] == list(r["conf"]["thresholds"])
    assert "AP (similarity)" in {row["metric"] for row in B.factors(r)}


def test_trained_layer_is_made_here_and_deterministic(small_run, cache):
    import numpy as np

    a = B.train("test", cache_dir=cache)           # cached by the run
    b = B.train("test", use_cache=False)
    assert a == b                                   # same towns and seed, the same weights
    layer = B.trained_layer("test", cache_dir=cache)
    assert layer.output_dim == 16 * layer.config.dim
    assert np.isfinite(a["layers"]["bev/1"]["loss"]).all()
    with pytest.raises(ValueError, match="layers"):
        B.trained_layer("test", kind="camera", cache_dir=cache)


def test_unrelated_pairs_are_checked_at_every_rotation_as_the_real_ones(small_run):
    """Under the odometry rotation search too, an unrelated pair's inliers are the best of every rotation (issue 29):
    the same number as the real pairs' check (``calibration._false_verifications``) made from the raw frames."""
    import dataclasses

    from dynlcd.pipeline import LoopPipeline, verify_pair

    conf = B.confs["test"]
    ds = B._dataset(conf.preset, conf.overrides, conf.seeds[0], conf.frames, conf.step, images=False)
    base = B._pipeline(conf.pipeline, (), None)
    pipe = LoopPipeline(dataclasses.replace(base.config, rotation_search="odometry"))
    assert pipe.config.rotations > 1
    sf = pipe.extract(ds)
    qs, js = [60, 75, 85], [5, 20, 30]
    got = B._unrelated_checks(pipe, sf, qs, js)
    want = []
    for q, j in zip(qs, js, strict=True):
        _, _, rotated = pipe.query_features(ds[q], None)
        target, _ = pipe.frame_features(ds[j], None)
        want.append(int(verify_pair(rotated, target, pipe.config.ransac, angles=pipe.angles,
                                    seed=pipe.config.seed).n_inliers))
    assert got == want
    assert len(sf.query(qs[0], pipe.config)) == pipe.config.rotations
