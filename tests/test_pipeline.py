"""The pipeline end to end on a small synthetic pole world, run folders, the CLI, and the real KITTI loop."""

import json
from dataclasses import dataclass, replace

import numpy as np
import pytest

from dynlcd.pipeline import (
    PIPELINE_PRESETS,
    LoopPipeline,
    PipelineConfig,
    RunFolderError,
    read_run,
    verify_pair,
    write_run,
)
from dynlcd.verify import RansacConfig


@dataclass
class _Frame:
    index: int
    scan: np.ndarray
    image_0: None = None
    image_2: None = None


class PoleWorld:
    """A tiny dataset: poles of random radius in a 160 m square, a circle driven twice."""

    def __init__(self, n_per_lap=40, laps=2, radius=25.0, seed=0):
        rng = np.random.default_rng(seed)
        self.poles = rng.uniform(-80, 80, size=(260, 2))
        self.heights = rng.uniform(0.5, 1.4, size=260)
        self.sizes = rng.uniform(0.2, 1.2, size=260)
        th = np.tile(np.linspace(0, 2 * np.pi, n_per_lap, endpoint=False), laps)
        lap = np.repeat(np.arange(laps), n_per_lap)
        r = radius + 0.4 * lap
        yaw = th + np.pi / 2
        T = np.tile(np.eye(4), (len(th), 1, 1))
        T[:, 0, 3], T[:, 1, 3] = r * np.cos(th), r * np.sin(th)
        T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = np.cos(yaw), -np.sin(yaw), np.sin(yaw), np.cos(yaw)
        self.poses_lidar = T
        self.calib = None
        self.rng = rng

    def __len__(self):
        return len(self.poses_lidar)

    def __getitem__(self, i):
        T = self.poses_lidar[i]
        d = np.linalg.norm(self.poles - T[:2, 3], axis=1)
        sel = np.flatnonzero((d < 45) & (d > 2))
        pts = []
        for p in sel:
            a = np.linspace(0, 2 * np.pi, 10, endpoint=False)
            z = np.linspace(-1.6, self.heights[p], 8)
            ring = self.poles[p] + self.sizes[p] * np.c_[np.cos(a), np.sin(a)]
            xy = np.repeat(ring, len(z), axis=0)
            pts.append(np.c_[xy, np.tile(z, len(a))])
        w = np.concatenate(pts)
        local = (w[:, :2] - T[:2, 3]) @ T[:2, :2]
        scan = np.c_[local, w[:, 2], np.full(len(w), 0.5)].astype(np.float32)
        return _Frame(i, scan)


@pytest.fixture(scope="module")
def world():
    return PoleWorld()


@pytest.fixture(scope="module")
def small_config():
    return replace(PIPELINE_PRESETS["fast"], name="fast", exclusion=15, k=10, verify_top=3, rotations=1,
                   vocab_frames=40, n_clusters=8, ransac=RansacConfig(threshold=0.8, min_inliers=8))


@pytest.fixture(scope="module")
def run_result(world, small_config):
    from dynlcd.groundtruth import loop_pairs

    pl = LoopPipeline(small_config)
    feats = pl.extract(world)
    res = pl.run(world, feats=feats, variant="none")
    truth = loop_pairs(world.poses_lidar[:, :3, 3], radius=4.0, min_gap=15)
    return pl, feats, res, truth


def test_the_package_re_exports_the_layers():
    import dynlcd.metrics
    import dynlcd.pipeline as P
    import dynlcd.runs
    from dynlcd.pipeline.config import PIPELINE_PRESETS as presets

    assert P.paired_bootstrap is dynlcd.metrics.paired_bootstrap
    assert P.write_run is dynlcd.runs.write_run and P.RunFolderError is dynlcd.runs.RunFolderError
    assert presets is P.PIPELINE_PRESETS
    assert set(P.__all__) <= set(dir(P))
    assert dynlcd.runs.to_jsonable({"a": np.float32(1.5), "b": np.array([1, 2]), "c": float("nan")}) == \
        {"a": 1.5, "b": [1, 2], "c": None}


def test_presets_are_valid_and_named():
    for name, cfg in PIPELINE_PRESETS.items():
        assert cfg.name == name
        assert PipelineConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="unknown pipeline preset 'nope'; expected one of"):
        PipelineConfig.preset("nope")
    with pytest.raises(ValueError, match="unknown pipeline setting"):
        PipelineConfig.preset("fast", rotation=2)
    with pytest.raises(ValueError, match="variant"):
        PipelineConfig(variant="both")


def test_pipeline_finds_the_second_lap(run_result, world):
    pl, feats, res, truth = run_result
    m = res.metrics(truth, k=10)
    assert m["n_loops"] >= 30
    # most second-lap queries get a verified, correct closure
    assert m["average_precision"] > 0.8
    assert m["recall_at_top_k"] > 0.9
    assert len(res.closures) >= 25
    # the recovered relative pose matches ground truth for verified closures (metres)
    errs = []
    for c in res.closures:
        T = np.linalg.inv(world.poses_lidar[c["match"]]) @ world.poses_lidar[c["query"]]
        errs.append(np.hypot(c["dx"] - T[0, 3], c["dy"] - T[1, 3]))
    assert np.median(errs) < 0.5


def test_suppression_variants_give_weights_in_unit_interval(run_result, world):
    pl, feats, *_ = run_result
    for variant in ("cross-path", "persistence", "fused"):
        w = pl.suppress(feats, world.poses_lidar, variant)
        assert len(w) == len(feats)
        allw = np.concatenate(w)
        assert np.all((allw >= 0) & (allw <= 1))
    w = pl.suppress(feats, world.poses_lidar, "none")
    assert all(np.all(x == 1) for x in w)


def test_run_folder_roundtrip_and_refusals(run_result, small_config, tmp_path, world):
    pl, feats, res, truth = run_result
    m = res.metrics(truth, k=10)
    import os

    cwd = os.getcwd()
    try:  # a relative root is stored resolved: a gallery drawn from another folder reads the same frames
        os.chdir(tmp_path)
        out = write_run(tmp_path / "run", res, small_config, metrics=m, positions=world.poses_lidar[:, :3, 3],
                        meta=dict(dataset="poles", root="data/poles", convention=truth.convention))
    finally:
        os.chdir(cwd)
    for name in ("candidates.npz", "candidates.csv", "closures.csv", "closures.g2o", "closures_tum.txt",
                 "metrics.json", "run.json", "SHA256SUMS"):
        assert (out / name).is_file()
    assert not list(out.glob("*.tmp"))
    record, arrays = read_run(out)
    assert record["config"]["name"] == "fast"
    assert record["meta"]["root"] == str((tmp_path / "data" / "poles").resolve())
    assert record["layout"] == 2 and record["threads"]["policy"]["name"] == "reproducible"
    assert {lib["num_threads"] for lib in record["threads"]["libraries"] if lib["user_api"] == "blas"} == {1}
    sums = dict(line.split("  ")[::-1] for line in (out / "SHA256SUMS").read_text().splitlines())
    assert set(sums) == {"candidates.npz", "candidates.csv", "closures.csv", "closures.g2o", "closures_tum.txt",
                         "metrics.json", "run.json"}
    # run.json itself is covered: the radius edited from 4 to 400 is refused, not evaluated
    raw = (out / "run.json").read_text()
    edited = json.loads(raw)
    edited["meta"]["convention"]["radius"] = 400.0
    (out / "run.json").write_text(json.dumps(edited))
    with pytest.raises(RunFolderError, match=r"run.json: changed since the run wrote it"):
        read_run(out)
    (out / "run.json").write_text(raw)
    read_run(out)
    np.testing.assert_array_equal(arrays["best"], res.best)
    g2o = (out / "closures.g2o").read_text().splitlines()
    assert sum(line.startswith("EDGE_SE2") for line in g2o) == len(res.closures)
    # another config is refused, with the reason
    with pytest.raises(RunFolderError, match="fused"):
        read_run(out, config="fused")
    # same name but different settings than the current preset: refused
    with pytest.raises(RunFolderError, match="differ"):
        read_run(out, config="fast")
    # a changed file is refused
    (out / "closures.csv").write_text("tampered\n")
    with pytest.raises(RunFolderError, match="changed"):
        read_run(out)
    # an incomplete folder is refused
    (out / "run.json").unlink()
    with pytest.raises(RunFolderError, match="incomplete"):
        read_run(out)


def _write_kitti_layout(world, root, n=None):
    seq = root / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    (root / "poses").mkdir()
    n = len(world) if n is None else n
    Tr = np.eye(4)
    for i in range(n):
        world[i].scan.tofile(seq / "velodyne" / f"{i:06d}.bin")
    rows = world.poses_lidar[:n, :3, :].reshape(n, 12)
    np.savetxt(root / "poses" / "00.txt", rows, fmt="%.9e")
    np.savetxt(seq / "times.txt", np.arange(n) * 0.1, fmt="%.6e")
    P = np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]])
    with open(seq / "calib.txt", "w") as fh:
        for k in ("P0", "P1", "P2", "P3"):
            fh.write(f"{k}: " + " ".join(f"{v:.6e}" for v in P.ravel()) + "\n")
        fh.write("Tr: " + " ".join(f"{v:.6e}" for v in Tr[:3].ravel()) + "\n")


def test_cli_run_then_eval(world, tmp_path, capsys, monkeypatch):
    from dynlcd import pipeline as P
    from dynlcd.cli import main

    cfg = replace(PIPELINE_PRESETS["fast"], exclusion=15, k=10, verify_top=3, rotations=1, vocab_frames=40,
                  n_clusters=8, ransac=RansacConfig(threshold=0.8, min_inliers=8))
    monkeypatch.setitem(P.PIPELINE_PRESETS._presets, "fast", cfg)
    root = tmp_path / "kitti"
    _write_kitti_layout(world, root)
    out = tmp_path / "run"
    rc = main(["run", "--dataset", "kitti", "--root", str(root), "--sequence", "00", "--config", "fast",
               "--out", str(out), "--min-gap", "15", "--no-progress"])
    assert rc == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["average_precision"] > 0.8
    assert metrics["convention"]["min_gap"] == 15
    capsys.readouterr()
    assert main(["eval", str(out), "--config", "fast"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["average_precision"] == pytest.approx(metrics["average_precision"])
    # refused: another config, and an incomplete folder
    assert main(["eval", str(out), "--config", "fused"]) == 1
    assert "fused" in capsys.readouterr().err
    (out / "metrics.json").unlink()
    assert main(["eval", str(out)]) == 1
    assert "incomplete" in capsys.readouterr().err


# --------------------------------------------------------------------------- real KITTI


def _lidar_scan(root, seq, i):
    p = root / "kitti" / "odometry" / "dataset" / "sequences" / seq / "velodyne" / f"{i:06d}.bin"
    if not p.is_file():
        pytest.skip(f"{p} not in the shared data")
    return np.fromfile(p, np.float32).reshape(-1, 4)


def test_real_kitti_08_reverse_loop_and_00_rejections(shared_data):
    from dynlcd.datasets.kitti import KittiOdometry
    from dynlcd.features import alike_available

    weights = shared_data / "weights" / "alike"
    if not alike_available("alike-t", weights):
        pytest.skip("ALIKE weights not in the shared data")
    root = shared_data / "kitti" / "odometry" / "dataset"
    ds8 = KittiOdometry(root, "08", strict=False)
    pl = LoopPipeline("fused", weights=weights)
    f720, _ = pl.frame_features(_Frame(720, _lidar_scan(shared_data, "08", 720)))
    f1500, _, rotated = pl.query_features(_Frame(1500, _lidar_scan(shared_data, "08", 1500)))
    assert len(rotated) == pl.config.rotations and rotated[0] is f1500
    chk = verify_pair(rotated, f720, pl.config.ransac, angles=pl.angles, seed=0)
    T = np.linalg.inv(ds8.poses_lidar[720]) @ ds8.poses_lidar[1500]
    assert chk.verified
    assert np.hypot(*(chk.t - T[:2, 3])) < 1.0
    yaw = np.arctan2(T[1, 0], T[0, 0])
    assert abs(np.angle(np.exp(1j * (chk.angle - yaw)))) < np.deg2rad(5)
    # the 00 scans are other places: never verified against either 08 frame, at any rotation
    for i in (0, 1, 5, 15):
        _, _, rot0 = pl.query_features(_Frame(i, _lidar_scan(shared_data, "00", i)))
        for target in (f720, f1500):
            c = verify_pair(rot0, target, pl.config.ransac, angles=pl.angles, seed=0)
            assert not c.verified, (i, c.n_inliers)


@pytest.mark.parametrize("name", ["town", "town-baseline", "town-realtime"])
def test_the_table_presets_verify_the_real_kitti_08_reverse_loop(shared_data, name):
    """KITTI 08's 720 / 1500 (3.6 m apart, 148 degrees): every preset used for tables verifies it (issue 29).

    Through the pipeline's own stages: features of the two frames with their poses (one rotation per
    pair from the relative yaw), the candidate given, the geometric check at the preset's inlier rule;
    and without poses (every rotation of the grid) the same.
    """
    from dynlcd.datasets.kitti import KittiOdometry
    from dynlcd.features import alike_available
    from dynlcd.retrieval import Candidates

    weights = shared_data / "weights" / "alike"
    if not alike_available("alike-t", weights):
        pytest.skip("ALIKE weights not in the shared data")
    root = shared_data / "kitti" / "odometry" / "dataset"
    if not (root / "sequences" / "08" / "velodyne" / "001500.bin").is_file():
        pytest.skip("KITTI 08 scans 720 / 1500 not in the shared data")
    ds8 = KittiOdometry(root, "08", strict=False, modalities=("velodyne",))
    cfg = replace(PipelineConfig.preset(name), exclusion=0)
    pl = LoopPipeline(cfg, weights=weights)
    feats = pl.extract(ds8, frames=np.array([720, 1500]))
    cands = Candidates(np.array([[-1], [0]]), np.array([[-np.inf], [1.0]]), np.array([0, 1]))
    res = pl.verify(feats, cands)
    assert res.tiers[1, 0] >= 1 and res.best[1] == 0, (name, res.inliers[1])
    assert res.inliers[1, 0] >= 2 * cfg.ransac.min_inliers, res.inliers[1]
    T = np.linalg.inv(ds8.poses_lidar[720]) @ ds8.poses_lidar[1500]
    assert len(res.closures) == 1    # one candidate: its own offset is the temporal mode
    assert np.hypot(res.closures[0]["dx"] - T[0, 3], res.closures[0]["dy"] - T[1, 3]) < 1.0
    # without poses: every rotation of the grid, the same verdict
    feats.poses_lidar = None
    feats.pairs.clear()
    blind = pl.verify(feats, cands)
    assert blind.tiers[1, 0] >= 1 and blind.inliers[1, 0] >= 2 * cfg.ransac.min_inliers


def test_precomputed_descriptors_and_min_inliers_from_the_cache(run_result, world, small_config):
    from dynlcd.pipeline import candidates_metrics, run_variants, variant_descriptors

    pl, feats, res, truth = run_result
    desc = variant_descriptors(pl, feats, world.poses_lidar, ("none",))
    again = pl.run(world, feats=feats, descriptors=desc["none"])
    np.testing.assert_array_equal(again.best, res.best)
    np.testing.assert_allclose(again.score, res.score)
    # a stricter inlier threshold re-decides from the cached checks: never more verified pairs
    pl.config = replace(small_config, ransac=RansacConfig(threshold=0.8, min_inliers=1000))
    strict = pl.run(world, feats=feats, descriptors=desc["none"])
    pl.config = small_config
    assert (strict.tiers >= 1).sum() == 0 and not strict.closures
    runs = run_variants(pl, world, ("none",), feats=feats)
    np.testing.assert_array_equal(runs["none"].best, res.best)
    m = candidates_metrics(res.candidates, truth, k=10)
    assert m["recall_at_top_k"] == pytest.approx(res.metrics(truth, k=10)["recall_at_top_k"])


def test_paired_bootstrap_of_a_run_against_itself_and_a_worse_one(run_result):
    from dynlcd.pipeline import paired_bootstrap

    pl, feats, res, truth = run_result
    same = paired_bootstrap(res, res, truth, n_boot=200, seed=0)
    assert same["diff"] == 0 and same["low"] == 0 and same["high"] == 0
    # a run whose scores are shuffled is worse; the interval excludes 0 from above
    worse = replace(res, score=np.random.default_rng(1).permutation(res.score))
    b = paired_bootstrap(res, worse, truth, n_boot=300, seed=0)
    assert b["diff"] < 0 and b["low"] <= b["diff"] <= b["high"] and b["high"] < 0
    with pytest.raises(ValueError, match="metric"):
        paired_bootstrap(res, res, truth, metric="auc")


def test_extract_without_rotated_copies(world, small_config):
    pl = LoopPipeline(replace(small_config, rotations=4))
    sf = pl.extract(world, frames=np.arange(20), rotated=False)
    assert sf.rotated == {} and len(sf) == 20
    sf = pl.extract(world, frames=np.arange(20))
    assert sorted(sf.rotated) == list(range(small_config.exclusion + 1, 20))
    assert all(len(r) == 4 and r[0] is sf[q] for q, r in sf.rotated.items())
    np.testing.assert_array_equal(sf.poses_lidar, world.poses_lidar[:20])
    # a run asking for other rotations than the features have is refused, naming the field
    with pytest.raises(ValueError, match="config.rotations"):
        pl.run(sf, config={"rotations": 2}, variant="none")
    with pytest.raises(ValueError, match="unknown"):
        pl.run(sf, config={"rotation": 2})


def test_train_netvlad_keeps_sequences_apart_and_uses_the_variant_weights(run_result, world, monkeypatch):
    import dynlcd.netvlad as nv
    from dynlcd.pipeline import train_netvlad

    pl, feats, _, _ = run_result
    seen = {}
    real = nv.train_triplet

    def spy(layer, descriptors, positions, *, weights=None, config=None, seed=0, progress=False):
        seen.update(positions=positions, weights=weights, n=len(descriptors), progress=progress)
        return real(layer, descriptors, positions, weights=weights, config=config, seed=seed)

    monkeypatch.setattr(nv, "train_triplet", spy)
    # the same drive twice: without the offset its frames would be positives of each other
    seqs = [(feats, world.poses_lidar), (feats, world.poses_lidar)]
    cfg = nv.TripletConfig(pos_radius=4.0, neg_radius=20.0, min_gap=15, epochs=2, batch=8)
    layer, hist = train_netvlad(pl, seqs, variant="none", triplet=cfg, seed=0)
    n = len(feats)
    pos = seen["positions"]
    assert seen["n"] == 2 * n and pos.shape == (2 * n, 3)
    cross = np.linalg.norm(pos[:n, None] - pos[None, n:], axis=-1)
    assert cross.min() > cfg.neg_radius
    within = np.linalg.norm(pos[:n, None] - pos[None, :n], axis=-1)
    np.testing.assert_allclose(within, np.linalg.norm(world.poses_lidar[:, None, :3, 3] - world.poses_lidar[None, :, :3, 3], axis=-1), atol=1e-9)
    assert all(np.all(w == 1.0) for w in seen["weights"])  # "none": unit weights
    assert len(hist) == 2 and np.all(np.isfinite(hist))
    assert layer.config.n_clusters == pl.config.n_clusters and pl.netvlad is not layer

    _, _ = train_netvlad(pl, seqs[:1], variant="fused", triplet=cfg, seed=0)
    w = np.concatenate(seen["weights"])
    assert np.all((w >= 0) & (w <= 1)) and w.std() > 0  # the fused cue, not ones

    with pytest.raises(ValueError, match="sequences"):
        train_netvlad(pl, [])
    with pytest.raises(ValueError, match=r"sequences\[0\]: poses"):
        train_netvlad(pl, [(feats, world.poses_lidar[:-1])])


def test_cli_run_on_gappy_frame_numbers_counts_the_gap_in_raw_frames(world, tmp_path, capsys, monkeypatch):
    """KITTI-360 style: dataset index i is raw frame 2 i; scans are listed by raw number."""
    from dynlcd import cli
    from dynlcd import pipeline as P

    class Gappy:
        def __init__(self, w):
            self.w, self.calib = w, None
            self.poses = self.poses_lidar = w.poses_lidar
            self.frame_ids = 2 * np.arange(len(w))

        def __len__(self):
            return len(self.w)

        def __getitem__(self, i):
            return self.w[i]

        def available(self, modality):
            return self.frame_ids.copy()

    cfg = replace(PIPELINE_PRESETS["fast"], exclusion=15, k=10, verify_top=3, rotations=1, vocab_frames=40,
                  n_clusters=8, ransac=RansacConfig(threshold=0.8, min_inliers=8))
    monkeypatch.setitem(P.PIPELINE_PRESETS._presets, "fast", cfg)
    monkeypatch.setattr(cli, "_open_dataset", lambda name, root, seq: Gappy(world))
    out = tmp_path / "run"
    assert cli.main(["run", "--dataset", "kitti360", "--root", str(tmp_path), "--sequence", "x", "--config", "fast",
                     "--out", str(out), "--min-gap", "30", "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["convention"]["frame_ids"] is True and metrics["convention"]["min_gap"] == 30
    capsys.readouterr()
    assert cli.main(["eval", str(out), "--config", "fast"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["convention"]["frame_ids"] is True
    assert again["average_precision"] == pytest.approx(metrics["average_precision"])
    assert again["n_loops"] == metrics["n_loops"]


def test_non_causal_runs_with_rotations(world, small_config):
    pl = LoopPipeline(replace(small_config, causal=False, rotations=2))
    res = pl.run(world, variant="none")
    assert len(res.best) == len(world) and (res.best >= 0).any()


def _same_result(a, b):
    np.testing.assert_array_equal(a.best, b.best)
    np.testing.assert_array_equal(a.score, b.score)
    np.testing.assert_array_equal(a.tiers, b.tiers)
    np.testing.assert_array_equal(a.inliers, b.inliers)
    np.testing.assert_array_equal(a.candidates.indices, b.candidates.indices)
    assert a.closures == b.closures


def test_two_sequences_through_one_pipeline_in_either_order_give_the_same_results(small_config):
    """No state leaks between sequences: A then B equals B then A equals each on a fresh pipeline."""
    cfg = replace(small_config, rotations=2, exclusion=10)
    data = {"A": PoleWorld(n_per_lap=22), "B": PoleWorld(n_per_lap=20, radius=20.0, seed=3)}
    ref: dict = {}
    for order in (("A", "B"), ("B", "A")):
        pl = LoopPipeline(cfg)
        feats = {k: pl.extract(data[k]) for k in order}  # both extracted before either runs
        for k in order:
            res = pl.run(feats[k], variant="fused")
            # the same features with their dataset (the former way) give the same run
            _same_result(pl.run(data[k], feats=feats[k], variant="fused"), res)
            if k in ref:
                _same_result(res, ref[k])
            ref.setdefault(k, res)
        assert pl.netvlad is None  # a self-fitted vocabulary stays with its sequence's features
        assert feats["A"].pairs.keys() != feats["B"].pairs.keys()
    assert len(ref["A"].closures) >= 5 and len(ref["B"].closures) >= 5
    assert not np.array_equal(ref["A"].best[:len(data["B"])], ref["B"].best)  # two different sequences


def test_per_run_config_overrides_leave_the_pipeline_alone(run_result, world, small_config):
    pl, feats, res, truth = run_result
    strict = pl.run(feats, config={"ransac": RansacConfig(threshold=0.8, min_inliers=1000)}, variant="none")
    assert (strict.tiers >= 1).sum() == 0 and not strict.closures
    assert pl.config == small_config
    again = pl.run(feats, variant="none")
    _same_result(again, res)
    # a full config, or the same settings as a mapping, give the same run
    inl = pl.run(feats, config=replace(small_config, score="inliers"), variant="none")
    _same_result(pl.run(feats, config={"score": "inliers"}, variant="none"), inl)


def test_describe_never_changes_a_layer_passed_in(run_result, world, small_config):
    from dynlcd.netvlad import NetVLADConfig

    pl, feats, _, _ = run_result
    layer = pl.kmeans_layer(feats, 0)
    before = layer.config
    assert before.weighting == "scale"
    params = {k: v.clone() for k, v in layer.state_dict().items()}
    w = pl.suppress(feats, world.poses_lidar, "fused")
    contrib = pl.describe(feats, w, config={"weighting": "contribution"}, netvlad=layer)
    assert layer.config == before and isinstance(layer.config, NetVLADConfig)
    assert all(np.array_equal(v.numpy(), layer.state_dict()[k].numpy()) for k, v in params.items())
    # the contribution reading was used: it differs from the scale one on soft weights
    scale = pl.describe(feats, w, netvlad=layer)
    assert not np.allclose(contrib, scale)
    # a layer given to the pipeline is not changed either, and describe() gives the same either way
    pc = LoopPipeline(replace(small_config, weighting="contribution"), extractor=pl.extractor, netvlad=layer)
    np.testing.assert_array_equal(pc.describe(feats, w), contrib)
    assert layer.config == before and pc.netvlad is layer
    pc.run(feats, variant="fused")
    assert layer.config == before


def test_verify_pair_drops_zero_weight_keypoints_and_counts_the_rest_by_weight():
    from dynlcd.pipeline.features import FrameFeatures, verify_pair
    from dynlcd.verify import RansacConfig

    rng = np.random.default_rng(0)
    n = 80
    desc = rng.normal(size=(n, 16)).astype(np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    xy = rng.uniform(-30, 30, (n, 2))
    cand_xy = xy + np.array([2.0, 1.0])
    cand_xy[:50] = xy[:50] + np.array([-8.0, 5.0])         # 50 keypoints on a car that moved between the visits

    def ff(p, w=None):
        return FrameFeatures(p, p.astype(np.float32), desc, np.zeros_like(desc), np.ones(n, bool), w)

    cfg = RansacConfig(threshold=0.5, min_inliers=25)
    plain = verify_pair([ff(xy)], ff(cand_xy), cfg, angles=np.zeros(1))
    assert plain.verified and plain.n_inliers == 50 and plain.support == 50      # the car decides unweighted
    w = np.r_[np.zeros(50), np.ones(30)]
    masked = verify_pair([ff(xy, w)], ff(cand_xy, w), cfg, angles=np.zeros(1))
    assert masked.n_matches == 30 and masked.n_inliers == 30 and masked.verified    # only the static 30 are matched
    np.testing.assert_allclose(masked.t, [2.0, 1.0], atol=1e-6)
    half = verify_pair([ff(xy, np.r_[np.zeros(50), np.full(30, 0.5)])], ff(cand_xy), cfg, angles=np.zeros(1))
    assert half.n_inliers == 30 and half.support == pytest.approx(15.0) and not half.verified


@pytest.mark.parametrize("search", ["all", "odometry"])
def test_unit_verification_weights_reproduce_the_unweighted_verification(world, small_config, search):
    """Table 3's RANSAC rows: weights of 1 on every keypoint and rotated copy change no decision, in either search."""
    from dynlcd.experiments import table3

    cfg = replace(small_config, rotations=4, rotation_search=search)
    pl = LoopPipeline(cfg)
    feats = pl.extract(world)
    cands = pl.retrieve(pl.describe(feats))
    plain = pl.verify(feats, cands)
    copies = table3._query_copies(pl, feats, cands, cfg)
    assert copies and all(k[0] == ("at" if search == "odometry" else "rot") for got in copies.values() for k in got)
    ones = [np.ones(len(f)) for f in feats]
    vf = table3._verification_features(feats, ones, copies, lambda q, rf, wq: np.ones(len(rf)))
    assert not vf.bev_images and not vf.pairs                        # nothing is made on demand, nothing reused
    weighted = pl.verify(vf, cands)
    assert np.array_equal(weighted.best, plain.best) and np.array_equal(weighted.tiers, plain.tiers)
    np.testing.assert_allclose(weighted.score, plain.score)
    # zero weights on every keypoint of the candidates leave nothing to verify
    zeros = table3._verification_features(feats, [np.zeros(len(f)) for f in feats], copies,
                                          lambda q, rf, wq: np.zeros(len(rf)))
    assert (pl.verify(zeros, cands).tiers <= 0).all()                # unverified (0) or no candidate (-1)
