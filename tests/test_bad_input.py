"""Bad input: every malformed scene is refused before any time step, with one clear line.

The corpus in tests/bad_scenes/ holds TOML scenes, each with a ``# expect: <text>`` comment: the
error message must contain that text, ``dlsm run`` must exit with code 2 and print no traceback.
A property test mutates a valid scene at random: parsing gives a Scene or a SceneError, never any
other exception.
"""

from __future__ import annotations

import copy
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dlsm_plugin.cli import main
from dlsm_plugin.errors import SceneError
from dlsm_plugin.scene import Scene, parse_scene

HERE = Path(__file__).parent
CORPUS = sorted((HERE / "bad_scenes").glob("*.toml"))


def _expected(path: Path) -> str:
    for line in path.read_text().splitlines():
        if line.startswith("# expect:"):
            return line.split(":", 1)[1].strip()
    raise AssertionError(f"{path.name} has no '# expect:' line")


def test_corpus_is_large_enough():
    assert len(CORPUS) >= 30
    gmsh_cases = [p for p in CORPUS if p.name.startswith("gmsh_")]
    assert len(gmsh_cases) >= 10


@pytest.mark.parametrize("path", CORPUS, ids=[p.stem for p in CORPUS])
def test_bad_scene_exits_2_with_the_expected_message(path, tmp_path, capsys):
    rc = main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert _expected(path) in err, err
    assert "Traceback" not in err
    assert err.startswith("error: ") and err.count("\n") == 1, err   # one line
    assert not (tmp_path / "out" / "probes.h5").exists()


def test_bad_scene_through_a_subprocess(tmp_path):
    path = HERE / "bad_scenes" / "poisson_half.toml"
    env = dict(os.environ, NUMBA_THREADING_LAYER="omp")
    proc = subprocess.run([sys.executable, "-m", "dlsm_plugin.cli", "run", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert _expected(path) in proc.stderr
    assert "Traceback" not in proc.stderr


def test_existing_output_is_not_overwritten(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    rc = main(["run", str(HERE.parent / "examples" / "intact_column.toml"), "--out", str(out), "--quiet"])
    assert rc == 2
    assert "pass --force" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "precious"


def test_resume_without_checkpoint_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    rc = main(["run", str(HERE.parent / "examples" / "intact_column.toml"), "--out", str(out), "--resume"])
    assert rc == 2
    assert "no checkpoint.npz to resume from" in capsys.readouterr().err


# --- property test: random mutations of a valid scene ------------------------------------------------

VALID = {
    "material": {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987},
    "lattice": {"kind": "cubic", "diameter": 1e-3, "rotation_deg": 0.0},
    "domain": {"box": [[0.0, 0.0, 0.0], [0.004, 0.01, 0.004]]},
    "source": {"face": "ymax", "quantity": "velocity", "pulse": "half-sine", "frequency": 1e5, "amplitude": 1.0},
    "boundaries": {"ymin": "viscous", "xmin": "roller", "xmax": "roller"},
    "probes": [{"name": "a", "point": [0.002, 0.005, 0.002], "average": "plane"}],
    "time": {"duration": 1e-5, "safety": 0.8, "record_every": 1},
    "joints": [{"point": [0.0, 0.0055, 0.0], "normal": [0.0, 1.0, 0.0], "kn": 1e12, "ks": 5e11}],
    "output": {"fields_every": 10, "fields": ["velocity"], "checkpoint_every": 0},
}

_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.text(max_size=8),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["ymin", "viscous", "cubic", "plane", "p", "half-sine", "velocity", "stress", "rock"]),
)
_values = st.recursive(_scalars, lambda c: st.one_of(st.lists(c, max_size=4), st.dictionaries(st.text(max_size=6), c, max_size=3)),
                       max_leaves=8)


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


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_scenes())
def test_mutated_scene_is_a_scene_or_a_scene_error(data):
    try:
        scene = parse_scene(data)
    except SceneError as exc:
        assert str(exc)
        return
    assert isinstance(scene, Scene)
    assert scene.diameter > 0 and math.isfinite(scene.time.duration)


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
    paths = [p for p in _paths(scene) if p and p[0] != "geometry"]   # keep the model (gmsh is slow)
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


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_gmsh_scenes())
def test_mutated_gmsh_scene_is_a_scene_or_a_scene_error(data):
    try:
        scene = parse_scene(data)
    except SceneError as exc:
        assert str(exc)
        return
    assert isinstance(scene, Scene)
