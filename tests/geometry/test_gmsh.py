"""gmsh geometry: volumes filled with particles, named surfaces for boundaries, source and joints,
heterogeneous materials (the two gmsh examples end to end: tests/end_to_end/test_gmsh_examples.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.gmsh_file import load_domain
from dlsm_plugin.lattice.cubic import cubic_lattice
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region
from dlsm_plugin.solver.simulation import Simulation
from tests.support import TESTS

HERE = TESTS
MODELS = str(HERE / "gmsh_models.py")
ROCK = {"density": PAPER_ROCK.rho, "youngs_modulus": PAPER_ROCK.E, "poisson_ratio": PAPER_ROCK.nu}

BOX_GEO = """SetFactory("OpenCASCADE");
Box(1) = {0, 0, 0, 0.02, 0.02, 0.02};
Physical Volume("rock") = {1};
Physical Surface("xmin") = {1};
Mesh.MeshSizeMax = 0.01;
"""


def _builder(name: str, **params) -> dict:
    g = {"builder": f"{MODELS}:{name}"}
    if params:
        g["parameters"] = params
    return g


# --- filling volumes -----------------------------------------------------------------------------


def test_box_from_geo_msh_and_builder_fills_exactly(tmp_path):
    import gmsh

    (tmp_path / "box.geo").write_text(BOX_GEO)
    doms = {"geo": load_domain({"gmsh": "box.geo"}, tmp_path), "builder": load_domain(_builder("box"), ".")}
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(tmp_path / "box.geo"))
        gmsh.model.mesh.generate(3)
        gmsh.write(str(tmp_path / "box.msh"))
    finally:
        gmsh.finalize()
    doms["msh"] = load_domain({"gmsh": "box.msh"}, tmp_path)
    d = 2.5e-3  # 8 cells per side
    for how, dom in doms.items():
        assert dom.volume == pytest.approx(8e-6, rel=1e-12), how
        lat = cubic_lattice(dom, d, origin=[0, 0, 0])
        assert lat.n_particles == 9**3, how  # nodes on the faces are inside
        assert lat.volume.sum() == pytest.approx(8e-6, rel=1e-12), how  # faces on lattice planes: exact
        assert sorted(lat.volume / d**3 * 8)[:8] == [1.0] * 8  # corners own 1/8


@pytest.mark.parametrize("d", [1e-3, 0.5e-3])
def test_particle_count_of_a_cylinder_matches_volume_over_d3(d):
    dom = load_domain(_builder("cylinder", radius=0.01, length=0.02, mesh_size=0.001), ".")
    lat = cubic_lattice(dom, d, origin=[0, 0, 0])
    V = dom.volume
    A = sum(dom.surface_area(s) for s in dom.surface_names)
    assert V == pytest.approx(math.pi * 0.01**2 * 0.02, rel=2e-3)  # the mesh's chords
    # the count differs from V/d^3 by boundary nodes only: a layer d/2 thick holds A/(2 d^2) of them
    layer = A / (2 * d**2)
    err = lat.n_particles - V / d**3
    assert abs(err) < 0.25 * layer, (lat.n_particles, V / d**3, layer)
    # tributary volumes add up to V up to the cells cut by the curved mantle (O(A d))
    assert abs(lat.volume.sum() - V) < 0.25 * A * d


# --- heterogeneous materials ---------------------------------------------------------------------


def test_two_layer_column_transmits_and_reflects_as_the_impedances_predict():
    """A P pulse (lambda = 60 d) crosses from rock 1 into rock 2 (Z2/Z1 = 1.66) in a 1-cell column."""
    d = 1e-3
    m1, m2 = PAPER_ROCK, Material(2700.0, 60e9, PAPER_ROCK.nu)
    Z1, Z2 = m1.Z, m2.Z
    f = m1.Cp / (60 * d)
    L, yi, yA, yB = 0.14, 0.0605, 0.100, 0.020  # interface between lattice planes
    scene = {
        "geometry": _builder("two_layer_column", width=d, length=L, interface=yi),
        "materials": {"upper": ROCK, "lower": {"density": m2.rho, "youngs_modulus": m2.E, "poisson_ratio": m2.nu}},
        "lattice": {"diameter": d, "origin": [0, 0, 0]},
        "source": {"surface": "ymax", "pulse": "half-sine", "frequency": f},
        "boundaries": {"ymin": "viscous", "xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller"},
        "probes": [
            {"name": "A", "point": [d / 2, yA, d / 2], "average": "plane"},
            {"name": "B", "point": [d / 2, yB, d / 2], "average": "plane"},
        ],
        "time": {"duration": (L - yi) / m1.Cp + (yi - yB) / m2.Cp + 0.75 / f + 1e-5},
    }
    sim = Simulation(parse_scene(scene))
    region = sim.region
    assert sorted({m.rho for m in region.materials}) == [m1.rho, m2.rho]
    lower = region.X[:, 1] < yi
    assert np.all(np.array([region.materials[k].rho for k in region.material_of])[lower] == m2.rho)
    r = sim.run(progress=False)
    t = r.time
    vA, vB = r.probes["A"]["velocity"][:, 1], r.probes["B"]["velocity"][:, 1]
    uA, uB = r.probes["A"]["displacement"][:, 1], r.probes["B"]["displacement"][:, 1]
    half = 0.5 / f
    tA = (L - yA) / m1.Cp
    tR = tA + 2 * (yA - yi) / m1.Cp
    inc = (t > tA - 0.2 * half) & (t < tA + 1.4 * half)
    ref = (t > tR - 0.2 * half) & (t < tR + 1.4 * half)
    assert tR - tA > 1.5 * half  # incident and reflected apart at A
    v_i = vA[inc][np.argmax(np.abs(vA[inc]))]
    v_r = vA[ref][np.argmax(np.abs(vA[ref]))]
    v_t = vB[np.argmax(np.abs(vB))]
    T, R = 2 * Z1 / (Z1 + Z2), (Z2 - Z1) / (Z1 + Z2)
    # R for particle velocity measured along each wave's own direction (v_i along -y, v_r along +y)
    assert v_t / v_i == pytest.approx(T, rel=0.01)
    assert -v_r / v_i == pytest.approx(R, rel=0.01)
    # the same from the displacement each pulse carries (free of lattice dispersion): tighter
    u_i = uA[np.searchsorted(t, 0.5 * (tA + half + tR))]
    assert uB[-1] / u_i == pytest.approx(T, rel=2e-3)
    assert -(uA[-1] - u_i) / u_i == pytest.approx(R, rel=5e-3)


# --- finite joints -------------------------------------------------------------------------------


def _cut_set(region):
    p = region.pairs
    Xi, Xj = region.X[p.i], region.X[p.j]
    return {tuple(np.round(np.concatenate([a, b]) * 1e7).astype(int)) for a, b in zip(Xi, Xj)}, p


@pytest.mark.parametrize("tilt", [0.0, 20.0])
def test_finite_joint_cuts_only_the_bonds_through_its_triangles(tilt):
    d, size = 1e-3, 0.03
    x0, x1, h = 0.0102, 0.0198, 0.0155
    gm = {
        "geometry": _builder("block_with_joint", size=size, joint=[x0, x1, x0, x1], height=h, tilt_deg=tilt),
        "material": ROCK,
        "lattice": {"diameter": d, "origin": [0, 0, 0]},
        "joints": [{"surface": "joint", "kn": 1e12, "ks": 5e11}],
        "time": {"duration": 1e-6},
    }
    a = math.radians(tilt)
    c = np.array([0.015, h, 0.015])
    corners = [np.array([x, h, z]) for x, z in ((x0, x0), (x1, x0), (x1, x1), (x0, x1))]
    rot = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    poly = [list(c + rot @ (p - c)) for p in corners]
    normal = list(rot @ np.array([0.0, 1.0, 0.0]))
    bx = {
        "material": ROCK,
        "lattice": {"diameter": d},
        "domain": {"box": [[0, 0, 0], [size] * 3]},
        "joints": [{"point": list(c), "normal": normal, "kn": 1e12, "ks": 5e11, "polygon": poly}],
        "time": {"duration": 1e-6},
    }
    cut_g, pg = _cut_set(build_region(parse_scene(gm)))
    cut_b, pb = _cut_set(build_region(parse_scene(bx)))
    assert cut_g == cut_b and len(cut_g) > 100
    # A is the joint's real area, shared over its bonds: the same spring constants
    assert np.sort(pg.kn) == pytest.approx(np.sort(pb.kn), rel=1e-9)
    # the persistent plane cuts about (30 mm)^2 / (9.6 mm)^2 ~ 10 times more
    del bx["joints"][0]["polygon"]
    cut_p, _ = _cut_set(build_region(parse_scene(bx)))
    assert cut_g < cut_p and len(cut_g) < 0.15 * len(cut_p)


def test_gmsh_joint_through_particle_centres_keeps_them_on_its_plus_side():
    # the joint surface y = 15 d holds a plane of lattice nodes (within the mesh's round-off): they
    # count on its + side (+y), so it cuts what a box joint at y = 14.75 d cuts; a point/normal
    # joint on that plane is refused
    d, size, h = 1e-3, 0.03, 0.015
    x0, x1 = 0.0104, 0.0196  # edges 0.4 d from the nodes: the same bonds either way
    gm = {
        "geometry": _builder("block_with_joint", size=size, joint=[x0, x1, x0, x1], height=h),
        "material": ROCK,
        "lattice": {"diameter": d, "origin": [0, 0, 0]},
        "joints": [{"surface": "joint", "kn": 1e12, "ks": 5e11}],
        "time": {"duration": 1e-6},
    }
    y = h - 0.25 * d
    poly = [[x0, y, x0], [x1, y, x0], [x1, y, x1], [x0, y, x1]]
    bx = {
        "material": ROCK,
        "lattice": {"diameter": d},
        "domain": {"box": [[0, 0, 0], [size] * 3]},
        "joints": [{"point": [0.015, y, 0.015], "normal": [0, 1, 0], "kn": 1e12, "ks": 5e11, "polygon": poly}],
        "time": {"duration": 1e-6},
    }
    region = build_region(parse_scene(gm))
    cut_g, pg = _cut_set(region)
    cut_b, pb = _cut_set(build_region(parse_scene(bx)))
    assert cut_g == cut_b and len(cut_g) > 100
    assert np.sort(pg.kn) == pytest.approx(np.sort(pb.kn), rel=1e-9)
    assert np.all(np.maximum(region.X[pg.i, 1], region.X[pg.j, 1]) == pytest.approx(h))  # the + side: y = h
    bx["joints"][0]["point"][1] = h
    for v in bx["joints"][0]["polygon"]:
        v[1] = h
    with pytest.raises(SceneError, match=r"joints\[0\]\.point = .*through 81 particle centres"):
        build_region(parse_scene(bx))


# --- inclined faces: the 3x3 dashpot --------------------------------------------------------------


def _rotated_block(angle):
    d = 2e-3
    ca, sa = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    R = np.array([[ca, -sa, 0], [sa, ca, 0], [0, 0, 1]])
    pts = {"mid": [0.03, 0.03, 0.001], "low": [0.03, 0.008, 0.001], "side": [0.008, 0.03, 0.001]}
    scene = {
        "geometry": _builder("rotated_box", size=[0.06, 0.06, d], angle_deg=angle),
        "material": ROCK,
        "lattice": {"diameter": d, "origin": [0, 0, 0], "rotation_deg": angle},
        "source": {"surface": "ymax", "pulse": "half-sine", "frequency": PAPER_ROCK.Cp / (30 * d)},
        "boundaries": {"ymin": "viscous", "xmin": "viscous", "xmax": "viscous", "zmin": "roller", "zmax": "roller"},
        "probes": [{"name": k, "point": list(R @ np.array(p))} for k, p in pts.items()],
        "time": {"duration": 8e-5, "dt": 3.5e-7},
    }
    sim = Simulation(parse_scene(scene))
    return sim, sim.run(progress=False), R


def test_inclined_viscous_faces_behave_like_aligned_ones():
    """The same block, rotated 30 deg with its lattice: every x/y face is inclined and needs the full
    3x3 dashpot (diagonal implicit, off-diagonal explicit). The response matches the aligned model."""
    s0, r0, _ = _rotated_block(0.0)
    s1, r1, R = _rotated_block(30.0)
    assert not s0.region.force_terms and len(s1.region.force_terms) == 4
    n = np.searchsorted(r0.time, 4e-5)
    for k in r0.probes:
        v0 = r0.probes[k]["velocity"][:n]
        v1 = r1.probes[k]["velocity"][:n] @ R  # back into the block's frame
        assert np.abs(v1 - v0).max() < 0.01 * np.abs(v0).max(), k
    # absorbing and stable: after the pulse has left, little remains (the aligned model's level)
    late0 = np.abs(r0.probes["mid"]["velocity"][-50:]).max()
    late1 = np.abs(r1.probes["mid"]["velocity"][-50:]).max()
    assert late1 < 0.05 and late1 < 2 * late0 + 1e-3
