"""Scene parsing (dlsm_plugin.scene.parse): a property test mutates a valid scene at random: parsing
gives a Scene or a SceneError, never any other exception; directions and probe points at round-off."""

from __future__ import annotations

import copy
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dlsm_plugin.errors import SceneError
from dlsm_plugin.scene.parse import Scene, parse_scene
from tests.support import TESTS
from tests.support import VALID_SCENE as VALID

HERE = TESTS

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.text(max_size=8),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["ymin", "viscous", "cubic", "plane", "p", "half-sine", "velocity", "stress", "rock"]),
)


_values = st.recursive(
    _scalars,
    lambda c: st.one_of(st.lists(c, max_size=4), st.dictionaries(st.text(max_size=6), c, max_size=3)),
    max_leaves=8,
)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _paths(v, prefix + (i,))


@st.composite
def mutated_scenes(draw):
    scene = copy.deepcopy(VALID)
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(scene) if p]
        path = draw(st.sampled_from(paths))
        parent = scene
        for k in path[:-1]:
            parent = parent[k]
        op = draw(st.sampled_from(["replace", "delete", "add"]))
        key = path[-1]
        if op == "replace":
            parent[key] = draw(_values)
        elif op == "delete":
            del parent[key]
        elif isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = draw(_values)
        else:
            parent.append(draw(_values))
    return scene


@pytest.mark.slow
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_scenes())
def test_mutated_scene_is_a_scene_or_a_scene_error(data):
    scene = _scene_or_scene_error(data)
    if scene is not None:
        assert scene.diameter > 0 and math.isfinite(scene.time.duration)


def _scene_or_scene_error(data) -> Scene | None:
    """The parsed scene, or None when it was refused with a SceneError that says something."""
    try:
        scene = parse_scene(data)
    except SceneError as exc:
        assert str(exc)
        return None
    assert isinstance(scene, Scene)
    return scene


VALID_GMSH = {
    "geometry": {"builder": str(HERE / "gmsh_models.py") + ":box", "parameters": {"size": [0.02, 0.02, 0.02]}},
    "materials": {"rock": {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987}},
    "lattice": {"diameter": 5e-3, "origin": [0.0, 0.0, 0.0]},
    "source": {"surface": "ymax", "pulse": "ricker", "frequency": 1e5},
    "boundaries": {"ymin": "viscous", "xmin": "roller", "zmax": "fixed-x"},
    "probes": [{"name": "a", "point": [0.01, 0.01, 0.01]}],
    "time": {"duration": 1e-5},
    "output": {"fields_every": 5, "fields": ["stress", "strain"]},
}


@st.composite
def mutated_gmsh_scenes(draw):
    scene = copy.deepcopy(VALID_GMSH)
    paths = [p for p in _paths(scene) if p and p[0] != "geometry"]  # keep the model (gmsh is slow)
    path = draw(st.sampled_from(paths))
    parent = scene
    for k in path[:-1]:
        parent = parent[k]
    op = draw(st.sampled_from(["replace", "delete", "add"]))
    if op == "replace":
        parent[path[-1]] = draw(_values)
    elif op == "delete":
        del parent[path[-1]]
    elif isinstance(parent, dict):
        parent[draw(st.text(min_size=1, max_size=8))] = draw(_values)
    else:
        parent.append(draw(_values))
    return scene


def test_valid_gmsh_scene_parses():
    scene = parse_scene(copy.deepcopy(VALID_GMSH))
    assert scene.geometry is not None and scene.boundaries["ymin"] == "viscous"


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_gmsh_scenes())
def test_mutated_gmsh_scene_is_a_scene_or_a_scene_error(data):
    _scene_or_scene_error(data)


def test_huge_and_tiny_vectors_are_directions():
    import numpy as np

    from dlsm_plugin.solver.build import build_region

    for big in (1e200, 1e-200, 1.0):
        data = copy.deepcopy(VALID)
        data["joints"][0]["normal"] = [big, big, 0.0]
        data["joints"][0]["point"] = [0.002, 0.0055, 0.0]  # x + y = 7.5 d: between lattice planes
        data["source"]["polarization"] = [big, 5 * big, big]  # along the face: (1, 0, 1) / sqrt 2
        scene = parse_scene(data)
        assert scene.joints[0].normal == pytest.approx((2**-0.5, 2**-0.5, 0.0), abs=1e-15)
        assert scene.source.polarization == pytest.approx((2**-0.5, 0.0, 2**-0.5), abs=1e-15)
    region = build_region(scene)
    assert region.pairs.n_bonds > 0 and np.all(np.isfinite(region.pairs.kn))
    data["joints"][0]["normal"] = [0.0, 0.0, 0.0]
    with pytest.raises(SceneError, match=r"joints\[0\]\.normal = \[0\.0, 0\.0, 0\.0\]: must be a non-zero vector"):
        parse_scene(data)


def test_probe_outside_by_round_off_is_on_the_face():
    from dlsm_plugin.solver.probes import build_probes
    from dlsm_plugin.solver.build import build_region

    d = VALID["lattice"]["diameter"]
    data = copy.deepcopy(VALID)
    data["probes"] = [
        {"name": "top", "point": [0.002, 0.01 + 1e-10 * d, 0.002 + 1e-10 * d]},
        {"name": "top_plane", "point": [0.002, 0.01 + 1e-10 * d, 0.002], "average": "plane"},
    ]
    scene = parse_scene(data)
    region = build_region(scene)
    ps = build_probes(region, scene.probes, axis=1)
    assert region.X[ps.particles[0][0]].tolist() == pytest.approx([0.002, 0.01, 0.002])
    assert ps.particles[1].size == 25 and max(abs(region.X[ps.particles[1], 1] - 0.01)) < 1e-15
    data["probes"][0]["point"][1] = 0.01 + 1e-6 * d  # beyond round-off: outside
    with pytest.raises(SceneError, match=r"probes\[0\]\.point = .*must lie inside domain\.box"):
        parse_scene(data)


def test_solver_path_defaults_to_auto_and_is_checked():
    plain = {k: v for k, v in copy.deepcopy(VALID).items() if k != "joints"}
    assert parse_scene(plain).solver_path == "auto"
    for value in ("csr", "stencil", "auto"):
        assert parse_scene({**plain, "solver": {"path": value}}).solver_path == value
    with pytest.raises(SceneError, match=r"solver\.path.*allowed: auto, csr, stencil"):
        parse_scene({**copy.deepcopy(VALID), "solver": {"path": "fast"}})
    with pytest.raises(SceneError, match=r"solver\.paht.*did you mean 'path'"):
        parse_scene({**copy.deepcopy(VALID), "solver": {"paht": "csr"}})


@pytest.mark.parametrize(
    "change, why",
    [
        ({"joints": [{"point": [0, 0.005, 0], "normal": [0, 1, 0], "kn": 1e12, "ks": 1e12}]}, "joints"),
        ({"lattice": {"diameter": 1e-3, "rotation_deg": 30.0}}, "not axis-aligned"),
        ({"lattice": {"diameter": 1e-3, "jitter": 0.1}}, "irregular"),
        ({"boundaries": {f"x{e}": "periodic" for e in ("min", "max")}}, "periodic faces"),
    ],
    ids=["joints", "rotated", "jitter", "periodic"],
)
def test_stencil_path_is_refused_with_the_reason(change, why):
    plain = {k: v for k, v in copy.deepcopy(VALID).items() if k != "joints"}
    scene = {**plain, **change, "solver": {"path": "stencil"}}
    with pytest.raises(SceneError, match=rf"solver\.path.*stencil path cannot run this model.*{why}"):
        parse_scene(scene)
    scene["solver"]["path"] = "auto"  # auto takes the csr path there
    assert parse_scene(scene).solver_path == "auto"
