"""Shared fixtures. The human data is fetched once per test run and cached in the repo's data/."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def human_data_dir() -> Path:
    """A folder holding the bnash human-data cache: $BNASH_DATA_DIR or data/, fetched if absent."""
    from bnash.data.fetch import fetch_human_data
    from bnash.data.trials import cache_dir

    data_dir = Path(os.environ.get("BNASH_DATA_DIR", REPO_ROOT / "data"))
    if not (cache_dir(data_dir) / "manifest.json").is_file():
        fetch_human_data(data_dir)
    return data_dir
