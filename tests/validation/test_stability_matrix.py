"""The stability matrix: hard small models (dlsm_plugin.validation.stability_matrix) and the outside
review's hard scenes. Each case must not blow up, uses the automatic dt, and prints its measured error
(pytest -s shows the table; docs/validation.md records it)."""

import numpy as np
import pytest

from dlsm_plugin.material import Material
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation
from dlsm_plugin.validation import stability_matrix as SM


D = 1e-3


@pytest.mark.parametrize("nu", [0.3, 0.49])
@pytest.mark.parametrize("case", list(SM.CASES))
def test_stability_matrix_cell(case, nu):
    # the default formulation: K positive semi-definite (round-off 1e-15 of the top eigenvalue) and
    # 1e4 undamped steps at 0.8 dt_crit from a random displacement keep KE <= 2.78 H (a stable
    # mode's bound) with H conserved to round-off; an indefinite K grows without bound instead
    # Joints with state (K at their stiffest tangents, the step from it): H with the joints' work
    # conserved to round-off; the mechanical energy left at most the start's up to the scheme's
    # error on their nonlinear bonds (measured <= 3 % from this random start: 5 %), their work
    # within 10 % of E0 of what they store and dissipate (measured <= 6 %), no closure reaching
    # max_closure
    r = SM.cell(SM.CASES[case](nu))
    print(f"{case}, nu = {nu}: {r}")
    assert r["min_ratio"] > -1e-12
    assert r["ke_over_H"] <= SM.KE_BOUND and r["H_drift"] < 1e-9
    if "energy_end" in r:
        assert r["energy_end"] <= 1.05 and r["joint_balance"] < 0.1 and r["dissipated"] >= 0.0
        assert r["closure_ratio"] < 1.0


@pytest.mark.parametrize(
    "case", ["free faces, 30 deg lattice", "soft joint 1e-3 M/d, free faces", "irregular packing (jitter 0.15 d)"]
)
def test_paper_formulation_is_refused_where_indefinite(case):
    from dlsm_plugin.errors import SceneError

    s = SM.CASES[case](0.49)
    assert SM.cell(s, "paper", steps=0)["min_ratio"] < -1e-4  # the review's cases: -4e-4 ... -4e-2
    s["lattice"]["shear"] = "paper"
    with pytest.raises(SceneError, match="lattice.shear"):
        Simulation(parse_scene(s))


@pytest.mark.parametrize("nu", [0.3, 0.49])
def test_stability_matrix_gmsh_cylinder(nu):
    pytest.importorskip("gmsh")
    r = SM.cell(SM.gmsh_case(nu))
    print(f"gmsh cylinder, nu = {nu}: {r}")
    assert r["min_ratio"] > -1e-12 and r["ke_over_H"] <= SM.KE_BOUND and r["H_drift"] < 1e-9


def test_stability_matrix_coupled_interface():
    pytest.importorskip("dolfinx_solver")
    r = SM.cell(SM.coupled_case(0.49), steps=10_000)
    print(f"coupled FEM | particles | FEM, nu = 0.49: {r}")
    assert r["min_ratio"] > -1e-12 and r["ke_over_H"] <= SM.KE_BOUND and r["H_drift"] < 1e-9


def _review_scene(nu, rotation, joints=(), shear="hybrid"):
    """The outside review's hard cases: an 8 x 30 x 8 d box, free sides, a 1 m/s half-sine P wave
    from ymax (40 d long), viscous ymin, 150 transit times (> 5000 steps)."""
    mat = Material(2500.0, 30e9, nu)
    s = {
        "material": {"density": mat.rho, "youngs_modulus": mat.E, "poisson_ratio": nu},
        "lattice": {"kind": "cubic", "diameter": D, "rotation_deg": rotation, "shear": shear},
        "domain": {"box": [[0, 0, 0], [8 * D, 30 * D, 8 * D]]},
        "source": {"face": "ymax", "pulse": "half-sine", "frequency": mat.Cp / (40 * D)},
        "boundaries": {"ymin": "viscous"},
        "probes": [{"name": "mid", "point": [4 * D, 15 * D, 4 * D], "average": "plane"}],
        "time": {"duration": 150 * 30 * D / mat.Cp},
    }
    if joints:
        s["joints"] = [dict(j, kn=j["kn"] * mat.p_modulus / D, ks=j["kn"] * mat.p_modulus / D) for j in joints]
    return s


REVIEW = {
    "nu 0.45, 30 deg lattice, free sides": (0.45, 30.0, ()),
    "nu 0.49, soft joint, aligned": (0.49, 0.0, ({"point": [0, 15.5 * D, 0], "normal": [0, 1, 0], "kn": 1e-3},)),
    "nu 0.47, 45 deg lattice, joint": (0.47, 45.0, ({"point": [0, 15.3 * D, 0], "normal": [0, 1, 0], "kn": 1.0},)),
}


@pytest.mark.parametrize("case", list(REVIEW))
def test_review_hard_scenes_run_bounded(case):
    # with the paper's formulation these grew to |v| = 1e36 ... 1e302 m/s within a few thousand
    # steps (and reported success); now: refused with shear = "paper", bounded by default
    from dlsm_plugin.errors import SceneError

    nu, rot, joints = REVIEW[case]
    with pytest.raises(SceneError, match="lattice.shear"):
        Simulation(parse_scene(_review_scene(nu, rot, joints, shear="paper")))
    sim = Simulation(parse_scene(_review_scene(nu, rot, joints)))
    r = sim.run(progress=False)
    v = r.probes["mid"]["velocity"]
    print(f"{case}: {sim.n_steps} steps, max |v| at mid {np.abs(v).max():.3f} m/s, completed {r.summary['completed']}")
    assert sim.n_steps > 5000 and r.summary["completed"] and r.failure is None
    # a 1 m/s plane wave: the plane-averaged velocity stays near 1 m/s (free sides let the column
    # bulge, reflections off the free ymin-side corners add < 1 m/s); a blow-up passes it by far
    assert np.all(np.isfinite(v)) and np.abs(v).max() < 2.0
