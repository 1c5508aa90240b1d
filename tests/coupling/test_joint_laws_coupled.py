"""Joint laws with state and ``[initial_stress]`` on coupled scenes and gmsh surface joints
(coupling/joint_law_studies.py): coupled columns at rest under the initial stress, a linear joint's
pulse unchanged by it, a Coulomb joint in the particles of a ``[fem]`` column and a Barton-Bandis
joint on a gmsh surface (particles alone, and in a coupled gmsh column) against their exact references."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("dolfinx_solver")

from coupling.joint_law_studies import (  # noqa: E402
    KS_SUITE,
    coupled_coulomb_run,
    gmsh_barton_bandis_run,
    gmsh_barton_bandis_scene,
)
from coupling.studies import jointed_scene  # noqa: E402
from dlsm_plugin.scene.parse import parse_scene  # noqa: E402
from dlsm_plugin.solver.simulation import Simulation  # noqa: E402
from dlsm_plugin.validation import cases  # noqa: E402

pytestmark = pytest.mark.fem

SIGMA = [-1e6, -3e6, -2e6, 0.0, 0.0, 0.0]  # normal stresses: the roller sides carry them


def _at_rest(scene: dict):
    """Run ``scene`` without its source (ymax viscous) under SIGMA; the simulation and result."""
    scene = dict(scene, boundaries=dict(scene["boundaries"], ymax="viscous"), initial_stress={"sigma": SIGMA})
    del scene["source"]
    sim = Simulation(parse_scene(scene))
    return sim, sim.run(progress=False)


def test_coupled_box_column_under_initial_stress_stays_at_rest():
    # FE | particles with a preloaded Coulomb joint | FE: both regions are linear, the run steps the
    # motion from the static state, so nothing moves (exactly: no nonzero force is ever formed); the
    # FE probes (incident, transmitted) and a particle probe read the initial stress
    scene, info = jointed_scene(500e9, lr=1 / 50)
    scene["joints"][0].update(law="coulomb", friction_angle_deg=30.0)
    y = info["layout"].joints[0] + 2 * info["d"]
    scene["probes"].append({"name": "rock", "point": [info["d"] / 2, y, info["d"] / 2]})
    sim, r = _at_rest(scene)
    assert r.summary["coupled"] and r.summary["n_steps"] > 100 and sim.region.particles.pairs.groups
    assert not np.any(sim.integrator.u) and not np.any(sim.integrator.v)
    for name in ("incident", "transmitted", "rock"):
        assert np.array_equal(r.probes[name]["stress"], np.tile(SIGMA, (len(r.time), 1))), name
    g = sim.region.particles.pairs.groups[0]
    assert np.all(g.state[:, 4] == 3e6) and not np.any(g.state[:, 1:4])  # sigma_n = -sigma_yy, no slip


def test_coupled_gmsh_column_under_initial_stress_stays_at_rest():
    # [geometry] + [fem] volumes: gmsh tetrahedra beyond the particles, a Barton-Bandis joint on
    # the gmsh surface joint0 closed by its preload sigma_n dm / (kn dm + sigma_n)
    kn = cases.stiffness_for_Kn(0.2)
    scene, _ = gmsh_barton_bandis_scene(kn, 1e-5, 0.3, lr=1 / 50, coupled=True)
    joint = scene["joints"][0]
    joint.setdefault("name", "j")
    scene["probes"].append({"name": "state", "joint": joint["name"]})  # a joint probe on a coupled gmsh scene
    sim, r = _at_rest(scene)
    assert r.summary["coupled"] and r.summary["n_steps"] > 100
    assert not np.any(sim.integrator.u) and not np.any(sim.integrator.v)
    assert np.array_equal(r.probes["transmitted"]["stress"], np.tile(SIGMA, (len(r.time), 1)))
    g = sim.region.particles.pairs.groups[0]
    closure = 3e6 * 1e-5 / (kn * 1e-5 + 3e6)
    assert g.state[:, 0] == pytest.approx(closure, rel=1e-12)
    # the joint probe: the area-weighted means of the same state at every record
    assert r.probes["state"]["closure"] == pytest.approx(closure, rel=1e-12)
    assert r.probes["state"]["normal_stress"] == pytest.approx(3e6, rel=1e-12)


def test_a_linear_joint_transmits_the_same_pulse_under_initial_stress():
    # linear rock, FE and joint: the motion does not depend on the initial stress (superposition),
    # bit for bit here (the linear joint needs no state, the static field is never formed)
    scene, _ = jointed_scene(500e9, lr=1 / 50)
    a = Simulation(parse_scene(scene)).run(progress=False)
    b = Simulation(parse_scene(dict(scene, initial_stress={"sigma": SIGMA}))).run(progress=False)
    v = a.probes["transmitted"]["velocity"]
    assert np.abs(v).max() > 0.1
    assert np.array_equal(v, b.probes["transmitted"]["velocity"])
    assert np.allclose(b.probes["transmitted"]["stress"] - SIGMA, a.probes["transmitted"]["stress"], atol=1e-6 * 3e6)


def test_coulomb_joint_in_a_coupled_column_meets_its_reference(record_property):
    # the validation suite's Coulomb S joint (ks = 0.5 omega Zs, 30 deg, no cohesion, 1 m/s: 4.77
    # MPa) at lr = 1/100 in the particles of a [fem] column one d wide. At sigma_n = 10 MPa it
    # sticks: |T| within 0.5 % (measured -0.28 %, as the all-particle column of this width: the
    # held sides' lattice; the periodic box column -0.03 %), no slip. At 3 MPa it slips and caps
    # the transmitted stress at 1.73 MPa: the slip within 0.5 % (measured -0.16 %). The clipped
    # pulse's corners disperse: its peak rises by +1.06 % over the 45 d of particles to the
    # transmitted probe (margin 60 d; the periodic box column +0.54 %), by +3.2 % when 35 d of
    # those are FE (margin 10 d: lumped linear hexahedra of h = d disperse more), so the bar on the
    # slipping peak is 1.5 % with the probe in the particles
    stick = coupled_coulomb_run(KS_SUITE, 10e6)
    slip = coupled_coulomb_run(KS_SUITE, 3e6, margin_d=60)
    record_property("T_errors", [stick.T_error, slip.T_error])
    assert stick.summary["coupled"] and stick.summary["n_fem_nodes"] > 0
    assert stick.slip == 0.0 and stick.slip_ref == 0.0
    assert abs(stick.T_error) < 0.005, (stick.T, stick.T_ref)
    assert slip.slip == pytest.approx(slip.slip_ref, rel=5e-3)
    assert abs(slip.T_error) < 0.015, (slip.T, slip.T_ref)
    assert slip.T < 0.5 * stick.T  # the slipping joint transmits much less than the elastic one


@pytest.mark.parametrize("coupled, tol, tol_l2", [(False, 0.002, 0.002), (True, 0.005, 0.01)])
def test_barton_bandis_joint_on_a_gmsh_surface_meets_its_reference(coupled, tol, tol_l2, record_property):
    # Kn = 0.2, max_closure 10 um, 0.3 m/s (|T1| 0.715 against 0.495 linear), lr = 1/100, the
    # joint the gmsh surface joint0 across a 2 d roller column. All particles: the lattice's
    # dispersion at lr 1/100 (the periodic box column +0.052 %; measured +0.012 %, waveform L2
    # 0.055 %), bar 0.2 %. Particles 10 d around the joint, gmsh tetrahedra (d) beyond: the
    # coupling's bar 0.5 % (as the linear gmsh column's against VWS; measured +0.12 %, L2 0.30 %)
    r = gmsh_barton_bandis_run(cases.stiffness_for_Kn(0.2), 1e-5, 0.3, coupled=coupled)
    record_property("T_error", r.T_error)
    assert bool(r.summary.get("coupled")) == coupled
    assert abs(r.T_error) < tol, (r.T, r.T_ref)
    assert r.waveform_l2 < tol_l2


@pytest.mark.parametrize("law", ["linear", "coulomb"])
def test_joint_probe_in_a_coupled_column_reads_the_particle_only_joint(law):
    # a joint probe on a [fem] scene reads the joint's cut bonds in the particle core as the
    # particle model does: FE (Q1, h = d) above and below a 20 d particle core with the joint, and
    # the same column of particles alone. The FE regions carry the incident and transmitted pulse
    # with their own dispersion (lumped Q1 against the lattice, 20 d per wavelength) and the 45
    # records sample the peak coarsely: measured, the peaks differ by 0.13 %, the histories by
    # 0.75 % of the peak, the FE probe's transmitted peak by 1.3 %; the bars are 1 %, 2 %, 2 %
    kn = 5e11
    runs = {}
    for coupling in ("core", None):
        scene, info = jointed_scene(kn, lr=1 / 20, coupling=coupling, tail_pulses=0.5)
        joint = scene["joints"][0]
        joint.setdefault("name", "j")
        if law == "coulomb":
            joint.update(law="coulomb", ks=kn, friction_angle_deg=30.0)
        scene["probes"].append({"name": "state", "joint": joint["name"]})
        runs[coupling] = Simulation(parse_scene(scene)).run(progress=False)
    coupled, alone = runs["core"], runs[None]
    assert coupled.summary["coupled"] and not alone.summary.get("coupled")
    a = coupled.probes["state"]["normal_stress"]
    b = np.interp(coupled.time, alone.time, alone.probes["state"]["normal_stress"])
    peak = np.abs(b).max()
    assert peak > 0.3 * abs(alone.probes["incident"]["stress"][:, 1]).max()  # the transmitted pulse
    assert np.abs(a).max() == pytest.approx(peak, rel=1e-2)
    assert np.abs(a - b).max() < 2e-2 * peak
    # the transmitted stress below the joint (an FE probe) is the joint's normal stress, delayed
    assert np.abs(coupled.probes["transmitted"]["stress"][:, 1]).max() == pytest.approx(peak, rel=2e-2)
