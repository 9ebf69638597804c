"""Stage 1 and the geometric checks as Dask tasks: the same features, results and run folder as the serial path."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("distributed")

from test_pipeline import PoleWorld, _write_kitti_layout  # noqa: E402

from dynlcd.pipeline import PIPELINE_PRESETS, LoopPipeline  # noqa: E402
from dynlcd.verify import RansacConfig  # noqa: E402


def _config():
    return replace(PIPELINE_PRESETS["fast"], exclusion=15, k=10, verify_top=3, rotations=2, vocab_frames=30,
                   n_clusters=8, ransac=RansacConfig(threshold=0.8, min_inliers=8))


@pytest.fixture(scope="module")
def kitti_root(tmp_path_factory):
    # serial and Dask runs (quiet or beside a CPU hog) must agree byte for byte whatever the sequence's size:
    # 16 frames a lap still give closures and rejected candidates (asserted below) at less CPU than 20
    root = tmp_path_factory.mktemp("pole") / "kitti"
    _write_kitti_layout(PoleWorld(n_per_lap=16), root)
    return root


@pytest.fixture(scope="module")
def process_client(dask_processes):
    return dask_processes


def _same_frames(a, b):
    assert len(a) == len(b)
    for fa, fb in zip(a, b, strict=True):
        for name in ("xy", "pix", "desc", "img_desc", "valid"):
            np.testing.assert_array_equal(getattr(fa, name), getattr(fb, name))


def _same_features(a, b):
    assert len(a) == len(b) and sorted(a.rotated) == sorted(b.rotated)
    _same_frames(a.frames, b.frames)
    for n in a.rotated:
        for ra, rb in zip(a.rotated[n], b.rotated[n], strict=True):
            np.testing.assert_array_equal(ra.desc, rb.desc)


@pytest.fixture(scope="module")
def serial_extract(kitti_root):
    """The serial features, made once (quiet) for both loads: each Dask run, quiet or beside a CPU hog, must equal them."""
    from dynlcd.datasets import KittiOdometry

    serial = LoopPipeline(_config()).extract(KittiOdometry(kitti_root, "00"))
    assert serial.rotated  # the rotated query copies are part of what is compared
    return serial


def test_extract_on_process_workers_equals_serial(serial_extract, kitti_root, process_client, load):
    from dynlcd.datasets import KittiOdometry

    ds = KittiOdometry(kitti_root, "00")
    pipe = LoopPipeline(_config())
    dask = pipe.extract(ds, client=process_client, batch=7)
    _same_features(serial_extract, dask)


def _same_result(a, b):
    for name in ("ranked", "tiers", "translation", "inliers", "best", "score"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.closures == b.closures


def _ran(c, prefix):
    """Whether tasks named ``prefix`` ran on the cluster."""
    return prefix in c.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.task_prefixes))


#: the acceptance rule of the second run on the same features (its checks are cached)
STRICTER = {"ransac": replace(_config().ransac, min_inliers=12)}


@pytest.fixture(scope="module")
def serial_runs(kitti_root):
    """Per rotation search, the serial run made once (quiet): ``(features after the runs, result, stricter result)``.

    Both loads compare their Dask run with it, so a result that depends on the load shows up as a difference.
    """
    from dynlcd.datasets import KittiOdometry

    out = {}

    def get(search):
        if search not in out:
            pipe = LoopPipeline(replace(_config(), rotation_search=search, rotations=4))
            feats = pipe.extract(KittiOdometry(kitti_root, "00"))
            result = pipe.run(feats)
            out[search] = feats, result, pipe.run(feats, config=STRICTER)
        return out[search]

    return get


@pytest.mark.parametrize("search", ["all", "lazy", "odometry"])
def test_verify_on_process_workers_equals_serial(serial_runs, kitti_root, process_client, search, load):
    from dynlcd.datasets import KittiOdometry

    ds = KittiOdometry(kitti_root, "00")
    pipe = LoopPipeline(replace(_config(), rotation_search=search, rotations=4))
    serial_feats, serial, serial_stricter = serial_runs(search)
    assert serial.closures and ((serial.tiers == 1).any() or (serial.tiers == 0).any())  # decisions of every kind
    feats = pipe.extract(ds)
    c = process_client
    dask = pipe.run(feats, client=c)
    assert _ran(c, "check_job")  # Dask drops the leading underscore
    _same_result(serial, dask)
    # the checks and the rotations made on demand came back into the features, as in the serial run
    assert feats.pairs.keys() == serial_feats.pairs.keys()
    assert sorted(feats.rotated) == sorted(serial_feats.rotated)
    for q in serial_feats.rotated:  # made on demand by a worker ("lazy") or by extraction: the serial ones
        _same_frames(feats.rotated[q], serial_feats.rotated[q])
    assert feats.rotated_at.keys() == serial_feats.rotated_at.keys()
    _same_frames(list(feats.rotated_at.values()), [serial_feats.rotated_at[k] for k in feats.rotated_at])
    for key, check in serial_feats.pairs.items():
        np.testing.assert_array_equal(feats.pairs[key].inliers, check.inliers)
    # another acceptance rule reuses the cached checks (nothing new is made) and still equals the serial run
    n_pairs = len(feats.pairs)
    _same_result(pipe.run(feats, client=c, config=STRICTER), serial_stricter)
    assert len(feats.pairs) == n_pairs


def _folder(path):
    from dynlcd.runs import read_run

    read_run(path)  # intact: SHA256SUMS covers every file (it hashes run.json's timings, so it is not compared)
    out = {}
    for p in sorted(path.iterdir()):
        if p.name == "SHA256SUMS":
            continue
        if p.name == "run.json":
            record = json.loads(p.read_text())
            record.pop("stage_seconds", None)
            record.pop("created", None)
            out[p.name] = record
        else:
            out[p.name] = p.read_bytes()
    return out


class _Shared:
    """The session's cluster handed to ``dynlcd run --workers`` (kept open when the command closes its client)."""

    def __init__(self, c, asked):
        self.c, self.asked = c, asked

    def __call__(self, scheduler=None, workers=None, **kw):
        self.asked.append((scheduler, workers))
        return self

    def __enter__(self):
        return self.c

    def __exit__(self, *exc):
        return False


def _cli_args(kitti_root):
    return ["run", "--dataset", "kitti", "--root", str(kitti_root), "--sequence", "00", "--config", "fast",
            "--min-gap", "15", "--no-progress"]


@pytest.fixture(scope="module")
def serial_run_folder(kitti_root, tmp_path_factory):
    """``dynlcd run --threads 1``, once (quiet): the folder both loads' runs on threads and on workers must write."""
    from dynlcd import pipeline as P
    from dynlcd.cli import main

    out = tmp_path_factory.mktemp("cli") / "serial"
    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(P.PIPELINE_PRESETS._presets, "fast", _config())
        assert main([*_cli_args(kitti_root), "--out", str(out), "--threads", "1"]) == 0
    return out


def test_cli_run_with_workers_or_threads_writes_the_serial_run_folder(serial_run_folder, kitti_root, tmp_path,
                                                                       monkeypatch, capsys, process_client, load):
    from dynlcd import parallel
    from dynlcd import pipeline as P
    from dynlcd.cli import main

    monkeypatch.setitem(P.PIPELINE_PRESETS._presets, "fast", _config())
    args = _cli_args(kitti_root)
    assert main([*args, "--out", str(tmp_path / "threads"), "--threads", "2"]) == 0
    asked: list = []
    monkeypatch.setattr(parallel, "client", _Shared(process_client, asked))
    assert main([*args, "--out", str(tmp_path / "dask"), "--workers", "2"]) == 0
    assert asked == [(None, 2)]
    monkeypatch.undo()
    monkeypatch.setitem(P.PIPELINE_PRESETS._presets, "fast", _config())
    # extraction and the geometric checks ran as tasks, or torch had two threads: the folders are equal byte
    # for byte but for the recorded thread policy
    serial, threads = _folder(serial_run_folder), _folder(tmp_path / "threads")
    assert serial["run.json"].pop("threads")["policy"]["name"] == "reproducible"
    assert threads["run.json"].pop("threads")["policy"]["torch"] == 2
    assert serial == threads
    assert _folder(serial_run_folder) == _folder(tmp_path / "dask")
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "bad"), "--workers", "0"]) == 1
    assert "--workers: expected an integer from 1 to" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "bad"), "--scheduler", "host:1"]) == 1
    assert "--scheduler: expected an address like tcp://host:8786" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
