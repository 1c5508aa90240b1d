"""Trimming of particles without a 3D strain fit (dlsm_plugin/lattice/trim.py): the slivers a joint
leaves in an acute wedge at a box face on a rotated lattice are trimmed, and only they; the model
then builds and runs; box-aligned scenes trim nothing (their lattice is the same object)."""

from __future__ import annotations

import numpy as np
import pytest

from dlsm_plugin.geometry.box import Box
from dlsm_plugin.joints.cut import cut_bonds
from dlsm_plugin.lattice.cubic import cubic_lattice
from dlsm_plugin.lattice.trim import trim_lattice, unfit_particles
from dlsm_plugin.regions.particles import ParticleRegion
from dlsm_plugin.scene.parse import load_scene
from dlsm_plugin.solver.build import build_lattice, build_region, scene_geometry
from dlsm_plugin.solver.simulation import Simulation
from tests.support import ROOT, TESTS

#: 20 x 24 d slab, 30 deg lattice, periodic along z, two joints making acute wedges with ymin
SLIVER = TESTS / "parallel" / "rotated_sliver.toml"


def _raw(scene):
    """The lattice of ``scene`` as generated, and its rock mask (before any trimming)."""
    geometry = scene_geometry(scene)
    lattice = build_lattice(scene, geometry)
    rock, pairs = cut_bonds(lattice, scene.joints, scene.material, getattr(geometry, "box", geometry))
    return lattice, rock, pairs


def _planar_by_rank(lattice, rock) -> set[tuple[int, int, int]]:
    """The particles to trim, found independently of the determinants: remove, one at a time until
    none is left, a particle whose rock-bond vectors to the particles still there have rank < 3."""
    n = lattice.n_owned
    master = np.concatenate([np.arange(n), lattice.ghost_master])
    alive = np.ones(n, bool)
    rock = np.ones(lattice.neighbours.shape[0], bool) if rock is None else rock
    changed = True
    while changed:
        changed = False
        for i in np.flatnonzero(alive):
            e = np.arange(lattice.indptr[i], lattice.indptr[i + 1])
            j = np.asarray(lattice.neighbours, np.int64)[e]
            e = e[rock[e] & alive[master[j]]]
            dx = lattice.positions[lattice.neighbours[e]] - lattice.positions[i]
            if np.linalg.matrix_rank(dx, tol=1e-6 * lattice.diameter) < 3:
                alive[i], changed = False, True
    return {tuple(g) for g in lattice.grid_index[:n][~alive].tolist()}


def test_rotated_slab_with_joint_wedges_trims_its_slivers_and_runs():
    scene = load_scene(SLIVER)
    raw, rock, pairs = _raw(scene)
    mat = np.zeros(raw.n_particles, np.int32)
    with pytest.raises(ValueError, match="too few bonds for a strain fit"):  # what the build refused
        ParticleRegion(raw, mat, [scene.material], pairs=pairs, rock_mask=rock, defer_formulation=True)
    expected = _planar_by_rank(raw, rock)
    assert len(expected) == 2  # one in each joint's wedge at ymin

    region = build_region(scene)
    lat = region.lattice
    kept = {tuple(g) for g in lat.grid_index[: lat.n_owned].tolist()}
    gone = {tuple(g) for g in raw.grid_index[: raw.n_owned].tolist()} - kept
    assert gone == expected and region.trimmed_particles == 2
    assert lat.n_owned == raw.n_owned - 2
    # the rest as generated: same nodes at the same positions (bit for bit), volumes and order
    at = {tuple(g): k for k, g in enumerate(raw.grid_index[: raw.n_owned].tolist())}
    old = np.array([at[tuple(g)] for g in lat.grid_index[: lat.n_owned].tolist()])
    assert np.all(np.diff(old) > 0)
    assert np.array_equal(lat.positions[: lat.n_owned], raw.positions[old])
    assert np.array_equal(lat.volume[: lat.n_owned], raw.volume[old])
    # periodic images (z period of one plane): each ghost is its master's image, none of a trimmed one
    ghosts = lat.grid_index[lat.n_owned :]
    assert np.array_equal(ghosts[:, :2], lat.grid_index[lat.ghost_master, :2])
    assert lat.n_particles - lat.n_owned == (raw.n_particles - raw.n_owned) - 2 * len(gone)
    assert not {tuple(g) for g in ghosts[:, :2].tolist()} & {g[:2] for g in gone}
    # the joints' pair bonds are the re-cut lattice's: between kept particles only
    assert region.pairs.i.max() < lat.n_particles and region.pairs.j.max() < lat.n_particles

    r = Simulation(scene).run(progress=False)
    assert r.summary["completed"] and r.summary["trimmed_particles"] == 2
    assert r.summary["n_particles"] == raw.n_owned - 2
    for probe in r.probes.values():
        v = probe["velocity"]
        assert np.all(np.isfinite(v))
        # a unit-amplitude velocity pulse: at most doubled where it meets a face, never more
        # (an unstable step grows without bound)
        assert np.abs(v).max() < 2.0


def test_a_chain_of_slivers_goes_and_protected_particles_stay():
    """Corner C's rock bonds span a plane; its neighbour P spans 3D only through C: both go (C
    first); a protected P stays (an MPI window's outer plane), C still goes."""
    d = 1e-3
    lat = cubic_lattice(Box((0, 0, 0), (3 * d, 3 * d, 3 * d)), d)
    idx = {tuple(g): k for k, g in enumerate(lat.grid_index.tolist())}
    C, P = idx[(0, 0, 0)], idx[(0, 0, 1)]
    keep_bonds = {C: {P, idx[(1, 0, 1)]}, P: {C, idx[(1, 0, 1)], idx[(0, 1, 1)]}}
    rows, nb = lat.rows(), np.asarray(lat.neighbours, np.int64)
    rock = np.ones(nb.size, bool)
    for a, allowed in keep_bonds.items():
        rock &= ~((rows == a) & ~np.isin(nb, list(allowed)))
        rock &= ~((nb == a) & ~np.isin(rows, list(allowed)))
    assert _planar_by_rank(lat, rock) == {(0, 0, 0), (0, 0, 1)}
    drop = unfit_particles(lat, rock)
    assert set(np.flatnonzero(drop)) == {C, P}
    protect = np.zeros(lat.n_owned, bool)
    protect[P] = True
    assert set(np.flatnonzero(unfit_particles(lat, rock, protect=protect))) == {C}


@pytest.mark.parametrize(
    "path",
    [
        ROOT / "examples" / "single_joint.toml",
        ROOT / "examples" / "joint_set.toml",
        ROOT / "examples" / "rotated_lattice.toml",
        TESTS / "parallel" / "jointed_block.toml",
        TESTS / "parallel" / "rotated_block.toml",
    ],
    ids=lambda p: p.stem,
)
def test_scenes_without_slivers_keep_their_lattice(path):
    """Aligned boxes (and these rotated ones) have no particle without a fit: trim_lattice hands
    back the generated lattice itself, so the build is the one before trimming existed."""
    scene = load_scene(path)
    raw, rock, _ = _raw(scene)
    lattice, old, count = trim_lattice(raw, rock)
    assert lattice is raw and old is None and count == 0
