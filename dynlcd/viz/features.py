"""Plots for local features (ALIKE, built-in extractor, matches)."""

from __future__ import annotations

__all__: list[str] = []
