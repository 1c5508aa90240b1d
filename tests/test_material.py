import math

import pytest

from dlsm_plugin import Material, PAPER_ROCK, SceneError
from dlsm_plugin.bonds.dlsm.springs import lattice_constants, spring_constants


def test_paper_rock_wave_speeds():
    # Eq 9 with the paper's rock: Cp = 4199.75 m/s (formulation notes section 4)
    assert PAPER_ROCK.Cp == pytest.approx(4199.75, rel=1e-6)
    assert PAPER_ROCK.Z == pytest.approx(2120.0 * 4199.75, rel=1e-6)
    assert PAPER_ROCK.Cs == pytest.approx(math.sqrt(PAPER_ROCK.E / (2 * 1.2987 * 2120.0)), rel=1e-12)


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


@pytest.mark.parametrize(
    "field,value,needle",
    [
        ("density", 0.0, "material.density"),
        ("youngs_modulus", -1e9, "material.youngs_modulus"),
        ("poisson_ratio", 0.5, "-1 < value < 0.5"),
        ("poisson_ratio", -1.0, "material.poisson_ratio"),
    ],
)
def test_bad_material_names_field_and_range(field, value, needle):
    kw = dict(density=2000.0, youngs_modulus=1e9, poisson_ratio=0.2)
    kw[field] = value
    with pytest.raises(SceneError, match=needle.replace("(", r"\(").replace(")", r"\)")):
        Material(**kw)
