"""Plots for ground truth and metrics."""

from __future__ import annotations

__all__: list[str] = []
