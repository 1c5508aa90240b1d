"""Named parts through entry points (dlsm_plugin.registry), joint laws by name, and the example plugin
package's parts (a pulse and a joint law)."""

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

from tests.support import column_scene, write_toml

PLUGIN = Path(__file__).resolve().parents[1] / "examples" / "plugin_example"  # the package's folder


def _plugin_module(name: str):
    """The example plugin's module ``name`` loaded from its file (as if installed)."""
    spec = importlib.util.spec_from_file_location(f"dlsm_example_{name}", PLUGIN / "dlsm_example_plugin" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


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
    mod = _plugin_module("pulses")
    registry.register(registry.PULSES, "gaussian", mod.Gaussian)  # the test hook (pip install -e does the same)
    yield mod.Gaussian
    registry.unregister(registry.PULSES, "gaussian")
    sys.modules.pop(mod.__name__, None)


@pytest.fixture
def infilled():
    mod = _plugin_module("joints")
    registry.register(registry.JOINT_LAWS, "infilled", mod.Infilled)
    yield mod.Infilled
    registry.unregister(registry.JOINT_LAWS, "infilled")
    sys.modules.pop(mod.__name__, None)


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


def test_bond_law_by_name():
    # "central" is declared in pyproject.toml; until dlsm-plugin is reinstalled the test hook stands in
    if "central" not in {ep.name for ep in entry_points(group=registry.BOND_LAWS)}:
        from dlsm_plugin.bonds.central import LAW as central

        registry.register(registry.BOND_LAWS, "central", central)
    s = column_scene(length=0.01)
    scene = parse_scene(s)
    assert (scene.bond_law, scene.shear) == ("dlsm", "hybrid")
    s["lattice"]["bond_law"] = "lsm"
    with pytest.raises(SceneError, match=r"lattice\.bond_law = 'lsm': allowed: central, dlsm"):
        parse_scene(s)
    s["lattice"].update(bond_law="dlsm", shear="cauchy")
    with pytest.raises(
        SceneError,
        match=r"lattice\.shear = 'cauchy': allowed: 'hybrid', 'volumetric', 'paper' "
        r"\('hybrid' and 'volumetric' are stable for every nu",
    ):
        parse_scene(s)
    s["lattice"].update(bond_law="central", shear="hybrid")
    with pytest.raises(SceneError, match=r"lattice\.shear = 'hybrid': the bond law 'central' has no shear"):
        parse_scene(s)
    del s["lattice"]["shear"]
    scene = parse_scene(s)
    assert (scene.bond_law, scene.shear) == ("central", "")


def _joint(**law) -> dict:
    return {"point": [0.0, 0.0505, 0.0], "normal": [0.0, 1.0, 0.0], **law}


def test_joint_laws_by_name_and_their_keys():
    assert "linear" in registry.names(registry.JOINT_LAWS)
    s = column_scene(length=0.1, joints=[_joint(kn=1e12)])
    j = parse_scene(s).joints[0]
    assert (j.kn, j.ks) == (1e12, 1e12)  # law = "linear" by default, ks = kn
    s["joints"][0].update(law="linear", ks=0.0)
    assert parse_scene(s).joints[0].ks == 0.0
    s["joints"][0]["law"] = "lineer"
    with pytest.raises(SceneError, match=r"joints\[0\]\.law = 'lineer': allowed: barton-bandis, coulomb, linear"):
        parse_scene(s)
    s["joints"][0].update(law="linear", thickness=1e-3)  # another law's key
    with pytest.raises(SceneError, match=r"joints\[0\]\.thickness = 0\.001: unknown key .*known: .*kn, ks, law"):
        parse_scene(s)


def test_plugin_joint_law_keys_are_its_own(infilled):
    s = column_scene(length=0.1, joints=[_joint(law="infilled", thickness=2e-3, fill_youngs_modulus=1e9)])
    with pytest.raises(SceneError, match=r"joints\[0\]\.fill_poisson_ratio = None: is required"):
        parse_scene(s)
    s["joints"][0].update(fill_poisson_ratio=0.5)
    with pytest.raises(SceneError, match=r"joints\[0\]\.fill_poisson_ratio = 0\.5: allowed -1 < value < 0\.5"):
        parse_scene(s)
    s["joints"][0].update(fill_poisson_ratio=0.3, kn=1e12)  # the linear law's key
    with pytest.raises(SceneError, match=r"joints\[0\]\.kn = 1000000000000\.0: unknown key .*fill_poisson_ratio"):
        parse_scene(s)


def test_plugin_joint_law_is_the_linear_joint_of_its_stiffness(infilled):
    # a 2 mm infill of E = 1 GPa, nu = 0.3: kn = M_f / t, ks = G_f / t; the run equals the linear
    # joint of that kn, ks probe for probe, and its transmitted peak is VWS's T (lambda = 120 d)
    from dlsm_plugin.analytic import vws
    from dlsm_plugin.material import PAPER_ROCK
    from dlsm_plugin.sources.pulses import HalfSine

    from dlsm_plugin.joints.laws import JointLaw, Linear

    law = infilled(2e-3, 1e9, 0.3)
    assert isinstance(law, JointLaw) and isinstance(Linear(1e12, 1e12), JointLaw)
    assert law.kn == pytest.approx(1e9 * 0.7 / (1.3 * 0.4) / 2e-3) and law.ks == pytest.approx(1e9 / 2.6 / 2e-3)
    d, L, yj = 1e-3, 0.1, 0.0505
    f = PAPER_ROCK.Cp / (120 * d)
    runs = {}
    for name, params in (
        ("infilled", dict(law="infilled", thickness=2e-3, fill_youngs_modulus=1e9, fill_poisson_ratio=0.3)),
        ("linear", dict(kn=law.kn, ks=law.ks)),
    ):
        s = column_scene(
            length=L, d=d, frequency=f, probes=[("incident", 0.08), ("transmitted", 0.03)], joints=[_joint(**params)]
        )
        runs[name] = Simulation(parse_scene(s)).run(progress=False)
    a, b = runs["infilled"], runs["linear"]
    for probe in ("incident", "transmitted"):
        np.testing.assert_array_equal(a.probes[probe]["velocity"], b.probes[probe]["velocity"])
    vi = -a.probes["incident"]["velocity"][:, 1]
    vt = -a.probes["transmitted"]["velocity"][:, 1]
    t_incident = (L - 0.5 * (yj + 0.08)) / PAPER_ROCK.Cp + 0.5 / f  # before the reflection returns
    T = vws.transmitted_transient(HalfSine(f), 1e-8, law.kn, [L - yj]).T
    assert vt.max() / vi[a.time < t_incident].max() == pytest.approx(T, rel=2e-3)


def test_installed_plugin_is_found_by_its_entry_point(tmp_path):
    # the example plugin installed as a package (into a folder on PYTHONPATH, as pip would into a
    # venv): its entry points make "gaussian" a pulse for `dlsm run` and `dlsm vws` and "infilled" a
    # joint law, no import needed; the infilled joint runs as the linear joint of its kn, ks
    import json
    import os
    import subprocess

    from dlsm_plugin.io.files import read_probes_h5

    pytest.importorskip("setuptools")
    target = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "--target",
            str(target),
            str(PLUGIN),
        ],
        check=True,
    )
    env = dict(os.environ, PYTHONPATH=str(target))
    cli = [sys.executable, "-c", "import sys; from dlsm_plugin.cli import main; sys.exit(main(sys.argv[1:]))"]
    fill = dict(thickness=2e-3, fill_youngs_modulus=1e9, fill_poisson_ratio=0.3)
    kn, ks = 1e9 * 0.7 / (1.3 * 0.4) / 2e-3, 1e9 / 2.6 / 2e-3  # M_f / t, G_f / t
    probes = {}
    for name, law in (("infilled", dict(law="infilled", **fill)), ("linear", dict(kn=kn, ks=ks))):
        s = column_scene(
            length=0.02,
            d=1e-3,
            probes=[("far", 0.005)],
            joints=[{"point": [0.0, 0.0105, 0.0], "normal": [0.0, 1.0, 0.0], **law}],
        )
        s["source"]["pulse"] = "gaussian"
        scene = tmp_path / f"{name}.toml"
        write_toml(scene, s)
        out = tmp_path / name
        r = subprocess.run(
            cli + ["run", str(scene), "--out", str(out), "--quiet"], env=env, capture_output=True, text=True
        )
        assert r.returncode == 0, r.stderr
        assert json.loads((out / "summary.json").read_text())["completed"]
        probes[name] = read_probes_h5(out / "probes.h5")[1]["far"]["velocity"]
    assert np.abs(probes["linear"]).max() > 1e-2  # the pulse has crossed the joint
    np.testing.assert_array_equal(probes["infilled"], probes["linear"])
    r = subprocess.run(
        cli + ["vws", "--pulse", "gaussian", "--frequency", "2e4", "--kn", "1e12", "--json"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
