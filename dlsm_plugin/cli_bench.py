"""``dlsm bench --particles N [--threads 1 2] [--repeats R] [--json]``: full DLSM step throughput.

Measures the full step (strain pass, normal and multi-body shear forces, central-difference
update; float64 state) on a box-shaped 6+12 lattice of about N particles, as medians over repeats,
beside a STREAM-like triad bandwidth probe run in the same process, so every figure is also a
fraction of the machine's memory bandwidth.
"""

from __future__ import annotations

import json
import os
import time


def add_parser(sub):
    p = sub.add_parser("bench", help="kernel throughput (particle-steps/s)")
    p.add_argument("--particles", type=int, default=1_000_000, help="lattice size (default 1e6)")
    p.add_argument("--threads", type=int, nargs="*", default=None, help="thread counts (default: all cores)")
    p.add_argument("--repeats", type=int, default=7, help="timed steps per thread count (median)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _triad_gbs(n: int, repeats: int) -> float:
    import numpy as np
    from numba import njit, prange

    @njit(parallel=True, fastmath=True, cache=False)
    def triad(a, b, c, s):
        for i in prange(a.size):
            a[i] = b[i] + s * c[i]

    a, b, c = np.zeros(n), np.ones(n), np.ones(n)
    triad(a, b, c, 2.0)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        triad(a, b, c, 2.0)
        ts.append(time.perf_counter() - t0)
    return 3 * 8 * n / float(np.median(ts)) / 1e9


def run(args) -> int:
    import numba
    import numpy as np

    from .errors import SceneError
    from .geometry import Box
    from .kernels import central_difference_update
    from .lattice import cubic_lattice
    from .material import PAPER_ROCK
    from .particles import ParticleRegion

    if args.particles < 8 or args.particles > 50_000_000:
        raise SceneError("--particles", args.particles, "allowed 8 <= particles <= 5e7")
    if args.repeats < 1:
        raise SceneError("--repeats", args.repeats, "allowed >= 1")
    side = max(2, round(args.particles ** (1 / 3)))
    t0 = time.perf_counter()
    lat = cubic_lattice(Box((0, 0, 0), (side - 1.0, side - 1.0, side - 1.0)), 1.0)
    region = ParticleRegion(lat, np.zeros(lat.n_particles, np.int32), [PAPER_ROCK])
    build_s = time.perf_counter() - t0
    n = region.n_particles
    rng = np.random.default_rng(0)
    u = 1e-6 * rng.standard_normal(region.n_dof)
    v = np.zeros(region.n_dof)
    f = np.zeros(region.n_dof)
    a = np.ones(region.n_dof)
    b = np.full(region.n_dof, 1e-3)
    threads = args.threads or [numba.config.NUMBA_NUM_THREADS]
    result = {"path": "csr", "n_particles": n, "n_bonds": int(region.nbr.size // 2), "dtype": "float64",
              "build_s": build_s, "numba_threading_layer": os.environ.get("NUMBA_THREADING_LAYER", "default"),
              "cpus": os.cpu_count(), "by_threads": {}}
    t0 = time.perf_counter()
    region.internal_force(u, f)                     # compile or load the cached kernels
    central_difference_update(u, v, f, a, b, 1e-9)
    result["first_call_s"] = time.perf_counter() - t0
    for th in threads:
        if th < 1 or th > numba.config.NUMBA_NUM_THREADS:
            raise SceneError("--threads", th, f"allowed 1 ... {numba.config.NUMBA_NUM_THREADS}")
        numba.set_num_threads(th)
        region.internal_force(u, f)
        ts = []
        for _ in range(args.repeats):
            t1 = time.perf_counter()
            region.internal_force(u, f)
            central_difference_update(u, v, f, a, b, 1e-9)
            ts.append(time.perf_counter() - t1)
        med = float(np.median(ts))
        result["by_threads"][str(th)] = {"step_s": med, "particle_steps_per_s": n / med}
    best = max(threads)
    result["threads"] = best
    result["particle_steps_per_s"] = result["by_threads"][str(best)]["particle_steps_per_s"]
    gbs = _triad_gbs(3 * n, args.repeats)
    result["triad_bandwidth_GBs"] = gbs
    if "1" in result["by_threads"] and len(threads) > 1:
        result["scaling"] = result["particle_steps_per_s"] / result["by_threads"]["1"]["particle_steps_per_s"]
    if args.json:
        print(json.dumps(result))
    else:
        for th, r in result["by_threads"].items():
            print(f"{th} thread(s): {r['particle_steps_per_s'] / 1e6:.2f} M particle-steps/s ({1e3 * r['step_s']:.1f} ms per step)")
        print(f"triad bandwidth {gbs:.1f} GB/s; {n} particles; build {build_s:.1f} s")
    return 0
