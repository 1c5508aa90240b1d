"""pytest setup for the whole suite: the Numba threading layer before any kernel loads, and shared
fixtures. The shared builders (column_scene, write_toml, stiffness_matrix, ...) are in tests/support.py,
imported as ``from tests.support import ...``: tests/ and each of its folders is a package, so test
files in different layers may share a basename."""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")
# Subprocesses (mpiexec ranks, the dlsm CLI) import this checkout's dlsm_plugin and coupling, not
# whatever the venv's editable install points at (a git worktree shares the venv of another checkout).
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (_ROOT, os.environ.get("PYTHONPATH", "")) if p)

import pytest  # noqa: E402

from dlsm_plugin.material import PAPER_ROCK  # noqa: E402


@pytest.fixture
def paper_rock():
    return PAPER_ROCK
