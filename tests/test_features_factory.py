"""dynlcd.features: the factory, weight discovery, and a torch-free import."""

from __future__ import annotations

import subprocess
import sys

import pytest

from dynlcd.features import ALIKE_WEIGHTS_ENV, EXTRACTORS, alike_available, get_extractor


def test_names():
    assert EXTRACTORS == ("alike-t", "alike-s", "alike-n", "alike-l", "builtin")
    assert get_extractor("builtin").name == "builtin"
    assert get_extractor("BUILTIN", max_keypoints=10).config.max_keypoints == 10
    for bad in ("alike-x", "surf", ""):
        with pytest.raises(ValueError, match="expected one of"):
            get_extractor(bad)


def test_alike_available(tmp_path, monkeypatch):
    monkeypatch.delenv(ALIKE_WEIGHTS_ENV, raising=False)
    assert not alike_available("alike-t")
    (tmp_path / "alike-t.pth").write_bytes(b"x")
    assert alike_available("alike-t", tmp_path) and not alike_available("alike-n", tmp_path)
    assert alike_available("alike-t", tmp_path / "alike-t.pth")
    monkeypatch.setenv(ALIKE_WEIGHTS_ENV, str(tmp_path))
    assert alike_available("alike-t")


def test_import_does_not_load_torch_and_builtin_runs_without_it():
    code = (
        "import sys, numpy as np, dynlcd.features as F;"
        "f = F.get_extractor('builtin').extract(np.random.default_rng(0).random((64, 64)).astype('float32'));"
        "print('torch' in sys.modules, len(f) > 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"]
