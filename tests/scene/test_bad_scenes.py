"""Bad input: every malformed scene is refused before any time step, with one clear line.

The corpus in tests/bad_scenes/ holds TOML scenes, each with a ``# expect: <text>`` comment: the
error message must contain that text, ``dlsm run`` must exit with code 2 and print no traceback.
Issue 2's bad values in the intact-column example stop `dlsm run` the same way, naming the key and the range.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from dlsm_plugin.cli import main
from tests.support import ROOT, TESTS
from tests.support import run_refused as _run_text

HERE = TESTS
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


def test_lattice_too_coarse_for_a_rotated_box_names_diameter_and_box(tmp_path, capsys):
    err = _run_text((HERE / "bad_scenes" / "lattice_too_coarse_rotated.toml").read_text(), tmp_path, capsys)
    assert "lattice.diameter = 0.001" in err and "domain.box" in err
    assert "use a smaller lattice.diameter or a larger domain.box" in err


# --- issue 2's bad values in the intact-column example ---------------------------------------------

EXAMPLE = ROOT / "examples" / "intact_column.toml"


def _scene_text(**changes):
    text = EXAMPLE.read_text()
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    return text


@pytest.mark.parametrize(
    "old,new,needles",
    [
        ("youngs_modulus = 27.878e9", "youngs_modulus = -27.878e9", ["material.youngs_modulus", "0 < value"]),
        ("poisson_ratio = 0.2987", "poisson_ratio = 0.5", ["material.poisson_ratio", "-1 < value < 0.5"]),
        ("point = [0.001, 0.05, 0.001]", "point = [0.001, 0.5, 0.001]", ["probes[1].point", "inside domain.box"]),
        ('face = "ymax"', 'face = "top"', ["source.face", "allowed: xmin"]),
        ('ymin = "viscous"', 'ymn = "viscous"', ["boundaries.ymn", "unknown key", "did you mean"]),
        ('xmin = "roller"', 'xmin = "sticky"', ["boundaries.xmin", "allowed: free, roller"]),
        ("diameter = 0.5e-3", "diameter = 0.0", ["lattice.diameter", "0 < value"]),
        ("duration = 1.2e-4", "duration = -1", ["time.duration"]),
    ],
)
def test_bad_values_are_refused_before_any_kernel(tmp_path, capsys, old, new, needles):
    scene = tmp_path / "bad.toml"
    scene.write_text(_scene_text(**{old: new}))
    assert main(["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)
    assert not (tmp_path / "out" / "probes.h5").exists()


def test_example_is_valid_toml():
    tomllib.loads(EXAMPLE.read_text())
