"""dynlcd.features: the factory, weight discovery, and a torch-free import."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from dynlcd.features import ALIKE_WEIGHTS_ENV, EXTRACTORS, alike_available, get_extractor


def test_names():
    assert EXTRACTORS == ("alike-t", "alike-s", "alike-n", "alike-l", "builtin",
                          "surf", "usurf", "surf128", "surf-rtabmap", "grid")
    assert get_extractor("builtin").name == "builtin"
    assert get_extractor("BUILTIN", max_keypoints=10).config.max_keypoints == 10
    for bad in ("alike-x", "surf-x", "rtabmap", ""):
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


# Seed 004 extractors (issue 9): our SURF presets and the fixed-partition grid.
SEED004 = {"surf": ("surf", 64, False), "usurf": ("usurf", 64, True), "surf128": ("surf128", 128, False),
           "surf-rtabmap": ("surf", 64, False), "grid": ("grid", 64, True)}


@pytest.mark.parametrize("name", sorted(SEED004))
def test_seed004_names_extract_on_a_random_image(name):
    from dynlcd.features import Extractor, Features

    want_name, want_dim, upright = SEED004[name]
    ex = get_extractor(name)
    assert isinstance(ex, Extractor)
    assert (ex.name, ex.dim, ex.config.upright) == (want_name, want_dim, upright)
    # Random 4x4-pixel blocks: pixel noise alone has too little contrast for RTAB-Map's threshold 500.
    img = np.kron(np.random.default_rng(3).random((24, 32)), np.ones((4, 4))).astype(np.float32)
    f = ex.extract(img)
    assert isinstance(f, Features) and len(f) > 0
    assert f.descriptors.shape == (len(f), want_dim) and f.descriptors.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(f.descriptors, axis=1), 1.0, atol=1e-4)
    assert np.all((f.keypoints >= 0) & (f.keypoints < [128, 96]))
    pts = np.array([[40.0, 30.0], [80.0, 60.0]], np.float32)
    assert ex.describe_at(img, pts).shape == (2, want_dim)


def test_seed004_presets_and_overrides():
    from dynlcd.features.surf import PRESETS

    assert get_extractor("surf-rtabmap").config == PRESETS["rtabmap"]
    assert get_extractor("surf-rtabmap").config.hessian_threshold == 500.0
    assert get_extractor("surf", hessian_threshold=50.0).config.hessian_threshold == 50.0
    g = get_extractor("grid", rows=3, cols=5)
    assert len(g.extract(np.zeros((60, 100), np.float32))) == 15
    with pytest.raises(ValueError, match="unknown SURF setting"):  # the one preset mechanism's error
        get_extractor("surf", no_such_field=1)


def test_seed004_import_is_lazy():
    code = ("import sys, dynlcd.features as F;"
            "a = 'dynlcd.features.surf' in sys.modules;"
            "F.get_extractor('grid');"
            "print(a, 'dynlcd.features.grid' in sys.modules, 'torch' in sys.modules, 'cv2' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True", "False", "False"]
