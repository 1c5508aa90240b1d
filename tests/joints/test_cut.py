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


def test_cut_works_per_cut_entry_and_finds_every_crossing_bond():
    # a rotated box crossed by two joints that meet inside it (their line cuts some bonds twice):
    # the cut bonds are exactly the entries whose ends lie on two sides of a plane, a bond cut by
    # both has both compliances in series, and cut_bonds allocates per cut entry (here 4.4 % of
    # the CSR), not per entry: its NumPy peak stays under 16 B per CSR entry (9 here: the rock mask
    # takes 1, the particles' signed distances and (n, 3) offsets ~1.8, ~150 B per cut entry the
    # rest; per-entry arrays, as before, took 98)
    import tracemalloc

    from dlsm_plugin.joints.cut import cut_bonds
    from dlsm_plugin.lattice.cubic import cubic_lattice
    from dlsm_plugin.geometry.box import Box
    from dlsm_plugin.material import PAPER_ROCK

    box = Box((0, 0, 0), (0.03, 0.03, 0.03))
    lat = cubic_lattice(box, 1e-3, rotation_deg=30.0)
    joints = parse_scene(
        {
            "material": VALID["material"],
            "lattice": {"diameter": 1e-3},
            "domain": {"box": [[0, 0, 0], [0.03, 0.03, 0.03]]},
            "time": {"duration": 1e-6},
            "joints": [
                {"point": [0, 0.01537, 0], "normal": [0.1, 1.0, 0.05], "kn": 1e12, "ks": 5e11},
                {"point": [0.01453, 0, 0], "normal": [1.0, 0.1, 0.05], "kn": 2e12, "ks": 1e12},
            ],
        }
    ).joints
    tracemalloc.start()
    rock, pairs = cut_bonds(lat, joints, PAPER_ROCK, box)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    nnz = lat.neighbours.size
    rows = lat.rows()
    crossing = []
    for jt in joints:
        s = (lat.positions - np.asarray(jt.point)) @ np.asarray(jt.normal)
        crossing.append((s[rows] >= 0) != (s[lat.neighbours] >= 0))
    assert np.array_equal(~rock, crossing[0] | crossing[1])
    assert np.array_equal(pairs.i, rows[~rock]) and np.array_equal(pairs.j, lat.neighbours[~rock])
    both = (crossing[0] & crossing[1])[~rock]
    assert 0 < both.sum() < 0.05 * both.size
    # series: kn_b = A_b / (1/kn_1 + 1/kn_2 + l*/M), with the first joint's normal and share
    lstar = np.abs(np.einsum("ij,ij->i", lat.positions[pairs.j] - lat.positions[pairs.i], pairs.normal))
    area = pairs.kn * (1 / 1e12 + np.where(both, 1 / 2e12, 0.0) + lstar / PAPER_ROCK.p_modulus)
    assert np.allclose(pairs.ks * (1 / 5e11 + np.where(both, 1 / 1e12, 0.0) + lstar / PAPER_ROCK.G), area, rtol=1e-12)
    assert 0 < (~rock).sum() < 0.1 * nnz and peak < 16 * nnz, (peak / nnz, (~rock).sum() / nnz)
