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


def test_plane_counts_are_the_lattice_nodes_per_plane_without_building_it():
    # a box rotated 30 deg (its planes hold from a few to ~2x the mean nodes): counted up to
    # max_samples grid nodes the counts equal the built lattice's per plane; sampled on every
    # s-th node along the other two axes (s = 2 here) each 8-plane slab's count stays within 3 %
    # of the built one plus 1 % of the largest slab (the ragged ends of a rotated box's planes,
    # sampled at half resolution: a few nodes per plane)
    from dlsm_plugin.geometry.box import Box
    from dlsm_plugin.lattice.cubic import cubic_lattice, index_range, plane_counts, rotation_z

    box, d = Box((0, 0, 0), (0.07, 0.07, 0.02)), 1e-3
    lat = cubic_lattice(box, d, rotation_deg=30.0)
    imin, _ = index_range(box, d, rotation_z(30.0), np.zeros(3))
    for axis in range(3):
        built = np.bincount(lat.grid_index[:, axis] - imin[axis])
        counts = plane_counts(box, d, 30.0, None, (False, False, False), axis)
        assert np.array_equal(counts[: built.size], built) and not counts[built.size :].any()
    sampled = plane_counts(box, d, 30.0, None, (False, False, False), 0, max_samples=50_000)
    built = np.bincount(lat.grid_index[:, 0] - imin[0], minlength=sampled.size)
    assert not np.array_equal(sampled, built)  # sampled, not counted
    assert sampled.sum() == pytest.approx(built.sum(), rel=0.01)
    slabs = np.arange(0, built.size, 8)
    slab = np.add.reduceat(built, slabs)
    assert np.allclose(np.add.reduceat(sampled, slabs), slab, rtol=0.03, atol=0.01 * slab.max())


def test_slabs_balanced_by_particles_on_a_rotated_lattice():
    # what the builder does (solver.build.lattice_partition): max / mean owned particles of 3
    # slabs of a 30 deg box is 1.04 by particles (a slab is whole planes of ~100 nodes), 1.30 by
    # planes
    import types

    from dlsm_plugin.lattice.cubic import index_range, rotation_z
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver.build import build_lattice, lattice_partition, scene_geometry
    from tests.support import VALID_SCENE

    scene = parse_scene(
        {
            "material": VALID_SCENE["material"],
            "lattice": {"diameter": 1e-3, "rotation_deg": 30.0},
            "domain": {"box": [[0, 0, 0], [0.04, 0.012, 0.01]]},
            "time": {"duration": 1e-6},
        }
    )
    geometry = scene_geometry(scene)
    lat = build_lattice(scene, geometry)
    part = lattice_partition(scene, geometry, types.SimpleNamespace(size=3))
    owned = np.bincount(part.owner(lat.grid_index[:, part.axis]), minlength=3)
    imin, imax = index_range(geometry, 1e-3, rotation_z(30.0), np.asarray(geometry.bounds[0], float))
    by_planes = slab_partition(imin, imax, [], 3)
    planes = np.bincount(by_planes.owner(lat.grid_index[:, by_planes.axis]), minlength=3)
    assert owned.max() / owned.mean() < 1.05 < planes.max() / planes.mean()
