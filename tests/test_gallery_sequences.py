"""The sequence-matching gallery: which queries are shown, the page it writes, and the folders it refuses."""

import json

import numpy as np
import pytest

from dynlcd._io import MARKER_NAME, OutputFolderError
from dynlcd.experiments.gallery_sequences import select_failures, true_rank
from dynlcd.viz.gallery_sequences import write_sequence_gallery


def test_false_positives_by_confidence_and_misses_worst_first():
    #            0     1     2     3     4     5     6     7
    correct = [True, False, True, True, False, True, False, True]
    conf = [0.95, 0.90, 0.80, 0.30, 0.85, 0.20, 0.10, 0.99]
    fp, miss, thr = select_failures(correct, conf, n_false=2, n_miss=10)
    # wrong queries by confidence: 1 (0.90), 4 (0.85), 6 (0.10); two shown
    assert fp.tolist() == [1, 4]
    # 7 (0.99) and 0 (0.95) are right and above the first wrong one: recovered at 100 % precision
    assert thr == pytest.approx(0.95)
    # not recovered and not shown: the wrong 6 first, then right ones by confidence 0.20, 0.30, 0.80
    assert miss.tolist() == [6, 5, 3, 2]
    fp, miss, _ = select_failures(correct, conf, n_false=0, n_miss=2)
    assert fp.tolist() == [] and miss.tolist() == [6, 4]
    with pytest.raises(ValueError, match="n_false"):
        select_failures(correct, conf, n_false=-1, n_miss=1)
    with pytest.raises(ValueError, match="equal 1-D"):
        select_failures(correct, conf[:3], n_false=1, n_miss=1)


def test_true_rank_counts_rivals_above_the_true_place():
    value = [0.1, 0.9, 0.5, 0.7, 0.3]
    centre = [5.0, 50.0, 12.0, 80.0, 9.0]
    assert true_rank(value, centre, truth=10.0, tolerance=3) == 3  # 0.9, 0.7 above 0.5 at 12
    assert true_rank(value, centre, truth=200.0, tolerance=3) is None


def _case(kind, start, pred, s=4, n=40):
    m0 = int(np.clip(round(pred - (s - 1) / 2), 0, n - s))
    lo = max(0, int(min(pred, start) - 3))
    rows = int(max(pred, start + s) + 4) - lo
    return dict(kind=kind, query=start, start=start, place=start, s=s, pred_centre=pred, true_centre=start + 1.5,
                offset=pred - start - 1.5, correct=kind == "miss", confidence=0.5, second=0.2, conf_rank=1,
                true_rank=2, gap=1e-3, query_frames=list(range(start, start + s)),
                matched_frames=list(range(m0, m0 + s)), true_frames=list(range(start, start + s)),
                windows=[{"lo": lo, "diff": np.full((rows, s), 0.5).tolist(), "absA": np.zeros((rows, s)).tolist()}])


@pytest.fixture
def tiny():
    rng = np.random.default_rng(0)
    maps = [(rng.random((8, 16)) * 255).astype(np.uint8) for _ in range(40)]
    queries = [(rng.random((8, 16, 3)) * 255).astype(np.uint8) for _ in range(40)]
    summary = dict(row="ROMS (full), paper", s=4, lam1=0.1, lam2=0.1, column="Nordland", places=40, n_val=0,
                   features={"modalities": "hog", "pca": 16}, n=10, k100=0, n_correct=3, r100=0.0, acc=0.3,
                   threshold=None, agrees_with_table=True, table_r100=0.0, table_acc=0.3, n_false_total=7,
                   n_miss_total=10)
    return [_case("false positive", 20, 5.0), _case("miss", 3, 4.5)], summary, maps, queries


def test_page_pngs_marker_and_rewrite(tiny, tmp_path):
    cases, summary, maps, queries = tiny
    out = tmp_path / "gal"
    page = write_sequence_gallery(out, cases, summary, maps, queries, strip=3, dpi=30)
    assert page == out / "index.html"
    names = sorted(p.name for p in out.iterdir())
    assert names == [MARKER_NAME, "fp_00_q20.png", "gallery.json", "index.html", "miss_00_q3.png"]
    assert (out / "fp_00_q20.png").read_bytes()[:4] == b"\x89PNG"
    text = page.read_text()
    assert "Top false positives (1 shown)" in text and "Worst misses (1 shown)" in text
    assert "ground-truth frame offset" in text and "+14.5" not in text and "-16.5 places" in text
    man = json.loads((out / "gallery.json").read_text())
    assert [c["name"] for c in man["cases"]] == ["fp_00_q20.png", "miss_00_q3.png"]
    # a second gallery in the same folder replaces our own PNGs and nothing else
    write_sequence_gallery(out, cases[1:], summary, maps, queries, strip=2, dpi=30)
    assert not (out / "fp_00_q20.png").exists() and (out / "miss_00_q3.png").is_file()
    # a file someone else put into our folder under a name the page would write is not overwritten
    (out / "fp_00_q20.png").write_bytes(b"theirs")
    with pytest.raises(OutputFolderError, match="not written by dynlcd gallery"):
        write_sequence_gallery(out, cases, summary, maps, queries, strip=2, dpi=30)
    assert (out / "fp_00_q20.png").read_bytes() == b"theirs"


def test_refuses_a_folder_it_did_not_create(tiny, tmp_path):
    cases, summary, maps, queries = tiny
    out = tmp_path / "theirs"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputFolderError, match="did not write"):
        write_sequence_gallery(out, cases, summary, maps, queries, dpi=30)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    f = tmp_path / "afile"
    f.write_text("x")
    with pytest.raises(OutputFolderError, match="existing file"):
        write_sequence_gallery(f, cases, summary, maps, queries, dpi=30)


def test_show_page_embeds_the_images(tiny, tmp_path):
    from dynlcd.viz.gallery_page import embedded_block

    cases, summary, maps, queries = tiny
    page = write_sequence_gallery(tmp_path / "g", cases, summary, maps, queries, strip=2, dpi=30)
    block = embedded_block(page, "Failure gallery")
    assert block.startswith("<details>") and block.count("data:image/jpeg;base64,") == 2


def test_main_re_solves_the_row_and_says_whether_it_agrees_with_the_table(tmp_path, monkeypatch):
    """End to end on a tiny aligned route with one perceptual alias: offsets, frames, windows, the agreement check."""
    from dynlcd import cache
    from dynlcd.experiments import gallery_sequences, roms_table2

    rng = np.random.default_rng(1)
    N, n_val, s = 60, 20, 4
    raw_map = rng.normal(size=(N, 12))
    raw_query = raw_map + 0.3 * rng.normal(size=raw_map.shape)
    # the query sequence at test offset 19 looks exactly like map places 35..38 of the test part
    raw_query[n_val + 19:n_val + 23] = raw_map[n_val + 35:n_val + 39]
    images = [(rng.random((6, 10)) * 255).astype(np.uint8) for _ in range(N)]
    starts = [0, 6, 11, 19, 27, 33]
    row = {"row": "ROMS (full), paper", "score": "paper", "s": s, "f1": 0.05, "f2": 0.05, "r100": 0.9,
           "acc": 0.9, "k100": 5, "n_correct": 5}
    t2 = {"column": "Nordland", "places": N, "n_val": n_val, "chosen_features": {"modalities": "hog", "pca": 8},
          "starts": {"validation": [0, 4], "test": starts}, "test": [row], "validation": [], "choices": [],
          "windows": [10, 5]}
    parts = {"validation": (0, n_val), "test": (n_val, N)}
    monkeypatch.setattr(roms_table2, "main", lambda conf, **kw: t2)
    monkeypatch.setattr(roms_table2, "load_images", lambda conf: (images, images))
    monkeypatch.setattr(roms_table2, "inputs", lambda conf: [])  # the route is made here, in memory
    cache.clear_memo("roms_point_data")
    monkeypatch.setattr(roms_table2, "_part_starts", lambda conf, n: (n_val, parts, {
        "validation": np.array([0, 4]), "test": np.array(starts)}))
    monkeypatch.setattr(roms_table2, "raw_features", lambda conf, k, m, q, cache_dir=None: (raw_map, raw_query))
    out = gallery_sequences.main("smoke", table2="smoke", cache_dir=tmp_path / "cache", out_dir=tmp_path / "g",
                                 gallery={"n_false": 6, "n_miss": 6, "window": 8})
    sm = out["summary"]
    assert sm["n"] == len(starts) and sm["s"] == s
    # only the aliased query is placed wrong (±10 places): the one false positive, about 16 places ahead of its truth
    assert sm["n_correct"] == len(starts) - 1 and sm["agrees_with_table"] is False and sm["window"] == 10
    assert sm["certified"] == sm["n_solves"] == len(starts)  # the re-solves are certified too, and counted
    assert "NOTE: the re-solved decisions give" in out["page"].read_text()
    fp = [c for c in out["cases"] if c["kind"] == "false positive"]
    assert [c["start"] for c in fp] == [19] and not fp[0]["correct"]
    assert 14 <= fp[0]["offset"] <= 18 and fp[0]["true_rank"] != 1
    assert fp[0]["query_frames"] == [n_val + 19 + i for i in range(s)] == fp[0]["true_frames"]
    assert fp[0]["matched_frames"][0] - n_val in (34, 35, 36)
    # match and truth 16 places apart, window 8: two difference-matrix windows, s columns each
    assert len(fp[0]["windows"]) == 2 and all(np.asarray(w["diff"]).shape[1] == s for w in fp[0]["windows"])
    # misses: queries not recovered at 100 % precision, every one of them right (only the alias is wrong)
    miss = [c for c in out["cases"] if c["kind"] == "miss"]
    assert len(miss) == sm["n_miss_total"] - 1 and all(c["correct"] for c in miss)
    with pytest.raises(ValueError, match="row: expected a ROMS row"):
        gallery_sequences.main("smoke", table2="smoke", cache_dir=tmp_path / "cache", gallery={"row": "nope"})
    with pytest.raises(ValueError, match="part"):
        gallery_sequences.main("smoke", table2="smoke", gallery={"part": "train"})
