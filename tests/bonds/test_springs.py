"""The DLSM's spring constants (dlsm_plugin.bonds.dlsm.springs, Eqs 1-2)."""

import pytest

from dlsm_plugin import Material
from dlsm_plugin.bonds.dlsm.springs import lattice_constants, spring_constants


def test_spring_constants_eqs_1_2():
    m = Material(2000.0, 10e9, 0.3)
    kn, ks = spring_constants(m, alpha=15.0 / 1e-3)
    assert kn == pytest.approx(3 * 10e9 / (15e3 * 0.4))
    assert ks == pytest.approx(3 * (1 - 1.2) * 10e9 / (15e3 * 1.3 * 0.4))
    assert ks < 0  # nu > 0.25 needs the multi-body shear spring
    # the volumetric split of the same material: kn = 15 G / alpha, ks = 0, lambda_v = lambda - G
    kn_v, ks_v, lv = lattice_constants(m, 15.0 / 1e-3, "volumetric")
    assert (kn_v, ks_v) == (pytest.approx(15 * m.G / 15e3), 0.0) and lv == pytest.approx(m.lame_lambda - m.G)
    assert lattice_constants(m, 15.0 / 1e-3, "paper") == (kn, ks, 0.0)
