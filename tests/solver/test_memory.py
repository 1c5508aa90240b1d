"""The memory estimate (dlsm_plugin.solver.memory): a run that does not fit is refused from the scene
alone, naming the key that drives the estimate; the estimate against a built model."""

from __future__ import annotations

import copy

import pytest

from dlsm_plugin.errors import SceneError
from dlsm_plugin.scene.parse import parse_scene
from tests.support import TESTS
from tests.support import VALID_SCENE as VALID
from tests.support import run_refused as _run_text

HERE = TESTS

LONG = HERE / "bad_scenes" / "duration_too_long.toml"  # a valid scene but for its duration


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
    for obj in (region.lattice, region, region.plan, region._rows):  # (_rows: the bond rows and constants)
        for v in (obj if isinstance(obj, dict) else vars(obj)).values():
            if isinstance(v, np.ndarray) and id(v) not in seen and (v.base is None or id(v.base) not in seen):
                seen.add(id(v))
                kept += v.nbytes
    est = estimate_run_memory(scene)
    if rotation == 0.0:
        assert est["counts"]["particles"] == region.n_particles  # prod(side / d + 1): exact
    assert est["counts"]["particles"] == pytest.approx(region.n_particles, rel=0.15)
    assert est["particles"] + est["bonds"] + est["plans"] == pytest.approx(kept, rel=0.2)
    assert est["total"] > kept and set(est) >= {"particles", "bonds", "plans", "probes", "fields", "fem", "total"}


PEAK_SCRIPT = """
import json, sys
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region
from dlsm_plugin.solver.integrator import CentralDifference
from dlsm_plugin.solver.memory import estimate_run_memory

def status(key):
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) * 1024 for line in f if line.startswith(key))

def scene(n, rotation=0.0, joints=0, shares="area"):
    L = (n - 1) * 1e-3
    s = {"material": {"density": 2700.0, "youngs_modulus": 50e9, "poisson_ratio": 0.2987},
         "lattice": {"diameter": 1e-3, "rotation_deg": rotation}, "domain": {"box": [[0, 0, 0], [L] * 3], "reduce": False},
         "solver": {"path": "csr", "joint_shares": shares}, "time": {"duration": 1e-6}}
    if joints:  # parallel joints across the box, off the lattice planes
        s["joints"] = [{"point": [L / 2, L * (k + 1) / (joints + 1) + 0.37e-3, L / 2], "normal": [0.1, 1.0, 0.05],
                        "kn": 1e12, "ks": 5e11} for k in range(joints)]
    return parse_scene(s)

rotation, joints, shares = float(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
CentralDifference(build_region(scene(8)), 1e-9).compute_force()  # compile, warm the allocator
if joints:
    CentralDifference(build_region(scene(12, rotation, joints, shares)), 1e-9).compute_force()
sc = scene(int(sys.argv[1]), rotation, joints, shares)
before = status("VmRSS:")
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # VmHWM from here
region = build_region(sc)
region.use_path(sc.solver_path)
CentralDifference(region, 1e-9).compute_force()
est = estimate_run_memory(sc)
print(json.dumps({"peak": status("VmHWM:") - before, "estimate": est["total"], "n": region.n_owned}))
"""


@pytest.mark.parametrize("rotation,joints,shares", [(0.0, 0, "area"), (45.0, 3, "area"), (45.0, 3, "balanced")])
def test_memory_estimate_is_just_above_the_measured_peak_of_a_build(rotation, joints, shares):
    # a 59^3 box on the csr path (2.05e5 particles) in a fresh process: its peak resident set
    # above the process before the build, against the estimate from the scene. The 2e5-1e6 boxes
    # of the module docstring peak at 0.89-0.91 of it, the rotated box with three joints at 0.88,
    # with balanced joint shares (joints/shares.py: its sub-regions, one at a time) at 0.88;
    # the allocator's reuse of the warm-up's memory moves a 2e5 box's figure by a few MB (~2 %),
    # hence the lower bound 0.85
    import json
    import os
    import subprocess
    import sys

    if not os.access("/proc/self/clear_refs", os.W_OK):
        pytest.skip("needs /proc/self/clear_refs to reset the peak resident set")
    env = dict(os.environ, PYTHONPATH=str(TESTS.parent))
    args = ["59", str(rotation), str(joints), shares]
    p = subprocess.run([sys.executable, "-c", PEAK_SCRIPT, *args], env=env, capture_output=True, text=True, check=True)
    r = json.loads(p.stdout.strip().splitlines()[-1])
    assert r["n"] == 59**3 if rotation == 0.0 else r["n"] == pytest.approx(59**3, rel=0.05)
    assert 0.85 * r["estimate"] <= r["peak"] <= r["estimate"], r
