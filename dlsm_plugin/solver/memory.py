"""The memory a run needs, estimated before anything is built; what does not fit is refused.

:func:`estimate_run_memory` adds up, in bytes, from the scene alone (no lattice is built):

    particles   per-particle arrays: positions, volumes, lattice indices, masses, dashpots, fixed
                flags, the integrator's u, v, f and update coefficients          272 B per particle
    bonds       CSR bond arrays: int32 neighbours (the lattice's and the region's list where no
                joint cuts a bond), boundary weight, float32 kn, ks; 18 entries per particle
                (both ends of 6 + 12 bonds)                                      20 B per entry
    plans       the CSR run plan (csr_plan.CSRPlan: bond types, slots, fit matrices)  400 B per particle
    build       the peak above the kept arrays while building (planning, the critical step's
                per-particle arrays, the formulation's int64 copy of the neighbours): freed
                before the time loop                                              192 B per particle;
                with joints, the lattice's own int64 neighbours (the region's int32 rows are
                another list then: 144 B per particle) and what the particles beside the joints
                add (their cut and pair bonds, one-sided shares and the csr plan's fallback rows;
                the cut works per cut entry, the certificates 128 stars at a time)
                                                         4 MiB + 2 kB per d^2 of joint area
    probes      the probe records: (n_steps // record_every + 1) rows of t and u, v (3) and stress (6)
                per probe, plus the copy of t in the result                    16 + 96 x probes B per row
    fields      [output] fields_every: one snapshot's arrays (60 B per particle + 24 per vector,
                48 per tensor field, plus the largest field's work arrays) and the XDMF index,
                rewritten after each snapshot (2 370 + 640 x fields B per snapshot)
    fem         what the scene's sections add (a section object's ``memory(value, scene)`` hook,
                see :func:`section_memory`; [fem]: the finite-element part, a rough per-node
                figure in :mod:`coupling.scene_fem`)
    total       particles + bonds + plans + max(build, probes + fields) + fem: the build's work
                arrays are gone before the recorder and the field writer allocate

Measured (float64 state, the 6 + 12 lattice, ``mode = "runs"`` plans): boxes of 2.05e5 (59^3,
aligned and rotated 45 deg, with 0, 1 and 3 joints; hybrid, paper and volumetric formulations),
5.3e5 and 1.03e6 particles (aligned), each built in a fresh process after a small warm-up build
(numba compiled), with :func:`dlsm_plugin.solver.build.build_region` followed by a
:class:`~dlsm_plugin.solver.integrator.CentralDifference` and one force evaluation on the csr path.
Kept arrays (the sum of ``nbytes`` of the lattice's, the ParticleRegion's, its plan's and the
integrator's arrays): 1 045-1 084 B per particle without joints, 1 240 with three (session 8;
session 8 keeps 8 B per CSR entry less without joints: one int32 neighbour list); 17.3-17.7 CSR
entries per particle. Peak (``VmHWM``, reset before the build, above the resident set before it;
session 8: the certificates 128 stars at a time, the plans' work chunked, the heap trimmed after
each set-up stage, :mod:`dlsm_plugin.heap`): 1 111 / 1 099 B per particle without joints on the
aligned / 45 deg box (0.91 / 0.89 of the estimate; 1 188-1 219 before), 1 171 with three joints
on the aligned box (0.79), 1 208 / 1 317 with one / three on the box rotated 45 deg (0.84 / 0.88;
1 447 / 1 736 before). The joints are parallel, of normal (0.1, 1, 0.05), across the box, 3 385
d^2 each; what they add above the rotated box without them is 22 / 44 MB for one / three (the
lattice's own int64 neighbours, up to 144 B per particle, and ~1-4 kB per d^2 of joint area;
9-15 kB per d^2 before). The 2.05e6-particle box of ``benchmarks/setup_speed.py
--memory`` (``dlsm run``'s path: build, plan, critical step, 20 steps): 785 B per particle above
the process before it on the stencil path (0.64 of the estimate; its stepping keeps no bond rows,
ParticleRegion.release_rows, and peaks at 620), 985 on the csr path (0.80).
Field buffers: ``tracemalloc`` around one
:meth:`dlsm_plugin.io.fields.ParticleFieldWriter.write` (80-266 B per particle for one to four fields) and
around ``write_xdmf`` of 10 000 snapshots (3 565 / 4 836 B per snapshot for two / four fields).

Particles: a box holds prod(side / d + 1) lattice nodes (exact for an aligned lattice, close for a
rotated one), a gmsh model volume / d^3 times the same face factor of its bounding box, times the
share a section leaves to particles (a [fem] box: its particle cells' share). Steps: ``time.dt`` if given, else ``duration / (safety x 1.4 d / Cp_max)``.
The critical step of this lattice measured 0.69-1.38 d/Cp (nu from 0.49 down to -0.5, the paper's
and the volumetric shear springs; aligned, 30 and 45 deg, boxes of 2-10 d), so before the build the
step count is never overestimated (it is up to 2x low): only what surely does not fit is refused
then. After the build the exact step count is known and :class:`~dlsm_plugin.solver.simulation.Simulation`
checks the probe records and field buffers again, against what is available then, before allocating
them (for every model).

:func:`check_fits` compares the total with the memory available: ``DLSM_MEMORY_LIMIT`` (bytes) if
set, else ``MemAvailable`` of /proc/meminfo (``os.sysconf`` free pages without it), lowered to what a
cgroup memory limit leaves. The error names the key that drives the estimate.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from dlsm_plugin import registry
from dlsm_plugin.errors import SceneError

PARTICLE_BYTES = 272  # per particle: lattice, region and integrator per-particle arrays
ENTRY_BYTES = 20  # per CSR bond entry (lattice + region)
ENTRIES_PER_PARTICLE = 18  # 6 + 12 bonds, both ends
PLAN_BYTES = 400  # per particle: the CSR run plan
BUILD_BYTES = 192  # per particle: the build's peak above the kept arrays
JOINT_BUILD_BYTES = 4 * 2**20  # with joints: the certificates' and the plan's work beside them, on top
JOINT_PARTICLE_BYTES = 144  # with joints, per particle: the lattice's int64 neighbours
JOINT_AREA_BYTES = 2_000  # per d^2 of joint area: the particles beside a joint (cut bonds, shares, plan)
#: per d^2 of the largest joint's area: joints.shares' sub-region (one at a time: the band of some 17
#: layers within 7 hops of the joint, its constants and plan); measured 18.4 kB above the build's
#: peak with area shares (a 59^3 box rotated 45 deg, three joints: tests/solver/test_memory.py)
SHARES_AREA_BYTES = 22_000
RECORD_BYTES = 16  # per probe record: t and its copy in the result
PROBE_RECORD_BYTES = 96  # per probe and record: u, v (3 each) and stress (6), float64
FIELD_BASE_BYTES = 60  # per particle: u, v copies of a snapshot step, the mesh arrays
FIELD_BYTES = {"displacement": 24, "velocity": 24, "strain": 48, "stress": 48, "joint_closure": 8, "joint_slip": 24}
# the joint fields: the (n, 9) means of the joint state, their weights and quotient
FIELD_WORK_BYTES = {
    "displacement": 6,
    "velocity": 0,
    "strain": 72,
    "stress": 112,
    "joint_closure": 160,
    "joint_slip": 160,
}
XDMF_BYTES = 2370  # per snapshot, plus XDMF_FIELD_BYTES per field (the rewritten index)
XDMF_FIELD_BYTES = 640
DT_CRITICAL_MAX = 1.4  # the largest measured critical step of the lattice, in d / Cp


def _particles_estimate(scene) -> float:
    d = scene.diameter
    geometry = getattr(scene, "geometry", None)
    lo, hi = (np.asarray(v, float) for v in scene.domain.bounds)
    size = hi - lo
    face = float(np.prod(1.0 + d / size))
    if geometry is not None:
        return float(geometry.volume) / d**3 * face
    n = float(np.prod(size / d + 1.0))
    for part in section_memory(scene):
        n *= part.get("particle_fraction", 1.0)
    return n


def section_memory(scene) -> list[dict]:
    """What each of the scene's sections reports through its ``memory(value, scene)`` hook.

    A hook returns a dict: ``particle_fraction`` (the share of the domain left to particles),
    ``bytes`` (what the section's own model part needs), ``count`` and ``what`` (how to say it),
    ``key``, ``value`` and ``hint`` (the key an error names and what to change)."""
    out = []
    for name, value in (getattr(scene, "sections", None) or {}).items():
        hook = getattr(registry.get(registry.SCENE_SECTIONS, name, name), "memory", None)
        if hook is not None:
            out.append(hook(value, scene))
    return out


def _steps_estimate(scene) -> float:
    t = scene.time
    if t.dt is not None:
        return float(np.ceil(np.float64(t.duration) / t.dt))
    mats = [scene.material] + list((getattr(scene, "materials", None) or {}).values())
    cp = max(m.Cp for m in mats if m is not None)
    return float(np.ceil(np.float64(t.duration) / (t.safety * DT_CRITICAL_MAX * scene.diameter / cp)))


def estimate_run_memory(scene, n_steps: int | None = None, n_particles: int | None = None, built: bool = False) -> dict:
    """Bytes per part of a scene's run (see the module docstring), ``total``, and ``counts``.

    Args:
        n_steps: the exact step count (after the build); default an estimate from the scene.
        n_particles: the exact particle count; default an estimate from the scene.
        built: the model exists already (its parts count 0: it is in memory): what is left to
            allocate are the probe records and the field buffers.
    """
    with np.errstate(over="ignore", invalid="ignore"):  # a huge scene may give inf: refused
        n = float(n_particles) if n_particles is not None else _particles_estimate(scene)
        steps = float(n_steps) if n_steps is not None else _steps_estimate(scene)
    k = len(scene.probes)
    records = float(np.floor(steps / scene.time.record_every)) + 1.0
    out = scene.output
    arrays = index = snapshots = 0.0
    if out.fields_every > 0:
        snapshots = float(np.floor(steps / out.fields_every)) + 1.0
        per_particle = (
            FIELD_BASE_BYTES + sum(FIELD_BYTES[f] for f in out.fields) + max(FIELD_WORK_BYTES[f] for f in out.fields)
        )
        index = snapshots * (XDMF_BYTES + XDMF_FIELD_BYTES * len(out.fields))
        arrays = n * per_particle
    parts = section_memory(scene)
    model = 0.0 if built else 1.0
    est: dict[str, Any] = {
        "particles": model * n * PARTICLE_BYTES,
        "bonds": model * n * ENTRIES_PER_PARTICLE * ENTRY_BYTES,
        "plans": model * n * PLAN_BYTES,
        "build": model * (n * BUILD_BYTES + joint_bytes(scene, n)),
        "probes": records * (RECORD_BYTES + PROBE_RECORD_BYTES * k),
        "fields": arrays + index,
        "fem": model * sum(float(p.get("bytes", 0.0)) for p in parts),
    }
    est["total"] = (
        est["particles"] + est["bonds"] + est["plans"] + max(est["build"], est["probes"] + est["fields"]) + est["fem"]
    )
    est["counts"] = {
        "particles": n,
        "steps": steps,
        "records": records,
        "probes": k,
        "snapshots": snapshots,
        "field_arrays": arrays,
        "field_index": index,
        "built": built,
        "sections": parts,
        "values": {"lattice.diameter": scene.diameter, "time.duration": scene.time.duration},
    }
    return est


def joint_bytes(scene, n: float = 0.0) -> float:
    """What the scene's joints add to the build's peak of ``n`` particles: a fixed part, the
    lattice's int64 neighbours and the particles beside the joints, by the joints' area (each
    clipped to the domain's bounding box, a gmsh surface joint's own area where the domain knows
    it) in units of d^2, and (``[solver] joint_shares = "balanced"``) the largest joint's band that
    joints.shares builds (one joint at a time)."""
    joints = getattr(scene, "joints", ()) or ()
    if not joints:
        return 0.0
    from dlsm_plugin.geometry.box import Box
    from dlsm_plugin.joints.cut import joint_polygon_in_box, polygon_area

    domain = scene.domain
    lo, hi = (np.asarray(v, float) for v in domain.bounds)
    box = Box((lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2]))
    areas = []
    for jt in joints:
        surface = getattr(jt, "surface", "")
        if surface and hasattr(domain, "surface_area"):
            areas.append(float(domain.surface_area(surface)))
        else:
            areas.append(polygon_area(joint_polygon_in_box(jt, box)))
    d2 = scene.diameter**2
    return float(
        JOINT_BUILD_BYTES
        + JOINT_PARTICLE_BYTES * n
        + JOINT_AREA_BYTES * sum(areas) / d2
        + (SHARES_AREA_BYTES * max(areas) / d2 if getattr(scene, "joint_shares", "area") == "balanced" else 0.0)
    )


def available_memory() -> tuple[float | None, str]:
    """(bytes, where the figure comes from): DLSM_MEMORY_LIMIT, else what the machine has free."""
    env = os.environ.get("DLSM_MEMORY_LIMIT", "").strip()
    if env:
        try:
            limit = float(env)
        except ValueError:
            limit = float("nan")
        if not (limit > 0 and math.isfinite(limit)):
            raise SceneError("DLSM_MEMORY_LIMIT", env, "must be a number of bytes > 0, e.g. 8e9 (or unset)")
        return limit, "DLSM_MEMORY_LIMIT"
    avail, where = None, ""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail, where = float(line.split()[1]) * 1024, "MemAvailable"
                    break
    except OSError:
        pass
    if avail is None:
        try:
            avail, where = float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")), "free physical memory"
        except (ValueError, OSError, AttributeError):
            return None, ""
    for limit_file, usage_file in (
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes"),
    ):
        try:
            with open(limit_file) as f:
                cap = f.read().strip()
            with open(usage_file) as f:
                usage = float(f.read().strip())
        except (OSError, ValueError):
            continue
        if cap.isdigit() and float(cap) - usage < avail:
            avail, where = max(0.0, float(cap) - usage), "the cgroup memory limit"
        break
    return avail, where


def format_bytes(b: float) -> str:
    """1536 -> '1.5 KiB'."""
    if not math.isfinite(b):
        return "an unbounded amount"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(b) < 1024 or unit == "PiB":
            break
        b /= 1024
    return f"{b:.0f} {unit}" if unit == "B" or abs(b) >= 100 else f"{b:.3g} {unit}"


def check_fits(estimate: dict, available: float | None = None, where: str = "") -> None:
    """Raise :class:`SceneError` if ``estimate["total"]`` exceeds the memory available.

    ``available`` (bytes) defaults to :func:`available_memory` (``where`` says where a given one
    comes from); unknown, nothing is checked. The error names the key behind the largest part:
    lattice.diameter for what grows with the particles (the model, field snapshots), time.duration
    for what grows with the steps (probe records, the field index), the key a section's hook
    names for its part (fem.h for [fem]); with the estimate and the limit.
    """
    if available is None:
        available, where = available_memory()
        if available is None:
            return
    total = estimate["total"]
    if total <= available:
        return
    c = estimate["counts"]
    per_step = estimate["probes"] + c["field_index"]
    parts = {
        "model": estimate["particles"] + estimate["bonds"] + estimate["plans"] + estimate["build"] + c["field_arrays"],
        "steps": per_step,
        "fem": estimate["fem"],
    }
    part = max(parts, key=lambda p: (math.isinf(parts[p]), parts[p]))
    fields = c["snapshots"] > 0
    if part == "model":
        key, hint = "lattice.diameter", "use a larger lattice.diameter or a smaller domain"
        what = (
            f"{c['particles']:.3g} particles at {_per_particle_peak(estimate):,.0f} B each while building"
            if not c["built"]
            else f"field snapshots of {c['particles']:.3g} particles"
        )
    elif part == "steps":
        key = "time.duration"
        hint = "shorten time.duration or raise time.record_every" + (" or output.fields_every" if fields else "")
        what = (
            f"{c['steps']:.3g} steps: probe records {format_bytes(estimate['probes'])} for {c['records']:.3g} "
            f"records of {c['probes']} probe(s)"
        )
        if fields:
            what += f", field output index {format_bytes(c['field_index'])} for {c['snapshots']:.3g} snapshots"
    else:
        sec = max(c["sections"], key=lambda p: float(p.get("bytes", 0.0)))
        key, hint, what = sec["key"], sec["hint"], sec["what"]
        c["values"][key] = sec["value"]
    limit = f"{format_bytes(available)} available" + (f" ({where})" if where else "")
    if c["built"]:
        needs = f"the probe records and field output need {format_bytes(total)} more memory ({what})"
    else:
        needs = f"the run needs about {format_bytes(total)} of memory ({what})"
    raise SceneError(key, c["values"][key], f"{needs}, more than the {limit}; {hint}")


def _per_particle_peak(estimate: dict) -> float:
    n = estimate["counts"]["particles"]
    return (estimate["particles"] + estimate["bonds"] + estimate["plans"] + estimate["build"]) / n if n else 0.0


__all__ = ["available_memory", "check_fits", "estimate_run_memory", "format_bytes", "joint_bytes", "section_memory"]
