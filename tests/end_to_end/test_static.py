"""Static uniaxial-strain and simple-shear tests on a small block recover E and nu (Eqs 1-3)."""

import numpy as np
import pytest

from dlsm_plugin.geometry.box import Box
from dlsm_plugin.lattice.cubic import cubic_lattice
from dlsm_plugin.material import Material
from dlsm_plugin.regions.particles import ParticleRegion

from tests.support import stiffness_matrix

N = 6  # cells per side: 343 particles, K is 1029 x 1029


@pytest.fixture(scope="module")
def lattice():
    return cubic_lattice(Box((0, 0, 0), (N * 1.0, N * 1.0, N * 1.0)), 1.0)


def _solve(K, fixed, u_prescribed):
    free = ~fixed
    u = u_prescribed.copy()
    u[free] = np.linalg.solve(K[np.ix_(free, free)], -K[np.ix_(free, fixed)] @ u_prescribed[fixed])
    return u, K @ u  # displacement and the reactions (K u = external force)


@pytest.mark.parametrize("nu", [0.0, 0.2, 0.2987, 0.4])
def test_block_recovers_E_and_nu(lattice, nu):
    mat = Material(2000.0, 10e9, nu)
    region = ParticleRegion(lattice, np.zeros(lattice.n_particles, int), [mat])
    K = stiffness_matrix(region)
    assert np.abs(K - K.T).max() <= 1e-12 * np.abs(K).max()  # potential-based: K symmetric
    X = region.X
    on = lambda axis, v: np.flatnonzero(np.abs(X[:, axis] - v) < 1e-9)  # noqa: E731
    L, A, eps = N * 1.0, (N * 1.0) ** 2, 1e-4

    # uniaxial strain: rollers on all faces, the top pushed down by eps L; interior solved for
    fixed = np.zeros(region.n_dof, bool)
    up = np.zeros(region.n_dof)
    for axis in range(3):
        fixed[3 * on(axis, 0.0) + axis] = True
        fixed[3 * on(axis, L) + axis] = True
    up[3 * on(1, L) + 1] = -eps * L
    _, R = _solve(K, fixed, up)
    M = -R[3 * on(1, L) + 1].sum() / A / eps  # sigma_yy / eps_yy = lambda + 2G
    lam = -R[3 * on(0, L) + 0].sum() / A / eps  # sigma_xx / eps_yy = lambda

    # simple shear: u_x = gamma y on the whole boundary, interior free
    bnd = np.zeros(lattice.n_particles, bool)
    for axis in range(3):
        bnd[on(axis, 0.0)] = bnd[on(axis, L)] = True
    fixed = np.repeat(bnd, 3)
    up = np.zeros(region.n_dof)
    up[0::3] = 1e-4 * X[:, 1]
    _, R = _solve(K, fixed, up)
    G = R[3 * on(1, L) + 0].sum() / A / 1e-4

    E = G * (3 * lam + 2 * G) / (lam + G)
    nu_measured = lam / (2 * (lam + G))
    # 0.5 % (the bar): boundary particles have one-sided strain fits; the bulk is exact.
    assert E == pytest.approx(mat.E, rel=5e-3)
    assert nu_measured == pytest.approx(nu, abs=5e-3 * max(nu, 0.2))
    assert M == pytest.approx(mat.p_modulus, rel=5e-3)


def test_alpha_is_15_over_d_for_a_box(lattice):
    # Eq 3 over the real (boundary-weighted) bonds and volume: exactly the bulk 15/d
    assert lattice.alpha() == pytest.approx(15.0, rel=1e-12)
    assert lattice.volume.sum() == pytest.approx(N**3, rel=1e-12)
