"""|T1| of the Table 1 joint (kn = 400 GPa/m) on rotated lattices (issue 14): periodic columns, or
roller sides at a width in d, with ``[solver] joint_shares`` = "balanced" (the per-particle shares
of dlsm_plugin/joints/shares.py) or, with a fourth argument "area", the provisional shares. Two
errors per run: against VWS (peak ratio, as Table 1) and the joint's alone (against the intact
column's record through the exact joint, validation.cases.joint_filtered). The validation suite's
``rotated_shares`` section runs the same cases at lr = 1/100.

    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py periodic 0,15,30,45
    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py roller20 0,15,30,45
    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py periodic 30 200    # lr = 1/200
    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py periodic 0,15,30,45 100 area
"""

from __future__ import annotations

import sys

import numpy as np

from dlsm_plugin.validation import cases, suite

SHARES = sys.argv[4] if len(sys.argv) > 4 else "balanced"


def main(mode: str, rotations: list[float], inv_lr: float = 100.0) -> None:
    width = float(mode[6:]) if mode.startswith("roller") else 0.0
    for rot in rotations:
        scene, info = cases.rotated_joint_scene(400e9, rot, 1 / inv_lr, width, SHARES)
        r = suite._run(scene)
        ri = suite._run(cases.intact_twin(scene))
        lay = info["layout"]
        T, _, ref, v_tr, _ = cases.jointed_transmission(r.time, r.probes, lay, 400e9, lay.length)
        v_ref = cases.joint_filtered(r.time, -ri.probes["transmitted"]["velocity"][:, 1], 400e9)
        joint = np.abs(v_tr).max() / np.abs(v_ref).max() - 1
        s = r.summary
        print(
            f"{mode} rotation {rot:g} lr 1/{inv_lr:g} {SHARES}: |T1| {T:.6f} VWS {ref.T:.6f} "
            f"vs VWS {100 * (T / ref.T - 1):+.3f} %, joint {100 * joint:+.3f} % "
            f"(cut bonds solved {s.get('joint_shares_solved')} kept {s.get('joint_shares_kept')}; "
            f"{s['n_particles']} particles, {s['total_wall_s']:.1f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main(
        sys.argv[1] if len(sys.argv) > 1 else "periodic",
        [float(x) for x in (sys.argv[2] if len(sys.argv) > 2 else "0,15,30,45").split(",")],
        float(sys.argv[3]) if len(sys.argv) > 3 else 100.0,
    )
