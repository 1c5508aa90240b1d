"""The coupled FEM-DLSM model of a ``[fem]`` scene as a run model (:class:`dlsm_plugin.solver.model.Model`).

``dlsm_plugin.solver.simulation.Simulation`` runs it like the particle model (the ``coupled``
entry of ``dlsm_plugin.regions``, selected by the ``[fem]`` section): probes.h5 has the same
layout, summary.json reports both regions (sizes and time in each), the field output
(``[output] fields_every``) is :class:`coupling.output.CoupledFieldWriter`'s, and checkpoints
and ``--resume`` work as for particle scenes.

Probes: a point in the particle region (its closure, so also on the interface) reads the nearest
particle or, for ``average = "plane"``, the volume-weighted particle plane (as in the particle
model); a point inside the FEM region reads the FE interpolant at the point or the mean over the
nearest node plane. Velocities are recorded at whole steps, v[n] = (v[n-1/2] + v[n+1/2]) / 2.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from dlsm_plugin.errors import SceneError
from dlsm_plugin.solver.probes import build_probes

if TYPE_CHECKING:
    from .interface import CoupledRegion


@dataclass
class CoupledProbes:
    """Probe operators on the coupled unknowns (:class:`dlsm_plugin.solver.model.Probes`)."""

    names: list[str]
    P: sp.csr_matrix  # (3 k, n_dof): displacement (or velocity) of each probe
    particle_idx: list[np.ndarray]  # per probe: particles whose stress is averaged (or empty)
    particle_w: list[np.ndarray]
    fem_probes: np.ndarray  # indices of the probes in the FEM region
    S_fem: sp.csr_matrix | None  # (6 k_fem, 3 n_nodes): their stress operators, stacked
    region: CoupledRegion | None = None
    initial_stress: np.ndarray | None = None  # (6,) [initial_stress]: added to the FE stress (as the particles')

    def take(self, u: np.ndarray, v: np.ndarray):
        k = len(self.names)
        return (self.P @ u).reshape(k, 3), self.P @ v, self.stress(u)

    def sample(self, taken, v_after: np.ndarray):
        disp, v_before, stress = taken
        return disp, (0.5 * (v_before + self.P @ v_after)).reshape(len(self.names), 3), stress

    def stress(self, z: np.ndarray) -> np.ndarray:
        """(k, 6) stress at u[n]: FE stress operators, particle stress of the last force evaluation."""
        out = np.zeros((len(self.names), 6))
        assert self.region is not None  # build_coupled_probes gives it
        if self.S_fem is not None:
            out[self.fem_probes] = (self.S_fem @ self.region.fem_part(z)).reshape(-1, 6)
            if self.initial_stress is not None:
                out[self.fem_probes] += self.initial_stress
        for i, idx in enumerate(self.particle_idx):
            if idx.size:
                out[i] = self.particle_w[i] @ self.region.particles.stress(idx)
        return out


def build_coupled_probes(model, probes, axis: int) -> CoupledProbes:
    """Resolve scene probes to operators on z (see the module docstring for the rules);
    ``model``: the :class:`coupling.model.CoupledModel`."""
    region, fem = model.region, model.fem
    d = model.particles.lattice.diameter if model.particles is not None else None
    rows, names, pidx, pw = [], [], [], []
    S: list[sp.csr_matrix | None] = []  # per probe: its FE stress operator (None: in the particles)
    nodes_axis = fem.node_coordinates[:, axis]
    for k, p in enumerate(probes):
        point = np.asarray(p.point, float)
        in_particles = False
        if model.particle_domain is not None:
            assert d is not None  # a particle domain comes with its particles
            in_particles = bool(model.particle_domain.contains(point[None, :], tol=1e-9 * d)[0])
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
    return CoupledProbes(names, P, pidx, pw, fem_probes, S_fem, region, model.initial_stress)


def _mean_rows(A: sp.csr_matrix, block: int) -> sp.csr_matrix:
    """(block, n): the mean of the row blocks of A (rows k, k + block, ... averaged)."""
    m = A.shape[0] // block
    W = sp.csr_matrix(
        (np.full(A.shape[0], 1.0 / m), (np.tile(np.arange(block), m), np.arange(A.shape[0]))), shape=(block, A.shape[0])
    )
    return (W @ A).tocsr()


class CoupledRunModel:
    """A ``[fem]`` scene's :class:`coupling.model.CoupledModel` (``coupled``, built in
    ``build_time`` s by :func:`coupling.model.build_coupled_model`) for the one run loop.

    ``particles``, ``fem``, ``spec``, ``particle_domain``, ``fem_mesh`` and ``build_times`` are
    the coupled model's.
    """

    name = "coupled"
    what = "this coupled model"

    def __init__(self, scene, coupled, build_time: float = 0.0):
        self.scene, self.coupled, self.build_time = scene, coupled, float(build_time)
        self.region = coupled.region

    def __getattr__(self, name: str):
        if name in ("particles", "fem", "spec", "particle_domain", "fem_mesh", "build_times"):
            return getattr(self.__dict__["coupled"], name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def n_particles(self) -> int:
        return int(self.region.n_particles)

    def begin(self) -> None:
        """A run starts: the time spent in each region is counted from here."""
        self.region.time_particles = self.region.time_fem = 0.0

    def probes(self, probes, axis: int) -> CoupledProbes:
        return build_coupled_probes(self.coupled, probes, axis)

    def field_writer(self, out: Path, fields, every: int, state: dict | None = None):
        from .output import CoupledFieldWriter

        return CoupledFieldWriter(self.region, out, every, fields, engine=self.spec.engine, state=state)

    def summary(self, wall: float, steps_run: int, fields: dict) -> dict:
        region = self.region
        s = region.summary()
        p = self.particles
        s.update(
            {
                "coupled": True,
                "time_particles_s": region.time_particles,
                "time_fem_s": region.time_fem,
                "build_times_s": dict(self.build_times),
                "fem_node_steps_per_s": region.n_nodes * steps_run / wall if wall > 0 else float("nan"),
                **self.spec.summary(),
                "alpha": p.alpha if p is not None else None,
                "shear": p.shear if p is not None else None,
                "paper_particles": int(np.count_nonzero(p.paper_particle[: p.n_owned])) if p is not None else 0,
                "fields": dict(fields),  # the field writer's files, relative to the run folder
            }
        )
        return s


__all__ = ["CoupledProbes", "CoupledRunModel", "build_coupled_probes"]
