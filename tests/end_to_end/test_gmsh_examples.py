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
