"""The force kernels: every registered bond law's plan against its NumPy reference and the
properties of a potential force (f = -grad U, no force from rigid motions, symmetric K); the DLSM's
run kernels (CSR fast path), row kernels and stencil path.

Small lattices only; the numba kernels compile in ~20 s on first use (cached afterwards).
"""

from __future__ import annotations

from importlib.metadata import entry_points

import numpy as np
import pytest

from dlsm_plugin import registry
from dlsm_plugin.bonds.dlsm import csr_plan as CP
from dlsm_plugin.bonds.dlsm import kernels as K
from dlsm_plugin.bonds.dlsm import kernels_stencil as S
from dlsm_plugin.bonds.dlsm import reference as ref
from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.box import Box
from dlsm_plugin.lattice.cubic import cubic_lattice
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.regions.particles import ParticleRegion
from dlsm_plugin.solver.kernels import central_difference_update

D = 1e-3

# the second built-in law is declared in pyproject.toml; until the package is reinstalled
# (pip install -e .) its entry point is missing: the registry's test hook stands in
if "central" not in {ep.name for ep in entry_points(group=registry.BOND_LAWS)}:
    from dlsm_plugin.bonds.central import LAW as _CENTRAL

    registry.register(registry.BOND_LAWS, "central", _CENTRAL)


def _law_cases():
    """(law name, formulation) for every registered bond law and each of its formulations."""
    out = []
    for name in registry.names(registry.BOND_LAWS):
        law = registry.get(registry.BOND_LAWS, name, "law")
        out += [(name, f) for f in (law.formulations or (law.default_formulation,))]
    return out


def _material(law) -> Material:
    """The paper's rock (nu = 0.2987), or its nu = 0.25 twin for a law that refuses it."""
    try:
        law.check_materials([PAPER_ROCK])
        return PAPER_ROCK
    except SceneError:
        return Material(PAPER_ROCK.rho, PAPER_ROCK.E, 0.25)


def _region(shape=(5, 6, 7), d=D, shear="volumetric", law="dlsm", **lat) -> ParticleRegion:
    box = Box((0.0, 0.0, 0.0), tuple((s - 1) * d for s in shape))
    L = cubic_lattice(box, d, **lat)
    mat = _material(registry.get(registry.BOND_LAWS, law, "law"))
    return ParticleRegion(L, np.zeros(L.n_particles, int), [mat], shear=shear, bond_law=law)


def _arrays(R):
    return R.X, R.indptr, R.nbr, R.kn, R.ks


def _ref_force(R, u):
    return R.law.reference_force(R, u).reshape(-1)


def _ref_energy(R, u):
    return R.law.energy(R, u)


def _rel(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.abs(np.asarray(b)).max())


# every bond law and formulation; the DLSM's (the paper's rock has nu = 0.2987 > 0.25, so they
# differ): the volumetric one (ks = 0, per-particle volumetric energy), the paper's (ks < 0 shear
# springs) and the hybrid (paper particles inside, volumetric ones in the two layers at the faces,
# one-sided shares between them); a box of 7 x 8 x 9 has paper particles
@pytest.fixture(scope="module", params=_law_cases(), ids=lambda c: "-".join(x for x in c if x))
def box(request):
    law, shear = request.param
    R = _region((7, 8, 9), shear=shear, law=law)
    assert R.law is registry.get(registry.BOND_LAWS, law, "law")
    if law == "dlsm":
        assert (R.vol_stiffness.max() > 0) == (shear != "paper")
        assert (np.abs(R.ks).max() > 0) == (shear != "volumetric")
        assert (len(R.one_sided[0]) > 0) == (shear == "hybrid")
    return R


@pytest.fixture(scope="module")
def plan(box):
    return box.plan


@pytest.fixture(scope="module", params=["hybrid", "volumetric", "paper"])
def dlsm_box(request):
    return _region((7, 8, 9), shear=request.param)


@pytest.fixture(scope="module")
def dlsm_plan(dlsm_box):
    return CP.plan_region(dlsm_box)


def _force(plan, u):
    f = np.zeros_like(u)
    plan.force(u.reshape(-1, 3), f.reshape(-1, 3))
    return f


def test_plan_structure(dlsm_box, dlsm_plan):
    box, plan = dlsm_box, dlsm_plan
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
        assert info["runs"] == 3 * 7 * 8  # each row along z (the longest axis): 2 ends + 1 interior run
    # A^-1 of the plan (refitted from bond types) against the row kernels' fit of the raw CSR;
    # bond vectors are snapped at 2^-42 (the plan has exact zeros where the region has round-off)
    fit = np.zeros((box.n_particles, 6))
    K.inverse_fit_matrices(box.X, box.indptr, box.nbr, fit)
    np.testing.assert_allclose(plan.Ainv, fit, rtol=0, atol=1e-12 * np.abs(fit).max())


def test_plan_matches_reference(box, plan):
    rng = np.random.default_rng(1)
    u = rng.standard_normal(box.n_dof) * 1e-6
    f_ref = _ref_force(box, u)
    assert _rel(_force(plan, u), f_ref) < 1e-12
    f_region = np.zeros_like(u)
    box.internal_force(u, f_region)  # the region's path (plan + joint bonds)
    assert _rel(f_region, f_ref) < 1e-12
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
    w = np.array([0.3, -0.2, 0.5]) * 1e-3  # infinitesimal rotation u = w x X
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


def test_dlsm_reference_is_its_own_row_kernels(dlsm_box):
    """The NumPy reference against the DLSM's scalar row kernels (the simple path of bench "rows")."""
    R = dlsm_box
    rng = np.random.default_rng(6)
    u = rng.standard_normal(R.n_dof) * 1e-6
    n = R.n_particles
    Ainv, eps, Q, f = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 9)), np.zeros((n, 3))
    K.inverse_fit_matrices(R.X, R.indptr, R.nbr, Ainv)
    K.strain_and_normal_forces(u.reshape(-1, 3), R.X, R.indptr, R.nbr, R.kn, Ainv, eps, f)
    K.shear_stress_pass(eps, R.X, R.indptr, R.nbr, R.ks, np.ascontiguousarray(R.vol_stiffness), Ainv, Q)
    K.add_shear_forces(Q, R.X, R.indptr, R.nbr, f)
    # the row kernels have no one-sided shares (the plan adds them): the reference without them
    assert _rel(f, ref.internal_force(*_arrays(R), u, R.vol_stiffness)) < 1e-12


@pytest.mark.parametrize("name", sorted({c[0] for c in _law_cases()}))
def test_every_bond_law_has_the_interface(name):
    from dlsm_plugin.bonds.law import BondLaw, BondPlan

    law = registry.get(registry.BOND_LAWS, name, "law")
    assert isinstance(law, BondLaw) and law.name == name
    R = _region((4, 4, 4), shear=law.default_formulation, law=name)
    assert isinstance(R.plan, BondPlan)
    assert R.plan.strain(np.arange(3)).shape == (3, 6)


def test_central_law_is_the_dlsm_at_nu_one_quarter():
    """At nu = 1/4 Eq 2 gives ks = 0 and the DLSM is central springs: the two laws' constants and
    forces agree exactly (two materials: the series kn between them too)."""
    box = Box((0.0, 0.0, 0.0), (5 * D, 4 * D, 4 * D))
    L = cubic_lattice(box, D)
    mats = [Material(2500.0, 50e9, 0.25), Material(2120.0, 20e9, 0.25)]
    part = (L.positions[:, 1] > 2 * D).astype(int)
    R = {law: ParticleRegion(L, part, mats, bond_law=law) for law in ("dlsm", "central")}
    for a in ("kn", "ks", "vol_stiffness"):
        np.testing.assert_array_equal(getattr(R["central"], a), getattr(R["dlsm"], a))
    u = np.random.default_rng(7).standard_normal(R["dlsm"].n_dof) * 1e-6
    f = {law: np.zeros_like(u) for law in R}
    for law, region in R.items():
        region.internal_force(u, f[law])
    np.testing.assert_array_equal(f["central"], f["dlsm"])
    assert _rel(R["central"].law.reference_force(R["central"], u).reshape(-1), f["dlsm"]) < 1e-12


def test_central_law_refuses_other_poisson_ratios():
    law = registry.get(registry.BOND_LAWS, "central", "law")
    with pytest.raises(SceneError, match=r"material\.poisson_ratio = 0\.2987: the bond law 'central'"):
        law.check_materials([PAPER_ROCK])
    box = Box((0.0, 0.0, 0.0), (3 * D, 3 * D, 3 * D))
    L = cubic_lattice(box, D)
    with pytest.raises(SceneError, match="material.poisson_ratio"):
        ParticleRegion(L, np.zeros(L.n_particles, int), [PAPER_ROCK], bond_law="central")


def test_uniform_strain_has_no_interior_force():
    R = _region((7, 7, 7))
    P = CP.plan_region(R)
    eps = np.array([[1.0, 0.3, -0.2], [0.3, -0.5, 0.1], [-0.2, 0.1, 0.7]]) * 1e-4
    u = (R.X @ eps.T).reshape(-1)
    f = _force(P, u).reshape(-1, 3)
    gi = R.lattice.grid_index - R.lattice.grid_index.min(axis=0)
    deep = np.all((gi >= 2) & (gi <= 4), axis=1)  # two layers away from every face
    assert np.abs(f[deep]).max() < 1e-10 * np.abs(f).max()
    np.testing.assert_allclose(
        P.strain()[:, [0, 1, 2]], np.tile(np.diag(eps), (R.n_particles, 1)), rtol=1e-10, atol=1e-18
    )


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
        else:  # nu = 0.2 beside 0.2987: shear springs (ks > 0) and volumetric particles in one model
            other = Material(density=2500.0, youngs_modulus=50e9, poisson_ratio=0.2)
            R = ParticleRegion(L, (X[:, 1] > 2 * D).astype(int), [PAPER_ROCK, other], shear=shear)
    else:
        R = _region((5, 6, 7), shear=shear)
    # an irregular packing has one bond type per entry: force the row-kernel fallback here
    P = CP.plan_region(R, order=None if kind == "morton" else "lattice", max_types=64 if kind == "jitter" else None)
    assert P.mode == ("rows" if kind == "jitter" else "runs")
    rng = np.random.default_rng(4)
    u = rng.standard_normal(R.n_dof) * 1e-6
    f0 = np.zeros_like(u)
    R.internal_force(u.copy(), f0)
    f = _force(P, u.copy())
    own = slice(0, 3 * R.n_owned)
    tol = 1e-12 if kind != "rotated" else 1e-11  # rotated: bond vectors snapped at 2^-42 d
    assert _rel(f[own], f0[own]) < tol
    assert np.all(f[3 * R.n_owned :] == 0.0)
    if kind != "periodic":
        assert _rel(f, _ref_force(R, u)) < tol


def test_stencil_equals_csr(dlsm_box, dlsm_plan):
    box, plan = dlsm_box, dlsm_plan
    st = S.stencil_plan_from_region(box, n_threads=2)
    if box.shear == "hybrid":
        # the volumetric particles beside the edges give rows of mixed classes (scalar outside a
        # uniform span) and one-sided shear shares, both in the stencil now
        assert st.lcell.size == np.unique(box.one_sided[0]).size > 0
        assert np.any(st.rspan[1:-1, 1:-1, 0] > 2)
    rng = np.random.default_rng(5)
    u = rng.standard_normal(box.n_dof) * 1e-6
    f_csr = _force(plan, u)
    f_st = np.zeros_like(u)
    st.internal_force(u, f_st)
    assert _rel(f_st, f_csr) < 1e-12
    assert _rel(f_st, _ref_force(box, u)) < 1e-12
    # the strain at any particles: pass A at those points, as the csr plan's of the same u
    pick = np.array([0, 5, box.n_particles // 2, box.n_particles - 1])
    eps = st.strain_at(st.to_grid(u), st.idx[pick])
    np.testing.assert_allclose(eps, plan.strain(pick), rtol=0, atol=1e-12 * np.abs(plan.strain()).max())
    # grid round trip and the grid update: ghosts stay zero
    U = st.to_grid(u)
    np.testing.assert_array_equal(st.from_grid(U).reshape(-1), u)
    F = st.field()
    st.force(U, F)
    V = st.field()
    A = st.to_grid(np.full(box.n_dof, 0.9))
    B = st.to_grid(np.full(box.n_dof, 1e-12))
    central_difference_update(U.reshape(-1), V.reshape(-1), F.reshape(-1), A.reshape(-1), B.reshape(-1), 1e-7)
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
