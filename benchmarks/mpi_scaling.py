"""Stepping on 1, 2, 3 MPI ranks of one thread each: the large-models issue's box, side by side.

    .venv/bin/python benchmarks/mpi_scaling.py [--d 1e-3] [--steps 60] [--ranks 1,2,3] [--out results/mpi_scaling.json]

The box (0.1 x 0.2 x 0.1 m, the paper's rock, a 100 kHz half-sine from ymax, the other five faces
viscous; d = 1 mm gives 2.05e6 particles) is built and run by ``mpiexec -n N`` (the venv's MPICH)
for each N in turn, NUMBA_NUM_THREADS=1, ``--steps`` steps after a 5-step warm-up run in the same
process. One rank runs ``--path`` (csr by default: the path the ranks run, so the ratio is the
parallel one; ``--path auto`` gives it the stencil). Each line: ranks, build time, stepping seconds (the run's own wall time, rank 0), the
speed-up against one rank, the halo's share of the particles each rank holds, and the bytes one
exchange moves per rank. The figures go into docs/performance.md ("MPI").
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def worker(d: float, steps: int, path: str) -> None:
    """One measurement inside ``mpiexec`` (every rank runs it; rank 0 prints the JSON line)."""
    from benchmarks.setup_speed import box_scene
    from dlsm_plugin.ranks import world
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver.simulation import Simulation

    ranks = world()
    table = box_scene(d)
    table["solver"] = {"path": path}
    scene = parse_scene(table)
    t0 = time.perf_counter()
    sim = Simulation(scene)
    build = time.perf_counter() - t0
    sim.run(progress=False, stop_after_steps=5)  # warm-up (compiled kernels, first halo exchanges)
    ranks.barrier()
    res = sim.run(progress=False, stop_after_steps=steps)
    r = sim.region
    halo = r.halo
    local = {
        "owned": int(r.n_owned),
        "held": int(r.n_local - r.n_owned),
        "exchanged": 0 if halo is None else int(halo.ghosts.size),
        "exported": 0 if halo is None else int(halo.export.size),
    }
    parts = ranks.gather(local)
    if ranks.root:
        assert parts is not None
        line = {
            "ranks": ranks.size,
            "path": res.summary.get("path"),
            "n_particles": res.summary["n_particles"],
            "build_s": build,
            "dt_estimate_s": sim.dt_time,
            "steps": steps,
            "stepping_s": res.summary["wall_time_s"],
            "ms_per_step": 1e3 * res.summary["wall_time_s"] / steps,
            "particle_steps_per_s": res.summary["particle_steps_per_s"],
            "per_rank": parts,
        }
        print("RESULT " + json.dumps(line), flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--d", type=float, default=1e-3)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--ranks", default="1,2,3")
    ap.add_argument("--out", default="")
    ap.add_argument(
        "--path",
        default="csr",
        help="[solver] path of every run (csr: what MPI ranks run; 'auto' gives one rank the stencil)",
    )
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.d, args.steps, args.path)
        return 0
    mpiexec = Path(sys.executable).parent / "mpiexec"
    env = dict(os.environ, NUMBA_NUM_THREADS="1", PYTHONPATH=str(HERE.parent))
    rows = []
    for n in (int(x) for x in args.ranks.split(",")):
        cmd = [str(mpiexec), "-n", str(n), sys.executable, str(Path(__file__)), "--worker", "--d", str(args.d)]
        cmd += ["--steps", str(args.steps), "--path", args.path if n == 1 else "auto"]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=HERE.parent)
        line = next((x for x in proc.stdout.splitlines() if x.startswith("RESULT ")), None)
        if line is None:
            print(proc.stdout[-2000:], proc.stderr[-4000:], file=sys.stderr)
            return 1
        row = json.loads(line[len("RESULT ") :])
        rows.append(row)
        base = rows[0]["stepping_s"]
        held = max(p["held"] / (p["owned"] + p["held"]) for p in row["per_rank"])
        sent = max(24 * (p["exported"] + p["exchanged"]) for p in row["per_rank"])
        print(
            f"ranks {n} ({row['path']}): build {row['build_s']:.1f} s, dt {row['dt_estimate_s']:.1f} s, stepping "
            f"{row['ms_per_step']:.1f} ms/step ({row['particle_steps_per_s'] / 1e6:.1f} M p-s/s), "
            f"speed-up {base / row['stepping_s']:.2f}x, margin share {100 * held:.1f} %, "
            f"halo bytes per exchange {sent / 1e6:.2f} MB",
            flush=True,
        )
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps({"uptime": os.getloadavg(), "runs": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
