"""The CSR plan's treatment of periodic images and round-off (bonds/dlsm/csr_plan.py).

Folded images (a bond to an image reads its master, with the image's bond vector), the slots to a
particle's own images left out of passes A and C, ghosts without a master (filled from outside),
and bond types split by the positions' round-off merged into one.
"""

from __future__ import annotations

import numpy as np
import pytest

from dlsm_plugin.bonds.dlsm import csr_plan as CP
from dlsm_plugin.bonds.dlsm import kernels as K
from dlsm_plugin.geometry.box import Box
from dlsm_plugin.lattice.cubic import cubic_lattice
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.regions.particles import ParticleRegion

D = 1e-3


def _region(lo, shape, periodic=(True, False, True), shear="hybrid", cut_y=None, d=D) -> ParticleRegion:
    """A box of ``shape`` lattice cells from ``lo`` (periodic sides: ``shape`` cells wide), optionally
    with the bonds across the plane y = cut_y removed (a joint)."""
    lo = np.asarray(lo, float)
    box = Box(tuple(lo), tuple(lo + np.asarray(shape) * d))
    L = cubic_lattice(box, d, periodic=periodic)
    keep = None
    if cut_y is not None:
        X = L.positions
        keep = (X[L.rows(), 1] < cut_y) == (X[L.neighbours, 1] < cut_y)
    return ParticleRegion(L, np.zeros(L.n_particles, int), [PAPER_ROCK], rock_mask=keep, shear=shear)


def _force(plan, u):
    f = np.zeros_like(u)
    CP.internal_force_csr(u, f, plan)
    return f


def _halo(R, u):
    """u with every image holding its master's displacement (what ParticleRegion._halo does)."""
    u2 = u.reshape(-1, 3).copy()
    u2[R.n_owned :] = u2[R.ghost_master]
    return u2.reshape(-1)


@pytest.mark.parametrize(
    "shape,shear", [((1, 30, 1), "hybrid"), ((1, 30, 1), "volumetric"), ((3, 8, 2), "paper"), ((4, 6, 4), "hybrid")]
)
def test_folded_images_give_the_copied_floats(shape, shear):
    R = _region((0.0, 0.0, 0.0), shape, shear=shear, cut_y=3.5 * D)
    folded = CP.plan_region(R)
    copied = CP.plan_region(R, fold=False)
    assert folded.n_live == R.n_owned and folded.ghost.size == 0
    assert copied.n_live == R.n_particles and copied.ghost.size == R.n_particles - R.n_owned
    assert folded.n_runs <= copied.n_runs
    if shape[0] == 1:  # bonds to masters: the rows of a one-period column repeat
        assert folded.describe()["mean_run"] > 4
    u = _halo(R, np.random.default_rng(3).standard_normal(R.n_dof) * 1e-6)
    f_fold, f_copy = _force(folded, u), _force(copied, u)
    assert np.array_equal(f_fold, f_copy)  # the same operations on the same values
    assert np.array_equal(folded.strain(), copied.strain())  # images show their master's strain
    assert np.array_equal(folded.Ainv, copied.Ainv)
    # the serial kernel (the fused path) too, with and without zeroing the ghosts' rows
    f_ser = np.full_like(u, 7.0)
    CP.internal_force_serial(u.reshape(-1, 3), f_ser.reshape(-1, 3), CP.serial_force_args(folded), True)
    assert np.array_equal(f_ser, f_fold)
    f_ser[3 * R.n_owned :] = 7.0
    CP.internal_force_serial(u.reshape(-1, 3), f_ser.reshape(-1, 3), CP.serial_force_args(folded), False)
    assert np.array_equal(f_ser[: 3 * R.n_owned], f_fold[: 3 * R.n_owned]) and np.all(f_ser[3 * R.n_owned :] == 7.0)


def test_one_period_column_drops_the_slots_to_its_own_images():
    R = _region((0.0, 0.0, 0.0), (1, 30, 1))
    p = CP.plan_region(R)
    assert p.describe()["mean_run"] > 5 and p.n_fallback == 0
    assert p.nx is not None and p.xp is not None and p.xm is not None
    # bonds to the images along x, z and the xz diagonals (4 of the 9 slots) come back to the particle
    assert np.all(p.nx[(p.run_stop - p.run_start) > 1] == 5)
    slots = np.arange(CP.NSLOT)[None, :] < p.nx[:, None]
    own = (p.xp.reshape(-1, CP.NSLOT) == 0) & (p.xm.reshape(-1, CP.NSLOT) == 0)
    assert not np.any(own & slots)  # the slots that count all reach another particle
    assert np.all(p.xt.reshape(-1, CP.NSLOT)[~slots] == 0)  # the rest are null slots
    # a box without periodic sides keeps all its slots
    B = _region((0.0, 0.0, 0.0), (4, 4, 4), periodic=(False, False, False))
    pb = CP.plan_region(B)
    assert np.array_equal(pb.xp, pb.sp) and np.array_equal(pb.xt, pb.st)


def test_ghost_without_a_master_is_gathered_and_left_to_its_filler():
    """A ghost whose master is not here (a halo particle of another rank: master -1) is not folded:
    its U comes from u and its E and Q from whoever fills the ghosts between the passes."""
    R = _region((0.0, 0.0, 0.0), (2, 6, 2), shear="volumetric")
    gm = R.ghost_master.copy()
    far = np.arange(gm.size) % 3 == 0  # every third image "belongs to another rank"
    gm_hidden = np.where(far, -1, gm)
    plan = CP.plan_csr(
        R.X, R.indptr, R.nbr, R.kn, R.ks, order=CP.lattice_order(R.lattice.grid_index, R.n_owned),
        ghost_master=gm_hidden, n_owned=R.n_owned, vol=R.vol_stiffness, one_sided=R.one_sided,
    )  # fmt: skip
    assert plan.n_live == R.n_owned + int(far.sum()) and plan.ghost.size == 0
    ref = CP.plan_region(R)
    u = _halo(R, np.random.default_rng(5).standard_normal(R.n_dof) * 1e-6)  # the "exchange" filled u
    g = plan.pinv[R.n_owned + np.flatnonzero(far)]  # the other rank's E and Q, by hand
    src = plan.pinv[gm[far]]
    f = np.zeros_like(u)
    u2, f2 = u.reshape(-1, 3), f.reshape(-1, 3)
    K.gather_soa(u2, plan.perm[: plan.n_live], plan.U)
    CP.strain_pass(plan)
    K._copy_columns(plan.E, g, src, 0, g.size)
    CP.shear_pass(plan)
    K._copy_columns(plan.Q, g, src, 0, g.size)
    CP.force_pass(plan, f2)
    own = slice(0, 3 * R.n_owned)
    assert np.array_equal(f[own], _force(ref, u)[own])


def test_near_duplicate_types_merge_into_exact_opposites():
    tol = 1e-15
    base = np.array([5e-4, -5e-4, 0.0, 7.0, 3.0])
    near = base + np.array([2e-16, -1e-16, 3e-17, 0.0, 0.0])
    opposite = base * np.array([-1.0, -1.0, -1.0, 1.0, 1.0]) + np.array([1e-16, 0.0, 0.0, 0.0, 0.0])
    other_k = base + np.array([0.0, 0.0, 0.0, 1.0, 0.0])  # another stiffness: another type
    other_dx = base + np.array([1e-7, 0.0, 0.0, 0.0, 0.0])  # another direction
    uniq = np.array([base, near, opposite, other_k, other_dx])
    et = np.array([0, 1, 2, 3, 4, 1, 2])
    et2, merged = CP._merge_round_off(et, uniq, tol)
    keys = merged[et2]
    assert np.array_equal(keys[0], keys[1]) and np.array_equal(keys[5], keys[0])
    assert np.array_equal(keys[2, :3], -keys[0, :3]) and np.array_equal(keys[2, 3:], keys[0, 3:])
    assert merged.shape[0] == 4
    # keys all far apart: returned as they are
    far = np.array([base, other_k, other_dx])
    e3, m3 = CP._merge_round_off(np.array([0, 1, 2]), far, tol)
    assert m3 is far and np.array_equal(e3, [0, 1, 2])


def test_column_far_from_the_origin_has_no_fallback_rows():
    """At |X| ~ 1000 d the round-off of X_j - X_i splits one direction into several snapped types
    (examples/joint_set.toml above y = 0.5 m: every row fell back to the scalar kernels); merged,
    every row is in a run."""
    R = _region((0.0, 0.5, 0.0), (1, 40, 1), d=5e-4)
    exact = CP.plan_region(R, snap=0.0)  # every bond vector as it is: no snapping, no merging
    assert exact.n_fallback > 10
    plan = CP.plan_region(R)
    assert plan.n_fallback == 0
    u = _halo(R, np.random.default_rng(2).standard_normal(R.n_dof) * 1e-6)
    f, f_exact = _force(plan, u), _force(exact, u)
    # the merged bond vectors moved by the positions' round-off, ~1e-16 m of d = 5e-4 m (2e-13)
    assert np.abs(f - f_exact).max() < 1e-11 * np.abs(f_exact).max()
    assert np.array_equal(f, _force(CP.plan_region(R, fold=False), u))  # merging is not folding's doing
    unmerged = CP.plan_region(R, merge=False)  # the types as snapped: half the rows fall back
    assert unmerged.n_fallback > 10 and np.abs(_force(unmerged, u) - f_exact).max() < 1e-11 * np.abs(f_exact).max()
