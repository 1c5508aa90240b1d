"""Which force path a region runs (bonds/dlsm/paths.py): selection, refusals, the stencil bond plan."""

from __future__ import annotations

import numpy as np
import pytest

from dlsm_plugin.bonds.dlsm import paths
from dlsm_plugin.bonds.dlsm.csr_plan import CSRPlan
from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.box import Box
from dlsm_plugin.lattice.cubic import cubic_lattice
from dlsm_plugin.material import Material
from dlsm_plugin.regions.particles import ParticleRegion

D = 1e-3
ROCK = Material(density=2120.0, youngs_modulus=27.878e9, poisson_ratio=0.2987)


def _box(shape=(7, 8, 9), shear="hybrid", rock_mask=None) -> ParticleRegion:
    L = cubic_lattice(Box((0.0, 0.0, 0.0), tuple((s - 1) * D for s in shape)), D)
    mask = None if rock_mask is None else rock_mask(L)
    return ParticleRegion(L, np.zeros(L.n_particles, int), [ROCK], shear=shear, rock_mask=mask)


def _cut_at_x(L):
    X, rows, nb = L.positions, L.rows(), L.neighbours
    return (X[rows, 0] < 2.5 * D) == (X[nb, 0] < 2.5 * D)


def test_auto_picks_csr_below_the_threshold_and_the_stencil_above(monkeypatch):
    R = _box()
    assert R.force_path == "auto" and R.n_owned < paths.STENCIL_MIN_PARTICLES
    assert isinstance(R.plan, CSRPlan) and paths.plan_path(R.plan) == "csr"
    monkeypatch.setattr(paths, "STENCIL_MIN_PARTICLES", 0)
    R.rebuild_plan()
    assert isinstance(R.plan, paths.StencilForce) and paths.plan_path(R.plan) == "stencil"
    R.use_path("csr")
    assert paths.plan_path(R.plan) == "csr"
    R.use_path("stencil")
    assert paths.plan_path(R.plan) == "stencil"


@pytest.mark.parametrize("shear", ["hybrid", "volumetric", "paper"])
def test_the_stencil_bond_plan_gives_the_csr_force_and_strain(shear):
    R = _box(shear=shear)
    csr = R.law._csr_plan(R)
    R.use_path("stencil")
    st = R.plan
    rng = np.random.default_rng(3)
    u = rng.standard_normal((R.n_particles, 3)) * 1e-6
    f0, f1 = np.zeros_like(u), np.full_like(u, np.nan)  # f is overwritten
    csr.force(u, f0)
    st.force(u, f1)
    # the same terms summed in another order: round-off of the largest force
    assert np.abs(f1 - f0).max() < 1e-12 * np.abs(f0).max()
    e0 = csr.strain()
    # the strain is a difference quotient of u (cancellation ~ |u| / |du| d): round-off of 1e-12
    assert np.abs(st.strain() - e0).max() < 1e-12 * np.abs(e0).max()
    idx = np.array([3, 0, R.n_particles - 1])
    np.testing.assert_array_equal(st.strain(idx), st.strain()[idx])


def test_joints_and_ghosts_run_on_csr_and_stencil_says_why(monkeypatch):
    monkeypatch.setattr(paths, "STENCIL_MIN_PARTICLES", 0)
    cut = _box(shear="volumetric", rock_mask=_cut_at_x)  # a joint: rock bonds cut across x = 2.5 d
    assert paths.plan_path(cut.plan) == "csr"  # auto: the stencil cannot represent the cut
    cut.use_path("stencil")
    with pytest.raises(SceneError, match=r"solver\.path.*stencil path cannot run this model"):
        cut.rebuild_plan()
    R = _box()
    R.n_owned = R.n_particles - 1  # as if it had a periodic ghost image
    assert "periodic ghost" in paths.stencil_refusal(R)
    with pytest.raises(SceneError, match="periodic ghost"):
        paths.choose_plan(R, "stencil", lambda: None)
    assert paths.choose_plan(R, "auto", lambda: "csr plan") == "csr plan"
    with pytest.raises(SceneError, match=r"solver\.path.*allowed: auto, csr, stencil"):
        paths.choose_plan(R, "fast", lambda: None)
