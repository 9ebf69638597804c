"""dynlcd.cache: keys from the content of what is read, the conf and the code; checked entries; memos."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass

import numpy as np
import pytest

from dynlcd import cache


@dataclass(frozen=True)
class Conf:
    a: int = 1
    seed: int = 0


@pytest.fixture(autouse=True)
def digests(tmp_path, monkeypatch):
    """A digest table of this test's own, and no memo carried between tests."""
    monkeypatch.setenv(cache.DIGEST_ENV, str(tmp_path / "digests.sqlite"))
    cache._DIGESTS.mem.clear()
    cache.clear_memo()
    yield
    cache.clear_memo()


def _old(path, seconds=10):
    """Make a file look written ``seconds`` ago (so its digest may be remembered)."""
    t = time.time() - seconds
    os.utime(path, (t, t))


def _folder(root, content: bytes):
    root.mkdir(parents=True, exist_ok=True)
    (root / "sub").mkdir(exist_ok=True)
    (root / "a.bin").write_bytes(content)
    (root / "sub" / "b.txt").write_text("same")
    return root


# ------------------------------------------------------------------ keys


def test_key_changes_with_every_conf_field_extra_code_and_input(tmp_path):
    f = tmp_path / "x.bin"
    f.write_bytes(b"one")
    base = cache.key("exp", Conf(), inputs=[f])
    assert cache.key("exp", Conf(), inputs=[f]).digest == base.digest  # stable
    others = [cache.key("exp", Conf(a=2), inputs=[f]), cache.key("exp", Conf(seed=1), inputs=[f]),
              cache.key("exp", Conf(), inputs=[f], extra=[7]), cache.key("exp", Conf(), inputs=[f], code="other"),
              cache.key("exp", Conf(), inputs=[]), cache.key("exp", Conf(), inputs=[None]),
              cache.key("other", Conf(), inputs=[f])]
    digests = {k.digest for k in others}
    assert base.digest not in digests and len(digests) == len(others)
    assert base.record["conf"] == {"a": 1, "seed": 0} and base.record["inputs"][0]["kind"] == "file"
    assert base.record["threads"]["name"] == "reproducible"


def test_same_size_and_mtime_is_not_the_same_content(tmp_path):
    f = tmp_path / "x.bin"
    f.write_bytes(b"aaaa")
    _old(f)
    before = cache.key("exp", Conf(), inputs=[f])
    st = f.stat()
    f.write_bytes(b"bbbb")  # same size, then the old modification time put back
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert f.stat().st_size == st.st_size and f.stat().st_mtime_ns == st.st_mtime_ns
    assert cache.key("exp", Conf(), inputs=[f]).digest != before.digest


def test_a_folder_swapped_in_place_gives_another_key(tmp_path):
    live = tmp_path / "data"
    _folder(live, b"summer")
    for p in live.rglob("*"):
        _old(p)
    k1 = cache.key("exp", Conf(), inputs=[live])
    live.rename(tmp_path / "summer")
    _folder(tmp_path / "winter", b"winter")  # same names and sizes
    (tmp_path / "winter").rename(live)
    k2 = cache.key("exp", Conf(), inputs=[live])
    assert k1.digest != k2.digest
    assert k1.record["inputs"][0]["files"] == k2.record["inputs"][0]["files"] == 2
    # a relative path is recorded resolved
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        assert cache.key("exp", Conf(), inputs=["data"]).digest == k2.digest
    finally:
        os.chdir(cwd)


def test_fingerprint_of_nothing_and_of_a_missing_path(tmp_path):
    assert cache.fingerprint(None)["kind"] == "none"
    assert cache.fingerprint(tmp_path / "nope")["kind"] == "missing"
    with pytest.raises(TypeError, match="single path"):
        cache.key("exp", Conf(), inputs=str(tmp_path))
    with pytest.raises(ValueError, match="plain folder name"):
        cache.key("../up", Conf(), inputs=[])


def test_digests_are_remembered_by_identity_not_recomputed(tmp_path, monkeypatch):
    monkeypatch.setattr(cache, "_RACY_NS", 0)  # the file's change time is "now" (no tool can set it back)
    f = tmp_path / "big.bin"
    f.write_bytes(b"x" * 1000)
    first = cache.file_sha256(f)
    cache._DIGESTS.mem.clear()  # as a new process: only the SQLite table is left
    reads = []
    real_open = open

    def spy(path, *a, **k):
        reads.append(str(path))
        return real_open(path, *a, **k)

    monkeypatch.setattr("builtins.open", spy)
    assert cache.file_sha256(f) == first
    assert str(f) not in reads  # served from the table
    monkeypatch.setattr("builtins.open", real_open)
    time.sleep(0.01)
    f.write_bytes(b"y" * 1000)  # any write changes the change time
    assert cache.file_sha256(f) != first


def test_a_young_file_is_hashed_again(tmp_path):
    f = tmp_path / "new.bin"
    f.write_bytes(b"fresh")
    cache.file_sha256(f)
    assert cache._ident(f.stat()) not in cache._DIGESTS.mem  # written within 2 s: not remembered


# ------------------------------------------------------------------ JSON entries


def test_cached_computes_once_and_converts(tmp_path):
    calls = []

    def compute():
        calls.append(1)
        return {"v": np.float64(0.5), "arr": np.arange(3), "nan": float("nan"), "t": (1, 2)}

    first = cache.cached("exp", Conf(), compute, inputs=[], cache_dir=tmp_path)
    second = cache.cached("exp", Conf(), compute, inputs=[], cache_dir=tmp_path)
    assert first == second == {"v": 0.5, "arr": [0, 1, 2], "nan": "nan", "t": [1, 2]}
    assert len(calls) == 1
    assert cache.cached("exp", Conf(), compute, inputs=[], cache_dir=tmp_path, use_cache=False) == first
    assert len(calls) == 2
    (entry,) = (tmp_path / "exp").iterdir()  # no temporary left behind
    assert json.loads(entry.read_text())["recipe"]["conf"] == {"a": 1, "seed": 0}


@pytest.mark.parametrize("damage", ["truncated", "edited", "not json", "another key", "old layout"])
def test_a_damaged_entry_is_recomputed_not_served(tmp_path, damage):
    cache.cached("exp", Conf(), lambda: {"ap": 0.25}, inputs=[], cache_dir=tmp_path)
    (entry,) = (tmp_path / "exp").iterdir()
    raw = entry.read_text()
    if damage == "truncated":
        entry.write_text(raw[: len(raw) // 2])
    elif damage == "edited":  # valid JSON, the number changed, the checksum left as it was
        entry.write_text(raw.replace('"ap":0.25', '"ap":1.0'))
        assert json.loads(entry.read_text())["result"] == {"ap": 1.0}
    elif damage == "not json":
        entry.write_text("{not json")
    elif damage == "another key":  # a valid entry of another conf copied over this one
        cache.cached("exp", Conf(a=9), lambda: {"ap": 1.0}, inputs=[], cache_dir=tmp_path)
        other = next(p for p in (tmp_path / "exp").iterdir() if p != entry)
        entry.write_bytes(other.read_bytes())
    else:  # an entry written before checksums: the bare result
        entry.write_text(json.dumps({"ap": 1.0}))
    assert cache.cached("exp", Conf(), lambda: {"ap": 0.25}, inputs=[], cache_dir=tmp_path) == {"ap": 0.25}
    assert json.loads(entry.read_text())["result"] == {"ap": 0.25}  # replaced by an intact entry


def test_a_swapped_input_folder_is_computed_again(tmp_path):
    live = tmp_path / "data"

    def compute():
        return {"a": (live / "a.bin").read_text()}

    _folder(live, b"summer")
    assert cache.cached("exp", Conf(), compute, inputs=[live], cache_dir=tmp_path / "c") == {"a": "summer"}
    live.rename(tmp_path / "summer")
    _folder(live, b"winter")
    assert cache.cached("exp", Conf(), compute, inputs=[live], cache_dir=tmp_path / "c") == {"a": "winter"}


def test_compute_runs_under_the_thread_policy(tmp_path):
    from threadpoolctl import threadpool_info

    seen = cache.cached("exp", Conf(), lambda: [d["num_threads"] for d in threadpool_info()
                                                 if d["user_api"] == "blas"], inputs=[], cache_dir=tmp_path)
    assert seen and set(seen) == {1}


# ------------------------------------------------------------------ arrays


def test_cached_arrays_round_trip_and_damage(tmp_path):
    calls = []

    def compute():
        calls.append(1)
        return {"map": np.arange(6, dtype=np.float32).reshape(2, 3), "ok": np.array([True, False])}

    a = cache.cached_arrays("feat", Conf(), compute, inputs=[], cache_dir=tmp_path)
    b = cache.cached_arrays("feat", Conf(), compute, inputs=[], cache_dir=tmp_path)
    assert len(calls) == 1 and b["map"].dtype == np.float32
    np.testing.assert_array_equal(a["map"], b["map"])
    (npz,) = (tmp_path / "feat").glob("*.npz")
    data = npz.read_bytes()
    npz.write_bytes(data[:-10])  # truncated
    cache.cached_arrays("feat", Conf(), compute, inputs=[], cache_dir=tmp_path)
    assert len(calls) == 2
    (rec,) = (tmp_path / "feat").glob("*.json")
    rec.unlink()  # arrays without their record (a run killed between the two writes)
    cache.cached_arrays("feat", Conf(), compute, inputs=[], cache_dir=tmp_path)
    assert len(calls) == 3
    with pytest.raises(TypeError, match="dtype object"):
        cache.cached_arrays("feat", Conf(a=2), lambda: {"x": np.array([{}], dtype=object)}, inputs=[],
                            cache_dir=tmp_path)


# ------------------------------------------------------------------ memos


def test_memo_once_per_key_and_again_after_a_swap(tmp_path):
    live = tmp_path / "data"
    _folder(live, b"one")
    calls = []

    def load():
        calls.append(1)
        return (live / "a.bin").read_bytes()

    assert cache.memo("load", Conf(), load, inputs=[live]) == b"one"
    assert cache.memo("load", Conf(), load, inputs=[live]) == b"one"
    assert len(calls) == 1
    (live / "a.bin").write_bytes(b"two")
    assert cache.memo("load", Conf(), load, inputs=[live]) == b"two"
    for a in range(5):  # only maxsize entries of one name are kept
        cache.memo("load", Conf(a=a + 10), load, inputs=[live], maxsize=2)
    assert sum(1 for m in cache._MEMO if m[0] == "load") == 2


def test_entry_dir_is_under_the_name(tmp_path):
    k = cache.key("gallery", Conf(), inputs=[])
    assert cache.entry_dir(k, tmp_path) == tmp_path / "gallery" / k.digest


def test_code_fingerprint_covers_both_packages():
    import hashlib
    from pathlib import Path

    import dynlcd

    root = Path(dynlcd.__file__).resolve().parents[1]
    assert (root / "data_synth").is_dir()
    h = hashlib.sha256()
    for pkg in ("dynlcd", "data_synth"):
        for p in sorted((root / pkg).rglob("*.py")):
            h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes())
    assert cache.code_fingerprint() == h.hexdigest()
