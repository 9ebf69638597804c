"""Stage 1 as Dask tasks: the same features and the same run folder as the serial path."""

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
    root = tmp_path_factory.mktemp("pole") / "kitti"
    _write_kitti_layout(PoleWorld(n_per_lap=20), root)
    return root


def _same_features(a, b):
    assert len(a) == len(b) and sorted(a.rotated) == sorted(b.rotated)
    for fa, fb in zip(a.frames, b.frames, strict=True):
        for name in ("xy", "pix", "desc", "img_desc", "valid"):
            np.testing.assert_array_equal(getattr(fa, name), getattr(fb, name))
    for n in a.rotated:
        for ra, rb in zip(a.rotated[n], b.rotated[n], strict=True):
            np.testing.assert_array_equal(ra.desc, rb.desc)


def test_extract_on_process_workers_equals_serial(kitti_root):
    from dynlcd.datasets import KittiOdometry
    from dynlcd.parallel import client

    ds = KittiOdometry(kitti_root, "00")
    pipe = LoopPipeline(_config())
    serial = pipe.extract(ds)
    assert serial.rotated  # the rotated query copies are part of what is compared
    with client(workers=2) as c:
        dask = pipe.extract(ds, client=c, batch=7)
    _same_features(serial, dask)


def _folder(path):
    out = {}
    for p in sorted(path.iterdir()):
        if p.name == "run.json":
            record = json.loads(p.read_text())
            record.pop("stage_seconds", None)
            record.pop("created", None)
            out[p.name] = record
        else:
            out[p.name] = p.read_bytes()
    return out


def test_cli_run_with_workers_writes_the_serial_run_folder(kitti_root, tmp_path, monkeypatch, capsys):
    from dynlcd import pipeline as P
    from dynlcd.cli import main

    monkeypatch.setitem(P.PIPELINE_PRESETS._presets, "fast", _config())
    args = ["run", "--dataset", "kitti", "--root", str(kitti_root), "--sequence", "00", "--config", "fast",
            "--min-gap", "15", "--no-progress", "--threads", "1"]
    assert main([*args, "--out", str(tmp_path / "serial")]) == 0
    assert main([*args, "--out", str(tmp_path / "dask"), "--workers", "2"]) == 0
    assert _folder(tmp_path / "serial") == _folder(tmp_path / "dask")
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "bad"), "--workers", "0"]) == 1
    assert "--workers: expected an integer >= 1, got 0" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "bad"), "--scheduler", "host:1"]) == 1
    assert "--scheduler: expected an address like tcp://host:8786" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
