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
A joint probe (``joint = "<name>"``) reads the joint's cut bonds in the particle region as in the
particle model (:func:`dlsm_plugin.solver.probes.build_joint_probes`: area-weighted means of the
state of the last force evaluation, at u[n]; under MPI a sum over the ranks).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from dlsm_plugin.errors import SceneError
from dlsm_plugin.solver.probes import ParticleProbes, ProbeSet, build_joint_probes, build_probes

if TYPE_CHECKING:
    from .interface import CoupledRegion


@dataclass
class CoupledProbes:
    """Probe operators on the coupled unknowns (:class:`dlsm_plugin.solver.model.Probes`).

    A probe is ``W @ u_particles + F @ u_nodes``: W (3 k, 3 n_p) on every particle's displacement
    (interface particles from N u_nodes, :meth:`CoupledRegion.particle_displacement`), F (3 k,
    n_dof_ghosted) on the FE dofs with their ghosts (:meth:`coupling.fem.FEMRegion.ghosted`).
    Under MPI each rank holds the rows of what it owns (its particles, the cells it reads) and the
    values are sums over the ranks (one allreduce per sample)."""

    names: list[str]
    W: sp.csr_matrix  # (3 k, 3 n_p): the particle probes (weights of owned particles)
    F: sp.csr_matrix  # (3 k, n_dof_ghosted): the FE probes
    particle_idx: list[np.ndarray]  # per probe: particles whose stress is averaged (or empty)
    particle_w: list[np.ndarray]
    fem_probes: np.ndarray  # indices of the probes in the FEM region
    S_fem: sp.csr_matrix | None  # (6 k_fem, n_dof_ghosted): their stress operators, stacked
    region: CoupledRegion | None = None
    initial_stress: np.ndarray | None = None  # (6,) [initial_stress]: added to the FE stress (as the particles')
    joints: ParticleProbes | None = None  # the joint probes, on the particle region (recorded after the others)

    @property
    def joint_names(self) -> list[str]:
        """The joint probes' names (the ``joint`` group of probes.h5)."""
        return [] if self.joints is None else self.joints.joint_names

    @property
    def P(self) -> sp.csr_matrix:
        """The probes as one operator on z (3 k, n_dof): one rank only."""
        assert self.region is not None  # build_coupled_probes gives it
        r = self.region
        fem = self.region.fem_rows(self.F) if r.n_p3 else sp.csr_matrix(self.F)
        return (self.W @ r.particle_operator() + fem).tocsr() if r.n_p3 else fem

    def _local(self, z: np.ndarray) -> np.ndarray:
        """This rank's share of the probes' values of z (3 k,): collective (ghosts are filled)."""
        assert self.region is not None  # build_coupled_probes gives it
        r = self.region
        out = self.F @ r.fem.ghosted(r.fem_part(z))
        if r.n_p3:
            out += self.W @ r.particle_displacement(z)
        return out

    def _summed(self, x: np.ndarray) -> np.ndarray:
        """x summed over the ranks (x itself on one rank)."""
        ranks = self.region.ranks if self.region is not None else None
        return ranks.sum(x) if ranks is not None and ranks.distributed else x

    def _with_initial(self, stress: np.ndarray) -> np.ndarray:
        """The FE probes' stress plus [initial_stress] (added once, after the sum over the ranks)."""
        if self.initial_stress is not None and self.fem_probes.size:
            stress[self.fem_probes] += self.initial_stress
        return stress

    def take(self, u: np.ndarray, v: np.ndarray):
        k = len(self.names)
        both = self._summed(np.concatenate([self._local(u), self._local(v), self._stress(u).ravel()]))
        taken = both[: 3 * k].reshape(k, 3), both[3 * k : 6 * k], self._with_initial(both[6 * k :].reshape(k, 6))
        return taken if self.joints is None else (*taken, self.joints.joint_values())

    def sample(self, taken, v_after: np.ndarray):
        disp, v_before, stress = taken[:3]
        v = self._summed(self._local(v_after))
        return (disp, (0.5 * (v_before + v)).reshape(len(self.names), 3), stress, *taken[3:])

    def stress(self, z: np.ndarray) -> np.ndarray:
        """(k, 6) stress at u[n]: FE stress operators (plus [initial_stress]), particle stress of
        the last force evaluation (summed over the ranks)."""
        return self._with_initial(self._summed(self._stress(z)))

    def _stress(self, z: np.ndarray) -> np.ndarray:
        out = np.zeros((len(self.names), 6))
        assert self.region is not None  # build_coupled_probes gives it
        if self.S_fem is not None:
            out[self.fem_probes] = (self.S_fem @ self.region.fem.ghosted(self.region.fem_part(z))).reshape(-1, 6)
        for i, idx in enumerate(self.particle_idx):
            if idx.size:
                out[i] = self.particle_w[i] @ self.region.particles.stress(idx)
        return out


def _plane_points(fem, point: np.ndarray, axis: int) -> np.ndarray:
    """The nodes of the node plane nearest to ``point`` along ``axis`` (of every rank, in rank
    order), moved onto the point's plane."""
    from mpi4py import MPI

    comm = fem.comm
    x = fem.node_coordinates
    dist = np.abs(x[:, axis] - point[axis])
    near = (float(dist.min()), float(x[np.argmin(dist), axis])) if dist.size else (np.inf, np.inf)
    value = min(comm.allgather(near))[1]  # the nearest plane (ties: the lower one), on every rank
    span = comm.allreduce(float(np.ptp(x, axis=0).max()) if x.size else 0.0, op=MPI.MAX)
    pts = x[np.abs(x[:, axis] - value) <= 1e-8 * span].copy()
    pts = np.concatenate(comm.allgather(pts)) if comm.size > 1 else pts
    pts[:, axis] = point[axis]
    return pts


def _joint_probes(model, probes, joint_names) -> ParticleProbes | None:
    """The joint probes (``probe.joint``) on the particle region, or None without any."""
    if not probes:
        return None
    if model.particles is None:
        raise SceneError("probes.joint", probes[0].joint, "the model has no particle region (its joints cut no bond)")
    js = build_joint_probes(model.particles, probes, joint_names)
    return ParticleProbes(model.particles, ProbeSet([], [], []), js)


def build_coupled_probes(model, probes, axis: int, joint_names=()) -> CoupledProbes:
    """Resolve scene probes to operators on z (see the module docstring for the rules);
    ``model``: the :class:`coupling.model.CoupledModel`; ``joint_names``: the scene's joints in
    order (what a joint probe names)."""
    joints = _joint_probes(model, [p for p in probes if getattr(p, "joint", "")], joint_names)
    probes = [p for p in probes if not getattr(p, "joint", "")]
    region, fem = model.region, model.fem
    d = model.particles.lattice.diameter if model.particles is not None else None
    W, F, names, pidx, pw = [], [], [], [], []
    S: list[sp.csr_matrix | None] = []  # per probe: its FE stress operator (None: in the particles)
    no_fem = sp.csr_matrix((3, fem.n_dof_ghosted))
    no_particles = sp.csr_matrix((3, region.n_p3))
    for k, p in enumerate(probes):
        point = np.asarray(p.point, float)
        in_particles = False
        if model.particle_domain is not None:
            assert d is not None  # a particle domain comes with its particles
            in_particles = bool(model.particle_domain.contains(point[None, :], tol=1e-9 * d)[0])
        if in_particles:
            ps = build_probes(model.particles, [p], axis=axis)
            idx, w = ps.particles[0], ps.weights[0]
            W.append(region.particle_weights(idx, w))
            F.append(no_fem)
            pidx.append(idx)
            pw.append(w)
            S.append(None)
        else:
            if p.average == "plane":
                # the mean over the FE field on the plane through the point, sampled at the
                # in-plane positions of the nearest node plane (interpolated across elements)
                pts = _plane_points(fem, point, axis)
                op = _mean_rows(fem.probe_operator(pts), 3)
                Sk = _mean_rows(fem.stress_operator(pts), 6)
            else:
                try:
                    op = fem.probe_operator(point[None, :])
                except SceneError:
                    raise SceneError(f"probes[{k}].point", list(point), "lies in no region of the model") from None
                Sk = fem.stress_operator(point[None, :])
            W.append(no_particles)
            F.append(op)
            pidx.append(np.zeros(0, np.int64))
            pw.append(np.zeros(0))
            S.append(Sk)
        names.append(p.name)
    Wm = sp.vstack(W, format="csr") if W else sp.csr_matrix((0, region.n_p3))
    Fm = sp.vstack(F, format="csr") if F else sp.csr_matrix((0, fem.n_dof_ghosted))
    fem_probes = np.array([i for i, Sk in enumerate(S) if Sk is not None], dtype=np.int64)
    S_fem = sp.vstack([S[i] for i in fem_probes], format="csr") if fem_probes.size else None
    return CoupledProbes(names, Wm, Fm, pidx, pw, fem_probes, S_fem, region, model.initial_stress, joints)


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
        self.ranks = coupled.region.ranks  # MPI: each rank checkpoints its own part

    def __getattr__(self, name: str):
        if name in ("particles", "fem", "spec", "particle_domain", "fem_mesh", "build_times"):
            return getattr(self.__dict__["coupled"], name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def n_particles(self) -> int:
        """Owned particles, over every rank."""
        return int(self.ranks.sum(self.region.n_owned_particles))

    def begin(self) -> None:
        """A run starts: the time spent in each region is counted from here."""
        self.region.time_particles = self.region.time_fem = 0.0

    def probes(self, probes, axis: int) -> CoupledProbes:
        return build_coupled_probes(self.coupled, probes, axis, [jt.name for jt in self.scene.joints])

    def field_writer(self, out: Path, fields, every: int, state: dict | None = None):
        from .output import CoupledFieldWriter

        return CoupledFieldWriter(self.region, out, every, fields, engine=self.spec.engine, state=state)

    def summary(self, wall: float, steps_run: int, fields: dict) -> dict:
        region, ranks = self.region, self.ranks
        s = region.summary()
        p = self.particles
        paper = int(np.count_nonzero(p.paper_particle[: p.n_owned])) if p is not None else 0
        s.update(
            {
                "coupled": True,
                "time_particles_s": float(ranks.max(region.time_particles)),  # the slowest rank's
                "time_fem_s": float(ranks.max(region.time_fem)),
                "build_times_s": dict(self.build_times),
                "fem_node_steps_per_s": s["n_fem_nodes"] * steps_run / wall if wall > 0 else float("nan"),
                **self.spec.summary(),
                "alpha": p.alpha if p is not None else None,
                "shear": p.shear if p is not None else None,
                "paper_particles": int(ranks.sum(paper)),
                "fields": dict(fields),  # the field writer's files, relative to the run folder
            }
        )
        return s


__all__ = ["CoupledProbes", "CoupledRunModel", "build_coupled_probes"]
