"""Model only what a scene needs: a periodic plane-wave column reduced to one lattice period."""

import time

import numpy as np
import pytest

from dlsm_plugin.lattice.cubic import periodic_width
from dlsm_plugin.scene.reduction import reduce_scene
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation

from tests.support import column_scene


@pytest.mark.parametrize("rotation,periods", [(0.0, (4, 3)), (45.0, (3, 2))])
def test_reduced_column_matches_full_width_to_round_off(rotation, periods):
    d = 1e-3
    w, angle = periodic_width(rotation, d)
    s = column_scene(
        length=0.12,
        d=d,
        rotation=angle,
        frequency=PAPER_F(d),
        probes=[("inc", 0.09), ("tr", 0.03)],
        joints=[{"point": [0, 0.0605, 0], "normal": [0, 1, 0], "kn": 2e12, "ks": 1e12}],
    )
    s["boundaries"].update(xmin="periodic", xmax="periodic", zmin="periodic", zmax="periodic")
    s["domain"]["box"] = [[0, 0, 0], [periods[0] * w, 0.12, periods[1] * d]]
    for p in s["probes"]:
        p["point"] = [0.37 * periods[0] * w, p["point"][1], 0.61 * periods[1] * d]
    s["time"]["dt"] = 1.5e-7  # the same step for both (the automatic one is estimated per model)
    s["domain"]["reduce"] = False
    full = parse_scene(s)
    reduced, info = reduce_scene(full)
    s["domain"]["reduce"] = True
    assert Simulation(parse_scene(s)).reduction == info  # what `dlsm run` does by default
    assert info["reduced"] and info["factor"] == pytest.approx(periods[0] * periods[1])
    t0 = time.perf_counter()
    r_full = Simulation(full).run(progress=False)
    t_full = time.perf_counter() - t0
    t0 = time.perf_counter()
    r_red = Simulation(reduced).run(progress=False)
    t_red = time.perf_counter() - t0
    for name in ("inc", "tr"):
        a, b = r_full.probes[name]["velocity"], r_red.probes[name]["velocity"]
        # the same lattice sums in another particle order: round-off only
        assert np.abs(a - b).max() <= 1e-10 * np.abs(a).max(), (name, np.abs(a - b).max())
    assert r_full.summary["n_particles"] == pytest.approx(info["factor"] * r_red.summary["n_particles"], rel=1e-9)
    print(f"rotation {rotation}: reduced {info['factor']:.0f}x fewer particles, wall {t_full:.2f} s -> {t_red:.2f} s")


def PAPER_F(d):
    from dlsm_plugin.material import PAPER_ROCK

    return PAPER_ROCK.Cp / (40 * d)


def test_scenes_that_are_not_uniform_are_left_alone():
    s = column_scene(length=0.02, width_cells=4, d=1e-3)  # roller sides: no exact reduction
    assert not reduce_scene(parse_scene(s))[1]["reduced"]
    s["boundaries"].update(xmin="periodic", xmax="periodic", zmin="periodic", zmax="periodic")
    s["joints"] = [{"point": [0, 0.01, 0], "normal": [0.6, 0.8, 0], "kn": 1e12}]  # inclined joint
    assert not reduce_scene(parse_scene(s))[1]["reduced"]
