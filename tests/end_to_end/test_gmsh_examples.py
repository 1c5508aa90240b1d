"""The two gmsh examples end to end through `dlsm run`: fields, joints mesh and a snapshot."""

from __future__ import annotations


import numpy as np
import pytest

from dlsm_plugin.cli import main
from tests.support import TESTS

HERE = TESTS
EXAMPLES = HERE.parent / "examples"


# --- the examples ------------------------------------------------------------------------------


@pytest.mark.parametrize("name", [pytest.param("cylinder_two_joints", marks=pytest.mark.slow), "block_finite_joint"])
def test_gmsh_example_runs_end_to_end(name, tmp_path):
    import json

    import meshio

    from dlsm_plugin.io.fields import read_fields
    from dlsm_plugin.io.plots import render_snapshot

    out = tmp_path / name
    assert main(["run", str(EXAMPLES / f"{name}.toml"), "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["n_joint_bonds"] > 0
    points, steps = read_fields(out / "fields.xdmf")
    assert points.shape == (summary["n_particles"], 3) and len(steps) > 5
    t, data = steps[len(steps) // 2]
    assert data["velocity"].shape == points.shape and np.abs(data["velocity"]).max() > 0.1
    joints = meshio.read(out / "joints.vtu")
    assert joints.cells_dict["triangle"].shape[0] > 0
    png = render_snapshot(out / "fields.xdmf", tmp_path / f"{name}.png", index=len(steps) // 2)
    assert png.stat().st_size > 10_000


@pytest.mark.fem
def test_tunnel_example_builds_its_interface():
    # the flagship coupled example as written: the zone's four faces are 64 d x 4 d lattice grids of
    # interface_h = 2 d (32 x 2 squares, two triangles each), every interface particle on them tied
    from coupling.model import build_coupled
    from dlsm_plugin.scene.parse import load_scene

    scene = load_scene(EXAMPLES / "tunnel_jointed_rock.toml")
    assert scene.fem.volumes == ("far_field",) and scene.fem.particle_volumes == ("jointed_zone",)
    assert scene.fem.interface.shape == (4 * 32 * 2 * 2, 3) and len(scene.joints) == 6
    m = build_coupled(scene)
    # the four faces' lattice planes: 65 x 5 particles each, the four vertical edges shared
    assert m.region.interface.n_particles == 4 * 65 * 5 - 4 * 5
    assert m.region.interface.coincident == 4 * 33 * 3 - 4 * 3  # every other particle on an FE node


@pytest.mark.fem
@pytest.mark.slow
def test_tunnel_example_runs_small(tmp_path):
    # the example's scene at a third of its size (the same builder and keys): runs through
    # `dlsm run`, writes both field series and the wall probes, and `dlsm plot` draws it
    import json
    import tomllib

    from tests.support import write_toml

    scene = tomllib.loads((EXAMPLES / "tunnel_jointed_rock.toml").read_text())
    scene["geometry"]["builder"] = str(EXAMPLES / "tunnel_jointed_rock.py") + ":build"
    scene["geometry"]["parameters"] = {
        "d": 0.25,
        "size_d": 100,
        "zone_half_d": 20,
        "radius_d": 8,
        "far_h_d": 4.0,
        "spacing_a_d": 12,
    }
    scene["joints"] = [j for j in scene["joints"] if j["surface"] != "joint_a3"]  # 3 joints of set A fit
    c, r = 12.5, 2.0
    scene["probes"] = [
        {"name": "wall_front", "point": [c - r, c, 0.5]},
        {"name": "free_field", "point": [5.0, c, 0.5]},
    ]
    scene["time"] = {"duration": 0.008}
    scene["output"] = {"fields_every": 40, "fields": ["velocity"]}
    path = tmp_path / "tunnel.toml"
    write_toml(path, scene)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["coupled"] and summary["n_joint_bonds"] > 0
    for f in ("fields.xdmf", "fem_fields.xdmf", "probes.h5"):
        assert (out / f).is_file(), f
    assert main(["plot", str(out), "--camera", "z", "--clip", "none"]) == 0
    assert any((out / "plots").glob("*.png"))
