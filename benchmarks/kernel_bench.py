"""Kernel throughput study: every force path at a few sizes and thread counts -> JSON + table.

    NUMBA_THREADING_LAYER=omp .venv/bin/python benchmarks/kernel_bench.py --out results/kernel_bench.json
    .venv/bin/python benchmarks/kernel_bench.py --sizes 100000,1000000 --threads 1,2 --paths csr,stencil

Each row is `dlsm bench` (dlsm_plugin.bench.run_bench) for one size: medians over --repeats
full steps (strain, forces, update; float64), next to a STREAM triad of the same size.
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
    a = ap.parse_args(argv)
    from dlsm_plugin.bench import run_bench

    rows = []
    for n in (int(s) for s in a.sizes.split(",")):
        r = run_bench(n, paths=a.paths.split(","), threads=tuple(int(t) for t in a.threads.split(",")),
                      repeats=a.repeats, compile_check=not a.no_compile)
        rows.append(r)
        print(f"\n{r['n_particles']} particles, {r['machine']['cpu']}")
        print("| path | threads | M particle-steps/s | step ms | % of triad | triad GB/s |")
        print("|---|---|---|---|---|---|")
        for p, pr in r["paths"].items():
            for t, tr in pr["threads"].items():
                print(f"| {p} | {t} | {tr['particle_steps_per_s'] / 1e6:.2f} | {tr['step_median_s'] * 1e3:.1f} "
                      f"| {100 * tr['fraction_of_triad']:.0f} | {r['triad'][t]['GB_per_s']:.1f} |")
        sys.stdout.flush()
    if a.out:
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        with open(a.out, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
