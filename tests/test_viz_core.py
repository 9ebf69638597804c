import matplotlib

matplotlib.use("Agg")

import numpy as np
import pytest

from dynlcd import viz


def test_plot_loop_detections_draws_one_segment_per_closure():
    xy = np.c_[np.arange(10.0), np.zeros(10)]
    has_loop = np.zeros(10, bool)
    has_loop[[7, 8, 9]] = True
    ax = viz.plot_loop_detections(xy, np.array([8, 9]), np.array([1, 2]), np.array([True, False]), has_loop)
    colors = [line.get_color() for line in ax.lines[1:]]
    assert colors == ["tab:green", "tab:red"]
    labels = {t.get_text() for t in ax.get_legend().get_texts()}
    assert {"true loop accepted", "false positive", "missed loop", "start"} == labels


def test_plot_loop_detections_rejects_bad_shapes():
    with pytest.raises(ValueError, match="expected equal shapes"):
        viz.plot_loop_detections(np.zeros((5, 2)), np.array([1]), np.array([1, 2]), np.array([True]))
    with pytest.raises(ValueError, match=r"xy: expected shape \(N, 2\)"):
        viz.plot_loop_detections(np.zeros((5, 3)), np.array([1]), np.array([1]), np.array([True]))


def test_no_two_viz_areas_export_the_same_name():
    import importlib
    import pkgutil

    import dynlcd.viz as viz

    owner = {}
    for m in pkgutil.iter_modules(viz.__path__):
        if m.name.startswith("_"):
            continue
        mod = importlib.import_module(f"dynlcd.viz.{m.name}")
        for name in getattr(mod, "__all__", []):
            assert name not in owner, f"viz.{name} is defined in both {owner[name]} and {m.name}"
            owner[name] = m.name
    assert viz.plot_pr_curves.__module__ == "dynlcd.viz.evaluation"
