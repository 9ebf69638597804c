"""Plots for NetVLAD retrieval, verification and seed 001 tables."""

from __future__ import annotations

__all__: list[str] = []
