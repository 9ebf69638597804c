"""Helpers shared by the plotting submodules."""

from __future__ import annotations


def axes(ax=None, figsize=(5, 4)):
    """``ax`` itself, or the axes of a new figure of ``figsize`` inches."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=figsize, constrained_layout=True)
    return ax
