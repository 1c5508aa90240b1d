"""Plane waves in intact rock: speeds, the transmitted pulse, absorbing faces, energy."""

import numpy as np
import pytest

from dlsm_plugin.solver.integrator import CentralDifference, shadow_energy
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region
from dlsm_plugin.solver.simulation import Simulation

from tests.support import column_scene

Cp, Cs = PAPER_ROCK.Cp, PAPER_ROCK.Cs


def _arrival(t, v):
    """Time of the pulse's energy centroid (robust to the lattice's small dispersive tail)."""
    w = v**2
    return float(np.sum(t * w) / np.sum(w))


@pytest.mark.parametrize("wave", ["P", "S"])
def test_wave_speed_within_half_percent(wave):
    # lambda = 60 d: the 6+12 lattice's group-velocity error is ~(k d)^2/8 = 0.14 %, below the 0.5 % bar
    d = 1e-3
    c = Cp if wave == "P" else Cs
    s = column_scene(length=0.3, d=d, frequency=c / (60 * d), probes=[("a", 0.25), ("b", 0.1)])
    if wave == "S":
        s["source"]["polarization"] = [1.0, 0.0, 0.0]
        s["boundaries"].update(xmin="fixed-yz", xmax="fixed-yz")
        s["time"]["duration"] = 0.3 / Cs + 60 * d / Cs
    r = Simulation(parse_scene(s)).run(progress=False)
    comp = 1 if wave == "P" else 0
    va, vb = r.probes["a"]["velocity"][:, comp], r.probes["b"]["velocity"][:, comp]
    speed = 0.15 / (_arrival(r.time, vb) - _arrival(r.time, va))
    assert speed == pytest.approx(c, rel=5e-3)


def test_intact_column_transmits_the_exact_pulse():
    # lambda = 100 d over 0.3 m = 3 wavelengths of travel: dispersion error ~ 1e-3 in L2 (see validation.md)
    d = 1e-3
    f = Cp / (100 * d)
    s = column_scene(length=0.4, d=d, frequency=f, probes=[("near", 0.35), ("far", 0.05)])
    r = Simulation(parse_scene(s)).run(progress=False)
    for name, y in (("near", 0.35), ("far", 0.05)):
        v = -r.probes[name]["velocity"][:, 1]
        exact = s_pulse(r.time - (0.4 - y) / Cp, f)
        l2 = np.linalg.norm(v - exact) / np.linalg.norm(exact)
        assert l2 < 0.02, (name, l2)
        assert abs(v.max() - 1.0) < 0.01, (name, v.max())


def s_pulse(t, f):
    return np.where((t >= 0) & (t <= 0.5 / f), np.sin(2 * np.pi * f * t), 0.0)


def test_viscous_boundary_reflects_under_2_percent():
    # A pulse of 20 d (the lower bound) hits the ymin dashpots. The reflection is what the
    # probe sees beyond a reference column twice as long (same probe distance from the source, no
    # bottom within the window), which removes the incident pulse and its dispersive tail.
    d = 1e-3
    f = Cp / (20 * d)
    window = 0.35 / Cp

    def probe(length, bottom):
        s = column_scene(
            length=length, d=d, frequency=f, probes=[("mid", length - 0.1)], duration=window, bottom=bottom
        )
        r = Simulation(parse_scene(s)).run(progress=False)
        return -r.probes["mid"]["velocity"][:, 1]

    reference = probe(0.4, "viscous")
    incident = np.abs(reference).max()
    for bottom, low, high in (("viscous", 0.0, 0.02), ("free", 0.9, 1.1)):
        reflected = np.abs(probe(0.2, bottom) - reference).max() / incident
        # a free bottom sends the whole pulse back: the measurement can tell the two apart
        assert low <= reflected < high, (bottom, reflected)


def test_closed_undamped_model_conserves_energy():
    # 8^3 block, free faces, no source, a smooth initial displacement; 10^4 steps at 0.8 dt_crit.
    s = column_scene(length=8e-3, width_cells=8, d=1e-3, bottom="free")
    s["boundaries"] = {}
    del s["source"]
    s["time"] = {"duration": 1.0, "safety": 0.8}
    scene = parse_scene(s)
    region = build_region(scene)
    dt = 0.8 * region.stable_dt()
    integ = CentralDifference(region, dt)
    X = region.X - region.X.mean(axis=0)
    bump = 1e-6 * np.exp(-np.sum(X**2, axis=1) / (3e-3) ** 2)
    integ.u[:] = (bump[:, None] * np.array([1.0, 0.5, -0.3])).ravel()
    f_next = np.zeros(region.n_dof)
    H, plain = np.zeros(10_000), np.zeros(10_000)
    integ.compute_force()
    for n in range(10_000):
        u_n, v_old, f_n = integ.u.copy(), integ.v.copy(), integ.f.copy()
        integ.advance()
        region.internal_force(integ.u, f_next)
        H[n] = shadow_energy(region.mass, integ.v, u_n, f_next)
        plain[n] = region.kinetic_energy(0.5 * (v_old + integ.v)) - 0.5 * float(np.dot(u_n, f_n))
        integ.f[:] = f_next
    # the discrete energy of central differences with a symmetric K: conserved to round-off
    # (the bar is 0.1 %; a non-symmetric shear law or a wrong update breaks it)
    assert np.abs(H / H[0] - 1).max() < 1e-3
    assert np.abs(H / H[0] - 1).max() < 1e-9
    # the plain energy KE(v[n]) + U(u[n]) oscillates by O((omega dt)^2) in the modes the bump excites,
    # but must not drift: its mean over the first and last 1000 steps agree within 0.1 %
    first, last = plain[:1000].mean(), plain[-1000:].mean()
    assert abs(last / first - 1) < 1e-3, (first, last)


def test_dt_above_critical_is_refused():
    from dlsm_plugin import SceneError

    s = column_scene(length=0.02, d=1e-3)
    s["time"]["dt"] = 1.0e-6  # d / Cp = 2.4e-7
    with pytest.raises(SceneError, match="critical step"):
        Simulation(parse_scene(s))
