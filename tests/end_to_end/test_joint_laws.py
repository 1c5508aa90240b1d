"""Joint laws with state in whole runs: the initial stress at rest, a dilating Coulomb joint, and a
third-party law with a kernel of its own (registered by name)."""

import math

import numpy as np
import pytest
from numba import njit

from dlsm_plugin import registry
from dlsm_plugin.joints.stateful import JOINT_PLANE, STATE_COLUMNS
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation

from tests.support import column_scene

D = 1e-3
SIGMA = [-1e6, -3e6, -2e6, 0.0, 0.0, 4e5]  # xx, yy, zz, yz, xz, xy (Pa)


def _column(joints, sigma=None, source=True, length=0.04, **kw):
    s = column_scene(length=length, d=D, joints=joints, probes=[("top", 0.03), ("bottom", 0.01)], **kw)
    s["boundaries"].update({f"{a}{e}": "periodic" for a in "xz" for e in ("min", "max")})
    s["boundaries"]["ymax"] = "viscous"
    if not source:
        del s["source"]
    if sigma is not None:
        s["initial_stress"] = {"sigma": list(sigma)}
    for j in joints:
        s["probes"].append({"name": f"state_{j['name']}", "joint": j["name"]})
    return s


def _joint(name, y, **law):
    return {"point": [0.0, y, 0.0], "normal": [0.0, 1.0, 0.0], "name": name, **law}


JOINTS = [
    _joint("bb", 0.0155, law="barton-bandis", kn=2e11, max_closure=5e-6),
    _joint("slip", 0.0255, law="coulomb", kn=3e11, ks=1e11, friction_angle_deg=30.0, cohesion=1e5),
]


def test_initial_stress_starts_at_rest():
    # superposition: the static field of the uniform stress is not stepped, so without a source
    # nothing moves (exactly: each joint bond's force at its initial state is subtracted bit for
    # bit), the joints start at sigma_n = -sigma_yy and tau = sigma_xy, the stress probes read the
    # initial stress, and the viscous ends keep it (they act on the motion alone)
    sim = Simulation(parse_scene(_column(JOINTS, SIGMA, source=False)))
    r = sim.run(progress=False)
    assert r.summary["n_steps"] > 100
    assert not np.any(sim.integrator.u) and not np.any(sim.integrator.v)
    for name in ("top", "bottom"):
        assert np.array_equal(r.probes[name]["stress"], np.tile(SIGMA, (len(r.time), 1)))
    for j in ("bb", "slip"):
        st = r.probes[f"state_{j}"]
        assert st["normal_stress"] == pytest.approx(3e6, rel=1e-12)
        assert st["shear_stress"][:, 0] == pytest.approx(4e5, rel=1e-12)
        assert np.all(st["slip"] == 0.0) and np.all(st["dissipated"] == 0.0)
    # the Barton-Bandis joint starts closed by sigma_n dm / (kn dm + sigma_n)
    assert r.probes["state_bb"]["closure"] == pytest.approx(3e6 * 5e-6 / (2e11 * 5e-6 + 3e6), rel=1e-12)


def test_a_pulse_on_preloaded_joints_slips_and_closes(tmp_path):
    # the same model with a 2 m/s S pulse (shear stress 9.5 MPa against a strength of
    # 0.1 + 3 tan 30 = 1.83 MPa): the Coulomb joint slips along the polarisation and dissipates,
    # never beyond its strength; the Barton-Bandis joint keeps its shear linear and its preload.
    # probes.h5 holds the joint probes' quantities with units; dlsm plot draws them
    import h5py

    from dlsm_plugin.io.plots import plot_probes
    from dlsm_plugin.solver.simulation import write_run

    s = _column(JOINTS, SIGMA)
    s["source"].update(amplitude=2.0, polarization=[1.0, 0.0, 0.0])
    scene = parse_scene(s)
    r = Simulation(scene).run(progress=False)
    write_run(r, tmp_path, scene)
    with h5py.File(tmp_path / "probes.h5") as h5:
        g = h5["probes/state_slip"]
        assert g["slip"].shape == (len(r.time), 3) and g["slip"].attrs["units"] == "m"
        assert g["dissipated"].attrs["units"] == "J/m^2" and "velocity" not in g
    assert plot_probes(tmp_path / "probes.h5", tmp_path / "v.png").stat().st_size > 5_000  # point probes only
    assert plot_probes(tmp_path / "probes.h5", tmp_path / "s.png", quantity="slip").stat().st_size > 5_000
    assert plot_probes(tmp_path / "probes.h5", tmp_path / "c.png", quantity="closure").stat().st_size > 5_000
    st = r.probes["state_slip"]
    S = 1e5 + 3e6 * math.tan(math.radians(30.0))
    tau = np.linalg.norm(st["shear_stress"], axis=1)
    assert tau.max() <= S * (1 + 1e-9) and tau.max() > 0.99 * S
    assert st["slip"][-1, 0] > 1e-6 and np.all(np.diff(st["dissipated"]) >= 0) and st["dissipated"][-1] > 0
    assert r.probes["state_bb"]["slip"].max() == 0.0


def test_dilation_radiates_the_p_waves_of_the_opening():
    # a normally stiff joint that dilates by tan(psi) per unit slip opens at tan(psi) |dw_s/dt|:
    # each side moves away at half of it, a P wave of velocity tan(psi) |dw_s/dt| / 2 ahead of
    # the S wave (analytic.coulomb_s, docstring). kn = 100 M/d: the joint takes ~1 % of the opening.
    psi = 10.0
    M = PAPER_ROCK.p_modulus
    j = _joint("dil", 0.0405, law="coulomb", kn=100 * M / D, ks=1e11, friction_angle_deg=20.0, dilation_angle_deg=psi)
    s = _column([j], [0.0, -2e6, 0.0, 0.0, 0.0, 0.0], length=0.08)
    s["source"].update(amplitude=2.0, polarization=[1.0, 0.0, 0.0])
    s["probes"] = [{"name": "below", "point": [0.0, 0.0305, 0.0], "average": "plane"}, s["probes"][-1]]
    r = Simulation(parse_scene(s)).run(progress=False)
    slip = r.probes["state_dil"]["slip"][:, 0]
    rate = np.gradient(slip, r.time)
    v_open = 0.5 * math.tan(math.radians(psi)) * np.abs(rate)
    v_p = -r.probes["below"]["velocity"][:, 1]  # away from the joint (-y below it); the S wave moves along x
    assert v_open.max() > 0.05 and slip[-1] > 1e-6
    # the peak of the radiated P pulse: the kinematic estimate less the joint's share of the
    # opening (~1 %) and the lattice's dispersion (measured: 0.3 % above)
    assert v_p.max() == pytest.approx(v_open.max(), rel=0.02)
    # the normal stress rises by the P waves' Z v (measured 1.34 MPa for 0.151 m/s)
    rise = r.probes["state_dil"]["normal_stress"].max() - 2e6
    assert rise == pytest.approx(PAPER_ROCK.Z * v_p.max(), rel=0.03)


# ------------------------------------------------------------------ a third-party law with state
@njit(cache=False)
def _no_tension_forces(u, pair_i, pair_j, normal, side, area, rock_n, rock_s, params, state, fref, f):
    """A linear joint that opens without tension (kn in compression only) and has linear shear:
    the kernel interface of joints.stateful, written outside the package."""
    for e in range(pair_i.shape[0]):
        i, j = pair_i[e], pair_j[e]
        d = u[j] - u[i]
        n = normal[e]
        dn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2]
        c = -side[e] * dn  # bond closure
        sigma = c / (1.0 / params[e, 0] + rock_n[e]) if c > 0 else 0.0
        k = 1.0 / (1.0 / params[e, 1] + rock_s[e])
        state[e, 0] = sigma / params[e, 0]
        state[e, 4] = sigma
        for a in range(3):
            t = side[e] * k * (d[a] - dn * n[a])
            state[e, 5 + a] = side[e] * t
            f[i, a] += area[e] * (-side[e] * sigma * n[a] + side[e] * state[e, 5 + a]) - fref[e, a]


class _NoTensionKernel:
    name = "no-tension"
    columns = STATE_COLUMNS
    force = staticmethod(_no_tension_forces)

    def initial_state(self, params, sigma_n, tau, rock_n, rock_s):
        return np.zeros((params.shape[0], len(self.columns)))


class NoTension:
    keys = ("kn", "ks")
    kernel = _NoTensionKernel()

    def __init__(self, kn, ks):
        self.kn, self.ks = kn, ks

    @classmethod
    def from_params(cls, table, key):
        return cls(float(table["kn"]), float(table["ks"]))

    def parameters(self):
        return (self.kn, self.ks)

    def stiffest(self):
        return self.kn, self.ks


@pytest.fixture
def no_tension():
    registry.register(registry.JOINT_LAWS, "no-tension", NoTension)
    yield
    registry.unregister(registry.JOINT_LAWS, "no-tension")


def test_a_plugin_law_with_its_own_kernel(no_tension):
    # registered by name, its kernel runs per step (the fused span calls the built-in one only)
    # and gives the built-in Barton-Bandis law's run with max_closure = 1e3 m (linear to 1e-8
    # over these closures) and no tensile strength
    def run(law):
        j = _joint("j", 0.0205, kn=5e11, ks=2e11, **law)
        return Simulation(parse_scene(_column([j], length=0.04))).run(progress=False)

    a = run({"law": "no-tension"})
    b = run({"law": "barton-bandis", "max_closure": 1e3})
    assert a.summary["stepping"] == "python" and b.summary["stepping"] == "fused"
    assert JOINT_PLANE is not NoTension.kernel
    for name in ("top", "bottom"):
        va, vb = a.probes[name]["velocity"], b.probes[name]["velocity"]
        assert np.abs(va - vb).max() <= 1e-7 * np.abs(vb).max()
    # the P pulse (compression first) closes the joint, its tail reflections open it
    closure = a.probes["state_j"]["closure"]
    assert closure.max() > 0 and np.all(a.probes["state_j"]["normal_stress"] >= 0)


def test_linear_joints_superpose_the_initial_stress(tmp_path):
    # linear rock and a linear joint: the motion does not depend on the initial stress (to
    # round-off: the tracked joint runs on the state kernel), the stress outputs are the initial
    # stress plus the motion's (1e-6 of it: the strains' round-off); a joint field and probe
    # make the linear joint keep state, whose closure is the probe's on every particle beside it
    # (equal bond areas in this aligned column)
    joints = [_joint("lin", 0.0205, kn=5e11, ks=2e11)]
    a = Simulation(parse_scene(_column([dict(j) for j in joints]))).run(progress=False)
    s = _column([dict(j) for j in joints], SIGMA)
    s["output"] = {"fields_every": 40, "fields": ["velocity", "joint_closure", "joint_slip"]}
    sim = Simulation(parse_scene(s))
    b = sim.run(progress=False, out=tmp_path)
    assert sim.region.pairs.groups  # tracked: on the state kernel
    for name in ("top", "bottom"):
        assert (
            np.abs(a.probes[name]["velocity"] - b.probes[name]["velocity"]).max()
            <= 1e-12 * np.abs(a.probes[name]["velocity"]).max()
        )
        assert np.allclose(b.probes[name]["stress"] - SIGMA, a.probes[name]["stress"], rtol=0, atol=1e-6 * 3e6)
    import h5py

    last = sorted((tmp_path / "fields").glob("step_*.h5"))[-1]
    step = int(last.stem.split("_")[1])
    with h5py.File(last) as h5:
        closure = h5["joint_closure"][()][:, 0]
    k = int(np.flatnonzero(np.isclose(b.time, step * sim.dt, rtol=0, atol=1e-3 * sim.dt))[0])
    beside = closure != 0.0
    assert beside.sum() == 2 and np.allclose(closure[beside], b.probes["state_lin"]["closure"][k], rtol=1e-12)
