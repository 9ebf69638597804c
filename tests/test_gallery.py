"""The failure gallery of a run folder: which cases, their numbers, the page, and what it refuses to overwrite."""

import json

import numpy as np
import pytest

from dynlcd.pipeline import PIPELINE_PRESETS, RunFolderError, RunResult, write_run
from dynlcd.retrieval import Candidates
from dynlcd.viz import gallery as G

F = 14  # frames 10..13 revisit 0..3 (2 m apart); the others are far from everything


def _positions():
    p = np.c_[np.arange(F) * 30.0, np.zeros(F)]
    p[10:14] = p[0:4] + [2.0, 0.0]
    return p


def _write_kitti(root, n_frames):
    """A tiny KITTI layout: scans, grey images and labels (frame k: k % 5 moving points of 20, 3 parked)."""
    seq = root / "sequences" / "00"
    for d in ("velodyne", "image_0", "labels"):
        (seq / d).mkdir(parents=True)
    (root / "poses").mkdir()
    rng = np.random.default_rng(0)
    import cv2

    for i in range(n_frames):
        pts = np.c_[rng.uniform(-20, 20, (20, 2)), rng.uniform(-1, 1, 20), np.full(20, 0.5)].astype(np.float32)
        pts.tofile(seq / "velodyne" / f"{i:06d}.bin")
        lab = np.full(20, 50, np.uint32)
        lab[: i % 5] = 252
        lab[10:13] = 10
        lab.tofile(seq / "labels" / f"{i:06d}.label")
        cv2.imwrite(str(seq / "image_0" / f"{i:06d}.png"), (rng.random((24, 80)) * 255).astype(np.uint8))
    poses = np.tile(np.eye(4)[:3].ravel(), (n_frames, 1))
    np.savetxt(root / "poses" / "00.txt", poses)


def _result():
    queries = np.arange(5, F)
    # retrieval lists: k = 3 candidates
    idx = {5: [0, 1, 2], 6: [1, 2, 3], 7: [0, 2, 1], 8: [3, 1, 0], 9: [4, 0, 1],
           10: [0, 5, 6], 11: [7, 6, 5], 12: [6, 2, 4], 13: [5, 6, 7]}
    indices = np.array([idx[q] for q in queries])
    sims = np.tile([0.9, 0.8, 0.7], (len(queries), 1))
    # final decisions: 10 right (0.95), 11 wrong (0.99: the top false positive), 12 right but low (0.3),
    # 13 wrong (0.5; its true match 3 not retrieved), 5..9 have no loop: 7 claims 0 (0.97), the rest low
    best = np.array([0, 1, 0, 3, 4, 0, 7, 2, 5])
    score = np.array([0.2, 0.1, 0.97, 0.15, 0.05, 0.95, 0.99, 0.3, 0.5])
    ranked = np.c_[best, np.full(len(queries), -1)]
    tiers = np.c_[np.full(len(queries), 2), np.full(len(queries), -1)].astype(np.int8)
    inliers = np.c_[np.arange(len(queries)) + 10, np.zeros(len(queries), int)]
    return RunResult(Candidates(indices, sims, queries), ranked, tiers, np.zeros_like(sims[:, :2]), inliers,
                     best, score, [])


@pytest.fixture
def run_dir(tmp_path):
    root = tmp_path / "kitti"
    _write_kitti(root, F + 2)  # the run covers frames 2 .. 2 + F of the dataset
    meta = dict(dataset="kitti", root=str(root), sequence="00", frames=[2, 2 + F], top_k=3,
                convention=dict(radius=4.0, min_gap=3, causal=True))
    return write_run(tmp_path / "run", _result(), PIPELINE_PRESETS["fast"], metrics={}, positions=_positions(),
                     meta=meta)


def test_cases_are_the_confident_errors_and_the_unrecovered_loops(run_dir):
    cases, summary = G.gallery_cases(run_dir, n_false=2, n_miss=5)
    fp = [c for c in cases if c.kind == "false positive"]
    miss = [c for c in cases if c.kind == "miss"]
    # false positives by score: 11 (0.99, a loop query claiming a far frame), then 7 (0.97, no loop at all)
    assert [c.query for c in fp] == [11, 7]
    assert fp[0].score_rank == 1 and fp[1].score_rank == 2
    pos = _positions()
    assert fp[0].true_match == 1 and fp[0].distance_m == pytest.approx(np.linalg.norm(pos[11] - pos[7]))
    assert fp[0].true_distance_m == pytest.approx(2.0) and fp[0].true_rank is None
    assert fp[0].inliers == 16 and fp[0].true_inliers is None
    # recall at 100 % precision is 0 (the top score is wrong): every loop query not shown as a FP is a miss,
    # the one whose true match was never retrieved (13) first, then by score (12: 0.3 before 10: 0.95)
    assert summary["recall_at_full_precision"] == 0.0
    assert [c.query for c in miss] == [13, 12, 10]
    assert miss[1].true_rank == 2 and miss[2].true_rank == 1 and miss[2].true_inliers == 15
    assert summary["n_false_total"] == 7 and summary["metrics"]["n_loops"] == 4


def test_page_and_pngs_with_images_bev_and_label_shares(run_dir):
    page = G.write_gallery(run_dir, n_false=2, n_miss=2, dpi=40)
    assert page == run_dir / "gallery" / "index.html"
    man = json.loads((page.parent / "gallery.json").read_text())
    assert len(man["cases"]) == 4 and all((page.parent / c["image"]).is_file() for c in man["cases"])
    text = page.read_text()
    assert "Top false positives" in text and "Worst misses" in text and man["cases"][0]["image"] in text
    # labels: run frame i is dataset frame i + 2, with (i + 2) % 5 moving points of 20 and 3 parked
    c0 = man["cases"][0]
    q = c0["query"]
    assert c0["shares"][str(q)]["moving"] == pytest.approx(((q + 2) % 5) / 20)
    assert c0["shares"][str(q)]["parked"] == pytest.approx(3 / 20)
    assert "moving / parked" in text
    # rewriting is allowed (the gallery's own files), and the run folder still reads
    G.write_gallery(run_dir, n_false=1, n_miss=1, dpi=40)
    assert sorted(p.name for p in page.parent.iterdir()) == [".dynlcd-owner.json", "fp_00_q11.png", "gallery.json",
                                                             "index.html", "miss_00_q13.png"]
    from dynlcd.pipeline import read_run

    read_run(run_dir)


def test_without_the_dataset_the_page_still_has_the_numbers(run_dir, tmp_path):
    import shutil

    shutil.rmtree(tmp_path / "kitti")
    page = G.write_gallery(run_dir, n_false=1, n_miss=1, dpi=30)
    assert "ground-truth distance" in page.read_text()


def test_refuses_foreign_files_and_bad_runs(run_dir, tmp_path):
    (run_dir / "gallery").mkdir()
    (run_dir / "gallery" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="did not write"):
        G.write_gallery(run_dir)
    assert (run_dir / "gallery" / "notes.txt").read_text() == "mine"
    with pytest.raises(RunFolderError, match="incomplete"):
        G.write_gallery(tmp_path)
    with pytest.raises(ValueError, match="n_false"):
        G.gallery_cases(run_dir, n_false=-1)


def test_show_embeds_the_images(run_dir):
    page = G.show(run_dir, n_false=1, n_miss=1, dpi=30)
    assert page.is_file()


def test_cli_gallery(run_dir, capsys):
    from dynlcd.cli import main

    assert main(["gallery", str(run_dir), "--false", "1", "--misses", "1"]) == 0
    assert "index.html" in capsys.readouterr().out
    assert main(["gallery", str(run_dir / "nope")]) == 1
    assert "not a folder" in capsys.readouterr().err


def test_show_result_of_an_in_memory_run_with_a_dataset(tmp_path):
    from dataclasses import dataclass

    @dataclass
    class _F:
        image_0: np.ndarray
        labels: np.ndarray
        scan: None = None

    frames = [_F(np.full((10, 30), 10 * i, np.uint8), np.array([252] * (i % 5) + [10] * 2 + [50] * (8 - i % 5),
                                                               np.uint32)) for i in range(F)]
    page = G.show_result(_result(), PIPELINE_PRESETS["fast"], _positions(), dataset=frames, min_gap=3,
                         out=tmp_path / "mem", n_false=1, n_miss=1, dpi=30)
    man = json.loads((page.parent / "gallery.json").read_text())
    q = man["cases"][0]["query"]
    assert man["cases"][0]["shares"][str(q)] == pytest.approx({"moving": (q % 5) / 10, "parked": 0.2})
    with pytest.raises(FileExistsError, match="not empty"):
        G.show_result(_result(), PIPELINE_PRESETS["fast"], _positions(), out=tmp_path / "mem")
