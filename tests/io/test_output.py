"""Output files: the XDMF/HDF5 field series (meshio, VTK), joints as a surface mesh, probe metadata,
`dlsm plot` and its Python API, the progress bar."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from dlsm_plugin import __version__
from dlsm_plugin.cli import main
from dlsm_plugin.io import fields as fields_mod
from dlsm_plugin.io.fields import ParticleFieldWriter, SeriesWriter, read_fields, write_joints_mesh
from dlsm_plugin.scene.parse import load_scene, parse_scene
from dlsm_plugin.solver.build import build_region

from tests.support import column_scene, write_toml


def _scene_file(tmp_path, **output):
    s = column_scene(
        length=0.03,
        d=1e-3,
        probes=[("near", 0.02)],
        joints=[{"point": [0.0, 0.0155, 0.0], "normal": [0.0, 1.0, 0.0], "kn": 5e12, "ks": 2e12}],
    )
    s["output"] = {"fields_every": 20, "fields": ["displacement", "velocity", "strain", "stress"], **output}
    path = tmp_path / "column.toml"
    write_toml(path, s)
    return path


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    path = _scene_file(tmp)
    out = tmp / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    return out


def test_field_series_reads_back_with_meshio_and_vtk(run_dir):
    summary = json.loads((run_dir / "summary.json").read_text())
    points, steps = read_fields(run_dir / "fields.xdmf")
    n = summary["n_particles"]
    assert points.shape == (n, 3)
    assert len(steps) == summary["n_steps"] // 20 + 1
    times = [t for t, _ in steps]
    assert times == pytest.approx([20 * k * summary["dt"] for k in range(len(steps))])
    for _, data in steps:
        assert data["velocity"].shape == (n, 3) and data["stress"].shape == (n, 6)
    assert max(np.abs(d["velocity"]).max() for _, d in steps) > 0.5

    import vtk
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as S

    reader = vtk.vtkXdmfReader()  # what ParaView uses for XDMF
    reader.SetFileName(str(run_dir / "fields.xdmf"))
    reader.UpdateInformation()
    ts = reader.GetOutputInformation(0).Get(S.TIME_STEPS())
    assert len(ts) == len(steps)
    reader.UpdateTimeStep(ts[-1])
    grid = reader.GetOutputDataObject(0)
    assert grid.GetNumberOfPoints() == n
    assert grid.GetPointData().GetArray("velocity").GetNumberOfComponents() == 3


def test_no_temporary_files_are_left(run_dir):
    assert not [p for p in run_dir.rglob("*") if p.name.endswith(".tmp")]
    assert not (run_dir / "checkpoint.npz").exists()
    assert {p.name for p in run_dir.iterdir()} >= {"probes.h5", "summary.json", "fields.xdmf", "fields", "joints.vtu"}


def test_strain_and_stress_use_the_xdmf_tensor6_order(tmp_path):
    # a uniform strain eps_xy = g, eps_yz = 2 g: the file's Tensor6 columns are xx, xy, xz, yy, yz, zz
    s = column_scene(length=0.006, width_cells=4, d=1e-3)
    region = build_region(parse_scene(s))
    g = 1e-6
    E = np.array([[0, g, 0], [g, 0, 2 * g], [0, 2 * g, 0]])
    u = region.X @ E.T
    f = np.zeros(region.n_dof)
    region.internal_force(u.ravel(), f)
    w = ParticleFieldWriter(tmp_path, region, ("strain", "stress"), 1)
    w.write(0, 0.0, u, np.zeros_like(u))
    _, steps = read_fields(tmp_path / "fields.xdmf")
    strain, stress = steps[0][1]["strain"], steps[0][1]["stress"]
    interior = np.all((region.X > 1.5e-3) & (region.X < 2.5e-3), axis=1)
    assert strain[interior] == pytest.approx(np.tile([0, g, 0, 0, 2 * g, 0], (interior.sum(), 1)), abs=1e-12)
    G = region.materials[0].G
    assert stress[interior][:, 4] == pytest.approx(2 * G * 2 * g, rel=1e-6)


def test_long_series_index_is_rewritten_geometrically_and_always_complete(tmp_path, monkeypatch):
    # every snapshot up to INDEX_EVERY_UP_TO, then once the unindexed reach INDEX_GROWTH of the
    # indexed: the index on disk always names complete snapshots (a prefix), close() names them all
    monkeypatch.setattr(fields_mod, "INDEX_EVERY_UP_TO", 4)
    monkeypatch.setattr(fields_mod, "INDEX_GROWTH", 0.5)
    pts = np.arange(12.0).reshape(4, 3)
    w = SeriesWriter(tmp_path, "s", pts, np.arange(4).reshape(-1, 1), "Polyvertex", {"v": 3})
    indexed = []
    for n in range(20):
        w.write(n, 0.1 * n, {"v": n * pts})
        _, steps = read_fields(tmp_path / "s.xdmf")
        assert [t for t, _ in steps] == pytest.approx([0.1 * k for k in range(len(steps))])
        assert all(np.array_equal(d["v"], k * pts) for k, (_, d) in enumerate(steps))
        indexed.append(len(steps))
    assert indexed == [1, 2, 3, 4, 4, 6, 6, 6, 9, 9, 9, 9, 9, 14, 14, 14, 14, 14, 14, 14]
    assert w.close() == tmp_path / "s.xdmf" and len(read_fields(tmp_path / "s.xdmf")[1]) == 20
    # a resumed series (state of 10 on disk) is indexed as that state at once, then carries on
    w = SeriesWriter(
        tmp_path,
        "s",
        pts,
        np.arange(4).reshape(-1, 1),
        "Polyvertex",
        {"v": 3},
        state={"steps": list(range(10)), "times": [0.1 * k for k in range(10)]},
    )
    assert len(read_fields(tmp_path / "s.xdmf")[1]) == 10
    w.write(10, 1.0, {"v": -pts})
    w.close()
    _, steps = read_fields(tmp_path / "s.xdmf")
    assert len(steps) == 11 and np.array_equal(steps[10][1]["v"], -pts)
    assert not list(tmp_path.rglob("*.tmp"))


def test_probes_carry_units_scene_and_version(run_dir):
    with h5py.File(run_dir / "probes.h5") as h5:
        assert h5.attrs["dlsm_plugin_version"] == __version__
        assert h5["time"].attrs["units"] == "s"
        g = h5["probes/near"]
        assert g["velocity"].attrs["units"] == "m/s" and g["stress"].attrs["units"] == "Pa"
        assert g["displacement"].attrs["units"] == "m"
        assert g["stress"].attrs["components"] == "xx,yy,zz,yz,xz,xy"
        assert "[material]" in h5.attrs["scene_toml"]
        assert json.loads(h5.attrs["scene"])["lattice"]["diameter"] == 1e-3
        assert bool(h5.attrs["completed"])


def test_joints_surface_mesh(tmp_path, run_dir):
    import meshio

    mesh = meshio.read(run_dir / "joints.vtu")
    tri = mesh.points[mesh.cells_dict["triangle"]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    assert area == pytest.approx(1e-3 * 1e-3)  # the joint inside the 1 x 1 mm column
    assert np.allclose(mesh.points[:, 1], 0.0155)
    assert set(mesh.cell_data_dict["kn"]["triangle"]) == {5e12}
    # the same as XDMF (meshio's writer: its .h5 beside the file, not in the working folder)
    scene = load_scene(_scene_file(tmp_path))
    path = write_joints_mesh(tmp_path / "j" / "joints.xdmf", scene)
    assert meshio.read(path).cells_dict["triangle"].shape[0] == len(tri)
    assert (tmp_path / "j" / "joints.h5").exists() and not Path("joints.h5").exists()


def test_plot_cli_and_api(run_dir, tmp_path):
    from dlsm_plugin.io.plots import plot_probes, render_snapshot

    assert main(["plot", str(run_dir), "--out", str(tmp_path / "p")]) == 0
    pngs = sorted((tmp_path / "p").glob("*.png"))
    assert [p.name.split("_")[0] for p in pngs] == ["probes", "snapshot"]
    assert all(p.stat().st_size > 5_000 for p in pngs)
    png = render_snapshot(run_dir / "fields.xdmf", tmp_path / "s.png", field="stress", component="yy", time=3e-6)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png = plot_probes(run_dir / "probes.h5", tmp_path / "q.png", quantity="stress", component="yy")
    assert png.stat().st_size > 5_000


def test_plot_errors_are_scene_errors(run_dir, tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nothing")]) == 2
    assert main(["plot", str(run_dir), "--field", "pressure", "--snapshot-only", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--field = 'pressure'" in err and "Traceback" not in err
