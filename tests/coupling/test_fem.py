"""Tests of the dolfinx FEM region (coupling.fem): the FEM reference the particle model is checked against.

Independent references used here:
  * the exact 1D plane-wave solution v(y, t) = v_in(t - (ymax - y)/Cp) in a roller column;
  * energy: the discrete energy central differences conserve exactly (integrator.shadow_energy);
  * the critical step from a dense eigenvalue computation, and a blow-up just above it;
  * totals that lumping must conserve (rho V, Z A) and exact interpolation of polynomial fields.
"""

from __future__ import annotations

import logging
import math
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("dolfinx_solver")

from coupling import fem as cf  # noqa: E402
from dlsm_plugin.errors import SceneError  # noqa: E402
from dlsm_plugin.solver.integrator import CentralDifference, shadow_energy  # noqa: E402
from dlsm_plugin.material import PAPER_ROCK, Material  # noqa: E402
from dlsm_plugin.sources.pulses import HalfSine  # noqa: E402
from dlsm_plugin.regions.base import Region  # noqa: E402

pytestmark = pytest.mark.fem
log = logging.getLogger(__name__)

F = 20e3  # the paper's half-sine frequency (Hz)
CP = PAPER_ROCK.Cp
LAM = CP / F  # wavelength Cp/f = 0.21 m; the half-sine itself is LAM/2 long
ROLLERS = {"xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller"}


@pytest.fixture(autouse=True, scope="module")
def _one_numba_thread():
    # These models have a few hundred to a few thousand dofs: the integrator's prange update
    # then costs its thread launch (measured 1.5 ms/step on a loaded 2-core machine, 20x the
    # sparse product), so run it on one thread here and restore the setting afterwards.
    try:
        import numba
    except ImportError:
        yield
        return
    n = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(n)


# ------------------------------------------------------------------------------------------
# Plane-wave column against the exact delayed pulse
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def column():
    # Q1 bricks, h = LAM/80: the half-sine spans 40 elements. In this roller column the Q1
    # lumped model is exactly the 1D lumped-mass chain, whose central-difference dispersion is
    # sin(w dt/2) = C sin(k h/2): phase-speed error (kh)^2 (1 - C^2)/24 = 1.2e-4 at the main
    # frequency (C = 0.9). The half-sine's slope jumps at its ends (spectrum ~ 1/w^2), and the
    # dispersed kinks leave a small ripple: measured peak error 0.08-0.34 %, relative L2 error
    # 1.1-1.8 %, both first order in h (40/LAM gives 0.9 % and 2.9-3.7 %). Hence peak < 1 %
    # (3x margin) and L2 < 2.5 %.
    return cf.run_fem_column(
        HalfSine(F), length=2 * LAM, h=LAM / 80, cell="hexahedron", probes_y=[1.5 * LAM, LAM, 0.2 * LAM]
    )


def test_column_velocity_is_the_delayed_pulse(column, record_property):
    err = column.errors()
    log.info(
        "FEM column (Q1, h = lambda/80, %d dofs, %d steps, %.2f s): peak errors %s, L2 %s",
        column.n_dof,
        column.t_v.size,
        column.wall_time,
        err["peak"],
        err["l2"],
    )
    record_property("peak_error", err["peak"].tolist())
    record_property("l2_error", err["l2"].tolist())
    assert np.all(err["peak"] < 0.01)
    assert np.all(err["l2"] < 0.025)
    # sign convention: positive v_in is particle velocity along the propagation direction
    assert column.v.max() > 0.99 and column.v.min() > -0.05


def test_column_tetrahedra_agree(record_property):
    # P1 tets are not exactly 1D (the Kuhn split is not symmetric in the cross-section) and run
    # at C = 0.66: measured peak 0.1-0.8 %, L2 1.6-2.8 % at the same resolution.
    r = cf.run_fem_column(HalfSine(F), length=2 * LAM, h=LAM / 80, cell="tetrahedron", probes_y=[1.5 * LAM, 0.2 * LAM])
    err = r.errors()
    record_property("tet_peak_error", err["peak"].tolist())
    assert np.all(err["peak"] < 0.015)
    assert np.all(err["l2"] < 0.04)


def test_absorbing_face_leaves_no_energy(column):
    # After the pulse has left through ymin (Lysmer dashpot, normal incidence) and the source
    # face (also absorbing), what is left is the dispersive ripple: measured ~1e-5 of the peak.
    e = column.energy
    assert e[-1] < 1e-3 * e.max()
    # Sanity of the check itself: a fixed ymin face reflects the whole pulse.
    r = cf.run_fem_column(
        HalfSine(F),
        length=LAM,
        h=LAM / 40,
        cell="hexahedron",
        probes_y=[0.5 * LAM],
        wave_boundary="fixed",
        t_end=1.5 * LAM / CP + 0.5 / F,
    )
    assert r.energy[-1] > 0.5 * r.energy.max()


# ------------------------------------------------------------------------------------------
# Energy and the critical step
# ------------------------------------------------------------------------------------------
def _smooth_u0(region, seed=0):
    x = region.node_coordinates
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((3, 3))
    u = 1e-4 * np.sin(np.pi * x @ a.T).ravel()
    u[region.fixed] = 0.0
    return u


@pytest.mark.parametrize(
    "cell, degree, bnd, n_steps",
    [
        ("tetrahedron", 1, {**ROLLERS, "ymin": "roller", "ymax": "roller"}, 10_000),
        ("hexahedron", 2, {"xmin": "fixed"}, 10_000),  # others free
    ],
)
def test_closed_model_conserves_discrete_energy(cell, degree, bnd, n_steps):
    region = cf.FEMRegion(
        cf.box_mesh(((0, 0, 0), (1, 1, 1)), 0.5 if degree == 2 else 1 / 3, cell),
        PAPER_ROCK,
        degree=degree,
        boundaries=bnd,
    )
    assert not region.damping.any()
    dt = 0.9 * region.stable_dt()
    integ = CentralDifference(region, dt)
    integ.u[:] = _smooth_u0(region)
    f_next = np.empty(region.n_dof)
    H = np.empty(n_steps)
    for n in range(H.size):
        u_n = integ.u.copy()
        integ.step()
        region.internal_force(integ.u, f_next)
        H[n] = shadow_energy(region.mass, integ.v, u_n, f_next)
    H0 = H[0]
    drift = np.abs(H - H0).max() / H0
    log.info("energy drift %s P%d over %d steps: %.2e", cell, degree, n_steps, drift)
    assert drift < 1e-8
    # the undamped run stays bounded (stable_dt respected)
    assert np.abs(integ.u).max() < 10 * np.abs(_smooth_u0(region)).max()
    # the energy helpers give the same H: 1/2 u[n].K u[n+1] by polarisation of 1/2 u.K u
    pe = 0.25 * (region.potential_energy(u_n + integ.u) - region.potential_energy(u_n - integ.u))
    assert region.kinetic_energy(integ.v) + pe == pytest.approx(H[-1], rel=1e-12)


def _max_displacement(region, factor, n_steps=2000):
    integ = CentralDifference(region, factor * region.stable_dt())
    integ.u[:] = np.random.default_rng(1).standard_normal(region.n_dof) * 1e-6
    integ.u[region.fixed] = 0.0
    for _ in range(n_steps):
        integ.step()
        if not np.isfinite(integ.u).all() or np.abs(integ.u).max() > 1.0:
            break
    return np.abs(integ.u).max()


def test_stable_dt_is_the_critical_step():
    region = cf.FEMRegion(
        cf.box_mesh(((0, 0, 0), (1, 1, 1)), 0.5, "tetrahedron"), PAPER_ROCK, boundaries={"ymin": "fixed"}
    )
    assert _max_displacement(region, 0.95) < 1e-4  # started at ~4e-6
    assert not _max_displacement(region, 1.05) < 1e-2  # grows ~1.9x per step


def test_stable_dt_matches_dense_eigenvalue():
    # 5 x 5 x 5 bricks split in tets, free: 648 dofs, above the dense threshold -> eigsh path.
    region = cf.FEMRegion(cf.box_mesh(((0, 0, 0), (1, 1, 1)), 0.2, "tetrahedron"), PAPER_ROCK)
    assert region.n_dof > 600
    d = 1.0 / np.sqrt(region.mass)
    A = d[:, None] * region.K.toarray() * d[None, :]
    lam = np.linalg.eigvalsh(A)[-1]
    assert region.stable_dt() == pytest.approx(2.0 / math.sqrt(lam), rel=1e-8)
    assert region.stable_dt("gershgorin") <= region.stable_dt()
    # the Lanczos step of several MPI ranks (one rank here), converged to a Ritz residual of 1e-12:
    # the eigenvalue to round-off (its error ~ residual^2 / gap), so the same step as one rank's
    assert region.stable_dt("lanczos") == pytest.approx(2.0 / math.sqrt(lam), rel=1e-12)
    # formulation.md section 6: about 0.67 h_min / Cp for lumped P1 tets (h_min = edge 0.2)
    assert 0.4 < region.stable_dt() * CP / 0.2 < 0.8


# ------------------------------------------------------------------------------------------
# Lumping, faces, sources, probes
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cell, degree", [("tetrahedron", 1), ("tetrahedron", 2), ("hexahedron", 1), ("hexahedron", 2)])
def test_lumped_mass_dashpot_and_source_totals(cell, degree):
    fm = cf.box_mesh(((0, 0, 0), (1, 2, 0.5)), 0.25, cell)
    src = cf.PlaneWaveSource("ymax", HalfSine(F), "P")
    r = cf.FEMRegion(fm, PAPER_ROCK, degree=degree, boundaries={"xmin": "viscous"}, sources=[src])
    assert isinstance(r, Region)
    assert r.n_dof == 3 * r.node_coordinates.shape[0]
    assert np.all(r.mass > 0)  # HRZ for P2: no zero/negative corners
    assert r.mass.sum() / 3 == pytest.approx(PAPER_ROCK.rho * 1.0, rel=1e-12)
    c = r.damping.reshape(-1, 3).sum(axis=0)
    zp, zs = PAPER_ROCK.Z, PAPER_ROCK.Zs
    # xmin (area 1) + ymax (area 0.5): normal gets rho Cp, tangential rho Cs
    assert c == pytest.approx([zp * 1.0 + zs * 0.5, zs * 1.0 + zp * 0.5, zs * 1.5], rel=1e-12)
    b = r.source_forces[0][1].reshape(-1, 3).sum(axis=0)
    assert b == pytest.approx([0.0, -2.0 * zp * 0.5, 0.0], abs=1e-6 * zp)  # inward = -y
    f = np.zeros(r.n_dof)
    r.external_force(0.25 / F, f)  # v_in = 1 at the half-sine's crest
    assert f.reshape(-1, 3).sum(axis=0)[1] == pytest.approx(-2 * zp * 0.5, rel=1e-12)
    # on the source face the source coefficient is twice the dashpot (2 Z v_in vs Z v)
    nodes = np.setdiff1d(r.face_nodes("ymax"), r.face_nodes("xmin"))
    assert np.allclose(-r.source_forces[0][1][3 * nodes + 1], 2 * r.damping[3 * nodes + 1], rtol=1e-12)


def test_rowsum_p2_tets_is_refused():
    fm = cf.box_mesh(((0, 0, 0), (1, 1, 1)), 0.5, "tetrahedron")
    with pytest.raises(SceneError, match="non-positive nodal masses"):
        cf.FEMRegion(fm, PAPER_ROCK, degree=2, lumping="rowsum")


def test_shear_source_and_boundary_errors():
    fm = cf.box_mesh(((0, 0, 0), (1, 1, 1)), 0.5, "hexahedron")
    s = cf.PlaneWaveSource("ymax", HalfSine(F), "S", direction=(0.0, 0.0, 2.0))
    r = cf.FEMRegion(fm, PAPER_ROCK, sources=[s])
    b = r.source_forces[0][1].reshape(-1, 3).sum(axis=0)
    assert b == pytest.approx([0.0, 0.0, 2.0 * PAPER_ROCK.Zs], abs=1e-6 * PAPER_ROCK.Zs)
    cases = [
        dict(sources=[cf.PlaneWaveSource("ymax", HalfSine(F), "S", direction=(0, 1, 0))]),
        dict(sources=[cf.PlaneWaveSource("ymax", HalfSine(F), "S")]),
        dict(sources=[cf.PlaneWaveSource("ymax", HalfSine(F), "Q")]),
        dict(sources=[cf.PlaneWaveSource("ymax", HalfSine(F))], boundaries={"ymax": "fixed"}),
        dict(boundaries={"top": "fixed"}),
        dict(boundaries={"ymin": "glued"}),
        dict(degree=3),
        dict(lumping="consistent"),
    ]
    for kw in cases:
        with pytest.raises(SceneError):
            cf.FEMRegion(fm, PAPER_ROCK, **kw)
    with pytest.raises(SceneError):
        cf.FEMRegion(fm, {"rock": PAPER_ROCK})  # a mapping needs cell tags
    with pytest.raises(SceneError):
        cf.box_mesh(((0, 0, 0), (1, -1, 1)), 0.5)
    with pytest.raises(SceneError):
        cf.box_mesh(((0, 0, 0), (1, 1, 1)), 0.5, cell="prism")


def test_roller_and_fixed_dofs():
    fm = cf.box_mesh(((0, 0, 0), (1, 1, 1)), 0.5, "hexahedron")
    r = cf.FEMRegion(fm, PAPER_ROCK, boundaries={"zmax": "roller", "xmin": "fixed"})
    fixed = r.fixed.reshape(-1, 3)
    x = r.node_coordinates
    top, left = np.isclose(x[:, 2], 1.0), np.isclose(x[:, 0], 0.0)
    assert np.all(fixed[left]) and np.all(fixed[top, 2])
    assert not fixed[top & ~left, :2].any() and not fixed[~top & ~left].any()


@pytest.mark.parametrize("cell, degree", [("tetrahedron", 1), ("tetrahedron", 2), ("hexahedron", 2)])
def test_probe_operator_interpolates(cell, degree):
    r = cf.FEMRegion(cf.box_mesh(((0, 0, 0), (1, 2, 1)), 0.5, cell), PAPER_ROCK, degree=degree)
    x = r.node_coordinates
    pts = np.array([[0.3, 0.7, 0.2], [0.9, 1.95, 0.55], [1.0, 0.0, 1.0]])

    def field(p):
        if degree == 1:
            return np.column_stack([p[:, 0] + 2 * p[:, 1], -p[:, 2], 3 * p[:, 0] - p[:, 1] + 1])
        return np.column_stack([p[:, 0] * p[:, 1], p[:, 2] ** 2, p[:, 0] - p[:, 1] ** 2])

    P = r.probe_operator(pts)
    assert P.shape == (9, r.n_dof)
    assert np.allclose((P @ field(x).ravel()).reshape(-1, 3), field(pts), atol=1e-12)
    with pytest.raises(SceneError):
        r.probe_operator([[2.0, 0.5, 0.5]])
    # a point past a face by round-off is on the mesh: dolfinx's node coordinates carry 1e-17 m on
    # finer meshes, and a node plane's points (an FE plane probe) at an edge were refused; within
    # 1e-9 of the mesh size (here 1e-10 m of 2 m) it is on the face, 1e-6 m past it is not
    edge = np.array([[0.3, 0.7, 1.0 + 1e-10], [1.0 + 1e-10, 0.0, 0.4]])
    assert np.allclose((r.probe_operator(edge) @ field(x).ravel()).reshape(-1, 3), field(edge), atol=1e-9)
    with pytest.raises(SceneError):
        r.probe_operator([[0.3, 0.7, 1.0 + 1e-6]])
    Q = r.plane_probe_operator("y", 1.0)
    assert np.allclose(Q @ np.tile([1.0, 2.0, 3.0], r.n_nodes), [1.0, 2.0, 3.0])
    with pytest.raises(SceneError):
        r.plane_probe_operator("y", 0.77)


# ------------------------------------------------------------------------------------------
# gmsh meshes, per-cell materials, output
# ------------------------------------------------------------------------------------------
def test_gmsh_two_materials_and_inclined_faces(tmp_path):
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("two")
        occ = gmsh.model.occ
        occ.addBox(0, 0, 0, 1, 1, 1)
        occ.addBox(0, 1, 0, 1, 1, 1)
        occ.fragment([(3, 1)], [(3, 2)])
        occ.rotate(occ.getEntities(3), 0, 0, 0, 0, 0, 1, math.pi / 6)  # inclined faces
        occ.synchronize()
        vols = sorted(gmsh.model.getEntities(3), key=lambda e: gmsh.model.occ.getCenterOfMass(*e)[1])
        gmsh.model.addPhysicalGroup(3, [vols[0][1]], 1, "lower")
        gmsh.model.addPhysicalGroup(3, [vols[1][1]], 2, "upper")
        surfs = gmsh.model.getBoundary(vols, oriented=False)
        centres = {s[1]: np.array(gmsh.model.occ.getCenterOfMass(*s)) for s in surfs}
        # the face y' = 0 of the unrotated lower box: centre (0.5, 0, 0.5) rotated by 30 deg
        c0 = np.array([0.5 * math.cos(math.pi / 6), 0.5 * math.sin(math.pi / 6), 0.5])
        bottom = [t for t, c in centres.items() if np.allclose(c, c0, atol=1e-9)]
        assert len(bottom) == 1
        gmsh.model.addPhysicalGroup(2, bottom, 10, "bottom")
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.5)
        gmsh.model.mesh.generate(3)
        fm = cf.mesh_from_gmsh(gmsh.model)
        path = tmp_path / "two.msh"
        gmsh.write(str(path))
    finally:
        gmsh.finalize()
    assert fm.face_ids == {"bottom": 10} and fm.cell_ids == {"lower": 1, "upper": 2}
    soft = Material(2000.0, 10e9, 0.25, name="soft")
    r = cf.FEMRegion(fm, {"lower": PAPER_ROCK, 2: soft}, boundaries={"bottom": "viscous"})
    assert r.mass.sum() / 3 == pytest.approx(PAPER_ROCK.rho + soft.rho, rel=1e-10)
    # inclined face: the diagonal dashpot keeps the trace A (Zp + 2 Zs)
    assert r.damping.sum() == pytest.approx(PAPER_ROCK.Z + 2 * PAPER_ROCK.Zs, rel=1e-10)
    with pytest.raises(SceneError, match="axis-aligned"):
        cf.FEMRegion(fm, {"lower": PAPER_ROCK, "upper": soft}, boundaries={"bottom": "roller"})
    with pytest.raises(SceneError, match="not covered"):
        cf.FEMRegion(fm, {"lower": PAPER_ROCK})
    fm2 = cf.mesh_from_gmsh(path)
    assert fm2.mesh.topology.index_map(3).size_global == fm.mesh.topology.index_map(3).size_global


def _series(xdmf):
    import meshio

    with meshio.xdmf.TimeSeriesReader(str(xdmf)) as reader:
        points, cells = reader.read_points_cells()
        return points, cells, [reader.read_data(k)[:2] for k in range(reader.num_steps)]


@pytest.mark.parametrize(
    "cell, degree, engine",
    [("hexahedron", 1, "xdmf"), ("hexahedron", 2, "vtx"), ("tetrahedron", 1, "xdmf"), ("tetrahedron", 2, "xdmf")],
)
def test_field_writer_series_reads_back(tmp_path, cell, degree, engine):
    # nodal values of a smooth field at the vertices, on cells in VTK order, read by meshio and VTK
    h = (0.5, 0.25, 0.5)
    r = cf.FEMRegion(cf.box_mesh(((0, 0, 0), (1, 1, 1)), h, cell), PAPER_ROCK, degree=degree)

    def f(x):
        return np.column_stack([np.sin(x[:, 0] + 2 * x[:, 1]), x[:, 2] ** 2, x[:, 0] * x[:, 1] - x[:, 2]])

    u = f(r.node_coordinates).ravel()
    w = cf.FEMFieldWriter(r, tmp_path, every=2, engine=engine)
    for n in range(5):
        if w.due(n):
            w.write(n, n * 1e-6, n * u, -u)
    assert w.close() == {"fem": "fem_fields.xdmf"} and w.path == tmp_path / "fem_fields.xdmf"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fem_fields", "fem_fields.xdmf"]
    points, cells, steps = _series(tmp_path / "fem_fields.xdmf")
    assert points.shape == (3 * 5 * 3, 3)  # the vertices
    assert [t for t, _ in steps] == pytest.approx([0.0, 2e-6, 4e-6])
    for k, (_, data) in enumerate(steps):
        assert np.allclose(data["displacement"], 2 * k * f(points), rtol=0, atol=1e-14)
        assert np.allclose(data["velocity"], -f(points), rtol=0, atol=1e-14)
    ((kind, conn),) = [(c.type, c.data) for c in cells]
    p = points[conn]
    if cell == "hexahedron":
        assert kind == "hexahedron" and conn.shape == (2 * 4 * 2, 8)
        # VTK order: 0-1-2-3 around the bottom face, 4-7 above them: every edge along one axis
        for a, b in [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]:
            assert np.all(np.count_nonzero(np.abs(p[:, a] - p[:, b]) > 1e-12, axis=1) == 1)
        vol = np.abs(np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 3] - p[:, 0], p[:, 4] - p[:, 0])))
    else:
        assert kind == "tetra" and conn.shape == (6 * 2 * 4 * 2, 4)
        vol = np.abs(np.einsum("ij,ij->i", p[:, 1] - p[:, 0], np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]))) / 6
    assert vol.sum() == pytest.approx(1.0)  # the cells tile the box

    import vtk
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as S

    reader = vtk.vtkXdmfReader()  # what ParaView uses for XDMF
    reader.SetFileName(str(tmp_path / "fem_fields.xdmf"))
    reader.UpdateInformation()
    assert len(reader.GetOutputInformation(0).Get(S.TIME_STEPS())) == 3
    reader.Update()
    grid = reader.GetOutputDataObject(0)
    assert grid.GetNumberOfCells() == conn.shape[0]
    assert grid.GetPointData().GetArray("velocity").GetNumberOfComponents() == 3


def test_field_writer_resumes_and_refuses_bad_input(tmp_path):
    r = cf.FEMRegion(cf.box_mesh(((0, 0, 0), (1, 1, 1)), 0.5, "hexahedron"), PAPER_ROCK)
    u = np.ones(r.n_dof)
    w = cf.FEMFieldWriter(r, tmp_path, every=1)
    for n in range(3):
        w.write(n, n * 1.0, n * u, u)
    state = w.state()
    w.write(3, 3.0, 3 * u, u)  # after the checkpoint: redone by the resumed run
    w = cf.FEMFieldWriter(r, tmp_path, every=1, state=state)
    assert len(_series(tmp_path / "fem_fields.xdmf")[2]) == 3
    w.write(3, 3.0, 30 * u, u)
    w.close()
    steps = _series(tmp_path / "fem_fields.xdmf")[2]
    assert [t for t, _ in steps] == [0.0, 1.0, 2.0, 3.0] and steps[3][1]["displacement"].max() == 30.0
    with pytest.raises(SceneError, match="fem.engine"):
        cf.FEMFieldWriter(r, tmp_path, engine="bp")
    with pytest.raises(SceneError, match="fields_every"):
        cf.FEMFieldWriter(r, tmp_path, every=0)


def test_column_writes_fields(tmp_path):
    r = cf.run_fem_column(
        HalfSine(F), length=LAM / 2, h=LAM / 20, probes_y=[0.25 * LAM], output=tmp_path / "col", output_every=5
    )
    assert r.fields == tmp_path / "col" / "fem_fields.xdmf" and r.failure is None
    steps = _series(r.fields)[2]
    assert len(steps) == (r.t_u.size - 1) // 5 + 1
    assert max(np.abs(d["velocity"]).max() for _, d in steps) > 0.5


def test_the_run_guard_watches_an_fem_run():
    # the column's loop (StepLoop) stops a run that goes wrong and says where: a NaN set by hand
    from dlsm_plugin.solver.simulation import StepLoop

    r = cf.FEMRegion(
        cf.box_mesh(((0, 0, 0), (1, 2, 1)), 0.5, "hexahedron"),
        PAPER_ROCK,
        sources=[cf.PlaneWaveSource("ymax", HalfSine(F))],
    )
    integ = CentralDifference(r, 0.9 * r.stable_dt())
    loop = StepLoop(integ, 100, progress=False, dt_critical=r.stable_dt())
    assert loop.guard.kind == "energy"  # the FE sources bound the injected energy
    node = int(np.argmin(np.linalg.norm(r.node_coordinates - [0.5, 1.0, 0.5], axis=1)))
    with loop:
        for n in loop:
            integ.advance()
            if n == 30:  # found at the check after step 32, one element around the node
                integ.v[3 * node + 1] = np.nan
    assert loop.failure is not None and integ.step_index == 32 and "non-finite" in loop.failure.what
    assert loop.failure.position == pytest.approx(tuple(r.node_coordinates[node]))
    assert loop.failure.node == node and loop.failure.particle is None  # named an FE node, not a particle


def test_package_import_is_light():
    code = "import sys, coupling; assert 'dolfinx' not in sys.modules; coupling.FEMRegion"
    subprocess.run([sys.executable, "-c", code], check=True)
