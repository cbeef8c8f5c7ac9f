"""Fixtures shared by the merge tests."""

from __future__ import annotations

import pytest

from safeopt.merge.data import load_merges
from safeopt.merge.world.tracks import build_tracks
from tests.support.paths import DATA_DIR


@pytest.fixture(scope="session")
def real():
    """The 280 real merges and their tracks, ``(merges, tracks)``, built once per test session (the
    tests that use them only read them)."""
    merges = load_merges(DATA_DIR)
    return merges, build_tracks(merges)
