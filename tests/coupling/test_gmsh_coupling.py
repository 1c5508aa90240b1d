"""Coupled scenes drawn in gmsh: ``[fem] volumes`` meshed by gmsh, particles in the other volumes.

Checked here: the interface rules (structured lattice grids on lattice planes) and their refusals,
the patch test through gmsh tetrahedra and hexahedra, the spurious reflection of a 20 d pulse
(the measure of docs/performance-coupling.md), a jointed coupled column against VWS, the
``[fem] mesh`` file path, and a ``dlsm run`` writing both regions.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from coupling.studies import CP, GMSH_COLUMN_BUILDER, gmsh_interface_reflection, gmsh_jointed_run, patch_test_residual
from dlsm_plugin.errors import SceneError
from dlsm_plugin.scene.parse import parse_scene

D = 1e-3


def block(width=8, fem_volumes=("fem_low", "fem_high"), mesh=1.0, **params) -> dict:
    """A free column ``width`` d square, 24 d long along y: FEM below 8 d and above 16 d."""
    L = 24 * D
    layers = [["fem_low", 0.0, 8 * D], ["rock", 8 * D, 16 * D], ["fem_high", 16 * D, L]]
    return {
        "geometry": {
            "builder": GMSH_COLUMN_BUILDER,
            "parameters": {"length": L, "width": width * D, "layers": layers, "mesh_size": mesh * D} | params,
        },
        "material": {"density": 2650.0, "youngs_modulus": 50e9, "poisson_ratio": 0.2987},
        "lattice": {"diameter": D, "origin": [0.0, 0.0, 0.0]},
        "fem": {"volumes": list(fem_volumes)},
        "time": {"duration": 1e-6},
    }


def wave_block(**kw) -> dict:
    """:func:`block`, 4 d wide, as a roller column with a 20 d pulse from ymax and probes in the
    particles (``rock``, y = 12 d) and in the lower FEM layer (``fem``, y = 4 d)."""
    s = block(width=4, **kw)
    s["source"] = {"surface": "ymax", "pulse": "half-sine", "frequency": CP / (40 * D), "amplitude": 1.0}
    s["boundaries"] = {"ymin": "viscous", "xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller"}
    s["probes"] = [{"name": "rock", "point": [2 * D, 12 * D, 2 * D]}, {"name": "fem", "point": [2 * D, 4 * D, 2 * D]}]
    s["time"] = {"duration": 30 * D / CP}
    return s


def _model(scene):
    from coupling.model import build_coupled

    return build_coupled(parse_scene(scene))


# ------------------------------------------------------------------------------------------
# Interface rules
# ------------------------------------------------------------------------------------------
def test_interface_is_a_lattice_grid_and_its_particles_are_tied():
    sc = parse_scene(block())
    spec = sc.fem
    assert spec.cells.kind == "tetrahedron" and spec.particle_volumes == ("rock",)
    # two 8 d x 8 d interfaces, each 64 squares of d cut into two triangles
    assert spec.interface.shape == (2 * 64 * 2, 3)
    q = sc.fem.cells.nodes[spec.interface] / D
    assert np.allclose(q, np.round(q), atol=1e-9)  # FE interface nodes on lattice nodes
    m = _model(block())
    assert m.region.interface.n_particles == 2 * 81  # the lattice planes y = 8 d and 16 d
    assert m.region.interface.coincident == 2 * 81  # h = d: every interface particle is an FE node
    assert "interface" in m.fem_mesh.face_ids and "xmin" in m.fem_mesh.face_ids
    total = m.region.mass.sum() / 3  # half tributary volume + lumped FE mass: nothing lost or doubled
    assert total == pytest.approx(2650.0 * 8 * 24 * 8 * D**3, rel=1e-12)


@pytest.mark.parametrize(
    "params, h", [({}, 1), ({"hexahedra": True}, 1), ({"mesh_size": 2 * D}, 2), ({"rotation_deg": 30.0}, 1)]
)
def test_uniform_strain_leaves_no_interface_force(params, h):
    # The patch test of docs/theory-coupling.md through gmsh's own mesh: on a uniform lattice grid
    # of side h the lattice points carry exactly the consistent nodal forces of a uniform stress,
    # so interface nodes away from the free edges (where the lattice itself leaves a residual)
    # are in equilibrium to the float32 bond stiffnesses (~1e-8), on a rotated lattice too.
    sc = block(**params)
    sc["fem"]["interface_h"] = h * D
    sc["lattice"]["rotation_deg"] = params.get("rotation_deg", 0.0)  # the column and its lattice turned alike
    residual, checked = patch_test_residual(_model(sc), 2.5 * D, 5.5 * D)
    assert checked > 0
    assert residual < 1e-7


def test_bad_coupled_gmsh_scenes_name_the_key():
    s = block()
    s["fem"]["volumes"] = ["fem_low", "fem_hihg"]
    with pytest.raises(SceneError, match="did you mean 'fem_high'") as err:
        parse_scene(s)
    assert err.value.key == "fem.volumes"

    s = block()
    s["lattice"]["origin"] = [0.5 * D, 0.0, 0.0]  # the interface corners off the lattice nodes
    with pytest.raises(SceneError, match="rectangle on a lattice plane") as err:
        parse_scene(s)
    assert err.value.key == "fem.volumes"

    s = block()
    s["fem"]["interface_h"] = 1.5 * D
    with pytest.raises(SceneError, match="whole multiple") as err:
        parse_scene(s)
    assert err.value.key == "fem.interface_h"

    s = block()
    s["fem"]["interface_h"] = 3 * D  # 8 d is no whole number of 3 d cells
    with pytest.raises(SceneError, match="whole cells") as err:
        parse_scene(s)
    assert err.value.key == "fem.interface_h"

    s = block()
    s["fem"]["h"] = D
    with pytest.raises(SceneError, match="box scenes") as err:
        parse_scene(s)
    assert err.value.key == "fem.h"

    s = block(joints=[4 * D])  # a joint across the lower FEM layer
    s["joints"] = [{"surface": "joint0", "kn": 1e12, "ks": 1e12}]
    with pytest.raises(SceneError, match="enters the finite-element volumes") as err:
        parse_scene(s)
    assert err.value.key == "joints[0].surface"

    s = block()
    s["joints"] = [{"point": [0.0, 12 * D, 4 * D], "normal": [0.0, 0.0, 1.0], "kn": 1e12}]  # along the column
    with pytest.raises(SceneError, match="persistent joint plane cuts") as err:
        parse_scene(s)
    assert err.value.key == "joints[0]"

    s = block()
    del s["lattice"]["origin"]
    with pytest.raises(SceneError) as err:
        parse_scene(s)
    assert err.value.key == "lattice.origin"

    ok = block(joints=[12 * D])  # a joint inside the particle volume is fine
    ok["joints"] = [{"surface": "joint0", "kn": 1e12, "ks": 1e12}]
    assert parse_scene(ok).joints[0].surface == "joint0"


def test_a_mesh_file_not_on_the_rules_is_refused(tmp_path):
    # [fem] mesh: a mesh made elsewhere, here the FE layers meshed without the interface grid
    import gmsh

    from coupling.gmsh_columns import column

    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("m")
        L = 24 * D
        column(L, 8 * D, [["fem_low", 0.0, 8 * D], ["rock", 8 * D, 16 * D], ["fem_high", 16 * D, L]], mesh_size=1.3 * D)
        gmsh.model.mesh.generate(3)
        gmsh.write(str(tmp_path / "ff.msh"))
    finally:
        gmsh.finalize()
    s = block()
    s["fem"]["mesh"] = str(tmp_path / "ff.msh")
    with pytest.raises(SceneError, match="interface rules") as err:
        parse_scene(s)
    assert err.value.key == "fem.mesh"


def test_a_mesh_file_gives_the_same_run_as_the_geometry_mesh(tmp_path):
    # the structured mesh written to a file and read back through [fem] mesh: the same model
    from dlsm_plugin.geometry.gmsh_file import load_gmsh_model
    from dlsm_plugin.solver.simulation import Simulation

    s = wave_block()
    a = Simulation(parse_scene(s)).run(progress=False)

    import gmsh

    sc = parse_scene(s)  # its geometry (cached arrays): write that mesh as a .msh through gmsh
    model = sc.geometry.model
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("ff")
        vol = gmsh.model.addDiscreteEntity(3)
        gmsh.model.mesh.addNodes(3, vol, np.arange(1, len(model.nodes) + 1), model.nodes.ravel())
        tags = []
        for name in ("fem_low", "fem_high"):
            e = gmsh.model.addDiscreteEntity(3)
            cells = model.volumes[name]
            gmsh.model.mesh.addElementsByType(e, 4, [], (cells + 1).ravel())
            tags.append((name, e))
        for name, e in tags:
            gmsh.model.addPhysicalGroup(3, [e], name=name)
        for name, tri in model.surfaces.items():  # the faces by the same names
            e = gmsh.model.addDiscreteEntity(2)
            gmsh.model.mesh.addElementsByType(e, 2, [], (tri + 1).ravel())
            gmsh.model.addPhysicalGroup(2, [e], name=name)
        gmsh.write(str(tmp_path / "ff.msh"))
    finally:
        gmsh.finalize()
    s2 = copy.deepcopy(s)
    s2["fem"]["mesh"] = str(tmp_path / "ff.msh")
    assert load_gmsh_model(str(tmp_path / "ff.msh")).volumes.keys() == {"fem_low", "fem_high"}
    b = Simulation(parse_scene(s2)).run(progress=False)
    assert b.summary["n_interface_particles"] == a.summary["n_interface_particles"]
    for probe in ("rock", "fem"):  # the same mesh, faces and step: the same run to round-off
        va, vb = a.probes[probe]["velocity"][:, 1], b.probes[probe]["velocity"][:, 1]
        assert np.abs(va).max() > 0.1
        assert np.abs(va - vb).max() < 1e-12 * np.abs(va).max(), probe


# ------------------------------------------------------------------------------------------
# Waves: spurious reflection, jointed column against VWS
# ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_spurious_reflection_of_a_gmsh_meshed_column(record_property):
    # FEM | particles | FEM, gmsh tetrahedra of at most d, the interfaces lattice grids of d: a 20 d
    # half-sine reflects 0.23 / 0.26 % (the bar: 1 %). With tetrahedra of 2 d behind the
    # d grid the FE dispersion parts from the lattice's and the reflection grows to ~1 %
    # (R ~ (k h)^2: docs/theory-coupling.md section 5), which the measure must resolve.
    fine = gmsh_interface_reflection(20.0, mesh_over_d=1.0, interface_h_over_d=1)
    coarse = gmsh_interface_reflection(20.0, mesh_over_d=2.0, interface_h_over_d=2)
    record_property("reflection_fine", [fine.R_fem_to_dlsm, fine.R_dlsm_to_fem])
    record_property("reflection_coarse", [coarse.R_fem_to_dlsm, coarse.R_dlsm_to_fem])
    assert fine.R_fem_to_dlsm < 0.01 and fine.R_dlsm_to_fem < 0.01, fine
    assert coarse.R_fem_to_dlsm > 2 * fine.R_fem_to_dlsm


@pytest.mark.parametrize("n_joints, xi, kn", [(1, 0.0, 559e9), (4, 0.2, 1000e9)])
def test_jointed_gmsh_coupled_column_matches_vws(n_joints, xi, kn, record_property):
    # particles 10 d around the joints, gmsh tetrahedra (at most d) beyond; lr = 1/100, where the
    # all-particle column meets VWS to ~0.01 % (docs/validation.md): the coupling must keep the
    # transmitted peak within the 0.5 %
    from dlsm_plugin.validation import cases

    r = gmsh_jointed_run(kn, n_joints, xi * CP / cases.F_PAPER, lr=1 / 100)
    record_property("T_error", r.T_error)
    assert r.summary["n_interface_particles"] == 18  # two 3 x 3 interface planes of a 2 d column
    assert abs(r.T_error) < 0.005, (r.T, r.T_vws)


def test_dlsm_run_of_a_gmsh_coupled_scene_writes_both_regions(tmp_path):
    from dlsm_plugin.cli import main
    from tests.support import write_toml

    s = wave_block()
    s["output"] = {"fields_every": 20, "fields": ["velocity"]}
    path = tmp_path / "scene.toml"
    write_toml(path, s)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["coupled"] and summary["fem_volumes"] == ["fem_low", "fem_high"]
    assert summary["n_interface_particles"] == 50
    for f in ("fields.xdmf", "fem_fields.xdmf", "probes.h5"):
        assert (tmp_path / "out" / f).is_file(), f


def test_each_volume_keeps_its_material_on_both_sides():
    # [materials.<volume>] on a finite-element volume and on the particle volume: the lumped masses
    # add up to sum rho_v V_v exactly (row-sum lumping and the lattice's tributary volumes)
    s = block()
    s["materials"] = {
        "fem_low": {"density": 2000.0, "youngs_modulus": 30e9, "poisson_ratio": 0.25},
        "rock": {"density": 2400.0, "youngs_modulus": 40e9, "poisson_ratio": 0.25},
    }
    m = _model(s)
    V = 8 * 8 * 8 * D**3  # each layer
    fem_mass = m.fem.mass.sum() / 3
    particle_mass = m.particles.mass.sum() / 3
    # the interface particles carry half cells: the particles' own mass is the rock's, the FE's
    # its two layers' (the coupled region adds them on the interface nodes)
    assert particle_mass == pytest.approx(2400.0 * V, rel=1e-12)
    assert fem_mass == pytest.approx((2000.0 + 2650.0) * V, rel=1e-12)
    assert set(m.fem.materials) == {"fem_low", "fem_high"}


def test_a_source_surface_shared_by_both_regions_sends_one_plane_wave():
    # the column split lengthwise: finite elements for x < 2 d, particles beyond, the source face
    # ymax across both. Each side carries its own part of the traction 2 Z v_in A, so 12 d below
    # the face both halves see the incident 1 m/s: within 1 % (a 20 d half-sine after 12 d of
    # travel, the lattice's and the tetrahedra's dispersion), the two peaks within 0.5 % of each
    # other, and hardly any motion across the column (< 2 % of the peak)
    from dlsm_plugin.solver.simulation import Simulation

    L = 24 * D
    s = {
        "geometry": {
            "builder": GMSH_COLUMN_BUILDER,
            "parameters": {
                "length": L,
                "width": 4 * D,
                "layers": [["fem", 0.0, 2 * D], ["rock", 2 * D, 4 * D]],
                "mesh_size": D,
                "layers_along": "x",
            },
        },
        "material": {"density": 2650.0, "youngs_modulus": 50e9, "poisson_ratio": 0.2987},
        "lattice": {"diameter": D, "origin": [0.0, 0.0, 0.0]},
        "fem": {"volumes": ["fem"]},
        "source": {"surface": "ymax", "pulse": "half-sine", "frequency": CP / (40 * D), "amplitude": 1.0},
        "boundaries": {"ymin": "viscous", "xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller"},
        "probes": [{"name": "fem", "point": [D, 12 * D, 2 * D]}, {"name": "rock", "point": [3 * D, 12 * D, 2 * D]}],
        "time": {"duration": 32 * D / CP},
    }
    r = Simulation(parse_scene(s)).run(progress=False)
    assert r.summary["n_interface_particles"] == 5 * 25  # the plane x = 2 d
    peaks = {k: float(-r.probes[k]["velocity"][:, 1].min()) for k in ("fem", "rock")}  # along -y
    assert all(abs(p - 1.0) < 0.01 for p in peaks.values()), peaks
    assert abs(peaks["fem"] / peaks["rock"] - 1.0) < 0.005, peaks
    assert np.abs(r.probes["rock"]["velocity"][:, [0, 2]]).max() < 0.02 * peaks["rock"]
