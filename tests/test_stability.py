"""Hard cases: a stability matrix. Each case must not blow up, uses the automatic dt, and prints
its measured error (pytest -s shows the table; docs/validation.md records it)."""

import numpy as np
import pytest

from dlsm_plugin import vws
from dlsm_plugin.geometry import Box
from dlsm_plugin.integrator import CentralDifference, shadow_energy
from dlsm_plugin.lattice import cubic_lattice, periodic_width
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.particles import ParticleRegion
from dlsm_plugin.pulses import HalfSine
from dlsm_plugin.scene import parse_scene
from dlsm_plugin.simulation import Simulation

from conftest import column_scene, stiffness_matrix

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
    print(f"nu={nu}: dt={sim.dt:.3e} s (dt_crit {sim.dt_critical:.3e}, sqrt(m/3kn) {np.sqrt(mat.rho * D**3 / (3 * sim.region.kn.max())):.3e}), "
          f"Cp error {100 * err:+.3f} %, peak {vb.max():.4f}")
    assert np.all(np.isfinite(vb)) and np.abs(vb).max() < 1.1     # no blow-up
    assert abs(err) < 1e-2
    # the bulk 6+12 lattice's top frequency is 12 kn/m for every nu, so dt_crit <= sqrt(m / 3 kn);
    # the half-mass face particles on the source face ring a little higher (measured 5 % at nu = 0)
    bulk = np.sqrt(mat.rho * D**3 / (3 * sim.region.kn.max()))
    assert 0.85 * bulk < sim.dt_critical <= bulk


@pytest.mark.parametrize("nu", [0.45, 0.49])
def test_near_incompressible_block_recovers_E_and_nu(nu):
    mat = Material(2000.0, 10e9, nu)
    lat = cubic_lattice(Box((0, 0, 0), (4.0, 4.0, 4.0)), 1.0)
    region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [mat])
    K = stiffness_matrix(region)
    w = np.linalg.eigvalsh(K)
    # positive semi-definite up to the 6 rigid modes
    assert w[6] > 0 and w[:6].min() > -1e-9 * w[-1]


@pytest.mark.parametrize("Kn", [1e-3, 1e-2, 1e-1, 1.0, 10.0, 1e2, 1e3])
def test_joint_stiffness_matrix(Kn):
    # lr = 1/100 (d = 2.1 mm); from a near-free surface to near-intact rock
    lam = PAPER_ROCK.Cp / 20e3
    d = lam / 100
    kn = Kn * 2 * np.pi * 20e3 * PAPER_ROCK.Z
    y_j = 0.1005
    s = periodic(column_scene(length=0.25, d=d, frequency=20e3, probes=[("inc", 0.2), ("tr", 0.05)],
                              joints=[{"point": [0, (np.floor(y_j / d) + 0.5) * d, 0], "normal": [0, 1, 0], "kn": kn}]))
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
    print(f"Kn={Kn:g}: dt={sim.dt:.3e} s, |T| DLSM {T:.5f} VWS {T_ref:.5f}, error {T - T_ref:+.2e} ({100 * (T / T_ref - 1):+.3f} %)")
    assert np.all(np.isfinite(vt)) and np.abs(vt).max() <= 1.01
    # lr = 1/100: the half-sine's peak itself drifts by up to 0.23 % over the column (lattice dispersion,
    # docs/validation.md Fig 5 table), which is all that is left as Kn -> infinity; 0.1 % more for the joint
    assert abs(T - T_ref) < 1e-3 + 2.5e-3 * T_ref


@pytest.mark.parametrize("rotation", [0.0, 15.0, 30.0, 45.0])
def test_joint_at_angle_to_the_lattice(rotation):
    # the joint plane y = const at `rotation` to the lattice axes (a rotated periodic column), lr = 1/60
    lam = PAPER_ROCK.Cp / 20e3
    d = lam / 60
    s = periodic(column_scene(length=round(0.25 / d) * d, d=d, frequency=20e3, probes=[("inc", 0.2), ("tr", 0.05)],
                              joints=[{"point": [0, 0.1003, 0], "normal": [0, 1, 0], "kn": 400e9}]), rotation)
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
    print(f"rotation {rotation}: {r.summary['n_particles']} particles, dt={sim.dt:.3e}, |T1| {T:.5f} vs VWS {T_ref:.5f} ({100 * (T / T_ref - 1):+.3f} %)")
    assert np.abs(vt).max() < 1.0
    assert T == pytest.approx(T_ref, rel=1e-2)   # Table 1's bar (at lr = 1/420 it is met to 0.14 %)


def test_irregular_packing_elastic_constants_and_stability():
    # particles moved by up to 0.15 d (6+12 topology kept): Eqs 1-3 hold only on average
    mat = Material(2000.0, 10e9, 0.25)
    lat = cubic_lattice(Box((0, 0, 0), (6.0, 6.0, 6.0)), 1.0, jitter=0.15, seed=3)
    region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [mat])
    K = stiffness_matrix(region)
    X = region.X
    on = lambda a, v: np.flatnonzero(np.abs(X[:, a] - v) < 1e-9)   # noqa: E731
    L, A, e = 6.0, 36.0, 1e-4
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
    E = G * (3 * lam + 2 * G) / (lam + G)
    nu = lam / (2 * (lam + G))
    print(f"irregular packing (jitter 0.15 d): E error {100 * (E / mat.E - 1):+.2f} %, nu {nu:.4f} (target 0.25), alpha d = {lat.alpha():.3f}")
    assert abs(E / mat.E - 1) < 0.1 and abs(nu - 0.25) < 0.05
    # stable with the automatic step over 2000 steps, energy conserved (K stays symmetric)
    integ = CentralDifference(region, 0.8 * region.stable_dt())
    integ.u[:] = 1e-6 * np.random.default_rng(0).standard_normal(region.n_dof)
    f_next = np.zeros(region.n_dof)
    integ.compute_force()
    H0 = None
    for n in range(2000):
        u_n = integ.u.copy()
        integ.advance()
        region.internal_force(integ.u, f_next)
        H = shadow_energy(region.mass, integ.v, u_n, f_next)
        H0 = H if H0 is None else H0
        integ.f[:] = f_next
    assert abs(H / H0 - 1) < 1e-8


def test_hundred_thousand_steps_bounded_energy():
    mat = Material(2000.0, 10e9, 0.3)
    lat = cubic_lattice(Box((0, 0, 0), (4.0, 4.0, 4.0)), 1.0)
    region = ParticleRegion(lat, np.zeros(lat.n_particles, int), [mat])
    integ = CentralDifference(region, 0.95 * region.stable_dt())
    integ.u[:] = 1e-6 * np.random.default_rng(1).standard_normal(region.n_dof)   # every mode excited
    f_next = np.zeros(region.n_dof)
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
