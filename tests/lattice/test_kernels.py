"""The lattice's set-up kernels (dlsm_plugin/lattice/kernels.py) against the NumPy expressions they
replace: the same floats bit for bit (each adds in the order NumPy does), the same integers, and
the same result whatever the thread count (a row never depends on its chunk)."""

from __future__ import annotations

import numpy as np
import pytest

from dlsm_plugin.geometry.box import Box
from dlsm_plugin.lattice import kernels as K
from dlsm_plugin.lattice.cubic import (
    CUBIC_OFFSETS,
    _as_box,
    _cell_samples,
    _Periodic,
    bond_weights,
    cell_fraction,
    cubic_lattice,
    fit_matrices,
    morton_keys,
    morton_order,
    periodic_width,
)
from tests.support import with_threads

D = 1e-3


@pytest.fixture(scope="module")
def lattices():
    """A jittered box (random bond vectors), a rotated one (ragged faces, partial weights) and a
    periodic rotated column (ghost images), each large enough for two threads' chunks."""
    w, angle = periodic_width(30.0, D)
    return {
        "jittered": cubic_lattice(Box((0, 0, 0), (24 * D, 22 * D, 20 * D)), D, jitter=0.15, seed=3),
        "rotated": cubic_lattice(Box((0, 0, 0), (24 * D, 22 * D, 20 * D)), D, rotation_deg=30.0),
        "periodic": cubic_lattice(
            Box((0, 0, 0), (w, 120 * D, 2 * D)), D, rotation_deg=angle, periodic=(True, False, True)
        ),
    }


def _same(a, b):
    return all(np.array_equal(x, y) and x.dtype == y.dtype for x, y in zip(np.atleast_1d(a), np.atleast_1d(b)))


def test_csr_rows_are_the_tables_entries():
    rng = np.random.default_rng(1)
    lookup = np.where(rng.random((30, 20, 25)) < 0.7, np.arange(30 * 20 * 25).reshape(30, 20, 25), -1)
    rel = np.argwhere(lookup >= 0)
    table = K.neighbour_table(lookup, rel, CUBIC_OFFSETS)
    for k in (1, 2):
        indptr, nb = with_threads(k, K.csr_neighbours, lookup, rel, CUBIC_OFFSETS)
        assert np.array_equal(indptr[1:] - indptr[:-1], (table >= 0).sum(axis=1))
        assert np.array_equal(nb, table[table >= 0])


@pytest.mark.parametrize("name", ["jittered", "rotated", "periodic"])
def test_half_squared_lengths_are_the_einsum_sums(lattices, name):
    lat = lattices[name]
    bv = lat.bond_vectors()
    ref = K.row_sums(lat.indptr, 0.5 * np.einsum("ij,ij->i", bv, bv))
    for k in (1, 2):
        assert np.array_equal(with_threads(k, K.half_square_row_sums, lat.positions, lat.indptr, lat.neighbours), ref)


@pytest.mark.parametrize("name", ["jittered", "rotated"])
def test_fit_determinants_are_those_of_the_fit_matrices(lattices, name):
    lat = lattices[name]
    n = lat.n_owned
    A = fit_matrices(lat.positions, lat.rows(), lat.neighbours, lat.n_particles)[:n]
    det = K.fit_determinants(lat.positions, lat.indptr, lat.neighbours, n)
    # cofactors against LU: the same determinant up to a few roundings of the d^6 products
    assert np.allclose(det, np.linalg.det(A), rtol=1e-12, atol=1e-12 * D**6)
    assert np.all(det > 1e-3 * D**6)  # every star of these lattices spans 3D


@pytest.mark.parametrize("name", ["jittered", "rotated", "periodic"])
def test_exact_bond_counts_are_the_deviation_masks(lattices, name):
    lat = lattices[name]
    keep = np.random.default_rng(2).random(lat.neighbours.size) < 0.9
    rows = lat.rows()
    bv = lat.bond_vectors()
    ideal = (lat.grid_index[lat.neighbours] - lat.grid_index[rows]) * D @ lat.rotation.T
    dev = np.abs(bv - ideal).max(axis=1)
    tol = 1e-9 * D
    full = np.bincount(rows, keep & (lat.bond_weight == 1.0) & (dev <= tol), minlength=lat.n_particles)
    off = np.bincount(rows, keep & (dev > tol), minlength=lat.n_particles)
    got = K.bond_counts(lat, keep)
    assert np.array_equal(got[:, 0], full) and np.array_equal(got[:, 1], off)
    some = np.arange(0, lat.n_particles, 7)
    assert np.array_equal(K.bond_counts(lat, keep, some), got[some])
    if name == "jittered":
        assert off.sum() > 0.5 * keep.sum()  # the jitter moves most bonds off their lattice vectors


def test_kept_neighbours_and_offset_codes(lattices):
    lat = lattices["periodic"]
    keep = np.random.default_rng(4).random(lat.neighbours.size) < 0.8
    kept_ptr = np.zeros_like(lat.indptr)
    np.cumsum(K.row_counts(lat.indptr, keep), out=kept_ptr[1:])
    out = K.kept_int32(lat.indptr, kept_ptr, lat.neighbours, keep)
    assert out.dtype == np.int32 and np.array_equal(out, lat.neighbours[keep])
    off = lat.grid_index[lat.neighbours] - lat.grid_index[lat.rows()] + 1
    codes = K.offset_codes(lat.grid_index, lat.indptr, lat.neighbours)
    assert codes.dtype == np.int8 and np.array_equal(codes, off @ np.array([1, 3, 9]))


def test_morton_keys_and_order_are_the_bitwise_ones():
    rng = np.random.default_rng(5)
    ijk = np.unique(rng.integers(-40, 90, size=(20000, 3)), axis=0)
    rng.shuffle(ijk)
    base = ijk.min(axis=0)
    ref = np.zeros(ijk.shape[0], np.uint64)
    shifted = (ijk - base).astype(np.uint64)
    for bit in range(21):
        for a in range(3):
            ref |= ((shifted[:, a] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + a)
    assert np.array_equal(morton_keys(ijk, base), ref)
    # distinct nodes: the default sort's permutation is the stable sort's
    assert np.array_equal(morton_order(ijk), np.argsort(ref, kind="stable"))
    lo, hi = K.index_bounds(ijk)
    assert np.array_equal(lo, ijk.min(axis=0)) and np.array_equal(hi, ijk.max(axis=0))


@pytest.mark.parametrize("name", ["rotated", "periodic"])
def test_box_bond_weights_are_the_midpoint_cell_fractions(lattices, name):
    lat = lattices[name]
    lo, hi = lat.positions.min(axis=0), lat.positions.max(axis=0)
    box = Box(tuple(lo - 0.3 * D), tuple(hi + 0.3 * D)) if name == "rotated" else None
    dom = box if box is not None else _Periodic(Box((0, 0, 0), (periodic_width(30.0, D)[0], 120 * D, 2 * D)), [1, 0, 1])
    assert _as_box(dom) is not None
    frac = cell_fraction(dom, lat.positions, D, lat.rotation)
    edge, edge_row = K.partial_entries(lat.indptr, lat.neighbours, frac)
    ref = np.ones(lat.neighbours.size)
    mid = 0.5 * (lat.positions[edge_row] + lat.positions[lat.neighbours[edge]])
    ref[edge] = cell_fraction(dom, mid, D, lat.rotation)
    assert edge.size > 0 and np.any(ref[edge] < 1.0)
    for k in (1, 2):
        got = with_threads(k, bond_weights, dom, lat.indptr, lat.neighbours, frac, lat.positions, D, lat.rotation)
        assert np.array_equal(got, ref)
    corners, sub = _cell_samples(D, lat.rotation)
    assert corners.shape == (8, 3) and sub.shape == (64, 3)


def test_threaded_kernels_give_the_serial_arrays(lattices):
    lat = lattices["jittered"]
    keep = np.ones(lat.neighbours.size, bool)
    for f, args in (
        (K.bond_counts, (lat, keep)),
        (K.offset_codes, (lat.grid_index, lat.indptr, lat.neighbours)),
        (K.fit_determinants, (lat.positions, lat.indptr, lat.neighbours, lat.n_owned)),
    ):
        assert _same(with_threads(1, f, *args), with_threads(2, f, *args))
