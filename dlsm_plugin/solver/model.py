"""What the one run loop (:class:`dlsm_plugin.solver.simulation.Simulation`) needs from a model.

A :class:`Model` is built from a scene by a builder registered by name in the entry-point group
``dlsm_plugin.regions`` (:data:`dlsm_plugin.registry.REGIONS`): ``particles`` (this module's
:func:`build_particle_model`) unless a scene section selects another (``[fem]`` selects
``coupled``, :mod:`coupling.run_model`) through its ``model`` attribute. :func:`build_model`
makes that choice.

The loop advances ``model.region`` with :class:`~dlsm_plugin.solver.integrator.CentralDifference`
and reads the model through three objects:

* ``model.probes(scene.probes, axis)`` -> :class:`Probes`: ``take(u, v)`` before the update of a
  record step n, ``sample(taken, v)`` after it -> (displacement (k, 3), velocity (k, 3) =
  (v[n-1/2] + v[n+1/2]) / 2, stress (k, 6)) per probe;
* ``model.field_writer(out, fields, every, state)`` -> :class:`FieldOutput` (``due(n)``,
  ``write(n, t, u_n, v_n)`` with the whole model vectors u[n] and v[n], ``state()`` for resume,
  ``close()`` -> {name: path});
* ``model.summary(wall, steps_run, fields)`` -> the model's own summary.json entries.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Protocol, cast, runtime_checkable

import numpy as np

from dlsm_plugin import registry
from dlsm_plugin.errors import SceneError
from dlsm_plugin.regions.base import Region


@runtime_checkable
class Probes(Protocol):
    names: list[str]

    def take(self, u: np.ndarray, v: np.ndarray) -> object:
        """What a record of step n needs from u[n], v[n-1/2] (before the update)."""

    def sample(self, taken: object, v_after: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(displacement (k, 3), velocity (k, 3), stress (k, 6)) per probe, given v[n+1/2]."""


@runtime_checkable
class FieldOutput(Protocol):
    def due(self, step: int) -> bool: ...

    def write(self, step: int, t: float, u: np.ndarray, v: np.ndarray) -> object:
        """Fields of step n at t = n dt from the whole model vectors u[n] and v[n] (what it returns is unused)."""

    def state(self) -> dict:
        """JSON-able: the snapshots on disk (a resumed run's writer continues from it)."""

    def close(self) -> dict:
        """{name: path} of the files written."""


@runtime_checkable
class Model(Protocol):
    name: str  # the registered builder's name ("particles", "coupled")
    what: str  # how errors name it ("this model")
    region: Region  # what the integrator advances
    build_time: float  # s

    @property
    def n_particles(self) -> int:
        """Owned particles (the particle-steps/s figure)."""

    def probes(self, probes, axis: int) -> Probes: ...

    def field_writer(self, out: Path, fields, every: int, state: dict | None) -> FieldOutput: ...

    def summary(self, wall: float, steps_run: int, fields: dict) -> dict: ...


class ParticleModel:
    """A scene's particle model: the :class:`~dlsm_plugin.regions.particles.ParticleRegion` of
    :func:`dlsm_plugin.solver.build.build_region` (or one given)."""

    name = "particles"
    what = "this model"

    def __init__(self, scene, region=None, ranks=None):
        import time

        from dlsm_plugin.ranks import world
        from dlsm_plugin.solver.build import build_region

        self.scene = scene
        t0 = time.perf_counter()
        # under ``mpiexec -n N`` every rank builds and advances its slab (dlsm_plugin.parallel)
        self.ranks = (world() if region is None else region.ranks) if ranks is None else ranks
        self.region = build_region(scene, self.ranks) if region is None else region
        self.build_time = time.perf_counter() - t0

    @property
    def n_particles(self) -> int:
        """Owned particles, over every rank."""
        return int(self.ranks.sum(int(self.region.n_owned)))

    def probes(self, probes, axis: int):
        from dlsm_plugin.solver.probes import ParticleProbes, build_joint_probes, build_probes

        points = [p for p in probes if not getattr(p, "joint", "")]
        joints = [p for p in probes if getattr(p, "joint", "")]
        names = [jt.name for jt in self.scene.joints]
        js = build_joint_probes(self.region, joints, names) if joints else None
        return ParticleProbes(self.region, build_probes(self.region, points, axis=axis), js)

    def field_writer(self, out: Path, fields, every: int, state: dict | None = None) -> FieldOutput:
        from dlsm_plugin.io.fields import ParticleFieldWriter

        return ParticleFieldWriter(out, self.region, fields, every, state=state)

    def summary(self, wall: float, steps_run: int, fields: dict) -> dict:
        """Counts over every rank (a sum of each rank's own particles and of the bond entries in
        their rows, each bond being in two rows; on one rank the region's own counts)."""
        r, ranks = self.region, self.ranks
        own = r.n_owned
        joint = int(ranks.sum(int(np.count_nonzero(r.pairs.i < own))))  # joint pair entries of owned rows
        out = {
            "n_particles": int(ranks.sum(int(own))),
            "n_ghosts": int(ranks.sum(int(r.n_particles - own))),  # periodic images (and MPI margins)
            "n_bonds": (int(ranks.sum(int(r.indptr[own]))) + joint) // 2,
            "n_joint_bonds": joint // 2,
            "alpha": r.alpha,
            "shear": r.shear,  # the lattice formulation; its paper particles:
            "paper_particles": int(ranks.sum(int(np.count_nonzero(r.paper_particle[:own])))),
            "kn": float(ranks.max(r.max_kn())),
            "ranks": ranks.size,
        }
        if r.trimmed_particles:  # corner slivers without a strain fit, trimmed at the build (lattice.trim)
            out["trimmed_particles"] = int(r.trimmed_particles)
        if joint:  # how the joints' areas were shared over their cut bonds ([solver] joint_shares)
            balance = getattr(r, "share_balance", None)
            out["joint_shares"] = "area" if balance is None else "balanced"
            if balance is not None:  # bonds solved for, and those kept at A w_b / sum w_b (JS-4)
                out["joint_shares_solved"], out["joint_shares_kept"] = int(balance.bonds), int(balance.fixed)
                out["joint_shares_unbalanced"] = int(balance.unbalanced)  # left by the closest shares (JS-3b)
                out["joint_shares_impedance"] = float(balance.impedance_factor)  # JS-5's factor
        if ranks.distributed:
            out["particles_per_rank"] = ranks.bcast(ranks.gather(int(own)))
            out["partition"] = {"axis": "ijk"[r.halo.axis], "halo_planes": r.halo.depth, "margin_planes": r.halo.margin}
        return out


def build_particle_model(scene, region=None) -> ParticleModel:
    """The ``particles`` entry of ``dlsm_plugin.regions``."""
    return ParticleModel(scene, region)


def model_name(scene) -> str:
    """The registered model a scene asks for: a section's ``model`` (e.g. [fem] -> "coupled"), else "particles"."""
    name = "particles"
    for section in getattr(scene, "sections", {}) or {}:
        chosen = getattr(registry.get(registry.SCENE_SECTIONS, section, section), "model", None)
        if chosen:
            name = chosen
    return name


def build_model(scene, region=None) -> Model:
    """Build the scene's model with the builder registered under :func:`model_name`; under
    ``mpiexec -n N`` only a builder with ``distributed = True`` (the particles', the coupled one).

    ``region``: a ParticleRegion built already (particle scenes only)."""
    name = model_name(scene)
    if region is not None:
        if name != "particles":
            raise SceneError("region", type(region).__name__, f"a scene for the {name!r} model builds its own region")
        return build_particle_model(scene, region)
    build = cast(Callable[..., Model], registry.get(registry.REGIONS, name, "model"))  # a builder(scene)
    if name != "particles" and not getattr(build, "distributed", False):
        from dlsm_plugin.ranks import launched_size

        if launched_size() > 1:  # a builder that does not say it spreads its model over the ranks
            raise SceneError(
                "mpiexec -n", launched_size(), f"the {name!r} model runs on one MPI rank for now; allowed: 1"
            )
    return build(scene)


__all__ = ["FieldOutput", "Model", "ParticleModel", "Probes", "build_model", "build_particle_model", "model_name"]
