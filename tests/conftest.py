"""Shared fixtures: the reference data folder and a runner that keeps output in tmp."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


@pytest.fixture
def validation_dir() -> Path:
    """shared/validation beside the checkout (external reference data, not in the repo)."""
    path = SHARED / "validation"
    if not path.is_dir():
        pytest.skip("shared/validation is not beside this checkout")
    return path
