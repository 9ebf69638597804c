"""Shared fixtures: the project root and the real-data folder (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def project_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real data folder (``$DYNLCD_DATA_ROOT`` or a ``shared/data`` folder above, see ``dynlcd.data_root``); skip if absent."""
    import os

    from dynlcd.paths import DATA_ROOT_ENV

    env = os.environ.get(DATA_ROOT_ENV)
    p = Path(env) if env else ROOT.parent / "shared" / "data"
    if not p.is_dir():
        pytest.skip(f"real data not found at {p} (set ${DATA_ROOT_ENV})")
    return p
