"""Issue 2's bad values stop `dlsm run` before any kernel starts, naming the key and the range."""

import tomllib
from pathlib import Path

import pytest

from dlsm_plugin.cli import main

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "intact_column.toml"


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
