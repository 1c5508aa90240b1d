"""The particle model of a scene: geometry -> lattice and joints -> region, boundaries and source.

``build_region(scene)`` is the one entry: box scenes here, gmsh scenes through
:func:`dlsm_plugin.geometry.gmsh.build_gmsh_region`.
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.boundaries.faces import add_plane_wave_source, apply_boundary, face_layer
from dlsm_plugin.errors import SceneError
from dlsm_plugin.joints.cut import cut_bonds
from dlsm_plugin.lattice.cubic import cubic_lattice
from dlsm_plugin.regions.particles import ParticleRegion
from dlsm_plugin.scene.parse import Scene


def build_region(scene: Scene) -> ParticleRegion:
    """Lattice, joints, material, boundaries and source of a scene (no time stepping).

    A ``[lattice] shear = "paper"`` model with nu > 0.25 is refused if its K is indefinite
    (:func:`dlsm_plugin.regions.stability.check_definite`)."""
    from dlsm_plugin.regions.stability import check_scene_region

    if getattr(scene, "geometry", None) is not None:
        from dlsm_plugin.geometry.gmsh import build_gmsh_region

        return check_scene_region(scene, build_gmsh_region(scene))
    return check_scene_region(scene, _build_box_region(scene))


def coarse_lattice_error(scene: Scene, exc: Exception) -> SceneError:
    """The error for a lattice too coarse for its box (a particle without a 3D bond star, e.g. a
    lattice as wide as the box at 45 deg): name the two keys to change."""
    box = [list(scene.domain.lo), list(scene.domain.hi)]
    return SceneError("lattice.diameter", scene.diameter,
                      f"is too coarse for domain.box = {box} at lattice.rotation_deg = {scene.rotation_deg:g} "
                      f"({exc}); use a smaller lattice.diameter or a larger domain.box")


def _build_box_region(scene: Scene) -> ParticleRegion:
    """The particle region of a box scene (lattice, joints, faces, source)."""
    periodic = tuple(scene.boundaries.get(f"{a}min") == "periodic" for a in "xyz")
    lattice = cubic_lattice(scene.domain, scene.diameter, scene.rotation_deg, periodic=periodic,
                            origin=getattr(scene, "lattice_origin", None), jitter=scene.jitter,
                            seed=scene.jitter_seed)
    rock_mask, pairs = cut_bonds(lattice, scene.joints, scene.material, scene.domain)
    try:
        region = ParticleRegion(lattice, np.zeros(lattice.n_particles, np.int32), [scene.material],
                                pairs=pairs, rock_mask=rock_mask, shear=scene.shear, defer_formulation=True)
    except ValueError as exc:
        if isinstance(exc, SceneError):
            raise
        raise coarse_lattice_error(scene, exc) from None
    layers = {}
    for face, kind in scene.boundaries.items():
        if kind in ("free", "periodic"):
            continue
        layers[face] = face_layer(region, scene.domain, face)
        apply_boundary(region, layers[face], kind, f"boundaries.{face}")
    region.update_formulation()      # held dofs can certify paper particles beside them (hybrid)
    if scene.source is not None:
        layer = layers.get(scene.source.face) or face_layer(region, scene.domain, scene.source.face)
        add_plane_wave_source(region, layer, scene.source.pulse, scene.source.quantity, scene.source.polarization)
    return region


__all__ = ["build_region", "coarse_lattice_error"]
