"""Run under ``mpiexec -n N``: a scene's probes on N ranks, and each rank's halo constants against
a one-rank build of the same scene (made on every rank: the test scenes are small).

    mpiexec -n 3 python tests/parallel/mpi_check.py SCENE.toml OUT.npz [DT]

Writes OUT.npz on rank 0: the probe histories (``<probe>/<quantity>``), ``t``, the summary as JSON
(``summary``) and ``mismatched``, the number of own and halo particles (over all ranks) whose
formulation choice, volumetric stiffness, held dofs, mass, dashpots or bond constants (of the rows a
rank keeps: its slab and HALO_LAYERS - 1 planes) differ from the one-rank build's.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace

import numpy as np

from dlsm_plugin.parallel.partition import HALO_LAYERS
from dlsm_plugin.ranks import SERIAL, world
from dlsm_plugin.scene.parse import load_scene
from dlsm_plugin.solver.build import build_particles, lattice_partition, scene_geometry
from dlsm_plugin.solver.simulation import Simulation


def mismatched(region, scene) -> int:
    """Own and halo particles of this rank whose constants are not the one-rank build's, plus the
    particles of its window (slab and build margin) that the one-rank build has not, and those the
    one-rank build has in the window's planes that the window has not (trimmed slivers, lattice.trim)."""
    ref = build_particles(scene, scene_geometry(scene), ranks=SERIAL)
    gi, gr = region.lattice.grid_index, ref.lattice.grid_index
    key = {tuple(g): k for k, g in enumerate(gr[: ref.n_owned].tolist())}
    axis, wlo, whi = lattice_partition(scene, scene_geometry(scene), region.ranks).window(region.ranks.rank)[:3]
    here = {tuple(g) for g in gi[: region.n_local].tolist()}
    there = {g for g in key if wlo <= g[axis] < whi}
    window_bad = len(here ^ there)
    h = region.halo
    plane = gi[: region.n_local, h.axis]
    own = plane[: region.n_owned]
    lo, hi = own.min(), own.max() + 1
    near = np.flatnonzero((plane >= lo - HALO_LAYERS) & (plane < hi + HALO_LAYERS))
    serial = np.array([key[tuple(g)] for g in gi[near].tolist()])
    bad = ~(region.paper_particle[near] == ref.paper_particle[serial])
    bad |= region.vol_stiffness[near] != ref.vol_stiffness[serial]
    bad |= region.mass3[near] != ref.mass3[serial]
    is_own = near < region.n_owned  # the halo's dofs are held here by design; its dashpots unused
    bad |= is_own & np.any(region.fixed.reshape(-1, 3)[near] != ref.fixed.reshape(-1, 3)[serial], axis=1)
    damp = np.abs(region.damping.reshape(-1, 3)[near] - ref.damping.reshape(-1, 3)[serial])
    bad |= is_own & np.any(damp > 1e-12 * np.abs(ref.damping).max(), axis=1)  # face area: a sum over ranks
    rows = (plane[near] >= lo - (HALO_LAYERS - 1)) & (plane[near] < hi + (HALO_LAYERS - 1))  # rows kept
    for m, (a, b) in enumerate(zip(near, serial)):
        if not rows[m]:
            continue
        ra, rb = slice(region.indptr[a], region.indptr[a + 1]), slice(ref.indptr[b], ref.indptr[b + 1])
        same = np.array_equal(gi[region.nbr[ra]], gr[ref.nbr[rb]])
        same = same and np.array_equal(region.kn[ra], ref.kn[rb]) and np.array_equal(region.ks[ra], ref.ks[rb])
        bad[m] |= not same
    return int(np.count_nonzero(bad)) + window_bad


def main(argv: list[str]) -> None:
    scene = load_scene(argv[0])
    if len(argv) > 2:
        scene = replace(scene, time=replace(scene.time, dt=float(argv[2])))
    ranks = world()
    sim = Simulation(scene)
    result = sim.run(progress=False)
    halo = ranks.distributed and hasattr(sim.region, "halo")  # a particle model (not a coupled one)
    bad = int(ranks.sum(mismatched(sim.region, scene))) if halo else 0
    if ranks.root:
        arrays = {f"{p}/{q}": v for p, d in result.probes.items() for q, v in d.items()}
        np.savez(argv[1], t=result.time, summary=json.dumps(result.summary, default=str), mismatched=bad, **arrays)


if __name__ == "__main__":
    main(sys.argv[1:])
