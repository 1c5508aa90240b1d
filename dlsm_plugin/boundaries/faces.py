"""Face boundary conditions of a particle region: free, roller, fixed, viscous (Eqs 7-9), and the
plane-wave source that enters through an absorbing face.

A face's particle layer is every particle whose cell reaches the face plane (within d/2 of it for
a lattice aligned with the face: the particles on the face; d/sqrt(2) at 45 deg). The face area is shared over the layer in proportion to the
particles' tributary volumes, so a face particle of an aligned lattice gets d^2 (edge d^2/2,
corner d^2/4) and the dashpots sum to exactly rho Cp times the face area.

Viscous face (Lysmer-Kuhlemeyer, Eqs 7-8, with the particle's face area for A):
    t_n = -rho Cp v_n,   t_s = -rho Cs v_s
Plane-wave source on a viscous face: the incident particle velocity v_in(t) enters as the
traction 2 rho Cp v_in(t) along the inward normal (2 rho Cs v_in along a tangent for S waves);
the 2 overcomes the face's own dashpot, so returning waves are still absorbed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.box import FACES
from dlsm_plugin.regions.particles import ParticleRegion, SourceTerm

BOUNDARY_KINDS = ("free", "roller", "fixed", "viscous", "periodic")
#: Component-wise holds, e.g. "fixed-yz" holds u_y and u_z and leaves u_x free (a plane S wave
#: polarised along x needs this on the faces normal to x).
COMPONENT_KINDS = tuple(f"fixed-{c}" for c in ("x", "y", "z", "xy", "xz", "yz"))


def is_boundary_kind(kind) -> bool:
    return kind in BOUNDARY_KINDS or kind in COMPONENT_KINDS


@dataclass(frozen=True)
class FaceLayer:
    particles: np.ndarray   # (k,) int64
    area: np.ndarray        # (k,) tributary face area [m^2]
    normal: np.ndarray      # (3,) outward unit normal


def face_layer(region: ParticleRegion, domain, face: str) -> FaceLayer:
    d = region.lattice.diameter
    dist = domain.face_distance(face, region.X[: region.n_owned])
    # the particles whose cells (cubes of side d along the lattice axes) reach the face plane:
    # within d/2 for an aligned lattice, d/sqrt(2) at 45 deg
    half_extent = 0.5 * d * float(np.abs(region.lattice.rotation.T @ domain.face_normal(face)).sum())
    idx = np.flatnonzero(dist < half_extent * (1.0 - 1e-9))
    if idx.size == 0:
        raise SceneError(f"boundaries.{face}", face, "no particle lies on this face")
    vol = region.lattice.volume[idx]
    area = domain.face_area(face) * vol / vol.sum()
    return FaceLayer(idx, area, domain.face_normal(face))


def _dof_frame(normal: np.ndarray) -> np.ndarray:
    """Rows: normal and two tangents."""
    n = normal / np.linalg.norm(normal)
    a = np.eye(3)[np.argmin(np.abs(n))]
    t1 = np.cross(n, a)
    t1 /= np.linalg.norm(t1)
    return np.array([n, t1, np.cross(n, t1)])


def apply_boundary(region: ParticleRegion, layer: FaceLayer, kind: str, key: str) -> None:
    """Add one face condition to the region's fixed dofs and dashpots."""
    if not is_boundary_kind(kind):
        raise SceneError(key, kind, f"allowed: {', '.join(BOUNDARY_KINDS + COMPONENT_KINDS)}")
    axis = int(np.argmax(np.abs(layer.normal)))
    if kind in ("free", "periodic"):   # periodic sides are made by the lattice (ghost images)
        return
    if kind.startswith("fixed-"):
        for c in kind[6:]:
            region.fixed[3 * layer.particles + "xyz".index(c)] = True
        return
    if kind in ("roller", "fixed"):
        if kind == "fixed":
            for c in range(3):
                region.fixed[3 * layer.particles + c] = True
        else:
            region.fixed[3 * layer.particles + axis] = True
        return
    # viscous: diagonal dashpots on an axis-aligned face: normal dof rho Cp A, tangents rho Cs A
    mat = region.material_of[layer.particles]
    Z = np.array([m.Z for m in region.materials])[mat]
    Zs = np.array([m.Zs for m in region.materials])[mat]
    for c in range(3):
        coeff = Z if c == axis else Zs
        region.damping[3 * layer.particles + c] += coeff * layer.area


def add_plane_wave_source(region: ParticleRegion, layer: FaceLayer, pulse, quantity: str = "velocity",
                          polarization: str | np.ndarray = "p") -> SourceTerm:
    """Plane wave entering through an absorbing face: F_i = 2 Z A_i v_in(t) (or 2 A_i sigma_in)."""
    mat = region.material_of[layer.particles]
    inward = -layer.normal
    if isinstance(polarization, str) and polarization == "p":
        direction = inward
        Z = np.array([m.Z for m in region.materials])[mat]
    else:
        direction = np.asarray(polarization, float)
        direction = direction - np.dot(direction, inward) * inward
        direction /= np.linalg.norm(direction)
        Z = np.array([m.Zs for m in region.materials])[mat]
    if quantity == "velocity":
        weights = 2.0 * Z * layer.area
    elif quantity == "stress":
        weights = 2.0 * layer.area
    else:
        raise SceneError("source.quantity", quantity, "allowed: velocity, stress")
    term = SourceTerm(layer.particles, weights, direction, pulse)
    region.sources.append(term)
    return term


__all__ = ["FACES", "BOUNDARY_KINDS", "COMPONENT_KINDS", "is_boundary_kind", "FaceLayer", "face_layer", "apply_boundary", "add_plane_wave_source"]
