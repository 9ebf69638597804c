"""Fixed-partition SURF descriptors (dynlcd.features.grid) and the partition heuristic."""

from __future__ import annotations

import numpy as np
import pytest

from dynlcd.features.base import Extractor
from dynlcd.features.grid import GridConfig, GridSurf, grid_points, partition_search
from dynlcd.features.surf import Surf


def image(seed=0, h=120, w=160):
    return np.random.default_rng(seed).random((h, w)).astype(np.float32)


def test_grid_points_by_hand():
    xy, scale, cell = grid_points((120, 160), GridConfig(rows=4, cols=4))
    assert xy.shape == (16, 2) and scale.shape == (16,) and cell.tolist() == list(range(16))
    # cells of 30 x 40 px: centres at 19.5, 59.5, ... (pixel-centre convention)
    np.testing.assert_allclose(xy[:4, 0], [19.5, 59.5, 99.5, 139.5])
    np.testing.assert_allclose(xy[::4, 1], [14.5, 44.5, 74.5, 104.5])
    # the 20 s window spans the shorter side of the cell: s = 30 / 20
    np.testing.assert_allclose(scale, 1.5)


def test_several_descriptors_per_cell():
    xy, scale, cell = grid_points((120, 160), GridConfig(rows=2, cols=2, per_cell=2))
    assert len(xy) == 16
    assert np.bincount(cell).tolist() == [4, 4, 4, 4]
    # the four sub-centres of cell 0 lie inside it (60 x 80 px)
    sub = xy[cell == 0]
    assert (sub[:, 0] < 80).all() and (sub[:, 1] < 60).all()
    np.testing.assert_allclose(scale, 30 / 20)


def test_cell_size_mode():
    cfg = GridConfig(cell=(20, 20))
    assert cfg.counts((120, 160)) == (6, 8)
    assert cfg.label() == "20x20px"
    assert GridConfig(rows=20, cols=20).label() == "20x20"


def test_extract_is_upright_surf_at_the_cell_centres():
    img = image()
    g = GridSurf(rows=5, cols=5)
    assert isinstance(g, Extractor) and g.dim == 64
    f = g.extract(img)
    assert f.descriptors.shape == (25, 64) and f.dense["cell"].shape == (25,)
    xy, scale, _ = grid_points(img.shape, g.config)  # float64 (float32 centres round differently at .5 ties)
    np.testing.assert_allclose(f.keypoints, xy, atol=1e-4)
    ref = Surf(upright=True).describe_at(img, xy, scales=scale)
    np.testing.assert_allclose(f.descriptors, ref, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(f.descriptors, axis=1), 1.0, atol=1e-5)
    assert GridSurf(rows=5, cols=5, extended=True).extract(img).descriptors.shape == (25, 128)
    assert g.describe_at(img, f.keypoints[:3]).shape == (3, 64)


def test_flat_cells_have_zero_contrast():
    img = np.zeros((60, 80), np.float32)
    img[:, 40:] = np.random.default_rng(1).random((60, 40))
    f = GridSurf(rows=2, cols=2, coverage=0.8).extract(img)
    assert f.scores[0] == 0 and f.scores[2] == 0
    assert f.scores[1] > 0 and f.scores[3] > 0


def test_grid_larger_than_the_image_is_a_clear_error():
    with pytest.raises(ValueError, match="need at least"):
        GridSurf(rows=200, cols=4).extract(image())
    with pytest.raises(ValueError, match="larger than the image"):
        GridSurf(cell=(200, 10)).extract(image())
    with pytest.raises(ValueError, match="rows, cols"):
        GridConfig(rows=0, cols=4)
    with pytest.raises(ValueError, match="per_cell"):
        GridConfig(per_cell=0)
    with pytest.raises(ValueError, match="expected shape"):
        GridSurf().extract(np.zeros(5))


def test_partition_search_chooses_on_signal_only():
    # (tp, accepted, AP, recall @ 100 % P) on validation
    table = {4: (5, 9, 0.30, 0.1), 10: (4, 4, 0.45, 0.2), 20: (6, 8, 0.45, 0.3), 40: (1, 1, 0.90, 0.0)}
    cands = [GridConfig(rows=r, cols=r) for r in (4, 10, 20, 40, 500)]

    def evaluate(cfg):
        tp, n, ap, r = table[cfg.rows]
        return {"tp": tp, "n_accepted": n, "precision": tp / n, "average_precision": ap,
                "recall_at_full_precision": r}

    best, curve = partition_search(cands, evaluate, image_shape=(120, 160), min_true_loops=3)
    assert [c.config.rows for c in curve] == [4, 10, 20, 40]  # 500 rows do not fit
    # 40x40 has the best AP and precision but one true loop: not eligible
    assert [c.eligible for c in curve] == [True, True, True, False]
    assert best.rows == 20  # AP tie (10 vs 20) broken by recall at full precision
    assert curve[1].n_descriptors == 100 and curve[1].tp == 4
    best, _ = partition_search(cands, evaluate, image_shape=(120, 160), key="recall_at_full_precision")
    assert best.rows == 20
    # nothing eligible: no choice, rather than ranking noise
    best, curve = partition_search(cands[3:4], evaluate, image_shape=(120, 160))
    assert best is None and len(curve) == 1
    # the window is part of the setting
    wide = GridConfig(rows=10, cols=10, coverage=2.0)
    assert partition_search([wide], evaluate)[1][0].label == "10x10, window 2x"
    with pytest.raises(ValueError, match="no partition"):
        partition_search([GridConfig(rows=500, cols=500)], evaluate, image_shape=(120, 160))
    with pytest.raises(ValueError, match="key"):
        partition_search(cands, evaluate, key="f1")
    with pytest.raises(KeyError, match="tp"):
        partition_search(cands[:1], lambda c: {"average_precision": 1.0})


def test_partition_search_needs_the_image_shape_for_pixel_cells():
    with pytest.raises(ValueError, match="image_shape"):
        partition_search([GridConfig(cell=(10, 10))], lambda c: {"average_precision": 1.0, "tp": 3, "n_accepted": 3})
