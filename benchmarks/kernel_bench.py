"""Kernel throughput study: every force path at a few sizes and thread counts -> JSON + table.

    NUMBA_THREADING_LAYER=omp .venv/bin/python benchmarks/kernel_bench.py --out results/kernel_bench.json
    .venv/bin/python benchmarks/kernel_bench.py --sizes 1000,10000,100000,1000000,4000000 \
        --paths csr,stencil --no-compile --out docs/img/kernel_bench.json --plot docs/img/kernel_bench.png

Each row is `dlsm bench` (dlsm_plugin.validation.bench.run_bench) for one size: medians over --repeats
full steps (strain, forces, update; float64), next to a STREAM triad of the same size. Small
models get more steps (at least 2e6 particle-steps per figure, up to 2001 steps) so that their
medians are not a handful of microsecond timings. ``--plot``: throughput against size per path
and thread count, with each path's bandwidth bound (triad / modelled bytes per particle-step).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="1000000", help="comma-separated particle counts")
    ap.add_argument("--paths", default="csr,stencil,rows")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--repeats", type=int, default=11)
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--out", default=None, help="write all results to this JSON file")
    ap.add_argument("--plot", default=None, help="write throughput against size to this PNG")
    a = ap.parse_args(argv)
    from dlsm_plugin.validation.bench import run_bench

    rows = []
    for n in (int(s) for s in a.sizes.split(",")):
        repeats = min(2001, max(a.repeats, int(2e6 / n)))
        r = run_bench(
            n,
            paths=a.paths.split(","),
            threads=tuple(int(t) for t in a.threads.split(",")),
            repeats=repeats,
            compile_check=not a.no_compile,
        )
        rows.append(r)
        print(f"\n{r['n_particles']} particles, {r['machine']['cpu']}")
        print("| path | threads | M particle-steps/s | step ms | % of triad | triad GB/s |")
        print("|---|---|---|---|---|---|")
        for p, pr in r["paths"].items():
            for t, tr in pr["threads"].items():
                print(
                    f"| {p} | {t} | {tr['particle_steps_per_s'] / 1e6:.2f} | {tr['step_median_s'] * 1e3:.1f} "
                    f"| {100 * tr['fraction_of_triad']:.0f} | {r['triad'][t]['GB_per_s']:.1f} |"
                )
        sys.stdout.flush()
    if a.out:
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        with open(a.out, "w") as fh:
            json.dump(rows, fh, indent=1)
    if a.plot:
        plot(rows, a.plot)
    return 0


def plot(rows, path) -> None:
    """Throughput (M particle-steps/s) against particles, a line per path and thread count."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.4, 4.4))
    series = {}
    for r in rows:
        for p, pr in r["paths"].items():
            for t, tr in pr["threads"].items():
                s = series.setdefault((p, t), {"n": [], "rate": [], "bound": []})
                s["n"].append(r["n_particles"])
                s["rate"].append(tr["particle_steps_per_s"] / 1e6)
                s["bound"].append(tr["bandwidth_limit_particle_steps_per_s"] / 1e6)
    for (p, t), s in sorted(series.items()):
        (line,) = ax.loglog(
            s["n"], s["rate"], "o-" if t != "1" else "o--", label=f"{p}, {t} thread{'s' if t != '1' else ''}"
        )
        if t == max(tt for pp, tt in series if pp == p):
            ax.loglog(s["n"], s["bound"], ":", color=line.get_color(), lw=1, label=f"{p}: triad bound, {t} threads")
    ax.set_xlabel("particles")
    ax.set_ylabel("M particle-steps/s (full step, float64)")
    ax.set_title("DLSM step throughput against size (2-core machine)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.savefig(path, dpi=110, bbox_inches="tight")


if __name__ == "__main__":
    sys.exit(main())
