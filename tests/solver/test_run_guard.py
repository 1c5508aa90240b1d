"""Runs that go wrong stop, say where and exit 3; runs that do not go wrong are left alone."""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest

from tests.support import ROOT, column_scene
from dlsm_plugin.solver import simulation
from dlsm_plugin.cli import main
from dlsm_plugin.solver.integrator import CentralDifference
from dlsm_plugin.solver.run_guard import CHECK_EVERY, MARGIN, RunGuard
from dlsm_plugin.scene.parse import load_scene, parse_scene
from dlsm_plugin.solver.simulation import Simulation, write_run


def _periodic_column(**extra):
    """One particle per layer (periodic sides), 100 layers: a spread from one particle stays symmetric."""
    s = column_scene(length=0.1, d=1e-3, probes=[("mid", 0.05), ("far", 0.01)], **extra)
    s["boundaries"].update({f"{a}{e}": "periodic" for a in "xz" for e in ("min", "max")})
    return s


class _NaNAt:
    """A force term (regions.base.ForceTerm) that writes NaN into one particle's force at one step."""

    def __init__(self, particle: int, step: int, dt: float):
        self.particle, self.step, self.dt = particle, step, dt

    def __call__(self, t, u, v, f):
        if round(t / self.dt) == self.step:
            f[3 * self.particle + 1] = np.nan


def _assert_probes_finite(r):
    assert len(r.time) > 0
    for fields in r.probes.values():
        for a in fields.values():
            assert np.isfinite(a).all()


@pytest.mark.parametrize("inject, found", [(41, 48), (57, 60)], ids=["next-check", "before-checkpoint"])
def test_nan_in_one_particle_stops_the_run_there(inject, found, tmp_path):
    s = _periodic_column()
    s["output"] = {"checkpoint_every": 20}
    sim = Simulation(parse_scene(s))
    X = sim.region.X[: sim.region.n_owned]
    i = int(np.argmin(np.abs(X[:, 1] - 0.06)))
    sim.region.force_terms.append(_NaNAt(i, inject, sim.dt))
    r = sim.run(progress=False, out=tmp_path)
    write_run(r, tmp_path, sim.scene)

    f = r.failure
    assert f is not None and not r.summary["completed"] and not r.interrupted
    assert f.what == "non-finite velocity" and f.particle == i  # where it began, not where it spread
    assert f.position == pytest.approx(tuple(X[i]))
    # found at the next check or before the checkpoint due after 60 steps: no checkpoint of that
    # state is written, the one of step 40 stays
    assert f.step == found and r.summary["steps_done"] == found
    assert int(np.load(tmp_path / "checkpoint.npz")["step_index"]) == 40
    _assert_probes_finite(r)
    assert r.time[-1] < found * sim.dt
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["completed"] is False
    assert summary["failure"] == {
        "step": found,
        "time": pytest.approx(found * sim.dt),
        "what": "non-finite velocity",
        "particle": i,
        "position": pytest.approx(list(X[i])),
    }
    with h5py.File(tmp_path / "probes.h5") as h5:
        assert not h5.attrs["completed"]


def test_nan_set_by_hand_between_two_calls():
    sim = Simulation(parse_scene(_periodic_column()))
    sim.run(progress=False, stop_after_steps=30)
    i = int(np.argmin(np.abs(sim.region.X[: sim.region.n_owned, 1] - 0.04)))
    sim.integrator.v[3 * i] = np.nan
    r = sim.run(progress=False)
    assert r.failure.particle == i and r.failure.step == 32 and not r.summary["completed"]
    _assert_probes_finite(r)


def test_unstable_step_is_caught():
    sim = Simulation(parse_scene(column_scene(length=0.1, d=1e-3, probes=[("mid", 0.05)])))
    sim.integrator = CentralDifference(sim.region, 1.5 * sim.dt_critical)
    r = sim.run(progress=False)
    f = r.failure
    assert f is not None and not r.summary["completed"]
    assert 0 < f.step < sim.n_steps and f.step % CHECK_EVERY == 0
    assert "kinetic energy" in f.what or "non-finite" in f.what
    lo, hi = sim.scene.domain.bounds
    assert np.all(np.asarray(f.position) >= np.asarray(lo) - 1e-12)
    assert np.all(np.asarray(f.position) <= np.asarray(hi) + 1e-12)
    assert 0 <= f.particle < sim.region.n_owned
    _assert_probes_finite(r)


def test_dlsm_run_exits_3_and_writes_the_failure(tmp_path, monkeypatch, capsys):
    # a step 1.5 x the critical one, as if the scene had asked for it
    monkeypatch.setattr(
        simulation,
        "choose_step",
        lambda tc, dt_crit, what="": (1.5 * dt_crit, math.ceil(tc.duration / (1.5 * dt_crit))),
    )
    out = tmp_path / "run"
    assert main(["run", str(ROOT / "examples" / "single_joint.toml"), "--out", str(out), "--quiet"]) == 3
    err = capsys.readouterr().err.strip().splitlines()[-1]
    summary = json.loads((out / "summary.json").read_text())
    f = summary["failure"]
    assert summary["completed"] is False and summary["steps_done"] == f["step"] < summary["n_steps"]
    assert set(f) == {"step", "time", "what", "particle", "position"} and len(f["position"]) == 3
    assert err.startswith(f"run failed at step {f['step']} (t = ") and f"at particle {f['particle']} (" in err
    assert str(out) in err and "no checkpoint" in err
    assert (out / "probes.h5").is_file() and not (out / "checkpoint.npz").exists()


def test_example_run_does_not_trip_the_guard():
    sim = Simulation(load_scene(ROOT / "examples" / "joint_set.toml"))
    assert RunGuard(sim.integrator, sim.dt_critical, sim.n_steps).kind == "energy"
    r = sim.run(progress=False)
    assert r.failure is None and r.summary["completed"] and "failure" not in r.summary


def test_energy_bound_holds_without_the_margin():
    """KE <= B / (1 - (dt/dt_crit)^2) at every step: the bound is rigorous, the margin is slack."""
    sim = Simulation(
        parse_scene(
            column_scene(
                length=0.05,
                d=1e-3,
                joints=[{"point": [0.0, 0.0255, 0.0], "normal": [0.0, 1.0, 0.0], "kn": 5e12, "ks": 2e12}],
            )
        )
    )
    guard = RunGuard(sim.integrator, sim.dt_critical, sim.n_steps)
    integ, m = sim.integrator, sim.region.mass
    worst = 0.0
    for n in range(sim.n_steps):
        integ.step()
        ke = 0.5 * float(np.dot(m * integ.v, integ.v))
        worst = max(worst, ke / (guard.limit[n + 1] / MARGIN))
    assert 0.05 < worst <= 1.0


def test_a_model_without_source_stays_at_rest():
    s = column_scene(length=0.02, d=1e-3)
    del s["source"]
    s["time"]["duration"] = 2e-6
    r = Simulation(parse_scene(s)).run(progress=False)
    assert r.failure is None and r.summary["completed"]


def test_coupled_run_reports_the_failure(monkeypatch):
    pytest.importorskip("dolfinx_solver")
    monkeypatch.setattr(
        simulation,
        "choose_step",
        lambda tc, dt_crit, what="": (1.5 * dt_crit, math.ceil(tc.duration / (1.5 * dt_crit))),
    )
    s = column_scene(length=0.06, width_cells=2, d=1e-3, wavelength_d=40, probes=[("fem", 0.045), ("dlsm", 0.015)])
    s["fem"] = {"h": 2e-3, "regions": [{"box": [[0, 0.03, 0], [2e-3, 0.06, 2e-3]]}]}
    sim = Simulation(parse_scene(s))
    r = sim.run(progress=False)
    f = r.summary["failure"]
    assert r.failure is not None and not r.summary["completed"] and 0 < f["step"] < sim.n_steps
    assert (f["particle"] is None) != ("node" not in f)
    assert 0.0 <= f["position"][1] <= 0.06
    _assert_probes_finite(r)


def test_dlsm_validate_reports_a_failed_run_as_a_failure(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(
        simulation,
        "choose_step",
        lambda tc, dt_crit, what="": (1.5 * dt_crit, math.ceil(tc.duration / (1.5 * dt_crit))),
    )
    assert main(["validate", "--out", str(tmp_path), "--quick", "--only", "intact_lr"]) == 3
    assert "error: run failed at step " in capsys.readouterr().err
    assert not (tmp_path / "report.md").exists()
