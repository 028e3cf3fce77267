"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"
BENCHMARKS = SHARED / "pomdp-benchmarks"


@pytest.fixture(scope="session")
def benchmarks_dir() -> Path:
    """``../shared/pomdp-benchmarks``; tests that use it skip when it is absent."""
    if not BENCHMARKS.is_dir():
        pytest.skip("../shared/pomdp-benchmarks is not available")
    return BENCHMARKS
