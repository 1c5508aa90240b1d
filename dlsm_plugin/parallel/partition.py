"""Slabs of lattice planes, one per MPI rank, and the margin each rank builds around its slab.

The lattice is cut along one lattice axis (its index ``i``, ``j`` or ``k``) into contiguous ranges of
planes, one per rank. Only an axis that no periodic side's lattice period crosses may be cut (a
periodic image is then always on the rank of its master), and among those the longest. The slabs
hold about equal numbers of particles (the builder counts the lattice's nodes per plane first,
``lattice.cubic.plane_counts``): on a rotated lattice or in a gmsh volume the planes hold very
different numbers.

Two depths, in lattice planes (one bond reaches one plane along a lattice axis):

* :data:`HALO_LAYERS` = 3: the force on a particle needs u three bonds deep. f_i sums the bonds'
  shear stresses Q_j of its neighbours j (Eq 4's multi-body spring through the strain), Q_j the
  bond-mean strains (eps_j + eps_k) / 2 of j's bonds, eps_k the displacements of k's neighbours.
  Those three planes on each side of a slab are exchanged every step, so the force on every owned
  particle is the one-rank force. The margin's dofs are held (their u comes from the owners) and
  their forces unused; only the first HALO_LAYERS - 1 planes keep their bond rows (their strain is
  read), the rest of the margin is dropped from the force computation after the build.
* :data:`BUILD_MARGIN` = 7: the planes each rank builds beyond its slab. A particle's constants
  depend on the lattice around it: the hybrid formulation's paper flag on the particles two bonds
  deep and the star of its neighbours (two more planes), a bond's constants on both ends' flags (one
  more); so planes within HALO_LAYERS of the slab get the one-rank constants when the build reaches
  HALO_LAYERS + 4 planes out. tests/parallel/ check this against a one-rank build.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dlsm_plugin.errors import SceneError

#: planes of displacement exchanged on each side of a slab every step (module docstring)
HALO_LAYERS = 3
#: planes built beyond a slab so that its halo's constants are the one-rank ones
BUILD_MARGIN = HALO_LAYERS + 4


@dataclass(frozen=True)
class SlabPartition:
    """Rank r owns the lattice planes bounds[r] <= index[axis] < bounds[r + 1]."""

    axis: int
    bounds: np.ndarray  # (ranks + 1,) int64, increasing; bounds[0] <= first plane, bounds[-1] > last

    @property
    def size(self) -> int:
        return int(self.bounds.size - 1)

    def owner(self, planes: np.ndarray) -> np.ndarray:
        """(k,) int32 rank owning each plane index."""
        r = np.searchsorted(self.bounds, np.asarray(planes), side="right") - 1
        return np.clip(r, 0, self.size - 1).astype(np.int32)

    def window(self, rank: int) -> tuple[int, int, int, int, int]:
        """(axis, lo, hi, core_lo, core_hi) of rank ``rank``: what its lattice build takes
        (``lattice.cubic.cubic_lattice``'s ``window``)."""
        lo, hi = int(self.bounds[rank]), int(self.bounds[rank + 1])
        return (self.axis, lo - BUILD_MARGIN, hi + BUILD_MARGIN, lo, hi)


def cut_axis(imin: np.ndarray, imax: np.ndarray, periods: list[np.ndarray]) -> int:
    """The lattice axis the slabs cut: the longest that no periodic side's lattice period crosses."""
    extent = np.asarray(imax, np.int64) - np.asarray(imin, np.int64) + 1
    allowed = [a for a in range(3) if all(int(p[a]) == 0 for p in periods)]
    if not allowed:
        raise SceneError(
            "boundaries",
            "periodic",
            "every lattice axis is crossed by a periodic side's lattice period; such a model runs on one "
            "MPI rank (a rotated periodic column is small: drop mpiexec)",
        )
    return max(allowed, key=lambda a: (int(extent[a]), -a))


def slab_partition(
    imin: np.ndarray, imax: np.ndarray, periods: list[np.ndarray], ranks: int, counts=None
) -> SlabPartition:
    """Cut the lattice planes imin[a]..imax[a] of axis a = :func:`cut_axis` into ``ranks`` slabs.

    ``periods``: the integer lattice vectors of the periodic sides (an axis one of them crosses is
    not cut). ``counts``: (imax[a] - imin[a] + 1,) particles per plane of that axis, to balance
    the slabs by particles: cut r is where the planes before it hold the nearest to r / ranks of
    them (the lower cut on a tie), at least one plane per rank; without counts, by planes.
    """
    axis = cut_axis(imin, imax, periods)
    n_planes = int(imax[axis]) - int(imin[axis]) + 1
    if n_planes < ranks:
        raise SceneError(
            "mpiexec -n",
            ranks,
            f"more ranks than the {n_planes} lattice planes along the cut axis; use at most {n_planes}",
        )
    if counts is None:
        cuts = np.round(np.linspace(0, n_planes, ranks + 1)).astype(np.int64)
    else:
        before = np.concatenate([[0.0], np.cumsum(np.asarray(counts, float))])  # before[k]: planes < k
        target = before[-1] * np.arange(1, ranks) / ranks
        k = np.clip(np.searchsorted(before, target), 1, n_planes)
        k = np.where(target - before[k - 1] <= before[k] - target, k - 1, k)
        cuts = np.concatenate([[0], k, [n_planes]]).astype(np.int64)
        for r in range(1, ranks):  # at least one plane per rank
            cuts[r] = min(max(cuts[r], cuts[r - 1] + 1), n_planes - (ranks - r))
    return SlabPartition(axis, int(imin[axis]) + cuts)


__all__ = ["BUILD_MARGIN", "HALO_LAYERS", "SlabPartition", "cut_axis", "slab_partition"]
