"""Particles without a 3D strain fit, trimmed from a lattice before a region is made of it.

A particle's strain is the least-squares fit eps_i = A_i^-1 sum_j (dx_ij (x) du_ij) over its rock
bonds, A_i = sum_j dx_ij (x) dx_ij (Eq 4's local strain); it exists where det A_i > 0, i.e. where
the bonds span 3D. On a lattice rotated about z a box's ragged corner, or the wedge between a
joint and a box face (whose bonds across the joint are cut), can hold a particle whose bonds all
lie in a plane: a sliver that is not really part of the solid. :func:`unfit_particles` finds
them, repeating until none is left (removing one can leave a neighbour with a planar star), by
the test :meth:`~dlsm_plugin.regions.particles.ParticleRegion._check_fits` applies
(:func:`has_fit` on :func:`~dlsm_plugin.lattice.kernels.fit_determinants` of the same rows in
the same order: the same floats), and :func:`drop_particles` removes them. A box-aligned
lattice has none: nothing changes there.

Removal only shrinks the others' bond stars, and det A_i never grows when a dyad leaves the PSD
sum A_i, so the particles kept are the largest set in which every one has a fit: any order of
removal gives the same set. Under MPI each rank builds a window of lattice planes; its two outer
planes lack their outer neighbours and are never trimmed there, the ranks exchange what they
trimmed and trim again until no rank finds more (:func:`trim_mask`): every particle is judged by
the rank that owns it, whose window holds its whole neighbourhood, so every rank keeps the
particles one rank keeps.
"""

from __future__ import annotations

import logging

import numpy as np

from dlsm_plugin.lattice.cubic import Lattice
from dlsm_plugin.ranks import SERIAL, Ranks

log = logging.getLogger(__name__)

#: a strain fit exists where |det A_i| > FIT_TOL d^6 (the lattice's own bond stars give det ~ d^6)
FIT_TOL = 1e-9


def has_fit(det: np.ndarray, d: float) -> np.ndarray:
    """(k,) bool: whether each determinant of A_i (m^6) makes a strain fit, |det| > FIT_TOL d^6."""
    return np.abs(det) > FIT_TOL * d**6


def _masters(lattice: Lattice) -> np.ndarray:
    """(n_particles,) the owned particle each particle is (itself, or a periodic ghost's master)."""
    return np.concatenate([np.arange(lattice.n_owned, dtype=np.int64), np.asarray(lattice.ghost_master, np.int64)])


def _entries(indptr: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the CSR entries of ``rows``, row by row in entry order; the position in ``rows`` of each)."""
    start, lens = indptr[rows], indptr[rows + 1] - indptr[rows]
    owner = np.repeat(np.arange(rows.size), lens)
    return np.arange(owner.size) - np.repeat(np.cumsum(lens) - lens - start, lens), owner


def _row_dets(lattice: Lattice, rows: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """(k,) det A_i of the owned ``rows`` over their CSR entries with ``usable`` (entry order kept):
    :func:`fit_determinants` on copies of the rows' and their neighbours' positions, the floats
    of the same call on the whole CSR."""
    from dlsm_plugin.lattice.kernels import fit_determinants

    entry, owner = _entries(np.asarray(lattice.indptr, np.int64), rows)
    ok = usable[entry]
    entry, owner = entry[ok], owner[ok]
    k = rows.size
    sub = np.zeros(k + 1, np.int64)
    np.cumsum(np.bincount(owner, minlength=k), out=sub[1:])
    nb = np.asarray(lattice.neighbours, np.int64)[entry]
    pos = np.concatenate([lattice.positions[rows], lattice.positions[nb]])
    return fit_determinants(np.ascontiguousarray(pos, np.float64), sub, k + np.arange(entry.size), k)


def unfit_particles(
    lattice: Lattice,
    rock: np.ndarray | None = None,
    protect: np.ndarray | None = None,
    removed: np.ndarray | None = None,
) -> np.ndarray:
    """(n_owned,) bool: the owned particles to trim, those whose bonds (``rock``: the CSR entries
    that are rock bonds, None: all) to the particles kept do not make a strain fit (:func:`has_fit`),
    repeated until every one kept has one. ``protect``: owned particles never trimmed (an MPI
    window's outer planes); ``removed``: owned particles trimmed already (included in the result).
    A ghost is kept with its master."""
    from dlsm_plugin.lattice.kernels import fit_determinants, row_counts

    n, d = int(lattice.n_owned), float(lattice.diameter)
    master = _masters(lattice)
    nb = np.asarray(lattice.neighbours, np.int64)
    indptr = np.asarray(lattice.indptr, np.int64)
    alive = np.ones(n, bool) if removed is None else ~np.asarray(removed, bool)
    judged = alive.copy() if protect is None else alive & ~np.asarray(protect, bool)
    usable = np.ones(nb.shape[0], bool) if rock is None else np.asarray(rock, bool).copy()
    if removed is not None and not alive.all():
        usable &= alive[master[nb]]
    # first every owned row over the whole CSR (its usable entries), as the region's check reads it
    X = np.ascontiguousarray(lattice.positions, np.float64)
    if usable.all():
        det = fit_determinants(X, indptr, nb, n)
    else:
        rows_ptr = np.zeros_like(indptr)
        np.cumsum(row_counts(indptr, usable), out=rows_ptr[1:])
        det = fit_determinants(X, rows_ptr, nb[usable], n)
    bad = np.flatnonzero(judged & ~has_fit(det, d))
    while bad.size:
        alive[bad] = False
        usable &= alive[master[nb]]
        # the particles bonded to a trimmed one (bonds are in both rows; a ghost's bond in its master's)
        rows = np.unique(master[nb[_entries(indptr, bad)[0]]])
        rows = rows[alive[rows] & judged[rows]]
        bad = rows[~has_fit(_row_dets(lattice, rows, usable), d)] if rows.size else rows
    return ~alive


def drop_particles(lattice: Lattice, drop: np.ndarray) -> tuple[Lattice, np.ndarray]:
    """(the lattice without the owned particles ``drop`` (n_owned,) bool and their ghosts, the old
    index of each particle kept). Order, CSR entry order, weights and volumes are the rest's; an
    MPI rank's own particles stay first (``n_core``); ids renumbered (index on one rank)."""
    n = int(lattice.n_owned)
    keep_owned = ~np.asarray(drop, bool)
    gm = np.asarray(lattice.ghost_master, np.int64)
    keep = np.concatenate([keep_owned, keep_owned[gm]])
    old = np.flatnonzero(keep)
    new_id = np.full(lattice.n_particles, -1, np.int64)
    new_id[old] = np.arange(old.size)
    rows = lattice.rows()
    nb = np.asarray(lattice.neighbours, np.int64)
    ok = keep[rows] & keep[nb]
    indptr = np.zeros(old.size + 1, np.int64)
    np.cumsum(np.bincount(new_id[rows[ok]], minlength=old.size), out=indptr[1:])
    n_new = int(np.count_nonzero(keep_owned))
    ghost_master = new_id[gm[keep[n:]]]
    out = Lattice(
        positions=lattice.positions[old],
        volume=lattice.volume[old],
        grid_index=lattice.grid_index[old],
        indptr=indptr,
        neighbours=new_id[nb[ok]],
        bond_weight=lattice.bond_weight[ok],
        diameter=lattice.diameter,
        rotation=lattice.rotation,
        global_id=np.concatenate([np.arange(n_new, dtype=np.int64), ghost_master]),
        n_owned=n_new,
        ghost_master=ghost_master,
        n_core=int(np.count_nonzero(keep_owned[: lattice.n_core])),
    )
    return out, old


def _window_edges(lattice: Lattice, window) -> np.ndarray | None:
    """(n_owned,) bool: the owned particles in an MPI window's two outer planes (their outer
    neighbours are not built), None without a window."""
    if window is None:
        return None
    axis, lo, hi = int(window[0]), int(window[1]), int(window[2])
    plane = np.asarray(lattice.grid_index[: lattice.n_owned, axis], np.int64)
    return (plane <= lo) | (plane >= hi - 1)


def _rows_in(ijk: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """(len(ijk),) bool: which rows of the integer array ``ijk`` are rows of ``keys``."""
    if keys.shape[0] == 0:
        return np.zeros(ijk.shape[0], bool)
    _, inverse = np.unique(np.concatenate([keys, ijk]), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    return np.isin(inverse[keys.shape[0] :], inverse[: keys.shape[0]])


def trim_mask(
    lattice: Lattice, rock: np.ndarray | None = None, ranks: Ranks = SERIAL, window=None
) -> tuple[np.ndarray, int]:
    """((n_owned,) bool: the owned particles to trim (:func:`unfit_particles`), how many the whole
    model trims). Under MPI (``window``: this rank's, ``SlabPartition.window``) the ranks trim,
    exchange the lattice indices of what they trimmed and trim again with those gone until no rank
    finds more (module docstring): the same particles on every rank, the count the model's."""
    if not ranks.distributed:
        drop = unfit_particles(lattice, rock)
        return drop, int(np.count_nonzero(drop))
    protect = _window_edges(lattice, window)
    ijk = np.asarray(lattice.grid_index[: lattice.n_owned], np.int64)
    removed = np.zeros(lattice.n_owned, bool)
    union = np.zeros((0, 3), np.int64)
    while True:
        drop = unfit_particles(lattice, rock, protect, removed)
        found = ranks.bcast(ranks.gather(ijk[drop & ~removed]))
        new = np.concatenate([union, *found])
        if new.shape[0] == union.shape[0]:
            return drop, int(union.shape[0])
        union = np.unique(new, axis=0)
        removed = drop | _rows_in(ijk, union)


def trim_lattice(
    lattice: Lattice, rock: np.ndarray | None = None, ranks: Ranks = SERIAL, window=None
) -> tuple[Lattice, np.ndarray | None, int]:
    """(lattice, old index of each particle kept or None, count): ``lattice`` without the particles
    that have no strain fit over their ``rock`` bonds (:func:`trim_mask`); itself and None where
    the model trims none (a box-aligned lattice: untouched). Logs the count (info)."""
    drop, count = trim_mask(lattice, rock, ranks, window)
    if count == 0:
        return lattice, None, 0
    if ranks.root:
        log.info("trimmed %d particles whose bonds do not span 3D (no strain fit: corner slivers)", count)
    if not drop.any():
        return lattice, None, count
    out, old = drop_particles(lattice, drop)
    return out, old, count


__all__ = ["FIT_TOL", "drop_particles", "has_fit", "trim_lattice", "trim_mask", "unfit_particles"]
