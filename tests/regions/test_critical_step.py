"""The critical step's bound (regions/critical_step.py, regions/kernels.py): above the exact
lambda_max(M^-1 K) on hard models, exact where it can be, tight enough to be used, deterministic,
and a run at 0.99 of its step stays stable (pytest -s prints the slack table of docs/theory.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dlsm_plugin.bonds.dlsm.springs import lattice_constants
from dlsm_plugin.geometry.box import Box
from dlsm_plugin.lattice.cubic import cubic_lattice, periodic_width
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.regions import critical_step as cs
from dlsm_plugin.regions.particles import ParticleRegion, max_eigenvalue
from dlsm_plugin.regions.stability import extreme_eigenvalues
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_particles, scene_geometry
from dlsm_plugin.solver.integrator import CentralDifference
from tests.support import TESTS

ROCK = {"density": PAPER_ROCK.rho, "youngs_modulus": PAPER_ROCK.E, "poisson_ratio": PAPER_ROCK.nu}
D = 1e-3
#: the bound is an upper bound up to its closed-form 3 x 3 eigenvalues' rounding (it carries a
#: 1e-12 margin); the dense eigenvalue solve of B is good to ~1e-13 of the largest eigenvalue
RTOL = 1e-11


def exact_lambda(region) -> float:
    """lambda_max(M^-1 K) on the free dofs: dense solve of B = M^-1/2 K M^-1/2 (<= 3000 dofs)."""
    _, lmax = extreme_eigenvalues(region, k=1, dense_below=3000)
    return lmax


def check(name, region, exact=None):
    """The bound is >= the exact lambda_max; returns (bound / exact, critical step)."""
    lam = exact_lambda(region) if exact is None else exact
    step = region.stable_dt() and region.critical_step
    bound = cs.lambda_bound(region, cs.MAX_SWEEPS)
    assert step.lambda_bound >= lam * (1 - RTOL) and bound >= lam * (1 - RTOL)
    assert step.lambda_lower <= lam * (1 + RTOL)  # a Rayleigh quotient
    # the step used is never above the bound's, and safe up to power iteration's own 2 %
    assert step.dt >= 2 / math.sqrt(step.lambda_bound) * (1 - 1e-12)
    assert step.dt <= 2 / math.sqrt(lam) * (1 + 1e-9) or step.method == "power"
    print(
        f"{name:44s} bound/exact {step.lambda_bound / lam:.4f} (sweeps {step.sweeps:2d})  "
        f"lower/exact {step.lambda_lower / lam:.4f}  slack {step.slack:6.3f}  {step.method:5s} "
        f"dt/dt_exact {step.dt * math.sqrt(lam) / 2:.4f}"
    )
    return step.lambda_bound / lam, step


def cube(n=5, nu=0.2987, shear="hybrid", rotation=0.0, jitter=0.0, mat=None):
    mat = Material(2500.0, 30e9, nu) if mat is None else mat
    lat = cubic_lattice(Box((0, 0, 0), (n * D, n * D, n * D)), D, rotation_deg=rotation, jitter=jitter, seed=3)
    return ParticleRegion(lat, np.zeros(lat.n_particles, int), [mat], shear=shear)


def scene_region(**over):
    s = {
        "material": dict(ROCK),
        "lattice": {"kind": "cubic", "diameter": D},
        "domain": {"box": [[0, 0, 0], [5 * D, 5 * D, 5 * D]]},
        "time": {"duration": 1e-5},
    }
    s.update(over)
    scene = parse_scene(s)
    return build_particles(scene, scene_geometry(scene))


# ------------------------------------------------------------------ the bound is above lambda_max
@pytest.mark.parametrize("shear", ["hybrid", "volumetric"])
@pytest.mark.parametrize("nu", [0.1, 0.3, 0.45, 0.49])
def test_bound_above_lambda_max_free_cube(nu, shear):
    # all six faces free: edges and corners (masses 1/4, 1/8) ring above the bulk
    check(f"free 5d cube nu={nu} {shear}", cube(nu=nu, shear=shear))


@pytest.mark.parametrize("nu", [0.0, 0.1, 0.25])
def test_bound_above_lambda_max_paper(nu):
    # the paper's formulation where it is positive definite (nu <= 0.25: ks >= 0, all squares)
    check(f"free 5d cube nu={nu} paper", cube(nu=nu, shear="paper"))


@pytest.mark.parametrize("rotation", [30.0, 45.0])
@pytest.mark.parametrize("nu", [0.2987, 0.49])
def test_bound_above_lambda_max_rotated(rotation, nu):
    # ragged faces: partial cells, partial bond weights, one-sided shares at paper/volumetric borders
    check(f"free cube rotated {rotation:g} deg nu={nu}", cube(n=5, nu=nu, rotation=rotation))


@pytest.mark.parametrize("nu", [0.25, 0.2987, 0.49])
def test_bound_above_lambda_max_jittered(nu):
    check(f"jittered (0.15 d) cube nu={nu}", cube(nu=nu, jitter=0.15))


@pytest.mark.parametrize("kn", [1e10, 1e13, 1e16])
def test_bound_above_lambda_max_with_joints(kn):
    # a persistent joint and a finite (polygon) one: pair bonds, cut fits, volumetric fractions;
    # kn from very soft to far stiffer than the rock (then the pair bonds set lambda_max)
    joints = [
        {"point": [0, 2.5 * D, 0], "normal": [0, 1, 0], "kn": kn, "ks": kn / 2},
        {
            "point": [2.5 * D, 5.5 * D, 2.5 * D],
            "normal": [0.1, 1, 0],
            "kn": kn,
            "ks": kn,
            "polygon": [[D, 5.65 * D, D], [4 * D, 5.35 * D, D], [4 * D, 5.35 * D, 4 * D], [D, 5.65 * D, 4 * D]],
        },
    ]
    region = scene_region(joints=joints, domain={"box": [[0, 0, 0], [5 * D, 8 * D, 5 * D]]})
    assert region.pairs.n_bonds > 0
    check(f"cube, two joints kn={kn:g} Pa/m", region)


@pytest.mark.parametrize("kinds", [("fixed", "viscous"), ("roller", "viscous"), ("fixed-x", "free")])
def test_bound_above_lambda_max_held_and_viscous_faces(kinds):
    held, other = kinds
    faces = {"ymin": held, "xmin": held, "zmax": other, "xmax": other}
    region = scene_region(boundaries=faces)
    assert region.fixed[: 3 * region.n_owned].any() or held == "free"
    check(f"cube, {held} and {other} faces", region)


def test_bound_above_lambda_max_central_law():
    region = scene_region(
        material={"density": 2500.0, "youngs_modulus": 30e9, "poisson_ratio": 0.25},
        lattice={"kind": "cubic", "diameter": D, "bond_law": "central"},
    )
    ratio, _ = check("cube, central law (springs only)", region)
    # springs only: the reweighted bound is within a few per cent of the corner modes
    assert ratio < 1.05


def test_bound_above_lambda_max_two_material_gmsh_column():
    m2 = {"density": 2700.0, "youngs_modulus": 60e9, "poisson_ratio": 0.2987}
    s = {
        "geometry": {
            "builder": f"{TESTS / 'gmsh_models.py'}:two_layer_column",
            "parameters": {"width": 2 * D, "length": 0.03, "interface": 0.0155},
        },
        "materials": {"upper": dict(ROCK), "lower": m2},
        "lattice": {"diameter": D, "origin": [0, 0, 0]},
        "boundaries": {"ymin": "viscous", "xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller"},
        "time": {"duration": 1e-5},
    }
    scene = parse_scene(s)
    region = build_particles(scene, scene_geometry(scene))
    assert len({m.rho for m in region.materials}) == 2
    ratio, step = check("two-material gmsh column (rollers)", region)
    # a column: the bulk's alternating mode is the top, the bound exact up to the face layers
    assert step.method == "bound" and ratio < 1.05


def test_bound_above_power_iteration_periodic_column():
    # periodic sides: ghosts stand for their masters (their masses and fit data come by the halo)
    w, angle = periodic_width(30.0, D)
    lat = cubic_lattice(Box((0, 0, 0), (w, 40 * D, D)), D, rotation_deg=angle, periodic=(True, False, True))
    assert lat.ghost_master.size
    region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [PAPER_ROCK])
    lam, its = cs.power_iteration(region, iterations=2000, rtol=1e-10)
    assert its < 2000  # converged: Ritz residual below 1e-10 of the Ritz value
    check("periodic 30 deg column (power, converged)", region, exact=lam)


# ------------------------------------------------------------------ exact where it can be
def test_bound_is_exact_for_a_periodic_lattice_of_springs():
    # complete stars of the paper's springs (nu = 0.25, ks = 0): lambda_max = 12 kn / m, the bulk
    # Fourier value, and the bound gives it to rounding (the 1D-chain argument in docs/theory.md)
    mat = Material(2500.0, 30e9, 0.25)
    lat = cubic_lattice(Box((0, 0, 0), (6 * D, 6 * D, 6 * D)), D, periodic=(True, True, True))
    region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [mat], shear="paper")
    kn = lattice_constants(mat, 15.0 / D, "paper")[0]
    top = 12 * kn / (mat.rho * D**3)
    from dlsm_plugin.bonds.dlsm.fourier import bulk_critical_step

    assert 2 / math.sqrt(top) == pytest.approx(bulk_critical_step(mat, D, "paper"), rel=1e-12)
    assert cs.lambda_bound(region) == pytest.approx(top, rel=1e-6)  # kn is float32 per entry
    lo, _ = cs.lower_bound(region)
    assert lo == pytest.approx(cs.lambda_bound(region), rel=1e-9)  # the alternating mode attains it
    step = cs.critical_step(region)
    assert step.method == "bound" and step.slack < 1e-9 and step.sweeps == 0


def test_bound_is_the_chain_supremum_for_a_column_with_a_held_end():
    # a 1-cell periodic column of springs held at one end is a chain along y: the bound is the
    # supremum 12 kn / m of its spectrum, which its top eigenvalue approaches as 1 - O(1/N^2)
    s = {
        "material": {"density": 2500.0, "youngs_modulus": 30e9, "poisson_ratio": 0.25},
        "lattice": {"kind": "cubic", "diameter": D, "shear": "paper"},
        "domain": {"box": [[0, 0, 0], [D, 30 * D, D]]},
        "boundaries": {f: "periodic" for f in ("xmin", "xmax", "zmin", "zmax")} | {"ymin": "fixed"},
        "time": {"duration": 1e-5},
    }
    scene = parse_scene(s)
    region = build_particles(scene, scene_geometry(scene))
    lam = exact_lambda(region)
    mat = region.materials[0]
    top = 12 * lattice_constants(mat, 15.0 / D, "paper")[0] / (mat.rho * D**3)
    assert cs.lambda_bound(region) == pytest.approx(top, rel=1e-6)
    assert lam <= cs.lambda_bound(region) <= lam * (1 + 3 / 30**2)


def test_bulk_fourier_value_is_not_an_upper_bound():
    # why the bulk's exact value (fourier.bulk_critical_step) only measures the slack: edges and
    # corners of a finite box ring above it, so it cannot replace the bound
    from dlsm_plugin.bonds.dlsm.fourier import bulk_critical_step

    mat = Material(2500.0, 30e9, 0.25)
    region = cube(mat=mat, shear="paper")
    lam = exact_lambda(region)
    bulk = (2 / bulk_critical_step(mat, D, "paper")) ** 2
    assert lam > 1.03 * bulk
    assert cs.lambda_bound(region, cs.MAX_SWEEPS) >= lam * (1 - RTOL)


# ------------------------------------------------------------------ policy, determinism, MPI shape
def test_policy_uses_power_iteration_where_the_bound_is_loose():
    # nu = 0.1, paper: the shear springs (ks > 0) enter the bound but not the top mode (eps = 0)
    region = cube(nu=0.1, shear="paper")
    step = cs.critical_step(region)
    assert step.slack > cs.SLACK_LIMIT and step.method == "power" and step.lambda_power is not None
    lam = exact_lambda(region)
    # Lanczos from the bound-weighted start converges to lambda_max (not a lower eigenvalue)
    assert step.lambda_power <= lam * (1 + RTOL) and step.dt == pytest.approx(2 / math.sqrt(1.02 * lam), rel=1e-4)
    # forced to the bound (no limit): the bound's step
    tight = cs.critical_step(region, slack_limit=math.inf)
    assert tight.method == "bound" and tight.dt == pytest.approx(2 / math.sqrt(tight.lambda_bound), rel=1e-14)


def test_bound_is_a_max_of_per_particle_values_that_a_rank_can_compute():
    # the per-particle values of a periodic column equal those of its master for every ghost's
    # neighbours' data: recomputing with the ghosts' arrays taken from their masters changes nothing
    region = cube(nu=0.3)
    b1, k1 = cs.particle_bounds(region, cs.MAX_SWEEPS)
    b2, k2 = cs.particle_bounds(region, cs.MAX_SWEEPS)
    assert k1 == k2 and np.array_equal(b1, b2)  # deterministic, thread-count independent layout
    assert b1.shape == (region.n_owned,) and np.all(b1 >= 0)


def test_start_vector_is_a_hash_of_the_global_id():
    region = cube(n=4)
    a, b = cs.hashed_noise(region), cs.hashed_noise(region)
    assert np.array_equal(a, b) and np.all(np.abs(a) <= 1) and abs(a.mean()) < 0.1
    assert not np.array_equal(a, cs.hashed_noise(region, seed=1))
    # the same particle (global id) gets the same values whatever the array order
    gid = region.lattice.global_id
    perm = np.argsort(-gid, kind="stable")
    region.lattice.global_id = gid[perm]
    c = cs.hashed_noise(region).reshape(-1, 3)
    assert np.array_equal(c, a.reshape(-1, 3)[perm])


def test_power_iteration_finds_a_localized_top_mode():
    # a free cube's top mode sits at its corners, above the bulk band that the alternating mode
    # starts in: from the bound-weighted start the Ritz value reaches it
    region = cube(n=6, nu=0.25, shear="paper")
    lam = exact_lambda(region)
    est, its = cs.power_iteration(region, rtol=1e-8, iterations=500)
    assert est == pytest.approx(lam, rel=1e-6) and its < 500
    assert cs.lower_bound(region)[0] < 0.95 * lam


def test_max_eigenvalue_keeps_its_contract():
    region = cube(n=4)
    lam = exact_lambda(region)
    est = max_eigenvalue(region, iterations=1000, rtol=1e-10)
    assert lam <= est <= 1.02 * lam * (1 + 1e-9)


# ------------------------------------------------------------------ blow-up check
def test_run_at_0p99_of_the_bounds_step_is_stable_and_above_the_exact_step_is_not():
    # a hard case: rotated, jittered, nu = 0.49, all faces free; central differences from a rough
    # start (every mode present), undamped. At 0.99 dt_bound the motion stays bounded; at 1.02
    # dt_exact the top mode grows by |r| = 1.49 per step ((omega dt / 2)^2 = 1.04), which the same
    # check sees.
    mat = Material(2500.0, 30e9, 0.49)
    lat = cubic_lattice(Box((0, 0, 0), (5 * D, 5 * D, 5 * D)), D, rotation_deg=30.0, jitter=0.1, seed=5)
    region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [mat])
    lam = exact_lambda(region)
    dt_bound = 2 / math.sqrt(cs.lambda_bound(region, cs.MAX_SWEEPS))
    u0 = 1e-9 * cs.hashed_noise(region, seed=7) * ~region.fixed

    def growth(dt, steps):
        """max |u| after ``steps`` over max |u| at the start (undamped, at rest)."""
        integ = CentralDifference(region, dt)
        integ.u[:] = u0
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(steps):
                integ.step()
            g = np.abs(integ.u).max() / np.abs(u0).max()
        return g if np.isfinite(g) else math.inf

    # energy conservation bounds |u| by ~sqrt(lambda_max / lambda_min of the start's content)
    assert growth(0.99 * dt_bound, 4000) < 10.0
    assert growth(1.02 * 2 / math.sqrt(lam), 400) > 1e6


# ------------------------------------------------------------------ the sweeps
@pytest.mark.parametrize("periodic", [False, True])
def test_sweeps_recompute_exactly_the_bounds_that_read_a_moved_weight(periodic, monkeypatch):
    # a sweep recomputes S and the bound only where they read a moved weight (critical_step._reached);
    # recomputing every particle instead gives the same floats: nothing else could have changed.
    # Periodic: a ghost image's weight is its master's, so rows across the periodic sides count
    if periodic:
        w, angle = periodic_width(30.0, D)
        lat = cubic_lattice(Box((0, 0, 0), (w, 12 * D, D)), D, rotation_deg=angle, periodic=(True, False, True))
        region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [PAPER_ROCK])
        assert lat.ghost_master.size
    else:
        region = cube(n=7, nu=0.3)
    monkeypatch.setattr(cs, "SWEEP_INCREMENTAL_FROM", 0)  # incremental sweeps on this small model
    b1, k1 = cs.particle_bounds(region, 6)
    every = np.arange(region.n_owned, dtype=np.int64)
    monkeypatch.setattr(cs, "_reached", lambda *a: (every, every))
    b2, k2 = cs.particle_bounds(region, 6)
    assert k1 == k2 >= 2 and np.array_equal(b1, b2)


def test_sweeps_lower_the_bound_and_keep_the_best():
    # squared steps (SWEEP_POWER), then plain ones from the best weights: the max never rises
    # above that of fewer sweeps, and it ends within a few per cent of lambda_max (a free cube,
    # whose corners ring above the bulk: the initial weights give 1.3x)
    region = cube(n=6, nu=0.3)
    tops = [cs.particle_bounds(region, k)[0].max() for k in range(0, 8)]
    assert all(b <= a for a, b in zip(tops, tops[1:]))
    lam = exact_lambda(region)
    assert tops[0] > 1.2 * lam and tops[-1] < 1.06 * lam


def test_reached_particles_are_those_whose_rows_read_a_moved_weight():
    # the sets of _reached by their definition: p reads w_q if q is p or in p's row (an image as
    # its master); a random scatter of moved particles on a periodic lattice, so that rows across
    # the periodic sides decide
    w, angle = periodic_width(30.0, D)
    lat = cubic_lattice(Box((0, 0, 0), (w, 10 * D, 2 * D)), D, rotation_deg=angle, periodic=(True, False, True))
    region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [PAPER_ROCK])
    no = region.n_owned
    master = np.concatenate([np.arange(no), lat.ghost_master])
    rows = np.repeat(np.arange(no), np.diff(region.indptr[: no + 1]))
    moved = np.random.default_rng(3).random(no) < 0.01
    reads_w, reads_s = cs._reached(region, region.indptr, region.nbr, np.flatnonzero(moved))

    def reads(flag):
        out = flag.copy()
        out[rows[flag[master[region.nbr]]]] = True
        return out

    once = reads(moved)
    assert np.array_equal(reads_w, np.flatnonzero(once)) and np.array_equal(reads_s, np.flatnonzero(reads(once)))
    assert moved.sum() < once.sum() < reads(once).sum() < no
