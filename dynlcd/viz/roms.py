"""Plots for ROMS and SeqSLAM (seed 002)."""

from __future__ import annotations

__all__: list[str] = []
