"""Oblique incidence beyond the suite's bar (docs/validation.md, "Oblique incidence").

    NUMBA_THREADING_LAYER=omp .venv/bin/python benchmarks/oblique_study.py [--angles 30 60] [--lr 40 100 200]
        [--rotated] [--fit] [--json FILE]

For each angle and lr (given as wavelength / d) it runs the suite's slab (kn = ks = 400 GPa/m)
and prints, per probe line, the transmitted P and converted SV peak errors against Schoenberg's
reference driven by the lattice's own incident pulse, the peak-ratio form, the spread of single
probes and the lags. Options:

  --rotated  also the same slab on a lattice rotated by -theta (mod 90 deg) about z, so that the joint lies
             halfway between lattice planes and the waves are oblique to the lattice instead
             (probes on the nearest nodes of the rotated lattice): separates the joint's
             inclination to the lattice from the oblique waves.
  --fit      the equivalent joint: the (kn, ks) for which the reference gives the line-averaged
             P and SV peaks of the run (20 d line), with its extra compliances in d/M and d/G.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from dlsm_plugin.errors import SceneError  # noqa: E402
from dlsm_plugin.lattice.cubic import rotation_z  # noqa: E402
from dlsm_plugin.material import PAPER_ROCK  # noqa: E402
from dlsm_plugin.scene.parse import parse_scene  # noqa: E402
from dlsm_plugin.solver.simulation import Simulation  # noqa: E402
from dlsm_plugin.validation import oblique_cases as oc  # noqa: E402

KN = KS = 400e9


def on_rotated_lattice(slab: oc.ObliqueSlab, rotation_deg: float) -> oc.ObliqueSlab:
    """The slab with the joint moved onto the nearest mid-plane of a lattice rotated by
    ``rotation_deg`` (-theta up to 90 deg: the joint then lies along its planes) and every probe on the
    nearest node of that lattice, distances, foot times and read ends recomputed."""
    R = rotation_z(rotation_deg)
    d, n = slab.d, slab.normal
    local = R.T @ np.array(slab.joint_point) / d
    axis = int(np.argmax(np.abs(R.T @ n)))  # the lattice axis along the joint normal
    if abs(abs((R.T @ n)[axis]) - 1.0) > 1e-9:
        raise ValueError(f"rotation {rotation_deg} deg does not put the joint along lattice planes")
    local[axis] = math.floor(local[axis]) + 0.5
    joint = R @ local * d
    probes = []
    for p in slab.probes:
        q = R @ np.round(R.T @ np.array(p.point) / d) * d
        q[2] = 0.0
        s = float((q - joint) @ n)
        t_O = (slab.height - (q - s * n)[1]) / PAPER_ROCK.Cp
        end = t_O + oc.read_end(slab.theta_deg, p.side, abs(s), slab.window, PAPER_ROCK)
        probes.append(replace(p, point=tuple(map(float, q)), distance=abs(s), foot_time=t_O, read_end=end))
    return replace(slab, joint_point=tuple(map(float, joint)), probes=tuple(probes))


def run(theta: float, lr: float, rotated: bool, shares: str = "area"):
    d = lr * PAPER_ROCK.Cp / 20e3
    slab = oc.oblique_slab(theta, d)
    scene_rot = 0.0
    if rotated:  # -theta, or the same cubic lattice turned by 90 deg: within (-45, 45] its corners fill best
        scene_rot = (-theta + 45.0) % 90.0 - 45.0
        slab = on_rotated_lattice(slab, scene_rot)
    scene = oc.oblique_scene(slab, KN, KS)
    scene["lattice"]["rotation_deg"] = scene_rot
    scene["solver"] = {"joint_shares": shares}
    sim = Simulation(parse_scene(scene))
    t0 = time.perf_counter()
    r = sim.run(progress=False)
    wall = time.perf_counter() - t0
    return slab, r, wall + sim.build_time


def fit(r, slab) -> dict:
    """(kn, ks) whose reference matches the 20 d line's P and SV peaks (fsolve on log stiffness)."""
    from scipy.optimize import fsolve

    def err(x):
        res = oc.oblique_transmission(r.time, r.probes, slab, KN * math.exp(x[0]), KS * math.exp(x[1]))
        line = res["lines"][-1]
        return [line["P_error"], line["S_error"]]

    x = fsolve(err, [0.0, 0.0], epsfcn=1e-6)
    kn, ks = KN * math.exp(x[0]), KS * math.exp(x[1])
    d = slab.d
    return {
        "kn_eff": kn,
        "ks_eff": ks,
        "extra_normal_d_over_M": (1 / kn - 1 / KN) / (d / PAPER_ROCK.p_modulus),
        "extra_shear_d_over_G": (1 / ks - 1 / KS) / (d / PAPER_ROCK.G),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--angles", type=float, nargs="+", default=[30.0, 60.0])
    ap.add_argument("--lr", type=float, nargs="+", default=[40.0, 100.0, 200.0], help="wavelength / d")
    ap.add_argument("--rotated", action="store_true")
    ap.add_argument("--fit", action="store_true")
    ap.add_argument("--shares", default="area", choices=["area", "balanced"], help="[solver] joint_shares")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    for theta in args.angles:
        for inv in args.lr:
            for rotated in (False, True) if args.rotated else (False,):
                try:
                    slab, r, wall = run(theta, 1.0 / inv, rotated, args.shares)
                except SceneError as exc:  # e.g. a rotated lattice leaving a corner particle unfit
                    print(f"{theta:4g} deg lr=1/{inv:g} {'rotated' if rotated else 'aligned'}: refused: {exc}")
                    continue
                res = oc.oblique_transmission(r.time, r.probes, slab, KN, KS)
                extra = fit(r, slab) if args.fit else {}
                for line in res["lines"]:
                    row = {"theta_deg": theta, "lr": f"1/{inv:g}", "lattice": "rotated" if rotated else "aligned"}
                    row |= {k: v for k, v in line.items() if k != "series"}
                    row |= {"n_particles": r.summary["n_particles"], "wall_s": wall, **extra}
                    rows.append(row)
                    print(
                        f"{theta:4g} deg lr={row['lr']:6s} {row['lattice']:8s} line {line['line_d']:2d} d: "
                        f"P {100 * line['P_error']:+.3f} % S {100 * line['S_error']:+.3f} % | ratio form "
                        f"P {100 * line['P_ratio_error']:+.3f} % S {100 * line['S_ratio_error']:+.3f} % | "
                        f"single S spread {100 * line['S_single_spread']:.2f} % | lag P "
                        f"{1e6 * line['P_lag_s']:.2f} S {1e6 * line['S_lag_s']:.2f} us | "
                        f"{r.summary['n_particles']} particles, {wall:.0f} s",
                        flush=True,
                    )
                if extra:
                    print(
                        f"      equivalent joint: kn {extra['kn_eff'] / 1e9:.2f}, ks {extra['ks_eff'] / 1e9:.2f} GPa/m; "
                        f"extra compliance {extra['extra_normal_d_over_M']:+.3f} d/M, "
                        f"{extra['extra_shear_d_over_G']:+.3f} d/G",
                        flush=True,
                    )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
