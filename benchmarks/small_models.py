"""Small models: the fused path (many steps per compiled call) against the per-step loop (docs/performance.md).

    .venv/bin/python benchmarks/small_models.py [--repeats 5] [--sizes 1000 10000] [--compile]
        [--profile] [--runs 5] [--baseline PATH]

Models: examples/joint_set.toml (1090 particles, periodic sides, 8 joints) and intact columns of
about N particles (3 x 3 or 5 x 5 in cross-section, roller sides, viscous base, a half-sine source,
two plane probes). One Simulation per model runs ``stop_after_steps`` spans alternately with
``stepping = "python"`` and ``"fused"`` (the state moves on; a step costs the same); each figure is
the median over the repeats of one span's wall time per step, run() overhead included.
``--compile`` also times the first run of each path in a fresh process with an empty Numba cache
(compiling everything) and with the cache filled. The machine's load average is printed before and after.

``--profile`` splits a fused step of examples/joint_set.toml into its parts (the plan's gather and
passes A, B, C, the fallback rows, joint pairs, the update; each kernel timed alone on the model's
arrays: the minimum and the median of many calls; the rest of a step by difference of the minima).
``--runs N`` runs ``dlsm run examples/joint_set.toml`` N times in fresh processes and prints
summary.json's ``particle_steps_per_s`` (median); with ``--baseline PATH`` (another checkout, e.g.
``git archive main | tar -x -C /tmp/base``) the two alternate, run by run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
ROCK = {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987}


def column(n: int, d: float = 1e-3) -> dict:
    """An intact column of about n particles: 3 x 3 (below 8000 particles, else 5 x 5) in cross-section."""
    w = 2 if n < 8000 else 4  # cells across: w + 1 particles
    length = (round(n / (w + 1) ** 2) - 1) * d
    return {
        "material": ROCK,
        "lattice": {"kind": "cubic", "diameter": d},
        "domain": {"box": [[0.0, 0.0, 0.0], [w * d, length, w * d]], "reduce": False},
        "source": {"face": "ymax", "pulse": "half-sine", "frequency": 3900.0 / (60 * d)},
        "boundaries": {"ymin": "viscous", "xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller"},
        "probes": [
            {"name": "near", "point": [0.0, 0.8 * length, 0.0], "average": "plane"},
            {"name": "far", "point": [0.0, 0.2 * length, 0.0], "average": "plane"},
        ],
        "time": {"duration": 1e-5},  # measure() sets it
    }


def joint_set() -> dict:
    import tomllib

    s = tomllib.loads((ROOT / "examples" / "joint_set.toml").read_text())
    return s


def measure(name: str, scene: dict, repeats: int) -> dict:
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver.simulation import Simulation

    scene["time"]["duration"] = 1e-12  # one step: learn dt, then size the run to what is measured
    probe = Simulation(parse_scene(scene))
    n = probe.model.n_particles
    steps = max(50, int(2e6 / n))
    scene["time"]["duration"] = (2 * (repeats + 1) * steps + 1) * probe.dt
    sim = Simulation(parse_scene(scene), region=probe.region)
    times: dict[str, list[float]] = {"python": [], "fused": []}
    used = {}
    for k in range(repeats + 1):  # the first round warms up (and compiles if the cache is empty)
        for mode in ("python", "fused"):
            sim.stepping = mode
            t0 = time.perf_counter()
            r = sim.run(progress=False, stop_after_steps=steps)
            wall = time.perf_counter() - t0
            used[mode] = r.summary["stepping"]
            if k:
                times[mode].append(wall / steps)
    out = {"model": name, "particles": n, "plan_rows": int(sim.region.plan.n), "steps_per_span": steps}
    for mode, ts in times.items():
        ms = 1e3 * float(np.median(ts))
        out[mode] = {"stepping": used[mode], "ms_per_step": ms, "Mparticle_steps_per_s": n / ms / 1e3}
    out["speedup"] = out["python"]["ms_per_step"] / out["fused"]["ms_per_step"]
    return out


_FIRST_RUN = """
import json, sys, time
t0 = time.perf_counter()
from dlsm_plugin.scene.parse import load_scene
from dlsm_plugin.solver.simulation import Simulation
sim = Simulation(load_scene(sys.argv[1]), stepping=sys.argv[2])
t1 = time.perf_counter()
r = sim.run(progress=False)
t2 = time.perf_counter()
print(json.dumps({"build_s": t1 - t0, "run_s": t2 - t1, "stepping": r.summary["stepping"]}))
"""


def first_runs() -> list[dict]:
    """The first run of examples/joint_set.toml per path: empty Numba cache, then filled."""
    rows = []
    scene = str(ROOT / "examples" / "joint_set.toml")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for mode in ("python", "fused"):
            for state in ("cold", "warm"):
                if state == "cold":
                    for p in Path(cache).iterdir():
                        subprocess.run(["rm", "-rf", str(p)], check=True)
                res = subprocess.run(
                    [sys.executable, "-c", _FIRST_RUN, scene, mode], env=env, capture_output=True, text=True, check=True
                )
                rows.append({"path": mode, "cache": state, **json.loads(res.stdout.strip().splitlines()[-1])})
    return rows


def profile(repeats: int = 7) -> dict:
    """us per step of each part of a fused step of examples/joint_set.toml (module docstring)."""
    from dlsm_plugin.bonds.dlsm import csr_plan as CP
    from dlsm_plugin.bonds.dlsm import kernels as K
    from dlsm_plugin.joints.kernels import pair_forces
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver.fused import FusedStepper
    from dlsm_plugin.solver.kernels import _central_difference_update
    from dlsm_plugin.solver.simulation import Simulation

    sim = Simulation(parse_scene(joint_set()))
    sim.run(progress=False, stop_after_steps=64)
    stepper = FusedStepper.of(sim)
    assert stepper is not None
    p, integ = sim.region.plan, sim.integrator
    u2, f2 = integ.u.reshape(-1, 3), np.zeros_like(integ.u).reshape(-1, 3)
    u, v = integ.u.copy(), integ.v.copy()
    z = np.int64(0)
    nr, ns = p.n_runs, p.n_fallback
    pj = stepper.pairs

    parts = {
        "force (one call, with its dispatch)": lambda: CP.internal_force_serial(u2, f2, CP.serial_force_args(p), False),
        "  gather u": lambda: K._gather_soa(u2, p.perm, p.U, z, p.n_live),
        "  pass A (runs)": lambda: K._runs_strain(p.U, p.run_start, p.run_stop, p.xp, p.xm, p.xt, p.nx, p.T, p.ra, p.E, p.F, z, nr),
        "  pass B (runs)": lambda: K._runs_shear(p.E, p.run_start, p.run_stop, p.sp, p.mb, p.sb, p.T, p.ra, p.CV, p.Q, z, nr),
        "  pass C (runs)": lambda: K._runs_force(p.Q, p.F, p.run_start, p.run_stop, p.xp, p.xm, p.xt, p.nx, p.T, p.rz, p.perm, f2, z, nr),
        "  fallback rows A+B+C": lambda: (
            K._rows_strain(p.U, p.slow_rows, p.slow_ip, p.slow_nb, p.slow_et, p.T, p.slow_ra, p.E, p.F, z, ns),
            K._rows_shear(p.E, p.slow_rows, p.slow_ip, p.slow_nb, p.slow_et, p.T, p.slow_ra, p.CV, p.Q, z, ns),
            K._rows_force(p.Q, p.F, p.slow_rows, p.slow_ip, p.slow_nb, p.slow_et, p.T, p.perm, f2, z, ns),
        ),
        "joint pairs": lambda: pair_forces(u2, *pj, f2),
        "update (owned dofs)": lambda: _central_difference_update(u, v, integ.f, integ._a, integ._b, integ.dt, z, stepper.n_update),
        "whole fused step": lambda: stepper.advance(integ.step_index, integ.step_index + 16),
    }  # fmt: skip
    out: dict = {"plan": p.describe()}
    for name, fn in parts.items():
        ts = []
        for _ in range(repeats * 20):  # short samples: the minimum is the kernel, the median the machine
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        per = 16 if name == "whole fused step" else 1
        out[name] = (1e6 * min(ts) / per, 1e6 * float(np.median(ts)) / per)
    done = sum(v[0] for k, v in out.items() if k.startswith("  ") or k in ("joint pairs", "update (owned dofs)"))
    out["rest: sources, halo, records, span"] = (out["whole fused step"][0] - done, float("nan"))
    return out


def dlsm_runs(n: int, baseline: str | None) -> dict:
    """``dlsm run examples/joint_set.toml`` n times per checkout (alternating): summary.json's rates."""
    trees = {"this": str(ROOT)} | ({"baseline": baseline} if baseline else {})
    rates: dict[str, list[float]] = {k: [] for k in trees}
    scene = str(ROOT / "examples" / "joint_set.toml")
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(n + 1):  # the first round fills each checkout's Numba cache
            for name, tree in trees.items():
                out = Path(tmp) / name
                env = dict(os.environ, PYTHONPATH=tree)
                cmd = [sys.executable, "-m", "dlsm_plugin", "run", scene, "--out", str(out), "--force"]
                subprocess.run(cmd, env=env, cwd=tree, capture_output=True, check=True)
                summary = json.loads((out / "summary.json").read_text())
                if k:
                    rates[name].append(summary["particle_steps_per_s"])
    return {name: {"median": float(np.median(r)), "all": r} for name, r in rates.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="*", default=[1000, 10000])
    ap.add_argument("--compile", action="store_true", help="also time first runs with an empty Numba cache")
    ap.add_argument("--profile", action="store_true", help="the parts of a fused step of joint_set.toml")
    ap.add_argument("--runs", type=int, default=0, help="dlsm run joint_set.toml this many times (summary.json)")
    ap.add_argument("--baseline", default=None, help="another checkout to alternate the dlsm runs with")
    args = ap.parse_args(argv)
    import numba

    print(f"cores {os.cpu_count()}, numba threads {numba.get_num_threads()}, load {os.getloadavg()}")
    if args.runs:
        for name, r in dlsm_runs(args.runs, args.baseline).items():
            rates = ", ".join(f"{x / 1e6:.2f}" for x in r["all"])
            print(f"dlsm run joint_set.toml ({name}): median {r['median'] / 1e6:.2f} M particle-steps/s ({rates})")
        print(f"load {os.getloadavg()}", flush=True)
    if args.profile:
        for name, us in profile().items():
            if name == "plan":
                print(f"{name:>36}: {us}")
            else:
                print(f"{name:>36}: {us[0]:8.2f} us (min), {us[1]:8.2f} us (median)", flush=True)
    models = [("joint_set.toml", joint_set())] + [(f"column {n}", column(n)) for n in args.sizes]
    for name, scene in models:
        r = measure(name, scene, args.repeats)
        print(
            f"{r['model']:>16} {r['particles']:>7} particles ({r['plan_rows']} rows): "
            f"python {r['python']['ms_per_step']:.3f} ms/step {r['python']['Mparticle_steps_per_s']:.2f} M/s, "
            f"fused {r['fused']['ms_per_step']:.3f} ms/step {r['fused']['Mparticle_steps_per_s']:.2f} M/s "
            f"({r['fused']['stepping']}), x{r['speedup']:.2f}",
            flush=True,
        )
    if args.compile:
        for row in first_runs():
            print(
                f"first run, {row['path']:>6} path, {row['cache']} cache: build {row['build_s']:.2f} s, "
                f"run {row['run_s']:.2f} s ({row['stepping']})",
                flush=True,
            )
    print(f"load {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
