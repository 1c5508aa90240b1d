"""Coupled FEM-DLSM (coupling.interface, coupling.model, the [fem] scene section).

Physics checked against independent references:
  * patch test: a uniform strain leaves no force on interface dofs (each side carries its half);
  * the discrete energy central differences conserve (integrator.shadow_energy) over 10^4 steps;
  * the critical step: the min(dt_dlsm, dt_fem) bound against power iteration on the coupled system;
  * the exact delayed pulse for an all-FEM scene run through the scene path;
  * spurious reflection at FEM | DLSM | FEM interfaces, measured against an all-FEM column;
  * |T1| and |TN| of jointed coupled columns against VWS;
  * DLSM against a refined FEM on a 3D block with a patch source (slow).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("dolfinx_solver")

from tests.support import ROOT, column_scene  # noqa: E402
from coupling.studies import energy_history, free_block, patch_test_residual  # noqa: E402
from dlsm_plugin.errors import SceneError  # noqa: E402
from dlsm_plugin.solver.integrator import CentralDifference  # noqa: E402
from dlsm_plugin.material import PAPER_ROCK  # noqa: E402
from dlsm_plugin.scene.parse import parse_scene  # noqa: E402
from dlsm_plugin.solver.simulation import Simulation  # noqa: E402

pytestmark = pytest.mark.fem
CP = PAPER_ROCK.Cp
D = 1e-3


def _model(scene_dict):
    from coupling.model import build_coupled

    return build_coupled(parse_scene(scene_dict))


# ------------------------------------------------------------------------------------------
# The [fem] section
# ------------------------------------------------------------------------------------------
def _scene_with(fem=None, **changes):
    s = column_scene(length=0.02, width_cells=2, d=D, probes=[("p", 0.01)])
    s["fem"] = {"h": D, "regions": [{"box": [[0, 0, 0], [2 * D, 0.01, 2 * D]]}]} if fem is None else fem
    for k, v in changes.items():
        s[k] = v
    return s


@pytest.mark.parametrize(
    "fem, key, match",
    [
        ({"regions": [{"box": [[0, 0, 0], [0.002, 0.01, 0.002]]}]}, "fem.h", "required"),
        ({"h": 3e-3, "regions": [{"box": [[0, 0, 0], [0.002, 0.01, 0.002]]}]}, "fem.h", "divide the domain"),
        ({"h": 1e-3, "regions": [{"box": [[0, 0, 0], [0.002, 0.0105, 0.002]]}]}, "fem.regions[0].box", "element grid"),
        ({"h": 1e-3, "regions": [{"box": [[0, 0, 0], [0.002, 0.03, 0.002]]}]}, "fem.regions[0].box", "inside domain"),
        ({"h": 1e-3, "regions": []}, "fem.regions", "at least one"),
        (
            {"h": 1e-3, "cell": "prism", "regions": [{"box": [[0, 0, 0], [0.002, 0.01, 0.002]]}]},
            "fem.cell",
            "hexahedron",
        ),
        ({"h": 1e-3, "degree": 3, "regions": [{"box": [[0, 0, 0], [0.002, 0.01, 0.002]]}]}, "fem.degree", "1, 2"),
        (
            {"h": 1e-3, "degree": 2, "regions": [{"box": [[0, 0, 0], [0.002, 0.01, 0.002]]}]},
            "fem.degree",
            "multiple of 2 d",
        ),
        (
            {"h": 1e-3, "regoins": [], "regions": [{"box": [[0, 0, 0], [0.002, 0.01, 0.002]]}]},
            "fem.regoins",
            "did you mean 'regions'",
        ),
    ],
)
def test_bad_fem_section_names_key(fem, key, match):
    with pytest.raises(SceneError, match=match) as err:
        parse_scene(_scene_with(fem))
    assert err.value.key == key


def test_fem_h_must_be_a_multiple_of_d():
    s = _scene_with({"h": 1.5e-3, "regions": [{"box": [[0, 0, 0], [0.003, 0.009, 0.003]]}]})
    s["domain"]["box"][1] = [0.003, 0.021, 0.003]
    with pytest.raises(SceneError, match="whole multiple") as err:
        parse_scene(s)
    assert err.value.key == "fem.h"


def test_rotated_lattice_and_joints_in_fem_are_refused():
    s = _scene_with()
    s["lattice"]["rotation_deg"] = 15.0
    with pytest.raises(SceneError) as err:
        parse_scene(s)
    assert err.value.key == "lattice.rotation_deg"
    s = _scene_with(joints=[{"point": [0, 0.0055, 0], "normal": [0, 1, 0], "kn": 1e12}])
    with pytest.raises(SceneError, match="crosses the FEM region") as err:
        parse_scene(s)
    assert err.value.key == "joints[0]"
    ok = parse_scene(_scene_with(joints=[{"point": [0, 0.0155, 0], "normal": [0, 1, 0], "kn": 1e12}]))
    assert ok.fem is not None and ok.fem.shape == (2, 20, 2)


# ------------------------------------------------------------------------------------------
# Interface, masses, patch test, energy, stable step
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("h, coincident", [(1, 81), (2, 25), (4, 9)])
def test_interface_is_found_and_mass_is_conserved(h, coincident):
    m = _model(free_block(h=h))
    itf = m.region.interface
    assert itf.n_particles == 81  # the 9 x 9 lattice plane y = 8 d
    assert itf.coincident == coincident  # every (h/d)-th particle sits on an FE node
    # masses: half tributary volume + FE lumped mass, nothing lost or doubled
    total = m.region.mass.sum() / 3
    assert total == pytest.approx(PAPER_ROCK.rho * 8 * 16 * 8 * D**3, rel=1e-12)
    # interface particles are not unknowns
    assert np.all(m.region.fixed[m.region._slave_dofs]) and np.all(m.region.mass[m.region._slave_dofs] == 0)


@pytest.mark.parametrize(
    "cell, h", [("hexahedron", 1), ("hexahedron", 2), ("hexahedron", 4), ("tetrahedron", 1), ("tetrahedron", 2)]
)
def test_uniform_strain_leaves_no_interface_force(cell, h):
    # Each side carries exactly its half of a uniform stress (lattice face weights 1/2 on the
    # particle side, consistent nodal forces on the FE side, N^T moving the in-between particles'
    # forces): the interface nodes are in equilibrium. (Near the outer edges the lattice itself
    # leaves a small residual, so look at the interface away from them.)
    residual, checked = patch_test_residual(_model(free_block(width=16, h=h, cell=cell)), 4.5 * D, 11.5 * D)
    assert checked > 0
    assert residual < 1e-7


def test_closed_coupled_system_conserves_energy():
    # free block, FE below, particles above, h = 2 d (the multi-point constraint is active),
    # no dashpots or sources; a smooth initial displacement; 10^4 steps at 0.8 dt_crit
    H = energy_history(_model(free_block(width=6, length=8, fem_y=4, h=2)), [3e-3, 4e-3, 3e-3], 2e-3)
    assert H[0] > 0
    assert np.abs(H / H[0] - 1).max() < 1e-3  # the bar
    assert np.abs(H / H[0] - 1).max() < 1e-9  # symmetric K_z: exact to round-off


@pytest.mark.parametrize("h, cell, degree", [(1, "hexahedron", 1), (2, "tetrahedron", 1), (2, "hexahedron", 2)])
def test_stable_step_bound_agrees_with_power_iteration(h, cell, degree):
    m = _model(free_block(width=4, length=8, fem_y=4, h=h, cell=cell, degree=degree))
    R = m.region
    bound, power = R.stable_dt("bound"), R.stable_dt("power")
    # power iteration approaches lambda_max from below and adds 2 %: dt_power ~ 0.99 dt_true;
    # the bound is never above the true step for degree 1 (theory note), so they agree closely
    assert power == pytest.approx(bound, rel=0.03)
    assert R.stable_dt() <= bound * (1 + 1e-12)


def test_integration_blows_up_just_above_the_critical_step():
    m = _model(free_block(width=4, length=8, fem_y=4, h=2))
    R = m.region
    rng = np.random.default_rng(1)
    dt_true = R.stable_dt("power") * math.sqrt(1.02)  # undo the power iteration's 2 % margin
    for factor, bounded in ((0.98, True), (1.15, False)):
        integ = CentralDifference(R, factor * dt_true)
        integ.u[:] = 1e-9 * rng.standard_normal(R.n_dof)
        integ.u[R.fixed] = 0.0
        for _ in range(3000):
            integ.step()
            if np.abs(integ.u).max() > 1e-6:  # grown 1000x: unstable (stop before overflow)
                break
        assert (np.abs(integ.u).max() < 1e-6) == bounded, factor


# ------------------------------------------------------------------------------------------
# Waves through the scene path
# ------------------------------------------------------------------------------------------
def test_fem_only_scene_transmits_the_exact_pulse():
    # an all-FEM [fem] scene is the FEM reference run through `dlsm run`; Q1, h = lambda/80
    # as tests/test_fem.py (measured peak error 0.1-0.3 %)
    f = 20e3
    lam = CP / f
    h = lam / 80
    s = column_scene(length=2 * lam, width_cells=2, d=h, frequency=f, probes=[("a", 1.5 * lam), ("b", 0.5 * lam)])
    s["domain"]["box"][1] = [2 * h, 2 * lam, 2 * h]
    s["fem"] = {"h": h, "regions": [{"box": s["domain"]["box"]}]}
    sim = Simulation(parse_scene(s))
    r = sim.run(progress=False)
    assert r.summary["n_particles"] == 0 and r.summary["n_fem_nodes"] > 0
    for name, y in (("a", 1.5 * lam), ("b", 0.5 * lam)):
        v = -r.probes[name]["velocity"][:, 1]
        tau = r.time - (2 * lam - y) / CP
        exact = np.where((tau >= 0) & (tau <= 0.5 / f), np.sin(2 * np.pi * f * tau), 0.0)
        assert abs(np.abs(v).max() - 1.0) < 0.01, name
        assert np.linalg.norm(v - exact) / np.linalg.norm(exact) < 0.03, name


def test_spurious_reflection_at_the_interfaces(record_property):
    # FEM | DLSM | FEM intact column, half-sine 20 d long; measured (this code): h = d
    # 0.09 % / 0.17 %, h = 2 d 0.9 % / 1.4 %, h = 4 d 3.4 % / 3.7 % (FEM -> DLSM / DLSM -> FEM)
    from coupling.studies import interface_reflection

    bars = {1: 0.01, 2: 0.025, 4: 0.06}
    figures = {}
    for h, bar in bars.items():
        r = interface_reflection(h, pulse_d=20.0)
        record_property(f"reflection_h{h}d", [r.R_fem_to_dlsm, r.R_dlsm_to_fem])
        assert r.R_fem_to_dlsm < bar and r.R_dlsm_to_fem < bar, (h, r)
        figures[h] = r.R_fem_to_dlsm
    # the measurement resolves a reflection: it grows with the mismatch of the two dispersions
    assert figures[4] > 10 * figures[1]


@pytest.mark.parametrize(
    "n_joints, xi, kn, tol", [(1, 0.0, 2000e9, 0.005), (1, 0.0, 559e9, 0.005), (4, 0.2, 1000e9, 0.01)]
)
def test_jointed_coupled_column_matches_vws(n_joints, xi, kn, tol, record_property):
    from coupling.studies import jointed_run
    from dlsm_plugin.validation import cases

    spacing = xi * CP / cases.F_PAPER
    r = jointed_run(kn, n_joints, spacing, lr=1 / 100, coupling="core")
    record_property("T", r.T)
    record_property("T_vws", r.T_vws)
    assert r.summary["n_interface_particles"] == 8  # two interfaces of a 2 x 2 column
    assert abs(r.T_error) < tol, (r.T, r.T_vws)


def test_coupled_probes_inside_each_region():
    # a point probe in the FEM (interpolated) and one in the particles (nearest particle)
    s = column_scene(length=0.06, width_cells=2, d=D, wavelength_d=40, probes=[("fem", 0.045), ("dlsm", 0.015)])
    s["probes"][0]["average"] = "particle"
    s["fem"] = {"h": 2 * D, "regions": [{"box": [[0, 0.03, 0], [2 * D, 0.06, 2 * D]]}]}
    r = Simulation(parse_scene(s)).run(progress=False)
    for name, y in (("fem", 0.045), ("dlsm", 0.015)):
        v = -r.probes[name]["velocity"][:, 1]
        t_peak = r.time[np.argmax(v)]
        assert v.max() == pytest.approx(1.0, abs=0.03), name
        assert t_peak == pytest.approx((0.06 - y) / CP + 10 * D / CP, abs=3 * D / CP), name
        # stress: sigma_yy = -Z v for a wave along -y (compression positive velocity along -y)
        syy = r.probes[name]["stress"][:, 1]
        assert syy[np.argmax(v)] == pytest.approx(-PAPER_ROCK.Z * v.max(), rel=0.05), name


# ------------------------------------------------------------------------------------------
# CLI, output, examples
# ------------------------------------------------------------------------------------------
COUPLED_TOML = f"""
[material]
density = {PAPER_ROCK.rho}
youngs_modulus = {PAPER_ROCK.E}
poisson_ratio = {PAPER_ROCK.nu}
[lattice]
diameter = 1e-3
[domain]
box = [[0.0, 0.0, 0.0], [0.002, 0.03, 0.002]]
[source]
face = "ymax"
pulse = "half-sine"
frequency = {CP / 0.04}
[boundaries]
ymin = "viscous"
xmin = "roller"
xmax = "roller"
zmin = "roller"
zmax = "roller"
[[probes]]
name = "mid"
point = [0.001, 0.015, 0.001]
[time]
duration = 2e-6
[output]
fields_every = 4
[fem]
h = 0.002
[[fem.regions]]
box = [[0.0, 0.02, 0.0], [0.002, 0.03, 0.002]]
"""


def test_dlsm_run_writes_both_regions(tmp_path):
    scene = tmp_path / "coupled.toml"
    scene.write_text(COUPLED_TOML)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "dlsm_plugin.cli", "run", str(scene), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    summ = json.loads((out / "summary.json").read_text())
    assert summ["coupled"] and summ["n_particles"] == 3 * 3 * 21 and summ["n_fem_nodes"] == 2 * 2 * 6
    assert summ["n_interface_particles"] == 9 and summ["completed"]
    assert summ["time_particles_s"] > 0 and summ["time_fem_s"] > 0
    assert (out / "probes.h5").is_file()
    # two series of the one field writer: the particles as in a particle run, the FE mesh beside them
    assert summ["fields"] == {"particles": "fields.xdmf", "fem": "fem_fields.xdmf"}
    from dlsm_plugin.io.fields import read_fields

    points, steps = read_fields(out / "fields.xdmf")
    fem_points, fem_steps = read_fields(out / "fem_fields.xdmf")
    assert points.shape == (3 * 3 * 21, 3) and fem_points.shape == (2 * 2 * 6, 3)
    assert len(steps) == len(fem_steps) >= 2 and [t for t, _ in steps] == [t for t, _ in fem_steps]


def test_example_scene_builds_with_its_interface():
    from coupling.model import build_coupled
    from dlsm_plugin.scene.parse import load_scene

    m = build_coupled(load_scene(ROOT / "examples" / "coupled_jointed_core.toml"))
    # the core 16 x 32 x 16 mm at d = 1 mm: every particle on its six faces is on the FE mesh
    n_surface = 17 * 33 * 17 - 15 * 31 * 15
    assert m.region.interface.n_particles == n_surface
    assert m.region.interface.coincident == 9 * 17 * 9 - 7 * 15 * 7  # every other one, h = 2 d
    assert m.particles.pairs.n_bonds > 0


@pytest.mark.slow
def test_example_scene_runs(tmp_path):
    # dlsm run examples/coupled_jointed_core.toml: the plane wave arrives intact in the FEM above
    # the core (incident peak 1.005) and the joints of the core take a share of it below (0.948)
    from dlsm_plugin.cli import main
    from dlsm_plugin.io.files import read_probes_h5

    out = tmp_path / "core"
    assert main(["run", str(ROOT / "examples" / "coupled_jointed_core.toml"), "--out", str(out), "--quiet"]) == 0
    t, probes = read_probes_h5(out / "probes.h5")
    peak = {k: float((-v["velocity"][:, 1]).max()) for k, v in probes.items()}
    assert peak["incident"] == pytest.approx(1.0, abs=0.01)
    assert 0.9 < peak["transmitted"] < 0.99
    summ = json.loads((out / "summary.json").read_text())
    assert summ["n_particles"] == 17 * 33 * 17 and summ["n_joint_bonds"] > 0
    assert (out / "joints.vtu").is_file() and (out / "fields.xdmf").is_file() and (out / "fem_fields.xdmf").is_file()


@pytest.mark.slow
def test_example_coupled_from_python():
    import runpy

    mod = runpy.run_path(str(ROOT / "examples" / "coupled_from_python.py"), run_name="example")
    T = mod["main"]()
    assert 0.95 < T < 0.98


@pytest.mark.slow
def test_dlsm_matches_refined_fem_on_a_3d_patch_source(record_property):
    # quarter block 24^3 d, a 12 d square source, half-sine 32 d: DLSM (d) against Q1 FEM at
    # h = d/2 at 8 d from the patch, 0/30/45 degrees (measured 2.3-2.6 %)
    from coupling.studies import patch_comparison

    r = patch_comparison(D, n=24, depth=24, patch=12, pulse_d=32.0, fem_h_over_d=0.5, radii=(8,))
    record_property("l2", r.l2)
    assert max(r.l2.values()) < 0.03, r.l2


def test_coupled_fields_and_probes_share_one_velocity_convention(tmp_path):
    # every output at t = n dt holds u[n] and v[n] = (v[n-1/2] + v[n+1/2]) / 2: the particle fields
    # of a coupled run (every 4 steps) against its particle probe (every step), to round-off. (The
    # fields once held v[n-1/2] under t = n dt: half a step early, 5 % of v here.)
    import tomllib

    from dlsm_plugin.io.fields import read_fields

    scene_file = tmp_path / "coupled.toml"
    scene_file.write_text(COUPLED_TOML)
    data = tomllib.loads(COUPLED_TOML)
    data["time"]["duration"] = 6e-6
    scene = parse_scene(data, base_dir=tmp_path)
    sim = Simulation(scene)
    r = sim.run(progress=False, out=tmp_path / "out")
    assert r.summary["completed"]
    p = sim.model.particles
    probe = np.argmin(np.linalg.norm(p.X - np.array(data["probes"][0]["point"]), axis=1))
    _, frames = read_fields(tmp_path / "out" / "fields.xdmf")
    assert len(frames) >= 5
    v_probe = r.probes["mid"]["velocity"]
    scale = np.abs(v_probe).max()
    assert scale > 0.1
    for t, data in frames:
        n = int(round(t / sim.dt))
        vf = data["velocity"][probe]
        assert np.abs(vf - v_probe[n]).max() <= 1e-9 * scale, (n, vf, v_probe[n])
