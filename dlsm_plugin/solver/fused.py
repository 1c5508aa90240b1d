"""Fused stepping: many steps of a small particle model in one compiled call.

A step of the per-step loop (:class:`~dlsm_plugin.solver.integrator.CentralDifference` driven by
:class:`~dlsm_plugin.solver.simulation.StepLoop`) is about fifteen Python-level calls around the
kernels and thread launches: on examples/joint_set.toml (1090 particles) they take more time than
the kernels (benchmarks/small_models.py; docs/performance.md). :func:`_advance` runs a span
of steps n0..n1-1 in one call instead, doing what the loop does, in its order, with the same
compiled kernels:

    ghost halo u[n_owned:] = u[ghost_master];  f = f_int(u[n])  (the DLSM plan's passes,
    :func:`dlsm_plugin.bonds.dlsm.csr_plan.internal_force_serial`);  f += joint pair bonds
    (the linear ones, then those of the built-in joint laws with state, their state updated);
    f[particles] += (weights p(t_n)) direction per source (skipped where p(t_n) = 0);
    v = a v + b f,  u += dt v  (:func:`dlsm_plugin.solver.kernels._central_difference_update`)

and, at the record steps inside the span, keeps the probed rows of u[n], v[n-1/2], v[n+1/2] and
the strain at u[n] (and the joint probes' state means, summed as
:meth:`ParticleProbes.joint_values` sums them); :meth:`ParticleProbes.sample_rows` turns them into
records afterwards with the per-step loop's NumPy products. Every float is the one the per-step loop gives (tests/solver/
test_fused.py compares both bit for bit). The pulse values p(t_n) come from the pulse's scalar
call, as in the per-step loop: a vectorised call is not always the same (the Ricker wavelet's
array ``exp`` differs in the last bit at some times); a half-sine or sine pulse is not called
outside [0, duration], where it is exactly 0.

What nothing in a span reads is not done in every step: where the plan folds the periodic
images into their masters (:func:`dlsm_plugin.bonds.dlsm.csr_plan.plan_csr`) and the joint pair
bonds read the masters too (:meth:`PairBonds.partners`), the halo fills the images' u on the
span's last step only (what the per-step loop leaves there), the update skips their held dofs
(v stays 0, u unchanged) and their f, zero, is set once a span. The kernel is loaded when the
stepper is made, before the run's clock starts (as the per-step kernels are by the dt estimate).

Spans end where the run loop must act: at every run-guard check (every 16 steps), a checkpoint,
a field snapshot (that step runs on the per-step path), the stop step and a signal. The fused path
applies to a particle model without force terms (e.g. the off-diagonal dashpots of inclined faces)
and without joint laws with state other than the built-in ones (a plugin's kernel steps per step)
whose bond plan offers a serial compiled force (the DLSM "runs" plan), when it runs on one thread
or has at most :data:`FUSED_MAX_PARTICLES` particles (above, the threaded per-step kernels can be faster).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from numba import njit

from dlsm_plugin import workers
from dlsm_plugin.bonds import jit as _jit
from dlsm_plugin.bonds.dlsm import csr_plan as _csr_plan
from dlsm_plugin.bonds.dlsm import kernels as _dlsm_kernels
from dlsm_plugin.bonds.dlsm.csr_plan import CSRPlan, internal_force_serial, serial_force_args
from dlsm_plugin.joints import kernels as _joint_kernels
from dlsm_plugin.joints.kernels import joint_plane_forces, pair_forces
from dlsm_plugin.joints.pairs import PairBonds
from dlsm_plugin.joints.stateful import JOINT_PLANE
from dlsm_plugin.regions.particles import ParticleRegion
from dlsm_plugin.solver import kernels as _step_kernels
from dlsm_plugin.solver.integrator import CentralDifference
from dlsm_plugin.solver.kernels import _central_difference_update
from dlsm_plugin.solver.probes import ParticleProbes
from dlsm_plugin.sources.pulses import HalfSine, SineCycles

#: above this many owned particles (and with more than one thread) the threaded per-step path is
#: faster than one thread running the whole span (benchmarks/small_models.py)
FUSED_MAX_PARTICLES = 20000
#: the most steps of one span (the run guard cuts them to 16 in a Simulation)
MAX_SPAN = 64
#: what ``stepping`` may ask for: "auto" (fused where it applies), "fused" (the same), "python"
STEPPING = ("auto", "fused", "python")


@njit(cache=True, nogil=True)
def _advance(
    u,
    v,
    f,
    a,
    b,
    dt,
    n_owned,
    ghost_master,
    halo_every_step,
    n_update,
    plan_args,
    pairs,
    plane,
    src_idx,
    src_ptr,
    src_w,
    src_dir,
    values,
    record,
    probe_idx,
    probe_col,
    E,
    u_rec,
    vb_rec,
    va_rec,
    e_rec,
    tmp,
    jprobe,
    j_rec,
):
    """Steps j = 0..len(values)-1 of a span (module docstring); returns the records kept.

    ``values`` (k, S): p_s(t_n) of every step and source; ``record`` (k,): whether a step records.
    The ghost halo runs on every step only with ``halo_every_step`` (something in the span reads
    the images), else on the last step (what the per-step loop leaves in u); the update covers
    the dofs [0, n_update) (the rest are held: v = 0, u unchanged).
    """
    n = u.shape[0] // 3
    u2 = u.reshape((n, 3))
    v2 = v.reshape((n, 3))
    f2 = f.reshape((n, 3))
    pair_i, pair_j, pair_n, pair_kn, pair_ks = pairs
    g_i, g_j, g_n, g_side, g_area, g_rn, g_rs, g_par, g_state, g_fref = plane
    jp_ptr, jp_rows, jp_w = jprobe
    zero = np.int64(0)
    last = values.shape[0] - 1
    r = 0
    for j in range(last + 1):
        if halo_every_step or j == last:
            for g in range(ghost_master.shape[0]):
                m = ghost_master[g]
                u2[n_owned + g, 0] = u2[m, 0]
                u2[n_owned + g, 1] = u2[m, 1]
                u2[n_owned + g, 2] = u2[m, 2]
        internal_force_serial(u2, f2, plan_args, j == 0)
        if pair_i.shape[0]:
            pair_forces(u2, pair_i, pair_j, pair_n, pair_kn, pair_ks, f2)
        if g_i.shape[0]:
            joint_plane_forces(u2, g_i, g_j, g_n, g_side, g_area, g_rn, g_rs, g_par, g_state, g_fref, f2)
        for s in range(values.shape[1]):
            value = values[j, s]
            if value != 0.0:  # f[idx] += x: every row from the old f, the last of a repeated index wins
                for k in range(src_ptr[s], src_ptr[s + 1]):
                    p = src_idx[k]
                    w = src_w[k] * value
                    for c in range(3):
                        tmp[k, c] = f2[p, c] + w * src_dir[s, c]
                for k in range(src_ptr[s], src_ptr[s + 1]):
                    p = src_idx[k]
                    for c in range(3):
                        f2[p, c] = tmp[k, c]
        if record[j]:
            for q in range(probe_idx.shape[0]):
                p = probe_idx[q]
                for c in range(3):
                    u_rec[r, q, c] = u2[p, c]
                    vb_rec[r, q, c] = v2[p, c]
                for c in range(6):
                    e_rec[r, q, c] = E[c, probe_col[q]]
            for q in range(jp_ptr.shape[0] - 1):  # joint probes: as ParticleProbes.joint_values
                for c in range(j_rec.shape[2]):
                    j_rec[r, q, c] = 0.0
                for t in range(jp_ptr[q], jp_ptr[q + 1]):
                    w = jp_w[t]
                    for c in range(j_rec.shape[2]):
                        j_rec[r, q, c] += w * g_state[jp_rows[t], c]
        _central_difference_update(u, v, f, a, b, dt, zero, n_update)
        if record[j]:
            for q in range(probe_idx.shape[0]):
                p = probe_idx[q]
                for c in range(3):
                    va_rec[r, q, c] = v2[p, c]
            r += 1
    return r


def _watch_callees(dispatcher, *modules) -> None:
    """Make a cached kernel's Numba cache stale when a module whose kernels it calls changes.

    Numba compares only the source stamp of the function's own file with its cache index, while
    a compiled caller holds copies of its callees: after an edit of kernels.py the fused path
    would run the old kernels. The stamp gets the SHA-256 of ``modules``' files added (Numba
    internals; left alone where they differ)."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    stamp = getattr(cache_file, "_source_stamp", None)
    if cache_file is None or stamp is None:
        return
    digests = (hashlib.sha256(Path(str(m.__file__)).read_bytes()).hexdigest() for m in modules)
    cache_file._source_stamp = (stamp, *digests)


_watch_callees(internal_force_serial, _dlsm_kernels, _jit)
_watch_callees(_advance, _csr_plan, _dlsm_kernels, _joint_kernels, _step_kernels, _jit)


def _as_built(obj, cls, *methods) -> bool:
    """Whether ``obj``'s ``methods`` are ``cls``'s own (not overridden by a subclass or an instance)."""
    return all(
        getattr(type(obj), m, None) is getattr(cls, m) and m not in getattr(obj, "__dict__", {}) for m in methods
    )


def _float_rows(x, shape_tail: tuple) -> bool:
    x = np.asarray(x)
    return x.dtype == np.float64 and x.shape[1:] == shape_tail


class FusedStepper:
    """Advance a :class:`~dlsm_plugin.solver.simulation.Simulation`'s particle model span by span.

    Build with :meth:`of` (None where the fused path does not apply); :meth:`advance` runs steps
    n0..n1-1 from the integrator's state and records their probes into the simulation's recorder.
    """

    def __init__(self, sim, plan_args: tuple):
        self.sim = sim
        integ, region, probes = sim.integrator, sim.region, sim.probes
        self.integ, self.region, self.probes, self.rec = integ, region, probes, sim.recorder
        self.every = int(sim.scene.time.record_every)
        self.plan_args = plan_args
        plan = region.plan
        self.E = plan.E
        self.ghost_master = np.ascontiguousarray(region.ghost_master, dtype=np.int64)
        pr = region.pairs
        # bonds to periodic images read their masters (the same u: the halo copies it)
        li, lj, ln, lkn, lks = pr.linear_part()
        self.pairs = (li, pr.partners(region.ghost_master, region.n_owned, lj), ln, lkn, lks)
        if pr.groups:  # the one built-in state group (FusedStepper.of)
            g = pr.groups[0]
            self.plane = g.arrays(pr.partners(region.ghost_master, region.n_owned, g.j))
        else:
            z, zi = np.zeros(0), np.zeros(0, np.int64)
            self.plane = (zi, zi, np.zeros((0, 3)), z, z, z, z, np.zeros((0, 7)), np.zeros((0, 15)), np.zeros((0, 3)))
        js = probes.joints
        self.jprobe = (
            (np.zeros(1, np.int64), np.zeros(0, np.int64), np.zeros(0)) if js is None else (js.ptr, js.rows, js.weights)
        )
        self.j_rec = np.zeros((MAX_SPAN, 0 if js is None else len(js.names), 9))
        no = region.n_owned
        # the images' u is read inside a span only where the plan gathers them (not folded) or a probe holds one
        self.halo_every_step = plan.n_live > no or bool(np.any(np.asarray(probes.particles) >= no))
        held = not np.any(integ._a[3 * no :]) and not np.any(integ._b[3 * no :])
        self.n_update = np.int64(3 * no if held else integ.u.shape[0])
        srcs = region.sources
        self.pulses = [s.pulse for s in srcs]
        # pulses whose call is exactly 0.0 outside [0, duration] (np.where): not called there
        self.support = [
            (0.0, float(p.duration)) if type(p) in (HalfSine, SineCycles) else (-np.inf, np.inf) for p in self.pulses
        ]
        self.src_idx = np.concatenate([np.asarray(s.particles, np.int64) for s in srcs] or [np.zeros(0, np.int64)])
        self.src_ptr = np.zeros(len(srcs) + 1, np.int64)
        np.cumsum([np.asarray(s.particles).shape[0] for s in srcs], out=self.src_ptr[1:])
        self.src_w = np.concatenate([np.asarray(s.weights) for s in srcs] or [np.zeros(0)])
        self.src_dir = np.array([np.asarray(s.direction) for s in srcs], np.float64).reshape(len(srcs), 3)
        self.tmp = np.zeros((self.src_idx.shape[0], 3))
        idx = probes.particles
        self.probe_idx = np.ascontiguousarray(idx, dtype=np.int64)
        self.probe_col = np.ascontiguousarray(plan.pinv[idx], dtype=np.int64)
        k = idx.shape[0]
        self.u_rec = np.zeros((MAX_SPAN, k, 3))
        self.vb_rec = np.zeros((MAX_SPAN, k, 3))
        self.va_rec = np.zeros((MAX_SPAN, k, 3))
        self.e_rec = np.zeros((MAX_SPAN, k, 6))
        self.values = np.zeros((MAX_SPAN, len(srcs)))
        self.advance(integ.step_index, integ.step_index)  # no step: loads the compiled kernel now

    @classmethod
    def of(cls, sim, stepping: str = "auto") -> FusedStepper | None:
        """The fused stepper of a simulation, or None where it does not apply (module docstring)."""
        if stepping == "python":
            return None
        region, integ = sim.region, sim.integrator
        if not isinstance(region, ParticleRegion) or not isinstance(sim.probes, ParticleProbes) or integ.terms:
            return None
        if region.halo is not None:  # an MPI rank's part: its step exchanges the halo (Python)
            return None
        if not (
            _as_built(region, ParticleRegion, "internal_force", "external_force")
            and _as_built(integ, CentralDifference, "compute_force", "advance")
        ):
            return None  # a step changed by a subclass or by hand: it runs as written
        if not (
            _as_built(region.pairs, PairBonds, "add_forces") and _as_built(sim.probes, ParticleProbes, "take", "sample")
        ):
            return None
        groups = region.pairs.groups
        if len(groups) > 1 or any(g.kernel is not JOINT_PLANE for g in groups):
            return None  # a plugin's joint kernel: per step
        if getattr(sim.model, "begin", None) is not None:
            return None
        if stepping == "auto" and workers.n_threads() > 1 and region.n_owned > FUSED_MAX_PARTICLES:
            return None
        plan = region.plan
        args = serial_force_args(plan) if isinstance(plan, CSRPlan) and _as_built(plan, CSRPlan, "force") else None
        if args is None:
            return None
        gm = np.asarray(region.ghost_master)
        if gm.shape[0] != region.n_particles - region.n_owned or np.any(gm >= region.n_owned) or np.any(gm < 0):
            return None
        for s in region.sources:
            if not (_float_rows(s.weights, ()) and np.asarray(s.direction).shape == (3,)):
                return None
            if np.asarray(s.particles).ndim != 1 or np.asarray(s.weights).shape != np.asarray(s.particles).shape:
                return None
        return cls(sim, args)

    def advance(self, n0: int, n1: int) -> None:
        """Steps n0..n1-1 (n0 = the integrator's step index, n1 - n0 <= :data:`MAX_SPAN`)."""
        integ, dt = self.integ, self.integ.dt
        k = n1 - n0
        values = self.values[:k]
        t = integ.t  # the per-step loop's time of step n0, then (n + 1) dt after each step
        for j in range(k):
            if j:
                t = (n0 + j) * dt
            for s, pulse in enumerate(self.pulses):
                lo, hi = self.support[s]
                values[j, s] = float(pulse(t)) if lo <= t <= hi else 0.0
        steps = np.arange(n0, n1)
        record = steps % self.every == 0
        r = _advance(
            integ.u,
            integ.v,
            integ.f,
            integ._a,
            integ._b,
            dt,
            self.region.n_owned,
            self.ghost_master,
            self.halo_every_step,
            self.n_update,
            self.plan_args,
            self.pairs,
            self.plane,
            self.src_idx,
            self.src_ptr,
            self.src_w,
            self.src_dir,
            values,
            record,
            self.probe_idx,
            self.probe_col,
            self.E,
            self.u_rec,
            self.vb_rec,
            self.va_rec,
            self.e_rec,
            self.tmp,
            self.jprobe,
            self.j_rec,
        )
        if k == 0:
            return
        integ.t = n1 * dt
        integ.step_index = n1
        if r:
            disp, vel, stress = self.probes.sample_rows(
                self.u_rec[:r], self.vb_rec[:r], self.va_rec[:r], self.e_rec[:r]
            )
            joint = self.j_rec[:r] if self.probes.joints is not None else None
            self.rec.record_many(steps[record] * self.sim.dt, disp, vel, stress, joint)  # the loop's record times


__all__ = ["FUSED_MAX_PARTICLES", "MAX_SPAN", "STEPPING", "FusedStepper"]
