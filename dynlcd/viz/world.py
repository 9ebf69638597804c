"""Plots for the synthetic world (data_synth chapter)."""

from __future__ import annotations

__all__: list[str] = []
