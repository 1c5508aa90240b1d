"""Set-up speed and peak memory per stage of a large box model (issue 12, "Large models").

    .venv/bin/python benchmarks/setup_speed.py [--d 2e-3] [--repeat 3] [--shear hybrid]
    .venv/bin/python benchmarks/setup_speed.py --d 1e-3 --memory [--steps 20]
    .venv/bin/python benchmarks/setup_speed.py --d 1e-3 --compare /path/to/other/checkout . [--memory]
    .venv/bin/python benchmarks/setup_speed.py --d 2e-3 --memory --rotation 45 --joints 3 [--shares balanced]

The box of the issue (0.1 x 0.2 x 0.1 m, the paper's rock, a 100 kHz half-sine from ymax, the other
five faces viscous; d = 1 mm gives 2.05e6 particles, d = 2 mm 2.6e5); ``--rotation`` turns its
lattice about z, ``--joints`` crosses it with parallel persistent joints (their cut bonds).

Speed (default): :func:`dlsm_plugin.solver.build.build_particles` with its stage timings (lattice,
joints, region, boundaries, formulation, source), then the plan of the run's force path; each
stage's median over ``--repeat`` builds, in us per owned particle. Then the critical time step
(regions/critical_step.py) two ways on the built region: ``dt (bound)``, what ``stable_dt()`` does
(the alternating modes' Rayleigh quotients, the bound with its sweeps, Lanczos only if the slack
is over 10 %; in the total), and ``dt (power)``, Lanczos alone from the bound-weighted start to a
Ritz residual of 1e-4 (not in the total).

Memory (``--memory``): what ``dlsm run`` does, in this process after a small warm-up model:
``Simulation(scene)`` (build, plan, critical step, probes, integrator) and ``--steps`` steps,
with the resident set size (VmRSS) after each stage and its peak (VmHWM) during it: the peak is
reset at every stage boundary (``/proc/self/clear_refs``), so each stage's figure is its own and
the largest of them is the peak of the whole run, warm-up and import excluded only in so far as
they are below it. Per particle in B and kB (1000 B).

``--compare A B ...``: the same measurements (``--json``) in fresh subprocesses with
``PYTHONPATH`` set to each checkout in turn, alternating A, B, A, B, ... for ``--repeat`` rounds (one
build each), so a shared machine's load hits every tree alike; medians per tree.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

STAGES = ("lattice", "joints", "region", "boundaries", "formulation", "shares", "source", "plan")
DT_STAGES = ("dt (bound)", "dt (power)")


def box_scene(
    d: float, shear: str = "hybrid", path: str = "auto", rotation: float = 0.0, joints: int = 0, shares: str = "area"
) -> dict:
    """The issue's box scene at spacing ``d`` (``[solver] path``: the force path), its lattice
    rotated by ``rotation`` deg about z, crossed by ``joints`` parallel persistent joints (normal
    (0.1, 1, 0.05), evenly spaced along y, off the lattice planes), their areas shared over the cut
    bonds as ``shares`` says (``[solver] joint_shares``: "area" or "balanced", joints/shares.py)."""
    faces = ("xmin", "xmax", "ymin", "zmin", "zmax")
    scene = {
        "solver": {"path": path, "joint_shares": shares},
        "material": {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987},
        "lattice": {"kind": "cubic", "diameter": d, "shear": shear, "rotation_deg": rotation},
        "domain": {"box": [[0, 0, 0], [0.1, 0.2, 0.1]], "reduce": False},
        "boundaries": {f: "viscous" for f in faces},
        "source": {"face": "ymax", "pulse": "half-sine", "frequency": 1e5},
        "time": {"duration": 2e-5},
    }
    if joints:
        y = [0.2 * (k + 1) / (joints + 1) + 0.37 * d for k in range(joints)]
        scene["joints"] = [{"point": [0.05, yk, 0.05], "normal": [0.1, 1.0, 0.05], "kn": 1e12, "ks": 5e11} for yk in y]
    return scene


def timed_build(scene) -> tuple[dict, object]:
    """(seconds per stage, region): :func:`build_particles` with its stage timings, then the plan,
    then the two critical-step estimates (``t["step"]``: the CriticalStep of ``stable_dt()``)."""
    from dlsm_plugin.regions import critical_step as cs
    from dlsm_plugin.solver.build import build_particles, scene_geometry

    t: dict = {}
    cpu = time.process_time()
    region = build_particles(scene, scene_geometry(scene), timings=t)
    t0 = time.perf_counter()
    region.rebuild_plan()
    t["plan"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    region.stable_dt()
    t["dt (bound)"] = time.perf_counter() - t0
    t["cpu"] = time.process_time() - cpu  # of the set-up (build, plan, dt (bound)), all threads
    t["step"] = region.critical_step
    t0 = time.perf_counter()
    lam, its = cs.power_iteration(region)
    t["dt (power)"] = time.perf_counter() - t0
    t["power"] = (lam, its)
    return t, region


def speed(d: float, repeat: int, shear: str, **box) -> dict:
    """Median seconds per stage over ``repeat`` builds, the particle count and the critical step."""
    from dlsm_plugin.scene.parse import parse_scene

    scene = parse_scene(box_scene(d, shear, **box))
    timed_build(parse_scene(box_scene(0.01, shear)))  # compile / warm the caches
    runs, n = [], 0
    for _ in range(repeat):
        t, region = timed_build(scene)
        n = region.n_owned
        runs.append(t)
        del region
    step, (lam, its) = runs[-1]["step"], runs[-1]["power"]
    return {
        "particles": n,
        "seconds": {s: float(np.median([r.get(s, 0.0) for r in runs])) for s in STAGES + DT_STAGES},
        "cpu_seconds": float(np.median([r["cpu"] for r in runs])),
        "threads": int(__import__("numba").get_num_threads()),
        "critical_step": step.summary() | {"dt": step.dt},
        "lanczos": {"iterations": its, "lambda": lam},
    }


class _Peaks:
    """Per stage: resident set size at its end and its peak (VmHWM, reset at every mark)."""

    def __init__(self):
        self.rows: list[tuple[str, int, int, float]] = []
        self.t0 = time.perf_counter()
        self.reset = self._can_reset()

    @staticmethod
    def _status(key: str) -> int:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(key):
                    return int(line.split()[1]) * 1024
        return 0

    @staticmethod
    def _can_reset() -> bool:
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
            return True
        except OSError:
            return False

    def mark(self, stage: str) -> None:
        t = time.perf_counter()
        self.rows.append((stage, self._status("VmRSS:"), self._status("VmHWM:"), t - self.t0))
        if self.reset:
            self._can_reset()
        self.t0 = time.perf_counter()


def memory(d: float, steps: int, shear: str, path: str = "auto", **box) -> dict:
    """Resident and peak memory per stage of ``Simulation(scene)`` and ``steps`` steps (``dlsm run``)."""
    from dlsm_plugin.regions import critical_step as cs
    from dlsm_plugin.regions.particles import ParticleRegion
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver import build
    from dlsm_plugin.solver.simulation import Simulation

    Simulation(parse_scene(box_scene(0.01, shear))).run(stop_after_steps=2)  # compile / warm
    peaks = _Peaks()

    class Stages(build._Stages):
        def mark(self, stage):
            super().mark(stage)
            peaks.mark(stage)

    stages, rebuild, critical = build._Stages, ParticleRegion.rebuild_plan, cs.critical_step

    def rebuild_plan(region):
        peaks.mark("dt: before the plan")
        rebuild(region)
        peaks.mark("plan")

    def critical_step(*a, **k):
        step = critical(*a, **k)
        peaks.mark("dt: after the plan")
        return step

    build._Stages, ParticleRegion.rebuild_plan, cs.critical_step = Stages, rebuild_plan, critical_step  # type: ignore[method-assign]
    try:
        peaks.mark("start")
        sim = Simulation(parse_scene(box_scene(d, shear, path, **box)))
        peaks.mark("probes, integrator")
        result = sim.run(stop_after_steps=steps)
        peaks.mark(f"{steps} steps")
    finally:
        build._Stages, ParticleRegion.rebuild_plan, cs.critical_step = stages, rebuild, critical  # type: ignore[method-assign]
    n = sim.region.n_owned
    stages = [{"stage": s, "rss": rss, "peak": hwm, "seconds": sec} for s, rss, hwm, sec in peaks.rows]
    peak = max(r["peak"] for r in stages[1:])
    return {
        "particles": n,
        "path": result.summary["path"],
        "stages": stages,
        "peak": peak,
        "peak_per_particle": peak / n,
        "peak_reset": peaks.reset,
        "critical_step": result.summary["critical_step"],
    }


def print_speed(r: dict, label: str = "") -> None:
    n, sec = r["particles"], r["seconds"]
    total = sum(sec[s] for s in STAGES + ("dt (bound)",))
    print(f"{label}{n} particles")
    for s in STAGES + DT_STAGES:
        print(f"  {s:12s} {1e6 * sec[s] / n:7.2f} us/particle  ({sec[s]:.2f} s)")
    print(f"  {'total':12s} {1e6 * total / n:7.2f} us/particle  ({total:.2f} s; build, plan and dt (bound))")
    print(
        f"  {'cpu':12s} {1e6 * r['cpu_seconds'] / n:7.2f} us/particle  (process time of the total, {r['threads']} thread(s))"
    )
    c = r["critical_step"]
    print(
        f"  stable_dt: method {c['method']}, slack {c['slack']:.4f}, sweeps {c['sweeps']}, "
        f"iterations {c['iterations']}, lambda_bound {c['lambda_bound']:.6g}, dt {c['dt']:.6g} s; "
        f"Lanczos alone: {r['lanczos']['iterations']} iterations"
    )


def print_memory(r: dict, label: str = "") -> None:
    n = r["particles"]
    print(f"{label}{n} particles, path {r['path']} (peak {'per stage' if r['peak_reset'] else 'so far'})")
    for s in r["stages"]:
        print(
            f"  {s['stage']:20s} resident {s['rss'] / 1e9:6.3f} GB  peak {s['peak'] / 1e9:6.3f} GB "
            f"({s['peak'] / n:6.0f} B/particle)  {s['seconds']:6.2f} s"
        )
    print(f"  peak of the run {r['peak'] / 1e9:.3f} GB = {r['peak_per_particle'] / 1000:.3f} kB per particle")
    above = r["peak"] - r["stages"][0]["rss"]
    print(f"  above the process before the build {above / 1e9:.3f} GB = {above / n / 1000:.3f} kB per particle")


def checkout_env(tree: str) -> dict:
    """The environment of a fresh process that imports ``tree``'s dlsm_plugin; a path without one
    is refused (PYTHONPATH would fall back to the installed package, comparing it with itself)."""
    path = Path(tree).resolve()
    if not (path / "dlsm_plugin" / "__init__.py").is_file():
        raise SystemExit(f"{tree}: not a checkout (no dlsm_plugin/__init__.py there)")
    return dict(os.environ, PYTHONPATH=str(path))


def compare(trees: list[str], argv: list[str], repeat: int, mem: bool) -> dict:
    """This script's measurement (``--json``, one build) per tree in fresh processes, alternating."""
    out: dict = {t: [] for t in trees}
    script = str(Path(__file__).resolve())
    for _ in range(repeat):
        for t in trees:
            env = checkout_env(t)
            cmd = [sys.executable, script, *argv, "--repeat", "1", "--json"] + (["--memory"] if mem else [])
            p = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
            out[t].append(json.loads(p.stdout.strip().splitlines()[-1]) | {"load": os.getloadavg()[0]})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--d", type=float, default=2e-3, help="particle spacing [m] (1e-3: 2.05e6 particles)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--shear", default="hybrid")
    ap.add_argument("--memory", action="store_true", help="peak memory per stage of the dlsm run path")
    ap.add_argument("--steps", type=int, default=20, help="--memory: steps run after the build")
    ap.add_argument("--path", default="auto", help="--memory: [solver] path of the run (auto, csr, stencil)")
    ap.add_argument("--rotation", type=float, default=0.0, help="lattice rotation about z [deg]")
    ap.add_argument("--joints", type=int, default=0, help="parallel joints across the box")
    ap.add_argument("--shares", default="area", choices=["area", "balanced"], help="[solver] joint_shares")
    ap.add_argument("--compare", nargs="+", metavar="TREE", help="checkouts to measure alternately")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.compare:
        own = ["--d", str(args.d), "--shear", args.shear, "--steps", str(args.steps), "--path", args.path]
        own += ["--rotation", str(args.rotation), "--joints", str(args.joints), "--shares", args.shares]
        res = compare(args.compare, own, args.repeat, args.memory)
        for t, runs in res.items():
            print(f"{t} (loads {', '.join(f'{r["load"]:.1f}' for r in runs)}):")
            if args.memory:
                for r in runs:
                    print_memory(r)
            else:
                n = runs[0]["particles"]
                med = {s: float(np.median([r["seconds"].get(s, 0.0) for r in runs])) for s in STAGES + DT_STAGES}
                cpu_med = float(np.median([r["cpu_seconds"] for r in runs]))
                print_speed({**runs[-1], "seconds": med, "cpu_seconds": cpu_med}, f"  medians of {len(runs)}: ")
                total = [sum(r["seconds"].get(s, 0.0) for s in STAGES + ("dt (bound)",)) for r in runs]
                cpu = [r["cpu_seconds"] for r in runs]
                print(f"  totals: {', '.join(f'{1e6 * x / n:.2f}' for x in total)} us/particle")
                print(
                    f"  cpu: {', '.join(f'{1e6 * x / n:.2f}' for x in cpu)} us/particle (median {1e6 * np.median(cpu) / n:.2f})"
                )
        if args.json:
            print(json.dumps(res))
        return 0
    box = {"rotation": args.rotation, "joints": args.joints, "shares": args.shares}
    if args.memory:
        r = memory(args.d, args.steps, args.shear, args.path, **box)
    else:
        r = speed(args.d, args.repeat, args.shear, **box)
    if args.json:
        print(json.dumps(r))
    elif args.memory:
        print_memory(r, f"load {os.getloadavg()[0]:.2f}: ")
    else:
        print_speed(r, f"d = {args.d:g} m, shear = {args.shear}, load {os.getloadavg()[0]:.2f}: ")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
