"""The halo of a rank: its margin particles' displacements, filled from their owners every step.

The communication is dolfinx's: an ``IndexMap`` whose owned entries are the particles this rank
*exports* (those in another rank's halo) and whose ghosts are this rank's halo particles, and a
``dolfinx.la.Vector`` of block size 3 over it, whose ``scatter_forward`` (neighbourhood
all-to-all on the map's ghost pattern) carries the displacements. Packing the exported rows into
the vector and unpacking the ghost rows are two copies of the halo's size.

Set-up (:func:`distribute`): each rank asks the owner of every halo particle (by plane,
:class:`~dlsm_plugin.parallel.partition.SlabPartition`) for it by its lattice index; the owner
answers with the particle's position in its export list. That is one ``alltoall`` at build time.
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.parallel.partition import BUILD_MARGIN, HALO_LAYERS, SlabPartition
from dlsm_plugin.ranks import Ranks

#: MPI tag of the IndexMap's set-up messages
_TAG = 4242


def _keys(ijk: np.ndarray, lo: np.ndarray, ext: np.ndarray) -> np.ndarray:
    """One int64 per lattice index (i, j, k) inside the box lo .. lo + ext."""
    rel = np.asarray(ijk, np.int64) - lo
    return (rel[:, 0] * ext[1] + rel[:, 1]) * ext[2] + rel[:, 2]


class Halo:
    """``fill(u2)``: the rows ``ghosts`` of u2 (n, 3) from the ranks that own them."""

    axis: int = 0  # the lattice axis the slabs cut, and the planes exchanged and built (set by distribute)
    depth: int = HALO_LAYERS
    margin: int = BUILD_MARGIN

    def __init__(self, ranks: Ranks, export: np.ndarray, ghosts: np.ndarray, ghost_global, ghost_owner):
        import dolfinx_solver  # noqa: F401  (before dolfinx: its PETSc)
        import dolfinx.common
        import dolfinx.la

        self.export = np.ascontiguousarray(export, np.int64)
        self.ghosts = np.ascontiguousarray(ghosts, np.int64)
        self.index_map = dolfinx.common.IndexMap(
            ranks.comm,
            int(self.export.size),
            np.ascontiguousarray(ghost_global, np.int64),
            np.ascontiguousarray(ghost_owner, np.int32),
            _TAG,
        )
        self.vector = dolfinx.la.vector(self.index_map, 3, dtype=np.float64)
        a = self.vector.array
        self._own = a[: 3 * self.export.size].reshape(-1, 3)
        self._ghost = a[3 * self.export.size :].reshape(-1, 3)

    def fill(self, u2: np.ndarray) -> None:
        """Rows ``ghosts`` of u2 (n, 3) from their owners (a collective call: every rank calls it)."""
        np.take(u2, self.export, axis=0, out=self._own)
        self.vector.scatter_forward()
        u2[self.ghosts] = self._ghost


def distribute(region, partition: SlabPartition, ranks: Ranks) -> None:
    """Make ``region`` (built on this rank's window, ``lattice.n_core`` own particles first) the rank's
    part of the model: own particles [0, n_core) advance, the margin [n_core, n_local) is held and
    its planes within HALO_LAYERS of the slab filled from their owners (:class:`Halo`), the rest of
    the margin (built only for its constants) stays at rest."""
    lat = region.lattice
    n_core, n_local = int(lat.n_core), int(region.n_local)
    axis, rank = partition.axis, ranks.rank
    lo, hi = int(partition.bounds[rank]), int(partition.bounds[rank + 1])
    ijk = np.asarray(lat.grid_index[:n_local], np.int64)
    plane = ijk[:, axis]
    margin = np.arange(n_core, n_local)
    near = (plane[margin] >= lo - HALO_LAYERS) & (plane[margin] < hi + HALO_LAYERS)
    halo = margin[near]
    owner = partition.owner(plane[halo])
    # a common key space: the index box of all ranks' windows (the same on every rank)
    box_lo = ranks.min(ijk.min(axis=0) if n_local else np.full(3, 2**40, np.int64))
    box_hi = ranks.max(ijk.max(axis=0) if n_local else np.full(3, -(2**40), np.int64))
    ext = box_hi - box_lo + 1
    keys = _keys(ijk[halo], box_lo, ext)
    asks = [keys[owner == q] for q in range(ranks.size)]
    comm = ranks.comm
    asked = comm.alltoall(asks)  # what every rank asks of this one
    core_keys = _keys(ijk[:n_core], box_lo, ext)
    order = np.argsort(core_keys, kind="stable")
    found = []
    for q, want in enumerate(asked):
        pos = np.searchsorted(core_keys, want, sorter=order)
        pos = np.minimum(pos, max(n_core - 1, 0))
        local = order[pos] if n_core else np.zeros(0, np.int64)
        if want.size and not np.array_equal(core_keys[local], want):
            raise RuntimeError(f"rank {rank}: rank {q} asks for particles this rank does not own")
        found.append(local)
    export = np.unique(np.concatenate(found)) if found else np.zeros(0, np.int64)
    offset = comm.exscan(int(export.size)) or 0
    replies = comm.alltoall([offset + np.searchsorted(export, f) for f in found])
    ghost_global = np.zeros(halo.size, np.int64)
    for q in range(ranks.size):
        ghost_global[owner == q] = replies[q]
    # the critical step's per-particle bounds, made while the window is still whole (its margin
    # free, its rows complete): initial weights only (no sweeps), each computed from the particle's
    # own rows, so every rank splits a term shared with another rank's particle the same way and
    # the max over the ranks is a rigorous bound (regions.critical_step)
    from dlsm_plugin.regions.critical_step import particle_bounds

    region.window_bounds = particle_bounds(region, 0)[0][:n_core].copy()
    h = Halo(ranks, export, halo, ghost_global, owner)
    h.axis = axis
    region.attach_halo(h, ranks)
    # rows whose strain an owned force reads: the slab and HALO_LAYERS - 1 planes beyond it
    idle = np.zeros(region.n_particles, bool)
    idle[:n_local] = (plane < lo - (HALO_LAYERS - 1)) | (plane >= hi + (HALO_LAYERS - 1))
    region.drop_rows(idle)
    # global ids: the own particles numbered rank by rank (what outputs are ordered by)
    first = comm.exscan(n_core) or 0
    lat.global_id[:n_core] = first + np.arange(n_core)


__all__ = ["Halo", "distribute"]
