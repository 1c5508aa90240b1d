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
from dlsm_plugin.scene.parse import Scene, parse_scene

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
    assert err.startswith("error: ") and err.count("\n") == 1, err  # one line
    assert not (tmp_path / "out" / "probes.h5").exists()


def test_bad_scene_through_a_subprocess(tmp_path):
    path = HERE / "bad_scenes" / "poisson_half.toml"
    env = dict(os.environ, NUMBA_THREADING_LAYER="omp")
    proc = subprocess.run(
        [sys.executable, "-m", "dlsm_plugin.cli", "run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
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


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated_gmsh_scenes())
def test_mutated_gmsh_scene_is_a_scene_or_a_scene_error(data):
    try:
        scene = parse_scene(data)
    except SceneError as exc:
        assert str(exc)
        return
    assert isinstance(scene, Scene)


# --- second round: memory, coarse lattices, directions, placement at round-off -------------------

LONG = HERE / "bad_scenes" / "duration_too_long.toml"  # a valid scene but for its duration


def _run_text(text: str, tmp_path, capsys) -> str:
    path = tmp_path / "scene.toml"
    path.write_text(text)
    rc = main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert not (tmp_path / "out" / "probes.h5").exists()
    return err


def _no_build(monkeypatch):
    import dlsm_plugin.solver.build as build

    def build_region(scene):
        raise AssertionError("built a model that does not fit")

    monkeypatch.setattr(build, "build_region", build_region)


@pytest.mark.parametrize(
    "duration,limit,needles",
    [
        (
            "1e-5",
            "1e5",
            [
                "lattice.diameter = 0.001: the run needs about",
                "KiB of memory (275 particles at",
                "more than the 97.7 KiB available (DLSM_MEMORY_LIMIT)",
                "use a larger lattice.diameter",
            ],
        ),
        (
            "1e-2",
            "2e6",
            [
                "time.duration = 0.01: the run needs about",
                "probe records",
                "records of 1 probe",
                "(DLSM_MEMORY_LIMIT)",
                "shorten time.duration or raise time.record_every",
            ],
        ),
    ],
)
def test_memory_limit_names_the_key_that_drives_the_estimate(duration, limit, needles, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("DLSM_MEMORY_LIMIT", limit)
    _no_build(monkeypatch)  # refused from the scene alone, before building
    err = _run_text(LONG.read_text().replace("duration = 1e9", f"duration = {duration}"), tmp_path, capsys)
    for needle in needles:
        assert needle in err, (needle, err)


def test_3e8_particles_are_refused_before_the_lattice(tmp_path, capsys, monkeypatch):
    # under the lattice's own guard (4e8 nodes), but 3e8 particles need ~730 GiB
    monkeypatch.setenv("DLSM_MEMORY_LIMIT", str(64 * 2**30))
    _no_build(monkeypatch)
    err = _run_text((HERE / "bad_scenes" / "lattice_too_fine.toml").read_text(), tmp_path, capsys)
    assert "lattice.diameter = 0.001: the run needs about" in err and "3.01e+08 particles" in err
    assert "64 GiB available (DLSM_MEMORY_LIMIT)" in err


def test_duration_1e9_is_refused_with_the_real_limit(tmp_path, capsys, monkeypatch):
    # the probe buffer of this small scene alone would be hundreds of PiB (it used to traceback)
    monkeypatch.delenv("DLSM_MEMORY_LIMIT", raising=False)
    err = _run_text(LONG.read_text(), tmp_path, capsys)
    assert "time.duration = 1000000000.0: the run needs about" in err and "PiB" in err
    assert "probe records" in err and "available" in err


def test_exact_step_count_is_checked_before_the_probe_records(monkeypatch):
    from dlsm_plugin.solver.build import build_region
    from dlsm_plugin.solver.simulation import Simulation

    data = copy.deepcopy(VALID)
    del data["output"]
    data["time"]["duration"] = 1e-3  # ~5000 steps: ~0.6 MB of probe records
    scene = parse_scene(data)
    region = build_region(scene)  # a given region skips the estimate before building
    monkeypatch.setenv("DLSM_MEMORY_LIMIT", "1e5")
    with pytest.raises(SceneError, match=r"time\.duration = 0\.001: the probe records and field output need") as exc:
        Simulation(scene, region=region)
    assert "more than the 97.7 KiB available (DLSM_MEMORY_LIMIT)" in str(exc.value)


def test_bad_memory_limit_variable(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("DLSM_MEMORY_LIMIT", "lots")
    err = _run_text(LONG.read_text().replace("duration = 1e9", "duration = 1e-6"), tmp_path, capsys)
    assert "DLSM_MEMORY_LIMIT = 'lots': must be a number of bytes" in err


@pytest.mark.parametrize("side,rotation", [(0.012, 0.0), (0.02, 30.0)])
def test_memory_estimate_matches_a_built_model(side, rotation):
    # the kept arrays of the lattice, the region, its plan and the integrator (u, v, f, a, b)
    import numpy as np

    from dlsm_plugin.solver.memory import estimate_run_memory
    from dlsm_plugin.solver.build import build_region

    scene = parse_scene(
        {
            "material": VALID["material"],
            "lattice": {"diameter": 1e-3, "rotation_deg": rotation},
            "domain": {"box": [[0, 0, 0], [side] * 3]},
            "time": {"duration": 1e-6},
        }
    )
    region = build_region(scene)
    seen, kept = set(), 5 * 8 * region.n_dof
    for obj in (region.lattice, region, region.plan):
        for v in vars(obj).values():
            if isinstance(v, np.ndarray) and id(v) not in seen and (v.base is None or id(v.base) not in seen):
                seen.add(id(v))
                kept += v.nbytes
    est = estimate_run_memory(scene)
    if rotation == 0.0:
        assert est["counts"]["particles"] == region.n_particles  # prod(side / d + 1): exact
    assert est["counts"]["particles"] == pytest.approx(region.n_particles, rel=0.15)
    assert est["particles"] + est["bonds"] + est["plans"] == pytest.approx(kept, rel=0.2)
    assert est["total"] > kept and set(est) >= {"particles", "bonds", "plans", "probes", "fields", "fem", "total"}


def test_lattice_too_coarse_for_a_rotated_box_names_diameter_and_box(tmp_path, capsys):
    err = _run_text((HERE / "bad_scenes" / "lattice_too_coarse_rotated.toml").read_text(), tmp_path, capsys)
    assert "lattice.diameter = 0.001" in err and "domain.box" in err
    assert "use a smaller lattice.diameter or a larger domain.box" in err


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


def test_joint_through_particle_centres_is_refused_only_inside_its_polygon():
    from dlsm_plugin.solver.build import build_region

    data = copy.deepcopy(VALID)
    data["joints"][0]["point"] = [0.0, 0.005, 0.0]  # the lattice plane y = 5 d
    with pytest.raises(
        SceneError,
        match=r"joints\[0\]\.point = \[0\.0, 0\.005, 0\.0\]: puts the joint plane "
        r"through 25 particle centres.*by d/2 = 0\.0005 m",
    ):
        build_region(parse_scene(data))
    # a polygon between the particles of that plane holds none of them: accepted (deterministic)
    data["joints"][0]["polygon"] = [
        [0.0012, 0.005, 0.0012],
        [0.0018, 0.005, 0.0012],
        [0.0018, 0.005, 0.0018],
        [0.0012, 0.005, 0.0018],
    ]
    with pytest.raises(SceneError, match="cuts no bond"):  # no bond crosses inside it either
        build_region(parse_scene(data))
    data["joints"][0]["polygon"] = [
        [0.0005, 0.005, 0.0005],
        [0.0015, 0.005, 0.0005],
        [0.0015, 0.005, 0.0015],
        [0.0005, 0.005, 0.0015],
    ]  # holds the particle (1, 5, 1) mm
    with pytest.raises(SceneError, match="through 1 particle centres"):
        build_region(parse_scene(data))
