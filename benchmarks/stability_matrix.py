"""The stability table of docs/validation.md: nu x hard cases, smallest eigenvalue ratio of K and
the energy over 1e4 steps, for the default (hybrid) formulation and the paper's.

    .venv/bin/python benchmarks/stability_matrix.py [--steps 10000] [--out results/stability.md] [--only TEXT ...]

The joint laws with state get a second table: the mechanical energy left (the start's = 1), the
dissipated share, the joints' work against what they store and dissipate, the largest closure
over max_closure (stability_matrix.py, module docstring).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dlsm_plugin.validation import stability_matrix as SM

NUS = (0.0, 0.25, 0.3, 0.35, 0.45, 0.49)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=10_000)
    ap.add_argument("--out", default="results/stability.md")
    ap.add_argument("--no-coupled", action="store_true")
    ap.add_argument("--only", nargs="*", default=[""], help="only the cases whose name contains one of these")
    args = ap.parse_args(argv)
    cases = dict(SM.CASES)
    cases["gmsh cylinder, curved free mantle, 20 deg lattice"] = SM.gmsh_case
    if not args.no_coupled:
        cases["coupled FEM / particles / FEM (Q1, h = 2 d)"] = SM.coupled_case
    cases = {k: v for k, v in cases.items() if any(text in k for text in args.only)}
    joints = [
        "| case | nu | max KE / E0 | identity drift | energy left | dissipated | work vs stored + dissipated | max closure / max_closure |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines = [
        "| case | nu | hybrid: min eig ratio | paper particles | max KE / H | H drift | paper: min eig ratio |",
        "|---|---|---|---|---|---|---|",
    ]
    t0 = time.perf_counter()
    for name, build in cases.items():
        for nu in NUS:
            h = SM.cell(build(nu), "hybrid", steps=args.steps)
            try:
                p = f"{SM.cell(build(nu), 'paper', steps=0)['min_ratio']:.1e}"
            except Exception as exc:  # the coupled paper model is refused while building
                p = f"refused ({type(exc).__name__})"
            lines.append(
                f"| {name} | {nu} | {h['min_ratio']:.1e} | {h['paper_particles']}/{h['n_particles']} "
                f"| {h['ke_over_H']:.3f} | {h['H_drift']:.1e} | {p} |"
            )
            print(lines[-1], flush=True)
            if "energy_end" in h:
                joints.append(
                    f"| {name} | {nu} | {h['ke_over_H']:.3f} | {h['H_drift']:.1e} | {h['energy_end']:.3f} "
                    f"| {h['dissipated']:.3f} | {h['joint_balance']:.1e} | {h['closure_ratio']:.3f} |"
                )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tail = ["", *joints] if len(joints) > 2 else []
    out.write_text("\n".join(lines + tail) + f"\n\n({args.steps} steps per cell, {time.perf_counter() - t0:.0f} s)\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
