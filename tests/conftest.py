"""pytest setup for the whole suite: the Numba threading layer before any kernel loads, and shared
fixtures. The shared builders (column_scene, write_toml, stiffness_matrix, ...) are in tests/support.py,
imported as ``from tests.support import ...``: tests/ and each of its folders is a package, so test
files in different layers may share a basename."""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

import pytest  # noqa: E402

from dlsm_plugin.material import PAPER_ROCK  # noqa: E402


@pytest.fixture
def paper_rock():
    return PAPER_ROCK
