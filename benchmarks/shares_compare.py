"""The per-particle joint shares (joints/shares.py, ``[solver] joint_shares = "balanced"``) of two
checkouts: the same shares, and the stage times of the build.

    PYTHONPATH=. .venv/bin/python benchmarks/shares_compare.py /path/to/before . [--repeat 3] [--scenes a,b]
    PYTHONPATH=. .venv/bin/python benchmarks/shares_compare.py --list

Each scene is built with ``build_particles`` (its stage timings) in a fresh process per checkout
(``PYTHONPATH`` set to it), alternating the checkouts for ``--repeat`` rounds so a shared machine's
load hits both alike; each build writes every joint pair bond's kn_b, ks_b and every state group's
area. Printed per scene: the largest relative difference of those arrays from the first checkout
(and whether they are bitwise equal), the medians of the shares stage and of the whole build.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from setup_speed import checkout_env  # noqa: E402  (the script beside this one)


def _toml(path: str, diameter: float | None = None):
    """A scene file with balanced shares (and, given, another particle diameter)."""
    import tomllib

    from dlsm_plugin.scene.parse import parse_scene

    p = ROOT / path
    data = tomllib.loads(p.read_text())
    data.setdefault("solver", {})["joint_shares"] = "balanced"
    if diameter is not None:
        data["lattice"]["diameter"] = diameter
    return parse_scene(data, base_dir=p.parent, path=str(p))


def _column(mode: str):
    """The Table 1 column (kn = 400 GPa/m, lr = 1/100) on a lattice rotated 30 deg: periodic
    sides, or roller sides 20 d apart (benchmarks/rotated_t1.py)."""
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.validation import cases

    scene, info = cases.jointed_scene(400e9, lr=1 / 100, rotation_deg=30)
    scene["solver"] = {"joint_shares": "balanced"}
    if mode == "roller":
        width = 20 * info["d"]
        scene["domain"]["box"][1][0] = width
        scene["boundaries"].update({"xmin": "roller", "xmax": "roller"})
        for p in scene["probes"]:
            p["point"][0] = width / 2
    return parse_scene(scene)


def _box(d: float):
    """benchmarks/setup_speed.py's box rotated 45 deg with three joints, balanced shares."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from setup_speed import box_scene

    from dlsm_plugin.scene.parse import parse_scene

    return parse_scene(box_scene(d, rotation=45.0, joints=3, shares="balanced"))


SCENES = {
    "jointed_block": lambda: _toml("tests/parallel/jointed_block.toml"),
    "rotated_block": lambda: _toml("tests/parallel/rotated_block.toml"),
    "block_finite_joint": lambda: _toml("examples/block_finite_joint.toml"),
    "rotated_lattice": lambda: _toml("examples/rotated_lattice.toml"),
    "column30_periodic": lambda: _column("periodic"),
    "column30_roller20": lambda: _column("roller"),
    "rotated_block_1.25mm": lambda: _toml("tests/parallel/rotated_block.toml", 1.25e-3),
    "box_3mm": lambda: _box(3e-3),
    "box_2mm": lambda: _box(2e-3),
}
#: the scenes run by default (box_2mm takes about a minute per build before the speed-up)
DEFAULT = [s for s in SCENES if s != "box_2mm"]


def one(name: str, out: str) -> dict:
    """Build scene ``name`` once: its stage times (s) and shares (``out``, npz)."""
    from dlsm_plugin.solver.build import build_particles, scene_geometry

    scene = SCENES[name]()
    scene = replace(scene, joint_shares="balanced")
    t: dict = {}
    t0 = time.perf_counter()
    region = build_particles(scene, scene_geometry(scene), timings=t)
    total = time.perf_counter() - t0
    p = region.pairs
    areas = [np.asarray(g.area, float) for g in p.groups]
    np.savez(out, kn=np.asarray(p.kn, float), ks=np.asarray(p.ks, float), area=np.concatenate(areas + [np.zeros(0)]))
    return {"particles": int(region.n_owned), "shares": t.get("shares", 0.0), "build": total}


def compare(trees: list[str], names: list[str], repeat: int) -> int:
    """Alternate the checkouts in fresh processes; print differences and median times."""
    script = str(Path(__file__).resolve())
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            times: dict = {t: [] for t in trees}
            arrays: dict = {}
            for k in range(repeat):
                for ti, tree in enumerate(trees):
                    out = f"{tmp}/{name}_{ti}_{k}.npz"
                    env = checkout_env(tree)
                    cmd = [sys.executable, script, "--one", name, "--out", out]
                    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
                    if proc.returncode:
                        print(proc.stderr[-3000:])
                        return 1
                    times[tree].append(json.loads(proc.stdout.strip().splitlines()[-1]))
                    arrays.setdefault(tree, dict(np.load(out)))
            ref = arrays[trees[0]]
            line = [f"{name} ({times[trees[0]][0]['particles']} particles):"]
            for tree in trees[1:]:
                got = arrays[tree]
                rel = max(
                    float(np.abs(got[a] - ref[a]).max() / max(np.abs(ref[a]).max(), 1e-300)) if ref[a].size else 0.0
                    for a in ("kn", "ks", "area")
                )
                same = all(np.array_equal(got[a], ref[a]) for a in ("kn", "ks", "area"))
                worst = max(worst, rel)
                line.append(f"max rel diff {rel:.1e} ({'bitwise' if same else 'not bitwise'})")
            for tree in trees:
                s = float(np.median([r["shares"] for r in times[tree]]))
                b = float(np.median([r["build"] for r in times[tree]]))
                line.append(f"[{tree}] shares {s:.2f} s of build {b:.2f} s")
            print(" ".join(line), flush=True)
    print(f"largest relative difference: {worst:.1e}")
    return 0 if worst <= 1e-12 else 2


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trees", nargs="*", help="checkouts: the first is the reference")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--scenes", default=",".join(DEFAULT), help=f"comma-separated, of {', '.join(SCENES)}")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.list:
        print("\n".join(SCENES))
        return 0
    if args.one:
        print(json.dumps(one(args.one, args.out)))
        return 0
    return compare(args.trees, args.scenes.split(","), args.repeat)


if __name__ == "__main__":
    raise SystemExit(main())
