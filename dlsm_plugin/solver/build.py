"""The particle model of a scene, built in one order for every geometry:

    scene -> geometry -> lattice (+ joints) -> region -> boundaries -> source

The geometry is the box of ``[domain]`` (:class:`~dlsm_plugin.geometry.box.Box`), the gmsh model
of ``[geometry]`` (:class:`~dlsm_plugin.geometry.gmsh.GmshDomain`: physical volumes with a
material each, boundary conditions on named surfaces), or the particle part of a coupled scene
(:class:`~dlsm_plugin.geometry.box.BoxPart`, built by ``coupling.model`` through
:func:`build_particles`). The lattice is the ``[lattice] kind`` registered in
``dlsm_plugin.lattices``; the face conditions are the :class:`~dlsm_plugin.boundaries.kinds.BoundaryKind`
objects named in ``[boundaries]`` (group ``dlsm_plugin.boundaries``).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from dlsm_plugin import registry
from dlsm_plugin.boundaries.apply import apply_boundaries
from dlsm_plugin.boundaries.faces import add_plane_wave_source, face_layer
from dlsm_plugin.boundaries.kinds import boundary_kind
from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.box import Box
from dlsm_plugin.geometry.gmsh import GmshDomain
from dlsm_plugin.joints.cut import cut_bonds
from dlsm_plugin.joints.shares import balance_shares
from dlsm_plugin.lattice.trim import trim_lattice
from dlsm_plugin.lattice.volumes import cell_density, prune_lattice
from dlsm_plugin.ranks import SERIAL, Ranks
from dlsm_plugin.regions.particles import ParticleRegion, SourceTerm
from dlsm_plugin.scene.parse import Scene


def scene_geometry(scene: Scene):
    """What a scene's particles fill: its gmsh model, else its box."""
    return scene.geometry if getattr(scene, "geometry", None) is not None else scene.domain


def build_region(scene: Scene, ranks: Ranks = SERIAL) -> ParticleRegion:
    """Lattice, joints, material, boundaries and source of a box or gmsh scene (no time stepping).

    A ``[lattice] shear = "paper"`` model with nu > 0.25 is refused if its K is indefinite
    (:func:`dlsm_plugin.regions.stability.check_definite`). ``ranks``: this MPI rank's part only."""
    from dlsm_plugin.regions.stability import check_scene_region

    return check_scene_region(scene, build_particles(scene, scene_geometry(scene), ranks=ranks))


class _Stages:
    """Seconds per build stage into ``timings`` (a dict, or None: nothing recorded)."""

    def __init__(self, timings: dict | None):
        self.timings, self.t0 = timings, time.perf_counter()

    def mark(self, stage: str) -> None:
        if self.timings is not None:
            t = time.perf_counter()
            self.timings[stage] = self.timings.get(stage, 0.0) + t - self.t0
            self.t0 = t


def build_particles(scene: Scene, geometry, timings: dict | None = None, ranks: Ranks = SERIAL) -> ParticleRegion:
    """The particle region of ``scene`` filling ``geometry``, without the definiteness check (the
    coupled builder checks the whole coupled region). ``timings``: a dict that receives the
    seconds of each stage (lattice, joints, region, boundaries, formulation, source).

    ``ranks``: under MPI, this rank's part: its slab of lattice planes and their margin
    (:mod:`dlsm_plugin.parallel`), built as one rank builds the whole, then made the rank's part."""
    clock = _Stages(timings)
    partition = lattice_partition(scene, geometry, ranks) if ranks.distributed else None
    window = None if partition is None else partition.window(ranks.rank)
    lattice = build_lattice(scene, geometry, window)
    material_of, materials, rho_of_volume = _materials(scene, geometry, lattice)
    clock.mark("lattice")

    def cut(lattice, material_of):
        return cut_bonds(
            lattice,
            scene.joints,
            scene.material,
            getattr(geometry, "box", geometry),
            material_of=material_of,
            materials=materials,
            ranks=ranks,
        )

    rock_mask, pairs = cut(lattice, material_of)
    # corner slivers (a rotated lattice's ragged corner, a joint's wedge at a face): particles whose
    # rock bonds do not span 3D are trimmed before anything else reads the lattice
    trimmed, old, n_trimmed = trim_lattice(lattice, rock_mask, ranks, window)
    if n_trimmed:
        if int(ranks.sum(int(trimmed.n_core))) == 0:
            raise _fill_error(scene, geometry, ValueError("no particle has enough bonds for a strain fit"))
        lattice = trimmed
        if old is not None:
            material_of = material_of[old]
        rock_mask, pairs = cut(lattice, material_of)  # on every rank (a joint's area is shared over them)
    clock.mark("joints")
    try:
        region = ParticleRegion(
            lattice,
            material_of,
            materials,
            pairs=pairs,
            rock_mask=rock_mask,
            shear=scene.shear,
            defer_formulation=True,
            bond_law=scene.bond_law,
        )
    except ValueError as exc:
        if isinstance(exc, SceneError):
            raise
        raise _fill_error(scene, geometry, exc) from None
    region.ranks = ranks  # face layers share their area over the ranks
    region.trimmed_particles = n_trimmed  # the whole model's (summary.json "trimmed_particles")
    if getattr(scene, "initial_stress", None) is not None:
        region.initial_stress = np.asarray(scene.initial_stress, float)
    if len(materials) > 1:  # cells across two volumes: their mean density
        rho = cell_density(
            geometry,
            lattice.positions,
            lattice.diameter,
            lattice.rotation,
            rho_of_volume,
            np.array([m.rho for m in materials])[material_of],
        )
        region.mass3 = rho * lattice.volume
        region.mass = np.repeat(region.mass3, 3)
    clock.mark("region")
    apply_boundaries(region, geometry, scene.boundaries)
    clock.mark("boundaries")
    region.update_formulation()  # held dofs can certify paper particles beside them (hybrid)
    clock.mark("formulation")
    if scene.joints and scene.joint_shares == "balanced":  # the cut bonds' shares per particle (docs/theory.md)
        balance_shares(region, scene.joints, ranks, box=geometry if isinstance(geometry, Box) else None)
        clock.mark("shares")
    if scene.source is not None:
        add_source(region, geometry, scene.source)
    clock.mark("source")
    if partition is not None:
        from dlsm_plugin.parallel.halo import distribute

        distribute(region, partition, ranks)
        clock.mark("halo")
    return region


def _periodic_axes(scene: Scene) -> tuple[bool, bool, bool]:
    """Per global axis: is its min face a periodic kind."""
    return tuple(  # type: ignore[return-value]
        boundary_kind(scene.boundaries.get(f"{a}min", "free"), f"boundaries.{a}min").periodic for a in "xyz"
    )


def _lattice_origin(scene: Scene, geometry):
    origin = getattr(geometry, "lattice_origin", None)  # fixed by the geometry (a coupled scene's FE grid)
    return getattr(scene, "lattice_origin", None) if origin is None else origin


def lattice_partition(scene: Scene, geometry, ranks: Ranks):
    """The slabs of lattice planes the ranks own (:func:`dlsm_plugin.parallel.partition.slab_partition`),
    balanced by the particles per plane (``lattice.cubic.plane_counts``: counted, not built)."""
    from dlsm_plugin.lattice.cubic import index_range, lattice_periods, plane_counts, rotation_z
    from dlsm_plugin.parallel.partition import cut_axis, slab_partition

    if scene.lattice_kind != "cubic":
        raise SceneError("lattice.kind", scene.lattice_kind, "runs on one MPI rank only (allowed under MPI: cubic)")
    d, rot = scene.diameter, rotation_z(scene.rotation_deg)
    origin = _lattice_origin(scene, geometry)
    origin = np.asarray(geometry.bounds[0] if origin is None else origin, float)  # cubic_lattice's default
    periods = lattice_periods(geometry, d, rot, _periodic_axes(scene))
    imin, imax = index_range(geometry, d, rot, origin)
    counts = plane_counts(geometry, d, scene.rotation_deg, origin, _periodic_axes(scene), cut_axis(imin, imax, periods))
    return slab_partition(imin, imax, periods, ranks.size, counts=counts)


def build_lattice(scene: Scene, geometry, window=None):
    """The ``[lattice] kind`` filling ``geometry``; periodic along the axes whose min face is a
    periodic kind; in gmsh volumes, nodes without a 3D bond star (sharp corners) are dropped.
    ``window``: one MPI rank's planes (``lattice.cubic.cubic_lattice``)."""
    kind: Any = registry.get(registry.LATTICES, scene.lattice_kind, "lattice.kind")
    extra = {} if window is None else {"window": window}
    lattice = kind.build(
        geometry,
        scene.diameter,
        scene.rotation_deg,
        origin=_lattice_origin(scene, geometry),
        periodic=_periodic_axes(scene),
        jitter=scene.jitter,
        seed=scene.jitter_seed,
        **extra,
    )
    if isinstance(geometry, GmshDomain) and lattice.ghost_master.size == 0:
        lattice = prune_lattice(lattice)
    return lattice


def add_source(region: ParticleRegion, geometry, source) -> None:
    """The scene's plane-wave source on its face (box) or planar surface (gmsh, with the source's
    outward normal); nothing where the particles do not reach the face (coupled scenes)."""
    name = source.surface or source.face
    layer = face_layer(region, geometry, name, "source.surface" if source.surface else None)
    if layer is None:
        if region.ranks.distributed:  # a rank away from the face: the same sources on every rank
            region.sources.append(SourceTerm(np.zeros(0, np.int64), np.zeros(0), np.zeros(3), source.pulse))
        return
    if source.normal is not None:
        layer = replace(layer, normal=np.asarray(source.normal, float))
    add_plane_wave_source(region, layer, source.pulse, source.quantity, source.polarization)


def _materials(scene: Scene, geometry, lattice):
    """(material_of, materials, rho_of_volume): one material, or one per gmsh volume (``[materials.<name>]``)."""
    if not isinstance(geometry, GmshDomain):
        return np.zeros(lattice.n_particles, np.int32), [scene.material], None
    dom, d = geometry, lattice.diameter
    vid = dom.locate(lattice.positions, tol=1e-9 * d)
    if np.any(vid < 0):  # cannot happen for nodes the lattice kept; be safe at tolerance edges
        vid[vid < 0] = 0
    counts = np.bincount(vid, minlength=len(dom.volume_names))
    for k, name in enumerate(dom.volume_names):
        if counts[k] == 0:
            raise SceneError(
                "lattice.diameter",
                d,
                f"physical volume '{name}' (volume {dom.volume_of(name):.3g} m^3) holds no particle; use a smaller d",
            )
    materials, mat_of_volume = [], np.zeros(len(dom.volume_names), np.int32)
    for k, name in enumerate(dom.volume_names):
        m = scene.materials.get(name, scene.material)
        if m not in materials:
            materials.append(m)
        mat_of_volume[k] = materials.index(m)
    return mat_of_volume[vid], materials, np.array([m.rho for m in materials])[mat_of_volume]


def _fill_error(scene: Scene, geometry, exc: Exception) -> SceneError:
    """The error for a particle left without a 3D bond star."""
    if isinstance(geometry, GmshDomain):
        return SceneError(
            "lattice.diameter",
            scene.diameter,
            f"leaves a particle without a 3D bond star ({exc}); try another d or lattice.origin",
        )
    return coarse_lattice_error(scene, exc)


def coarse_lattice_error(scene: Scene, exc: Exception) -> SceneError:
    """The error for a lattice too coarse for its box (a particle without a 3D bond star, e.g. a
    lattice as wide as the box at 45 deg): name the two keys to change."""
    assert not isinstance(scene.domain, GmshDomain)  # a box scene (gmsh scenes: _fill_error)
    box = [list(scene.domain.lo), list(scene.domain.hi)]
    return SceneError(
        "lattice.diameter",
        scene.diameter,
        f"is too coarse for domain.box = {box} at lattice.rotation_deg = {scene.rotation_deg:g} "
        f"({exc}); use a smaller lattice.diameter or a larger domain.box",
    )


__all__ = ["build_region", "build_particles", "build_lattice", "add_source", "scene_geometry", "coarse_lattice_error"]
