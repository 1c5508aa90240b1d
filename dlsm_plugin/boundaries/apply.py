"""Boundary conditions on a particle region: a :class:`~dlsm_plugin.boundaries.kinds.BoundaryKind`
applied to a face layer, whatever the geometry (box face, gmsh surface, coupled scene's outer face).

A kind holds dofs (``region.fixed``) and/or absorbs (the dashpot of Eqs 7-8,
:func:`dlsm_plugin.boundaries.dashpot.add_dashpot`: diagonal on a face normal to an axis, the
3x3 blocks with an explicit off-diagonal part on an inclined one); periodic faces are made by
the lattice (ghost images), so they add nothing here.
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.boundaries.dashpot import add_dashpot
from dlsm_plugin.boundaries.faces import FaceLayer, face_layer
from dlsm_plugin.boundaries.kinds import BoundaryKind, boundary_kind
from dlsm_plugin.errors import SceneError


def normal_axis(layer: FaceLayer, kind: BoundaryKind, key: str) -> int:
    """The axis of a layer's normal, for a kind holding the normal component: the layer must be
    planar and normal to x, y or z (a SceneError naming ``key`` otherwise)."""
    n = layer.mean_normal
    axis = int(np.argmax(np.abs(n)))
    if not layer.is_planar() or abs(abs(n[axis]) - 1.0) > 1e-6:
        what = "a roller needs" if kind.name == "roller" else f"'{kind.name}' holds the normal component: it needs"
        raise SceneError(
            key,
            kind.name,
            f"{what} a planar surface normal to x, y or z (surface '{layer.name}' has "
            f"normal {np.round(n, 4).tolist()}); use viscous, fixed or free",
        )
    return axis


def apply_boundary(region, layer: FaceLayer, kind: str | BoundaryKind, key: str) -> None:
    """Add one face condition (a kind or its registered name) to the region's fixed dofs and dashpots."""
    kind = boundary_kind(kind, key)
    if not kind.acts:
        return
    p = layer.particles
    if kind.holds != "none":
        for c in kind.components(normal_axis(layer, kind, key) if kind.holds == "normal" else None):
            region.fixed[3 * p + c] = True
    if kind.absorbing:
        add_dashpot(region, p, layer.normals, layer.area)


def apply_boundaries(region, geometry, boundaries: dict) -> None:
    """Every ``[boundaries]`` entry (face or surface name -> kind name) on the region: a layer per
    plane part of the face (a gmsh group such as "sides" acts like separate box faces: an edge
    particle gets the dashpot or roller of both), no layer where the particles do not reach it."""
    for name, kind_name in boundaries.items():
        key = f"boundaries.{name}"
        kind = boundary_kind(kind_name, key)
        if not kind.acts:
            continue
        for part in geometry.surface_parts(name):
            layer = face_layer(region, geometry, part, key)
            if layer is not None:
                apply_boundary(region, layer, kind, key)


__all__ = ["apply_boundary", "apply_boundaries", "normal_axis"]
