"""Nothing lost: an interrupted run writes a checkpoint and flushes its probes; ``--resume``
continues it, and the result is bit for bit the uninterrupted run's."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from dlsm_plugin.cli import main
from dlsm_plugin.io.files import read_probes_h5
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation, write_run

from tests.support import column_scene, stateful_joint_column, TESTS, write_toml

HERE = TESTS


def _column(**extra):
    s = column_scene(
        length=0.05,
        d=1e-3,
        probes=[("near", 0.04), ("far", 0.01)],
        joints=[{"point": [0.0, 0.0255, 0.0], "normal": [0.0, 1.0, 0.0], "kn": 5e12, "ks": 2e12}],
    )
    s["output"] = {"fields_every": 25, "fields": ["velocity", "stress"]}
    s.update(extra)
    return s


def _rotated():
    # inclined viscous faces: the explicit off-diagonal dashpots carry state (v[n-3/2]) across the checkpoint
    d = 2e-3
    return {
        "geometry": {
            "builder": str(HERE / "gmsh_models.py") + ":rotated_box",
            "parameters": {"size": [0.02, 0.02, d], "angle_deg": 30.0},
        },
        "material": {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987},
        "lattice": {"diameter": d, "origin": [0.0, 0.0, 0.0], "rotation_deg": 30.0},
        "source": {"surface": "ymax", "pulse": "half-sine", "frequency": 2e5},
        "boundaries": {"ymin": "viscous", "xmin": "viscous", "xmax": "viscous", "zmin": "roller", "zmax": "roller"},
        "probes": [{"name": "mid", "point": [0.0, 0.012, 0.001]}],
        "time": {"duration": 2e-5},
        "output": {"fields_every": 10, "fields": ["displacement"]},
    }


def _stateful():
    # joints with state (closure, slip, a tensile break): their state crosses the checkpoint
    s = stateful_joint_column()
    s["output"] = {"fields_every": 25, "fields": ["velocity", "joint_closure", "joint_slip"]}
    return s


def _run_through(scene_dict, out: Path, stop_after=None):
    scene = parse_scene(scene_dict)
    sim = Simulation(scene)
    r = sim.run(progress=False, out=out, stop_after_steps=stop_after)
    write_run(r, out, scene)
    return sim, r


def _h5_arrays(path):
    out = {}
    with h5py.File(path, "r") as h5:
        h5.visititems(lambda name, obj: out.__setitem__(name, obj[...]) if isinstance(obj, h5py.Dataset) else None)
    return out


def _coupled():
    # FEM above, particles with a joint below: the coupled [fem] model through the same checkpoints
    pytest.importorskip("dolfinx_solver")
    s = column_scene(
        length=0.03,
        width_cells=2,
        d=1e-3,
        wavelength_d=20,
        probes=[("fem", 0.025), ("dlsm", 0.005)],
        joints=[{"point": [0.0, 0.0105, 0.0], "normal": [0.0, 1.0, 0.0], "kn": 5e12, "ks": 2e12}],
    )
    s["fem"] = {"h": 2e-3, "regions": [{"box": [[0, 0.016, 0], [2e-3, 0.03, 2e-3]]}]}
    s["output"] = {"fields_every": 20, "fields": ["velocity", "stress"]}
    return s


def _gmsh_coupled():
    # the same drawn in gmsh: gmsh tetrahedra above and below a jointed particle layer
    pytest.importorskip("dolfinx_solver")
    from coupling.studies import GMSH_COLUMN_BUILDER

    d, L = 1e-3, 0.024
    layers = [["fem_low", 0.0, 0.008], ["rock", 0.008, 0.016], ["fem_high", 0.016, L]]
    return {
        "geometry": {
            "builder": GMSH_COLUMN_BUILDER,
            "parameters": {"length": L, "width": 2 * d, "layers": layers, "joints": [0.0125], "mesh_size": d},
        },
        "material": {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987},
        "lattice": {"diameter": d, "origin": [0.0, 0.0, 0.0]},
        "fem": {"volumes": ["fem_low", "fem_high"]},
        "joints": [{"surface": "joint0", "kn": 5e12, "ks": 2e12}],
        "source": {"surface": "ymax", "pulse": "half-sine", "frequency": 1e5},
        "boundaries": {"ymin": "viscous", "xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller"},
        "probes": [{"name": "fem", "point": [d, 0.02, d]}, {"name": "dlsm", "point": [d, 0.01, d]}],
        "time": {"duration": 1e-5},
        "output": {"fields_every": 20, "fields": ["velocity", "stress"]},
    }


@pytest.mark.parametrize(
    "make",
    [_column, _rotated, _coupled, _gmsh_coupled, _stateful],
    ids=["box-column-with-joint", "gmsh-inclined-dashpots", "coupled-fem", "coupled-gmsh", "joint-laws-with-state"],
)
def test_resumed_run_is_bit_identical(make, tmp_path):
    ref_dir, cut_dir = tmp_path / "ref", tmp_path / "cut"
    sim_ref, ref = _run_through(make(), ref_dir)
    n = sim_ref.n_steps
    assert ref.summary["completed"] and not ref.interrupted
    assert (
        ref.summary["model"] == ("coupled" if make in (_coupled, _gmsh_coupled) else "particles")
        and ref.model is sim_ref.model
    )

    # stop a third of the way (not on a field or record step boundary on purpose)
    stop = n // 3 + 1
    sim_cut, part = _run_through(make(), cut_dir, stop_after=stop)
    assert part.interrupted and not part.summary["completed"]
    assert (cut_dir / "checkpoint.npz").is_file()
    t_part, _ = read_probes_h5(cut_dir / "probes.h5")  # flushed: the records so far
    assert len(t_part) == len(part.time) > 0
    with h5py.File(cut_dir / "probes.h5") as h5:
        assert not h5.attrs["completed"]

    scene = parse_scene(make())
    sim = Simulation(scene)
    sim.restore(cut_dir / "checkpoint.npz")
    assert sim.integrator.step_index == stop
    r = sim.run(progress=False, out=cut_dir)
    write_run(r, cut_dir, scene)
    assert r.summary["completed"] and r.summary["resumed_from_step"] == stop

    a, b = _h5_arrays(ref_dir / "probes.h5"), _h5_arrays(cut_dir / "probes.h5")
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k]), k  # bit-identical
    assert sim._field_state == sim_ref._field_state and len(sim._field_state["steps"]) > 2
    series = ["fields"] + (["fem_fields"] if make is _coupled else [])
    for name in series:
        snaps_a = sorted(p.name for p in (ref_dir / name).glob("step_*.h5"))
        snaps_b = sorted(p.name for p in (cut_dir / name).glob("step_*.h5"))
        assert snaps_a == snaps_b and snaps_a
        for snap in (snaps_a[len(snaps_a) // 2], snaps_a[-1]):
            fa, fb = _h5_arrays(ref_dir / name / snap), _h5_arrays(cut_dir / name / snap)
            assert fa.keys() == fb.keys() and all(np.array_equal(fa[k], fb[k]) for k in fa)
        assert (ref_dir / f"{name}.xdmf").read_text() == (cut_dir / f"{name}.xdmf").read_text()


def test_resume_refuses_another_scene(tmp_path):
    _run_through(_column(), tmp_path, stop_after=10)
    other = _column()
    other["material"]["density"] = 2500.0
    sim = Simulation(parse_scene(other))
    from dlsm_plugin.errors import SceneError

    with pytest.raises(SceneError, match="different scene"):
        sim.restore(tmp_path / "checkpoint.npz")


def test_periodic_checkpoints(tmp_path):
    s = _column()
    s["output"]["checkpoint_every"] = 20
    sim, r = _run_through(s, tmp_path, stop_after=50)
    ck = np.load(tmp_path / "checkpoint.npz")
    assert int(ck["step_index"]) == 50  # the interruption's, after the periodic ones


@pytest.mark.slow
def test_sigint_to_a_subprocess_then_resume(tmp_path):
    """SIGINT during ``dlsm run``: exit 130, probes flushed, checkpoint; ``--resume`` == uninterrupted."""
    s = column_scene(length=0.1, d=1e-3, probes=[("mid", 0.05)])
    s["time"]["duration"] = 8000 * 1.5e-7  # 8k steps: long enough to be interrupted
    s["time"]["dt"] = 1.5e-7
    s["time"]["record_every"] = 20
    s["output"] = {"checkpoint_every": 200}
    scene_path = tmp_path / "column.toml"
    write_toml(scene_path, s)
    out = tmp_path / "cut"
    env = dict(os.environ, NUMBA_THREADING_LAYER="omp")
    proc = subprocess.Popen(
        [sys.executable, "-m", "dlsm_plugin.cli", "run", str(scene_path), "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    t0 = time.time()
    while not (out / "checkpoint.npz").exists():
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < 300
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err
    ck = np.load(out / "checkpoint.npz")
    assert 0 < int(ck["step_index"]) < 8000
    t_part, _ = read_probes_h5(out / "probes.h5")
    assert len(t_part) == int(ck["rec_count"])

    assert main(["run", str(scene_path), "--out", str(out), "--resume", "--quiet"]) == 0
    assert not (out / "checkpoint.npz").exists()  # a finished run leaves no checkpoint
    ref = tmp_path / "ref"
    assert main(["run", str(scene_path), "--out", str(ref), "--quiet"]) == 0
    a, b = _h5_arrays(ref / "probes.h5"), _h5_arrays(out / "probes.h5")
    for k in a:
        assert np.array_equal(a[k], b[k]), k
