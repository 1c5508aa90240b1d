"""``[initial_stress]`` on gmsh particle scenes: the outer faces' consistency per boundary triangle,
a block at rest with a Coulomb joint on a gmsh surface preloaded near its strength, which a small
S pulse leaves stuck (the linear joint's motion) and a larger one slips or not by its polarity."""

import math

import numpy as np
import pytest

from dlsm_plugin.errors import SceneError
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation

from tests.support import TESTS

MODELS = str(TESTS / "gmsh_models.py")
D = 1e-3
SIGMA = [-2e6, -3e6, 0.0, 0.0, 0.0, 1.6e6]  # xx, yy, zz, yz, xz, xy (Pa): the joint (normal y) at 92 % of 1.73 MPa
STRENGTH = 3e6 * math.tan(math.radians(30.0))
# stiff (ks / (omega Zs) = 3.3 at 100 kHz): the joint carries nearly all the pulse's stress
STIFF = {"kn": 3e13, "ks": 1e13}
COULOMB = {"law": "coulomb", **STIFF, "friction_angle_deg": 30.0}


def _block(joint: dict, sigma=SIGMA, amplitude: float = 0.0, polarization=(1.0, 0.0, 0.0)) -> dict:
    """A 2 cm cube with a 1 cm square joint "joint" at y = 10.5 d; the faces normal to x and y
    viscous (they carry the shear sigma_xy), those normal to z free (sigma.z = 0)."""
    s = {
        "geometry": {
            "builder": f"{MODELS}:block_with_joint",
            "parameters": {"size": 0.02, "joint": [0.005, 0.015, 0.005, 0.015], "height": 0.0105},
        },
        "material": {"density": PAPER_ROCK.rho, "youngs_modulus": PAPER_ROCK.E, "poisson_ratio": PAPER_ROCK.nu},
        "lattice": {"diameter": D, "origin": [0.0, 0.0, 0.0]},
        "boundaries": {f: "viscous" for f in ("xmin", "xmax", "ymin", "ymax")} | {"zmin": "free", "zmax": "free"},
        "joints": [{"surface": "joint", "name": "joint", **joint}],
        "probes": [
            {"name": "below", "point": [0.01, 0.008, 0.01]},
            {"name": "state", "joint": "joint"},
        ],
        "time": {"duration": 10e-6},
        "initial_stress": {"sigma": list(sigma)},
    }
    if amplitude:
        s["source"] = {
            "surface": "ymax",
            "pulse": "half-sine",
            "frequency": 100e3,
            "amplitude": amplitude,
            "polarization": list(polarization),
        }
    return s


def test_gmsh_block_under_initial_stress_stays_at_rest():
    # superposition (docs/theory.md): the static field is not stepped, the joint's force at its
    # preloaded state is subtracted bit for bit, so without a source nothing moves: the bound on
    # |u|, |v| that round-off allows is 0 (no nonzero force is ever formed)
    sim = Simulation(parse_scene(_block(COULOMB)))
    r = sim.run(progress=False)
    assert r.summary["n_steps"] > 50 and sim.region.pairs.groups
    assert not np.any(sim.integrator.u) and not np.any(sim.integrator.v)
    assert np.array_equal(r.probes["below"]["stress"], np.tile(SIGMA, (len(r.time), 1)))
    st = r.probes["state"]
    assert st["normal_stress"] == pytest.approx(3e6, rel=1e-12)  # sigma_n = -sigma_yy on the plane y
    assert st["shear_stress"][:, 0] == pytest.approx(1.6e6, rel=1e-12)  # tau = sigma_xy
    assert np.all(st["slip"] == 0.0)


@pytest.mark.slow
def test_preloaded_gmsh_joint_sticks_under_a_small_pulse_and_slips_by_polarity():
    # 0.01 m/s: the S pulse's shear stress Zs v = 48 kPa (doubled at most by the reflections of
    # this small block) stays below the 132 kPa left to the strength: the joint sticks and the
    # motion is the linear joint's of the same kn, ks (the series form on the state kernel: the
    # same forces to ~1e-14 relative, summed over the run)
    stuck = Simulation(parse_scene(_block(COULOMB, amplitude=0.01))).run(progress=False)
    linear = Simulation(parse_scene(_block(dict(STIFF), amplitude=0.01))).run(progress=False)
    v, v_lin = stuck.probes["below"]["velocity"], linear.probes["below"]["velocity"]
    assert np.abs(v_lin).max() > 1e-3  # the pulse crossed the joint
    assert np.abs(v - v_lin).max() <= 1e-9 * np.abs(v_lin).max()
    assert np.all(stuck.probes["state"]["slip"] == 0.0)
    # 0.1 m/s (477 kPa): polarised along +x it adds to the preload sigma_xy > 0 (sigma_xy = Zs v_x
    # for a wave along -y) and the joint slips along +x, its shear capped at the strength; along -x
    # it unloads the joint, which never slips
    up = Simulation(parse_scene(_block(COULOMB, amplitude=0.1))).run(progress=False).probes["state"]
    down = Simulation(parse_scene(_block(COULOMB, amplitude=0.1, polarization=(-1.0, 0, 0)))).run(progress=False)
    tau = np.linalg.norm(up["shear_stress"], axis=1)
    assert up["slip"][-1, 0] > 0.0 and tau.max() <= STRENGTH * (1 + 1e-9)
    assert np.all(down.probes["state"]["slip"] == 0.0)
    assert down.probes["state"]["shear_stress"][:, 0].min() < 1.6e6 - 1e5


def _cylinder(sigma, boundaries) -> dict:
    return {
        "geometry": {"builder": f"{MODELS}:cylinder"},
        "material": {"density": 2650.0, "youngs_modulus": 50e9, "poisson_ratio": 0.25},
        "lattice": {"diameter": D},
        "boundaries": boundaries,
        "time": {"duration": 1e-6},
        "initial_stress": {"sigma": sigma},
    }


def test_a_curved_free_surface_is_checked_to_its_facets():
    # a cylinder along x under axial stress: its free mantle carries nothing (n has no x part);
    # its triangles' normals tilt along x by up to the turn of the facets (here up to ~2 % of the
    # stress), which the check allows; a lateral stress on the mantle is refused naming it, as is a
    # free end under the axial stress, and a roller end with shear
    ends = {"end0": "viscous", "end1": "roller"}
    assert parse_scene(_cylinder([-5e6, 0.0, 0.0, 0.0, 0.0, 0.0], ends)).initial_stress[0] == -5e6
    with pytest.raises(SceneError, match=r"boundaries.mantle = None: is not listed \(so free\)"):
        parse_scene(_cylinder([-5e6, -1e6, 0.0, 0.0, 0.0, 0.0], ends))
    with pytest.raises(SceneError, match=r"boundaries.end1 = 'free': cannot carry .*\[-5000000.0, 0.0, 0.0\] Pa"):
        parse_scene(_cylinder([-5e6, 0.0, 0.0, 0.0, 0.0, 0.0], {"end0": "viscous", "end1": "free"}))
    with pytest.raises(SceneError, match="boundaries.end1 = 'roller'.*carries no y traction"):
        parse_scene(_cylinder([-5e6, 0.0, 0.0, 0.0, 0.0, 1e5], ends | {"mantle": "viscous"}))


def test_two_materials_take_a_stress_that_strains_their_interface_alike():
    # bonded layers (interface normal y) of different E, nu: a shear sigma_xy strains neither in
    # the interface's plane (eps_xx = eps_zz = eps_xz = 0 in both), so the uniform stress is their
    # static state; sigma_yy stretches them differently along it (-nu sigma_yy / E) and is refused
    # (tests/bad_scenes/gmsh_initial_stress_two_materials.toml)
    s = {
        "geometry": {
            "builder": f"{MODELS}:two_layer_column",
            "parameters": {"width": 0.004, "length": 0.02, "interface": 0.0105, "mesh_size": 0.004},
        },
        "materials": {
            "lower": {"density": 2650.0, "youngs_modulus": 50e9, "poisson_ratio": 0.25},
            "upper": {"density": PAPER_ROCK.rho, "youngs_modulus": PAPER_ROCK.E, "poisson_ratio": PAPER_ROCK.nu},
        },
        "lattice": {"diameter": D},
        "boundaries": {f: "viscous" for f in ("xmin", "xmax", "ymin", "ymax")},
        "time": {"duration": 1e-6},
        "initial_stress": {"sigma": [0.0, 0.0, 0.0, 0.0, 0.0, 2e6]},
    }
    assert parse_scene(s).initial_stress[5] == 2e6
    s["initial_stress"]["sigma"] = [0.0, -1e6, 0.0, 0.0, 0.0, 0.0]
    with pytest.raises(SceneError, match="volumes 'lower' and 'upper' bonded together"):
        parse_scene(s)
