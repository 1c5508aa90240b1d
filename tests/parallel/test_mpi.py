"""The particle model on 2 and 3 MPI ranks (``mpiexec`` from the venv, the MPICH wheel) against one rank.

The ranks' probes must equal the one-rank run's to 1e-12 relative: every owned particle's force is
the one-rank force (its halo is three planes deep, parallel.partition), so what may differ is the
order of a few sums over ranks (a face's area, a plane probe's average: round-off, 1e-16 each,
grown by the steps to ~1e-14). Where no such sum is split the histories are bitwise equal.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dlsm_plugin.scene.parse import load_scene
from dlsm_plugin.solver.simulation import Simulation
from tests.support import ROOT

HERE = Path(__file__).resolve().parent
MPIEXEC = Path(sys.executable).parent / "mpiexec"
pytestmark = pytest.mark.skipif(not MPIEXEC.exists(), reason=f"no mpiexec beside {sys.executable} (the mpich wheel)")
#: relative agreement of the ranks' probes with one rank (module docstring)
RTOL = 1e-12


def _mpi(n: int, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    cmd = [str(MPIEXEC), "-n", str(n), sys.executable, *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _dlsm_one_and_two_ranks(scene: Path, one: Path, two: Path) -> None:
    """``dlsm run scene`` on one rank into ``one`` and under ``mpiexec -n 2`` into ``two``; both succeed."""
    dlsm = str(Path(sys.executable).parent / "dlsm")
    run = [dlsm, "run", str(scene), "--quiet", "--out"]
    assert subprocess.run([*run, str(one)], cwd=ROOT, timeout=300).returncode == 0
    proc = subprocess.run(
        [str(MPIEXEC), "-n", "2", *run, str(two)], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stderr[-3000:]


def _one_rank(scene_path: Path, dt: float | None = None):
    scene = load_scene(scene_path)
    if dt is not None:
        scene = replace(scene, time=replace(scene.time, dt=dt))
    return Simulation(scene).run(progress=False)


def _compare(serial, npz: Path, t_rtol: float = 0.0) -> float:
    """The largest difference of the probes in ``npz`` from ``serial``'s, relative to each
    history's peak; their times equal (to ``t_rtol`` relative: automatic steps found on several
    ranks may differ in the last bits)."""
    got = np.load(npz)
    assert got["t"].shape == serial.time.shape
    assert np.abs(got["t"] - serial.time).max(initial=0.0) <= t_rtol * np.abs(serial.time).max(initial=0.0)
    worst = 0.0
    for name, quantities in serial.probes.items():
        for q, ref in quantities.items():
            x = got[f"{name}/{q}"]
            assert x.shape == ref.shape
            worst = max(worst, float(np.abs(x - ref).max() / (np.abs(ref).max() or 1.0)))
    return worst


@pytest.mark.parametrize("n", [2, 3])
def test_jointed_block_on_ranks_equals_one_rank(n, tmp_path):
    """Mixed faces (viscous, roller, fixed, free), a source face on one rank only, an inclined
    persistent joint across the cut planes and a finite joint; probes by particle and by plane."""
    scene = HERE / "jointed_block.toml"
    out = tmp_path / "probes.npz"
    proc = _mpi(n, str(HERE / "mpi_check.py"), str(scene), str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = np.load(out)
    assert int(got["mismatched"]) == 0  # the halo's constants are the one-rank ones
    summary = json.loads(str(got["summary"]))
    serial = _one_rank(scene)
    assert summary["ranks"] == n and len(summary["particles_per_rank"]) == n
    assert sum(summary["particles_per_rank"]) == summary["n_particles"] == serial.summary["n_particles"]
    assert summary["n_bonds"] == serial.summary["n_bonds"]
    assert _compare(serial, out) <= RTOL


@pytest.mark.parametrize("n", [2, 3])
def test_joint_shares_on_ranks_equal_one_rank(n, tmp_path):
    """The per-particle joint shares (joints/shares.py) on a lattice rotated 30 deg (a column with
    roller sides 20 d apart, periodic along z; the cut planes oblique to the joints), a persistent
    joint and a finite one with an edge inside: every bond's kn_b, ks_b on n ranks is the one-rank
    value. The rows near a joint are computed by the ranks that own them and the solve is made once
    on the gathered rows; what may differ is round-off: the csr plan shares one fit matrix among the
    particles of a run, computed at one of them, and the runs depend on the rank's window
    (measured: 5e-15 relative on the aligned jointed block, bitwise here)."""
    from dlsm_plugin.joints.cut import cut_bonds
    from dlsm_plugin.solver.build import build_particles, scene_geometry

    scene_path = HERE / "rotated_shares.toml"
    out = tmp_path / "shares.npz"
    proc = _mpi(n, str(HERE / "mpi_shares.py"), str(scene_path), str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = np.load(out)
    scene = load_scene(scene_path)
    geometry = scene_geometry(scene)
    region = build_particles(scene, geometry)
    _, provisional = cut_bonds(region.lattice, scene.joints, scene.material, getattr(geometry, "box", geometry))
    p, gi = region.pairs, region.lattice.grid_index
    assert not np.allclose(p.kn, provisional.kn, rtol=1e-3)  # the shares were corrected here
    serial = {(tuple(a), tuple(b)): (kn, ks) for a, b, kn, ks in zip(gi[p.i].tolist(), gi[p.j].tolist(), p.kn, p.ks)}
    split = {
        (tuple(a), tuple(b)): (kn, ks)
        for a, b, kn, ks in zip(got["gi"].tolist(), got["gj"].tolist(), got["kn"], got["ks"])
    }
    assert split.keys() == serial.keys()
    a, b = np.array([serial[k] for k in serial]), np.array([split[k] for k in serial])
    assert np.abs(a - b).max() <= 1e-13 * np.abs(a).max()
    assert np.abs(got["scale"] - 1.0).max() > 0.1  # and on the ranks


@pytest.mark.parametrize(
    ("scene", "what"),
    [
        (HERE / "rotated_block.toml", "a lattice rotated 30 deg: slabs of lattice planes oblique to the faces"),
        (ROOT / "examples" / "joint_set.toml", "periodic sides (x, z) beside the cut axis, eight joints"),
        (HERE / "rotated_sliver.toml", "two joint wedges' slivers trimmed, one in a window's outer plane"),
    ],
)
def test_more_models_on_two_ranks_equal_one_rank(scene, what, tmp_path):
    serial = _one_rank(scene)
    out = tmp_path / "probes.npz"
    proc = _mpi(2, str(HERE / "mpi_check.py"), str(scene), str(out), repr(float(serial.summary["dt"])))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert int(np.load(out)["mismatched"]) == 0, what
    split = json.loads(str(np.load(out)["summary"]))
    assert split.get("trimmed_particles") == serial.summary.get("trimmed_particles"), what
    assert split["n_particles"] == serial.summary["n_particles"], what
    assert _compare(serial, out) <= RTOL, what


@pytest.mark.parametrize("n", [2, 3])
def test_joint_laws_with_state_on_ranks_equal_one_rank(n, tmp_path):
    """Joint state lives with the bond entries of the rank that holds them (a bond's entries on
    two ranks keep the same state); joint probes sum over the ranks: a preloaded inclined Coulomb
    joint that slips and opens across the cut planes, and a finite Barton-Bandis joint."""
    scene = HERE / "jointed_block_state.toml"
    serial = _one_rank(scene)
    assert serial.probes["inclined_state"]["slip"].any()  # it slips
    out = tmp_path / "probes.npz"
    proc = _mpi(n, str(HERE / "mpi_check.py"), str(scene), str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert int(np.load(out)["mismatched"]) == 0
    assert _compare(serial, out) <= RTOL


def test_joint_state_checkpoint_and_resume_on_two_ranks(tmp_path):
    scene = HERE / "jointed_block_state.toml"
    proc = _mpi(2, str(HERE / "mpi_resume.py"), str(scene), str(tmp_path), "137")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _compare(_one_rank(scene), tmp_path / "resumed.npz") <= RTOL


def test_gmsh_cylinder_on_two_ranks_equals_one_rank(tmp_path):
    """The gmsh example: a cylinder with two inclined surface joints, cut across its axis."""
    pytest.importorskip("gmsh")
    scene = ROOT / "examples" / "cylinder_two_joints.toml"
    serial = _one_rank(scene)
    out = tmp_path / "probes.npz"
    proc = _mpi(2, str(HERE / "mpi_check.py"), str(scene), str(out), repr(float(serial.summary["dt"])))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert int(np.load(out)["mismatched"]) == 0
    assert _compare(serial, out) <= RTOL


def test_checkpoint_and_resume_on_two_ranks(tmp_path):
    """Each rank writes its own checkpoint (checkpoint.rank<r>.npz) when the run stops; a fresh
    2-rank run resumes from them: the probes equal the uninterrupted one-rank run's."""
    scene = HERE / "jointed_block.toml"
    proc = _mpi(2, str(HERE / "mpi_resume.py"), str(scene), str(tmp_path), "137")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert sorted(p.name for p in tmp_path.glob("checkpoint*.npz")) == ["checkpoint.rank0.npz", "checkpoint.rank1.npz"]
    assert _compare(_one_rank(scene), tmp_path / "resumed.npz") <= RTOL


def test_dlsm_run_under_mpiexec_writes_once(tmp_path):
    """``mpiexec -n 2 dlsm run``: one probes.h5 and summary.json (ranks, particles_per_rank), the
    particle fields of both ranks in one series, equal to the one-rank run's fields."""
    import h5py

    scene = tmp_path / "block.toml"
    text = (HERE / "jointed_block.toml").read_text()
    scene.write_text(text + '\n[output]\nfields_every = 100\nfields = ["displacement", "velocity"]\n')
    one, two = tmp_path / "one", tmp_path / "two"
    _dlsm_one_and_two_ranks(scene, one, two)
    s1, s2 = (json.loads((p / "summary.json").read_text()) for p in (one, two))
    assert s2["ranks"] == 2 and sum(s2["particles_per_rank"]) == s2["n_particles"] == s1["n_particles"]
    with h5py.File(one / "probes.h5") as a, h5py.File(two / "probes.h5") as b:
        assert list(a["probes"]) == list(b["probes"])
        for name in a["probes"]:
            ref = a["probes"][name]["velocity"][()]
            assert np.abs(b["probes"][name]["velocity"][()] - ref).max() <= RTOL * np.abs(ref).max()
    snaps1 = sorted((one / "fields").glob("step_*.h5"))
    snaps2 = sorted((two / "fields").glob("step_*.h5"))
    assert [p.name for p in snaps1] == [p.name for p in snaps2] and snaps1
    with h5py.File(one / "fields" / "mesh.h5") as a, h5py.File(two / "fields" / "mesh.h5") as b:
        pa, pb = a["geometry"][()], b["geometry"][()]
    ia, ib = np.lexsort(pa.T), np.lexsort(pb.T)  # rank 0's particles, then rank 1's: match by position
    assert np.array_equal(pa[ia], pb[ib])
    with h5py.File(snaps1[-1]) as a, h5py.File(snaps2[-1]) as b:
        for field in ("displacement", "velocity"):
            fa, fb = a[field][()][ia], b[field][()][ib]
            assert np.abs(fa - fb).max() <= RTOL * np.abs(fa).max()


@pytest.mark.slow
def test_ctrl_c_under_mpiexec_stops_every_rank_at_one_step_and_resumes(tmp_path):
    """SIGINT to ``mpiexec`` (what Ctrl-C in a terminal does: the ranks sit in process groups of
    their own, hydra forwards it to each): the ranks agree at a run-guard check step, each writes
    checkpoint.rank<r>.npz of that step, exit 130; ``--resume`` on 2 ranks then gives the probes of
    the uninterrupted run (the one-rank run's within RTOL; bitwise the 2-rank run's, measured)."""
    import os
    import signal
    import time

    import h5py

    from dlsm_plugin.solver.run_guard import CHECK_EVERY

    scene = tmp_path / "block.toml"
    text = (HERE / "jointed_block.toml").read_text().replace("duration = 3e-5", "duration = 1.2e-4")
    scene.write_text(text + "\n[output]\ncheckpoint_every = 64\n")
    dlsm, out = str(Path(sys.executable).parent / "dlsm"), tmp_path / "out"
    cmd = [str(MPIEXEC), "-n", "2", dlsm, "run", str(scene), "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    t0 = time.time()
    while not (out / "checkpoint.rank1.npz").exists() and proc.poll() is None and time.time() - t0 < 200:
        time.sleep(0.05)  # the first periodic checkpoint: both ranks are in the time loop
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=200)
    assert proc.returncode == 130, err[-3000:]
    assert (out / "summary.json").exists(), (err[-3000:], sorted(p.name for p in out.iterdir()))
    steps = [int(np.load(out / f"checkpoint.rank{r}.npz")["step_index"]) for r in (0, 1)]
    summary = json.loads((out / "summary.json").read_text())
    assert steps[0] == steps[1] == summary["steps_done"] and steps[0] % CHECK_EVERY == 0
    assert 0 < steps[0] < summary["n_steps"] and "checkpoint.rank*.npz" in err
    again = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert again.returncode == 0, again.stderr[-3000:]
    assert not list(out.glob("checkpoint*.npz"))
    serial = _one_rank(scene)
    with h5py.File(out / "probes.h5") as f:
        assert np.array_equal(f["time"][()], serial.time)
        for name, quantities in serial.probes.items():
            ref = quantities["velocity"]
            got = f["probes"][name]["velocity"][()]
            assert got.shape == ref.shape
            assert np.abs(got - ref).max() <= RTOL * np.abs(ref).max()
