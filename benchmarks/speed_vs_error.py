"""Speed against error: wall time against error for DLSM and the dolfinx FEM, lr = 1/10 ... 1/420.

Two error measures, both against exact answers:
  intact  relative L2 of the transmitted 20 kHz half-sine after 1.25 wavelengths of travel
          against the exact delayed pulse (DLSM and FEM P1/P2 tets, Q1 hexes);
  T1      |T1| across one joint (kn = 400 GPa/m) against VWS (DLSM).
Every model is the cheapest exact one for a plane wave: a DLSM column one lattice period wide
(periodic sides), a FEM column one element wide with roller sides.

    .venv/bin/python benchmarks/speed_vs_error.py --out docs/img [--quick]

writes speed_vs_error.json and pareto.png, and prints the cheapest lr for 1 % and 0.1 % error.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

import numpy as np  # noqa: E402

from dlsm_plugin import vws  # noqa: E402
from dlsm_plugin.material import PAPER_ROCK  # noqa: E402
from dlsm_plugin.pulses import HalfSine  # noqa: E402
from dlsm_plugin.scene import parse_scene  # noqa: E402
from dlsm_plugin.simulation import Simulation  # noqa: E402
from dlsm_plugin.validation import cases  # noqa: E402

F = 20e3
CP = PAPER_ROCK.Cp
LAM = CP / F
TRAVEL = 1.25 * LAM


def dlsm_intact(lr):
    d = lr * LAM
    n = round((TRAVEL + 0.3 * LAM) / d)
    L = n * d
    y_probe = L - round(TRAVEL / d) * d
    s = cases.column_scene(L, d, {"pulse": "half-sine", "frequency": F}, (L - y_probe) / CP + 0.6 / F, {"p": y_probe})
    t0 = time.perf_counter()
    sim = Simulation(parse_scene(s))
    r = sim.run(progress=False)
    wall = time.perf_counter() - t0
    v = -r.probes["p"]["velocity"][:, 1]
    exact = HalfSine(F)(r.time - (L - y_probe) / CP)
    return {"error": float(np.linalg.norm(v - exact) / np.linalg.norm(exact)), "wall_s": wall,
            "unknowns": 3 * r.summary["n_particles"], "steps": r.summary["n_steps"]}


def fem_intact(lr, cell, degree):
    import dolfinx_solver  # noqa: F401

    from coupling.fem import FEMRegion, PlaneWaveSource, box_mesh
    from dlsm_plugin.integrator import CentralDifference

    h = lr * LAM * degree            # element size: nodes lr * lambda apart
    n = round((TRAVEL + 0.3 * LAM) / h)
    L = n * h
    y_probe = L - round(TRAVEL / h) * h
    t0 = time.perf_counter()
    fm = box_mesh(((0, 0, 0), (h, L, h)), (h, h, h), cell=cell)
    region = FEMRegion(fm, PAPER_ROCK, degree=degree,
                       boundaries={"xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller", "ymin": "viscous"},
                       sources=[PlaneWaveSource("ymax", HalfSine(F), "P")])
    P = region.plane_probe_operator("y", y_probe)[1]
    dt = 0.9 * region.stable_dt()
    steps = int(np.ceil(((L - y_probe) / CP + 0.6 / F) / dt))
    integ = CentralDifference(region, dt)
    v = np.empty(steps)
    v_prev = np.zeros(region.n_dof)
    for k in range(steps):
        integ.step()
        v[k] = -(P @ (0.5 * (integ.v + v_prev)))[0]
        v_prev[:] = integ.v
    wall = time.perf_counter() - t0
    t = dt * np.arange(steps)       # v[n] = (v[n-1/2] + v[n+1/2]) / 2 at t[n] = n dt
    exact = HalfSine(F)(t - (L - y_probe) / CP)
    return {"error": float(np.linalg.norm(v - exact) / np.linalg.norm(exact)), "wall_s": wall,
            "unknowns": int(region.n_dof), "steps": steps}


def dlsm_t1(lr):
    s, info = cases.jointed_scene(400e9, lr=lr)
    t0 = time.perf_counter()
    r = Simulation(parse_scene(s)).run(progress=False)
    wall = time.perf_counter() - t0
    lay = info["layout"]
    vi = -r.probes["incident"]["velocity"][:, 1]
    vt = -r.probes["transmitted"]["velocity"][:, 1]
    t_split = (lay.length - lay.incident_probe) / CP + 0.5 / F + 0.02 / CP
    T = vt.max() / vi[r.time < t_split].max()
    T_ref = vws.transmitted_transient(HalfSine(F), 1e-8, 400e9, [lay.length - lay.joints[0]]).T
    return {"error": float(abs(T / T_ref - 1)), "T": float(T), "T_vws": float(T_ref), "wall_s": wall,
            "unknowns": 3 * r.summary["n_particles"], "steps": r.summary["n_steps"]}


def cheapest(rows, target):
    ok = [r for r in rows if r["error"] <= target]
    return min(ok, key=lambda r: r["wall_s"]) if ok else None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="docs/img")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-fem", action="store_true")
    args = ap.parse_args(argv)
    lrs = [1 / 10, 1 / 20, 1 / 40, 1 / 60, 1 / 100, 1 / 200, 1 / 420]
    fem_lrs = [1 / 10, 1 / 20, 1 / 40, 1 / 60, 1 / 100, 1 / 200]
    if args.quick:
        lrs, fem_lrs = [1 / 10, 1 / 20, 1 / 40], [1 / 10, 1 / 20]
    methods = {"DLSM intact": [], "DLSM |T1|": []}
    dlsm_intact(1 / 10), dlsm_t1(1 / 10)          # warm up: load the compiled kernels first
    if not args.no_fem:
        fem_intact(1 / 10, "tetrahedron", 1)      # and dolfinx's compiled forms
    for lr in lrs:
        methods["DLSM intact"].append({"lr": lr, **dlsm_intact(lr)})
        methods["DLSM |T1|"].append({"lr": lr, **dlsm_t1(lr)})
        print(f"lr=1/{round(1 / lr)}: DLSM intact {methods['DLSM intact'][-1]}", file=sys.stderr)
    if not args.no_fem:
        for name, cell, deg in (("FEM P1 tet", "tetrahedron", 1), ("FEM Q1 hex", "hexahedron", 1), ("FEM P2 tet", "tetrahedron", 2)):
            methods[name] = [{"lr": lr, **fem_intact(lr, cell, deg)} for lr in fem_lrs]
            print(f"{name}: {methods[name]}", file=sys.stderr)
    summary = {}
    for name, rows in methods.items():
        summary[name] = {}
        for target in (1e-2, 1e-3):
            c = cheapest(rows, target)
            summary[name][f"{100 * target:g} %"] = None if c is None else {"lr": f"1/{round(1 / c['lr'])}", "wall_s": c["wall_s"], "error": c["error"]}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "speed_vs_error.json").write_text(json.dumps({"methods": methods, "cheapest": summary,
                                                          "machine": os.uname().nodename, "cpus": os.cpu_count()}, indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    for name, rows in methods.items():
        ax.loglog([r["wall_s"] for r in rows], [max(r["error"], 1e-7) for r in rows], "o-" if "DLSM" in name else "s--", label=name)
        for r in rows:
            ax.annotate(f"1/{round(1 / r['lr'])}", (r["wall_s"], max(r["error"], 1e-7)), fontsize=6, alpha=0.7)
    ax.axhline(1e-2, color="grey", lw=0.8, ls=":")
    ax.axhline(1e-3, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("wall time (s), 2-core machine")
    ax.set_ylabel("relative error")
    ax.set_title("Speed against error (labels: lr = d/lambda or h/lambda)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(out / "pareto.png", dpi=110, bbox_inches="tight")
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
