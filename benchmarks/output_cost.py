"""Cost of probe and field output per step on a large box model (issue 12, "Large models").

    .venv/bin/python benchmarks/output_cost.py [--across 5] [--particles 2e5] [--steps 200] [--repeats 3]

A box of the paper's rock at d = 2 mm, ``--across`` particles in x and z and as many along y as
give about ``--particles`` in all, a half-sine plane wave from ymax, the other five faces viscous.
Cases, each the same ``--steps`` steps:

    (a) 1 probe, no fields
    (b) 1000 probes on a 5 x 40 x 5 grid inside the box, alternately "particle" and "plane",
        record_every = 1
    (c) (b) + [output] fields_every = 100, fields displacement, velocity (under a temporary folder)
    (d) (c) with strain and stress as well

One region is built and shared (a Simulation's state lives in its integrator); each run is a fresh
``Simulation(scene, region=region).run(out=tmp)`` timed around ``run()``, after one warm-up run of
each case (Numba compile). The runs go round the cases ``--repeats`` times; the figure is the
median ms per step, and the overhead is over (a). The machine's load average is printed before and after.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.simulation import Simulation

ROCK = {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987}
D = 2e-3  # m
GRID = (5, 40, 5)  # probe points in x, y, z
CASES = {
    "a": "1 probe, no fields",
    "b": "1000 probes (500 particle, 500 plane)",
    "c": "(b) + fields u, v every 100",
    "d": "(b) + fields u, v, strain, stress every 100",
}


def box(across: int, particles: float) -> list[list[float]]:
    """The box with ``across`` particles in x and z and about ``particles`` in all."""
    along = max(2, round(particles / across**2))
    return [[0.0, 0.0, 0.0], [(across - 1) * D, (along - 1) * D, (across - 1) * D]]


def grid_probes(lo, hi) -> list[dict]:
    """GRID points at the cell centres of a regular grid over the box, alternately particle and plane."""
    axes = [lo[i] + (np.arange(GRID[i]) + 0.5) / GRID[i] * (hi[i] - lo[i]) for i in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return [
        {"name": f"p{k}", "point": p.tolist(), "average": "plane" if k % 2 else "particle"} for k, p in enumerate(pts)
    ]


def scene(case: str, bounds, steps: int, dt: float):
    """The scene of one case: ``steps`` steps of ``dt``."""
    lo, hi = bounds
    data: dict = {
        "material": ROCK,
        "lattice": {"kind": "cubic", "diameter": D},
        "domain": {"box": bounds, "reduce": False},
        "boundaries": {f: "viscous" for f in ("xmin", "xmax", "ymin", "zmin", "zmax")},
        "source": {"face": "ymax", "pulse": "half-sine", "frequency": 1e5},
        "time": {"duration": steps * dt, "dt": dt, "record_every": 1},
        "probes": [{"name": "top", "point": [0.5 * (lo[i] + hi[i]) for i in range(3)]}],
    }
    if case != "a":
        data["probes"] = grid_probes(lo, hi)
    if case in "cd":
        fields = ["displacement", "velocity"] + (["strain", "stress"] if case == "d" else [])
        data["output"] = {"fields_every": 100, "fields": fields}
    return parse_scene(data)


def timed_run(sc, region, tmp: Path, stop_after_steps: int | None = None) -> float:
    """Seconds per step of one run of ``sc`` (a fresh Simulation on ``region``), output under ``tmp``."""
    sim = Simulation(sc, region=region)
    with tempfile.TemporaryDirectory(dir=tmp) as out:
        t0 = time.perf_counter()
        res = sim.run(progress=False, out=out, stop_after_steps=stop_after_steps)
        wall = time.perf_counter() - t0
    return wall / res.summary["steps_done"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--across", type=int, default=5, help="particles across x and z")
    ap.add_argument("--particles", type=float, default=2e5, help="about this many particles")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    load0 = os.getloadavg()
    bounds = box(args.across, args.particles)
    first = Simulation(scene("a", bounds, args.steps, 1.0e-9))  # builds the shared region; dt checked below
    region, dt = first.region, 0.8 * first.dt_critical
    scenes = {c: scene(c, bounds, args.steps, dt) for c in CASES}
    times: dict = {c: [] for c in CASES}
    with tempfile.TemporaryDirectory() as tmp:
        for c in CASES:  # warm-up: compile, past the first field snapshot
            timed_run(scenes[c], region, Path(tmp), stop_after_steps=min(args.steps, 20))
        for _ in range(args.repeats):
            for c in CASES:
                times[c].append(timed_run(scenes[c], region, Path(tmp)))
    ms = {c: 1e3 * statistics.median(t) for c, t in times.items()}
    n_idx = sum(p.size for p in Simulation(scenes["b"], region=region).probes.set.particles)
    print(
        f"{region.n_owned} particles ({args.across} x {round(args.particles / args.across**2)} x {args.across}, "
        f"d = {D * 1e3:g} mm), {args.steps} steps, median of {args.repeats}; "
        f"probes of (b)-(d) read {n_idx} particle rows"
    )
    print("\n| case | ms/step | overhead vs (a) |\n|---|---|---|")
    for c, what in CASES.items():
        print(f"| ({c}) {what} | {ms[c]:.1f} | {100 * (ms[c] / ms['a'] - 1):+.1f} % |")
    print(f"\nload average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after", end=" ")
    print(" ".join(f"{x:.2f}" for x in os.getloadavg()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
