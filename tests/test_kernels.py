"""The force kernels: run kernels (CSR fast path), row kernels, stencil path vs the NumPy reference.

Small lattices only; the numba kernels compile in ~20 s on first use (cached afterwards).
"""

from __future__ import annotations

import numpy as np
import pytest

from dlsm_plugin.bonds.dlsm import csr_plan as CP
from dlsm_plugin.bonds.dlsm import kernels as K
from dlsm_plugin.bonds.dlsm import kernels_stencil as S
from dlsm_plugin.bonds.dlsm import reference as ref
from dlsm_plugin.geometry.box import Box
from dlsm_plugin.lattice.cubic import cubic_lattice
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.regions.particles import ParticleRegion

D = 1e-3


def _region(shape=(5, 6, 7), d=D, shear="volumetric", **lat) -> ParticleRegion:
    box = Box((0.0, 0.0, 0.0), tuple((s - 1) * d for s in shape))
    L = cubic_lattice(box, d, **lat)
    return ParticleRegion(L, np.zeros(L.n_particles, int), [PAPER_ROCK], shear=shear)


def _arrays(R):
    return R.X, R.indptr, R.nbr, R.kn, R.ks


def _ref_force(R, u):
    return ref.internal_force(*_arrays(R), u, R.vol_stiffness, R.one_sided).reshape(-1)


def _ref_energy(R, u):
    return ref.energy(*_arrays(R), u, R.vol_stiffness, R.one_sided)


def _rel(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


# every lattice formulation (the paper's rock has nu = 0.2987 > 0.25, so they differ): the
# volumetric one (ks = 0, per-particle volumetric energy), the paper's (ks < 0 shear springs) and the
# hybrid (paper particles inside, volumetric ones in the two layers at the faces, one-sided shares
# between them); a box of 7 x 8 x 9 has paper particles
@pytest.fixture(scope="module", params=["hybrid", "volumetric", "paper"])
def box(request):
    R = _region((7, 8, 9), shear=request.param)
    assert (R.vol_stiffness.max() > 0) == (request.param != "paper")
    assert (np.abs(R.ks).max() > 0) == (request.param != "volumetric")
    assert (len(R.one_sided[0]) > 0) == (request.param == "hybrid")
    return R


@pytest.fixture(scope="module")
def plan(box):
    return CP.plan_region(box)


def _force(plan, u):
    f = np.zeros_like(u)
    CP.internal_force_csr(u, f, plan)
    return f


def test_plan_structure(box, plan):
    info = plan.describe()
    assert info["mode"] == "runs"
    if box.shear == "hybrid":
        # a particle beside the paper/volumetric boundary can have opposite bonds of different kn
        # (no pair slot): only such rows are fallback rows
        P = box.paper_particle
        rows = np.repeat(np.arange(box.n_particles), np.diff(box.indptr))
        mixed = np.bincount(rows, weights=P[rows] != P[box.nbr], minlength=box.n_particles) > 0
        assert info["fallback_rows"] > 0 and np.all(mixed[plan.perm[plan.slow_rows].astype(np.int64)])
    else:
        assert info["fallback_rows"] == 0
        assert info["runs"] == 3 * 8 * 9               # each x-row: 2 ends + 1 interior run
    # A^-1 of the plan (refitted from bond types) against the row kernels' fit of the raw CSR;
    # bond vectors are snapped at 2^-42 (the plan has exact zeros where the region has round-off)
    ref = np.zeros((box.n_particles, 6))
    K.inverse_fit_matrices(box.X, box.indptr, box.nbr, ref)
    np.testing.assert_allclose(plan.Ainv, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_run_and_row_kernels_match_reference(box, plan):
    rng = np.random.default_rng(1)
    u = rng.standard_normal(box.n_dof) * 1e-6
    f_ref = _ref_force(box, u)
    assert _rel(_force(plan, u), f_ref) < 1e-12
    f_row = np.zeros_like(u)
    box.internal_force(u, f_row)                        # the region's (row-kernel) path
    assert _rel(f_row, f_ref) < 1e-12
    assert _rel(plan.strain(), ref.strain(box.X, box.indptr, box.nbr, u)) < 1e-12


def test_force_is_minus_energy_gradient(box, plan):
    rng = np.random.default_rng(2)
    u = rng.standard_normal(box.n_dof) * 1e-6
    f = _force(plan, u)
    h = 1e-9
    dofs = rng.choice(box.n_dof, 40, replace=False)
    g = np.empty(dofs.size)
    for k, i in enumerate(dofs):
        up = u.copy()
        um = u.copy()
        up[i] += h
        um[i] -= h
        g[k] = (_ref_energy(box, up) - _ref_energy(box, um)) / (2 * h)
    assert np.abs(-g - f[dofs]).max() / np.abs(f).max() < 1e-6
    # and the energy is -1/2 u.f for this linear model
    assert abs(_ref_energy(box, u) + 0.5 * u @ f) < 1e-10 * abs(_ref_energy(box, u))


def test_rigid_motions_give_no_force(box, plan):
    scale = float(np.abs(box.kn).max()) * 1e-6
    t = np.tile([1e-6, -2e-6, 0.5e-6], box.n_particles)
    assert np.abs(_force(plan, t)).max() < 1e-9 * scale
    w = np.array([0.3, -0.2, 0.5]) * 1e-3               # infinitesimal rotation u = w x X
    r = np.cross(w, box.X).reshape(-1)
    assert np.abs(_force(plan, r)).max() < 1e-9 * scale * np.abs(box.X).max() / D


def test_forces_sum_to_zero_and_K_is_symmetric(box, plan):
    rng = np.random.default_rng(3)
    u1 = rng.standard_normal(box.n_dof) * 1e-6
    u2 = rng.standard_normal(box.n_dof) * 1e-6
    f1 = _force(plan, u1)
    f2 = _force(plan, u2)
    assert np.abs(f1.reshape(-1, 3).sum(axis=0)).max() < 1e-12 * np.abs(f1).sum()
    assert abs(u1 @ f2 - u2 @ f1) < 1e-12 * (abs(u1 @ f2) + abs(u1 @ f1))


def test_uniform_strain_has_no_interior_force():
    R = _region((7, 7, 7))
    P = CP.plan_region(R)
    eps = np.array([[1.0, 0.3, -0.2], [0.3, -0.5, 0.1], [-0.2, 0.1, 0.7]]) * 1e-4
    u = (R.X @ eps.T).reshape(-1)
    f = _force(P, u).reshape(-1, 3)
    gi = R.lattice.grid_index - R.lattice.grid_index.min(axis=0)
    deep = np.all((gi >= 2) & (gi <= 4), axis=1)        # two layers away from every face
    assert np.abs(f[deep]).max() < 1e-10 * np.abs(f).max()
    np.testing.assert_allclose(P.strain()[:, [0, 1, 2]], np.tile(np.diag(eps), (R.n_particles, 1)),
                               rtol=1e-10, atol=1e-18)


@pytest.mark.parametrize("shear", ["hybrid", "volumetric", "paper"])
@pytest.mark.parametrize("kind", ["morton", "periodic", "joint", "materials", "rotated", "jitter"])
def test_plan_matches_row_kernels(kind, shear):
    if kind == "periodic":
        R = _region((5, 6, 5), shear=shear, periodic=(True, False, True))
    elif kind == "rotated":
        R = _region((6, 6, 4), shear=shear, rotation_deg=30.0)
    elif kind == "jitter":
        R = _region((5, 5, 5), shear=shear, jitter=0.1)
    elif kind in ("joint", "materials"):
        box = Box((0.0, 0.0, 0.0), (5 * D, 4 * D, 4 * D))
        L = cubic_lattice(box, D)
        X, rows, nb = L.positions, L.rows(), L.neighbours
        if kind == "joint":
            cut = (X[rows, 0] < 2.5 * D) != (X[nb, 0] < 2.5 * D)
            R = ParticleRegion(L, np.zeros(L.n_particles, int), [PAPER_ROCK], rock_mask=~cut, shear=shear)
        else:   # nu = 0.2 beside 0.2987: shear springs (ks > 0) and volumetric particles in one model
            other = Material(density=2500.0, youngs_modulus=50e9, poisson_ratio=0.2)
            R = ParticleRegion(L, (X[:, 1] > 2 * D).astype(int), [PAPER_ROCK, other], shear=shear)
    else:
        R = _region((5, 6, 7), shear=shear)
    # an irregular packing has one bond type per entry: force the row-kernel fallback here
    P = CP.plan_region(R, order=None if kind == "morton" else "lattice",
                      max_types=64 if kind == "jitter" else None)
    assert P.mode == ("rows" if kind == "jitter" else "runs")
    rng = np.random.default_rng(4)
    u = rng.standard_normal(R.n_dof) * 1e-6
    f0 = np.zeros_like(u)
    R.internal_force(u.copy(), f0)
    f = _force(P, u.copy())
    own = slice(0, 3 * R.n_owned)
    tol = 1e-12 if kind != "rotated" else 1e-11        # rotated: bond vectors snapped at 2^-42 d
    assert _rel(f[own], f0[own]) < tol
    assert np.all(f[3 * R.n_owned:] == 0.0)
    if kind != "periodic":
        assert _rel(f, _ref_force(R, u)) < tol


def test_stencil_equals_csr(box, plan):
    if box.shear == "hybrid":
        with pytest.raises(ValueError, match="one-sided"):
            S.stencil_plan_from_region(box)
        return
    st = S.stencil_plan_from_region(box, n_threads=2)
    rng = np.random.default_rng(5)
    u = rng.standard_normal(box.n_dof) * 1e-6
    f_csr = _force(plan, u)
    f_st = np.zeros_like(u)
    st.internal_force(u, f_st)
    assert _rel(f_st, f_csr) < 1e-12
    # grid round trip and the grid update: ghosts stay zero
    U = st.to_grid(u)
    np.testing.assert_array_equal(st.from_grid(U).reshape(-1), u)
    F = st.field()
    st.force(U, F)
    V = st.field()
    A = st.to_grid(np.full(box.n_dof, 0.9))
    B = st.to_grid(np.full(box.n_dof, 1e-12))
    st.update(U, V, F, A, B, 1e-7)
    ghost = np.ones(st.m, bool)
    ghost[st.idx] = False
    assert np.all(U[:, ghost] == 0.0)
    v_ref = 1e-12 * f_csr
    # round-off relative to the largest force (the stencil sums in another order than the CSR path)
    np.testing.assert_allclose(st.from_grid(V).reshape(-1), v_ref, rtol=1e-12, atol=1e-12 * np.abs(v_ref).max())


def test_stencil_rejects_what_it_cannot_represent():
    box = Box((0.0, 0.0, 0.0), (4 * D, 3 * D, 3 * D))
    L = cubic_lattice(box, D)
    X, rows, nb = L.positions, L.rows(), L.neighbours
    cut = (X[rows, 0] < 1.5 * D) != (X[nb, 0] < 1.5 * D)
    R = ParticleRegion(L, np.zeros(L.n_particles, int), [PAPER_ROCK], rock_mask=~cut)
    with pytest.raises(ValueError):
        S.stencil_plan_from_region(R)
    with pytest.raises(ValueError):
        S.stencil_plan_from_region(_region((4, 4, 4), rotation_deg=20.0))


def test_bench_box_is_the_region_of_a_box():
    from dlsm_plugin.validation import bench

    shape = (5, 6, 7)
    R = _region(shape, shear="paper")
    B = bench.box_arrays(shape, D)
    np.testing.assert_array_equal(B.grid_index, R.lattice.grid_index - R.lattice.grid_index.min(axis=0))
    np.testing.assert_array_equal(B.indptr, R.indptr)
    np.testing.assert_array_equal(B.nbr, R.nbr)
    np.testing.assert_allclose(B.X, R.X, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(B.kn, R.kn)
    np.testing.assert_array_equal(B.ks, R.ks)
    np.testing.assert_allclose(B.mass3, R.mass3, rtol=1e-15)
    np.testing.assert_allclose(B.vol, R.vol_stiffness, rtol=1e-15)


def test_cli_bench_prints_one_json_object(capsys):
    import json

    from dlsm_plugin.cli import main

    assert main(["bench", "--particles", "1000", "--path", "all", "--threads", "1", "--repeats", "2",
                 "--no-compile", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["path"] == "csr" and res["threads"] == [1] and res["n_particles"] == 1000
    assert res["particle_steps_per_s"] > 0 and set(res["paths"]) == {"csr", "stencil", "rows"}
    assert res["triad"]["1"]["GB_per_s"] > 0
    assert "fraction_of_triad" in res["paths"]["stencil"]["threads"]["1"]


def _threaded_update(_):
    from dlsm_plugin import workers

    workers.MIN_STREAM_PER_THREAD = 16
    n = 1000
    u, v, f = np.zeros(n), np.ones(n), np.zeros(n)
    K.central_difference_update(u, v, f, np.ones(n), np.ones(n), 0.5)
    return float(u.sum())


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_thread_pool_survives_fork(monkeypatch):
    """A forked child (multiprocessing on Linux) gets a new pool: the parent's threads are not in it."""
    import multiprocessing as mp

    from dlsm_plugin import workers

    if workers.n_threads() < 2:
        pytest.skip("one thread: the pool is never used")
    monkeypatch.setattr(workers, "MIN_STREAM_PER_THREAD", 16)
    assert _threaded_update(0) == 500.0                  # the parent's pool now has threads
    with mp.get_context("fork").Pool(2) as pool:
        assert pool.map_async(_threaded_update, range(4)).get(timeout=60) == [500.0] * 4
