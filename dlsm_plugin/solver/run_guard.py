"""Watch a run for trouble: non-finite values, or more energy than the sources can have injected.

:class:`RunGuard` is built by :class:`dlsm_plugin.solver.simulation.StepLoop` (so particle and coupled
runs share it) and checks the state every :data:`CHECK_EVERY` steps, before every checkpoint and
after the last step. A check is one reduction, the kinetic energy KE = 1/2 v.M v (a small Numba
loop over the existing arrays, no allocation), which is also NaN / inf if any velocity is; the
limit it is compared with is precomputed for every step when the run starts, so a step costs the
guard nothing but a modulo.

The energy bound. A source is a force F_i(t) = b_i p(t) on dofs that also carry a dashpot c_i > 0
(the absorbing face it enters through). With vbar = (v[n+1/2] + v[n-1/2]) / 2 the scheme (see
:mod:`dlsm_plugin.solver.integrator`) gives exactly

    H[n+1/2] - H[n-1/2] = dt sum_i vbar_i (F_i(t_n) - c_i vbar_i) <= dt sum_i F_i(t_n)^2 / (4 c_i)

(the maximum of F v - c v^2 over v; dofs without a source only dissipate), so from rest
H[n+1/2] <= B[n] = dt sum_{m<=n} sum_s C_s p_s(t_m)^2 with C_s = S sum_i b_si^2 / (4 c_i) for S
sources (Cauchy-Schwarz, exact for one). Per mode, H >= (1 - (dt/dt_crit)^2) KE, so trouble is

    KE > MARGIN * B / (1 - (dt/dt_crit)^2) + tiny.

Where that bound does not apply the guard falls back to a velocity bound: KE > 1/2 M V^2 means
some dof moves faster than V = :data:`VELOCITY_FACTOR` x the largest incident velocity the pulses
give (|b_i p(t)| / (2 c_i) on a dof, with m_i / dt_crit for a missing dashpot). It is used when the
region has ``force_terms`` (e.g. the explicit off-diagonal dashpots of inclined gmsh faces), a
source acts on a dof without a dashpot, a dashpot is negative, the FE part does not list its
sources, or dt >= dt_crit. With force terms but no source amplitude to scale by, only non-finite
values are caught. A run that starts from a state set by hand is measured against the sources
alone.

Where it started (:class:`RunFailure`): for finite values the particle (or FE node) with the
largest |v|; for non-finite ones the point of the non-finite set farthest from every finite point
(ties: the one nearest their centroid; the non-finite point nearest the centroid when nothing is
finite). A NaN spreads a few lattice spacings per step, so this is the point where it began until
the spread meets a face of the model, and within the spread (at most CHECK_EVERY steps of it)
after that.

Costs (measured on a 2-core machine): a check takes 8 us on examples/joint_set.toml (about 0.1 %
of a step there, amortised, with the loop's own bookkeeping) and 1.9 ms on 10^6 particles (0.06 %
of a 210 ms step; 0.3 % of a 40 ms one).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from dlsm_plugin.errors import RunFailed  # noqa: F401  (raised by the validation suite with a RunFailure)
from dlsm_plugin.ranks import SERIAL

#: steps between two checks (one reduction over the velocities each)
CHECK_EVERY = 16
#: slack on the rigorous energy bound: it covers rounding and dt_critical being an estimate (a 4x
#: margin at safety 0.8 still holds if the true critical step were 16 % smaller), while a blow-up
#: grows geometrically and passes any fixed factor within a few checks
MARGIN = 4.0
#: the velocity fallback: trouble once something moves faster than this many times the largest
#: incident particle velocity (waves focus or double at free faces, never by this much)
VELOCITY_FACTOR = 100.0
#: absolute floor of the limit [J] (a model at rest has KE exactly 0)
TINY = 1e-300


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _weighted_square_sum(m, v):
    """sum m v^2 (NaN or inf propagate: no finite-math assumption)."""
    s = 0.0
    for k in range(v.shape[0]):
        s += m[k] * v[k] * v[k]
    return s


@dataclass(frozen=True)
class RunFailure:
    """Where and when a run went wrong (``summary["failure"]``, :attr:`RunResult.failure`)."""

    step: int  # steps done when it was found
    time: float  # s
    what: str
    position: tuple  # (x, y, z) m of the particle or node where it started
    particle: int | None = None
    node: int | None = None  # FE node (coupled runs)

    def where(self) -> str:
        xyz = ", ".join(f"{c:.6g}" for c in self.position)
        return f"particle {self.particle} ({xyz})" if self.particle is not None else f"FE node {self.node} ({xyz})"

    def message(self) -> str:
        return f"run failed at step {self.step} (t = {self.time:.6g} s): {self.what} at {self.where()}"

    def as_dict(self) -> dict:
        out = {
            "step": self.step,
            "time": self.time,
            "what": self.what,
            "particle": self.particle,
            "position": [float(c) for c in self.position],
        }
        if self.node is not None:
            out["node"] = self.node
        return out


def _pulse_series(pulse, t: np.ndarray) -> np.ndarray:
    """pulse(t) at every step time (one vectorised call when the pulse takes arrays)."""
    try:
        p = np.asarray(pulse(t), dtype=float)
        if p.shape == t.shape:
            return p
    except Exception:  # a scalar-only callable
        pass
    return np.array([float(pulse(x)) for x in t])


def _sources(region):
    """[(pulse, dofs, values)] of the region's sources over its dofs, or None if it cannot list them."""
    if hasattr(region, "source_dofs"):  # coupling.interface.CoupledRegion
        return region.source_dofs()
    if not hasattr(region, "sources"):
        return None
    out = []
    for s in region.sources:
        p = np.asarray(s.particles, np.int64)
        dofs = (3 * p[:, None] + np.arange(3)[None, :]).ravel()
        values = (np.asarray(s.weights, float)[:, None] * np.asarray(s.direction, float)[None, :]).ravel()
        keep = values != 0.0
        out.append((s.pulse, dofs[keep], values[keep]))
    return out


def _points(region):
    """(positions (k, 3), owned (k,) bool, describe(point) -> dict): the points carrying dofs 3p..3p+2."""
    if hasattr(region, "n_p3"):  # a coupled region: its particles, then its FE nodes
        particles, fem = getattr(region, "particles", None), getattr(region, "fem", None)
    elif hasattr(region, "node_coordinates"):  # an FE region alone
        particles, fem = None, region
    else:
        particles, fem = region, None
    parts, owned = [], []
    n_p = 0
    if particles is not None:
        parts.append(particles.X)
        n_p = particles.X.shape[0]
        mask = np.zeros(n_p, bool)
        mask[: getattr(particles, "n_owned", n_p)] = True
        owned.append(mask)
    if fem is not None:
        parts.append(fem.node_coordinates)
        owned.append(np.ones(fem.node_coordinates.shape[0], bool))
    pos = np.vstack(parts) if len(parts) > 1 else parts[0]
    owned = np.concatenate(owned)

    def describe(p: int) -> dict:
        key = {"particle": p} if p < n_p else {"node": p - n_p}
        return {**key, "position": tuple(float(c) for c in pos[p])}

    return pos, owned, describe


def _origin(pos: np.ndarray, bad: np.ndarray, owned: np.ndarray) -> int:
    """The point where a non-finite spread began (rule in the module docstring)."""
    from scipy.spatial import cKDTree

    cand = np.flatnonzero(bad & owned)
    if cand.size == 0:
        cand = np.flatnonzero(bad)
    good = np.flatnonzero(~bad & owned)
    if good.size and cand.size > 1:
        depth = cKDTree(pos[good]).query(pos[cand])[0]
        cand = cand[depth >= depth.max() * (1.0 - 1e-9)]
    centre = pos[cand].mean(axis=0)
    return int(cand[np.argmin(np.sum((pos[cand] - centre) ** 2, axis=1))])


class RunGuard:
    """The trouble test of one run (module docstring); ``check(steps_done)`` after a step.

    Args:
        integrator: the run's :class:`~dlsm_plugin.solver.integrator.CentralDifference` (its region,
            dt and state arrays are read; nothing is written).
        dt_critical: the model's critical step [s].
        n_steps: the run's last step (limits are precomputed up to it).
    """

    every = CHECK_EVERY

    def __init__(self, integrator, dt_critical: float, n_steps: int):
        self.integ = integrator
        region = integrator.region
        self.region = region
        self.ranks = ranks = getattr(region, "ranks", SERIAL)  # MPI: every sum and decision over all ranks
        self.mass = np.ascontiguousarray(region.mass, dtype=float)
        dt = integrator.dt
        free = ~np.asarray(region.fixed, bool)
        c = np.asarray(region.damping, float)
        parts = [getattr(region, "particles", None), region] if hasattr(region, "n_p3") else [region]
        forced = bool(ranks.max(int(any(getattr(p, "force_terms", None) for p in parts if p is not None))))
        sources = _sources(region)
        if sources is not None:  # held dofs do not move
            sources = [(pulse, d[free[d]], v[free[d]]) for pulse, d, v in sources]
        t = np.arange(max(int(n_steps), 0)) * dt  # the step times t_n the forces are taken at
        r2 = (dt / dt_critical) ** 2 if dt_critical > 0 else math.inf
        self.limit = np.full(t.size + 1, math.inf)  # the KE limit after s steps [J]
        self.v_limit = math.inf
        self.kind = "finite"
        if sources is None:
            return
        bounded = not np.any(c[free] < 0.0) and all(np.all(c[d] > 0.0) for _, d, _ in sources)
        if not forced and r2 < 1.0 and ranks.min(int(bounded)):
            power = np.zeros(t.size)  # S sum_s C_s p_s(t_n)^2 [W]
            for pulse, d, v in sources:
                C = float(ranks.sum(float(np.sum(v * v / (4.0 * c[d]))) if d.size else 0.0))
                if C:
                    power += len(sources) * C * _pulse_series(pulse, t) ** 2
            self.limit[0] = 0.0
            self.limit[1:] = np.cumsum(dt * power)
            self.limit = MARGIN * self.limit / (1.0 - r2) + TINY
            self.kind = "energy"
            return
        v_in = 0.0  # the largest incident velocity [m/s]
        c_eff = np.where(c > 0.0, c, self.mass / dt_critical)
        for pulse, d, v in sources:
            if d.size:
                scale = float(np.max(np.abs(v) / (2.0 * c_eff[d])))
                v_in = max(v_in, scale * float(np.max(np.abs(_pulse_series(pulse, t)), initial=0.0)))
        v_in = float(ranks.max(v_in))
        if forced and v_in == 0.0:  # force terms, no amplitude to scale them by
            return
        self.v_limit = VELOCITY_FACTOR * v_in
        self.limit[:] = 0.5 * float(ranks.sum(float(np.sum(self.mass[free])))) * self.v_limit**2 + TINY
        self.kind = "velocity"

    def check(self, steps_done: int, thorough: bool = False) -> RunFailure | None:
        """None when the state after ``steps_done`` steps is sound, else the :class:`RunFailure`.

        ``thorough`` also checks the displacements (before a checkpoint and after the last step).
        """
        integ = self.integ
        ke = float(self.ranks.sum(_weighted_square_sum(self.mass, integ.v) * 0.5))
        limit = self.limit[min(steps_done, self.limit.size - 1)]
        if (
            ke <= limit
            and math.isfinite(ke)
            and (not thorough or math.isfinite(float(self.ranks.sum(np.dot(integ.u, integ.u)))))
        ):
            return None
        return self._failure(steps_done, ke, limit)

    def _failure(self, steps_done: int, ke: float, limit: float) -> RunFailure:
        u, v = self.integ.u, self.integ.v
        pos, owned, describe = _points(self.region)
        bad_v = ~np.isfinite(v).reshape(-1, 3).all(axis=1)
        bad_u = ~np.isfinite(u).reshape(-1, 3).all(axis=1)
        if bad_v.any() or bad_u.any():
            what = "non-finite velocity" if bad_v.any() else "non-finite displacement"
            p = _origin(pos, bad_v | bad_u, owned)
        elif not (ke <= limit and math.isfinite(ke)):
            speed2 = np.where(owned, np.sum(v.reshape(-1, 3) ** 2, axis=1), -1.0)
            p = int(np.argmax(speed2))
            if self.kind == "energy":
                what = f"kinetic energy {ke:.3g} J above the bound {limit:.3g} J the sources can inject"
            elif self.kind == "finite":
                what = f"kinetic energy {ke:.3g} J out of range"
            elif limit <= TINY:
                what = f"kinetic energy {ke:.3g} J where the sources have injected nothing"
            else:
                what = (
                    f"kinetic energy {ke:.3g} J above {limit:.3g} J: something moves faster than "
                    f"{self.v_limit:.3g} m/s ({VELOCITY_FACTOR:g} x the largest incident velocity)"
                )
        else:
            size2 = np.where(owned, np.sum(u.reshape(-1, 3) ** 2, axis=1), -1.0)
            p = int(np.argmax(size2))
            what = f"displacement {math.sqrt(size2[p]):.3g} m out of range"
        return RunFailure(step=int(steps_done), time=float(steps_done * self.integ.dt), what=what, **describe(p))


def finite_records(count: int, *arrays) -> int:
    """How many leading records (axis 0) of the arrays are finite throughout."""
    ok = np.ones(count, bool)
    for a in arrays:
        ok &= np.isfinite(np.asarray(a[:count]).reshape(count, -1)).all(axis=1)
    return count if ok.all() else int(np.argmin(ok))


__all__ = ["CHECK_EVERY", "MARGIN", "TINY", "VELOCITY_FACTOR", "RunFailure", "RunGuard", "finite_records"]
