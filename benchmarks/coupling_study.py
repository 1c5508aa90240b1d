"""Figures of the coupled FEM-DLSM model (docs/theory-coupling.md, docs/performance-coupling.md).

    NUMBA_THREADING_LAYER=omp .venv/bin/python benchmarks/coupling_study.py [--quick] [--only NAME ...] [--json FILE]

Studies (each prints its figures):
  fem_column   FEM-only scene (dlsm run path) against the exact delayed pulse
  reflection   spurious reflection at FEM | DLSM | FEM interfaces, h = d, 2d, 4d (Q1 and P1)
  patch3d      DLSM against FEM on a 3D block with a square patch source (several distances, angles)
  vws          |T1| and |TN| of jointed coupled columns against VWS
  energy       discrete-energy drift of a closed coupled system over 10^4 steps
  fig10        the paper's Fig 10 case coupled vs all-DLSM: wall time and waveform difference

Numba runs on one thread here (the machine is shared: its two cores are busy with other work,
and for these model sizes a second thread costs more than it gives); wall times are the minimum of
``--repeat`` runs of the time loop.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from coupling import studies  # noqa: E402
from dlsm_plugin.material import PAPER_ROCK  # noqa: E402
from dlsm_plugin.validation import cases  # noqa: E402

CP = PAPER_ROCK.Cp


def fem_column(args) -> dict:
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver.simulation import Simulation

    f = 20e3
    lam = CP / f
    rows = []
    for per in (40, 80):
        h = lam / per
        probes = {"p1": 1.5 * lam, "p2": lam, "p3": 0.2 * lam}
        s = studies.column(2 * lam, h, 2 * h, f, 1.2 * 2 * lam / CP + 0.5 / f, probes)
        s["fem"] = {"h": h, "regions": [{"box": s["domain"]["box"]}]}
        r = Simulation(parse_scene(s)).run(progress=False)
        pk, l2 = [], []
        for name, y in probes.items():
            v = -r.probes[name]["velocity"][:, 1]
            tau = r.time - (2 * lam - y) / CP
            ex = np.where((tau >= 0) & (tau <= 0.5 / f), np.sin(2 * np.pi * f * tau), 0.0)
            pk.append(abs(np.abs(v).max() - 1.0))
            l2.append(float(np.linalg.norm(v - ex) / np.linalg.norm(ex)))
        rows.append({"h": f"lambda/{per}", "peak_error_max": max(pk), "l2_max": max(l2)})
        print(
            f"  FEM-only scene, Q1 h = lambda/{per}: peak error max {100 * max(pk):.3f} %, L2 max {100 * max(l2):.2f} %"
        )
    return {"rows": rows}


def reflection(args) -> dict:
    rows = []
    cells = (("hexahedron", 1),) if args.quick else (("hexahedron", 1), ("tetrahedron", 1))
    pulses = (20.0,) if args.quick else (20.0, 40.0, 80.0)
    for cell, deg in cells:
        for pulse_d in pulses:
            for h in (1, 2, 4):
                r = studies.interface_reflection(h, pulse_d, cell=cell, degree=deg)
                rows.append(
                    {
                        "cell": cell,
                        "degree": deg,
                        "h_over_d": h,
                        "pulse_d": pulse_d,
                        "R_fem_to_dlsm": r.R_fem_to_dlsm,
                        "R_dlsm_to_fem": r.R_dlsm_to_fem,
                    }
                )
                print(
                    f"  {cell} P{deg} h = {h} d, half-sine {pulse_d:.0f} d: FEM->DLSM {100 * r.R_fem_to_dlsm:.3f} %,"
                    f" DLSM->FEM {100 * r.R_dlsm_to_fem:.3f} %",
                    flush=True,
                )
    return {"rows": rows}


def patch3d(args) -> dict:
    """DLSM against FEM (Q1 at h = d/2 as the reference, and Q1 at h = d) on the patch-source block."""
    base = (
        dict(n=24, depth=24, patch=12, radii=(8, 16)) if args.quick else dict(n=36, depth=36, patch=16, radii=(10, 20))
    )
    pulses = (32.0,) if args.quick else (40.0, 60.0)
    out = {"setup": base, "rows": [], "wall": {}}
    for pulse_d in pulses:
        ref = studies.patch_comparison(1e-3, fem_h_over_d=0.5, pulse_d=pulse_d, **base)
        coarse = (
            studies.patch_comparison(1e-3, fem_h_over_d=1.0, pulse_d=pulse_d, **base) if pulse_d == pulses[0] else None
        )
        print(
            f"  block {base['n']} x {base['depth']} x {base['n']} d (quarter), patch {base['patch']} d, half-sine "
            f"{pulse_d:.0f} d; {ref.sizes['n_particles']} particles, FEM d/2 {ref.sizes['n_fem_nodes']} nodes"
        )
        for i, k in enumerate(ref.names):
            row = {
                "pulse_d": pulse_d,
                "probe": k,
                "point": ref.points[k],
                "dlsm_vs_fem_d2": ref.l2[k],
                "peak": ref.peak[k],
            }
            text = f"  {k:10s} DLSM vs FEM(h=d/2) {100 * ref.l2[k]:.2f} %"
            if coarse is not None:
                v_ref = np.stack([np.interp(coarse.time, ref.time, ref.v_fem[:, i, c]) for c in range(3)], axis=1)
                row["dlsm_vs_fem_d"] = coarse.l2[k]
                row["fem_d_vs_fem_d2"] = float(np.linalg.norm(coarse.v_fem[:, i] - v_ref) / np.linalg.norm(v_ref))
                text += (
                    f"   DLSM vs FEM(h=d) {100 * row['dlsm_vs_fem_d']:.2f} %"
                    f"   FEM(h=d) vs FEM(h=d/2) {100 * row['fem_d_vs_fem_d2']:.2f} %"
                )
            out["rows"].append(row)
            print(text + f"   peak |v| {ref.peak[k]:.3f}", flush=True)
        out["wall"][f"pulse{pulse_d:.0f}"] = {"fem_d2": ref.wall, "fem_d": coarse.wall if coarse else None}
    return out


def vws_study(args) -> dict:
    lr = 1 / 100 if args.quick else cases.LR_PAPER
    rows = []
    lam = CP / cases.F_PAPER
    for n, xi, kn in (
        (1, 0.0, cases.stiffness_for_Kn(0.5)),
        (1, 0.0, 2000e9),
        (4, 0.2, 1000e9),
        (8, 0.2, 1000e9),
        (8, 0.2, 2000e9),
    ):
        for coupling in ("core", None):
            r = studies.jointed_run(kn, n, xi * lam, lr, coupling=coupling)
            rows.append(
                {
                    "N": n,
                    "xi": xi,
                    "kn": kn,
                    "coupling": coupling or "all-DLSM",
                    "lr": lr,
                    "T": r.T,
                    "T_vws": r.T_vws,
                    "T_error": r.T_error,
                    "waveform_l2_vs_vws": r.waveform_l2,
                }
            )
            print(
                f"  N = {n} xi = {xi} kn = {kn:.3g} Pa/m lr = 1/{round(1 / lr)} {coupling or 'all-DLSM':8s}: "
                f"|T| {r.T:.5f} VWS {r.T_vws:.5f} error {100 * r.T_error:+.3f} %, waveform L2 {100 * r.waveform_l2:.3f} %",
                flush=True,
            )
    return {"rows": rows}


def energy(args) -> dict:
    from dlsm_plugin.scene.parse import parse_scene

    from coupling.model import build_coupled

    rows = []
    for cell, h in (("hexahedron", 1), ("hexahedron", 2), ("tetrahedron", 2)):
        m = build_coupled(parse_scene(studies.free_block(width=8, length=12, fem_y=6, h=h, cell=cell)))
        H = studies.energy_history(m, [4e-3, 6e-3, 4e-3], 3e-3)
        drift = float(np.abs(H / H[0] - 1).max())
        rows.append({"cell": cell, "h_over_d": h, "steps": H.size, "max_relative_drift": drift})
        print(f"  {cell} h = {h} d: max |H/H0 - 1| over 10^4 steps = {drift:.2e}")
    return {"rows": rows}


def fig10(args) -> dict:
    """Paper Fig 10: 8 joints, xi = 0.2, kn = 2000 GPa/m, 20 kHz half-sine, d = 0.5 mm.

    Each coupled variant is compared with the all-DLSM run of the same column (the column length
    is rounded up to whole elements along y, so every hy has its own all-DLSM reference). The
    runs are interleaved ``--repeat`` times (reference, variants, reference, ...) and the fastest
    loop of each is kept, so a change of the machine's load hits all of them alike.
    """
    lr = cases.LR_PAPER
    spacing = 0.2 * CP / cases.F_PAPER
    variants = [
        ("core h=d", dict(coupling="core")),
        ("core hy=4d", dict(coupling="core", hy_over_d=4)),
        ("joints +-4d hy=2d", dict(coupling="joints", margin_d=4, hy_over_d=2)),
        ("joints +-6d hy=3d", dict(coupling="joints", margin_d=6, hy_over_d=3)),
        ("joints +-4d hy=4d", dict(coupling="joints", margin_d=4, hy_over_d=4)),
    ]
    if args.quick:
        variants = [variants[0], variants[2]]
    cases_ = {
        f"all-DLSM hy={hy}d": dict(coupling=None, hy_over_d=hy)
        for hy in sorted({kw.get("hy_over_d", 1) for _, kw in variants})
    }
    cases_.update(dict(variants))
    best, cpu = {}, {}
    for _ in range(args.repeat):
        for name, kw in cases_.items():
            r = studies.jointed_run(2000e9, 8, spacing, lr, tail_pulses=4.0, **kw)
            if name not in best or r.summary["wall_time_s"] < best[name].summary["wall_time_s"]:
                best[name] = r
            cpu[name] = min(cpu.get(name, np.inf), r.summary["loop_cpu_s"])
    rows = []
    for name, kw in cases_.items():
        r, s = best[name], best[name].summary
        ref = best[f"all-DLSM hy={kw.get('hy_over_d', 1)}d"]
        row = {
            "variant": name,
            "T": r.T,
            "T_vws": r.T_vws,
            "T_error": r.T_error,
            "l2_vs_all_dlsm": r.l2_against(ref),
            "peak_vs_all_dlsm": float(r.v_transmitted.max() / ref.v_transmitted.max() - 1),
            "loop_s": s["wall_time_s"],
            "total_s": s["total_wall_s"],
            "loop_cpu_s": cpu[name],
            "speedup_loop": ref.summary["wall_time_s"] / s["wall_time_s"],
            "speedup_loop_cpu": cpu[f"all-DLSM hy={kw.get('hy_over_d', 1)}d"] / cpu[name],
            "speedup_total": ref.summary["total_wall_s"] / s["total_wall_s"],
            "n_particles": s["n_particles"],
            "n_fem_nodes": s.get("n_fem_nodes", 0),
            "n_steps": s["n_steps"],
            "time_particles_s": s.get("time_particles_s"),
            "time_fem_s": s.get("time_fem_s"),
        }
        rows.append(row)
        split = (
            f", in particles {row['time_particles_s']:.2f} s, in FEM {row['time_fem_s']:.2f} s"
            if row["time_fem_s"] is not None
            else ""
        )
        print(
            f"  {name:18s} particles {row['n_particles']:5d} FE nodes {row['n_fem_nodes']:5d} steps {row['n_steps']}: "
            f"loop {row['loop_s']:.2f} s{split} (x{row['speedup_loop']:.2f}; CPU {row['loop_cpu_s']:.2f} s, "
            f"x{row['speedup_loop_cpu']:.2f}), total {row['total_s']:.2f} s "
            f"(x{row['speedup_total']:.2f}); |T| {r.T:.5f} ({100 * r.T_error:+.3f} % vs VWS); "
            f"vs all-DLSM: L2 {100 * row['l2_vs_all_dlsm']:.3f} %, peak {100 * row['peak_vs_all_dlsm']:+.3f} %",
            flush=True,
        )
    return {"rows": rows}


STUDIES = {
    "fem_column": fem_column,
    "reflection": reflection,
    "patch3d": patch3d,
    "vws": vws_study,
    "energy": energy,
    "fig10": fig10,
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller models, fewer cases")
    ap.add_argument("--only", nargs="*", choices=list(STUDIES), help="run only these studies")
    ap.add_argument("--repeat", type=int, default=3, help="repeats of each timed run (the minimum is kept)")
    ap.add_argument("--threads", type=int, default=1, help="numba threads")
    ap.add_argument("--json", help="write all figures to this JSON file")
    args = ap.parse_args(argv)
    import numba

    numba.set_num_threads(args.threads)
    out = {"machine": {"cpus": os.cpu_count(), "load_avg": os.getloadavg(), "numba_threads": args.threads}}
    for name in args.only or list(STUDIES):
        print(f"[{name}]", flush=True)
        t0 = time.perf_counter()
        out[name] = STUDIES[name](args)
        out[name]["study_wall_s"] = time.perf_counter() - t0
    out["machine"]["load_avg_end"] = os.getloadavg()
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
