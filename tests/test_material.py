import math

import pytest

from dlsm_plugin import Material, PAPER_ROCK, SceneError


def test_paper_rock_wave_speeds():
    # Eq 9 with the paper's rock: Cp = 4199.75 m/s (formulation notes section 4)
    assert PAPER_ROCK.Cp == pytest.approx(4199.75, rel=1e-6)
    assert PAPER_ROCK.Z == pytest.approx(2120.0 * 4199.75, rel=1e-6)
    assert PAPER_ROCK.Cs == pytest.approx(math.sqrt(PAPER_ROCK.E / (2 * 1.2987 * 2120.0)), rel=1e-12)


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
