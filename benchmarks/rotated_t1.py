"""|T1| of the Table 1 joint (kn = 400 GPa/m) at lr = 1/100 on rotated lattices against VWS
(issue 14): periodic columns, or roller sides at a width in d, with ``[solver] joint_shares`` =
"balanced" (the per-particle shares of dlsm_plugin/joints/shares.py) or, with a fourth argument
"area", the default provisional shares.

    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py periodic 0,15,30,45
    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py roller20 0,15,30,45
    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py periodic 30 200    # lr = 1/200
    PYTHONPATH=. .venv/bin/python benchmarks/rotated_t1.py periodic 0,15,30,45 100 area
"""

from __future__ import annotations

import sys
import time

from dlsm_plugin.validation import cases, suite


SHARES = sys.argv[4] if len(sys.argv) > 4 else "balanced"


def main(mode: str, rotations: list[float], inv_lr: float = 100.0) -> None:
    for rot in rotations:
        t0 = time.perf_counter()
        scene, info = cases.jointed_scene(400e9, lr=1 / inv_lr, rotation_deg=rot)
        scene["solver"] = {"joint_shares": SHARES}
        if mode.startswith("roller"):
            width = float(mode[6:]) * info["d"]
            scene["domain"]["box"][1][0] = width
            scene["boundaries"].update({"xmin": "roller", "xmax": "roller"})
            for p in scene["probes"]:
                p["point"][0] = width / 2
        r = suite._run(scene)
        lay = info["layout"]
        T, _, ref, _, _ = cases.jointed_transmission(r.time, r.probes, lay, 400e9, lay.length)
        print(
            f"{mode} rotation {rot:g} lr 1/{inv_lr:g}: |T1| {T:.6f} VWS {ref.T:.6f} error {100 * (T / ref.T - 1):+.3f} % "
            f"({r.summary['n_particles']} particles, {time.perf_counter() - t0:.1f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main(
        sys.argv[1] if len(sys.argv) > 1 else "periodic",
        [float(x) for x in (sys.argv[2] if len(sys.argv) > 2 else "0,15,30,45").split(",")],
        float(sys.argv[3]) if len(sys.argv) > 3 else 100.0,
    )
