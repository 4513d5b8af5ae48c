"""Where the tests find the real data of ../shared/data (override: $LOGOGEO_SHARED_DATA).

Tests that read it use :func:`needs` (a skip marker with a clear message) or :func:`require`
(skip from inside a test), so a user's fresh clone without the folder still passes.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA_ROOT = Path(os.environ.get("LOGOGEO_SHARED_DATA", ROOT.parent / "shared" / "data"))


def _reason(folder: Path) -> str:
    return f"shared data not found at {folder} (set LOGOGEO_SHARED_DATA to the shared/data folder)"


def needs(subfolder: str) -> pytest.MarkDecorator:
    """Skip marker for a test that reads ``DATA_ROOT / subfolder``."""
    folder = DATA_ROOT / subfolder
    return pytest.mark.skipif(not folder.is_dir(), reason=_reason(folder))


def require(subfolder: str) -> Path:
    """The data folder, or skip the calling test with a clear message."""
    folder = DATA_ROOT / subfolder
    if not folder.is_dir():
        pytest.skip(_reason(folder))
    return folder
