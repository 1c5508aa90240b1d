"""``dlsm run SCENE.toml --out DIR``: writes DIR/probes.h5 and DIR/summary.json.

Also DIR/fields.xdmf (+ DIR/fields/*.h5) with ``[output] fields_every``, DIR/joints.vtu when the
scene has joints, and DIR/checkpoint.npz when the run is interrupted (SIGINT, SIGTERM: exit code
130 / 143 after the probes so far are flushed) or every ``[output] checkpoint_every`` steps.
``--resume`` continues from the checkpoint and gives the same probes as an uninterrupted run
(particle and coupled [fem] scenes alike).
A run that goes wrong (non-finite values, energy the sources cannot have given:
:mod:`dlsm_plugin.solver.run_guard`) stops, writes its probes so far and summary["failure"], keeps the
last periodic checkpoint, says where on stderr and exits 3.
"""

from __future__ import annotations

import json
from pathlib import Path

from dlsm_plugin.errors import SceneError


def add_parser(sub):
    p = sub.add_parser("run", help="run a scene file")
    p.add_argument("scene", help="scene TOML file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run from DIR/checkpoint.npz")
    return p


def run(args) -> int:
    try:
        return _run(args)
    except KeyboardInterrupt:  # Ctrl-C while building (the time loop handles it itself)
        import sys

        print("interrupted before the time loop: nothing to resume", file=sys.stderr)
        return 130


def _run(args) -> int:
    from dlsm_plugin.scene.parse import load_scene
    from dlsm_plugin.solver.simulation import Simulation, write_run

    from dlsm_plugin.solver.checkpoint import CHECKPOINT_NAME, rank_path, read_checkpoint
    from dlsm_plugin.io.fields import write_joints_mesh
    from dlsm_plugin.ranks import world

    out = Path(args.out)
    resume = getattr(args, "resume", False)
    if out.exists() and not out.is_dir():
        raise SceneError("--out", str(out), "is a file; give a folder")
    ranks = world()  # mpiexec -n N: every rank runs its part; rank 0 writes the files
    if resume:
        read_checkpoint(out / CHECKPOINT_NAME, ranks)  # a clear error before any work if there is none
    elif out.exists() and any(out.iterdir()) and not args.force:
        raise SceneError(
            "--out",
            str(out),
            "exists and is not empty; pass --force to overwrite (or --resume to continue an interrupted run)",
        )
    scene = load_scene(args.scene)
    sim = Simulation(scene)
    if resume:
        sim.restore(out / CHECKPOINT_NAME)
    if ranks.root:
        out.mkdir(parents=True, exist_ok=True)
    ranks.barrier()
    if scene.joints and ranks.root:
        write_joints_mesh(out / "joints.vtu", scene, sim.region)
    result = sim.run(progress=None if not args.quiet else False, out=out, handle_signals=True)
    if not ranks.root:
        if result.failure is None and not result.interrupted:
            rank_path(out / CHECKPOINT_NAME, ranks).unlink(missing_ok=True)
        if result.interrupted:  # every rank stopped at the same step, on the same signal
            return 128 + result.signum if result.signum else 1
        return 0 if result.failure is None else 3
    write_run(result, out, scene)
    if result.failure is not None:
        _report_failure(result, rank_path(out / CHECKPOINT_NAME, ranks))
        return 3
    if result.interrupted:
        import sys

        print(
            f"interrupted at step {result.summary['steps_done']} of {result.summary['n_steps']}: "
            f"probes flushed, checkpoint in {out / CHECKPOINT_NAME if not ranks.distributed else out / 'checkpoint.rank*.npz'}; "
            "continue with --resume" + (f" on {ranks.size} ranks" if ranks.distributed else ""),
            file=sys.stderr,
        )
        return 128 + result.signum if result.signum else 1
    rank_path(out / CHECKPOINT_NAME, ranks).unlink(missing_ok=True)
    s = result.summary
    if not args.quiet:
        print(
            json.dumps(
                {k: s[k] for k in ("n_particles", "n_bonds", "dt", "n_steps", "wall_time_s", "particle_steps_per_s")}
            )
        )
    return 0


def _report_failure(result, ckpt: Path) -> None:
    """One line on stderr: where the run failed, how far the probes go, which checkpoint is left."""
    import sys

    import numpy as np

    dt = result.summary["dt"]
    probes = f"probes up to step {round(result.time[-1] / dt)}" if len(result.time) else "no probe records"
    if ckpt.exists():
        with np.load(ckpt) as z:
            kept = f"checkpoint of step {int(z['step_index'])} kept in {ckpt}"
    else:
        kept = "no checkpoint"
    print(f"{result.failure.message()}; {probes} written to {ckpt.parent}; {kept}", file=sys.stderr)


__all__ = ["add_parser", "run"]
