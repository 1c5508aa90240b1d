"""``dlsm plot DIR``: PNGs of a run: a particle snapshot (pyvista, off-screen) and the probe histories.

dlsm plot out/                          # out/plots/snapshot_velocity_<k>.png, out/plots/probes_velocity.png
dlsm plot out/ --field stress --component mises --time 4e-5
dlsm plot out/ --probes-only --quantity stress --component xx
"""

from __future__ import annotations

from pathlib import Path

from dlsm_plugin.errors import SceneError


def add_parser(sub):
    p = sub.add_parser("plot", help="render snapshots and probe histories of a run to PNG")
    p.add_argument("run_dir", help="output folder of `dlsm run`")
    p.add_argument("--field", default="velocity", help="snapshot field (displacement, velocity, strain, stress)")
    p.add_argument(
        "--component",
        default=None,
        help="magnitude|x|y|z for vectors, mises|xx|yy|zz|xy|xz|yz for tensors (snapshot); "
        "the probe component (default: the largest)",
    )
    p.add_argument("--index", type=int, default=-1, help="snapshot number (negative from the end)")
    p.add_argument("--time", type=float, default=None, help="the snapshot nearest to this time [s]")
    p.add_argument(
        "--quantity",
        default="velocity",
        help="probe quantity: velocity, displacement, stress (joint probes: closure, slip, normal_stress, ...)",
    )
    p.add_argument("--out", default=None, help="folder for the PNGs (default RUN_DIR/plots)")
    p.add_argument("--camera", default="iso", choices=("iso", "x", "y", "z"), help="view direction of the snapshot")
    p.add_argument(
        "--clip",
        default="octant",
        choices=("octant", "x", "y", "z", "none"),
        help="cut the specimen open: an octant, or the half above the middle along an axis",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--snapshot-only", action="store_true", help="only the snapshot")
    g.add_argument("--probes-only", action="store_true", help="only the probe histories")
    return p


def run(args) -> int:
    from dlsm_plugin.io.plots import plot_probes, render_snapshot

    run_dir = Path(args.run_dir)
    if not run_dir.is_dir():
        raise SceneError("run_dir", str(run_dir), "must be the output folder of `dlsm run`")
    out = Path(args.out) if args.out else run_dir / "plots"
    written = []
    xdmf, h5 = run_dir / "fields.xdmf", run_dir / "probes.h5"
    if not args.probes_only:
        if xdmf.is_file():
            comp = args.component or ("mises" if args.field in ("strain", "stress") else "magnitude")
            tag = f"t{args.time:g}" if args.time is not None else f"{args.index}"
            written.append(
                render_snapshot(
                    xdmf,
                    out / f"snapshot_{args.field}_{comp}_{tag}.png",
                    field=args.field,
                    index=args.index,
                    time=args.time,
                    component=comp,
                    camera=args.camera,
                    clip=None if args.clip == "none" else args.clip,
                )
            )
        elif args.snapshot_only:
            raise SceneError("run_dir", str(run_dir), "has no fields.xdmf (set [output] fields_every = k)")
    if not args.snapshot_only:
        if h5.is_file():
            comp = args.component if args.component not in (None, "magnitude", "mises") else None
            written.append(plot_probes(h5, out / f"probes_{args.quantity}.png", quantity=args.quantity, component=comp))
        elif args.probes_only:
            raise SceneError("run_dir", str(run_dir), "has no probes.h5")
    if not written:
        raise SceneError("run_dir", str(run_dir), "has neither fields.xdmf nor probes.h5")
    for p in written:
        print(p)
    return 0


__all__ = ["add_parser", "run"]
