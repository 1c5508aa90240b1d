"""Face layers: the particles a named face or surface acts on, with their face areas and normals,
and the plane-wave source that enters through an absorbing face.

One function, :func:`face_layer`, for every geometry:

* a box face (:class:`~dlsm_plugin.geometry.box.Box`): every particle whose cell reaches the face
  plane (within d/2 of it for a lattice aligned with the face: the particles on the face;
  d/sqrt(2) at 45 deg). The face area is shared over the layer in proportion to the particles'
  tributary volumes, so a face particle of an aligned lattice gets d^2 (edge d^2/2, corner
  d^2/4) and the dashpots sum to exactly rho Cp times the face area;
* a gmsh surface (:class:`~dlsm_plugin.geometry.gmsh.GmshDomain`, a physical surface or one
  plane part of it): every particle within d/2 of its triangles; the surface's real area is
  shared the same way and each particle takes the outward normal of its nearest triangle;
* the particle part of a coupled scene (:class:`~dlsm_plugin.geometry.box.BoxPart`) on a face
  of the box: the particles on the face plane, each with its own share 2 V / d (d^2 in the
  face, d^2/2 on a face edge, also where the face meets the FE mesh); none when the part does
  not reach the face.

Plane-wave source on a viscous face: the incident particle velocity v_in(t) enters as the
traction 2 rho Cp v_in(t) along the inward normal (2 rho Cs v_in along a tangent for S waves);
the 2 overcomes the face's own dashpot, so returning waves are still absorbed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.box import Box, BoxPart
from dlsm_plugin.geometry.gmsh import GmshDomain
from dlsm_plugin.regions.particles import ParticleRegion, SourceTerm


@dataclass(frozen=True)
class FaceLayer:
    """The particles of a face, their face areas and outward unit normal(s).

    ``normal`` is (3,) for a plane face, or (k, 3), one per particle, for a gmsh surface.
    """

    particles: np.ndarray  # (k,) int64
    area: np.ndarray  # (k,) tributary face area [m^2]
    normal: np.ndarray  # (3,) or (k, 3) outward unit normal(s)
    name: str = ""

    @property
    def normals(self) -> np.ndarray:
        """(k, 3) the outward normal of every particle."""
        n = np.asarray(self.normal, float)
        return n if n.ndim == 2 else np.broadcast_to(n, (len(self.particles), 3))

    @property
    def mean_normal(self) -> np.ndarray:
        """The mean outward normal (the normal of a planar face), unit length."""
        n = np.asarray(self.normal, float)
        n = n.mean(axis=0) if n.ndim == 2 else n
        return n / np.linalg.norm(n)

    def is_planar(self, tol: float = 1e-6) -> bool:
        return bool(np.all(self.normals @ self.mean_normal > 1.0 - tol))


def face_layer(region: ParticleRegion, geometry, name: str, key: str | None = None) -> FaceLayer | None:
    """The layer of face (or surface) ``name`` of ``geometry`` (see the module docstring).

    ``key`` names the scene key in the error when a box face or a gmsh surface holds no particle
    (default ``boundaries.<name>``); the particle part of a coupled scene gives None then.
    """
    key = f"boundaries.{name}" if key is None else key
    if isinstance(geometry, BoxPart):
        return _part_face_layer(region, geometry.box, name)
    if isinstance(geometry, Box):
        return _box_face_layer(region, geometry, name, key)
    if isinstance(geometry, GmshDomain):
        return _surface_layer(region, geometry, name, key)
    raise TypeError(f"no face layer for a geometry of type {type(geometry).__name__}")


def _box_face_layer(region: ParticleRegion, domain: Box, face: str, key: str) -> FaceLayer | None:
    d = region.lattice.diameter
    dist = domain.face_distance(face, region.X[: region.n_owned])
    # the particles whose cells (cubes of side d along the lattice axes) reach the face plane:
    # within d/2 for an aligned lattice, d/sqrt(2) at 45 deg
    half_extent = 0.5 * d * float(np.abs(region.lattice.rotation.T @ domain.face_normal(face)).sum())
    idx = np.flatnonzero(dist < half_extent * (1.0 - 1e-9))
    total = _layer_volume(region, idx)
    if total == 0.0:
        raise SceneError(key, face, "no particle lies on this face")
    if idx.size == 0:  # an MPI rank away from the face
        return None
    area = domain.face_area(face) * region.lattice.volume[idx] / total
    return FaceLayer(idx, area, domain.face_normal(face), face)


def _layer_volume(region: ParticleRegion, idx: np.ndarray) -> float:
    """The tributary volume of a face layer's particles ``idx``: over every MPI rank (each particle
    counted by the rank owning it, ``lattice.n_core``); the plain sum on one rank."""
    vol = region.lattice.volume[idx]
    if not region.ranks.distributed:
        return float(vol.sum())
    return float(region.ranks.sum(float(vol[idx < region.lattice.n_core].sum())))


def _part_face_layer(region: ParticleRegion, box: Box, face: str) -> FaceLayer | None:
    d = region.lattice.diameter
    dist = box.face_distance(face, region.X)
    idx = np.flatnonzero(dist < 0.5 * d * (1.0 - 1e-9))
    if idx.size == 0:
        return None
    return FaceLayer(idx, 2.0 * region.lattice.volume[idx] / d, box.face_normal(face), face)


def _surface_layer(region: ParticleRegion, domain: GmshDomain, name: str, key: str) -> FaceLayer | None:
    d = region.lattice.diameter
    dist, nrm = domain.surface_distance(name, region.X, radius=0.5 * d)
    idx = np.flatnonzero(dist < 0.5 * d * (1.0 - 1e-9))
    total = _layer_volume(region, idx)
    if total == 0.0:
        raise SceneError(key, name, f"no particle lies within d/2 = {0.5 * d:g} m of this surface")
    if idx.size == 0:  # an MPI rank away from the surface
        return None
    area = domain.surface_area(name) * region.lattice.volume[idx] / total
    return FaceLayer(idx, area, nrm[idx], name)


def add_plane_wave_source(
    region: ParticleRegion, layer: FaceLayer, pulse, quantity: str = "velocity", polarization: str | np.ndarray = "p"
) -> SourceTerm:
    """Plane wave entering through an absorbing plane face: F_i = 2 Z A_i v_in(t) (or 2 A_i sigma_in)."""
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


__all__ = ["FaceLayer", "face_layer", "add_plane_wave_source"]
