"""Run under ``mpiexec -n N``: stop a run after K steps (each rank writes its checkpoint), resume it
in a fresh Simulation from those files, and save the probes of the resumed run.

    mpiexec -n 2 python tests/parallel/mpi_resume.py SCENE.toml OUTDIR K
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from dlsm_plugin.scene.parse import load_scene
from dlsm_plugin.solver.checkpoint import CHECKPOINT_NAME
from dlsm_plugin.solver.simulation import Simulation


def main(argv: list[str]) -> None:
    scene, out, k = load_scene(argv[0]), Path(argv[1]), int(argv[2])
    first = Simulation(scene)
    if first.ranks.root:
        out.mkdir(parents=True, exist_ok=True)
    first.ranks.barrier()
    stopped = first.run(progress=False, out=out, stop_after_steps=k)
    assert stopped.interrupted
    again = Simulation(scene)
    again.restore(out / CHECKPOINT_NAME)
    result = again.run(progress=False, out=out)
    if again.ranks.root:
        arrays = {f"{p}/{q}": v for p, d in result.probes.items() for q, v in d.items()}
        np.savez(out / "resumed.npz", t=result.time, **arrays)


if __name__ == "__main__":
    main(sys.argv[1:])
