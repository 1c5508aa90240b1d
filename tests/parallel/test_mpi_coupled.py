"""Coupled FEM-DLSM scenes on 2 and 3 MPI ranks against one rank (``mpiexec`` from the venv).

The FE mesh is partitioned by dolfinx, the particles cut into slabs, the interface ties cross the
ranks (coupling.interface.Ties). What may differ from one rank is the order of sums: an FE
node's assembled stiffness and mass on a partition boundary (cell contributions summed on
several ranks, then added by dolfinx's scatter), an interface node's N^T f (its particles' shares
added on their owners) and a plane probe's mean: 1e-16 each, grown by the steps to ~1e-14. The
bar is 1e-12 relative, as for particle scenes (tests/parallel/test_mpi.py).

The automatic step is the one-rank step (CoupledRegion.stable_dt: the FE part's Lanczos iteration
converged to 1e-12 on several ranks against one rank's eigenvalue, the particle part's bound of
its initial weights or Lanczos from a start keyed by lattice index, dot products summed over the
ranks): the first test and the degree-2 test run without ``[time] dt``; the checkpoint and field
tests give one.
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from dlsm_plugin.scene.parse import load_scene
from dlsm_plugin.solver.simulation import Simulation
from tests.parallel.test_mpi import HERE, MPIEXEC, RTOL, _compare, _dlsm_one_and_two_ranks, _mpi

pytestmark = [
    pytest.mark.skipif(not MPIEXEC.exists(), reason=f"no mpiexec beside {sys.executable} (the mpich wheel)"),
    pytest.mark.filterwarnings("ignore::DeprecationWarning"),
]
pytest.importorskip("dolfinx_solver")

#: below both critical steps (particles 1.86e-7 s, FE Gershgorin 1.0e-7 s for the gmsh column)
DT = {"coupled_block.toml": 1.4e-7, "coupled_gmsh.toml": 8.0e-8}


#: the automatic steps of several ranks and of one agree to this (relative): the FE Lanczos
#: estimate is converged to 1e-12 (coupling.fem.region.LANCZOS_RTOL); the particle part's and
#: the coupled iteration's differ only by the order of the sums over the ranks
DT_RTOL = 1e-12


def _serial(scene_path: Path, automatic: bool = False):
    scene = load_scene(scene_path)
    if automatic:
        return Simulation(scene).run(progress=False)
    return Simulation(replace(scene, time=replace(scene.time, dt=DT[scene_path.name]))).run(progress=False)


def _on_ranks(n: int, scene_path: Path, out: Path, automatic: bool = False) -> dict:
    dt = () if automatic else (repr(DT[scene_path.name]),)
    proc = _mpi(n, str(HERE / "mpi_check.py"), str(scene_path), str(out), *dt)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(str(np.load(out)["summary"]))


@pytest.mark.parametrize(
    ("name", "n"),
    [("coupled_block.toml", 2), ("coupled_block.toml", 3), ("coupled_gmsh.toml", 2)],
)
def test_coupled_scene_on_ranks_equals_one_rank(name, n, tmp_path):
    """A [fem] box scene (Q1 twice as coarse as the lattice: ties by shape functions, a joint in
    the particles, FE on three sides) and a gmsh column (tetrahedra, lattice-grid interfaces, a
    plane joint), both with joint probes and the automatic step (the FE part limits the gmsh column's,
    the particles' Lanczos estimate the block's)."""
    if name == "coupled_gmsh.toml":
        pytest.importorskip("gmsh")
    scene = HERE / name
    serial = _serial(scene, automatic=True)
    out = tmp_path / "probes.npz"
    summary = _on_ranks(n, scene, out, automatic=True)
    one = serial.summary
    assert summary["dt"] == pytest.approx(one["dt"], rel=DT_RTOL, abs=0.0)
    assert summary["ranks"] == n and len(summary["particles_per_rank"]) == n == len(summary["fem_nodes_per_rank"])
    assert sum(summary["particles_per_rank"]) == summary["n_particles"] == one["n_particles"]
    assert sum(summary["fem_nodes_per_rank"]) == summary["n_fem_nodes"] == one["n_fem_nodes"]
    for key in ("n_bonds", "n_joint_bonds", "n_fem_cells", "n_interface_particles", "n_interface_nodes"):
        assert summary[key] == one[key], key
    assert all(p > 0 for p in summary["interface_particles_per_rank"])  # every rank has ties
    assert _compare(serial, out, t_rtol=DT_RTOL) <= RTOL
    assert np.abs(serial.probes["joint"]["normal_stress"]).max() > 0  # the pulse reached the joint


def test_degree_two_interface_on_two_ranks_equals_one_rank(tmp_path):
    """Q2 bricks of 4 d x 4 d x 2 d: the interface particles between the Q2 nodes have negative
    shape-function weights (-1/8), so the automatic step is the coupled Lanczos iteration
    (CoupledRegion.stable_dt), its dot products summed over the ranks."""
    scene = tmp_path / "degree2.toml"
    text = (HERE / "coupled_block.toml").read_text()
    scene.write_text(text.replace("h = 2.0e-3", "h = [4.0e-3, 4.0e-3, 2.0e-3]").replace("degree = 1", "degree = 2"))
    serial = Simulation(load_scene(scene)).run(progress=False)
    assert serial.summary["fem_degree"] == 2
    out = tmp_path / "probes.npz"
    proc = _mpi(2, str(HERE / "mpi_check.py"), str(scene), str(out))
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(str(np.load(out)["summary"]))
    assert summary["dt"] == pytest.approx(serial.summary["dt"], rel=DT_RTOL, abs=0.0)
    assert summary["n_interface_particles"] == serial.summary["n_interface_particles"]
    assert _compare(serial, out, t_rtol=DT_RTOL) <= RTOL


def test_coupled_checkpoint_and_resume_on_two_ranks(tmp_path):
    """Each rank writes checkpoint.rank<r>.npz; a fresh 2-rank run resumes from them."""
    scene = tmp_path / "block.toml"
    text = (HERE / "coupled_block.toml").read_text().replace("safety = 0.8", f"dt = {DT['coupled_block.toml']!r}")
    scene.write_text(text)
    proc = _mpi(2, str(HERE / "mpi_resume.py"), str(scene), str(tmp_path), "29")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert sorted(p.name for p in tmp_path.glob("checkpoint*.npz")) == ["checkpoint.rank0.npz", "checkpoint.rank1.npz"]
    assert _compare(_serial(HERE / "coupled_block.toml"), tmp_path / "resumed.npz") <= RTOL


def test_dlsm_run_coupled_under_mpiexec_writes_both_regions_once(tmp_path):
    """``mpiexec -n 2 dlsm run`` on a coupled scene: one summary.json, the particle fields (with the
    joint fields) and the FE fields of both ranks gathered into one series each, equal to the
    one-rank run's; joints.vtu beside them."""
    import h5py

    scene = tmp_path / "block.toml"
    text = (HERE / "coupled_block.toml").read_text().replace("safety = 0.8", f"dt = {DT['coupled_block.toml']!r}")
    fields = '["displacement", "velocity", "joint_closure"]'
    scene.write_text(text + f"\n[output]\nfields_every = 30\nfields = {fields}\n")
    one, two = tmp_path / "one", tmp_path / "two"
    _dlsm_one_and_two_ranks(scene, one, two)
    s2 = json.loads((two / "summary.json").read_text())
    assert s2["ranks"] == 2 and s2["fields"] == {"particles": "fields.xdmf", "fem": "fem_fields.xdmf"}
    assert (one / "joints.vtu").is_file() and (two / "joints.vtu").is_file()
    names = {
        "fields": ("displacement", "velocity", "joint_closure"),
        "fem_fields": ("displacement", "velocity"),
    }
    for series in ("fields", "fem_fields"):
        with h5py.File(one / series / "mesh.h5") as a, h5py.File(two / series / "mesh.h5") as b:
            pa, pb, ca, cb = a["geometry"][()], b["geometry"][()], a["topology"][()], b["topology"][()]
        # rank order vs one-rank order: match by position (to 1 nm: dolfinx's dof coordinates
        # carry round-off of 1e-19 m where they are 0)
        ia, ib = np.lexsort(np.round(pa / 1e-9).T), np.lexsort(np.round(pb / 1e-9).T)
        assert np.abs(pa[ia] - pb[ib]).max() <= 1e-15
        # the same cells, each with the same corners in the same order
        ra, rb = np.argsort(ia), np.argsort(ib)
        ka, kb = ra[ca], rb[cb]
        assert np.array_equal(ka[np.lexsort(ka.T)], kb[np.lexsort(kb.T)]), series
        last = sorted((one / series).glob("step_*.h5"))[-1].name
        with h5py.File(one / series / last) as a, h5py.File(two / series / last) as b:
            for field in names[series]:
                fa, fb = a[field][()][ia], b[field][()][ib]
                assert np.abs(fa).max() > 0, (series, field)  # the pulse has reached it
                assert np.abs(fa - fb).max() <= RTOL * np.abs(fa).max(), (series, field)
