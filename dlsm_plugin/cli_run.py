"""``dlsm run SCENE.toml --out DIR``: writes DIR/probes.h5 and DIR/summary.json."""

from __future__ import annotations

import json
from pathlib import Path

from .errors import SceneError


def add_parser(sub):
    p = sub.add_parser("run", help="run a scene file")
    p.add_argument("scene", help="scene TOML file")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite an existing output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def run(args) -> int:
    from .scene import load_scene
    from .simulation import Simulation, write_run

    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.force:
        raise SceneError("--out", str(out), "exists and is not empty; pass --force to overwrite")
    scene = load_scene(args.scene)
    sim = Simulation(scene)
    result = sim.run(progress=None if not args.quiet else False)
    write_run(result, out, scene)
    s = result.summary
    if not args.quiet:
        print(json.dumps({k: s[k] for k in ("n_particles", "n_bonds", "dt", "n_steps", "wall_time_s",
                                              "particle_steps_per_s")}))
    return 0
