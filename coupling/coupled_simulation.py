"""Run a scene with a ``[fem]`` section: the coupled counterpart of :class:`dlsm_plugin.solver.simulation.Simulation`.

``dlsm_plugin.solver.simulation.Simulation(scene)`` returns a :class:`CoupledSimulation` when ``scene.fem``
is set, so ``dlsm run``, :func:`dlsm_plugin.solver.simulation.run_scene` and ``write_run`` work unchanged:
probes.h5 has the same layout, summary.json reports both regions (sizes and time in each), and
the field output (``[output] fields_every``) goes to ``out/fields`` (FEM: dolfinx VTX/XDMF,
particles: VTU + PVD). Checkpoints and ``--resume`` are not available for coupled scenes yet.

Probes: a point in the particle region (its closure, so also on the interface) reads the nearest
particle or, for ``average = "plane"``, the volume-weighted particle plane (as in the particle
model); a point inside the FEM region reads the FE interpolant at the point or the mean over the
nearest node plane. Velocities are recorded at whole steps, v[n] = (v[n-1/2] + v[n+1/2]) / 2.
"""

from __future__ import annotations

import logging
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from dlsm_plugin import __version__
from dlsm_plugin.errors import SceneError
from dlsm_plugin.solver.integrator import CentralDifference
from dlsm_plugin.solver.probes import build_probes
from dlsm_plugin.solver.run_guard import finite_records
from dlsm_plugin.solver.simulation import RunResult, StepLoop, choose_step

from .model import CoupledModel, build_coupled

log = logging.getLogger(__name__)


@dataclass
class CoupledRunResult(RunResult):
    """:class:`dlsm_plugin.solver.simulation.RunResult` plus the coupled model."""

    model: CoupledModel | None = field(default=None, repr=False)


@dataclass
class CoupledProbes:
    """Probe operators on the coupled unknowns."""

    names: list[str]
    P: sp.csr_matrix                # (3 k, n_dof): displacement (or velocity) of each probe
    particle_idx: list[np.ndarray]  # per probe: particles whose stress is averaged (or empty)
    particle_w: list[np.ndarray]
    fem_probes: np.ndarray          # indices of the probes in the FEM region
    S_fem: sp.csr_matrix | None     # (6 k_fem, 3 n_nodes): their stress operators, stacked


def build_coupled_probes(model: CoupledModel, probes, axis: int) -> CoupledProbes:
    """Resolve scene probes to operators on z (see the module docstring for the rules)."""
    region, fem = model.region, model.fem
    d = model.particles.lattice.diameter if model.particles is not None else None
    rows, names, pidx, pw, S = [], [], [], [], []
    nodes_axis = fem.node_coordinates[:, axis]
    for k, p in enumerate(probes):
        point = np.asarray(p.point, float)
        in_particles = (model.particle_domain is not None
                        and bool(model.particle_domain.contains(point[None, :], tol=1e-9 * d)[0]))
        if in_particles:
            ps = build_probes(model.particles, [p], axis=axis)
            idx, w = ps.particles[0], ps.weights[0]
            rows.append(region.particle_rows(idx, w))
            pidx.append(idx)
            pw.append(w)
            S.append(None)
        else:
            if p.average == "plane":
                # the mean over the FE field on the plane through the point, sampled at the
                # in-plane positions of the nearest node plane (interpolated across elements)
                value = float(nodes_axis[np.argmin(np.abs(nodes_axis - point[axis]))])
                tol = 1e-8 * np.ptp(fem.node_coordinates, axis=0).max()
                pts = fem.node_coordinates[np.abs(nodes_axis - value) <= tol].copy()
                pts[:, axis] = point[axis]
                op = _mean_rows(fem.probe_operator(pts), 3)
                Sk = _mean_rows(fem.stress_operator(pts), 6)
            else:
                try:
                    op = fem.probe_operator(point[None, :])
                except SceneError:
                    raise SceneError(f"probes[{k}].point", list(point), "lies in no region of the model") from None
                Sk = fem.stress_operator(point[None, :])
            rows.append(region.fem_rows(op))
            pidx.append(np.zeros(0, np.int64))
            pw.append(np.zeros(0))
            S.append(Sk)
        names.append(p.name)
    P = sp.vstack(rows, format="csr") if rows else sp.csr_matrix((0, region.n_dof))
    fem_probes = np.array([i for i, Sk in enumerate(S) if Sk is not None], dtype=np.int64)
    S_fem = sp.vstack([S[i] for i in fem_probes], format="csr") if fem_probes.size else None
    return CoupledProbes(names, P, pidx, pw, fem_probes, S_fem)


def _mean_rows(A: sp.csr_matrix, block: int) -> sp.csr_matrix:
    """(block, n): the mean of the row blocks of A (rows k, k + block, ... averaged)."""
    m = A.shape[0] // block
    W = sp.csr_matrix((np.full(A.shape[0], 1.0 / m), (np.tile(np.arange(block), m), np.arange(A.shape[0]))),
                      shape=(block, A.shape[0]))
    return (W @ A).tocsr()


class CoupledSimulation:
    """A ``[fem]`` scene's coupled model, integrator and probes; :meth:`run` to ``time.duration``.

    Attributes mirror :class:`dlsm_plugin.solver.simulation.Simulation`: ``region`` (the
    :class:`coupling.interface.CoupledRegion`), ``dt``, ``dt_critical``, ``n_steps``,
    ``integrator``; plus ``model`` (:class:`coupling.model.CoupledModel`).
    """

    def __init__(self, scene, region=None):
        if region is not None:
            raise SceneError("region", type(region).__name__, "a [fem] scene builds its own coupled region")
        self.scene = scene
        t0 = _time.perf_counter()
        self.model = build_coupled(scene)
        self.region = self.model.region
        self.build_time = _time.perf_counter() - t0
        t0 = _time.perf_counter()
        self.dt_critical = self.region.stable_dt()
        self.dt_time = _time.perf_counter() - t0
        self.dt, self.n_steps = choose_step(scene.time, self.dt_critical, "this coupled model")
        from dlsm_plugin.solver.memory import check_fits, estimate_run_memory

        # the exact step count is known now: refuse probe records that cannot be held (before run())
        check_fits(estimate_run_memory(scene, self.n_steps, self.region.n_particles, built=True))
        axis = scene.source.axis() if scene.source is not None else 1
        self.probes = build_coupled_probes(self.model, scene.probes, axis)
        self.integrator = CentralDifference(self.region, self.dt)

    def restore(self, path) -> None:
        raise SceneError("--resume", str(path), "checkpoints are not available for coupled [fem] scenes yet")

    def run(self, progress: bool | None = None, out: str | Path | None = None,
            stop_after_steps: int | None = None, handle_signals: bool = False) -> CoupledRunResult:
        """Advance to the scene's duration (arguments as :meth:`dlsm_plugin.solver.simulation.Simulation.run`).

        With ``out`` and ``[output] fields_every``, both regions' fields go to ``out/fields``
        (:class:`coupling.output.CoupledFieldWriter`). A stop (signal or ``stop_after_steps``)
        flushes the probes so far; coupled runs write no checkpoint. A run that goes wrong
        (:mod:`dlsm_plugin.solver.run_guard`) stops there with ``result.failure`` set (particle or FE node).
        """
        scene, integ, region, pr = self.scene, self.integrator, self.region, self.probes
        every = scene.time.record_every
        n_rec = self.n_steps // every + 1
        k = len(pr.names)
        t_rec = np.zeros(n_rec)
        U = np.zeros((n_rec, k, 3))
        V = np.zeros((n_rec, k, 3))
        Sig = np.zeros((n_rec, k, 6))
        writer = None
        if out is not None and scene.output.fields_every > 0:
            from .output import CoupledFieldWriter

            writer = CoupledFieldWriter(region, Path(out) / "fields", scene.output.fields_every,
                                        scene.output.fields, engine=self.model.spec.engine)
        first = integ.step_index
        region.time_particles = region.time_fem = 0.0
        count = 0
        loop = StepLoop(integ, self.n_steps, stop_after_steps, handle_signals, progress,
                        lambda n_done, elapsed: _progress(n_done, self.n_steps, elapsed),
                        dt_critical=self.dt_critical)
        try:
            with loop:
                for n in loop:
                    # every output at t = n dt has u[n] and v[n] = (v[n-1/2] + v[n+1/2]) / 2
                    snap = writer is not None and writer.due(n)
                    if snap:
                        u_n, v_before = integ.u.copy(), integ.v.copy()
                    if n % every == 0 and count < n_rec:
                        U[count] = (pr.P @ integ.u).reshape(k, 3)
                        v_b = pr.P @ integ.v
                        Sig[count] = self._stress(integ.u)
                        integ.advance()
                        t_rec[count] = n * self.dt
                        V[count] = (0.5 * (v_b + pr.P @ integ.v)).reshape(k, 3)
                        count += 1
                    else:
                        integ.advance()
                    if snap:
                        writer.maybe_write(n, n * self.dt, u_n, 0.5 * (v_before + integ.v))
        finally:
            paths = writer.close() if writer is not None else {}
        wall = _time.perf_counter() - loop.t_start
        if loop.show:
            sys.stderr.write("\n")
        if loop.failure is not None:
            count = finite_records(count, U, V, Sig)
            log.info("%s", loop.failure.message())
        probes = {name: {"velocity": V[:count, i], "displacement": U[:count, i], "stress": Sig[:count, i]}
                  for i, name in enumerate(pr.names)}
        summary = self._summary(wall, integ.step_index - first,
                                {key: f"fields/{Path(v).name}" for key, v in paths.items()})
        summary["completed"] = not loop.interrupted and loop.failure is None and integ.step_index >= self.n_steps
        summary["steps_done"] = integ.step_index
        if loop.failure is not None:
            summary["failure"] = loop.failure.as_dict()
        return CoupledRunResult(t_rec[:count].copy(), probes, summary, region, loop.interrupted, loop.signum,
                                loop.failure, model=self.model)

    def _stress(self, z: np.ndarray) -> np.ndarray:
        pr, region = self.probes, self.region
        out = np.zeros((len(pr.names), 6))
        if pr.S_fem is not None:
            out[pr.fem_probes] = (pr.S_fem @ region.fem_part(z)).reshape(-1, 6)
        for i, idx in enumerate(pr.particle_idx):
            if idx.size:
                out[i] = pr.particle_w[i] @ region.particles.stress(idx)
        return out

    def _summary(self, wall: float, steps_run: int, paths: dict) -> dict:
        region, steps = self.region, self.n_steps
        s = region.summary()
        p = self.model.particles
        s.update({
            "dlsm_plugin_version": __version__,
            "coupled": True,
            "dt": self.dt,
            "dt_critical": self.dt_critical,
            "n_steps": steps,
            "duration": steps * self.dt,
            "wall_time_s": wall,
            "time_particles_s": region.time_particles,
            "time_fem_s": region.time_fem,
            "build_time_s": self.build_time,
            "build_times_s": dict(self.model.build_times),
            "dt_estimate_time_s": self.dt_time,
            "particle_steps_per_s": region.n_particles * steps_run / wall if wall > 0 else float("nan"),
            "fem_node_steps_per_s": region.n_nodes * steps_run / wall if wall > 0 else float("nan"),
            "diameter": self.scene.diameter,
            "fem_h": list(self.model.spec.h),
            "fem_cell": self.model.spec.cell,
            "fem_regions": [[list(b.lo), list(b.hi)] for b in self.model.spec.regions],
            "alpha": p.alpha if p is not None else None,
            "shear": p.shear if p is not None else None,
            "paper_particles": int(np.count_nonzero(p.paper_particle[: p.n_owned])) if p is not None else 0,
            "fields": paths,
        })
        return s


def _progress(n, total, elapsed):
    rate = n / elapsed if elapsed > 0 else 0.0
    sys.stderr.write(f"\r{n}/{total} steps  {rate:,.0f} steps/s")
    sys.stderr.flush()
