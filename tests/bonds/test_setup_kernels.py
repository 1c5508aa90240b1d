"""The DLSM set-up kernels (bonds/dlsm/setup_kernels.py, the csr plan's bond types): the stencil's
class hashes are the NumPy hashes of every entry's words (the memo of the last words per direction
changes none), the bond types group exactly the entries with equal words, and the threaded
per-row kernels give the serial arrays."""

from __future__ import annotations

import numpy as np
import pytest

from dlsm_plugin.bonds.dlsm import csr_plan as CP
from dlsm_plugin.bonds.dlsm import kernels_stencil as KS
from dlsm_plugin.bonds.dlsm.hashing import WORD_MULTIPLIERS, hash_words
from dlsm_plugin.bonds.dlsm.setup_kernels import hash_row
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_particles, scene_geometry
from tests.support import with_threads

D = 1e-3


@pytest.fixture(scope="module")
def box():
    """A hybrid box with viscous and roller faces (volumetric face layers, one-sided shares,
    half-weight face bonds: several bond classes), 1.1e4 particles (two threads' chunks)."""
    s = {
        "material": {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987},
        "lattice": {"kind": "cubic", "diameter": D},
        "domain": {"box": [[0, 0, 0], [21 * D, 25 * D, 19 * D]], "reduce": False},
        "boundaries": {"xmin": "viscous", "ymin": "roller", "zmax": "viscous"},
        "time": {"duration": 1e-6},
    }
    scene = parse_scene(s)
    return build_particles(scene, scene_geometry(scene))


def test_hash_row_is_hash_words():
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 2**63, size=(500, 5), dtype=np.uint64)
    seed = np.uint64(0x243F6A8885A308D3)
    ref, rev = hash_words(bits, seed), hash_words(bits[:, ::-1], seed)
    assert np.array_equal([hash_row(b, seed, WORD_MULTIPLIERS, False) for b in bits], ref)
    assert np.array_equal([hash_row(b, seed, WORD_MULTIPLIERS, True) for b in bits], rev)


def test_stencil_class_hashes_are_the_entries_hash_sums(box):
    gi = np.asarray(box.lattice.grid_index, np.int64)
    gi0 = gi - gi.min(axis=0)
    ext = gi.max(axis=0) - gi.min(axis=0) + 1
    code, sv, order = KS._dir_codes(gi0, ext)
    rows = np.repeat(np.arange(box.n_particles), np.diff(box.indptr))
    diff = code[box.nbr] - code[rows]
    k = order[np.searchsorted(sv, diff)]
    assert np.array_equal(sv[np.searchsorted(sv, diff)], diff)
    w = np.column_stack(
        [k.astype(np.uint64), box.kn.astype(np.float64).view(np.uint64), box.ks.astype(np.float64).view(np.uint64)]
    )
    ref = np.zeros(box.n_particles, np.uint64)
    ref2 = np.zeros(box.n_particles, np.uint64)
    np.add.at(ref, rows, hash_words(w, KS._SEED1))
    np.add.at(ref2, rows, hash_words(w[:, ::-1], KS._SEED2))
    for t in (1, 2):
        h, h2, bad = with_threads(t, KS._class_keys, gi0, ext, code, sv, order, box.indptr, box.nbr, box.kn, box.ks)
        assert np.array_equal(h, ref) and np.array_equal(h2, ref2) and not bad.any()
    assert np.unique(ref).size > 10  # the faces, edges and their layers make many classes


def test_stencil_class_keys_refuse_a_non_lattice_bond(box):
    gi = np.asarray(box.lattice.grid_index, np.int64)
    gi0 = gi - gi.min(axis=0)
    ext = gi.max(axis=0) - gi.min(axis=0) + 1
    code, sv, order = KS._dir_codes(gi0, ext)
    nbr = box.nbr.copy()
    nbr[100] = (nbr[100] + 300) % box.n_particles  # a bond to a far particle
    with pytest.raises(ValueError, match="not a 6\\+12 lattice bond"):
        KS._class_keys(gi0, ext, code, sv, order, box.indptr, nbr, box.kn, box.ks)


def test_bond_types_group_exactly_the_entries_with_equal_words(box):
    n = box.n_particles
    perm = CP.lattice_order(box.lattice.grid_index, n)
    pinv = np.empty(n, np.int64)
    pinv[perm] = np.arange(n)
    ip = np.zeros(n + 1, np.int64)
    np.cumsum(np.diff(box.indptr)[perm], out=ip[1:])
    alias = np.arange(n, dtype=np.int64)
    nb, et, rep = CP._bond_types(box.X, box.indptr, box.nbr, box.kn, box.ks, perm, pinv, alias, ip, 0.0)
    src = np.concatenate([np.arange(box.indptr[i], box.indptr[i + 1]) for i in perm])
    rows = np.repeat(perm, np.diff(ip))
    keys = CP._entry_keys(box.X, box.nbr, box.kn, box.ks, rows, src, 0.0)
    assert np.array_equal(keys, rep[et])  # every entry's words are its type's
    assert np.unique(keys, axis=0).shape[0] == rep.shape[0]  # and distinct types have distinct words
    assert np.array_equal(nb, pinv[box.nbr[src]])
