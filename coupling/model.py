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

from dlsm_plugin.boundaries.kinds import boundary_kind
from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.box import Box, BoxPart, face_axis_side
from dlsm_plugin.geometry.gmsh import GmshDomain
from dlsm_plugin.ranks import world
from dlsm_plugin.regions.particles import ParticleRegion
from dlsm_plugin.regions.stability import check_scene_region
from dlsm_plugin.solver.build import build_particles
from dlsm_plugin.solver.memory import check_fits, estimate_run_memory
from dlsm_plugin.sources.pulses import Pulse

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
        if self.mask[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]].all():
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
    particle_domain: CellUnion | Box | GmshDomain | None  # GmshDomain: a gmsh scene's particle volumes
    fem_mesh: "cf.FEMMesh"
    build_times: dict
    initial_stress: np.ndarray | None = None  # (6,) [initial_stress] (xx, yy, zz, yz, xz, xy) Pa, or None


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


def fem_has_face(fmesh: "cf.FEMMesh", face: str) -> bool:
    """Whether the FE mesh has facets of ``face`` (on any rank: the same answer on every one)."""
    from mpi4py import MPI

    ft = fmesh.facet_tags
    n = 0 if ft is None else int(ft.find(fmesh.face_ids[face]).size)
    return fmesh.mesh.comm.allreduce(n, op=MPI.SUM) > 0


@dataclass(frozen=True)
class ScaledPulse:
    """``scale * pulse(t)`` (a stress source entering the FE face as 2 Z (sigma / Z))."""

    pulse: Pulse
    scale: float

    @property
    def duration(self) -> float:
        return self.pulse.duration

    def __call__(self, t):
        return self.scale * np.asarray(self.pulse(t), dtype=float)


# --------------------------------------------------------------------------------------------
# Scene -> model
# --------------------------------------------------------------------------------------------
def _fem_sources(scene, has_face) -> list:
    """The scene's plane-wave source on the FE side, when its face or surface has FE facets."""
    src = scene.source
    if src is None or not has_face(src.surface or src.face):
        return []
    name = src.surface or src.face
    shear = not (isinstance(src.polarization, str) and src.polarization == "p")
    pulse = src.pulse
    if src.quantity == "stress":
        pulse = ScaledPulse(pulse, 1.0 / (scene.material.Zs if shear else scene.material.Z))
    return [cf.PlaneWaveSource(name, pulse, "S" if shear else "P", tuple(src.polarization) if shear else None)]


def _own_positions(particles) -> np.ndarray:
    """The positions of the particles an interface is found among: under MPI the rank's own."""
    return particles.X[: particles.n_owned] if particles.ranks.distributed else particles.X


def _checked_interface(particles, fem_region, expected: np.ndarray, hint: str):
    """The interface :func:`find_interface` finds, refused unless it is the ``expected`` particles
    (on every rank: under MPI each checks its own)."""
    itf = find_interface(particles, fem_region)
    wrong = not np.array_equal(np.sort(expected), itf.particles)
    if particles.ranks.max(int(wrong)):
        raise SceneError(
            "fem",
            f"{itf.n_particles} interface particles found, {expected.size} expected",
            f"the particles and the finite elements do not meet on the interface faces alone ({hint})",
        )
    return itf


def build_gmsh_coupled(scene) -> CoupledModel:
    """The coupled model of a gmsh scene with ``[fem] volumes`` (:mod:`coupling.gmsh_scene`).

    The particle volumes (:func:`dlsm_plugin.geometry.gmsh.restrict`: their cells and the parts of
    the physical surfaces beside them) are filled by the one particle builder; the FE volumes'
    cells become a dolfinx mesh whose boundary facets carry the physical surfaces' names and
    ``interface`` where they meet the particles."""
    import time
    from dataclasses import replace

    from dlsm_plugin.geometry.gmsh import restrict

    spec = scene.fem
    geometry = scene.geometry
    ranks = world()
    check_fits(estimate_run_memory(scene))
    times = {}
    t0 = time.perf_counter()
    particles = pdomain = None
    if spec.particle_volumes:
        pdomain = restrict(geometry, list(spec.particle_volumes))
        pscene = replace(
            scene,
            boundaries={k: v for k, v in scene.boundaries.items() if k in pdomain.surface_names},
            source=scene.source if scene.source is None or scene.source.surface in pdomain.surface_names else None,
        )
        particles = build_particles(pscene, pdomain, ranks=ranks)
    times["particles_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    cells = spec.cells
    model = cells.model
    faces = dict(model.quadrangles) if cells.kind == "hexahedron" else dict(model.surfaces)
    faces["interface"] = spec.interface
    fmesh = cf.mesh_from_cells(cells.nodes, cells.cells, cells.kind, cells.volume, cells.names, faces)
    bnd = {
        name: kind
        for name, kind in scene.boundaries.items()
        if boundary_kind(kind, f"boundaries.{name}").acts and name in fmesh.face_ids
    }
    materials = {v: scene.materials.get(v, scene.material) for v in cells.names}
    fem_region = cf.FEMRegion(
        fmesh,
        materials,
        degree=spec.degree,
        boundaries=bnd,
        sources=_fem_sources(scene, lambda name: name in fmesh.face_ids),
        lumping=spec.lumping,
    )
    times["fem_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if particles is not None and len(spec.interface):
        d = scene.diameter
        x = cells.nodes[spec.interface]  # the interface faces; their particles lie within 1e-6 d
        tri = x if x.shape[1] == 3 else x[:, [[0, 1, 2], [0, 2, 3]]].reshape(-1, 3, 3)
        near = _near_triangles(_own_positions(particles), tri, 1e-6 * d)
        itf = _checked_interface(particles, fem_region, near, "fragment the volumes so they share their surfaces")
        region = CoupledRegion(particles, fem_region, itf)
    elif particles is not None:
        raise SceneError("fem.volumes", list(spec.volumes), "do not touch the particle volumes (no shared surface)")
    else:
        region = CoupledRegion(None, fem_region)
    check_scene_region(scene, region)
    times["interface_s"] = time.perf_counter() - t0
    log.info(
        "coupled gmsh model: %d particles, %d FE nodes, %d interface particles",
        region.n_particles,
        region.n_nodes,
        region.interface.n_particles,
    )
    return CoupledModel(region, particles, fem_region, spec, pdomain, fmesh, times, _initial_stress(scene))


def _near_triangles(points: np.ndarray, tri: np.ndarray, tol: float) -> np.ndarray:
    """Indices of the points within ``tol`` of any triangle of ``tri`` (k, 3, 3)."""
    from dlsm_plugin.geometry.gmsh import GmshModel

    nodes = tri.reshape(-1, 3)
    conn = np.arange(nodes.shape[0]).reshape(-1, 3)
    # a domain of the interface triangles alone answers the distance question
    dom = GmshDomain(GmshModel(nodes=nodes, volumes={}, surfaces={"interface": conn}))
    dist, _ = dom.surface_distance("interface", points, radius=tol)
    return np.flatnonzero(dist <= tol)


def _initial_stress(scene) -> np.ndarray | None:
    """``[initial_stress]`` of the scene as a (6,) array (None without it). Both regions are linear,
    so the run steps the motion from the static state of the uniform stress (docs/theory.md,
    "Initial stress"): the FE forces, the interface and the faces' dashpots act on the motion alone,
    the joints of the particles start from their preload (the particle builder), and the stress
    outputs of both regions add the initial stress."""
    s = getattr(scene, "initial_stress", None)
    return None if s is None else np.asarray(s, float)


def build_coupled(scene) -> CoupledModel:
    """The coupled model of a scene with ``scene.fem`` (all-FEM when no particle cell is left)."""
    import time

    if getattr(scene, "geometry", None) is not None:
        return build_gmsh_coupled(scene)
    spec: FEMSpec = scene.fem
    domain = scene.domain
    check_fits(estimate_run_memory(scene))  # before building: refuse what cannot fit
    times = {}
    t0 = time.perf_counter()
    fem_cells = spec.fem_cells(domain)
    particles = None
    pdomain = None
    if not fem_cells.all():
        union = CellUnion(tuple(domain.lo), tuple(spec.h), ~fem_cells)
        pdomain = union.as_box() or union
        # the particle part: the one particle builder, on the box's faces where the part reaches them
        particles = build_particles(scene, BoxPart(domain, pdomain), ranks=world())
    times["particles_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    fmesh = grid_fem_mesh(domain, spec, fem_cells)
    bnd = {
        face: kind
        for face, kind in scene.boundaries.items()
        if boundary_kind(kind, f"boundaries.{face}").acts and fem_has_face(fmesh, face)
    }
    sources = _fem_sources(scene, lambda face: fem_has_face(fmesh, face))
    fem_region = cf.FEMRegion(
        fmesh, scene.material, degree=spec.degree, boundaries=bnd, sources=sources, lumping=spec.lumping
    )
    times["fem_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    if particles is not None:
        expected = np.flatnonzero(
            CellUnion(tuple(domain.lo), tuple(spec.h), fem_cells).contains(
                _own_positions(particles), tol=1e-6 * scene.diameter
            )
        )
        itf = _checked_interface(particles, fem_region, expected, "the FE grid and the lattice disagree")
        region = CoupledRegion(particles, fem_region, itf)
    else:
        region = CoupledRegion(None, fem_region)
    check_scene_region(scene, region)  # shear = "paper" with nu > 0.25: refuse an indefinite K
    times["interface_s"] = time.perf_counter() - t0
    log.info(
        "coupled model: %d particles, %d FE nodes, %d interface particles",
        region.n_particles,
        region.n_nodes,
        region.interface.n_particles,
    )
    return CoupledModel(region, particles, fem_region, spec, pdomain, fmesh, times, _initial_stress(scene))


__all__ = [
    "CellUnion",
    "CoupledModel",
    "build_coupled",
    "grid_fem_mesh",
    "fem_has_face",
    "ScaledPulse",
    "build_coupled_model",
]


def build_coupled_model(scene):
    """The ``coupled`` entry of ``dlsm_plugin.regions``: the scene's model for the one run loop
    (:class:`coupling.run_model.CoupledRunModel` of :func:`build_coupled`)."""
    import time

    from .run_model import CoupledRunModel

    t0 = time.perf_counter()
    coupled = build_coupled(scene)
    return CoupledRunModel(scene, coupled, time.perf_counter() - t0)


#: the model spreads over the ranks of ``mpiexec -n N`` (dlsm_plugin.solver.model.build_model)
build_coupled_model.distributed = True  # type: ignore[attr-defined]
