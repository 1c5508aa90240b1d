"""A lattice in gmsh volumes: nodes without a 3D bond star dropped, and the density of cells that
straddle two volumes (or the boundary) averaged over what they overlap.

The domain is a :class:`dlsm_plugin.geometry.gmsh.GmshDomain` (``locate(points)`` -> volume index,
-1 outside).
"""

from __future__ import annotations

import itertools
import logging

import numpy as np

from dlsm_plugin.lattice.cubic import Lattice, fit_matrices

log = logging.getLogger(__name__)


def cell_density(
    domain,
    positions: np.ndarray,
    d: float,
    rotation: np.ndarray,
    rho_of_volume: np.ndarray,
    rho_particle: np.ndarray,
    subsamples: int = 4,
) -> np.ndarray:
    """Density of each particle's cell averaged over the volumes it overlaps (interface cells):
    rho_i = sum_k rho(x_k) / n over the ``subsamples``^3 sub-cell points x_k inside the volumes."""
    corners = np.array(list(itertools.product((-0.5, 0.5), repeat=3))) * d @ rotation.T
    ids = np.stack([domain.locate(positions + c) for c in corners], axis=1)
    mixed = np.flatnonzero(np.any(ids != ids[:, :1], axis=1) | np.any(ids < 0, axis=1))
    rho = rho_particle.astype(float).copy()
    if mixed.size == 0:
        return rho
    s = (np.arange(subsamples) + 0.5) / subsamples - 0.5
    sub = np.array(list(itertools.product(s, s, s))) * d @ rotation.T
    for start in range(0, mixed.size, 16384):
        idx = mixed[start : start + 16384]
        loc = domain.locate((positions[idx, None, :] + sub[None]).reshape(-1, 3)).reshape(len(idx), -1)
        inside = loc >= 0
        r = np.where(inside, rho_of_volume[np.maximum(loc, 0)], 0.0)
        cnt = inside.sum(axis=1)
        ok = cnt > 0
        rho[idx[ok]] = r[ok].sum(axis=1) / cnt[ok]
    return rho


def prune_lattice(lattice: Lattice) -> Lattice:
    """Drop particles whose bonds do not span 3D (no strain fit), e.g. a node in a sharp corner.

    Returns the lattice itself when nothing is dropped, else a new one (ids renumbered).
    """
    lat = lattice
    for _ in range(10):
        rows = lat.rows()
        det = np.linalg.det(fit_matrices(lat.positions, rows, lat.neighbours, lat.n_particles))
        bad = det <= 1e-9 * lat.diameter**6
        if not bad.any():
            return lat
        keep = np.flatnonzero(~bad)
        new_id = np.full(lat.n_particles, -1, np.int64)
        new_id[keep] = np.arange(keep.size)
        ok = ~bad[rows] & ~bad[lat.neighbours]
        r, c = new_id[rows[ok]], new_id[lat.neighbours[ok]]
        counts = np.bincount(r, minlength=keep.size)
        indptr = np.zeros(keep.size + 1, np.int64)
        np.cumsum(counts, out=indptr[1:])
        log.info("dropped %d particles without a 3D bond star", int(bad.sum()))
        lat = Lattice(
            positions=lat.positions[keep],
            volume=lat.volume[keep],
            grid_index=lat.grid_index[keep],
            indptr=indptr,
            neighbours=c,
            bond_weight=lat.bond_weight[ok],
            diameter=lat.diameter,
            rotation=lat.rotation,
            global_id=lat.global_id[keep],
            n_core=int(np.count_nonzero(keep < lat.n_core)),  # an MPI rank's own particles stay first
        )
    return lat


__all__ = ["cell_density", "prune_lattice"]
