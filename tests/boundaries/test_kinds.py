"""Boundary kinds by name (dlsm_plugin.boundaries.kinds), the one dispatcher and the one face-layer
function: a plugin kind works on box faces, gmsh surfaces and FE faces without touching the core."""

from __future__ import annotations


import numpy as np
import pytest

from dlsm_plugin import registry
from dlsm_plugin.boundaries.faces import face_layer
from dlsm_plugin.boundaries.kinds import FIXED_YZ, ROLLER, VISCOUS, BoundaryKind, boundary_kind
from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.box import BoxPart
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region
from dlsm_plugin.solver.simulation import Simulation

from tests.support import column_scene, TESTS

MODELS = str(TESTS / "gmsh_models.py")
ROCK = {"density": PAPER_ROCK.rho, "youngs_modulus": PAPER_ROCK.E, "poisson_ratio": PAPER_ROCK.nu}
D = 1e-3
#: A plugin kind: absorbing in the face plane's x and y, out-of-plane z held (a plane-strain slab).
PLANE_VISCOUS = BoundaryKind("viscous-plane", holds="z", absorbing=True)


@pytest.fixture
def plugin_kind():
    registry.register(registry.BOUNDARIES, PLANE_VISCOUS.name, PLANE_VISCOUS)
    yield PLANE_VISCOUS
    registry.unregister(registry.BOUNDARIES, PLANE_VISCOUS.name)


def _held(region, particles):
    return region.fixed.reshape(-1, 3)[particles]


def _check_plugin_face(plugin_region, viscous_region, layer_particles):
    """The plugin face = a viscous face (same dashpots) whose particles also hold u_z."""
    assert np.array_equal(plugin_region.damping, viscous_region.damping)
    held = _held(plugin_region, layer_particles)
    assert held[:, 2].all()
    extra = np.flatnonzero(plugin_region.fixed & ~viscous_region.fixed)
    free_z = layer_particles[~_held(viscous_region, layer_particles)[:, 2]]
    assert np.all(extra % 3 == 2) and np.array_equal(extra // 3, np.sort(free_z))


def test_built_in_kinds_say_what_they_hold_and_absorb():
    assert ROLLER.components(axis=1) == (1,) and FIXED_YZ.components() == (1, 2)
    assert VISCOUS.absorbing and VISCOUS.components() == () and not boundary_kind("free", "k").acts
    assert boundary_kind("periodic", "k").periodic and not boundary_kind("periodic", "k").acts
    for bad in ({"holds": "w"}, {"holds": "xx"}, {"holds": "all", "periodic": True}):
        with pytest.raises(ValueError):
            BoundaryKind("bad", **bad)


def test_unknown_kind_lists_the_registered_ones(plugin_kind):
    s = column_scene(length=0.01)
    s["boundaries"]["ymin"] = "sticky"
    with pytest.raises(
        SceneError,
        match=r"boundaries\.ymin = 'sticky': allowed: free, roller, fixed, viscous, "
        r"periodic, fixed-x.*fixed-yz, viscous-plane$",
    ):
        parse_scene(s)


def test_plugin_kind_on_a_box_face_builds_and_runs(plugin_kind):
    s = column_scene(length=0.01, width_cells=2, d=D, probes=[("p", 0.005)], duration=2e-6)
    s["boundaries"]["ymin"] = plugin_kind.name
    region = build_region(parse_scene(s))
    s["boundaries"]["ymin"] = "viscous"
    ref = build_region(parse_scene(s))
    layer = face_layer(ref, parse_scene(s).domain, "ymin")
    _check_plugin_face(region, ref, layer.particles)
    s["boundaries"]["ymin"] = plugin_kind.name
    result = Simulation(parse_scene(s)).run(progress=False)
    assert np.all(np.isfinite(result.probes["p"]["velocity"]))


def _gmsh_scene(ymin: str) -> dict:
    return {
        "geometry": {"builder": f"{MODELS}:box", "parameters": {"size": [0.004, 0.006, 0.004]}},
        "material": ROCK,
        "lattice": {"diameter": D},
        "boundaries": {"ymin": ymin, "xmin": "roller"},
        "time": {"duration": 1e-6},
    }


def test_plugin_kind_on_a_gmsh_surface(plugin_kind):
    pytest.importorskip("gmsh")
    scene = parse_scene(_gmsh_scene(plugin_kind.name))
    region, ref = build_region(scene), build_region(parse_scene(_gmsh_scene("viscous")))
    layer = face_layer(ref, scene.geometry, "ymin")
    assert np.isclose(layer.area.sum(), 0.004 * 0.004)
    _check_plugin_face(region, ref, layer.particles)
    # periodic is a box kind: a gmsh surface refuses it, listing what it takes (the plugin too)
    with pytest.raises(SceneError, match=r"boundaries\.ymin = 'periodic': allowed: free, roller, .*viscous-plane$"):
        parse_scene(_gmsh_scene("periodic"))


@pytest.mark.fem
def test_plugin_kind_on_fe_and_particle_faces_of_a_coupled_scene(plugin_kind):
    pytest.importorskip("dolfinx_solver")  # before dolfinx (it loads the real-PETSc build)
    from coupling.model import build_coupled

    def model(kind):
        s = column_scene(length=0.02, width_cells=2, d=D)
        s["fem"] = {"h": D, "regions": [{"box": [[0, 0, 0], [2 * D, 0.01, 2 * D]]}]}
        s["boundaries"]["xmin"] = kind
        scene = parse_scene(s)
        return build_coupled(scene), scene.domain

    (m, box), (ref, _) = model(plugin_kind.name), model("viscous")
    nodes = ref.fem.face_nodes("xmin")
    assert np.array_equal(m.fem.damping, ref.fem.damping) and m.fem.fixed.reshape(-1, 3)[nodes, 2].all()
    extra = np.flatnonzero(m.fem.fixed & ~ref.fem.fixed)
    assert np.all(extra % 3 == 2) and np.array_equal(extra // 3, nodes[~ref.fem.fixed.reshape(-1, 3)[nodes, 2]])
    layer = face_layer(ref.particles, BoxPart(box, ref.particle_domain), "xmin")
    _check_plugin_face(m.particles, ref.particles, layer.particles)
