"""Named parts through entry points (dlsm_plugin.registry), and a plugin package's pulse."""

import importlib.util
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

from dlsm_plugin import registry
from dlsm_plugin.errors import SceneError
from dlsm_plugin.sources.pulses import HalfSine, make_pulse
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation

from conftest import column_scene, write_toml

PLUGIN = Path(__file__).resolve().parents[1] / "examples" / "plugin_pulse" / "dlsm_example_pulse" / "__init__.py"


def test_builtin_pulses_are_entry_points():
    names = {ep.name for ep in entry_points(group="dlsm_plugin.pulses")}
    assert {"half-sine", "sine", "ricker", "tabulated"} <= names
    assert isinstance(make_pulse("half-sine", frequency=2e4), HalfSine)


def test_unknown_pulse_is_refused_with_the_known_names():
    s = column_scene(length=0.01)
    s["source"]["pulse"] = "gausian"
    with pytest.raises(SceneError, match=r"source\.pulse.*allowed: half-sine, ricker, sine, tabulated"):
        parse_scene(s)


@pytest.fixture
def gaussian():
    spec = importlib.util.spec_from_file_location("dlsm_example_pulse", PLUGIN)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["dlsm_example_pulse"] = mod           # dataclasses look their module up there
    spec.loader.exec_module(mod)
    registry.register(registry.PULSES, "gaussian", mod.Gaussian)      # the test hook (pip install -e does the same)
    yield mod.Gaussian
    registry.unregister(registry.PULSES, "gaussian")
    sys.modules.pop("dlsm_example_pulse", None)


def test_plugin_pulse_runs_a_scene(gaussian):
    # the example plugin's Gaussian through a roller column (lambda ~ 40 d at f): its peak arrives
    # undistorted to the lattice's dispersion (< 1 % at this resolution) and on time
    from dlsm_plugin.material import PAPER_ROCK

    d = 1e-3
    f = PAPER_ROCK.Cp / (60 * d)
    s = column_scene(length=0.1, d=d, frequency=f, probes=[("far", 0.02)], duration=0.08 / PAPER_ROCK.Cp + 3 / f)
    s["source"]["pulse"] = "gaussian"
    r = Simulation(parse_scene(s)).run(progress=False)
    v = -r.probes["far"]["velocity"][:, 1]
    assert r.summary["completed"]
    assert v.max() == pytest.approx(1.0, abs=0.01)
    assert r.time[np.argmax(v)] == pytest.approx(0.08 / PAPER_ROCK.Cp + 1.5 / f, abs=0.05 / f)
    assert "gaussian" in registry.names(registry.PULSES)


def test_installed_plugin_is_found_by_its_entry_point(tmp_path):
    # the example plugin installed as a package (into a folder on PYTHONPATH, as pip would into a
    # venv): its entry point makes "gaussian" a pulse for `dlsm run` and `dlsm vws`, no import needed
    import json
    import os
    import subprocess

    pytest.importorskip("setuptools")
    plugin = PLUGIN.parents[1]
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--no-index", "--target", str(target), str(plugin)], check=True)
    s = column_scene(length=0.02, d=1e-3, probes=[("far", 0.005)])
    s["source"]["pulse"] = "gaussian"
    scene = tmp_path / "g.toml"
    write_toml(scene, s)
    env = dict(os.environ, PYTHONPATH=str(target))
    cli = [sys.executable, "-c", "import sys; from dlsm_plugin.cli import main; sys.exit(main(sys.argv[1:]))"]
    r = subprocess.run(cli + ["run", str(scene), "--out", str(tmp_path / "out"), "--quiet"], env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["completed"]
    r = subprocess.run(cli + ["vws", "--pulse", "gaussian", "--frequency", "2e4", "--kn", "1e12", "--json"],
                       env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
