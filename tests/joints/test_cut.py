"""Joint planes cutting bonds (dlsm_plugin.joints.cut): a joint that cuts no bond, finite polygons, planes
through particle centres."""

import copy

import numpy as np
import pytest

from dlsm_plugin import SceneError
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region

from tests.support import VALID_SCENE as VALID
from tests.support import column_scene


def test_joint_that_cuts_no_bond_is_refused():
    s = column_scene(length=0.02, d=1e-3, joints=[{"point": [0, 0.5, 0], "normal": [0, 1, 0], "kn": 1e12}])
    with pytest.raises(SceneError, match="cuts no bond"):
        build_region(parse_scene(s))


def test_finite_joint_cuts_only_inside_its_polygon():
    d = 1e-3
    s = column_scene(length=0.01, width_cells=8, d=d)
    del s["source"]
    s["joints"] = [
        {
            "point": [0, 0.0045, 0],
            "normal": [0, 1, 0],
            "kn": 1e12,
            "polygon": [[0.002, 0.0045, 0.002], [0.006, 0.0045, 0.002], [0.006, 0.0045, 0.006], [0.002, 0.0045, 0.006]],
        }
    ]
    region = build_region(parse_scene(s))
    mid = 0.5 * (region.X[region.pairs.i] + region.X[region.pairs.j])
    assert region.pairs.n_bonds > 0
    assert np.all((mid[:, 0] > 0.002 - d) & (mid[:, 0] < 0.006 + d) & (mid[:, 2] > 0.002 - d) & (mid[:, 2] < 0.006 + d))
    # 4 x 4 mm of joint: about 5 cut bonds per d^2 (one face and four edge bonds per column)
    assert region.pairs.n_bonds == pytest.approx(5 * 16, rel=0.3)


def test_joint_through_particle_centres_is_refused_only_inside_its_polygon():
    from dlsm_plugin.solver.build import build_region

    data = copy.deepcopy(VALID)
    data["joints"][0]["point"] = [0.0, 0.005, 0.0]  # the lattice plane y = 5 d
    with pytest.raises(
        SceneError,
        match=r"joints\[0\]\.point = \[0\.0, 0\.005, 0\.0\]: puts the joint plane "
        r"through 25 particle centres.*by d/2 = 0\.0005 m",
    ):
        build_region(parse_scene(data))
    # a polygon between the particles of that plane holds none of them: accepted (deterministic)
    data["joints"][0]["polygon"] = [
        [0.0012, 0.005, 0.0012],
        [0.0018, 0.005, 0.0012],
        [0.0018, 0.005, 0.0018],
        [0.0012, 0.005, 0.0018],
    ]
    with pytest.raises(SceneError, match="cuts no bond"):  # no bond crosses inside it either
        build_region(parse_scene(data))
    data["joints"][0]["polygon"] = [
        [0.0005, 0.005, 0.0005],
        [0.0015, 0.005, 0.0005],
        [0.0015, 0.005, 0.0015],
        [0.0005, 0.005, 0.0015],
    ]  # holds the particle (1, 5, 1) mm
    with pytest.raises(SceneError, match="through 1 particle centres"):
        build_region(parse_scene(data))
