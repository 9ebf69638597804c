"""Plots for SURF, fixed partitions and the RTAB-Map-style detector (seed 004)."""

from __future__ import annotations

__all__: list[str] = []
