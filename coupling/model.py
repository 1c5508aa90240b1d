"""Build the coupled FEM-DLSM model of a scene with a ``[fem]`` section.

The domain box is cut into the structured element grid of :class:`coupling.scene_fem.FEMSpec`;
grid cells inside an FEM region become finite elements (a dolfinx submesh of the box mesh), the
other cells are filled with particles (a lattice whose origin is the domain's min corner, so the
FE faces between the two are lattice planes). Outer-face conditions and the source apply to both
regions on their share of the face; the interface is found by :func:`coupling.interface.find_interface`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.boundaries.faces import COMPONENT_KINDS, FaceLayer, add_plane_wave_source, apply_boundary
from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.box import Box, face_axis_side
from dlsm_plugin.joints.cut import cut_bonds
from dlsm_plugin.lattice.cubic import cubic_lattice
from dlsm_plugin.solver.memory import check_fits, estimate_run_memory
from dlsm_plugin.regions.stability import check_scene_region
from dlsm_plugin.regions.particles import ParticleRegion

from . import fem as cf
from .interface import CoupledRegion, find_interface
from .scene_fem import FEMSpec

log = logging.getLogger(__name__)

#: Facet tag of the FEM boundary shared with the particles (the outer faces are 1..6).
INTERFACE_TAG = 7


@dataclass(frozen=True)
class CellUnion:
    """The closed union of some cells of a structured grid (the particle domain of a scene).

    Attributes:
        lo: grid origin [m]; h: cell size per axis [m]; mask: (nx, ny, nz) cells in the union.
    """

    lo: tuple
    h: tuple
    mask: np.ndarray

    @property
    def bounds(self):
        idx = np.argwhere(self.mask)
        lo, h = np.asarray(self.lo), np.asarray(self.h)
        return lo + idx.min(axis=0) * h, lo + (idx.max(axis=0) + 1) * h

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        p = np.atleast_2d(np.asarray(points, float))
        lo, h = np.asarray(self.lo), np.asarray(self.h)
        shape = np.asarray(self.mask.shape)
        s = (p - lo) / h
        t = tol / h
        cand = (np.floor(s - t).astype(np.int64), np.floor(s + t).astype(np.int64))
        out = np.zeros(p.shape[0], dtype=bool)
        for a in (0, 1):
            for b in (0, 1):
                for c in (0, 1):
                    ijk = np.stack([cand[a][:, 0], cand[b][:, 1], cand[c][:, 2]], axis=1)
                    ok = np.all((ijk >= 0) & (ijk < shape), axis=1)
                    hit = np.zeros(p.shape[0], dtype=bool)
                    hit[ok] = self.mask[ijk[ok, 0], ijk[ok, 1], ijk[ok, 2]]
                    out |= hit
        return out.reshape(np.shape(points)[:-1])

    def as_box(self) -> Box | None:
        """The union as a :class:`Box` when it is one (then joint areas are exact)."""
        idx = np.argwhere(self.mask)
        i0, i1 = idx.min(axis=0), idx.max(axis=0) + 1
        if self.mask[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]].all():
            lo, hi = self.bounds
            return Box(tuple(lo.tolist()), tuple(hi.tolist()))
        return None


@dataclass
class CoupledModel:
    """A scene's coupled model: the Region for the integrator and its parts."""

    region: CoupledRegion
    particles: ParticleRegion | None
    fem: "cf.FEMRegion"
    spec: FEMSpec
    particle_domain: CellUnion | Box | None
    fem_mesh: "cf.FEMMesh"
    build_times: dict


# --------------------------------------------------------------------------------------------
# Pieces
# --------------------------------------------------------------------------------------------
def grid_fem_mesh(domain: Box, spec: FEMSpec, fem_cells: np.ndarray) -> "cf.FEMMesh":
    """The FEM mesh: box mesh of the domain (size h), restricted to the FEM cells when needed.

    Facet tags: the outer faces 1..6 (``coupling.fem.BOX_FACES``) and the interface 7.
    """
    from dolfinx import mesh as dmesh

    full = cf.box_mesh((domain.lo, domain.hi), spec.h, cell=spec.cell)
    if fem_cells.all():
        return full
    msh = full.mesh
    tdim = msh.topology.dim
    n_cells = msh.topology.index_map(tdim).size_local
    mid = dmesh.compute_midpoints(msh, tdim, np.arange(n_cells, dtype=np.int32))
    ijk = np.floor((mid - np.asarray(domain.lo)) / np.asarray(spec.h)).astype(np.int64)
    ijk = np.clip(ijk, 0, np.asarray(fem_cells.shape) - 1)
    keep = np.flatnonzero(fem_cells[ijk[:, 0], ijk[:, 1], ijk[:, 2]]).astype(np.int32)
    sub = dmesh.create_submesh(msh, tdim, keep)[0]
    fdim = tdim - 1
    sub.topology.create_connectivity(fdim, tdim)
    facets = dmesh.locate_entities_boundary(sub, fdim, lambda x: np.ones(x.shape[1], dtype=bool))
    fmid = dmesh.compute_midpoints(sub, fdim, facets)
    tags = np.full(facets.size, INTERFACE_TAG, dtype=np.int32)
    lo, hi = domain.bounds
    tol = 1e-9 * float(domain.size.max())
    for name, tag in cf.BOX_FACES.items():
        axis, side = face_axis_side(name)
        plane = hi[axis] if side > 0 else lo[axis]
        tags[np.abs(fmid[:, axis] - plane) < tol] = tag
    order = np.argsort(facets)
    ft = dmesh.meshtags(sub, fdim, facets[order].astype(np.int32), tags[order])
    return cf.FEMMesh(mesh=sub, facet_tags=ft, face_ids={**cf.BOX_FACES, "interface": INTERFACE_TAG})


def outer_face_layer(region: ParticleRegion, domain: Box, face: str) -> FaceLayer | None:
    """Particles on an outer face of the domain, with their share of the face area.

    On an aligned lattice a particle on the face plane owns half a cell across it, so its face
    area is 2 V / d (d^2 in the face, d^2/2 on a face edge, also where the face meets the FEM).
    """
    d = region.lattice.diameter
    dist = domain.face_distance(face, region.X)
    idx = np.flatnonzero(dist < 0.5 * d * (1.0 - 1e-9))
    if idx.size == 0:
        return None
    return FaceLayer(idx, 2.0 * region.lattice.volume[idx] / d, domain.face_normal(face))


def fem_has_face(fmesh: "cf.FEMMesh", face: str) -> bool:
    ft = fmesh.facet_tags
    return ft is not None and ft.find(fmesh.face_ids[face]).size > 0


@dataclass(frozen=True)
class ScaledPulse:
    """``scale * pulse(t)`` (a stress source entering the FE face as 2 Z (sigma / Z))."""

    pulse: object
    scale: float

    @property
    def duration(self) -> float:
        return self.pulse.duration

    def __call__(self, t):
        return self.scale * np.asarray(self.pulse(t), dtype=float)


def build_particles(scene, pdomain) -> ParticleRegion:
    """Lattice (origin at the domain's min corner), joints and material of the particle cells."""
    lattice = cubic_lattice(pdomain, scene.diameter, 0.0, origin=np.asarray(scene.domain.lo, float))
    # joint areas: the joints lie in the particle cells (checked by parse_fem), so their surface
    # inside the domain box is their surface inside the particle region
    rock_mask, pairs = cut_bonds(lattice, scene.joints, scene.material, scene.domain)
    try:
        return ParticleRegion(lattice, np.zeros(lattice.n_particles, np.int32), [scene.material],
                              pairs=pairs, rock_mask=rock_mask, shear=scene.shear, defer_formulation=True)
    except ValueError as exc:
        if isinstance(exc, SceneError):
            raise
        from dlsm_plugin.solver.build import coarse_lattice_error

        raise coarse_lattice_error(scene, exc) from None


# --------------------------------------------------------------------------------------------
# Scene -> model
# --------------------------------------------------------------------------------------------
def build_coupled(scene) -> CoupledModel:
    """The coupled model of a scene with ``scene.fem`` (all-FEM when no particle cell is left)."""
    import time

    spec: FEMSpec = scene.fem
    domain = scene.domain
    check_fits(estimate_run_memory(scene))      # before building: refuse what cannot fit
    times = {}
    t0 = time.perf_counter()
    fem_cells = spec.fem_cells(domain)
    particles = None
    pdomain = None
    if not fem_cells.all():
        union = CellUnion(tuple(domain.lo), tuple(spec.h), ~fem_cells)
        pdomain = union.as_box() or union
        particles = build_particles(scene, pdomain)
        for face, kind in scene.boundaries.items():
            if kind == "free":
                continue
            layer = outer_face_layer(particles, domain, face)
            if layer is not None:
                apply_boundary(particles, layer, kind, f"boundaries.{face}")
        particles.update_formulation()   # held dofs can certify paper particles beside them (hybrid)
        if scene.source is not None:
            layer = outer_face_layer(particles, domain, scene.source.face)
            if layer is not None:
                add_plane_wave_source(particles, layer, scene.source.pulse, scene.source.quantity,
                                      scene.source.polarization)
    times["particles_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    fmesh = grid_fem_mesh(domain, spec, fem_cells)
    bnd, components = {}, {}
    for face, kind in scene.boundaries.items():
        if kind == "free" or not fem_has_face(fmesh, face):
            continue
        if kind in COMPONENT_KINDS:
            components[face] = kind
        else:
            bnd[face] = kind
    sources = []
    src = scene.source
    if src is not None and fem_has_face(fmesh, src.face):
        shear = not (isinstance(src.polarization, str) and src.polarization == "p")
        pulse = src.pulse
        if src.quantity == "stress":
            pulse = ScaledPulse(pulse, 1.0 / (scene.material.Zs if shear else scene.material.Z))
        sources.append(cf.PlaneWaveSource(src.face, pulse, "S" if shear else "P",
                                          tuple(src.polarization) if shear else None))
    fem_region = cf.FEMRegion(fmesh, scene.material, degree=spec.degree, boundaries=bnd,
                              sources=sources, lumping=spec.lumping)
    for face, kind in components.items():
        nodes = fem_region.face_nodes(face)
        for c in kind[len("fixed-"):]:
            fem_region.fixed[3 * nodes + "xyz".index(c)] = True
    if components:   # re-zero source forces on newly held dofs
        for _, b in fem_region.source_forces:
            b[fem_region.fixed] = 0.0
    times["fem_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if particles is not None:
        itf = find_interface(particles, fem_region)
        expected = np.flatnonzero(CellUnion(tuple(domain.lo), tuple(spec.h), fem_cells).contains(
            particles.X, tol=1e-6 * scene.diameter))
        if not np.array_equal(np.sort(expected), itf.particles):
            raise RuntimeError(f"interface detection found {itf.n_particles} particles on the FE mesh, "
                               f"the grid says {expected.size}")
        region = CoupledRegion(particles, fem_region, itf)
    else:
        region = CoupledRegion(None, fem_region)
    check_scene_region(scene, region)     # shear = "paper" with nu > 0.25: refuse an indefinite K
    times["interface_s"] = time.perf_counter() - t0
    log.info("coupled model: %d particles, %d FE nodes, %d interface particles",
             region.n_particles, region.n_nodes, region.interface.n_particles)
    return CoupledModel(region, particles, fem_region, spec, pdomain, fmesh, times)


__all__ = ["CellUnion", "CoupledModel", "build_coupled", "grid_fem_mesh", "outer_face_layer"]
