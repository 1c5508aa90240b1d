"""|T1| of the Table 1 joint (kn = 400 GPa/m) on rotated lattices (issue 14): periodic columns, or
roller sides at a width in d, with ``[solver] joint_shares`` = "balanced" (the per-particle shares
of dlsm_plugin/joints/shares.py) or, with a fourth argument "area", the provisional shares. The
validation suite's ``rotated_shares`` study (validation.suite.study_rotated_shares) at any angles,
lr and width: per run the error against VWS (peak ratio, as Table 1) and the joint's alone
(against the intact column's record through the exact joint, validation.cases.joint_filtered).

    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py periodic 0,15,30,45
    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py roller20 0,15,30,45
    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py periodic 30 200    # lr = 1/200
    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py periodic 0,15,30,45 100 area
"""

from __future__ import annotations

import sys

from dlsm_plugin.validation.suite import SuiteConfig, study_rotated_shares

SHARES = sys.argv[4] if len(sys.argv) > 4 else "balanced"


def main(mode: str, rotations: list[float], inv_lr: float = 100.0) -> None:
    width = float(mode[6:]) if mode.startswith("roller") else 0.0
    for rot in rotations:  # one angle at a time: each line as soon as it is measured
        cfg = SuiteConfig(
            rotated_angles=(rot,), rotated_lr=1 / inv_lr, rotated_columns=(width,), rotated_shares=(SHARES,)
        )
        (r,) = study_rotated_shares(cfg)["rows"]
        print(
            f"{mode} rotation {rot:g} lr 1/{inv_lr:g} {SHARES}: |T1| {r['T_dlsm']:.6f} VWS {r['T_vws']:.6f} "
            f"vs VWS {100 * r['T_error']:+.3f} %, joint {100 * r['joint_error']:+.3f} % "
            f"(cut bonds solved {r['shares_solved']} kept {r['shares_kept']}; "
            f"{r['n_particles']} particles, {r['total_wall_s']:.1f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main(
        sys.argv[1] if len(sys.argv) > 1 else "periodic",
        [float(x) for x in (sys.argv[2] if len(sys.argv) > 2 else "0,15,30,45").split(",")],
        float(sys.argv[3]) if len(sys.argv) > 3 else 100.0,
    )
