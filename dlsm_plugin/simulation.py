"""Build a particle model from a scene and run it: the one-call Python API behind ``dlsm run``.

    scene = load_scene("examples/intact_column.toml")
    result = run_scene(scene)                  # or Simulation(scene).run()
    result.time, result.probes["far"]["velocity"]
"""

from __future__ import annotations

import logging
import math
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from .boundaries import add_plane_wave_source, apply_boundary, face_layer
from .errors import SceneError
from .integrator import CentralDifference
from .joints import cut_bonds
from .lattice import cubic_lattice
from .particles import ParticleRegion
from .probes import ProbeRecorder, build_probes
from .scene import Scene

log = logging.getLogger(__name__)


@dataclass
class RunResult:
    time: np.ndarray
    probes: dict
    summary: dict
    region: ParticleRegion = field(repr=False)


def build_region(scene: Scene) -> ParticleRegion:
    """Lattice, joints, material, boundaries and source of a scene (no time stepping)."""
    periodic = tuple(scene.boundaries.get(f"{a}min") == "periodic" for a in "xyz")
    lattice = cubic_lattice(scene.domain, scene.diameter, scene.rotation_deg, periodic=periodic)
    rock_mask, pairs = cut_bonds(lattice, scene.joints, scene.material, scene.domain)
    region = ParticleRegion(lattice, np.zeros(lattice.n_particles, np.int32), [scene.material],
                            pairs=pairs, rock_mask=rock_mask)
    layers = {}
    for face, kind in scene.boundaries.items():
        if kind in ("free", "periodic"):
            continue
        layers[face] = face_layer(region, scene.domain, face)
        apply_boundary(region, layers[face], kind, f"boundaries.{face}")
    if scene.source is not None:
        layer = layers.get(scene.source.face) or face_layer(region, scene.domain, scene.source.face)
        add_plane_wave_source(region, layer, scene.source.pulse, scene.source.quantity, scene.source.polarization)
    return region


class Simulation:
    """A scene's model, integrator and probes; :meth:`run` advances to ``time.duration``."""

    def __init__(self, scene: Scene, region: ParticleRegion | None = None):
        self.scene = scene
        t0 = _time.perf_counter()
        self.region = build_region(scene) if region is None else region
        self.build_time = _time.perf_counter() - t0
        t0 = _time.perf_counter()
        self.dt_critical = self.region.stable_dt()
        self.dt_time = _time.perf_counter() - t0
        dt_max = scene.time.safety * self.dt_critical
        if scene.time.dt is not None:
            if scene.time.dt > self.dt_critical:
                raise SceneError("time.dt", scene.time.dt,
                                 f"exceeds the critical step {self.dt_critical:.6g} s of this model "
                                 f"(allowed: 0 < dt <= {self.dt_critical:.6g} s; with safety {scene.time.safety}: {dt_max:.6g} s)")
            self.dt = scene.time.dt
        else:
            self.dt = dt_max
        self.n_steps = int(math.ceil(scene.time.duration / self.dt - 1e-9))
        axis = "xyz".index(scene.source.face[0]) if scene.source is not None else 1
        self.probe_set = build_probes(self.region, scene.probes, axis=axis)
        every = scene.time.record_every
        self.recorder = ProbeRecorder(self.probe_set, self.n_steps // every + 1)
        self.integrator = CentralDifference(self.region, self.dt)

    def run(self, progress: bool | None = None) -> RunResult:
        integ, rec, region = self.integrator, self.recorder, self.region
        every = self.scene.time.record_every
        idx = self.probe_set.all_particles
        u2 = integ.u.reshape(-1, 3)
        v2 = integ.v.reshape(-1, 3)
        show = sys.stderr.isatty() if progress is None else progress
        t_start = _time.perf_counter()
        last = t_start
        for n in range(integ.step_index, self.n_steps):
            integ.compute_force()
            if n % every == 0:
                u_p, v_before = u2[idx].copy(), v2[idx].copy()
                stress = region.stress(idx)
                integ.advance()
                rec.record(n * self.dt, u_p, v_before, v2[idx], stress)
            else:
                integ.advance()
            if show and _time.perf_counter() - last > 0.5:
                last = _time.perf_counter()
                _progress(n + 1, self.n_steps, last - t_start)
        wall = _time.perf_counter() - t_start
        if show:
            _progress(self.n_steps, self.n_steps, wall, end=True)
        steps = self.n_steps
        summary = {
            "dlsm_plugin_version": __version__,
            "n_particles": region.n_owned,
            "n_ghosts": region.n_particles - region.n_owned,
            "n_bonds": int(region.nbr.shape[0] // 2 + region.pairs.n_bonds),
            "n_joint_bonds": int(region.pairs.n_bonds),
            "dt": self.dt,
            "dt_critical": self.dt_critical,
            "n_steps": steps,
            "duration": steps * self.dt,
            "wall_time_s": wall,
            "build_time_s": self.build_time,
            "dt_estimate_time_s": self.dt_time,
            "particle_steps_per_s": region.n_owned * steps / wall if wall > 0 else float("nan"),
            "alpha": region.alpha,
            "kn": float(np.max(region.kn)) if region.kn.size else 0.0,
            "diameter": self.scene.diameter,
        }
        return RunResult(rec.time[:rec.count].copy(), rec.as_dict(), summary, region)


def _progress(n, total, elapsed, end=False):
    rate = n / elapsed if elapsed > 0 else 0.0
    eta = (total - n) / rate if rate > 0 else float("inf")
    width = 30
    fill = int(width * n / total) if total else width
    sys.stderr.write(f"\r[{'#' * fill}{'.' * (width - fill)}] {n}/{total} steps  {rate:,.0f} steps/s  ETA {eta:5.1f} s")
    if end:
        sys.stderr.write("\n")
    sys.stderr.flush()


def run_scene(scene: Scene, progress: bool | None = None) -> RunResult:
    """Build and run a scene; returns time, probe histories and the summary."""
    return Simulation(scene).run(progress=progress)


def write_run(result: RunResult, out: str | Path, scene: Scene) -> None:
    """``out/probes.h5`` and ``out/summary.json`` (atomic)."""
    import json

    from .io import write_json, write_probes_h5

    out = Path(out)
    probes = {name: dict(fields) for name, fields in result.probes.items()}
    for p in scene.probes:
        probes[p.name]["point"] = p.point
    attrs = {"dlsm_plugin_version": __version__, "units": "SI",
             "scene": json.dumps(scene.raw, default=str) if scene.raw else ""}
    write_probes_h5(out / "probes.h5", result.time, probes, attrs)
    write_json(out / "summary.json", result.summary)
