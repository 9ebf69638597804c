"""Issue 17: the real-time settings (camera scale, sparse head, rotation search) and the online detector."""

from dataclasses import dataclass, replace

import numpy as np
import pytest
from test_pipeline import PoleWorld  # tests/ is on sys.path (no package)

from dynlcd.pipeline import PIPELINE_PRESETS, LoopPipeline, PipelineConfig
from dynlcd.verify import RansacConfig

#: Frames per lap of the pole world (two laps, the second driven the other way round).
N_LAP = 16


class _Frames(PoleWorld):
    """The world with each frame made once (every run in this module reads the same frames)."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self._made = {}

    def __getitem__(self, i):
        if i not in self._made:
            self._made[i] = super().__getitem__(i)
        return self._made[i]


class _Memo:
    """The built-in extractor with ``extract`` memoised by image content (read-only results).

    The extractor is deterministic, so a memoised result is the one it would
    compute again; the runs below compare how the pipelines use the features
    (which frames, rotations and pairs), made once for the whole module.
    """

    def __init__(self, ex):
        self.ex, self.name, self.dim, self._memo = ex, ex.name, ex.dim, {}

    def extract(self, image):
        key = (image.shape, image.dtype.str, hash(np.ascontiguousarray(image).tobytes()))
        if key not in self._memo:
            f = self.ex.extract(image)
            for a in (f.keypoints, f.descriptors, f.scores):
                a.flags.writeable = False
            self._memo[key] = f
        return self._memo[key]

    def describe_at(self, image, points):
        return self.ex.describe_at(image, points)


@pytest.fixture(scope="module")
def world():
    # the second lap driven the other way round: reverse revisits need the 180 degree rotation
    w = _Frames(n_per_lap=N_LAP, laps=2)
    T = w.poses_lidar.copy()
    back = T[N_LAP:][::-1].copy()
    flip = np.diag([-1.0, -1.0, 1.0])
    back[:, :3, :3] = back[:, :3, :3] @ flip
    w.poses_lidar = np.concatenate([T[:N_LAP], back])
    return w


@pytest.fixture(scope="module")
def cfg():
    return replace(PIPELINE_PRESETS["fast"], exclusion=8, k=8, verify_top=3, rotations=4, vocab_frames=24,
                   n_clusters=8, ransac=RansacConfig(threshold=0.8, min_inliers=8))


@pytest.fixture(scope="module")
def memo(cfg):
    from dynlcd.features import get_extractor

    return _Memo(get_extractor(cfg.extractor, max_keypoints=cfg.top_k))


def _same(a, b):
    np.testing.assert_array_equal(a.best, b.best)
    np.testing.assert_array_equal(a.tiers, b.tiers)
    np.testing.assert_array_equal(a.ranked, b.ranked)
    np.testing.assert_array_equal(a.inliers, b.inliers)
    np.testing.assert_allclose(a.score, b.score, rtol=0, atol=1e-12)
    assert [(c["query"], c["match"], c["inliers"]) for c in a.closures] == \
        [(c["query"], c["match"], c["inliers"]) for c in b.closures]


def test_defaults_are_the_books_and_realtime_presets_differ_only_in_the_speed_fields():
    fused = PIPELINE_PRESETS["fused"]
    assert (fused.camera_scale, fused.alike_head, fused.rotation_search) == ("full", "dense", "all")
    for name in ("baseline", "cross-path", "persistence", "fast"):
        c = PIPELINE_PRESETS[name]
        assert (c.camera_scale, c.alike_head, c.rotation_search) == ("full", "dense", "all"), name
    # the tables' preset takes one rotation per pair from the poses (issue 29); town-realtime adds the camera speed-ups
    town, town_rt = PIPELINE_PRESETS["town"], PIPELINE_PRESETS["town-realtime"]
    assert (town.camera_scale, town.alike_head, town.rotation_search, town.rotations) == ("full", "dense", "odometry", 8)
    assert replace(town_rt, name="town", camera_scale="full", alike_head="dense") == town
    rt = PIPELINE_PRESETS["fused-realtime"]
    assert replace(rt, name="fused", camera_scale="full", alike_head="dense", rotation_search="all") == fused
    assert PipelineConfig.from_dict({k: v for k, v in fused.to_dict().items() if k != "rotation_search"}) == fused
    with pytest.raises(ValueError, match="rotation_search"):
        replace(fused, rotation_search="some")
    with pytest.raises(ValueError, match="camera_scale"):
        replace(fused, camera_scale="quarter")


def test_odometry_angle_is_the_image_rotation_that_maps_the_query_onto_the_candidate():
    from dynlcd.bev import point_cloud_to_bev
    from dynlcd.pipeline.features import _rotate_image

    pipe = LoopPipeline(replace(PIPELINE_PRESETS["fast"], rotations=4))
    rng = np.random.default_rng(0)
    world = np.c_[rng.uniform(-30, 30, (4000, 2)), rng.uniform(-1.5, 1.5, 4000)]
    yaw = np.pi / 2
    Rq = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    poses = np.tile(np.eye(4), (2, 1, 1))
    poses[0, :3, :3] = Rq  # query 0 turned by 90 degrees, candidate 1 not, same position
    a = pipe.odometry_angle(poses, 0, 1, pipe.config)
    assert a == 90.0
    assert pipe.odometry_angle(poses, 1, 0, pipe.config) == 270.0
    scan_q = np.c_[world @ Rq, np.ones(len(world))].astype(np.float32)  # R_q^T p
    scan_j = np.c_[world, np.ones(len(world))].astype(np.float32)
    bq = point_cloud_to_bev(scan_q, pipe.bev_config).image[..., 0]
    bj = point_cloud_to_bev(scan_j, pipe.bev_config).image[..., 0]

    def corr(x, y):
        return float(np.corrcoef(x.ravel(), y.ravel())[0, 1])

    right = corr(_rotate_image(bq, a)[0], bj)
    wrong = corr(_rotate_image(bq, -a)[0], bj)
    assert right > 0.5 > wrong


@pytest.fixture(scope="module")
def eager(world, cfg, memo):
    pipe = LoopPipeline(replace(cfg, rotation_search="all"), extractor=memo)
    feats = pipe.extract(world)
    assert feats.rotated and not feats.bev_images
    layer = pipe.fit_vocabulary(feats)
    return layer, pipe.run(feats)


@pytest.mark.parametrize("search", ["all", "lazy", "odometry"])
def test_stream_gives_the_batch_run_with_fixed_centres(world, cfg, eager, memo, search, load):
    layer, ref = eager
    pipe = LoopPipeline(replace(cfg, rotation_search=search), extractor=memo)
    online = pipe.run_stream(world, netvlad=layer)
    assert set(online.stage_seconds) >= {"bev", "camera", "rotations", "verify"}
    if search == "odometry":  # the real-time preset's: frame t + 1's features made while frame t is verified
        steps = list(pipe.stream(world, netvlad=layer, pipelined=True))
        assert [s.frame for s in steps] == list(range(len(world)))
        np.testing.assert_array_equal([s.best for s in steps], online.best)
        np.testing.assert_array_equal([s.score for s in steps], online.score)
        assert [s.closure for s in steps if s.closure is not None] == online.closures
        assert all(s.cpu.keys() == s.seconds.keys() for s in steps) and sum(s.cpu["verify"] for s in steps) > 0
    if search == "all":
        _same(ref, online)
        return
    feats = pipe.extract(world)
    assert not feats.rotated and feats.bev_images  # nothing rotated at extraction
    batch = pipe.run(feats, netvlad=layer)
    _same(batch, online)
    if search == "lazy":  # the rotations "all" makes, made later
        _same(ref, batch)
    else:  # one rotation per pair from the odometry yaw still finds every reverse closure
        rev = {(c["query"], c["match"]) for c in ref.closures if abs(abs(c["dyaw"]) - np.pi) < 0.2}
        assert len(rev) >= 5
        assert rev <= {(c["query"], c["match"]) for c in batch.closures}


def test_stream_refuses_without_centres_or_when_not_causal(world, cfg, memo):
    pipe = LoopPipeline(cfg, extractor=memo)
    with pytest.raises(ValueError, match="netvlad"):
        pipe.online()
    pipe.fit_vocabulary(pipe.extract(world, frames=np.arange(12), rotated=False))
    with pytest.raises(ValueError, match="causal"):
        pipe.online(config={"causal": False})
    with pytest.raises(ValueError, match="camera_scale"):
        pipe.online(config={"camera_scale": "half"})
    with pipe.online() as det, pytest.raises(ValueError, match="next_frame"):
        det.step(world[0], world.poses_lidar[0], next_frame=world[1])
    with pipe.online(pipelined=True) as det:
        det.step(world[0], world.poses_lidar[0], next_frame=world[1])
        with pytest.raises(ValueError, match="frame: not the next_frame"):
            det.step(world[2], world.poses_lidar[2])
        assert det.step(world[1], world.poses_lidar[1]).frame == 1


# ----------------------------------------------------------------- the camera branch (ALIKE weights, a real frame)


@dataclass
class _Frame:
    index: int
    scan: np.ndarray
    image_0: np.ndarray | None = None
    image_2: None = None


@pytest.fixture(scope="module")
def kitti(shared_data):
    import cv2

    from dynlcd.datasets.kitti import read_kitti_calib

    seq = shared_data / "kitti" / "odometry" / "dataset" / "sequences" / "00"
    w = shared_data / "weights" / "alike"
    if not (w / "alike-t.pth").is_file() or not (seq / "velodyne" / "000000.bin").is_file():
        pytest.skip("real KITTI frame or ALIKE weights not found")
    frames = [_Frame(n, np.fromfile(seq / "velodyne" / f"{i:06d}.bin", np.float32).reshape(-1, 4),
                     cv2.imread(str(seq / "image_0" / f"{i:06d}.png"), cv2.IMREAD_GRAYSCALE)) for n, i in enumerate((0, 1))]
    return frames, read_kitti_calib(seq / "calib.txt"), w


def test_sparse_head_and_half_scale_on_a_real_frame(kitti):
    frames, calib, w = kitti
    base = replace(PIPELINE_PRESETS["fused"], camera=0)
    dense = LoopPipeline(base, weights=w)
    f0, _ = dense.frame_features(frames[0], calib)
    # the default path is the extractor's extract + describe_at at the projections, unchanged
    from dynlcd.bev import align_to_camera, point_cloud_to_bev

    bev = point_cloud_to_bev(frames[0].scan, dense.bev_config)
    al = align_to_camera(bev, calib["P0"], calib["Tr"], frames[0].image_0.shape, bev_xy=f0.pix)
    np.testing.assert_array_equal(f0.valid, al.valid)
    np.testing.assert_array_equal(f0.img_desc[f0.valid],
                                  dense.extractor.describe_at(frames[0].image_0, al.uv[al.valid].astype(np.float32)))
    sparse = LoopPipeline(replace(base, alike_head="sparse"), weights=w)
    f1, _ = sparse.frame_features(frames[0], calib)
    np.testing.assert_array_equal(f1.desc, f0.desc)  # the BEV path is the same
    cos = np.sum(f1.img_desc[f1.valid] * f0.img_desc[f0.valid], axis=1)
    assert f0.valid.sum() > 50 and np.median(cos) > 0.9999 and cos.min() > 0.99  # off-pixel points interpolate features
    half = LoopPipeline(replace(base, alike_head="sparse", camera_scale="half"), weights=w)
    f2, _ = half.frame_features(frames[0], calib)
    np.testing.assert_array_equal(f2.valid, f0.valid)
    cos = np.sum(f2.img_desc[f2.valid] * f0.img_desc[f0.valid], axis=1)
    assert np.median(cos) > 0.8  # the same places, seen at half resolution


def test_parallel_paths_give_the_serial_features(kitti, load):
    frames, calib, w = kitti
    cfg = replace(PIPELINE_PRESETS["fused-realtime"], camera=0, exclusion=0, vocab_frames=2)
    pipe = LoopPipeline(cfg, weights=w)
    ref = [pipe.frame_features(f, calib)[0] for f in frames]
    layer = pipe.fit_vocabulary(ref)
    poses = np.tile(np.eye(4), (len(frames), 1, 1))
    for parallel, pipelined in ((False, False), (True, False), (False, True)):
        with pipe.online(layer, calib=calib, parallel=parallel, pipelined=pipelined) as det:
            for i, (f, T) in enumerate(zip(frames, poses, strict=True)):
                det.step(f, T, next_frame=frames[i + 1] if pipelined and i + 1 < len(frames) else None)
            for a, b in zip(det.feats, ref, strict=True):
                np.testing.assert_array_equal(a.desc, b.desc)
                np.testing.assert_array_equal(a.img_desc, b.img_desc)


def test_the_inference_path_matches_the_torch_module(kitti):
    import torch

    from dynlcd.features.alike import Alike, ALNet, load_state_dict

    _, _, w = kitti
    img = np.random.default_rng(0).random((64, 96, 3)).astype(np.float32)
    ex = Alike("alike-t", w, head="sparse")
    net = ALNet(ex.arch)
    net.load_state_dict(load_state_dict(w / "alike-t.pth", "alike-t"))
    net.eval()  # the plain module: contiguous layout, autograd on
    with torch.no_grad():
        _, desc = net(torch.from_numpy(img.transpose(2, 0, 1).copy())[None])
    pts = np.array([[0, 0], [10, 5], [95, 63], [40, 30]], np.float32)
    ref = desc[0, :, pts[:, 1].astype(int), pts[:, 0].astype(int)].T.numpy()
    np.testing.assert_allclose(ex.describe_at(img, pts), ref, atol=1e-5)
    np.testing.assert_allclose(Alike("alike-t", w).describe_at(img, pts), ref, atol=1e-5)


def test_cli_stream_writes_the_batch_runs_result_and_its_timings(tmp_path, monkeypatch):
    import json

    from test_pipeline import _write_kitti_layout

    from dynlcd import pipeline as P
    from dynlcd.cli import main
    from dynlcd.netvlad import save_layer

    w = PoleWorld(n_per_lap=16, laps=2)
    cfg = replace(PIPELINE_PRESETS["fast"], exclusion=6, k=6, verify_top=2, rotations=1, vocab_frames=16,
                  n_clusters=4, ransac=RansacConfig(threshold=0.8, min_inliers=8))
    monkeypatch.setitem(P.PIPELINE_PRESETS._presets, "fast", cfg)
    import dynlcd.features

    memo = _Memo(dynlcd.features.get_extractor(cfg.extractor, max_keypoints=cfg.top_k))
    monkeypatch.setattr(dynlcd.features, "get_extractor", lambda name, **kw: memo)  # one extraction for the three runs
    root = tmp_path / "kitti"
    _write_kitti_layout(w, root)
    pipe = LoopPipeline(cfg)
    assert pipe.extractor is memo
    vocab = save_layer(pipe.fit_vocabulary(pipe.extract(w, rotated=False)), tmp_path / "v.pt")
    runs = {}
    for mode in ("batch", "stream"):
        out = tmp_path / mode
        extra = ["--stream"] if mode == "stream" else []
        assert main(["run", "--root", str(root), "--sequence", "00", "--config", "fast", "--out", str(out),
                     "--min-gap", "6", "--no-progress", "--vocabulary", str(vocab), *extra]) == 0
        runs[mode] = (json.loads((out / "run.json").read_text()), np.load(out / "candidates.npz"))
    rec, arr = runs["stream"]
    assert rec["meta"]["mode"] == "stream" and rec["stage_seconds"]["frames_per_second"] > 0
    assert set(rec["stage_seconds"]["per_frame"]) >= {"bev", "verify"}
    assert set(runs["batch"][0]["stage_seconds"]["per_frame"]) >= {"extract", "verify"}
    for name in arr.files:
        np.testing.assert_allclose(arr[name], runs["batch"][1][name], atol=1e-9, err_msg=name)
    assert main(["run", "--root", str(root), "--sequence", "00", "--out", str(tmp_path / "x"), "--stream"]) != 0
