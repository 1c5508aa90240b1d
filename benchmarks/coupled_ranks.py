"""Stepping time of a coupled FEM-DLSM scene on 1 and N MPI ranks (one thread each), alternating.

    NUMBA_THREADING_LAYER=omp .venv/bin/python benchmarks/coupled_ranks.py [--ranks 1 2] [--repeat 2] [SCENE]

Each run is ``mpiexec -n N`` (the venv's) of this file with ``--one``, which builds and runs the
scene and prints summary.json's stepping wall time per step, the time in the particle forces and
in the FE product, and the build time (rank 0). Default scene: benchmarks/coupled_block_large.toml.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def one(scene: str) -> None:
    from dlsm_plugin.scene.parse import load_scene
    from dlsm_plugin.solver.simulation import Simulation

    t0 = time.perf_counter()
    sim = Simulation(load_scene(scene))
    build = time.perf_counter() - t0
    s = sim.run(progress=False).summary
    if sim.ranks.root:
        print(
            f"ranks {sim.ranks.size}: {1e3 * s['wall_time_s'] / s['steps_done']:.2f} ms/step, "
            f"particles {s['time_particles_s']:.3f} s, FE {s['time_fem_s']:.3f} s, build + dt {build:.2f} s "
            f"({s['n_particles']} particles, {s['n_fem_nodes']} FE nodes, {s['steps_done']} steps)",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("scene", nargs="?", default=str(HERE / "coupled_block_large.toml"))
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        one(args.scene)
        return
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    mpiexec = str(Path(sys.executable).parent / "mpiexec")
    for _ in range(args.repeat):
        for n in args.ranks:
            cmd = [mpiexec, "-n", str(n), sys.executable, __file__, "--one", args.scene]
            subprocess.run(cmd, env=env, check=True)


if __name__ == "__main__":
    main()
