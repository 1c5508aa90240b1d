"""``dlsm bench``: full-step throughput of the force kernels on a box lattice (see bench.py)."""

from __future__ import annotations

import argparse
import json

from dlsm_plugin.errors import SceneError


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "bench",
        help="particle-steps/s of the DLSM step (strain, forces, update; float64)",
        description="Time full DLSM steps on a box lattice of about --particles particles, next to "
        "a STREAM triad of the same size, and report one JSON object with --json.",
    )
    p.add_argument("--particles", type=int, default=1_000_000, help="about this many particles (a near-cubic box)")
    p.add_argument(
        "--path",
        choices=("csr", "stencil", "rows", "all"),
        default="csr",
        help="csr: general run kernels (default); stencil: regular-lattice path; "
        "rows: simple row kernels (baseline); all: every path",
    )
    p.add_argument("--threads", default="1,2", help="comma-separated thread counts (default 1,2)")
    p.add_argument("--repeats", type=int, default=11, help="timed steps per figure (median)")
    p.add_argument("--no-compile", action="store_true", help="skip the cold/cached compile subprocesses")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _threads(text: str) -> tuple[int, ...]:
    try:
        t = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise SceneError("--threads", text, "comma-separated positive integers, e.g. 1,2") from None
    if not t or min(t) < 1:
        raise SceneError("--threads", text, "comma-separated positive integers, e.g. 1,2")
    return t


def run(args) -> int:
    from dlsm_plugin.validation.bench import run_bench

    if args.particles < 8:
        raise SceneError("--particles", args.particles, "at least 8")
    if args.repeats < 1:
        raise SceneError("--repeats", args.repeats, "at least 1")
    paths = ("csr", "stencil", "rows") if args.path == "all" else (args.path,)
    res = run_bench(
        args.particles,
        paths=paths,
        threads=_threads(args.threads),
        repeats=args.repeats,
        compile_check=not args.no_compile,
    )
    if args.json:
        print(json.dumps(res))
        return 0
    print(f"{res['n_particles']} particles (box {res['box']}), {res['machine']['cpu']}")
    for t, bw in res["triad"].items():
        print(f"  triad {bw['array_MB']:.0f} MB arrays, {t} thread(s): {bw['GB_per_s']:.1f} GB/s")
    for p, r in res["paths"].items():
        for t, tr in r["threads"].items():
            passes = ", ".join(f"{k} {v * 1e3:.1f}" for k, v in tr["pass_median_s"].items())
            print(
                f"  {p:8s} {t} thread(s): {tr['particle_steps_per_s'] / 1e6:6.2f} M particle-steps/s "
                f"(step {tr['step_median_s'] * 1e3:.1f} ms; {passes} ms; "
                f"{100 * tr.get('fraction_of_triad', float('nan')):.0f} % of triad)"
            )
        if "scaling" in r:
            print(f"  {p:8s} scaling {r['scaling']:.2f}x")
    if "compile" in res:
        for p in paths:
            c = res["compile"][p]
            print(f"  {p:8s} compile: cold {c['cold_s']:.1f} s, cached {c['cached_s']:.2f} s")
    return 0


__all__ = ["add_parser", "run"]
