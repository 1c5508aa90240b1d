"""Run throughput of each force path on one scene, next to the csr kernel bench (issue 12).

    .venv/bin/python benchmarks/run_paths.py [--d 1e-3] [--repeat 3] [--bench-repeats 11]

The large-models box (benchmarks/setup_speed.py ``box_scene``: 0.1 x 0.2 x 0.1 m, the paper's
rock, 100 kHz half-sine from ymax, the other five faces viscous, hybrid formulation, 2e-5 s) is
built once; then ``Simulation(scene, region).run()`` alternately with ``[solver] path = "csr"``
and ``"stencil"`` in ``--repeat`` rounds (one step ``dt`` for all: the csr run's times 0.999; the
critical step estimated once), each run's ``particle_steps_per_s`` from its summary (the whole
run loop: forces, sources, dashpots, update, probes, run guard), and in each round ``dlsm
bench``'s csr figure (:func:`dlsm_plugin.validation.bench.measure_path` on the bench's box of the
same particle count, at the run's thread count). Prints medians, the ratios (of the medians, and
the median of each round's ratio) and the largest relative probe difference between the paths.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import time
from pathlib import Path

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from setup_speed import box_scene  # noqa: E402

from dlsm_plugin.scene.parse import parse_scene  # noqa: E402
from dlsm_plugin.solver.build import build_particles, scene_geometry  # noqa: E402
from dlsm_plugin.solver.simulation import Simulation  # noqa: E402

PROBES = [
    {"name": "centre", "point": [0.05, 0.1, 0.05]},
    {"name": "near_source", "point": [0.05, 0.19, 0.05]},
    {"name": "edge", "point": [0.0, 0.19, 0.0]},
]


def scene_for(d: float, path: str, dt: float | None = None, duration: float | None = None):
    raw = box_scene(d)
    if duration is not None:
        raw["time"]["duration"] = duration
    raw["solver"] = {"path": path}
    raw["probes"] = PROBES
    if dt is not None:
        raw["time"]["dt"] = dt
    return parse_scene(raw)


def run_once(region, d: float, path: str, dt: float | None, stepping: str = "auto", duration=None) -> dict:
    """One run of the scene on ``path`` (the region reused); its summary and probes."""
    t0 = time.perf_counter()
    sim = Simulation(scene_for(d, path, dt, duration), region=region, stepping=stepping)
    region.plan  # noqa: B018  (built here, not inside the timed run)
    setup = time.perf_counter() - t0
    res = sim.run(progress=False)
    s = res.summary
    out = {
        "path": s["path"],
        "stepping": s["stepping"],
        "particle_steps_per_s": s["particle_steps_per_s"],
        "wall_s": s["wall_time_s"],
        "n_steps": s["n_steps"],
        "dt": sim.dt,
        "dt_critical": sim.dt_critical,
        "setup_s": setup,
        "probes": res.probes,
    }
    del sim, res
    gc.collect()
    return out


def probe_difference(a: dict, b: dict) -> float:
    """Largest |a - b| / max |a| over the probes' velocity, displacement and stress histories."""
    worst = 0.0
    for name, fa in a.items():
        for k in ("velocity", "displacement", "stress"):
            x, y = fa[k], b[name][k]
            worst = max(worst, float(np.abs(x - y).max() / max(np.abs(x).max(), 1e-300)))
    return worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--d", type=float, default=1e-3, help="particle spacing [m] (1e-3: 2.05e6 particles)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per path (alternating)")
    ap.add_argument("--bench-repeats", type=int, default=11)
    ap.add_argument("--duration", type=float, default=None, help="simulated time [s] (default the scene's 2e-5 s)")
    ap.add_argument("--json", type=str, default="", help="also write the figures to this file")
    ap.add_argument(
        "--per-step", action="store_true", help="also run the stencil step by step (converting u and f every step)"
    )
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    scene = scene_for(args.d, "csr")
    t0 = time.perf_counter()
    region = build_particles(scene, scene_geometry(scene))
    build = time.perf_counter() - t0
    n = region.n_owned
    print(f"{n} particles, d = {args.d:g} m, {numba.get_num_threads()} threads, build {build:.1f} s, load {load0:.2f}")
    first = run_once(region, args.d, "csr", None)  # also compiles; fixes dt for every run
    dt = 0.999 * first["dt"]
    dt_critical = first["dt_critical"]
    region.stable_dt = lambda *a, **k: dt_critical  # estimated once (power iteration, ~200 forces)
    from dlsm_plugin.validation.bench import box_arrays, box_shape, measure_path

    t = numba.get_num_threads()
    box = box_arrays(box_shape(n), d=1e-3)  # dlsm bench's box of about n particles
    variants = [("csr", "csr", "auto"), ("stencil", "stencil", "auto")]
    if args.per_step:
        variants.append(("stencil per-step", "stencil", "python"))
    runs: dict[str, list] = {name: [] for name, _, _ in variants}
    bench: list[float] = []
    probes: dict = {}
    for k in range(args.repeat):
        for name, path, stepping in variants:
            r = run_once(region, args.d, path, dt, stepping, args.duration)
            assert r["path"] == path, r["path"]
            runs[name].append(r["particle_steps_per_s"])
            probes.setdefault(name, r["probes"])
            print(
                f"  {name:16s} {r['particle_steps_per_s'] / 1e6:7.2f} M particle-steps/s ({r['stepping']} stepping) "
                f"({r['n_steps']} steps, {r['wall_s']:.2f} s; plan {r['setup_s']:.1f} s)",
                flush=True,
            )
        b = measure_path("csr", box, threads=(t,), repeats=args.bench_repeats)["threads"][str(t)]
        bench.append(b["particle_steps_per_s"])
        gc.collect()
        print(
            f"  csr bench        {bench[-1] / 1e6:7.2f} M particle-steps/s ({box.n} particles, {t} threads); "
            f"round {k + 1}: stencil run / csr bench {runs['stencil'][-1] / bench[-1]:.2f}, load {os.getloadavg()[0]:.2f}",
            flush=True,
        )
    bmed = float(np.median(bench))
    med = {p: float(np.median(v)) for p, v in runs.items()}
    per_round = {p: float(np.median(np.array(v) / np.array(bench))) for p, v in runs.items()}
    diff = probe_difference(probes["csr"], probes["stencil"])
    load1 = os.getloadavg()[0]
    print(f"csr bench median {bmed / 1e6:.2f} M particle-steps/s")
    for name in runs:
        print(
            f"run {name:16s} median {med[name] / 1e6:.2f} M/s = {med[name] / bmed:.2f} x the csr bench "
            f"(median of the rounds' ratios {per_round[name]:.2f})"
        )
    print(f"stencil / csr run: {med['stencil'] / med['csr']:.2f}x; probes differ by {diff:.2e} (relative)")
    print(f"load {load0:.2f} -> {load1:.2f}")
    if args.json:
        fig = {
            "n_particles": n,
            "d": args.d,
            "threads": t,
            "runs": runs,
            "csr_bench": bench,
            "median": med,
            "csr_bench_median": bmed,
            "ratio_to_bench": {p: v / bmed for p, v in med.items()},
            "median_round_ratio_to_bench": per_round,
            "probe_difference": diff,
            "load": [load0, load1],
        }
        Path(args.json).write_text(json.dumps(fig, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
