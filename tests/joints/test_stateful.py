"""Joint laws with state (joints/kernels.py joint_plane_forces, joints/pairs.py StatefulBonds):
the series law, the return mapping, tension and breakage, both entries of a bond, the linear limit."""

import math

import numpy as np
import pytest

from dlsm_plugin.joints.kernels import series_stress
from dlsm_plugin.joints.pairs import linear_joints
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region

from tests.support import column_scene

D = 1e-3
Y_JOINT = 0.0105  # halfway between lattice planes
M, G = PAPER_ROCK.p_modulus, PAPER_ROCK.G


def _scene(law: dict, probes=(), length=0.02, sigma=None, width=1):
    joint = {"point": [0.0, Y_JOINT, 0.0], "normal": [0.0, 1.0, 0.0], "name": "j", **law}
    s = column_scene(length=length, width_cells=width, d=D, joints=[joint])
    s["boundaries"].update({f"{a}{e}": "periodic" for a in "xz" for e in ("min", "max")})
    s["probes"] = [dict(p) for p in probes]
    if sigma is not None:
        s["initial_stress"] = {"sigma": list(sigma)}
    return s


def _region(law: dict, **kw):
    return build_region(parse_scene(_scene(law, **kw)))


def _forces(region, u):
    f = np.zeros_like(u)
    region.pairs.add_forces(u, f)
    return f


def _shift(region, du: np.ndarray) -> np.ndarray:
    """u with the particles above the joint displaced by du (3,) (periodic images as their masters)."""
    u = np.zeros((region.n_particles, 3))
    u[region.X[:, 1] > Y_JOINT] = du
    return u


def test_series_stress_solves_joint_plus_rock_layer():
    # the root of c = sigma dm / (kn dm + sigma) + sigma r (Barton-Bandis joint in series with the
    # rock layer l*/M): residual at round-off (1e-15 relative) from closures of 1e-9 dm, where the
    # law is linear, to 1e4 dm, where the rock layer takes nearly all of it
    rng = np.random.default_rng(0)
    for _ in range(400):
        kn = 10 ** rng.uniform(9, 14)
        dm = 10 ** rng.uniform(-7, -3)
        r = 10 ** rng.uniform(-14, -9)
        c = dm * 10 ** rng.uniform(-9, 4)
        sigma = series_stress(c, kn, dm, r)
        delta = sigma * dm / (kn * dm + sigma)
        assert sigma > 0 and delta < dm
        assert abs(delta + sigma * r - c) <= 4e-15 * c, (kn, dm, r, c)
    assert series_stress(2e-6, 1e12, math.inf, 1e-13) == pytest.approx(2e-6 / (1e-12 + 1e-13), rel=1e-15)


def test_linear_law_on_the_state_kernel_is_the_linear_kernel():
    # a joint probe makes a linear joint keep state: the same springs, the same forces to round-off
    # (the state kernel adds sigma A_b = c / (1/kn + l*/M) A_b where the linear one adds kn_b du.n)
    law = {"kn": 3e11, "ks": 1e11}
    plain = _region(law)
    tracked = _region(law, probes=[{"name": "jp", "joint": "j"}])
    assert not plain.pairs.groups and tracked.pairs.groups
    assert np.array_equal(plain.pairs.kn, tracked.pairs.kn) and np.array_equal(plain.pairs.ks, tracked.pairs.ks)
    u = np.random.default_rng(1).standard_normal((plain.n_particles, 3)) * 1e-6
    u[plain.n_owned :] = u[plain.ghost_master]
    a, b = _forces(plain, u), _forces(tracked, u)
    assert np.abs(a - b).max() <= 1e-14 * np.abs(a).max()


@pytest.mark.parametrize(
    "law",
    [
        {"law": "barton-bandis", "kn": 3e11, "max_closure": 2e-6, "tensile_strength": 1e4},
        {"law": "coulomb", "kn": 3e11, "ks": 2e11, "friction_angle_deg": 30.0, "cohesion": 1e4},
    ],
)
def test_both_entries_of_a_bond_keep_one_state(law):
    # a bond's two entries (one in each end's row) see -du and the opposite side: the same closure
    # and slip to the bit, and forces equal and opposite, through loading, slip and unloading
    R = _region(law, width=2)
    g = R.pairs.groups[0]
    key = {(int(i), int(j)): e for e, (i, j) in enumerate(zip(g.i, R.pairs.partners(R.ghost_master, R.n_owned, g.j)))}
    mate = np.array([key[(int(j), int(i))] for i, j in zip(g.i, R.pairs.partners(R.ghost_master, R.n_owned, g.j))])
    rng = np.random.default_rng(2)
    u = np.zeros((R.n_particles, 3))
    for step in range(60):
        u[: R.n_owned] += 2e-8 * rng.standard_normal((R.n_owned, 3)) + 1e-8 * np.sin(step / 6) * np.array([1, -1, 0.5])
        u[R.n_owned :] = u[R.ghost_master]
        f = _forces(R, u)
        assert np.array_equal(g.state, g.state[mate])
        # equal and opposite: the joint's forces on the owned particles sum to zero (round-off)
        assert np.abs(f[: R.n_owned].sum(axis=0)).max() <= 1e-12 * np.abs(f).max()
    assert g.state[:, 1:4].any() or g.state[:, 9].any()  # it slipped (or broke) on the way


@pytest.mark.parametrize("psi", [0.0, 15.0])
def test_coulomb_return_mapping(psi):
    # shear the upper half back and forth: |tau| never exceeds c + sigma_n tan(phi), every slip
    # increment has the sign of tau, the dissipation never decreases, and a second call at the
    # same u changes nothing. Dilating (walls held): sigma_n rises by tan(psi) per unit slip path
    # times the series stiffness of joint and rock layer. Energy: the work done on the joint
    # (trapezoidal in the imposed displacement, exact for these piecewise linear laws) is what it
    # stores plus what it dissipated, to round-off: slip creates no energy
    c, phi, kn = 2e5, 35.0, 5e11
    sigma0 = 1e6
    R = _region(
        {"law": "coulomb", "kn": kn, "ks": 2e11, "friction_angle_deg": phi, "cohesion": c, "dilation_angle_deg": psi},
        sigma=[0.0, -sigma0, 0.0, 0.0, 0.0, 0.0],
    )
    g = R.pairs.groups[0]
    no = R.n_owned
    tphi, tpsi = math.tan(math.radians(phi)), math.tan(math.radians(psi))
    path = np.concatenate([np.linspace(0, 4e-5, 40), np.linspace(4e-5, -3e-5, 70), np.linspace(-3e-5, 1e-5, 40)])
    stored0 = R.pairs.energy(no)[0]
    u_old, f_old = _shift(R, np.zeros(3)), _forces(R, _shift(R, np.zeros(3)))
    slip_old, diss_old = g.state[:, 1].copy(), g.state[:, 8].copy()
    work, slipped = 0.0, False
    for x in path[1:]:
        u = _shift(R, np.array([x, 0.0, 0.0]))
        f = _forces(R, u)
        work -= 0.5 * float(np.sum((f_old + f)[:no] * (u - u_old)[:no]))
        tau, slip, sigma = g.state[:, 5], g.state[:, 1], g.state[:, 4]
        k_n = 1.0 / (1.0 / kn + g.rock_n)
        assert np.allclose(sigma, sigma0 + k_n * tpsi * g.state[:, 10], rtol=1e-12)
        assert np.all(np.abs(tau) <= (c + sigma * tphi) * (1 + 1e-12))
        ds = slip - slip_old
        assert np.all(ds * tau >= 0.0) and np.all(g.state[:, 8] >= diss_old)
        slipped |= bool(np.any(ds != 0))
        before = g.state.copy()
        _forces(R, u)
        assert np.allclose(g.state, before, rtol=1e-12, atol=1e-20)
        u_old, f_old, slip_old, diss_old = u, f, slip.copy(), g.state[:, 8].copy()
    stored, dissipated = R.pairs.energy(no)
    assert slipped and dissipated > 0.3 * work
    assert work == pytest.approx(stored - stored0 + dissipated, rel=1e-9)
    assert (psi == 0.0) == (g.state[:, 4].max() <= sigma0 * (1 + 1e-12))


def test_barton_bandis_closure_tension_and_breaking():
    dm, kn, T = 2e-6, 3e11, 2e5
    R = _region({"law": "barton-bandis", "kn": kn, "max_closure": dm, "tensile_strength": T})
    g = R.pairs.groups[0]
    # closing by 50 max_closures: the rock layer takes the rest, the joint stays short of max_closure
    for x in np.linspace(0, -1e-4, 30):
        _forces(R, _shift(R, np.array([0.0, x, 0.0])))
        assert np.all(g.state[:, 0] < dm) and np.all(g.state[:, 4] >= 0)
    assert g.state[:, 0].max() > 0.99 * dm
    # opening: linear (kn) tension up to T, then it breaks: no tension, T^2 / (2 kn) dissipated
    _forces(R, _shift(R, np.array([0.0, 0.5 * T / kn, 0.0])))
    sigma = g.state[:, 4]
    assert np.all(sigma < 0) and np.all(sigma > -T) and not g.state[:, 9].any()
    s_old = sigma.copy()
    _forces(R, _shift(R, np.array([0.0, 2.0 * T / kn, 0.0])))
    assert np.all(g.state[:, 4] == 0.0) and np.all(g.state[:, 9] == 1.0)
    # the bond's stored tension is lost, as the trapezoid over the break step counts it: sigma_old c / 2
    # (c the bond closure after it), more than the joint's own sigma_old^2 / (2 kn)
    assert g.state[:, 8] == pytest.approx(0.5 * s_old * (-2.0 * T / kn), rel=1e-12)
    assert np.all(g.state[:, 8] > 0.5 * (T / 2) ** 2 / kn)
    _forces(R, _shift(R, np.array([0.0, 0.5 * T / kn, 0.0])))  # broken: no tension from then on
    assert np.all(g.state[:, 4] == 0.0)
    _forces(R, _shift(R, np.array([0.0, -1e-7, 0.0])))  # it still closes
    assert np.all(g.state[:, 4] > 0.0)


def test_barton_bandis_without_tensile_strength_carries_no_tension():
    R = _region({"law": "barton-bandis", "kn": 3e11, "max_closure": 2e-6})
    g = R.pairs.groups[0]
    f = _forces(R, _shift(R, np.array([0.0, 1e-7, 0.0])))
    assert np.all(g.state[:, 4] == 0.0) and np.all(f == 0.0) and np.all(g.state[:, 8] == 0.0)


def test_state_groups_are_linear_at_their_stiffest_for_the_critical_step():
    # Barton-Bandis stiffens without bound: its cut bonds count as the rock layer alone (kn -> inf
    # in the series form, A_b M / l*), and within linear_joints no state changes
    R = _region({"law": "barton-bandis", "kn": 3e11, "max_closure": 2e-6})
    g = R.pairs.groups[0]
    lstar = D  # aligned lattice, joint normal y: every cut bond spans one plane
    assert np.allclose(R.pairs.kn, g.area * M / lstar, rtol=1e-12)
    u = _shift(R, np.array([0.0, 1e-7, 0.0]))
    with linear_joints(R):
        f = _forces(R, u)
    assert np.all(g.state[:, 4] == 0.0)  # untouched
    assert np.abs(f).max() > 0  # the linear spring of the rock layer pulls back


def test_a_law_with_state_needs_its_own_cut_bonds():
    # two joints closer than d cut the same bonds: linear ones add their compliances in series,
    # a law with state cannot share its bonds: refused naming the joint
    from dlsm_plugin.errors import SceneError

    s = _scene({"kn": 3e11})
    s["joints"].append({"point": [0.0, Y_JOINT + 0.3 * D, 0.0], "normal": [0.0, 1.0, 0.0], "kn": 3e11})
    build_region(parse_scene(s))  # linear: fine
    s["joints"][1].update(law="barton-bandis", max_closure=1e-6)
    with pytest.raises(SceneError, match=r"joints\[1\] = .*cuts bonds that joints\[0\] cuts too"):
        build_region(parse_scene(s))
