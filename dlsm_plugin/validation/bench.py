"""Kernel benchmark: full DLSM steps (strain, forces, update; float64) on a box lattice.

Paths: ``csr`` (the general run kernels, :func:`dlsm_plugin.bonds.dlsm.csr_plan.internal_force_csr`, the
default), ``stencil`` (the regular-lattice fast path, :mod:`dlsm_plugin.bonds.dlsm.kernels_stencil`) and
``rows`` (the simple per-row kernels, the baseline). Each figure is a median over repeats of a
full step; a STREAM-like triad on three arrays of 3n doubles (the size of u, v, f) is timed right
before and after each path's steps, and the step's modelled DRAM traffic
(:data:`BYTES_PER_PARTICLE`) is given as a fraction of it; compile times come from fresh subprocesses
(cold: an empty NUMBA_CACHE_DIR; cached: a second start on that cache).

The box is built directly (the arrays ParticleRegion would hold for ``cubic_lattice`` of a box:
Morton order, CSR in CUBIC_OFFSETS order, face/edge bond weights, float32 stiffnesses), which
takes ~2 s for 10^6 particles instead of ~10 s.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from dlsm_plugin.bonds.dlsm.csr_plan import CSRPlan
    from dlsm_plugin.bonds.dlsm.kernels_stencil import StencilPlan

PATHS = ("csr", "stencil", "rows")


# ---------------------------------------------------------------------------------------------
# the box
# ---------------------------------------------------------------------------------------------


@dataclass
class BoxArrays:
    """The arrays of a ParticleRegion for a box lattice (see :func:`box_arrays`)."""

    shape: tuple[int, int, int]
    d: float
    X: np.ndarray  # (n, 3)
    grid_index: np.ndarray  # (n, 3)
    indptr: np.ndarray  # (n+1,) int64
    nbr: np.ndarray  # (nnz,) int32
    kn: np.ndarray  # (nnz,) float32
    ks: np.ndarray  # (nnz,) float32
    mass3: np.ndarray  # (n,) kg
    vol: np.ndarray  # (n,) volumetric stiffness lambda_v V_i [N m] (zeros for nu <= 0.25)

    @property
    def n(self) -> int:
        return self.X.shape[0]


def box_shape(n_particles: int) -> tuple[int, int, int]:
    """A near-cubic (nx, ny, nz) with nx*ny*nz close to n_particles (100^3 for 10^6)."""
    a = max(1, round(n_particles ** (1 / 3)))
    b = max(1, round((n_particles / a) ** 0.5))
    c = max(1, round(n_particles / (a * b)))
    return (a, b, c)


def box_arrays(shape, d: float = 1e-3, material=None, order: str = "morton", shear: str = "paper") -> BoxArrays:
    """ParticleRegion arrays of a box of shape (nx, ny, nz) particles, spacing d.

    ``order``: "morton" (as :func:`dlsm_plugin.lattice.cubic.cubic_lattice` stores them) or "lattice"
    (x fastest); ``shear``: "paper" (the lattice of the hybrid default's bulk) or "volumetric".
    """
    from dlsm_plugin.bonds.dlsm.springs import lattice_constants
    from dlsm_plugin.lattice.cubic import CUBIC_OFFSETS, morton_order
    from dlsm_plugin.material import PAPER_ROCK

    mat = PAPER_ROCK if material is None else material
    nx, ny, nz = (int(s) for s in shape)
    ext = np.array([nx, ny, nz])
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1).reshape(-1, 3)
    if order == "morton":
        g = g[morton_order(g)]
    elif order == "lattice":
        g = g[np.lexsort((g[:, 0], g[:, 1], g[:, 2]))]
    else:
        raise ValueError(f"order must be 'morton' or 'lattice', not {order!r}")
    n = g.shape[0]
    lookup = np.full((nx, ny, nz), -1, np.int64)
    lookup[g[:, 0], g[:, 1], g[:, 2]] = np.arange(n)
    cand = g[:, None, :] + CUBIC_OFFSETS[None, :, :]
    ok = np.all((cand >= 0) & (cand < ext), axis=2)
    nb = np.full(ok.shape, -1, np.int64)
    c = cand[ok]
    nb[ok] = lookup[c[:, 0], c[:, 1], c[:, 2]]
    counts = ok.sum(axis=1)
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    # bond weight: 1/2 for every zero-offset axis on which the particle sits on a box face
    face = (g == 0) | (g == ext - 1)  # (n, 3)
    zero = CUBIC_OFFSETS[None, :, :] == 0  # (1, 18, 3)
    w = np.prod(np.where(zero & face[:, None, :], 0.5, 1.0), axis=2)[ok]
    kn0, ks0, lv0 = lattice_constants(mat, 15.0 / d, shear)
    kn_b = 2.0 * kn0 * kn0 / (kn0 + kn0)
    ks_b = 0.5 * (ks0 + ks0)
    frac = np.prod(np.where(face, 0.5, 1.0), axis=1)
    return BoxArrays(
        shape=(nx, ny, nz),
        d=d,
        X=(g * d).astype(np.float64),
        grid_index=g,
        indptr=indptr,
        nbr=nb[ok].astype(np.int32),
        kn=(w * kn_b).astype(np.float32),
        ks=(w * ks_b).astype(np.float32),
        mass3=mat.rho * d**3 * frac,
        vol=lv0 * d**3 * frac,
    )


# ---------------------------------------------------------------------------------------------
# measurement helpers
# ---------------------------------------------------------------------------------------------


def _timeit(fn, repeats: int, warmup: int = 2) -> dict:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    ts = np.array(times)
    return {"median_s": float(np.median(ts)), "min_s": float(ts.min()), "repeats": int(repeats)}


def triad_bandwidth(n_doubles: int, repeats: int = 11) -> dict:
    """STREAM triad a = b + s c on three arrays of n_doubles (GB/s counts 3 x 8 B per element)."""
    from dlsm_plugin.solver.kernels import stream_triad

    a = np.zeros(n_doubles)
    b = np.ones(n_doubles)
    c = np.ones(n_doubles)
    r = _timeit(lambda: stream_triad(a, b, c, 2.0), repeats)
    gbs = 24.0 * n_doubles / r["median_s"] / 1e9
    return {"array_MB": 8 * n_doubles / 1e6, "GB_per_s": gbs, "GB_per_s_best": 24.0 * n_doubles / r["min_s"] / 1e9}


#: DRAM bytes per particle and step of each path (every array streamed once per pass,
#: write-allocate of stores counted; rings and neighbour rows assumed to hit the cache)
BYTES_PER_PARTICLE = {
    # gather u(24)+perm(8) -> U(24+24); A: U(24) -> E(48+48), F(24+24); B: E(48) -> Q(72+72);
    # C: Q(72), F(24) -> F(24), f(24+24), perm(8); update: u(24+24) v(24+24) f(24) a(24) b(24)
    "csr": 80 + 168 + 192 + 200 + 168,
    # force: U(24) -> F(24+24) (strain, normal force and Q live in 3-plane rings); update 168
    "stencil": 72 + 168,
    # A: u X Ainv nbr kn indptr (24+24+48+72+72+8) -> eps f (96+48); B: eps X Ainv nbr ks -> Q
    # (48+24+48+72+72+8 -> 144); C: Q X nbr f (72+24+72+8+48); update 168
    "rows": 248 + 144 + 416 + 224 + 168,
}


def _machine() -> dict:
    model = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": model,
        "logical_cpus": os.cpu_count(),
        "python": platform.python_version(),
        "numba_threading_layer": os.environ.get("NUMBA_THREADING_LAYER", ""),
    }


# ---------------------------------------------------------------------------------------------
# the three paths
# ---------------------------------------------------------------------------------------------


class _Step:
    """One path's state and its step / pass callables."""

    def __init__(self, path: str, box: BoxArrays, seed: int = 0):
        from dlsm_plugin.bonds.dlsm import csr_plan as CP
        from dlsm_plugin.bonds.dlsm import kernels as K

        self.path = path
        n = box.n
        rng = np.random.default_rng(seed)
        u = rng.standard_normal(3 * n) * 1e-9
        cp = 4000.0
        dt = 0.2 * box.d / cp
        mass = np.repeat(box.mass3, 3)
        a = np.ones(3 * n)
        b = dt / mass
        self.n = n
        self.dt = dt
        t0 = time.perf_counter()
        if path == "csr":
            from dlsm_plugin.bonds.dlsm.csr_plan import lattice_order, plan_csr

            self.plan: CSRPlan | StencilPlan = plan_csr(
                box.X, box.indptr, box.nbr, box.kn, box.ks, order=lattice_order(box.grid_index), vol=box.vol
            )
            self.u, self.v, self.f, self.a, self.b = u, np.zeros(3 * n), np.zeros(3 * n), a, b
            p = self.plan
            u2 = self.u.reshape(-1, 3)
            f2 = self.f.reshape(-1, 3)
            self.passes = {
                "gather": lambda: K.gather_soa(u2, p.perm, p.U),
                "strain": lambda: CP.strain_pass(p),
                "shear": lambda: CP.shear_pass(p),
                "force": lambda: CP.force_pass(p, f2),
                "update": self._update_flat,
            }
            self.force = lambda: CP.internal_force_csr(self.u, self.f, p)
            self.info = p.describe()
        elif path == "stencil":
            from dlsm_plugin.bonds.dlsm.kernels_stencil import stencil_plan

            st = stencil_plan(box.X, box.grid_index, box.indptr, box.nbr, box.kn, box.ks, box.d, vol=box.vol)
            self.plan = st
            self.u = st.to_grid(u)
            self.v = st.field()
            self.f = st.field()
            self.a = st.to_grid(a)
            self.b = st.to_grid(b)
            self.force = lambda: st.force(self.u, self.f)
            self.passes = {"force (A+B+C fused)": self.force, "update": self._update_flat}
            self.info = {"grid": list(st.shape), "classes": int(st.C.shape[0]), "slabs": int(st.slabs.size - 1)}
        elif path == "rows":
            self.X = box.X
            self.indptr = box.indptr
            self.nbr = box.nbr
            self.kn = box.kn
            self.ks = box.ks
            self.vol = np.ascontiguousarray(box.vol)
            self.Ainv = np.zeros((n, 6))
            K.inverse_fit_matrices(box.X, box.indptr, box.nbr, self.Ainv)
            self.eps = np.zeros((n, 6))
            self.Q = np.zeros((n, 9))
            self.u, self.v, self.f, self.a, self.b = u, np.zeros(3 * n), np.zeros(3 * n), a, b
            u2 = self.u.reshape(-1, 3)
            f2 = self.f.reshape(-1, 3)
            self.passes = {
                "strain+normal": lambda: K.strain_and_normal_forces(
                    u2, self.X, self.indptr, self.nbr, self.kn, self.Ainv, self.eps, f2
                ),
                "shear": lambda: K.shear_stress_pass(
                    self.eps, self.X, self.indptr, self.nbr, self.ks, self.vol, self.Ainv, self.Q
                ),
                "force": lambda: K.add_shear_forces(self.Q, self.X, self.indptr, self.nbr, f2),
                "update": self._update_flat,
            }

            def force():
                for k in ("strain+normal", "shear", "force"):
                    self.passes[k]()

            self.force = force
            self.info = {}
        else:
            raise ValueError(f"unknown path {path!r}; known: {', '.join(PATHS)}")
        self.setup_s = time.perf_counter() - t0

    def _update_flat(self):
        """v = a v + b f; u += dt v on the flat dofs (stencil: the flattened grid fields, a = b = 0
        on ghost cells keeps them 0)."""
        from dlsm_plugin.solver.kernels import central_difference_update

        central_difference_update(
            self.u.reshape(-1), self.v.reshape(-1), self.f.reshape(-1), self.a.reshape(-1), self.b.reshape(-1), self.dt
        )

    def step(self):
        self.force()
        self._update_flat()


def measure_path(path: str, box: BoxArrays, threads=(1, 2), repeats: int = 11) -> dict:
    """Steps/s and per-pass medians of one path for each thread count (same process).

    A triad on 3 arrays of 3n doubles is timed right before and right after each thread count's
    steps (the machine may be shared), and the step's model traffic is given as a fraction of it.
    """
    import numba

    s = _Step(path, box)
    s.step()  # compile / warm
    out: dict[str, Any] = {
        "path": path,
        "setup_s": s.setup_s,
        "plan": s.info,
        "threads": {},
        "bytes_per_particle_step_model": BYTES_PER_PARTICLE[path],
    }
    nmax = numba.config.NUMBA_NUM_THREADS
    for t in threads:
        if t > nmax:
            continue
        numba.set_num_threads(t)
        bw0 = triad_bandwidth(3 * box.n)
        step = _timeit(s.step, repeats)
        passes = {k: _timeit(fn, repeats)["median_s"] for k, fn in s.passes.items()}
        bw1 = triad_bandwidth(3 * box.n)
        gbs_triad = 0.5 * (bw0["GB_per_s"] + bw1["GB_per_s"])
        rate = box.n / step["median_s"]
        gbs = rate * BYTES_PER_PARTICLE[path] / 1e9
        out["threads"][str(t)] = {
            "step_median_s": step["median_s"],
            "step_min_s": step["min_s"],
            "particle_steps_per_s": rate,
            "particle_steps_per_s_best": box.n / step["min_s"],
            "pass_median_s": passes,
            "triad_GB_per_s": [bw0["GB_per_s"], bw1["GB_per_s"]],
            "model_GB_per_s": gbs,
            "fraction_of_triad": gbs / gbs_triad,
            "bandwidth_limit_particle_steps_per_s": gbs_triad * 1e9 / BYTES_PER_PARTICLE[path],
        }
    numba.set_num_threads(nmax)
    ts = sorted(out["threads"], key=int)
    if len(ts) > 1:
        out["scaling"] = out["threads"][ts[-1]]["particle_steps_per_s"] / out["threads"][ts[0]]["particle_steps_per_s"]
    return out


_COMPILE_SNIPPET = r"""
import json, os, sys, time
t0 = time.perf_counter()
import numpy as np
from dlsm_plugin.validation import bench
from dlsm_plugin.bonds.dlsm import kernels
t1 = time.perf_counter()
box = bench.box_arrays((6, 5, 4))
res = {"import_s": t1 - t0}
for path in sys.argv[1].split(","):
    t = time.perf_counter()
    s = bench._Step(path, box)
    s.step()
    res[path] = time.perf_counter() - t
print(json.dumps(res))
"""


def compile_times(paths) -> dict:
    """Cold (empty NUMBA_CACHE_DIR) and cached start of each path, in fresh subprocesses."""
    with tempfile.TemporaryDirectory(prefix="dlsm-numba-cache-") as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        env.setdefault("NUMBA_THREADING_LAYER", "omp")
        out = {}
        for label in ("cold", "cached"):
            r = subprocess.run(
                [sys.executable, "-c", _COMPILE_SNIPPET, ",".join(paths)],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            out[label] = json.loads(r.stdout.strip().splitlines()[-1])
    return {p: {"cold_s": out["cold"][p], "cached_s": out["cached"][p]} for p in paths} | {
        "import_s": {"cold": out["cold"]["import_s"], "cached": out["cached"]["import_s"]}
    }


def run_bench(
    n_particles: int = 1_000_000,
    paths=("csr",),
    threads=(1, 2),
    repeats: int = 11,
    compile_check: bool = True,
    d: float = 1e-3,
) -> dict:
    """The whole benchmark as one JSON-able dict (see module docstring)."""
    import numba

    paths = tuple(paths)
    shape = box_shape(n_particles)
    t = time.perf_counter()
    box = box_arrays(shape, d=d)
    build_s = time.perf_counter() - t
    res = {
        "n_particles": box.n,
        "box": list(shape),
        "dtype": "float64",
        "build_s": build_s,
        "machine": _machine(),
        "numba_threads_max": numba.config.NUMBA_NUM_THREADS,
    }
    res["paths"] = {}
    for p in paths:
        res["paths"][p] = measure_path(p, box, threads=threads, repeats=repeats)
    res["triad"] = {
        t_: {
            "array_MB": 8 * 3 * box.n / 1e6,
            "GB_per_s": float(
                np.median([g for r in res["paths"].values() for g in r["threads"][t_]["triad_GB_per_s"]])
            ),
        }
        for t_ in res["paths"][paths[0]]["threads"]
    }
    if compile_check:
        res["compile"] = compile_times(paths)
    main = res["paths"][paths[0]]
    tmax = max(main["threads"], key=int)
    res["path"] = paths[0]
    res["threads"] = [int(t_) for t_ in main["threads"]]
    res["particle_steps_per_s"] = main["threads"][tmax]["particle_steps_per_s"]
    res["pass_median_s"] = main["threads"][tmax]["pass_median_s"]
    res["fraction_of_triad"] = main["threads"][tmax]["fraction_of_triad"]
    return res


__all__ = [
    "BYTES_PER_PARTICLE",
    "BoxArrays",
    "PATHS",
    "box_arrays",
    "box_shape",
    "compile_times",
    "measure_path",
    "run_bench",
    "triad_bandwidth",
]
