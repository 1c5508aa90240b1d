"""Set-up work done in parts (session 8, memory): the results do not depend on the part sizes.

The star certificates (bonds/dlsm/certificates.py), the one-sided share matrices
(formulation.one_sided_matrices) and the csr plan's row fits (csr_plan._row_fit) work a bounded
number of stars, terms or rows at a time; each result is a per-item computation or a sum in the
items' own order, so any part size gives the same bits (compared with np.array_equal).
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.bonds.dlsm import certificates, formulation
from dlsm_plugin.bonds.dlsm import csr_plan as CP
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region

ROCK = {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987}


def _jointed_box():
    """A rotated hybrid box with a joint: volumetric particles and one-sided shares beside it."""
    d = 1e-3
    return build_region(
        parse_scene(
            {
                "material": ROCK,
                "lattice": {"diameter": d, "rotation_deg": 30.0},
                "domain": {"box": [[0, 0, 0], [8 * d, 10 * d, 6 * d]], "reduce": False},
                "joints": [{"point": [4 * d, 5.37 * d, 3 * d], "normal": [0.1, 1.0, 0.05], "kn": 1e12, "ks": 5e11}],
                "time": {"duration": 1e-6},
                "solver": {"path": "csr"},
            }
        )
    )


def test_results_do_not_depend_on_the_part_sizes():
    region = _jointed_box()
    lat, keep = region.lattice, region._keep
    one_i, one_kappa, one_dx = region.one_sided
    assert one_i.size > 50 and (~keep).any()
    parts, C = formulation.one_sided_matrices(one_i, one_kappa, one_dx)
    parts7, C7 = formulation.one_sided_matrices(one_i, one_kappa, one_dx, chunk=7)
    assert np.array_equal(parts, parts7) and np.array_equal(C, C7)

    n = lat.n_particles
    kn_v = np.full(n, float(np.max(region.kn)))
    ks = np.full(n, -0.1 * float(np.max(region.kn)))  # negative: some stars fail, some pass
    rock = certificates._rock_bonds(lat, keep)
    centres = np.arange(0, lat.n_owned, 3)
    held = np.zeros(3 * n, bool)
    ref = certificates._star_forms_certified(lat, rock, centres, kn_v, ks, held)
    parted = certificates._star_forms_certified(lat, rock, centres, kn_v, ks, held, part=5)
    assert ref.any() and not ref.all()
    assert np.array_equal(ref, parted)  # the same chunks of equal forms, the forms made 5 at a time
    # (the chunk of equal forms is part of the result: a group's verdict is its first star's, and
    # forms equal to 11 digits can fall on both sides of the PSD threshold; here chunk=64 differs)

    ip = np.asarray(region.indptr, np.int64)
    et = np.arange(int(ip[-1])) % 40  # any type ids into a table of bond vectors
    T = np.random.default_rng(0).normal(size=(40, 6))
    rows = np.arange(0, n, 2)
    A, S = CP._row_fit(ip, et, T, rows)
    A3, S3 = CP._row_fit(ip, et, T, rows, chunk=3)
    assert np.array_equal(A, A3) and np.array_equal(S, S3)
