"""Every example scene runs through `dlsm run` and checks its key number."""

import json

import numpy as np
import pytest

from dlsm_plugin.analytic import vws
from dlsm_plugin.cli import main
from dlsm_plugin.io.files import read_probes_h5
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.sources.pulses import HalfSine
from dlsm_plugin.scene.parse import load_scene
from tests.support import ROOT

EXAMPLES = ROOT / "examples"


def run_example(name, tmp_path):
    out = tmp_path / name
    assert main(["run", str(EXAMPLES / f"{name}.toml"), "--out", str(out), "--quiet"]) == 0
    return read_probes_h5(out / "probes.h5"), json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_intact_column_example(tmp_path):
    (t, probes), summary = run_example("intact_column", tmp_path)
    for key in ("n_particles", "n_bonds", "dt", "n_steps", "wall_time_s", "particle_steps_per_s"):
        assert key in summary
    assert probes["far"]["velocity"].shape == (t.size, 3)
    # lr = 1/420: the exact pulse arrives undistorted (lattice dispersion ~1e-4 over 0.35 m)
    v = -probes["far"]["velocity"][:, 1]
    exact = HalfSine(20e3)(t - 0.35 / PAPER_ROCK.Cp)
    assert np.linalg.norm(v - exact) / np.linalg.norm(exact) < 5e-3


def _peak_ratio(t, probes, t_incident):
    vi = -probes["incident"]["velocity"][:, 1]
    vt = -probes["transmitted"]["velocity"][:, 1]
    return vt.max() / vi[t < t_incident].max()


@pytest.mark.parametrize(
    "name,tol",
    [("single_joint", 5e-3), ("joint_set", 1e-2), pytest.param("rotated_lattice", 1e-2, marks=pytest.mark.slow)],
)
def test_jointed_examples_match_vws(name, tol, tmp_path):
    # the bars at lr ~ 1/420: |T1| within 0.5 %, |TN| and rotated lattices within 1 %
    (t, probes), _ = run_example(name, tmp_path)
    scene = load_scene(EXAMPLES / f"{name}.toml")
    ymax = scene.domain.hi[1]
    ys = sorted((j.point[1] for j in scene.joints), reverse=True)
    T_dlsm = _peak_ratio(t, probes, (ymax - 0.5 * (ys[0] + scene.probes[0].point[1])) / PAPER_ROCK.Cp + 25e-6)
    T_vws = vws.transmitted_transient(HalfSine(20e3), 1e-8, scene.joints[0].kn, [ymax - y for y in ys]).T
    assert T_dlsm == pytest.approx(T_vws, rel=tol)


def test_slipping_joint_example(tmp_path):
    # a Coulomb joint under [initial_stress]: the transmitted S peak is capped at the strength and
    # the slip is the reference's (analytic.coulomb_s), both within the 1 % at lr = 1/100
    from dlsm_plugin.analytic.coulomb_s import Coulomb, s_transient

    (t, probes), summary = run_example("slipping_joint", tmp_path)
    scene = load_scene(EXAMPLES / "slipping_joint.toml")
    y_joint = scene.joints[0].point[1]
    ref = s_transient(HalfSine(20e3), 5e-8, Coulomb(300e9, 3e6, 30.0), [0.0])
    vi, vt = probes["incident"]["velocity"][:, 0], probes["transmitted"]["velocity"][:, 0]
    t_split = (scene.domain.hi[1] - 0.5 * (y_joint + scene.probes[0].point[1])) / PAPER_ROCK.Cs + 25e-6
    assert vt.max() / vi[t < t_split].max() == pytest.approx(ref.T, rel=1e-2)
    state = probes["fault_state"]
    assert state["slip"][-1, 0] == pytest.approx(ref.slip[0][-1], rel=1e-2)
    assert state["normal_stress"] == pytest.approx(3e6, rel=1e-9)
    assert summary["completed"]
