"""Every cached experiment is keyed by the data it reads: swap the data folder, get another entry.

Table-driven: one row per experiment module that caches. Each row calls the
module's entry point twice and stops it where it reaches the cache (the key
of the row's cache entry is made; nothing is computed), first with
``$DYNLCD_DATA_ROOT`` switched between two copies of a data folder (the
issue's case: ``roms_table2`` served one Nordland folder's features to the
other), then with one file the module reads changed in place, same path,
same size and modification time. The keys must differ each time, so the
second call cannot be served the first call's result.

A module that calls the cache and has no row fails
:func:`test_every_caching_module_has_a_row`: add one (the lead re-runs this
after merging branches that add experiments).
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from dynlcd import cache
from dynlcd.experiments import _base

EXPERIMENTS = Path(_base.__file__).parent
K = _base.KITTI


class Reached(Exception):
    """Raised by the key spy when the row's cache entry is about to be looked up."""


# ------------------------------------------------------------------ fake data


def _png(path: Path, seed: int, shape=(32, 64)):
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.random.default_rng(seed).integers(0, 255, shape, dtype=np.uint8)
    path.write_bytes(cv2.imencode(".png", img)[1].tobytes())


def _poses(path: Path, n=120):
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = [[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0.8 * i] for i in range(n)]
    path.write_text("".join(" ".join(f"{v:.6e}" for v in r) + "\n" for r in rows))


def make_data(root: Path) -> Path:
    """A small data folder with every kind of file the experiments read (valid where they read before caching)."""
    rng = np.random.default_rng(0)
    (root / "weights" / "alike").mkdir(parents=True)
    (root / "weights" / "alike" / "alike-t.pth").write_bytes(rng.bytes(256))
    for seq, frames in (("00", (0, 1, 2, 4, 5, 15)), ("08", (720, 1500))):
        s = root / K / "sequences" / seq
        (s / "velodyne").mkdir(parents=True)
        (s / "labels").mkdir()
        (s / "calib.txt").write_text("P0: " + " ".join(["1"] * 12) + "\nTr: " + " ".join(["1"] * 12) + "\n")
        (s / "times.txt").write_text("".join(f"{0.1 * i:.1f}\n" for i in range(120)))
        for i in frames:
            (s / "velodyne" / f"{i:06d}.bin").write_bytes(rng.random((64, 4), dtype=np.float32).tobytes())
            (s / "labels" / f"{i:06d}.label").write_bytes(np.zeros(64, np.uint32).tobytes())
            _png(s / "image_0" / f"{i:06d}.png", i)
        _poses(root / K / "poses" / f"{seq}.txt")
    _png(root / "kitti" / "image_0_unknown_sequence" / "000100.png", 100)
    for season in ("summer", "winter"):
        for i in (10, 20):
            _png(root / "nordland" / season / f"images-{i:05d}.png", i + (season == "winter"))
    for part in ("ref", "query"):
        _png(root / "corridor" / part / "000.png", 7)
    (root / "corridor" / "ground_truth_new.npy").write_bytes(rng.bytes(64))
    return root


def make_synth(root: Path) -> Path:
    """A stand-in for a ``data_synth`` render (what the keys fingerprint; nothing reads it before caching)."""
    (root / "sequences" / "00").mkdir(parents=True)
    (root / "sequences" / "00" / "times.txt").write_text("0.0\n0.1\n")
    (root / "meta.json").write_text('{"seed": 1}')
    return root


def change(path: Path) -> None:
    """Change a file's content in place and put back its size and modification time."""
    st = path.stat()
    if path.suffix == ".png":
        img = cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), cv2.IMREAD_UNCHANGED)
        img[0, 0] ^= 0xFF
        path.write_bytes(cv2.imencode(".png", img)[1].tobytes())
    elif path.suffix == ".txt":  # the last number of the file, one digit
        text = path.read_text()
        i = max(k for k, ch in enumerate(text) if ch.isdigit() and k > 0 and text[k - 1] != "e")
        path.write_text(text[:i] + ("1" if text[i] != "1" else "2") + text[i + 1:])
    else:
        data = bytearray(path.read_bytes())
        data[-1] ^= 0xFF
        path.write_bytes(bytes(data))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))


# ------------------------------------------------------------------ rows


@dataclass
class Row:
    """One cached experiment: ``call(data, synth)`` reaches the cache entry ``target``; ``changed`` is read by it."""

    module: str
    target: str
    call: Callable[[Path, Path], Any]
    changed: str | None  # "data/<relative path>" or "synth/<relative path>"; None: the entry reads no files
    patch: Callable[[Any], None] | None = None  # stubs of upstream steps (given the monkeypatch fixture)


def _dyn(module):
    def call(data, synth):
        import importlib

        from dynlcd.experiments._dyn import DynConf

        return importlib.import_module(f"dynlcd.experiments.{module}").main(
            DynConf(synth_root=str(synth), extractor="builtin"), use_cache=True)

    return call


def _t2conf():
    from dynlcd.experiments import roms_table2

    return dataclasses.replace(roms_table2.confs["smoke"], places=4, pca_grid=(2,), seq_lens=(2,), s_ref=2,
                               n_val_queries=1, n_test_queries=1)


def _stub_table2(mp):
    from dynlcd.experiments import roms_table2

    mp.setattr(roms_table2, "main", lambda *a, **k: {"test": [{"row": "ROMS (full), paper", "score": "paper"}],
                                                    "features": [], "validation": []})


def _stub_surface_loaders(mp):
    from dynlcd.experiments import partition_surface

    img = np.zeros((120, 160), np.uint8)
    mp.setattr(partition_surface, "load_corridor", lambda conf: ([img], [img], None))
    mp.setattr(partition_surface, "load_synthetic", lambda conf: None)


def _stub_table3_main(mp):
    from dynlcd.experiments import table3

    mp.setattr(table3, "main", lambda *a, **k: {"towns": [{"seed": 201, "rows": {}}]})


def _call(module, fn):
    def call(data, synth):
        import importlib

        return fn(importlib.import_module(f"dynlcd.experiments.{module}"), data, synth)

    return call


ROWS = [
    Row("rank_ema", "rank_ema", _dyn("rank_ema"), "synth/sequences/00/times.txt"),
    Row("persistence", "persistence", _dyn("persistence"), f"data/{K}/sequences/00/velodyne/000000.bin"),
    Row("fusion", "fusion", _dyn("fusion"), f"data/{K}/sequences/08/velodyne/001500.bin"),
    Row("cross_path", "cross_path", _dyn("cross_path"), f"data/{K}/sequences/00/velodyne/000001.bin"),
    Row("detection", "detection", _call("detection", lambda m, d, s: m.main(
        m.Conf(train_root=str(s), test_roots=((0.1, str(s)),)))), "synth/meta.json"),
    Row("verification", "verification", _call("verification", lambda m, d, s: m.main("smoke")),
        f"data/{K}/sequences/08/velodyne/000720.bin"),
    Row("netvlad_readings", "netvlad_readings", _call("netvlad_readings", lambda m, d, s: m.main("smoke")),
        f"data/{K}/sequences/00/velodyne/000005.bin"),
    Row("ground_truth", "ground_truth", _call("ground_truth", lambda m, d, s: m.main("smoke")), f"data/{K}/poses/00.txt"),
    Row("local_features", "local_features", _call("local_features", lambda m, d, s: m.main(m.Conf(synth_root=str(s)))),
        f"data/{K}/sequences/00/image_0/000001.png"),
    Row("metric_readings", "metric_readings", _call("metric_readings", lambda m, d, s: m.main("smoke")), None),
    Row("single_image", "single_image", _call("single_image", lambda m, d, s: m.main("smoke")),
        "data/nordland/summer/images-00010.png"),
    Row("calibration", "calibration", _call("calibration", lambda m, d, s: m.main("smoke")),
        f"data/{K}/sequences/00/velodyne/000015.bin"),
    Row("cues", "cues", _call("cues", lambda m, d, s: m.main("smoke")), f"data/{K}/sequences/08/labels/001500.label"),
    Row("roms_solver", "roms_solver", _call("roms_solver", lambda m, d, s: m.main("full")), None),
    Row("roms_table2", "roms_table2", _call("roms_table2", lambda m, d, s: m.main(_t2conf())),
        "data/nordland/winter/images-00010.png"),
    Row("roms_table2", "roms_features", _call("roms_table2", lambda m, d, s: m.raw_features(
        _t2conf(), "hog", [np.zeros((32, 64))], [np.zeros((32, 64))])), "data/nordland/summer/images-00020.png"),
    Row("roms_table2", "roms_point", _call("roms_table2", lambda m, d, s: m.roms_point(
        m.PointConf(_t2conf(), "hog", 2, 0.1, 0.1, 2))), "data/nordland/winter/images-00020.png"),
    Row("roms_table2", "roms_point_data", _call("roms_table2", lambda m, d, s: m._point_data(
        _t2conf(), "hog", 2, None)), "data/nordland/summer/images-00010.png"),
    Row("roms_fig5", "roms_fig5", _call("roms_fig5", lambda m, d, s: m.main(m.Conf(table2=_t2conf()))),
        "data/nordland/winter/images-00010.png", _stub_table2),
    Row("gallery_sequences", "gallery_sequences", _call("gallery_sequences", lambda m, d, s: m.main(
        table2=_t2conf(), write=False)), "data/nordland/summer/images-00020.png", _stub_table2),
    Row("gallery_bayes", "gallery_bayes", _call("gallery_bayes", lambda m, d, s: m.main(page="memory", write=False)),
        "data/corridor/ground_truth_new.npy"),
    Row("gallery", "gallery", _call("gallery", lambda m, d, s: m.main("smoke", root=d / K, write=False)),
        f"data/{K}/sequences/00/velodyne/000000.bin"),
    Row("partition_surface", "seed004_partition_surface_points", _call("partition_surface", lambda m, d, s: m.main(
        m.Conf(counts=(4,), cells=(), coverages=(1.0,), surf_thresholds=(), synth_frames=0))), "data/corridor/query/000.png",
        _stub_surface_loaders),
    Row("partition_surface", "partition_surface_data", _call("partition_surface", lambda m, d, s: m._data(
        m.Conf(synthetic=str(s)))), "synth/meta.json"),
    Row("table1", "seed004_partition_surface_points", _call("table1", lambda m, d, s: m.main(
        m.Conf(surface=m.partition_surface.Conf(counts=(4,), cells=(), coverages=(1.0,), surf_thresholds=(),
                                                synth_frames=0)))),
        "data/corridor/ref/000.png", _stub_surface_loaders),
    Row("table3", "table3-town", _call("table3", lambda m, d, s: m.town("test")), "data/weights/alike/alike-t.pth"),
    Row("table3", "table3-validation", _call("table3", lambda m, d, s: m.validation("test")),
        "data/weights/alike/alike-t.pth"),
    Row("table3", "table3_compare", _call("table3", lambda m, d, s: m.compare({"key": "k"}, [("baseline", "fused")])),
        None),
    Row("table3", "table3_tables", _call("table3", lambda m, d, s: m.assemble("test", [{"seed": 201}])), None),
    Row("fig7", "table3-town", _call("fig7", lambda m, d, s: m.main("test")), "data/weights/alike/alike-t.pth"),
    Row("table2", "table2-town", _call("table2", lambda m, d, s: m.main(m.confs["smoke"])),
        "data/weights/alike/alike-t.pth", _stub_table3_main),
    Row("surf_checks", "seed004_surf_checks", _call("surf_checks", lambda m, d, s: m.main(m.Conf(kitti_frames=(0, 2)))),
        f"data/{K}/sequences/00/image_0/000002.png"),
    Row("baseline_diagnosis", "baseline-diagnosis-train", _call("baseline_diagnosis", lambda m, d, s: m.train("smoke")),
        None),
    Row("baseline_diagnosis", "baseline-diagnosis-town", _call("baseline_diagnosis", lambda m, d, s: m.town(
        dataclasses.replace(m.confs["smoke"], train=None), 201)), "data/weights/alike/alike-t.pth"),
    Row("baseline_diagnosis", "baseline-diagnosis-real", _call("baseline_diagnosis", lambda m, d, s: m.real("smoke")),
        f"data/{K}/sequences/08/velodyne/001500.bin"),
    Row("baseline_diagnosis", "baseline-diagnosis-ground", _call("baseline_diagnosis", lambda m, d, s: m.ground(
        "smoke")), f"data/{K}/sequences/00/velodyne/000000.bin"),
    Row("kitti_trajectory", "kitti_trajectory", _call("kitti_trajectory", lambda m, d, s: m.main(
        m.KittiTrajectoryConf(frames=100, step=8.0))), f"data/{K}/poses/00.txt"),
]

_CALLS = re.compile(r"\b(cached|run_page|cache\.memo|cache\.cached_arrays|cache\.cached_file|cache\.key)\(")


def test_every_caching_module_has_a_row():
    caching = {p.stem for p in EXPERIMENTS.glob("*.py")
               if not p.stem.startswith("_") and _CALLS.search(p.read_text())}
    missing = sorted(caching - {r.module for r in ROWS})
    assert not missing, f"experiment modules that cache without a row in tests/test_cache_inputs.py: {missing}"


@pytest.fixture
def spy(monkeypatch):
    """``spy(target)``: the key of the first cache entry named ``target``, raised as Reached before its lookup."""
    real = cache.key

    def arm(target):
        def key(name, conf, *, inputs, extra=(), code=None):
            k = real(name, conf, inputs=inputs, extra=extra, code=code)
            if name == target:
                raise Reached(k)
            return k

        monkeypatch.setattr(cache, "key", key)

    return arm


def _reach(row, data, synth, cache_dir):
    with pytest.raises(Reached) as info:
        row.call(data, synth)
    return info.value.args[0]


@pytest.mark.parametrize("row", ROWS, ids=[f"{r.module}:{r.target}" for r in ROWS])
def test_a_swapped_data_folder_gets_another_key(row, spy, tmp_path, monkeypatch):
    monkeypatch.setenv(cache.DIGEST_ENV, str(tmp_path / "digests.sqlite"))
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.delenv("DYNLCD_ALIKE_WEIGHTS", raising=False)
    monkeypatch.chdir(tmp_path)  # no shared/data above: the environment variable decides
    cache.clear_memo()
    a, b = make_data(tmp_path / "a"), tmp_path / "b"
    shutil.copytree(a, b)
    synth = make_synth(tmp_path / "synth")
    if row.patch is not None:
        row.patch(monkeypatch)
    spy(row.target)
    monkeypatch.setenv("DYNLCD_DATA_ROOT", str(a))
    first = _reach(row, a, synth, tmp_path)
    if row.changed is None:  # reads no files: its key names none
        assert all(fp["kind"] == "none" or fp["path"] is None for fp in first.record["inputs"]), first.record["inputs"]
        return
    monkeypatch.setenv("DYNLCD_DATA_ROOT", str(b))  # the issue's case: another folder, the same names
    other = _reach(row, b, synth, tmp_path)
    where, rel = row.changed.split("/", 1)
    if where == "data":
        assert other.digest != first.digest, f"{row.target}: switching $DYNLCD_DATA_ROOT kept the key"
    monkeypatch.setenv("DYNLCD_DATA_ROOT", str(a))
    assert _reach(row, a, synth, tmp_path).digest == first.digest  # same inputs, same key
    cache.clear_memo()
    change((a if where == "data" else synth) / rel)  # same path, same size and time stamp, new content
    assert _reach(row, a, synth, tmp_path).digest != first.digest, f"{row.target}: {row.changed} is not in its key"


def test_the_issue_case_end_to_end_roms_features_follow_the_folder(tmp_path, monkeypatch):
    """``roms_table2.raw_features`` on two Nordland folders in turn: each gets its own features."""
    from dynlcd.experiments import roms_table2

    monkeypatch.setenv(cache.DIGEST_ENV, str(tmp_path / "digests.sqlite"))
    monkeypatch.chdir(tmp_path)
    conf = _t2conf()
    out = {}
    for name, seed in (("summer-first", 1), ("winter-first", 2)):
        root = tmp_path / name
        for season in ("summer", "winter"):
            for i in (10, 20):
                _png(root / "nordland" / season / f"images-{i:05d}.png", seed * 100 + i + (season == "winter"))
        monkeypatch.setenv("DYNLCD_DATA_ROOT", str(root))
        maps, queries = roms_table2.load_images(conf)
        out[name] = roms_table2.raw_features(conf, "hog", maps, queries, cache_dir=tmp_path / "cache")
    assert not np.array_equal(out["summer-first"][0], out["winter-first"][0])
    # and the seed is in the key (it fits ORB-BoW's vocabulary)
    k1 = cache.key("roms_features", conf, inputs=roms_table2.inputs(conf), extra=["orb-bow", 2])
    k2 = cache.key("roms_features", dataclasses.replace(conf, seed=1), inputs=roms_table2.inputs(conf),
                   extra=["orb-bow", 2])
    assert k1.digest != k2.digest
