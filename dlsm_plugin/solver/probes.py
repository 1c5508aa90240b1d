"""Probes: time histories of velocity, displacement and stress at named points.

A probe is either the particle nearest to its point, or the volume-weighted average over the
lattice plane through the point normal to the source direction (all particles within d/2 of
that plane), which removes lattice-scale noise across a column.

Velocities are recorded at whole steps, v[n] = (v[n-1/2] + v[n+1/2]) / 2, beside u[n] and the
stress from the strain at u[n], so all three share the time t[n] = n dt.

A joint probe (``[[probes]] joint = "<name>"``) records its joint's state at u[n] instead: the
mean over its cut bonds, weighted by their shares of the joint area, of the closure, slip,
normal stress, shear traction and dissipated energy (:data:`JOINT_QUANTITIES`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dlsm_plugin.errors import SceneError
from dlsm_plugin.ranks import SERIAL

#: what a joint probe records: name -> columns of the joint state (joints.stateful.STATE_COLUMNS)
JOINT_QUANTITIES = {
    "closure": slice(0, 1),
    "slip": slice(1, 4),
    "normal_stress": slice(4, 5),
    "shear_stress": slice(5, 8),
    "dissipated": slice(8, 9),
}


@dataclass
class ProbeSet:
    names: list[str]
    particles: list[np.ndarray]  # per probe, particle indices
    weights: list[np.ndarray]  # per probe, weights summing to 1

    @property
    def all_particles(self) -> np.ndarray:
        return np.concatenate(self.particles) if self.particles else np.zeros(0, np.int64)


@dataclass
class JointProbeSet:
    """Joint probes: per probe the rows of its joint's state-group entries (owned rows) and their
    area weights (normalised over the ranks), flat: probe q has entries ptr[q]:ptr[q+1]."""

    names: list[str]
    ptr: np.ndarray  # (k + 1,) int64
    group: np.ndarray  # (e,) int64 state group of each entry
    rows: np.ndarray  # (e,) int64 row in the group
    weights: np.ndarray  # (e,) float64

    @property
    def probe_of(self) -> np.ndarray:
        return np.repeat(np.arange(len(self.names), dtype=np.int64), np.diff(self.ptr))


def build_joint_probes(region, probes, joint_names) -> JointProbeSet:
    """Resolve joint probes (``probe.joint``: a name in ``joint_names``, the scene's joints in
    order) to their joints' state entries in ``region.pairs``."""
    ranks = getattr(region, "ranks", SERIAL)
    names, ptr, group, rows, weights = [], [0], [], [], []
    for p in probes:
        parts = region.pairs.probe_rows(list(joint_names).index(p.joint), region.n_owned)
        w = np.concatenate([a for _, _, a in parts]) if parts else np.zeros(0)
        total = float(ranks.sum(float(w.sum())))
        if total <= 0.0:
            raise SceneError("probes.joint", p.joint, "the joint cuts no bond with state in this model")
        names.append(p.name)
        group += [np.full(r.size, k, np.int64) for k, r, _ in parts]
        rows += [r for _, r, _ in parts]
        weights.append(w / total)
        ptr.append(ptr[-1] + w.size)
    cat = lambda xs, dt: np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt)  # noqa: E731
    return JointProbeSet(
        names, np.array(ptr, np.int64), cat(group, np.int64), cat(rows, np.int64), cat(weights, np.float64)
    )


def build_probes(region, probes, axis: int = 1) -> ProbeSet:
    """Resolve scene probes to particle sets; ``axis`` is the plane normal for plane averages.

    Under MPI (``region.ranks``) each rank keeps the probed particles it owns: a plane's weights
    are normalised over all ranks, a nearest particle is the one-rank choice (ties: the first in
    the one-rank Morton order) and lies on one rank; the probe values are then sums over ranks."""
    X = region.X[: region.n_owned]
    d = region.lattice.diameter
    ranks = getattr(region, "ranks", SERIAL)
    names, parts, weights = [], [], []
    for k, p in enumerate(probes):
        point = np.asarray(p.point, float)
        if p.average == "plane":
            idx = np.flatnonzero(np.abs(X[:, axis] - point[axis]) < 0.5 * d * (1 - 1e-9))
            if ranks.sum(idx.size) == 0:  # plane between lattice planes: take the nearest one
                gap = np.abs(X[:, axis] - point[axis])
                j = int(np.argmin(gap)) if gap.size else -1
                near = (float(gap[j]), float(X[j, axis])) if j >= 0 else (np.inf, np.inf)
                y = min(ranks.gather(near) or [near]) if ranks.distributed else near
                y = ranks.bcast(y)[1]
                idx = np.flatnonzero(np.abs(X[:, axis] - y) < 1e-9 * d)
            w = region.lattice.volume[idx]
            total = float(ranks.sum(float(w.sum()))) if ranks.distributed else w.sum()
        else:
            idx = _nearest(region, X, point, ranks)
            w, total = np.ones(idx.size), 1.0
        if ranks.sum(idx.size) == 0:
            raise SceneError(f"probes[{k}].point", list(point), "no particle near this point")
        names.append(p.name)
        parts.append(idx)
        weights.append(w / total)
    return ProbeSet(names, parts, weights)


def _nearest(region, X: np.ndarray, point: np.ndarray, ranks) -> np.ndarray:
    """The index of the owned particle nearest ``point`` (one-rank ``argmin``), or none on the
    ranks that do not own it."""
    d2 = np.einsum("ij,ij->i", X - point, X - point)
    if not ranks.distributed:
        return np.array([int(np.argmin(d2))])
    from dlsm_plugin.lattice.cubic import morton_keys

    gi = np.asarray(region.lattice.grid_index[: region.n_owned], np.int64)
    base = ranks.min(gi.min(axis=0) if gi.size else np.full(3, 2**40, np.int64))
    best = (np.inf, 0, ranks.rank, -1)
    if d2.size:
        tie = np.flatnonzero(d2 == d2.min())
        keys = morton_keys(gi[tie], base)
        j = int(tie[np.argmin(keys)])
        best = (float(d2[j]), int(keys.min()), ranks.rank, j)
    winner = ranks.bcast(min(ranks.gather(best) or [best]))
    return np.array([winner[3]]) if winner[2] == ranks.rank else np.zeros(0, np.int64)


class ParticleProbes:
    """The probe operator of a particle model (:class:`dlsm_plugin.solver.model.Probes`).

    ``take(u, v)`` before the update of step n keeps what a record needs from u[n], v[n-1/2] and
    the strain at u[n]; ``sample(taken, v)`` after it gives each probe's weighted displacement,
    velocity v[n] = (v[n-1/2] + v[n+1/2]) / 2 and stress.
    """

    def __init__(self, region, probe_set: ProbeSet, joints: JointProbeSet | None = None):
        self.region, self.set = region, probe_set
        self.names = list(probe_set.names)
        self.joints = joints if joints is not None and joints.names else None
        self.joint_names = [] if self.joints is None else list(self.joints.names)
        idx = probe_set.all_particles
        self._idx = idx
        # each probe's particles are one segment of idx: its weights, and where each segment starts
        self._w = np.concatenate(probe_set.weights) if probe_set.weights else np.zeros(0)
        sizes = [w.size for w in probe_set.weights]
        self._sizes = np.array(sizes, np.int64)
        self._starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64) if sizes else np.zeros(0, np.int64)

    def _sums(self, x: np.ndarray) -> np.ndarray:
        """(..., p, c): each probe's weighted sum over its rows of x (..., m, c), summed in row order
        (a segmented sum: the cost is that of the probed rows, whatever the number of probes);
        under MPI the ranks' partial sums added (every rank gets them)."""
        ranks = getattr(self.region, "ranks", SERIAL)
        if ranks.distributed:
            out = np.zeros((*x.shape[:-2], self._starts.size, x.shape[-1]))
            filled = self._sizes > 0
            if filled.any():
                out[..., filled, :] = np.add.reduceat(x * self._w[:, None], self._starts[filled], axis=-2)
            return ranks.sum(out)
        if self._starts.size == 0:
            return np.zeros((*x.shape[:-2], 0, x.shape[-1]))
        return np.add.reduceat(x * self._w[:, None], self._starts, axis=-2)

    def take(self, u: np.ndarray, v: np.ndarray):
        idx = self._idx
        taken = (self._sums(u.reshape(-1, 3)[idx]), v.reshape(-1, 3)[idx].copy(), self._sums(self.region.stress(idx)))
        return taken if self.joints is None else (*taken, self.joint_values())

    def sample(self, taken, v_after: np.ndarray):
        disp, v_before, stress = taken[:3]
        return (disp, self._sums(0.5 * (v_before + v_after.reshape(-1, 3)[self._idx])), stress, *taken[3:])

    def joint_values(self) -> np.ndarray:
        """(k, 9) the joint probes' area-weighted means of the shared joint state (module docstring),
        summed entry by entry in order (the fused path's sums), over the ranks under MPI."""
        js = self.joints
        assert js is not None
        out = np.zeros((len(js.names), 9))
        groups = self.region.pairs.groups
        q = js.probe_of
        for k, g in enumerate(groups):
            on = np.flatnonzero(js.group == k)
            if on.size:
                np.add.at(out, q[on], js.weights[on, None] * g.state[js.rows[on], :9])
        ranks = getattr(self.region, "ranks", SERIAL)
        return ranks.sum(out) if ranks.distributed else out

    @property
    def particles(self) -> np.ndarray:
        """The probed particles (caller indices), in the row order of :meth:`sample_rows`."""
        return self._idx

    def sample_rows(self, u: np.ndarray, v_before: np.ndarray, v_after: np.ndarray, eps: np.ndarray):
        """:meth:`take` then :meth:`sample` of R records at once from their probed rows (R, k, 3)
        of u[n], v[n-1/2], v[n+1/2] and strains (R, k, 6): the same operations, so the same floats
        (the segmented sums run record by record). Returns (R, p, 3), (R, p, 3), (R, p, 6)."""
        return (
            self._sums(u),
            self._sums(0.5 * (v_before + v_after)),
            self._sums(self.region.strain_stress(eps, self._idx)),
        )


class ProbeRecorder:
    """Probe histories every ``every`` steps in preallocated arrays (t, displacement, velocity, stress;
    ``joint``: the joint probes' state, (records, joint probes, 9), only with ``joint_names``)."""

    def __init__(self, names, n_records: int, joint_names=()):
        self.names = list(names)
        self.joint_names = list(joint_names)
        k = len(self.names)
        self.time = np.zeros(n_records)
        self.velocity = np.zeros((n_records, k, 3))
        self.displacement = np.zeros((n_records, k, 3))
        self.stress = np.zeros((n_records, k, 6))
        if self.joint_names:
            self.joint = np.zeros((n_records, len(self.joint_names), 9))
        self.count = 0

    def record(self, t, displacement, velocity, stress, joint=None):
        c = self.count
        if c >= self.time.shape[0]:
            return
        self.time[c] = t
        self.displacement[c] = displacement
        self.velocity[c] = velocity
        self.stress[c] = stress
        if joint is not None:
            self.joint[c] = joint
        self.count += 1

    def record_many(self, t, displacement, velocity, stress, joint=None):
        """:meth:`record` of R records at once (arrays with R rows)."""
        c = self.count
        r = max(0, min(len(t), self.time.shape[0] - c))
        self.time[c : c + r] = t[:r]
        self.displacement[c : c + r] = displacement[:r]
        self.velocity[c : c + r] = velocity[:r]
        self.stress[c : c + r] = stress[:r]
        if joint is not None:
            self.joint[c : c + r] = joint[:r]
        self.count += r

    def as_dict(self) -> dict:
        n = self.count
        out = {
            name: {
                "velocity": self.velocity[:n, k],
                "displacement": self.displacement[:n, k],
                "stress": self.stress[:n, k],
            }
            for k, name in enumerate(self.names)
        }
        for k, name in enumerate(self.joint_names):
            out[name] = {
                q: self.joint[:n, k, cols][:, 0] if cols.stop - cols.start == 1 else self.joint[:n, k, cols]
                for q, cols in JOINT_QUANTITIES.items()
            }
        return out


__all__ = [
    "JOINT_QUANTITIES",
    "JointProbeSet",
    "ParticleProbes",
    "ProbeRecorder",
    "ProbeSet",
    "build_joint_probes",
    "build_probes",
]
