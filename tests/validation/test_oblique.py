"""Oblique incidence (dlsm_plugin/validation/oblique_cases.py): the slab, the wave split, small runs.

The issue's figures (lr = 1/100, 0/30/60 deg) are in the validation suite (`dlsm validate`; the
quick suite's 0 and 30 deg in tests/validation/test_suite.py); these tests check the pieces and a
coarse run in seconds.
"""

import math

import numpy as np
import pytest

from dlsm_plugin.errors import SceneError
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation
from dlsm_plugin.validation import oblique_cases as oc

Cp, Cs = PAPER_ROCK.Cp, PAPER_ROCK.Cs
LR_COARSE = 1 / 40
D_COARSE = LR_COARSE * Cp / 20e3


def test_split_recovers_two_plane_waves():
    # v = a_P d_P + a_S d_S with d_P = -y and d_S = (cos g, -sin g), g = theta - theta_s (OBV-1):
    # the split is a 2x2 solve, exact to round-off for any two amplitudes
    theta = 40.0
    _, _, _, ths = oc.slownesses(theta)
    g = math.radians(theta) - ths
    rng = np.random.default_rng(1)
    aP, aS = rng.normal(size=50), rng.normal(size=50)
    v = np.zeros((50, 3))
    v[:, 0] = aS * math.cos(g)
    v[:, 1] = -aP - aS * math.sin(g)
    P, S = oc.split_velocity(v, theta)
    assert np.max(np.abs(P - aP)) < 1e-14 and np.max(np.abs(S - aS)) < 1e-14
    # Snell: the transmitted SV leaves at asin(Cs/Cp sin theta)
    assert ths == pytest.approx(math.asin(Cs / Cp * math.sin(math.radians(theta))), rel=1e-15)


@pytest.mark.parametrize("theta", [0.0, 30.0, 60.0])
def test_slab_reads_every_window_before_a_side_effect(theta):
    slab = oc.oblique_slab(theta, D_COARSE)
    assert np.all(oc.side_slack(slab) > 0.0)
    # the joint stays off the particle centres (the scene would be refused) and below the source
    n = slab.normal
    jp = np.array(slab.joint_point)
    i, j = np.meshgrid(np.arange(round(slab.width / slab.d) + 1), np.arange(round(slab.height / slab.d) + 1))
    s = (np.stack([i.ravel(), j.ravel()], 1) * slab.d - jp[:2]) @ n[:2]
    assert np.min(np.abs(s)) > 1e-6 * slab.d
    assert jp[1] + jp[0] * math.tan(math.radians(theta)) < slab.height
    # the probes: one incident before the joint, two lines of 41 behind it at about 10 and 20 d
    lines = {p.line: [] for p in slab.probes}
    for p in slab.probes:
        side = float((np.array(p.point) - jp) @ n)
        assert (side > 0) == (p.side == "incident")
        assert abs(side) == pytest.approx(p.distance, rel=1e-12)
        lines[p.line].append(p.distance / slab.d)
    assert len(lines[-1]) == 1 and len(lines[10]) == len(lines[20]) == 41
    # nearest particles: within sqrt(2)/2 d of the line's distance
    assert all(abs(x - k) <= 0.71 for k in (10, 20) for x in lines[k])


def test_side_bound_at_normal_incidence():
    # theta = 0: the joint y = y_j is met everywhere at (H - y_j)/Cp; a wave reflected by the bottom
    # reaches a probe at (x, y) no sooner than along the vertical, (H - y_j)/Cp + (y_j + y)/Cp,
    # i.e. (H + y)/Cp; the top's image gives (H - y_j)/Cp + (2H - y_j - y)/Cp
    slab = oc.oblique_slab(0.0, D_COARSE)
    p = next(q for q in slab.probes if q.line == 10)
    H, yj = slab.height, slab.joint_point[1]
    e = oc.edge_arrival(slab, [p.point])[0]
    assert e[3] == pytest.approx((H + p.point[1]) / Cp, rel=1e-12)
    assert e[2] == pytest.approx((3 * H - 2 * yj - p.point[1]) / Cp, rel=1e-12)


@pytest.mark.parametrize("theta", [-1.0, 90.0, float("nan")])
def test_slab_refuses_angles_outside_0_to_90(theta):
    with pytest.raises(SceneError, match="oblique.theta_deg"):
        oc.oblique_slab(theta, D_COARSE)


def _run(scene):
    r = Simulation(parse_scene(scene)).run(progress=False)
    assert r.failure is None
    return r


def test_rollers_keep_the_plane_wave():
    # Without a joint the slab must carry the incident plane wave unchanged: a plane P wave along y
    # has u_x = 0 and sigma_xy = 0 on x = const, which the roller sides impose exactly; only the
    # lattice's face layer differs: |v_x| ~ 4e-4 beside a roller, spreading inward as the wave runs
    # along it (measured 2.6e-5 at 47 d from the xmax roller after 200 d of travel). Bound 1e-4 in
    # the read windows: 0.1 % of the 30 deg converted SV peak (0.11).
    slab = oc.oblique_slab(30.0, D_COARSE)
    scene = oc.oblique_scene(slab, 400e9, 400e9)
    del scene["joints"]
    r = _run(scene)
    for p in slab.probes:
        v = r.probes[p.name]["velocity"][r.time <= p.read_end]
        assert np.max(np.abs(v[:, 0])) < 1e-4, p.name
        assert np.max(-v[:, 1]) == pytest.approx(1.0, abs=1e-2)  # the pulse, within Fig 5's peak error at lr = 1/40


@pytest.mark.slow
def test_coarse_run_against_schoenberg():
    # lr = 1/40, 0 and 30 deg, kn = ks = 400 GPa/m, 10k and 32k particles, 4-8 s. The transmitted P is within
    # 0.5 % (measured -0.1 %); the converted SV has the reference's sign and, at this coarse lattice,
    # a peak 4.7-4.9 % low (-0.9 % at lr = 1/100, -0.3 % at 1/200: the suite): bound 2-8 %. At
    # normal incidence nothing converts: the lattice is symmetric about the wave's plane, so v_x
    # stays zero to round-off.
    rows = {}
    for theta in (0.0, 30.0):
        slab = oc.oblique_slab(theta, D_COARSE)
        r = _run(oc.oblique_scene(slab, 400e9, 400e9))
        rows[theta] = oc.oblique_transmission(r.time, r.probes, slab, 400e9, 400e9)["lines"]
    for line in rows[0.0]:
        assert abs(line["P_error"]) < 5e-3, line["P_error"]
        assert abs(line["S_error"]) < 1e-12, line["S_error"]
    for line in rows[30.0]:
        assert abs(line["P_error"]) < 5e-3, line["P_error"]
        assert line["S_ref"] > 0.1 and line["S_dlsm"] > 0.0
        assert -0.08 < line["S_error"] < -0.02, line["S_error"]
        # the waves arrive on time: the line's lag against the reference is under 2 us (the joint
        # lets SV out ~1 us late at this lr, 0.5 us at 1/100)
        assert abs(line["P_lag_s"]) < 2e-6 and abs(line["S_lag_s"]) < 2e-6
