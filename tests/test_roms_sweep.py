"""ROMS Fig. 5 (a-d) as sweeps of certified points: a LocalCluster gives the serial result, and resumes."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def table2_conf(tmp_path_factory):
    import cv2

    from dynlcd.experiments import roms_table2

    root = tmp_path_factory.mktemp("roms")
    rng = np.random.default_rng(0)
    world = cv2.GaussianBlur(rng.random((48, 48 * 50)).astype(np.float32), (0, 0), 3)
    for name, noise in (("map", 0.0), ("query", 0.08)):
        (root / name).mkdir()
        for i in range(45):
            img = world[:, 48 * i:48 * i + 48] + noise * rng.standard_normal((48, 48))
            cv2.imwrite(str(root / name / f"{i:06d}.png"), np.clip(255 * img, 0, 255).astype(np.uint8))
    return roms_table2.Conf(source="images", map_dir=str(root / "map"), query_dir=str(root / "query"),
                            column="St Lucia", places=45, val_fraction=0.5, modality_sets=(("hog",),),
                            pca_grid=(6,), seq_lens=(3, 5), s_ref=5, s_limit=6, lambda_fractions=(0.05, 0.3),
                            max_extensions=0, windows=(3, 2), n_val_queries=6, n_test_queries=6, max_iter=5000)


def _strip(out):
    return {k: (list(v) if isinstance(v, list) else v) for k, v in out.items()}


def test_fig5_sweep_on_a_local_cluster_equals_serial_and_resumes(table2_conf, tmp_path, dask_processes):
    from dynlcd.experiments import roms_fig5, roms_table2

    conf = roms_fig5.Conf(table2=table2_conf, modalities=("hog", "intensity"))
    serial = roms_fig5.main(conf, cache_dir=tmp_path / "serial")
    assert {(r["f1"], r["f2"]) for r in serial["a"]} == {(a, b) for a in (0.05, 0.3) for b in (0.05, 0.3)}
    assert {r["s"] for r in serial["b"]} == {3, 5} and len(serial["b"]) == 2 * len(conf.scores)
    assert {r["overlap"] for r in serial["c"]} == {"no overlap", "50 % overlap"}
    assert {r["modality"] for r in serial["d"]} == {"hog", "intensity", "hog+intensity"}  # alone, and their ensemble
    sv = serial["solves"]
    assert sv["certified"] == sv["n"] > 0  # every solve behind the figure certified, counted once per point
    # Fig. 5a's points are Table II's own validation runs of the full version (one cache, one computation)
    t2 = roms_table2.main(table2_conf, cache_dir=tmp_path / "serial")
    val = {(r["row"], r["f1"], r["f2"]): (r["r100"], r["ap"]) for r in t2["validation"]
           if r["kind"] == "roms" and r["s"] == table2_conf.s_ref}
    for r in serial["a"]:
        assert val[r["score"], r["f1"], r["f2"]] == (r["r100"], r["ap"])
    assert len(roms_fig5.verdicts(serial)) == 4 * len(conf.scores)

    cache = tmp_path / "dask"
    # the session's two process workers (tests/conftest.py), not a cluster of its own whose start-up (two
    # processes importing the library) is paid again: what is compared is the results and the cache folder
    c = dask_processes
    dask = roms_fig5.main(conf, cache_dir=cache, client=c)
    assert "roms_point" in c.run_on_scheduler(lambda dask_scheduler: list(dask_scheduler.task_prefixes))
    assert _strip(dask) == _strip(serial)

    # interrupted: two points and the assembled results are lost; a rerun makes only those again
    points = sorted((cache / "roms_point").glob("*.json"))
    assert len(points) >= 8  # 4 full + 4 single-regulariser at s_ref, s=3, the strides and modalities
    for p in [*points[:2], *(cache / "roms_fig5").glob("*.json"), *(cache / "roms_table2").glob("*.json")]:
        p.unlink()
    kept = {p: p.stat().st_mtime_ns for p in points[2:]}
    again = roms_fig5.main(conf, cache_dir=cache, client=c)
    assert _strip(again) == _strip(serial)
    assert sorted((cache / "roms_point").glob("*.json")) == points
    assert {p: p.stat().st_mtime_ns for p in points[2:]} == kept  # read, not recomputed


def test_sweep_columns_are_checked(table2_conf):
    from dynlcd.experiments import roms_table2, sweep

    point = roms_table2.PointConf(table2_conf, "hog", 6, 0.1, 0.1, 5)
    with pytest.raises(ValueError, match=r"columns: \['lam3'\]"):
        sweep(roms_table2.roms_point, [point], columns=("f1", "lam3"))
