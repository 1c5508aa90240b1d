"""Hard cases: a stability matrix. Each case must not blow up, uses the automatic dt, and prints
its measured error (pytest -s shows the table; docs/validation.md records it)."""

import numpy as np
import pytest

from dlsm_plugin.analytic import vws
from dlsm_plugin.geometry.box import Box
from dlsm_plugin.solver.integrator import CentralDifference, shadow_energy
from dlsm_plugin.lattice.cubic import cubic_lattice, periodic_width
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.regions.particles import ParticleRegion
from dlsm_plugin.sources.pulses import HalfSine
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation

from tests.support import column_scene, stiffness_matrix

D = 1e-3


def periodic(s, rotation=0.0):
    w, angle = periodic_width(rotation, D)
    s["lattice"]["rotation_deg"] = angle
    s["domain"]["box"][1][0] = w
    s["domain"]["box"][1][2] = D
    s["boundaries"].update(xmin="periodic", xmax="periodic", zmin="periodic", zmax="periodic")
    for p in s.get("probes", []):
        p["point"][0], p["point"][2] = 0.5 * w, 0.5 * D
    return s


def _arrival(t, v):
    w = v**2
    return float(np.sum(t * w) / np.sum(w))


@pytest.mark.parametrize("nu", [0.0, 0.1, 0.25, 0.3, 0.45, 0.49])
def test_poisson_ratio_matrix(nu):
    mat = Material(2500.0, 30e9, nu)
    # lambda = 60 d: the lattice's P phase-velocity error there is -0.16 % (nu = 0) ... +0.16 % (nu = 0.49)
    # (Fourier symbol of K along [010]); the pulse centroid moves at about the group velocity, ~3x that
    f = mat.Cp / (60 * D)
    s = periodic(column_scene(length=0.25, d=D, frequency=f, probes=[("a", 0.2), ("b", 0.05)]))
    s["material"] = {"density": mat.rho, "youngs_modulus": mat.E, "poisson_ratio": nu}
    s["time"]["duration"] = 0.25 / mat.Cp + 1.5 / f
    sim = Simulation(parse_scene(s))
    r = sim.run(progress=False)
    va, vb = -r.probes["a"]["velocity"][:, 1], -r.probes["b"]["velocity"][:, 1]
    speed = 0.15 / (_arrival(r.time, vb) - _arrival(r.time, va))
    err = speed / mat.Cp - 1
    print(
        f"nu={nu}: dt={sim.dt:.3e} s (dt_crit {sim.dt_critical:.3e}, sqrt(m/3kn) {np.sqrt(mat.rho * D**3 / (3 * sim.region.kn.max())):.3e}), "
        f"Cp error {100 * err:+.3f} %, peak {vb.max():.4f}"
    )
    assert np.all(np.isfinite(vb)) and np.abs(vb).max() < 1.1  # no blow-up
    assert abs(err) < 1e-2
    # dt_crit against the complete lattice's 2 / omega_max (Fourier symbol): the hybrid column is the
    # paper's lattice inside where nu <= 0.36 (certified) and volumetric at its two ends and above.
    # The half-mass face particles of the end faces ring higher: 5 % at nu = 0 (springs); at high nu
    # the volumetric face layer more, since its one-sided tr(eps) sees the face mode that the bulk's
    # central difference does not (measured dt_crit / bulk 0.76 at nu = 0.45, 0.71 at 0.49)
    from dlsm_plugin.bonds.dlsm.certificates import bulk_star_certified
    from dlsm_plugin.bonds.dlsm.fourier import bulk_critical_step

    forms = ["volumetric"] + (["paper"] if bulk_star_certified(mat)[0] else [])
    bulk = min(bulk_critical_step(mat, D, f) for f in forms)
    print(f"nu={nu}: dt_crit / bulk Fourier value {sim.dt_critical / bulk:.3f}")
    assert (0.85 if nu < 0.4 else 0.65) * bulk < sim.dt_critical <= 1.001 * bulk


def _block_moduli(region, L):
    """(E, nu) of a block [0, L]^3 from its static uniaxial-strain response (K solved densely)."""
    K = stiffness_matrix(region)
    X = region.X
    on = lambda a, v: np.flatnonzero(np.abs(X[:, a] - v) < 1e-9)  # noqa: E731
    A, e = L * L, 1e-4
    fixed = np.zeros(region.n_dof, bool)
    for a in range(3):
        fixed[3 * on(a, 0.0) + a] = fixed[3 * on(a, L) + a] = True
    up = np.zeros(region.n_dof)
    up[3 * on(1, L) + 1] = -e * L
    free = ~fixed
    u = up.copy()
    u[free] = np.linalg.solve(K[np.ix_(free, free)], -K[np.ix_(free, fixed)] @ up[fixed])
    R = K @ u
    Mm = -R[3 * on(1, L) + 1].sum() / A / e
    lam = -R[3 * on(0, L) + 0].sum() / A / e
    G = (Mm - lam) / 2
    return G * (3 * lam + 2 * G) / (lam + G), lam / (2 * (lam + G)), K


@pytest.mark.parametrize("shear", ["hybrid", "volumetric"])
@pytest.mark.parametrize("nu", [0.3, 0.45, 0.49])
def test_near_incompressible_block_recovers_E_and_nu(nu, shear):
    # a 5 d cube, uniaxial strain with rollers: the constrained modulus and the lateral stress give
    # lambda and G, hence E and nu. A uniform strain has exactly the energy of (E, nu) in the bulk
    # and at flat faces (boundary weights, per-particle shares); where paper particles meet
    # volumetric ones near edges and corners their one-sided fits spread the surface traction a
    # little differently, an O(d^2 / L^2) effect (measured at 5 d: E -1.4e-4 hybrid at nu = 0.3,
    # -1e-6 volumetric, -1.3e-5 at nu >= 0.45 where both are volumetric; nu within 2e-5)
    mat = Material(2000.0, 10e9, nu)
    lat = cubic_lattice(Box((0, 0, 0), (5.0, 5.0, 5.0)), 1.0)
    region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [mat], shear=shear)
    E, nu_m, K = _block_moduli(region, 5.0)
    print(f"nu = {nu}, {shear}: E {E / mat.E - 1:+.2e}, nu {nu_m - nu:+.2e}")
    assert E == pytest.approx(mat.E, rel=1e-3) and nu_m == pytest.approx(nu, abs=2e-4)
    w = np.linalg.eigvalsh(K)
    # positive semi-definite, free block: exactly 6 rigid modes at zero (round-off 1e-15 of the top)
    assert np.all(w[:6] > -1e-12 * w[-1]) and w[6] > 1e-6 * w[-1]


@pytest.mark.parametrize("Kn", [1e-3, 1e-2, 1e-1, 1.0, 10.0, 1e2, 1e3])
def test_joint_stiffness_matrix(Kn):
    # lr = 1/100 (d = 2.1 mm); from a near-free surface to near-intact rock
    lam = PAPER_ROCK.Cp / 20e3
    d = lam / 100
    kn = Kn * 2 * np.pi * 20e3 * PAPER_ROCK.Z
    y_j = 0.1005
    s = periodic(
        column_scene(
            length=0.25,
            d=d,
            frequency=20e3,
            probes=[("inc", 0.2), ("tr", 0.05)],
            joints=[{"point": [0, (np.floor(y_j / d) + 0.5) * d, 0], "normal": [0, 1, 0], "kn": kn}],
        )
    )
    s["domain"]["box"] = [[0, 0, 0], [d, round(0.25 / d) * d, d]]
    for p in s["probes"]:
        p["point"] = [d / 2, round(p["point"][1] / d) * d, d / 2]
    s["lattice"]["diameter"] = d
    s["time"]["duration"] = 0.25 / PAPER_ROCK.Cp + 50e-6
    sim = Simulation(parse_scene(s))
    r = sim.run(progress=False)
    t_inc = (0.05 + 0.05) / PAPER_ROCK.Cp + 25e-6
    vi = -r.probes["inc"]["velocity"][:, 1]
    vt = -r.probes["tr"]["velocity"][:, 1]
    T = vt.max() / vi[r.time < t_inc].max()
    ymax = s["domain"]["box"][1][1]
    yj = s["joints"][0]["point"][1]
    T_ref = vws.transmitted_transient(HalfSine(20e3), 1e-8, kn, [ymax - yj]).T
    print(
        f"Kn={Kn:g}: dt={sim.dt:.3e} s, |T| DLSM {T:.5f} VWS {T_ref:.5f}, error {T - T_ref:+.2e} ({100 * (T / T_ref - 1):+.3f} %)"
    )
    assert np.all(np.isfinite(vt)) and np.abs(vt).max() <= 1.01
    # lr = 1/100: the half-sine's peak itself drifts by up to 0.23 % over the column (lattice dispersion,
    # docs/validation.md Fig 5 table), which is all that is left as Kn -> infinity; 0.1 % more for the
    # joint. Relative at every Kn (T = 2e-3 at Kn = 1e-3)
    assert abs(T / T_ref - 1) < 3.5e-3


@pytest.mark.parametrize("rotation", [0.0, 15.0, 30.0, 45.0])
def test_joint_at_angle_to_the_lattice(rotation):
    # the joint plane y = const at `rotation` to the lattice axes (a rotated periodic column), lr = 1/60
    lam = PAPER_ROCK.Cp / 20e3
    d = lam / 60
    s = periodic(
        column_scene(
            length=round(0.25 / d) * d,
            d=d,
            frequency=20e3,
            probes=[("inc", 0.2), ("tr", 0.05)],
            joints=[{"point": [0, 0.1003, 0], "normal": [0, 1, 0], "kn": 400e9}],
        ),
        rotation,
    )
    s["lattice"]["diameter"] = d
    w, _ = periodic_width(rotation, d)
    s["domain"]["box"] = [[0, 0, 0], [w, round(0.25 / d) * d, d]]
    for p in s["probes"]:
        p["point"] = [w / 2, p["point"][1], d / 2]
    s["time"]["duration"] = 0.25 / PAPER_ROCK.Cp + 50e-6
    sim = Simulation(parse_scene(s))
    r = sim.run(progress=False)
    vi = -r.probes["inc"]["velocity"][:, 1]
    vt = -r.probes["tr"]["velocity"][:, 1]
    T = vt.max() / vi[r.time < 0.1 / PAPER_ROCK.Cp + 25e-6].max()
    T_ref = vws.transmitted_transient(HalfSine(20e3), 1e-8, 400e9, [s["domain"]["box"][1][1] - 0.1003]).T
    print(
        f"rotation {rotation}: {r.summary['n_particles']} particles, dt={sim.dt:.3e}, |T1| {T:.5f} vs VWS {T_ref:.5f} ({100 * (T / T_ref - 1):+.3f} %)"
    )
    assert np.abs(vt).max() < 1.0
    assert T == pytest.approx(T_ref, rel=1e-2)  # Table 1's bar (at lr = 1/420 it is met to 0.14 %)


@pytest.mark.parametrize("nu_target", [0.25, 0.3, 0.49])
def test_irregular_packing_elastic_constants_and_stability(nu_target):
    # particles moved by up to 0.15 d (6+12 topology kept): Eqs 1-3 hold only on average (measured
    # E -4.7 % at nu = 0.25); at nu > 0.25 the packing is volumetric (no exact lattice star to certify)
    mat = Material(2000.0, 10e9, nu_target)
    lat = cubic_lattice(Box((0, 0, 0), (6.0, 6.0, 6.0)), 1.0, jitter=0.15, seed=3)
    region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [mat])
    E, nu, K = _block_moduli(region, 6.0)
    print(
        f"irregular packing (jitter 0.15 d): E error {100 * (E / mat.E - 1):+.2f} %, nu {nu:.4f} (target {nu_target}), alpha d = {lat.alpha():.3f}"
    )
    assert abs(E / mat.E - 1) < 0.1 and abs(nu - nu_target) < 0.05
    assert np.linalg.eigvalsh(K)[0] > -1e-12 * np.abs(K).max()  # positive semi-definite
    # stable with the automatic step over 2000 steps, energy conserved (K stays symmetric)
    integ = CentralDifference(region, 0.8 * region.stable_dt())
    integ.u[:] = 1e-6 * np.random.default_rng(0).standard_normal(region.n_dof)
    f_next = np.zeros(region.n_dof)
    integ.compute_force()
    H0 = None
    for _ in range(2000):
        u_n = integ.u.copy()
        integ.advance()
        region.internal_force(integ.u, f_next)
        H = shadow_energy(region.mass, integ.v, u_n, f_next)
        H0 = H if H0 is None else H0
        integ.f[:] = f_next
    assert abs(H / H0 - 1) < 1e-8


@pytest.mark.slow
def test_hundred_thousand_steps_bounded_energy():
    mat = Material(2000.0, 10e9, 0.3)
    lat = cubic_lattice(Box((0, 0, 0), (4.0, 4.0, 4.0)), 1.0)
    region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [mat])
    integ = CentralDifference(region, 0.95 * region.stable_dt())
    integ.u[:] = 1e-6 * np.random.default_rng(1).standard_normal(region.n_dof)  # every mode excited
    integ.compute_force()
    Hs = []
    for n in range(100_000):
        u_n = integ.u.copy() if n % 1000 == 999 else None
        integ.advance()
        region.internal_force(integ.u, integ.f)
        if u_n is not None:
            Hs.append(shadow_energy(region.mass, integ.v, u_n, integ.f))
    Hs = np.array(Hs)
    print(f"1e5 steps at 0.95 dt_crit: energy drift {np.abs(Hs / Hs[0] - 1).max():.2e}")
    assert np.abs(Hs / Hs[0] - 1).max() < 1e-6


@pytest.mark.slow
def test_coupled_interface_at_h_4d_long_run():
    # FEM | DLSM | FEM intact roller column (coupling.studies.sandwich_column): Q1 hexes at h = 4 d
    # 40 d above and below a 40 d DLSM core, a 20 d half-sine of 1 m/s entering through ymax, viscous
    # ymin; the automatic step, run for 130 transit times (>= 2e4 steps)
    pytest.importorskip("dolfinx_solver")
    import time

    import numba

    from coupling.studies import _record, interface_reflection, reflection_ratios, sandwich_column

    t_start = time.perf_counter()
    threads = numba.get_num_threads()
    numba.set_num_threads(1)  # a small model on a shared 2-core machine (as tests/test_coupling.py)
    try:
        scene, times = sandwich_column(4, pulse_d=20.0, d=D)
        assert "dt" not in scene["time"]
        L = times["length"]
        scene["time"]["duration"] = 130 * L / PAPER_ROCK.Cp
        sim = Simulation(parse_scene(scene))
        R, integ, dt = sim.region, sim.integrator, sim.dt
        assert sim.n_steps >= 20_000 and dt == pytest.approx(0.8 * sim.dt_critical, rel=1e-12)
        # the energy a plane-wave source puts in: Z A int v_in^2 dt = Z A T / 2 (half-sine of duration T)
        T_pulse = 20.0 * D / PAPER_ROCK.Cp
        E_in = PAPER_ROCK.Z * (4 * D) ** 2 * T_pulse / 2
        f = np.zeros(R.n_dof)
        chunk = 10
        t_loop = time.perf_counter()
        rec, t_H, H = [], [], []
        v_max = 0.0
        while integ.step_index < sim.n_steps:
            rec.append(_record(integ, min(chunk, sim.n_steps - integ.step_index), sim.probes.P))
            v_max = max(v_max, float(np.abs(integ.v).max()))
            if not np.all(np.isfinite(integ.v)) or v_max > 1e3:
                break  # blown up: stop before overflow
            # shadow energy H[n-1/2] of the state (u[n], v[n-1/2]): u[n-1] = u[n] - dt v[n-1/2]
            R.internal_force(integ.u, f)
            H.append(shadow_energy(R.mass, integ.v, integ.u - dt * integ.v, f))
            t_H.append(integ.step_index * dt)
        t_loop = time.perf_counter() - t_loop
        v_top = np.concatenate(rec)[:, 0, 1]
        ref, _ = sandwich_column(4, pulse_d=20.0, d=D, all_fem=True)
        ref["time"]["dt"] = dt
        r0 = Simulation(parse_scene(ref)).run(progress=False)
        R1, R2 = reflection_ratios(dt * np.arange(v_top.size), v_top, r0.probes["top"]["velocity"][:, 1], times, D)
        long_pulse = interface_reflection(4, pulse_d=80.0, d=D)
    finally:
        numba.set_num_threads(threads)
    t_H, H = np.array(t_H), np.array(H) / E_in
    after = t_H > T_pulse + dt  # the source has stopped
    i_in = np.argmin(np.abs(t_H - 30 * D / PAPER_ROCK.Cp))  # pulse all in, not yet at the core (40 d down)
    wall = time.perf_counter() - t_start
    print(
        f"coupled h = 4 d: {integ.step_index} steps, dt={dt:.3e} s (dt_crit {sim.dt_critical:.3e}), "
        f"reflection FEM->DLSM {100 * R1:.2f} % DLSM->FEM {100 * R2:.2f} % (80 d pulse "
        f"{100 * long_pulse.R_fem_to_dlsm:.2f} % / {100 * long_pulse.R_dlsm_to_fem:.2f} %), max |v| {v_max:.4f} m/s, "
        f"energy/E_in {H[i_in]:.4f} (pulse in), {H[np.argmin(np.abs(t_H - 3 * L / PAPER_ROCK.Cp))]:.2e} (3 transits), "
        f"{H[-1]:.2e} (end), max rise {np.diff(H[after]).max():+.1e}; {wall:.1f} s ({t_loop:.1f} s long run)"
    )
    # no blow-up: the incident wave is 1 m/s; Q1 at h = 4 d carries the 20 d half-sine on only 5
    # elements and its dispersion makes the slope jumps ring, overshooting by 9-14 % (measured:
    # 8.7 % in this run's FEM layers checked at every step, 7.9 % sampled every 10 steps as here;
    # 14 % in the all-FEM column at its own step); the interfaces add at most their reflection
    # (< 6 %, below); 1.2 m/s covers both, a blow-up passes it by orders of magnitude
    assert integ.step_index == sim.n_steps and np.all(np.isfinite(v_top))
    assert v_max < 1.2 and np.abs(v_top).max() < 1.2
    # energy: the source face (traction 2 Z v_in, dashpot Z) puts into a face of impedance Z' the
    # share 4 Z Z' / (Z + Z')^2 <= 1 of the plane wave's Z A T / 2 (all of it when Z' = Z); the Q1
    # face's Z' differs from Z only at the pulse's high frequencies (measured 0.65 % short)
    assert 0.98 < H[i_in] < 1.0
    # then nothing feeds the system and the dashpots only take energy out: with the symmetric
    # coupled stiffness central differences change H only by -dt v.C v <= 0 (round-off of H: ~1e-13)
    assert np.diff(H[after]).max() < 1e-12
    # after 130 transits everything the plane wave carried has left through ymin and ymax; a
    # spurious reflection kept between the interfaces or sent back by a dashpot would hold
    # >= R^2 ~ 1e-3 of it. Left (measured 2e-9): lattice motion above the h = 4 d mesh's top
    # frequency, which the FEM cannot carry away (trapped in the core, it is hardly damped)
    assert H[-1] < 1e-6
    # spurious reflection: same density on both sides, so each Fourier component reflects by
    # roughly half the mismatch of the phase velocities, (1 - sin(kh/2) / (kh/2)) / 2 for lumped
    # Q1 along a plane-wave column (the lattice, a chain of planes 4x finer, is 16x closer to Cp):
    # 0.8 % at the half-sine's main wavelength (40 d = 10 h), 3.2 % at twice its frequency, 7 % at
    # three times, which its slope jumps still feed (spectrum ~ 1/f^2); the peak reflection is
    # that mix (measured 3.4 % / 3.7 %): 6 % bars an interface defect on top of it. A mismatch of
    # dispersion goes as (kh)^2: the 80 d pulse (kh 4x smaller) must reflect more than 4x less
    # (measured 0.4 %, 8-9x less), which a first-order defect of the interface (~ kh) would not
    assert R1 < 0.06 and R2 < 0.06
    assert long_pulse.R_fem_to_dlsm < R1 / 4 and long_pulse.R_dlsm_to_fem < R2 / 4
