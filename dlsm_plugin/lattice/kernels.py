"""Compiled loops of the set-up (lattice, fits, bond checks): Numba, ``cache=True``, no fastmath.

Each loop does the floating-point operations of the NumPy expression it replaces, in the same
order (sums over a particle's entries in CSR order, as ``np.bincount`` adds them), so the built
arrays are bit-identical; it only avoids the (nnz, 3) temporaries and their page faults. The
loops over rows (particles) run over chunks on the kernel threads (:mod:`dlsm_plugin.workers`):
a row's result never depends on the chunk. Imported by the functions that use it (reading a
scene loads no Numba).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dlsm_plugin import workers

_OPT = dict(cache=True, nogil=True)
_INLINE = dict(cache=True, inline="always")


@njit(**_OPT)
def neighbour_table(lookup, rel, offsets):  # pragma: no cover - compiled
    """(n, k) particle index at ``rel[i] + offsets[k]`` in the dense ``lookup`` grid (-1: none)."""
    n, k = rel.shape[0], offsets.shape[0]
    e0, e1, e2 = lookup.shape
    out = np.full((n, k), -1, np.int64)
    for i in range(n):
        for s in range(k):
            a = rel[i, 0] + offsets[s, 0]
            b = rel[i, 1] + offsets[s, 1]
            c = rel[i, 2] + offsets[s, 2]
            if 0 <= a < e0 and 0 <= b < e1 and 0 <= c < e2:
                out[i, s] = lookup[a, b, c]
    return out


@njit(**_INLINE)
def _grid_neighbour(lookup, rel, offsets, i, s):  # pragma: no cover - compiled
    """The particle at rel[i] + offsets[s] in the dense ``lookup`` grid (-1: none)."""
    a = rel[i, 0] + offsets[s, 0]
    b = rel[i, 1] + offsets[s, 1]
    c = rel[i, 2] + offsets[s, 2]
    if 0 <= a < lookup.shape[0] and 0 <= b < lookup.shape[1] and 0 <= c < lookup.shape[2]:
        return lookup[a, b, c]
    return -1


@njit(**_OPT)
def _neighbour_counts(lookup, rel, offsets, counts, lo, hi):  # pragma: no cover - compiled
    for i in range(lo, hi):
        c = 0
        for s in range(offsets.shape[0]):
            c += _grid_neighbour(lookup, rel, offsets, i, s) >= 0
        counts[i] = c


@njit(**_OPT)
def _neighbour_rows(lookup, rel, offsets, indptr, out, lo, hi):  # pragma: no cover - compiled
    for i in range(lo, hi):
        e = indptr[i]
        for s in range(offsets.shape[0]):
            j = _grid_neighbour(lookup, rel, offsets, i, s)
            if j >= 0:
                out[e] = j
                e += 1


def csr_neighbours(lookup, rel, offsets) -> tuple[np.ndarray, np.ndarray]:
    """(indptr, neighbours) of the particles at ``rel + offsets[k]`` in the dense ``lookup`` grid,
    each row in offset order: :func:`neighbour_table`'s entries >= 0 row by row, without the
    (n, k) table (counts, then rows; threads)."""
    n = rel.shape[0]
    counts = np.zeros(n, np.int64)
    workers.run_items(_neighbour_counts, n, lookup, rel, offsets, counts)
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    out = np.empty(int(indptr[n]), np.int64)
    workers.run_items(_neighbour_rows, n, lookup, rel, offsets, indptr, out)
    return indptr, out


@njit(**_OPT)
def _index_bounds(ijk):  # pragma: no cover - compiled
    lo = ijk[0].copy()
    hi = ijk[0].copy()
    for i in range(1, ijk.shape[0]):
        for a in range(ijk.shape[1]):
            v = ijk[i, a]
            if v < lo[a]:
                lo[a] = v
            elif v > hi[a]:
                hi[a] = v
    return lo, hi


def index_bounds(ijk) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) over the rows of an (n, k) integer array, n > 0 (``ijk.min(axis=0)``,
    ``ijk.max(axis=0)`` in one pass)."""
    return _index_bounds(np.ascontiguousarray(ijk))


@njit(**_OPT)
def _morton_keys(ijk, base, out, lo, hi):  # pragma: no cover - compiled
    one = np.uint64(1)
    for i in range(lo, hi):
        key = np.uint64(0)
        for a in range(3):
            v = np.uint64(ijk[i, a] - base[a])
            for bit in range(21):
                key |= ((v >> np.uint64(bit)) & one) << np.uint64(3 * bit + a)
        out[i] = key


def morton_key_loop(ijk, base) -> np.ndarray:
    """(n,) uint64 Z-order keys of ``ijk - base`` (21 bits per axis; bit b of axis a at 3 b + a)."""
    out = np.zeros(ijk.shape[0], np.uint64)
    workers.run_items(_morton_keys, ijk.shape[0], ijk, base, out)
    return out


@njit(**_OPT)
def fit_sums(positions, rows, neighbours, n):  # pragma: no cover - compiled
    """(n, 3, 3) A_i = sum_j dx_ij (x) dx_ij over the listed entries, in entry order."""
    return fit_sums_at(positions, rows, rows, neighbours, n)


@njit(**_OPT)
def fit_sums_at(positions, rows, slots, neighbours, n):  # pragma: no cover - compiled
    """(n, 3, 3) :func:`fit_sums` with entry e (of particle ``rows[e]``) summed into A[slots[e]]."""
    A = np.zeros((n, 3, 3))
    for e in range(rows.shape[0]):
        _add_dyad(A, slots[e], positions, rows[e], neighbours[e])
    _symmetrize(A)
    return A


@njit(**_INLINE)
def _add_dyad(A, r, positions, i, j):  # pragma: no cover - compiled
    """A[r] += dx (x) dx (upper triangle), dx = x_j - x_i."""
    d0 = positions[j, 0] - positions[i, 0]
    d1 = positions[j, 1] - positions[i, 1]
    d2 = positions[j, 2] - positions[i, 2]
    A[r, 0, 0] += d0 * d0
    A[r, 0, 1] += d0 * d1
    A[r, 0, 2] += d0 * d2
    A[r, 1, 1] += d1 * d1
    A[r, 1, 2] += d1 * d2
    A[r, 2, 2] += d2 * d2


@njit(**_INLINE)
def _symmetrize(A):  # pragma: no cover - compiled
    for i in range(A.shape[0]):
        A[i, 1, 0] = A[i, 0, 1]
        A[i, 2, 0] = A[i, 0, 2]
        A[i, 2, 1] = A[i, 1, 2]


@njit(**_OPT)
def _half_square_row_sums(positions, indptr, neighbours, out, lo, hi):  # pragma: no cover - compiled
    for i in range(lo, hi):
        s = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            j = neighbours[e]
            d0 = positions[j, 0] - positions[i, 0]
            d1 = positions[j, 1] - positions[i, 1]
            d2 = positions[j, 2] - positions[i, 2]
            s += 0.5 * ((d0 * d0 + d2 * d2) + d1 * d1)
        out[i] = s


def half_square_row_sums(positions, indptr, neighbours) -> np.ndarray:
    """(n,) sum over each CSR row of l^2 / 2, l = |x_j - x_i|, added in entry order from 0: the
    floats of ``row_sums(indptr, 0.5 * np.einsum("ij,ij->i", bv, bv))`` (einsum adds the three
    squares of a row as (x^2 + z^2) + y^2), without the (nnz, 3) bond vectors (threads)."""
    out = np.zeros(indptr.shape[0] - 1)
    workers.run_items(_half_square_row_sums, out.shape[0], positions, indptr, neighbours, out)
    return out


@njit(**_OPT)
def _longest_row_bonds(positions, indptr, neighbours, out, lo, hi):  # pragma: no cover - compiled
    for i in range(lo, hi):
        m = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            j = neighbours[e]
            d0 = positions[j, 0] - positions[i, 0]
            d1 = positions[j, 1] - positions[i, 1]
            d2 = positions[j, 2] - positions[i, 2]
            m = max(m, d0 * d0 + d1 * d1 + d2 * d2)
        out[i] = m


def longest_bond(positions, indptr, neighbours) -> float:
    """The longest bond |x_j - x_i| of a CSR lattice (0 without bonds), row by row (threads)."""
    out = np.zeros(indptr.shape[0] - 1)
    workers.run_items(_longest_row_bonds, out.shape[0], positions, indptr, neighbours, out)
    return float(np.sqrt(out.max())) if out.size else 0.0


@njit(**_OPT)
def _fit_determinants(positions, indptr, neighbours, out, lo, hi):  # pragma: no cover - compiled
    A = np.zeros((1, 3, 3))
    for i in range(lo, hi):
        A[:] = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            _add_dyad(A, 0, positions, i, neighbours[e])
        a = A[0]
        out[i] = (
            a[0, 0] * (a[1, 1] * a[2, 2] - a[1, 2] * a[1, 2])
            - a[0, 1] * (a[0, 1] * a[2, 2] - a[1, 2] * a[0, 2])
            + a[0, 2] * (a[0, 1] * a[1, 2] - a[1, 1] * a[0, 2])
        )


def fit_determinants(positions, indptr, neighbours, n: int) -> np.ndarray:
    """(n,) det A_i of the fit matrices of the CSR rows [0, n) (:func:`fit_sums`' sums, the
    determinant by cofactors; threads)."""
    out = np.zeros(n)
    workers.run_items(_fit_determinants, n, positions, indptr, neighbours, out)
    return out


@njit(**_OPT)
def _kept_int32(indptr, kept_ptr, values, mask, out, lo, hi):  # pragma: no cover - compiled
    for i in range(lo, hi):
        k = kept_ptr[i]
        for e in range(indptr[i], indptr[i + 1]):
            if mask[e]:
                out[k] = values[e]
                k += 1


def kept_int32(indptr, kept_ptr, values, mask) -> np.ndarray:
    """values[mask] as int32, row by row of the CSR ``indptr`` (``kept_ptr``: the row pointers of
    the kept entries; the caller checks that the values fit; threads)."""
    out = np.empty(int(kept_ptr[-1]), np.int32)
    workers.run_items(_kept_int32, indptr.shape[0] - 1, indptr, kept_ptr, values, mask, out)
    return out


@njit(**_OPT)
def partial_entries(indptr, neighbours, frac):  # pragma: no cover - compiled
    """(entries, their rows) of the CSR entries with an end whose cell fraction is below 1, in order."""
    k = 0
    for i in range(indptr.shape[0] - 1):
        for e in range(indptr[i], indptr[i + 1]):
            k += frac[i] < 1.0 or frac[neighbours[e]] < 1.0
    idx = np.empty(k, np.int64)
    row = np.empty(k, np.int64)
    k = 0
    for i in range(indptr.shape[0] - 1):
        for e in range(indptr[i], indptr[i + 1]):
            if frac[i] < 1.0 or frac[neighbours[e]] < 1.0:
                idx[k] = e
                row[k] = i
                k += 1
    return idx, row


@njit(**_OPT)
def sign_change_entries(indptr, neighbours, s):  # pragma: no cover - compiled
    """(entries, their rows) of the CSR entries whose ends lie on opposite sides of a plane,
    ``(s[i] >= 0) != (s[j] >= 0)`` for the signed distances ``s``, in order (no (nnz,) array)."""
    k = 0
    for i in range(indptr.shape[0] - 1):
        si = s[i] >= 0
        for e in range(indptr[i], indptr[i + 1]):
            k += si != (s[neighbours[e]] >= 0)
    idx = np.empty(k, np.int64)
    row = np.empty(k, np.int64)
    k = 0
    for i in range(indptr.shape[0] - 1):
        si = s[i] >= 0
        for e in range(indptr[i], indptr[i + 1]):
            if si != (s[neighbours[e]] >= 0):
                idx[k] = e
                row[k] = i
                k += 1
    return idx, row


@njit(**_OPT)
def row_counts(indptr, mask):  # pragma: no cover - compiled
    """(n,) number of entries with ``mask`` in each CSR row."""
    out = np.zeros(indptr.shape[0] - 1, np.int64)
    for i in range(out.shape[0]):
        for e in range(indptr[i], indptr[i + 1]):
            out[i] += mask[e]
    return out


@njit(**_OPT)
def row_sums(indptr, values):  # pragma: no cover - compiled
    """(n,) sum of each CSR row's ``values``, added in entry order from 0 (as ``np.bincount``)."""
    out = np.zeros(indptr.shape[0] - 1)
    for i in range(out.shape[0]):
        for e in range(indptr[i], indptr[i + 1]):
            out[i] += values[e]
    return out


@njit(**_OPT)
def csr_bond_vectors(positions, indptr, neighbours):  # pragma: no cover - compiled
    """(nnz, 3) x_j - x_i of every CSR entry (row i, column j)."""
    out = np.empty((neighbours.shape[0], 3))
    for i in range(indptr.shape[0] - 1):
        for e in range(indptr[i], indptr[i + 1]):
            j = neighbours[e]
            for a in range(3):
                out[e, a] = positions[j, a] - positions[i, a]
    return out


@njit(**_INLINE)
def _deviation(positions, grid_index, rotation, d, i, j):  # pragma: no cover - compiled
    """max over components of |(x_j - x_i) - (g_j - g_i) d R^T|: how far the bond i-j is from
    its exact lattice vector."""
    o0 = (grid_index[j, 0] - grid_index[i, 0]) * d
    o1 = (grid_index[j, 1] - grid_index[i, 1]) * d
    o2 = (grid_index[j, 2] - grid_index[i, 2]) * d
    m = 0.0
    for a in range(3):
        x = o0 * rotation[a, 0] + o1 * rotation[a, 1] + o2 * rotation[a, 2]
        v = abs((positions[j, a] - positions[i, a]) - x)
        if v > m:
            m = v
    return m


@njit(**_OPT)
def _exact_bond_counts(
    positions, grid_index, indptr, neighbours, keep, weight, rotation, d, tol, rows, out, lo, hi
):  # pragma: no cover - compiled
    for r in range(lo, hi):
        i = rows[r]
        for e in range(indptr[i], indptr[i + 1]):
            if keep[e]:
                dev = _deviation(positions, grid_index, rotation, d, i, neighbours[e])
                if dev <= tol:
                    out[r, 0] += weight[e] == 1.0
                elif dev > tol:
                    out[r, 1] += 1


def exact_bond_counts(positions, grid_index, indptr, neighbours, keep, weight, rotation, d, tol, rows) -> np.ndarray:
    """(k, 2) per row ``rows[k]``: its entries with ``keep``, full ``weight`` (1) and a
    :func:`_deviation` of at most ``tol``; and its entries with ``keep`` and a deviation above
    ``tol`` (without an (nnz,) array of deviations; threads)."""
    out = np.zeros((rows.shape[0], 2), np.int64)
    workers.run_items(
        _exact_bond_counts,
        rows.shape[0],
        positions,
        grid_index,
        indptr,
        neighbours,
        keep,
        weight,
        rotation,
        d,
        tol,
        rows,
        out,
    )
    return out


@njit(**_OPT)
def _offset_codes(grid_index, indptr, neighbours, out, lo, hi):  # pragma: no cover - compiled
    for i in range(lo, hi):
        for e in range(indptr[i], indptr[i + 1]):
            j = neighbours[e]
            out[e] = (
                (grid_index[j, 0] - grid_index[i, 0] + 1)
                + 3 * (grid_index[j, 1] - grid_index[i, 1] + 1)
                + 9 * (grid_index[j, 2] - grid_index[i, 2] + 1)
            )


def offset_codes(grid_index, indptr, neighbours) -> np.ndarray:
    """(nnz,) int8 lattice offset code sum_a (g_j - g_i + 1)_a 3^a of every CSR entry (0..26 for
    a 6+12 bond; the caller's entries are lattice bonds, |g_j - g_i| <= 1 per axis; threads)."""
    out = np.empty(neighbours.shape[0], np.int8)
    workers.run_items(_offset_codes, indptr.shape[0] - 1, grid_index, indptr, neighbours, out)
    return out


@njit(**_INLINE)
def _box_fraction(c0, c1, c2, lo, hi, fixed, value, corners, sub, tol, p):  # pragma: no cover - compiled
    """Fraction of the cell centred at (c0, c1, c2) in the box [lo, hi]: 1 if its ``corners`` are
    all inside (no tolerance), else the share of its ``sub`` points inside within ``tol``; axes
    with ``fixed`` take ``value`` (``p``: a (3,) work array)."""
    inside = True
    for c in range(corners.shape[0]):
        p[0] = value[0] if fixed[0] else c0 + corners[c, 0]
        p[1] = value[1] if fixed[1] else c1 + corners[c, 1]
        p[2] = value[2] if fixed[2] else c2 + corners[c, 2]
        for a in range(3):
            if not (p[a] >= lo[a] - 0.0 and p[a] <= hi[a] + 0.0):
                inside = False
    if inside:
        return 1.0
    hits = 0
    for c in range(sub.shape[0]):
        ok = True
        p[0] = value[0] if fixed[0] else c0 + sub[c, 0]
        p[1] = value[1] if fixed[1] else c1 + sub[c, 1]
        p[2] = value[2] if fixed[2] else c2 + sub[c, 2]
        for a in range(3):
            if not (p[a] >= lo[a] - tol and p[a] <= hi[a] + tol):
                ok = False
        if ok:
            hits += 1
    return hits / sub.shape[0]


@njit(**_OPT)
def _box_cell_fraction(centres, lo, hi, fixed, value, corners, sub, tol, out, first, last):  # pragma: no cover
    p = np.empty(3)
    for i in range(first, last):
        out[i] = _box_fraction(centres[i, 0], centres[i, 1], centres[i, 2], lo, hi, fixed, value, corners, sub, tol, p)


@njit(**_OPT)
def _box_bond_weights(
    indptr, nb, frac, pos, lo, hi, fixed, value, corners, sub, tol, out, first, last
):  # pragma: no cover
    p = np.empty(3)
    for i in range(first, last):
        for e in range(indptr[i], indptr[i + 1]):
            j = nb[e]
            if frac[i] < 1.0 or frac[j] < 1.0:
                c0, c1, c2 = 0.5 * (pos[i, 0] + pos[j, 0]), 0.5 * (pos[i, 1] + pos[j, 1]), 0.5 * (pos[i, 2] + pos[j, 2])
                out[e] = _box_fraction(c0, c1, c2, lo, hi, fixed, value, corners, sub, tol, p)
            else:
                out[e] = 1.0


def box_bond_weights(indptr, neighbours, frac, pos, box, corners, sub, tol) -> np.ndarray:
    """(nnz,) :func:`_box_fraction` of each bond's midpoint cell where an end's cell is partial
    (``frac`` < 1), else 1; ``box``: (lo, hi, fixed, value) (threads)."""
    out = np.empty(neighbours.shape[0])
    args = (indptr, neighbours, frac, pos, *box, corners, sub, tol, out)
    workers.run_items(_box_bond_weights, indptr.shape[0] - 1, *args)
    return out


def box_cell_fraction(centres, lo, hi, fixed, value, corners, sub, tol) -> np.ndarray:
    """(k,) fraction of each cell in the box [lo, hi] as ``cubic.cell_fraction`` computes it for
    a :class:`~dlsm_plugin.geometry.box.Box`: 1 if its ``corners`` are all inside (no tolerance),
    else the share of its ``sub`` points inside within ``tol``. Axes with ``fixed`` take ``value``
    instead of the point's coordinate (the periodic axes of ``cubic._Periodic``; threads)."""
    out = np.ones(centres.shape[0])
    workers.run_items(_box_cell_fraction, centres.shape[0], centres, lo, hi, fixed, value, corners, sub, tol, out)
    return out


def bond_counts(lattice, keep, rows=None, tol: float | None = None) -> np.ndarray:
    """(k, 2) :func:`exact_bond_counts` of the rows ``rows`` (default all) of a
    :class:`~dlsm_plugin.lattice.cubic.Lattice`: per row its rock entries (``keep``) at full weight
    on their exact lattice vectors, and its rock entries off them (by more than ``tol``, default
    1e-9 d)."""
    d = float(lattice.diameter)
    n = lattice.indptr.shape[0] - 1
    return exact_bond_counts(
        np.ascontiguousarray(lattice.positions, np.float64),
        np.ascontiguousarray(lattice.grid_index, np.int64),
        np.ascontiguousarray(lattice.indptr, np.int64),
        np.ascontiguousarray(lattice.neighbours, np.int64),
        np.ascontiguousarray(keep, np.bool_),
        np.ascontiguousarray(lattice.bond_weight, np.float64),
        np.ascontiguousarray(lattice.rotation, np.float64),
        d,
        1e-9 * d if tol is None else float(tol),
        np.arange(n, dtype=np.int64) if rows is None else np.ascontiguousarray(rows, np.int64),
    )


__all__ = [
    "bond_counts",
    "box_bond_weights",
    "box_cell_fraction",
    "csr_bond_vectors",
    "csr_neighbours",
    "exact_bond_counts",
    "fit_determinants",
    "fit_sums",
    "fit_sums_at",
    "half_square_row_sums",
    "index_bounds",
    "kept_int32",
    "longest_bond",
    "morton_key_loop",
    "neighbour_table",
    "offset_codes",
    "row_counts",
    "row_sums",
]
