"""The tunnel example coupled (particles in the jointed zone, gmsh tetrahedra beyond) against the same
scene all particles: peak velocity on the tunnel wall, and what each costs.

    .venv/bin/python benchmarks/tunnel_comparison.py [--out results/tunnel_comparison] [--d 0.25]

Both runs take examples/tunnel_jointed_rock.toml as it is (the all-particle one without its
``[fem]`` section: the far field filled with the same lattice) and one time step, the smaller of
the two critical steps times the scene's safety factor. Per wall probe: the peak particle-velocity
magnitude in each run and their difference relative to the all-particle peak. Cost: particle-steps,
FE node-steps and stiffness non-zeros per step (the FE work), and the stepping wall time of each
run (one run each on this shared machine: ratios, not absolute rates). Writes comparison.json, a
table (comparison.md) and the wall probes' velocity histories of both runs (wall_probes.png).
"""

from __future__ import annotations

import argparse
import copy
import json
import time
import tomllib
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SCENE = HERE.parent / "examples" / "tunnel_jointed_rock.toml"


def scenes(
    d: float | None = None, parameters: dict | None = None, interface_h_d: float | None = None
) -> tuple[dict, dict]:
    """(coupled, all-particle) scene tables of the example (``d``: another lattice spacing;
    ``parameters``: builder parameters to change; ``interface_h_d``: fem.interface_h / d)."""
    coupled = tomllib.loads(SCENE.read_text())
    coupled["output"] = {}
    if d is not None:
        coupled["lattice"]["diameter"] = d
        coupled["geometry"]["parameters"]["d"] = d
        coupled["fem"]["interface_h"] = 2 * d
    coupled["geometry"]["parameters"].update(parameters or {})
    if interface_h_d is not None:
        coupled["fem"]["interface_h"] = interface_h_d * coupled["lattice"]["diameter"]
    particles = copy.deepcopy(coupled)
    del particles["fem"]
    return coupled, particles


def run(table: dict, dt: float | None = None):
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver.simulation import Simulation

    if dt is not None:
        table = copy.deepcopy(table)
        table["time"]["dt"] = dt
    t0 = time.perf_counter()
    sim = Simulation(parse_scene(table, base_dir=SCENE.parent))
    setup = time.perf_counter() - t0
    r = sim.run(progress=False)
    r.summary["setup_s"] = setup
    return sim, r


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="results/tunnel_comparison")
    ap.add_argument("--d", type=float, default=None, help="lattice spacing [m] (default: the example's 0.25)")
    ap.add_argument("--set", nargs="*", default=[], help="builder parameters, e.g. near_h_d=1 far_h_d=4")
    ap.add_argument("--no-joints", action="store_true", help="the intact rock mass (a check of the coupling alone)")
    ap.add_argument("--interface-h-d", type=float, default=None, help="fem.interface_h / d (default: the scene's)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = {k: float(v) for k, v in (kv.split("=") for kv in args.set)}
    coupled, particles = scenes(args.d, params, args.interface_h_d)
    if args.no_joints:
        for table in (coupled, particles):
            table.pop("joints", None)

    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver.simulation import Simulation

    safety = 0.8
    dts = []
    for table in (coupled, particles):
        sim = Simulation(parse_scene(table, base_dir=SCENE.parent))
        dts.append(sim.dt_critical)
        del sim
    dt = safety * min(dts)
    sim_c, rc = run(coupled, dt)
    sim_p, rp = run(particles, dt)

    probes = {}
    for name in rc.probes:
        vc = np.linalg.norm(rc.probes[name]["velocity"], axis=1)
        vp = np.linalg.norm(rp.probes[name]["velocity"], axis=1)
        probes[name] = {
            "peak_coupled": float(vc.max()),
            "peak_particles": float(vp.max()),
            "error": float(vc.max() / vp.max() - 1.0),
        }
    sc, sp = rc.summary, rp.summary
    steps = int(sc["n_steps"])
    fem_nnz = int(sim_c.model.region.fem.K.nnz)
    cost = {
        "steps": steps,
        "dt": dt,
        "particles_coupled": int(sc["n_particles"]),
        "fem_nodes": int(sc["n_fem_nodes"]),
        "fem_stiffness_nnz": fem_nnz,
        "particles_all": int(sp["n_particles"]),
        "particle_steps_coupled": int(sc["n_particles"]) * steps,
        "fem_node_steps": int(sc["n_fem_nodes"]) * steps,
        "particle_steps_all": int(sp["n_particles"]) * steps,
        "work_ratio": float(sp["n_particles"]) / (float(sc["n_particles"]) + float(sc["n_fem_nodes"])),
        "wall_coupled_s": float(sc["wall_time_s"]),
        "wall_particles_s": float(sp["wall_time_s"]),
        "wall_ratio": float(sp["wall_time_s"]) / float(sc["wall_time_s"]),
        "setup_coupled_s": float(sc["setup_s"]),
        "setup_particles_s": float(sp["setup_s"]),
        "time_particles_s": float(sc["time_particles_s"]),
        "time_fem_s": float(sc["time_fem_s"]),
    }
    result = {"probes": probes, "cost": cost, "d": coupled["lattice"]["diameter"]}
    (out / "comparison.json").write_text(json.dumps(result, indent=2))
    lines = [
        "| probe | peak coupled (m/s) | peak all particles (m/s) | difference |",
        "|---|---|---|---|",
    ]
    for name, p in probes.items():
        lines.append(f"| {name} | {p['peak_coupled']:.5g} | {p['peak_particles']:.5g} | {100 * p['error']:+.2f} % |")
    lines += [
        "",
        f"coupled: {cost['particles_coupled']} particles + {cost['fem_nodes']} FE nodes; all particles: "
        f"{cost['particles_all']} particles; {steps} steps of {dt:.4g} s; particles / (particles + FE nodes) "
        f"= {cost['work_ratio']:.2f}x; stepping {cost['wall_particles_s']:.2f} s / {cost['wall_coupled_s']:.2f} s "
        f"= {cost['wall_ratio']:.2f}x",
    ]
    (out / "comparison.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [n for n in probes if n.startswith("wall")]
    fig, axes = plt.subplots(len(names), 1, figsize=(7, 2.2 * len(names)), sharex=True)
    for ax, name in zip(np.atleast_1d(axes), names):
        for r, label, style in ((rp, "all particles", "-"), (rc, "coupled", "--")):
            ax.plot(1e3 * r.time, np.linalg.norm(r.probes[name]["velocity"], axis=1), style, label=label)
        ax.set_ylabel(f"|v| {name[5:]} (m/s)")
    np.atleast_1d(axes)[0].legend()
    np.atleast_1d(axes)[-1].set_xlabel("t (ms)")
    fig.tight_layout()
    fig.savefig(out / "wall_probes.png", dpi=120)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
