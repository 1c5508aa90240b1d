"""The fused stepping path (solver/fused.py) gives the per-step loop's floats, bit for bit."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from dlsm_plugin.errors import SceneError
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver import fused
from dlsm_plugin.solver.integrator import CentralDifference
from dlsm_plugin.solver.simulation import Simulation, write_run
from tests.support import TESTS, column_scene, stateful_joint_column

ROCK = {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987}


def _joint_set():
    """examples/joint_set.toml in small: a periodic column one particle wide, three joints."""
    joints = [
        {"point": [0.0, y, 0.0], "normal": [0.0, 1.0, 0.0], "kn": 2e12, "ks": 2e12} for y in (0.0205, 0.0305, 0.0405)
    ]
    s = column_scene(length=0.06, d=1e-3, probes=[("in", 0.05), ("out", 0.01)], joints=joints)
    s["boundaries"].update({f"{a}{e}": "periodic" for a in "xz" for e in ("min", "max")})
    s["probes"].append({"name": "point", "point": [0.0, 0.03, 0.0]})
    return s


def _ricker_column():
    """Roller sides, a Ricker pulse (its vectorised values differ from the scalar ones), every 3rd step."""
    s = column_scene(length=0.04, width_cells=2, d=1e-3, pulse="ricker", probes=[("mid", 0.02)])
    s["time"]["record_every"] = 3
    return s


def _gmsh_box():
    d = 2e-3
    return {
        "geometry": {"builder": str(TESTS / "gmsh_models.py") + ":box", "parameters": {"size": [0.008, 0.03, 0.008]}},
        "material": ROCK,
        "lattice": {"diameter": d},
        "source": {"surface": "ymax", "pulse": "sine", "frequency": 1e5, "cycles": 2.0},
        "boundaries": {"ymin": "viscous", "xmin": "roller", "xmax": "viscous", "zmin": "roller", "zmax": "roller"},
        "probes": [
            {"name": "mid", "point": [0.004, 0.015, 0.004], "average": "plane"},
            {"name": "p", "point": [0.003, 0.01, 0.005]},
        ],
        "time": {"duration": 3e-5},
    }


def _assert_same_run(a, b):
    assert np.array_equal(a.time, b.time) and len(a.time) > 0
    assert a.probes.keys() == b.probes.keys()
    for name, fields in a.probes.items():
        for q, arr in fields.items():
            assert np.array_equal(arr, b.probes[name][q]), (name, q)  # bit-identical


@pytest.mark.parametrize(
    "make",
    [_joint_set, _ricker_column, _gmsh_box, stateful_joint_column],
    ids=["joint-set", "ricker-every-3", "gmsh", "joint-laws-with-state"],
)
def test_fused_run_is_bit_identical(make):
    ref = Simulation(parse_scene(make()), stepping="python")
    a = ref.run(progress=False)
    sim = Simulation(parse_scene(make()))
    b = sim.run(progress=False)
    assert a.summary["stepping"] == "python" and b.summary["stepping"] == "fused"
    assert a.summary["completed"] and b.summary["completed"]
    _assert_same_run(a, b)
    for x in ("u", "v", "f"):
        assert np.array_equal(getattr(ref.integrator, x), getattr(sim.integrator, x)), x
    assert ref.integrator.t == sim.integrator.t and ref.integrator.step_index == sim.integrator.step_index
    assert np.array_equal(ref.region.eps, sim.region.eps)
    for ga, gb in zip(ref.region.pairs.groups, sim.region.pairs.groups, strict=True):
        assert np.array_equal(ga.state, gb.state)  # the joints' state too


def _h5_arrays(path):
    out = {}
    with h5py.File(path, "r") as h5:
        h5.visititems(lambda name, obj: out.__setitem__(name, obj[...]) if isinstance(obj, h5py.Dataset) else None)
    return out


def test_fields_checkpoints_and_resume_match_the_per_step_loop(tmp_path):
    s = _joint_set()
    s["output"] = {"fields_every": 7, "fields": ["velocity", "stress"], "checkpoint_every": 20}
    ref_dir, cut_dir = tmp_path / "ref", tmp_path / "cut"
    ref = Simulation(parse_scene(s), stepping="python")
    a = ref.run(progress=False, out=ref_dir)
    write_run(a, ref_dir, ref.scene)

    stop = ref.n_steps // 3 + 5  # not on a field, guard or checkpoint step
    cut = Simulation(parse_scene(s))
    part = cut.run(progress=False, out=cut_dir, stop_after_steps=stop)
    assert part.interrupted and part.summary["stepping"] == "fused" and cut.integrator.step_index == stop
    sim = Simulation(parse_scene(s))
    sim.restore(cut_dir / "checkpoint.npz")
    b = sim.run(progress=False, out=cut_dir)
    write_run(b, cut_dir, sim.scene)
    assert b.summary["completed"] and b.summary["stepping"] == "fused"

    pa, pb = _h5_arrays(ref_dir / "probes.h5"), _h5_arrays(cut_dir / "probes.h5")
    assert pa.keys() == pb.keys() and all(np.array_equal(pa[k], pb[k]) for k in pa)
    snaps = sorted(p.name for p in (ref_dir / "fields").glob("step_*.h5"))
    assert snaps == sorted(p.name for p in (cut_dir / "fields").glob("step_*.h5")) and len(snaps) > 5
    for snap in snaps:
        fa, fb = _h5_arrays(ref_dir / "fields" / snap), _h5_arrays(cut_dir / "fields" / snap)
        assert fa.keys() == fb.keys() and all(np.array_equal(fa[k], fb[k]) for k in fa), snap


def test_a_failure_is_found_at_the_same_step():
    failures = []
    for stepping in ("python", "auto"):
        sim = Simulation(parse_scene(_joint_set()), stepping=stepping)
        sim.integrator = CentralDifference(sim.region, 1.5 * sim.dt_critical)
        r = sim.run(progress=False)
        assert r.summary["stepping"] == ("python" if stepping == "python" else "fused")
        failures.append(r)
    a, b = failures
    assert a.failure is not None and a.failure == b.failure and a.summary["steps_done"] == b.summary["steps_done"]
    _assert_same_run(a, b)


def test_force_terms_large_models_and_requests_fall_back_to_the_per_step_loop(monkeypatch):
    sim = Simulation(parse_scene(_joint_set()))
    sim.region.force_terms.append(lambda t, u, v, f: None)
    assert sim.run(progress=False, stop_after_steps=5).summary["stepping"] == "python"
    monkeypatch.setattr(fused, "FUSED_MAX_PARTICLES", 10)
    monkeypatch.setattr(fused.workers, "n_threads", lambda: 2)
    sim = Simulation(parse_scene(_joint_set()))
    assert sim.run(progress=False, stop_after_steps=5).summary["stepping"] == "python"  # threads win
    sim.stepping = "fused"
    assert sim.run(progress=False, stop_after_steps=5).summary["stepping"] == "fused"
    with pytest.raises(SceneError, match="stepping"):
        Simulation(parse_scene(_joint_set()), stepping="threads")


@pytest.mark.parametrize("fold", [True, False], ids=["folded", "copied"])
def test_images_are_read_only_where_the_plan_needs_them(fold):
    """With folded images the span neither fills the images' u (but on its last step, as the loop
    leaves them) nor updates their held dofs; a plan that gathers them fills them every step."""
    from dlsm_plugin.bonds.dlsm.csr_plan import plan_region

    runs = []
    for stepping in ("python", "auto"):
        sim = Simulation(parse_scene(_joint_set()), stepping=stepping)
        sim.region._plan = plan_region(sim.region, fold=fold)
        if stepping == "auto":
            st = fused.FusedStepper.of(sim)
            assert st is not None and st.halo_every_step == (not fold)
            assert st.n_update == 3 * sim.region.n_owned  # images are held dofs
            assert np.all(st.pairs[1] < sim.region.n_owned)  # joint bonds to images read masters
        runs.append((sim, sim.run(progress=False, stop_after_steps=37)))  # ends inside a span
    (ref, a), (sim, b) = runs
    assert b.summary["stepping"] == "fused"
    _assert_same_run(a, b)
    for x in ("u", "v", "f"):
        assert np.array_equal(getattr(ref.integrator, x), getattr(sim.integrator, x)), x
    assert np.array_equal(ref.region.eps, sim.region.eps)
