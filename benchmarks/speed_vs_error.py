"""Speed against error: wall time against error for DLSM, the dolfinx FEM and coupled DLSM-FEM,
lr = 1/10 ... 1/420 (the intact DLSM row on to 1/2520, where it reaches 0.1 %).

Two error measures, both against exact answers:
  intact  relative L2 of the transmitted 20 kHz half-sine after 1.25 wavelengths of travel
          against the exact delayed pulse (DLSM, FEM P1/P2 tets, Q1/Q2 hexes, coupled); also
          for a smooth Ricker wavelet (peak 10 kHz; DLSM and FEM Q1), whose error shows the
          schemes' order where the half-sine's kinks cap it (INTACT_PULSES);
  T1      |T1| across one joint (kn = 400 GPa/m) against VWS (DLSM, coupled); one reference for
          both, the VWS answer sampled at 1e-8 s (2500 samples per pulse).
Every model is the cheapest exact one for a plane wave: a DLSM column one lattice period wide
(periodic sides), a FEM column one element wide with roller sides.

Coupled rows (Q1 hexes at h = d, roller column one element wide, so 2 x 2 particles per lattice
plane in the DLSM band where the all-DLSM column has one; interface particles are not counted as
unknowns, they follow the FE nodes):
  coupled |T1|    coupling.studies.jointed_run, coupling="core": DLSM only within 10 d of the
                  joint, FEM above and below (the paper's layout, cases.jointed_layout);
  coupled intact  FEM | DLSM band of 20 d halfway between source and probe | FEM.
They start at lr = 1/20: at lr = 1/10 the column is only 12-16 d long and the 20 d DLSM band
would leave no FEM (at 1/20 the |T1| column is 24 d, 4 d of it FEM). None is expensive (build
and run at lr = 1/420 take under 1 s), so no finer lr is left out.

    .venv/bin/python benchmarks/speed_vs_error.py --out docs/img [--quick] [--no-fem] [--no-coupled]

writes speed_vs_error.json and pareto.png, and prints the cheapest lr for 1 % and 0.1 % error.
Each wall time is the median of 3 runs where a run takes under 2 s (one run otherwise).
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

from dlsm_plugin.analytic import vws  # noqa: E402
from dlsm_plugin.material import PAPER_ROCK  # noqa: E402
from dlsm_plugin.sources.pulses import HalfSine, Ricker  # noqa: E402
from dlsm_plugin.scene.parse import parse_scene  # noqa: E402
from dlsm_plugin.solver.simulation import Simulation  # noqa: E402
from dlsm_plugin.validation import cases  # noqa: E402

F = 20e3
CP = PAPER_ROCK.Cp
LAM = CP / F
TRAVEL = 1.25 * LAM
KN = 400e9  # Pa/m, the |T1| joint
BAND_D = 10  # coupled rows: DLSM within BAND_D d of the joint (or of the band's middle)


#: intact-case pulses: scene keys, the pulse, its length. The paper's half-sine has kinks at both
#: ends (spectrum ~ omega^-2 up to the grid's cut-off), so its L2 error converges only as
#: lr^0.5-1 for every method; the smooth Ricker (peak F/2, a similar band) shows the schemes'
#: own second order.
INTACT_PULSES = {
    "half-sine": ({"pulse": "half-sine", "frequency": F}, HalfSine(F), 0.5 / F),
    "ricker": ({"pulse": "ricker", "frequency": F / 2}, Ricker(F / 2), 6.0 / F),
}


def intact_layout(h, pulse="half-sine"):
    """Column length, probe height and duration of the intact case on a grid of spacing h."""
    n = round((TRAVEL + 0.3 * LAM) / h)
    L = n * h
    y_probe = L - round(TRAVEL / h) * h
    return L, y_probe, (L - y_probe) / CP + INTACT_PULSES[pulse][2] + 0.1 / F


def intact_error(t, v, L, y_probe, pulse="half-sine"):
    """Relative L2 of v(t) against the exact pulse delayed by (L - y_probe) / Cp."""
    exact = INTACT_PULSES[pulse][1](t - (L - y_probe) / CP)
    return float(np.linalg.norm(v - exact) / np.linalg.norm(exact))


def vws_t1(distance):
    """|T1| of VWS for the 400 GPa/m joint, ``distance`` below the source, sampled at 1e-8 s."""
    return vws.transmitted_transient(HalfSine(F), 1e-8, KN, [distance]).T


def dlsm_intact(lr, pulse="half-sine"):
    d = lr * LAM
    L, y_probe, dur = intact_layout(d, pulse)
    s = cases.column_scene(L, d, dict(INTACT_PULSES[pulse][0]), dur, {"p": y_probe})
    t0 = time.perf_counter()
    sim = Simulation(parse_scene(s))
    r = sim.run(progress=False)
    wall = time.perf_counter() - t0
    v = -r.probes["p"]["velocity"][:, 1]
    return {
        "error": intact_error(r.time, v, L, y_probe, pulse),
        "wall_s": wall,
        "unknowns": 3 * r.summary["n_particles"],
        "steps": r.summary["n_steps"],
    }


def fem_intact(lr, cell, degree, pulse="half-sine"):
    import dolfinx_solver  # noqa: F401

    from coupling.fem import FEMRegion, PlaneWaveSource, box_mesh
    from dlsm_plugin.solver.integrator import CentralDifference
    from dlsm_plugin.solver.simulation import StepLoop

    h = lr * LAM * degree  # element size: nodes lr * lambda apart
    L, y_probe, dur = intact_layout(h, pulse)
    t0 = time.perf_counter()
    fm = box_mesh(((0, 0, 0), (h, L, h)), (h, h, h), cell=cell)
    region = FEMRegion(
        fm,
        PAPER_ROCK,
        degree=degree,
        boundaries={"xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller", "ymin": "viscous"},
        sources=[PlaneWaveSource("ymax", INTACT_PULSES[pulse][1], "P")],
    )
    P = region.plane_probe_operator("y", y_probe)[1]
    dt = 0.9 * region.stable_dt()
    steps = int(np.ceil(dur / dt))
    integ = CentralDifference(region, dt)
    v = np.empty(steps)
    v_prev = np.zeros(region.n_dof)
    with StepLoop(integ, steps, progress=False) as loop:
        for k in loop:
            v_prev[:] = integ.v
            integ.advance()
            v[k] = -(P @ (0.5 * (integ.v + v_prev)))[0]
    wall = time.perf_counter() - t0
    t = dt * np.arange(steps)  # v[n] = (v[n-1/2] + v[n+1/2]) / 2 at t[n] = n dt
    return {
        "error": intact_error(t, v, L, y_probe, pulse),
        "wall_s": wall,
        "unknowns": int(region.n_dof),
        "steps": steps,
    }


def dlsm_t1(lr):
    s, info = cases.jointed_scene(KN, lr=lr)
    t0 = time.perf_counter()
    r = Simulation(parse_scene(s)).run(progress=False)
    wall = time.perf_counter() - t0
    lay = info["layout"]
    vi = -r.probes["incident"]["velocity"][:, 1]
    vt = -r.probes["transmitted"]["velocity"][:, 1]
    t_split = (lay.length - lay.incident_probe) / CP + 0.5 / F + 0.02 / CP
    T = vt.max() / vi[r.time < t_split].max()
    T_ref = vws_t1(lay.length - lay.joints[0])
    return {
        "error": float(abs(T / T_ref - 1)),
        "T": float(T),
        "T_vws": float(T_ref),
        "wall_s": wall,
        "unknowns": 3 * r.summary["n_particles"],
        "steps": r.summary["n_steps"],
    }


def _coupled_size(summary):
    # unknowns: particle and FE dofs less the interface particles' (slaved to the FE nodes)
    return {
        "unknowns": summary["n_dof"] - 3 * summary["n_interface_particles"],
        "steps": summary["n_steps"],
        "n_particles": summary["n_particles"],
        "n_fem_nodes": summary["n_fem_nodes"],
    }


def coupled_t1(lr):
    """|T1| of the coupled jointed column (coupling.studies.jointed_run), DLSM within BAND_D d of the joint."""
    from coupling.studies import jointed_run

    r = jointed_run(KN, lr=lr, coupling="core", margin_d=BAND_D)
    # jointed_run's own T_vws is sampled at the run's step (0.4 % high at lr = 1/20); use the
    # DLSM row's reference so that both rows are measured against the same answer
    T_ref = vws_t1(r.layout.length - r.layout.joints[0])
    # total_wall_s: time.perf_counter() around building and running, as in the rows above
    return {
        "error": float(abs(r.T / T_ref - 1)),
        "T": r.T,
        "T_vws": float(T_ref),
        "wall_s": r.summary["total_wall_s"],
        **_coupled_size(r.summary),
    }


def coupled_intact(lr):
    """The intact case through FEM | DLSM band 2 BAND_D d long, halfway between source and probe | FEM."""
    from coupling.studies import column, fem_layers

    d = lr * LAM
    L, y_probe, dur = intact_layout(d)
    mid = round(0.5 * (L + y_probe) / d)
    s = column(L, d, d, F, dur, {"p": y_probe})
    s["fem"] = fem_layers(d, L, d, [((mid - BAND_D) * d, (mid + BAND_D) * d)])
    t0 = time.perf_counter()
    r = Simulation(parse_scene(s)).run(progress=False)
    wall = time.perf_counter() - t0
    v = -r.probes["p"]["velocity"][:, 1]
    return {"error": intact_error(r.time, v, L, y_probe), "wall_s": wall, **_coupled_size(r.summary)}


def cheapest(rows, target):
    ok = [r for r in rows if r["error"] <= target]
    return min(ok, key=lambda r: r["wall_s"]) if ok else None


#: FEM rows: name, cell, degree. HRZ-lumped Q2 bricks are the order-2 spectral element (GLL);
#: HRZ-lumped P2 tets are positive but less accurate per dof than P1 (coupling/fem/region.py).
FEM_ROWS = (
    ("FEM P1 tet", "tetrahedron", 1),
    ("FEM Q1 hex", "hexahedron", 1),
    ("FEM P2 tet", "tetrahedron", 2),
    ("FEM Q2 hex", "hexahedron", 2),
)


def median_wall(run, *args, budget_s: float = 2.0, repeats: int = 3) -> dict:
    """run(*args) once, and again up to ``repeats`` times in all while it takes under ``budget_s``;
    the row of the median wall time (errors are identical: the runs are deterministic)."""
    rows = [run(*args)]
    while len(rows) < repeats and rows[-1]["wall_s"] < budget_s:
        rows.append(run(*args))
    rows.sort(key=lambda r: r["wall_s"])
    return {**rows[len(rows) // 2], "repeats": len(rows)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="docs/img")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-fem", action="store_true", help="skip the FEM-only rows")
    ap.add_argument("--no-coupled", action="store_true", help="skip the coupled DLSM-FEM rows")
    ap.add_argument("--replot", action="store_true", help="only redraw OUT/pareto.png from OUT/speed_vs_error.json")
    args = ap.parse_args(argv)
    if args.replot:
        plot(json.loads((Path(args.out) / "speed_vs_error.json").read_text())["methods"], Path(args.out) / "pareto.png")
        return 0
    lrs = [1 / 10, 1 / 20, 1 / 40, 1 / 60, 1 / 100, 1 / 200, 1 / 420]
    fem_lrs = lrs
    # the intact L2 of a half-sine (kinks at both ends: a spectrum ~ omega^-2 reaching the
    # lattice's cut-off) converges only as lr^0.5 at fine lr, so 0.1 % needs lr beyond 1/420
    intact_beyond = [1 / 840, 1 / 1680, 1 / 2520]
    if args.quick:
        lrs, fem_lrs, intact_beyond = [1 / 10, 1 / 20, 1 / 40], [1 / 10, 1 / 20], []
    coupled_lrs = [lr for lr in lrs if lr <= 1 / 20]  # at 1/10 the DLSM band fills the column
    methods = {"DLSM intact": [], "DLSM |T1|": []}
    dlsm_intact(1 / 10), dlsm_t1(1 / 10)  # warm up: load the compiled kernels first
    if not args.no_fem:
        fem_intact(1 / 10, "tetrahedron", 1)  # and dolfinx's compiled forms
    if not args.no_coupled:
        coupled_t1(1 / 20), coupled_intact(1 / 20)  # and the coupled path's (hex forms, interface)
    for lr in lrs + intact_beyond:
        methods["DLSM intact"].append({"lr": lr, **median_wall(dlsm_intact, lr)})
        print(f"lr=1/{round(1 / lr)}: DLSM intact {methods['DLSM intact'][-1]}", file=sys.stderr)
    methods["DLSM intact, Ricker"] = [{"lr": lr, **median_wall(dlsm_intact, lr, "ricker")} for lr in lrs]
    for lr in lrs:
        methods["DLSM |T1|"].append({"lr": lr, **median_wall(dlsm_t1, lr)})
        print(f"lr=1/{round(1 / lr)}: DLSM |T1| {methods['DLSM |T1|'][-1]}", file=sys.stderr)
    if not args.no_fem:
        for name, cell, deg in FEM_ROWS:
            methods[name] = [{"lr": lr, **median_wall(fem_intact, lr, cell, deg)} for lr in fem_lrs]
            print(f"{name}: {methods[name]}", file=sys.stderr)
        methods["FEM Q1 hex, Ricker"] = [
            {"lr": lr, **median_wall(fem_intact, lr, "hexahedron", 1, "ricker")} for lr in fem_lrs
        ]
    if not args.no_coupled:
        for name, run in (("coupled |T1|", coupled_t1), ("coupled intact", coupled_intact)):
            methods[name] = [{"lr": lr, **median_wall(run, lr)} for lr in coupled_lrs]
            print(f"{name}: {methods[name]}", file=sys.stderr)
    summary = {}
    for name, rows in methods.items():
        summary[name] = {}
        for target in (1e-2, 1e-3):
            c = cheapest(rows, target)
            summary[name][f"{100 * target:g} %"] = (
                None if c is None else {"lr": f"1/{round(1 / c['lr'])}", "wall_s": c["wall_s"], "error": c["error"]}
            )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "speed_vs_error.json").write_text(
        json.dumps(
            {"methods": methods, "cheapest": summary, "machine": os.uname().nodename, "cpus": os.cpu_count()}, indent=2
        )
    )
    plot(methods, out / "pareto.png")
    print(json.dumps(summary, indent=2))
    return 0


def plot(methods: dict, path) -> None:
    """The Pareto plot: error against wall time, one line per method, lr labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.6, 4.8))
    for name, rows in methods.items():
        style = "o-" if name.startswith("DLSM") else "^-." if name.startswith("coupled") else "s--"
        ax.loglog([r["wall_s"] for r in rows], [max(r["error"], 1e-7) for r in rows], style, label=name)
        for r in rows:
            ax.annotate(f"1/{round(1 / r['lr'])}", (r["wall_s"], max(r["error"], 1e-7)), fontsize=6, alpha=0.7)
    ax.axhline(1e-2, color="grey", lw=0.8, ls=":")
    ax.axhline(1e-3, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("wall time (s), 2-core machine")
    ax.set_ylabel("relative error")
    ax.set_title("Speed against error (labels: lr = d/lambda or h/lambda)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.savefig(path, dpi=110, bbox_inches="tight")


if __name__ == "__main__":
    sys.exit(main())
