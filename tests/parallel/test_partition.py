"""Slabs of lattice planes, one per MPI rank (no MPI needed; tests/parallel/test_mpi.py runs them)."""

from __future__ import annotations

import numpy as np
import pytest

from dlsm_plugin.errors import SceneError
from dlsm_plugin.parallel.partition import BUILD_MARGIN, slab_partition


def test_slabs_cut_the_longest_axis_no_period_crosses():
    p = slab_partition(np.array([0, 0, 0]), np.array([9, 29, 19]), [], 3)
    assert p.axis == 1 and p.bounds.tolist() == [0, 10, 20, 30]
    assert p.owner(np.array([0, 9, 10, 29])).tolist() == [0, 0, 1, 2]
    assert p.window(1) == (1, 10 - BUILD_MARGIN, 20 + BUILD_MARGIN, 10, 20)
    # a periodic side along y (its lattice period crosses axis 1): cut z instead
    q = slab_partition(np.array([0, 0, 0]), np.array([9, 29, 19]), [np.array([0, 30, 0])], 2)
    assert q.axis == 2
    # balanced by particles per plane: the dense first half gets fewer planes
    counts = np.r_[np.full(10, 3.0), np.full(10, 1.0)]
    b = slab_partition(np.array([0, 0, 0]), np.array([0, 19, 0]), [], 2, counts=counts).bounds
    assert b.tolist() == [0, 7, 20]


def test_slabs_refused_where_no_axis_may_be_cut():
    periods = [np.array([3, 1, 0]), np.array([0, 0, 4])]  # a rotated periodic column: x crosses i and j
    with pytest.raises(SceneError, match="boundaries"):
        slab_partition(np.array([0, 0, 0]), np.array([9, 9, 9]), periods, 2)
    with pytest.raises(SceneError, match="mpiexec -n"):
        slab_partition(np.array([0, 0, 0]), np.array([2, 2, 2]), [], 4)
