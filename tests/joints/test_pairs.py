"""Joint pair bonds (dlsm_plugin.joints.pairs): bonds to periodic images read their masters."""

import numpy as np

from dlsm_plugin.joints.kernels import pair_forces
from dlsm_plugin.joints.pairs import PairBonds
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region

from tests.support import column_scene


def _periodic_joint_column():
    joints = [{"point": [0.0, 0.0105, 0.0], "normal": [0.0, 1.0, 0.0], "kn": 2e12, "ks": 1e12}]
    s = column_scene(length=0.02, d=1e-3, joints=joints)
    s["boundaries"].update({f"{a}{e}": "periodic" for a in "xz" for e in ("min", "max")})
    return build_region(parse_scene(s))


def test_partners_are_the_masters_of_images():
    R = _periodic_joint_column()
    pr, no = R.pairs, R.n_owned
    j = pr.partners(R.ghost_master, no)
    image = pr.j >= no
    assert image.any() and (~image).any()  # a one-period column: most partners are images
    assert np.array_equal(j[~image], pr.j[~image])
    assert np.array_equal(j[image], R.ghost_master[pr.j[image] - no])
    assert np.all(j < no)
    # a ghost without a master here (-1: filled from outside) keeps its own index
    gm = R.ghost_master.copy()
    gm[pr.j[image][0] - no] = -1
    j2 = pr.partners(gm, no)
    assert j2[np.flatnonzero(image)[0]] == pr.j[np.flatnonzero(image)[0]]
    assert np.array_equal(PairBonds.empty().partners(gm, no), np.zeros(0, np.int64))


def test_forces_through_masters_equal_those_through_the_halo():
    R = _periodic_joint_column()
    pr, no = R.pairs, R.n_owned
    u = np.random.default_rng(1).standard_normal((R.n_particles, 3)) * 1e-6
    halo = u.copy()
    halo[no:] = halo[R.ghost_master]
    f_halo = np.zeros_like(u)
    pair_forces(halo, pr.i, pr.j, pr.normal, pr.kn, pr.ks, f_halo)
    u[no:] = np.nan  # the images are not read
    f = np.zeros_like(u)
    pair_forces(u, pr.i, pr.partners(R.ghost_master, no), pr.normal, pr.kn, pr.ks, f)
    assert np.array_equal(f, f_halo) and np.abs(f).max() > 0.0
