"""Plots for dynamic-object suppression (seed 001 Eq. 1-10, BEV)."""

from __future__ import annotations

__all__: list[str] = []
