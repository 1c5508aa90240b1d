"""Step, time step and set-up of the three lattice formulations on one box (docs/performance.md).

    .venv/bin/python benchmarks/formulation_speed.py [--cells 80] [--rounds 2]

An N^3 box of the paper's rock (nu = 0.2987), roller x faces, viscous ymin, a source on ymax;
for each `[lattice] shear` the build time, the automatic dt and the median of 15 full steps
(after 3), rounds alternating between the formulations.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation


def scene(n: int, shear: str, d: float = 1e-3) -> dict:
    return {
        "material": {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987},
        "lattice": {"kind": "cubic", "diameter": d, "shear": shear},
        "domain": {"box": [[0, 0, 0], [n * d, n * d, n * d]], "reduce": False},
        "boundaries": {"ymin": "viscous", "xmin": "roller", "xmax": "roller"},
        "source": {"face": "ymax", "pulse": "half-sine", "frequency": 4.2e5},
        "time": {"duration": 1e-6},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cells", type=int, default=80)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args(argv)
    for _ in range(args.rounds):
        for shear in ("paper", "hybrid", "volumetric"):
            t0 = time.perf_counter()
            sim = Simulation(parse_scene(scene(args.cells, shear)))
            t_build = time.perf_counter() - t0
            integ = sim.integrator
            for _ in range(3):
                integ.step()
            ts = []
            for _ in range(15):
                t = time.perf_counter()
                integ.step()
                ts.append(time.perf_counter() - t)
            n = sim.region.n_owned
            step = float(np.median(ts))
            print(
                f"{shear:10s} {n} particles: build + dt {t_build:.1f} s, step {1e3 * step:.1f} ms = "
                f"{n / step / 1e6:.2f} M particle-steps/s, dt {sim.dt:.4g} s, paper particles "
                f"{int(sim.region.paper_particle[:n].sum())}, fallback rows {sim.region.plan.n_fallback}",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
