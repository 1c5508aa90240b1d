"""Grid stepping: spans of steps of a stencil-path particle model with the state on the stencil's grid.

On the stencil force path (:mod:`dlsm_plugin.bonds.dlsm.paths`) a per-step force scatters u onto
the padded grid and gathers f back: two permutations of 3n doubles per step, ~20 % of the step on
a 2e6-particle box. :class:`GridStepper` instead keeps u, v, f on the grid for a span of steps
(up to the next run-guard check, checkpoint or field snapshot: 16 steps in a
:class:`~dlsm_plugin.solver.simulation.Simulation`) and converts once per span:

    U, V = grid(u[n0]), grid(v[n0-1/2]);  per step n:  F = -K U (stencil);  F[cells of s] += w_s p_s(t_n) e_s;
    V = A V + B F,  U += dt V  (central differences on the flattened grid; A = B = 0 on padding);
    u, v, f = particles(U, V, F) at the span's end

doing what the per-step loop does, in its order, with the same kernels (the pulse values from the
pulse's scalar call, the sources' products as in ``ParticleRegion.external_force``). Record steps
keep the probed rows of u[n], v[n-1/2], v[n+1/2] and the strain at u[n], turned into records by
:meth:`~dlsm_plugin.solver.probes.ParticleProbes.sample_rows`, as the fused csr path does. Between
spans (probes aside) everything reads the particle arrays of the integrator, which then hold the
state the per-step loop would: the run guard, checkpoints, resume, fields and the summary.

Applies to a :class:`~dlsm_plugin.regions.particles.ParticleRegion` whose plan is the stencil's,
without joint bonds, ghosts or force terms (an inclined dashpot's off-diagonal term reads u and v
in particle order: that model steps per step, converting each step).
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.bonds.dlsm.paths import StencilForce
from dlsm_plugin.regions.particles import ParticleRegion
from dlsm_plugin.solver.integrator import CentralDifference
from dlsm_plugin.solver.kernels import central_difference_update
from dlsm_plugin.solver.probes import ParticleProbes


class GridStepper:
    """Advance a Simulation's stencil-path particle model span by span on the grid (module docstring).

    Build with :meth:`of` (None where it does not apply); :meth:`advance` runs steps n0..n1-1 from
    the integrator's state, records their probes into the simulation's recorder and leaves u[n1],
    v[n1-1/2] and the force of step n1-1 in the integrator."""

    #: summary.json ``stepping`` of a run that used it
    stepping = "grid"

    def __init__(self, sim, plan: StencilForce):
        integ, region = sim.integrator, sim.region
        self.sim, self.integ, self.region, self.probes, self.rec = sim, integ, region, sim.probes, sim.recorder
        self.every = int(sim.scene.time.record_every)
        self.plan = plan
        st = plan.st
        self.st = st
        self.U, self.V = st.field(), st.field()  # the state u, v on the grid
        self.F = plan.F
        a, b = integ.coefficients()
        self.A, self.B = st.to_grid(a), st.to_grid(b)
        integ.release_coefficients()  # the grid's copies serve every span (a per-step step re-makes them)
        self.src = [(st.idx[np.asarray(s.particles)], s) for s in region.sources]
        self.cells = st.idx[np.asarray(self.probes.particles, np.int64)]

    @classmethod
    def of(cls, sim, stepping: str = "auto") -> GridStepper | None:
        """The grid stepper of a simulation, or None where it does not apply (module docstring)."""
        if stepping == "python":
            return None
        region, integ = sim.region, sim.integrator
        if type(region) is not ParticleRegion or type(integ) is not CentralDifference or integ.terms:
            return None
        if type(sim.probes) is not ParticleProbes or getattr(sim.model, "begin", None) is not None:
            return None
        if region.pairs.i.size or region.n_owned != region.n_particles:
            return None
        plan = region.plan
        if type(plan) is not StencilForce:
            return None
        return cls(sim, plan)

    def advance(self, n0: int, n1: int) -> None:
        """Steps n0..n1-1 (n0 = the integrator's step index)."""
        integ, st, dt = self.integ, self.st, self.integ.dt
        U, V, F = self.U, self.V, self.F
        st.to_grid(integ.u, U)
        st.to_grid(integ.v, V)
        u_flat, v_flat, f_flat, a_flat, b_flat = (x.reshape(-1) for x in (U, V, F, self.A, self.B))
        cells = self.cells
        steps = np.arange(n0, n1)
        record = steps % self.every == 0
        r = int(record.sum())
        u_rec = np.empty((r, cells.size, 3))
        vb_rec = np.empty_like(u_rec)
        va_rec = np.empty_like(u_rec)
        e_rec = np.empty((r, cells.size, 6))
        q = 0
        t = integ.t  # the per-step loop's time of step n0, then (n + 1) dt after each step
        for j, n in enumerate(range(n0, n1)):
            if j:
                t = n * dt
            st.force(U, F)
            for where, s in self.src:
                value = float(s.pulse(t))
                if value != 0.0:
                    F[:, where] += ((s.weights * value)[:, None] * s.direction[None, :]).T
            if record[j]:
                u_rec[q] = U[:, cells].T
                vb_rec[q] = V[:, cells].T
                e_rec[q] = st.strain_at(U, cells)
            if j == n1 - n0 - 1:  # the plan's strain() is that of the last force evaluation
                np.copyto(self.plan.U, U)
            central_difference_update(u_flat, v_flat, f_flat, a_flat, b_flat, dt)
            if record[j]:
                va_rec[q] = V[:, cells].T
                q += 1
        n = self.region.n_particles
        from dlsm_plugin.bonds.dlsm.kernels_stencil import gather_from_grid

        gather_from_grid(U, st.idx, integ.u.reshape(n, 3))
        gather_from_grid(V, st.idx, integ.v.reshape(n, 3))
        gather_from_grid(F, st.idx, integ.f.reshape(n, 3))
        integ.t = n1 * dt
        integ.step_index = n1
        integ.release_coefficients()  # re-made by a per-step step between spans (a field snapshot)
        if r:
            disp, vel, stress = self.probes.sample_rows(u_rec, vb_rec, va_rec, e_rec)
            self.rec.record_many(steps[record] * self.sim.dt, disp, vel, stress)


__all__ = ["GridStepper"]
