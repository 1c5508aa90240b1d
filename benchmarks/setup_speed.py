"""Set-up speed per stage of a large box model (issue 12, "Large models"), in us per particle.

    .venv/bin/python benchmarks/setup_speed.py [--d 2e-3] [--repeat 3] [--shear hybrid]

The box of the issue (0.1 x 0.2 x 0.1 m, the paper's rock, a 100 kHz half-sine from ymax, the other
five faces viscous; d = 1 mm gives 2.05e6 particles, d = 2 mm 2.6e5), built by
:func:`dlsm_plugin.solver.build.build_particles` with its stage timings (lattice, joints, region,
boundaries, formulation, source), then the CSR plan; each stage's median over ``--repeat`` builds,
in us per owned particle. Then the critical time step (regions/critical_step.py) two ways, side by
side on the built region: ``dt (bound)``, what ``stable_dt()`` does (the alternating modes'
Rayleigh quotients, the bound with its sweeps, the iterative estimate only if the slack is over
10 %), and ``dt (power)``, the iterative estimate alone (Lanczos, power iteration's Krylov form,
from the bound-weighted start, to a Ritz residual of 1e-4; the former ``stable_dt()`` ran plain
power iteration, up to 200 iterations); neither is in the total.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from dlsm_plugin.regions.particles import ParticleRegion
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_particles, scene_geometry

STAGES = ("lattice", "joints", "region", "boundaries", "formulation", "source", "plan")
DT_STAGES = ("dt (bound)", "dt (power)")


def box_scene(d: float, shear: str = "hybrid") -> dict:
    """The issue's box scene at spacing ``d``."""
    faces = ("xmin", "xmax", "ymin", "zmin", "zmax")
    return {
        "material": {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987},
        "lattice": {"kind": "cubic", "diameter": d, "shear": shear},
        "domain": {"box": [[0, 0, 0], [0.1, 0.2, 0.1]], "reduce": False},
        "boundaries": {f: "viscous" for f in faces},
        "source": {"face": "ymax", "pulse": "half-sine", "frequency": 1e5},
        "time": {"duration": 2e-5},
    }


def timed_build(scene) -> tuple[dict, ParticleRegion]:
    """(seconds per stage, region): :func:`build_particles` with its stage timings, then the plan,
    then the two critical-step estimates (``t["step"]``: the CriticalStep of ``stable_dt()``)."""
    from dlsm_plugin.regions import critical_step as cs

    t: dict = {}
    region = build_particles(scene, scene_geometry(scene), timings=t)
    t0 = time.perf_counter()
    region.rebuild_plan()
    t["plan"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    region.stable_dt()
    t["dt (bound)"] = time.perf_counter() - t0
    t["step"] = region.critical_step
    t0 = time.perf_counter()
    lam, its = cs.power_iteration(region)
    t["dt (power)"] = time.perf_counter() - t0
    t["power"] = (lam, its)
    return t, region


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--d", type=float, default=2e-3, help="particle spacing [m] (1e-3: 2.05e6 particles)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--shear", default="hybrid")
    args = ap.parse_args(argv)
    scene = parse_scene(box_scene(args.d, args.shear))
    timed_build(parse_scene(box_scene(0.01, args.shear)))  # compile / warm the caches
    runs = []
    n = 0
    for _ in range(args.repeat):
        t, region = timed_build(scene)
        n = region.n_owned
        runs.append(t)
        del region
    print(f"{n} particles, d = {args.d:g} m, shear = {args.shear}, load {os.getloadavg()[0]:.2f}")
    total = 0.0
    for s in STAGES:
        med = float(np.median([r[s] for r in runs]))
        total += med
        print(f"  {s:12s} {1e6 * med / n:7.2f} us/particle  ({med:.2f} s)")
    print(f"  {'total':12s} {1e6 * total / n:7.2f} us/particle  ({total:.2f} s)")
    for s in DT_STAGES:
        med = float(np.median([r[s] for r in runs]))
        print(f"  {s:12s} {1e6 * med / n:7.2f} us/particle  ({med:.2f} s)")
    step, (lam, its) = runs[-1]["step"], runs[-1]["power"]
    print(
        f"  stable_dt: method {step.method}, slack {step.slack:.4f}, sweeps {step.sweeps}, "
        f"lambda_bound {step.lambda_bound:.6g}, lambda_lower {step.lambda_lower:.6g}; "
        f"Lanczos alone: {its} iterations, 1.02 lambda {1.02 * lam:.6g}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
