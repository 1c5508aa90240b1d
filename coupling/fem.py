"""Explicit elastodynamic FEM region on a dolfinx 0.11 mesh, for the one central-difference loop.

The region offers what :class:`dlsm_plugin.regions.base.Region` asks (lumped mass, diagonal dashpot,
fixed dofs, -K u, source forces, critical step) so the DLSM particles and this FEM mesh run under
the same :class:`dlsm_plugin.solver.integrator.CentralDifference` integrator (formulation.md sections 3, 6).

Discretisation (linear elasticity, sigma = lambda tr(eps) I + 2 G eps):

- vector Lagrange space of degree 1 (P1 tet / Q1 hex) or 2, blocked dofs ``x0, y0, z0, x1, ...``
  (dolfinx's layout with block size 3); only owned dofs (``index_map.size_local``) are exposed;
- stiffness ``K = assemble(inner(sigma(u), eps(w)) dx)`` built ONCE as a scipy CSR matrix; the
  internal force each step is the sparse product ``f = -K u``;
- lumped mass: degree 1 uses the row sum of the consistent mass (``rho * inner(1, w) dx``, equal
  to vertex quadrature for P1 tets and Q1 bricks: exactly diagonal and positive); degree 2 uses
  HRZ lumping (Hinton, Rock and Zienkiewicz 1976: the consistent diagonal scaled to conserve each
  element's mass), because the P2-tet row sum gives negative corner masses;
- Lysmer-Kuhlemeyer absorbing faces (paper Eqs 7-8): per node, ``c = A (rho Cp n_k^2 +
  rho Cs (1 - n_k^2))`` on component k, the diagonal of ``A (Zp n n^T + Zs (I - n n^T))`` with
  the same lumping applied to the facet integral. Exact for axis-aligned faces; on an inclined face
  the off-diagonal n_i n_j terms are dropped (a documented approximation: the normal and tangential
  impedances are mixed per Cartesian component, so absorption there is approximate);
- plane-wave source on a face (formulation.md section 3): traction ``2 rho Cp v_in(t)`` along the
  INWARD normal (P) or ``2 rho Cs v_in(t)`` along a tangential unit direction (S), lumped like the
  dashpot. The face is also absorbing, so returning waves leave through it. Positive ``v_in`` is a
  particle velocity along the propagation direction (the inward normal) for a P wave.

Serial runs are the tested path. Nothing here precludes MPI: arrays hold owned dofs only, the
sparse product scatters ghost values first, energies are summed over ranks and stable_dt falls
back to a Gershgorin bound on several ranks; probes are serial only for now.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import dolfinx_solver  # noqa: F401  (must be imported before dolfinx / petsc4py)

import basix  # noqa: F401
import dolfinx  # noqa: F401  (after dolfinx_solver: loads the real-PETSc build)
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import ufl
from dolfinx import fem, la
from dolfinx import geometry as dgeom
from dolfinx import mesh as dmesh
from mpi4py import MPI

from dlsm_plugin.errors import SceneError
from dlsm_plugin.solver.integrator import CentralDifference
from dlsm_plugin.material import PAPER_ROCK, Material

log = logging.getLogger(__name__)

#: Names of the six faces of a box mesh and their facet tag values.
BOX_FACES = {"xmin": 1, "xmax": 2, "ymin": 3, "ymax": 4, "zmin": 5, "zmax": 6}
#: Boundary kinds a face may have (unnamed faces are free).
BOUNDARY_KINDS = ("free", "roller", "fixed", "viscous")
_AXES = {"x": 0, "y": 1, "z": 2}


# --------------------------------------------------------------------------------------------
# Meshes
# --------------------------------------------------------------------------------------------
@dataclass
class FEMMesh:
    """A dolfinx mesh with its tags and the names of its tagged faces and volumes.

    Attributes:
        mesh: the dolfinx mesh (3D).
        facet_tags: facet MeshTags (may be None: then no face can be named).
        cell_tags: cell MeshTags (None: a single material for all cells).
        face_ids: face name -> facet tag value.
        cell_ids: volume name -> cell tag value.
    """

    mesh: dmesh.Mesh
    facet_tags: dmesh.MeshTags | None = None
    cell_tags: dmesh.MeshTags | None = None
    face_ids: dict[str, int] = field(default_factory=dict)
    cell_ids: dict[str, int] = field(default_factory=dict)


def box_mesh(box, h, cell: str = "tetrahedron", comm: MPI.Comm | None = None) -> FEMMesh:
    """Structured box mesh (``dolfinx.mesh.create_box``) with its six faces tagged.

    Args:
        box: ``((x0, y0, z0), (x1, y1, z1))`` corners [m].
        h: target element size [m], a number or one per axis; each edge gets round(L/h) >= 1 cells.
        cell: ``"tetrahedron"`` (6 per brick) or ``"hexahedron"``.
        comm: MPI communicator (default COMM_WORLD).

    Returns:
        FEMMesh whose faces are named xmin, xmax, ymin, ymax, zmin, zmax (tags 1..6).
    """
    comm = MPI.COMM_WORLD if comm is None else comm
    try:
        lo, hi = (np.asarray(c, dtype=float).reshape(3) for c in box)
    except (TypeError, ValueError):
        raise SceneError("fem.box", box, "must be ((x0, y0, z0), (x1, y1, z1)) in m") from None
    ext = hi - lo
    if not np.all(ext > 0):
        raise SceneError("fem.box", box, "needs x1 > x0, y1 > y0, z1 > z0")
    hs = np.broadcast_to(np.asarray(h, dtype=float), (3,))
    if not np.all(np.isfinite(hs) & (hs > 0)):
        raise SceneError("fem.h", h, "allowed 0 < h (m), one value or one per axis")
    cells = {"tetrahedron": dmesh.CellType.tetrahedron, "hexahedron": dmesh.CellType.hexahedron}
    if cell not in cells:
        raise SceneError("fem.cell", cell, f"known cells: {', '.join(cells)}")
    n = [max(1, int(round(e / hh))) for e, hh in zip(ext, hs)]
    msh = dmesh.create_box(comm, [lo.tolist(), hi.tolist()], n, cells[cell])
    tdim = msh.topology.dim
    fdim = tdim - 1
    msh.topology.create_connectivity(fdim, tdim)
    tol = 1e-9 * float(ext.max())
    idx, val = [], []
    for name, tag in BOX_FACES.items():
        axis = _AXES[name[0]]
        x0 = lo[axis] if name.endswith("min") else hi[axis]
        f = dmesh.locate_entities_boundary(msh, fdim, lambda x, a=axis, c=x0: np.abs(x[a] - c) < tol)
        idx.append(f)
        val.append(np.full(f.size, tag, dtype=np.int32))
    idx = np.concatenate(idx).astype(np.int32)
    val = np.concatenate(val)
    order = np.argsort(idx, kind="stable")
    ft = dmesh.meshtags(msh, fdim, idx[order], val[order])
    log.info("box mesh %s cells of %s, %d x %d x %d", msh.topology.index_map(tdim).size_global,
             cell, *n)
    return FEMMesh(mesh=msh, facet_tags=ft, face_ids=dict(BOX_FACES))


def mesh_from_gmsh(model_or_path, comm: MPI.Comm | None = None, rank: int = 0,
                   gdim: int = 3) -> FEMMesh:
    """Mesh, cell tags, facet tags and physical names from gmsh (``dolfinx.io.gmsh``).

    Args:
        model_or_path: a ``.msh`` file path, the ``gmsh`` module or ``gmsh.model`` (meshed,
            with physical groups: volumes become cell tags, surfaces facet tags).
        comm: MPI communicator (default COMM_WORLD).
        rank: rank holding the gmsh model.
        gdim: geometric dimension (3).

    Returns:
        FEMMesh with face_ids (dim-2 physical names) and cell_ids (dim-3 physical names).
    """
    from dolfinx.io import gmsh as dgmsh

    comm = MPI.COMM_WORLD if comm is None else comm
    if isinstance(model_or_path, (str, os.PathLike)):
        path = Path(model_or_path)
        if not path.is_file():
            raise SceneError("fem.mesh", str(path), "must name an existing gmsh .msh file")
        data = dgmsh.read_from_msh(str(path), comm, rank, gdim=gdim)
    else:
        model = getattr(model_or_path, "model", model_or_path)  # the gmsh module or gmsh.model
        data = dgmsh.model_to_mesh(model, comm, rank, gdim=gdim)
    tdim = data.mesh.topology.dim
    faces = {n: int(g.tag) for n, g in data.physical_groups.items() if g.dim == tdim - 1}
    vols = {n: int(g.tag) for n, g in data.physical_groups.items() if g.dim == tdim}
    data.mesh.topology.create_connectivity(tdim - 1, tdim)
    return FEMMesh(mesh=data.mesh, facet_tags=data.facet_tags, cell_tags=data.cell_tags,
                   face_ids=faces, cell_ids=vols)


# --------------------------------------------------------------------------------------------
# Region
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlaneWaveSource:
    """Incident plane wave entering through a face (which is also made absorbing).

    Attributes:
        face: face name.
        pulse: incident particle velocity v_in(t) [m/s] (e.g. dlsm_plugin.sources.pulses.HalfSine).
        wave: ``"P"`` (traction 2 rho Cp v_in along the inward normal) or ``"S"`` (2 rho Cs v_in
            along ``direction``).
        direction: S only, the polarisation: a vector tangential to the face (normalised here).
    """

    face: str
    pulse: Callable
    wave: str = "P"
    direction: tuple[float, float, float] | None = None


class FEMRegion:
    """Linear-elastic explicit FEM region implementing :class:`dlsm_plugin.regions.base.Region`.

    Args:
        fmesh: the mesh and its named faces (:func:`box_mesh`, :func:`mesh_from_gmsh`).
        material: one Material for all cells, or a mapping from volume name / cell tag to
            Material covering every cell (needs ``fmesh.cell_tags``).
        degree: 1 or 2 (vector Lagrange).
        boundaries: face name -> ``"free" | "roller" | "fixed" | "viscous"``; unnamed faces are
            free. Roller fixes the normal dof (axis-aligned faces only).
        sources: plane-wave sources (:class:`PlaneWaveSource`); their faces become viscous.
        lumping: ``"auto"`` (row sum for degree 1, HRZ for degree 2), ``"rowsum"`` or ``"hrz"``.
            HRZ-lumped Q2 bricks are the order-2 spectral element (GLL weights) and accurate;
            HRZ-lumped P2 tets are positive but less accurate per dof than P1 (measured in a
            plane-wave column), so prefer P1 tets or Q1/Q2 bricks for wave references.
        space: optional: the caller's own vector Lagrange space (block size 3) on ``fmesh.mesh``;
            its degree then replaces ``degree``.

    Attributes:
        n_dof, mass, damping, fixed: the Region arrays (owned dofs, blocked x, y, z per node).
        K: the stiffness, scipy CSR (owned rows; columns include ghosts on several ranks).
        node_coordinates: (n_nodes, 3) positions of the nodes carrying dofs 3i, 3i+1, 3i+2.
        V: the dolfinx function space.
    """

    def __init__(self, fmesh: FEMMesh, material, *, degree: int = 1,
                 boundaries: Mapping[str, str] | None = None,
                 sources: Sequence[PlaneWaveSource] = (), lumping: str = "auto",
                 space: fem.FunctionSpace | None = None):
        t0 = time.perf_counter()
        self.fmesh = fmesh
        msh = fmesh.mesh
        self.mesh = msh
        self.comm = msh.comm
        if msh.topology.dim != 3 or msh.geometry.dim != 3:
            raise SceneError("fem.mesh", f"tdim={msh.topology.dim}", "a 3D volume mesh is required")
        if space is not None:   # the user's own vector Lagrange space on this mesh
            if space.mesh is not msh or space.dofmap.index_map_bs != 3:
                raise SceneError("fem.space", space, "must be a 3-vector Lagrange space on fmesh.mesh")
            degree = int(space.element.basix_element.degree)
        if degree not in (1, 2):
            raise SceneError("fem.degree", degree, "allowed 1 or 2")
        self.degree = int(degree)
        if lumping == "auto":
            lumping = "rowsum" if degree == 1 else "hrz"
        if lumping not in ("rowsum", "hrz"):
            raise SceneError("fem.lumping", lumping, "allowed 'auto', 'rowsum', 'hrz'")
        self.lumping = lumping
        tdim = msh.topology.dim
        self._fdim = tdim - 1
        msh.topology.create_connectivity(self._fdim, tdim)

        self.V = fem.functionspace(msh, ("Lagrange", self.degree, (3,))) if space is None else space
        imap = self.V.dofmap.index_map
        self.n_nodes = imap.size_local
        self.n_dof = 3 * self.n_nodes
        self.node_coordinates = self.V.tabulate_dof_coordinates()[: self.n_nodes].copy()
        self._parallel = self.comm.size > 1

        self._set_materials(material)
        u, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        eps = lambda z: ufl.sym(ufl.grad(z))  # noqa: E731
        sig = 2.0 * self._mu * eps(u) + self._lam * ufl.tr(eps(u)) * ufl.Identity(3)
        K, colmap = self._assemble_matrix(ufl.inner(sig, eps(w)) * ufl.dx, colmap=True)
        # ghosted vector on K's column map (on several ranks the sparsity pattern adds ghosts
        # beyond the dofmap's, so a Function's ghost layout does not fit K's columns)
        self._xcol = la.vector(colmap, bs=3)
        if not self._parallel:
            K = (0.5 * (K + K.T)).tocsr()   # exact symmetry: the scheme then conserves energy
        K.sort_indices()
        self.K = K
        self._Kneg = (-K).tocsr()

        ones = ufl.as_vector([1.0, 1.0, 1.0])
        self.mass = self._lump(self._rho * ones, ufl.dx)
        if np.any(self.mass <= 0.0):
            raise SceneError("fem.lumping", self.lumping,
                             f"gives {int(np.sum(self.mass <= 0))} non-positive nodal masses; "
                             "use 'hrz' for degree 2")
        self.damping = np.zeros(self.n_dof)
        self.fixed = np.zeros(self.n_dof, dtype=bool)
        self._sources: list[tuple[Callable, np.ndarray]] = []
        self.boundaries = self._apply_boundaries(dict(boundaries or {}), list(sources))
        self._dt_crit: float | None = None
        log.info("FEM region: P%d, %d nodes, %d dofs, %s lumping, K nnz %d, built in %.2f s",
                 self.degree, self.n_nodes, self.n_dof, self.lumping, self.K.nnz,
                 time.perf_counter() - t0)

    # ---------------------------------------------------------------- materials
    def _set_materials(self, material) -> None:
        msh, tdim = self.mesh, self.mesh.topology.dim
        cmap = msh.topology.index_map(tdim)
        n_cells = cmap.size_local + cmap.num_ghosts
        props = np.full((n_cells, 5), np.nan)      # rho, lambda, G, Zp, Zs per cell

        def row(m: Material):
            return [m.rho, m.lame_lambda, m.G, m.Z, m.Zs]

        if isinstance(material, Material):
            props[:] = row(material)
            self.materials = {None: material}
        elif isinstance(material, Mapping) and len(material) > 0:
            ct = self.fmesh.cell_tags
            if ct is None:
                raise SceneError("fem.material", list(material),
                                 "a per-volume material mapping needs cell tags on the mesh")
            self.materials = {}
            for key, mat in material.items():
                if not isinstance(mat, Material):
                    raise SceneError(f"fem.material.{key}", mat, "must be a Material")
                if isinstance(key, (int, np.integer)):
                    tag = int(key)
                elif key in self.fmesh.cell_ids:
                    tag = self.fmesh.cell_ids[key]
                else:
                    raise SceneError("fem.material", key,
                                     f"known volumes: {', '.join(self.fmesh.cell_ids) or '(none)'}")
                cells = ct.find(tag)
                if self.comm.allreduce(cells.size, op=MPI.SUM) == 0:
                    raise SceneError("fem.material", key, "tags no cell of the mesh")
                props[cells] = row(mat)
                self.materials[key] = mat
        else:
            raise SceneError("fem.material", material,
                             "must be a Material or a non-empty mapping volume -> Material")
        missing = int(np.isnan(props[: cmap.size_local, 0]).sum())
        if self.comm.allreduce(missing, op=MPI.SUM):
            raise SceneError("fem.material", list(self.materials),
                             f"every cell needs a material: {missing} cells are not covered")
        Q = fem.functionspace(msh, ("DG", 0))
        dofs = Q.dofmap.list[:, 0]
        fields = []
        for j, name in enumerate(("rho", "lambda", "G", "Zp", "Zs")):
            fn = fem.Function(Q, name=name)
            fn.x.array[dofs] = np.nan_to_num(props[:, j])
            fn.x.scatter_forward()
            fields.append(fn)
        self._rho, self._lam, self._mu, self._zp, self._zs = fields

    # ---------------------------------------------------------------- assembly helpers
    def _assemble_matrix(self, a, colmap: bool = False):
        A = fem.assemble_matrix(fem.form(a))
        A.scatter_reverse()
        S = A.to_scipy().tocsr()     # BSR (3x3 blocks) -> CSR, owned rows, local columns
        return (S, A.index_map(1)) if colmap else S

    def _assemble_vector(self, L) -> np.ndarray:
        b = fem.assemble_vector(fem.form(L))
        b.scatter_reverse(la.InsertMode.add)
        return b.array[: self.n_dof].copy()

    def _lump(self, coef, measure) -> np.ndarray:
        """Lumped ``int coef_k phi_i dmeasure`` per dof (row sum, or HRZ for degree 2).

        HRZ: ``s * int coef_k phi_i^2``, with s = total / trace of the unit consistent matrix on
        the same measure; s is the same reference constant for every affine element, so this is
        element-by-element HRZ there (and conserves the total on any mesh).
        """
        w = ufl.TestFunction(self.V)
        if self.lumping == "rowsum":
            return self._assemble_vector(ufl.inner(coef, w) * measure)
        u = ufl.TrialFunction(self.V)
        D = self._assemble_matrix(ufl.inner(ufl.as_vector([coef[i] * u[i] for i in range(3)]), w)
                                  * measure).diagonal()[: self.n_dof]
        M1 = self._assemble_matrix(ufl.inner(u, w) * measure)
        tot = self.comm.allreduce(float(M1.sum()), op=MPI.SUM)
        tr = self.comm.allreduce(float(M1.diagonal()[: self.n_dof].sum()), op=MPI.SUM)
        return (tot / tr) * D if tr > 0 else D

    def _face(self, name: str, key: str):
        """(facets, ds) of a named face: ds(1) on a face-only MeshTags (one compiled form)."""
        ft = self.fmesh.facet_tags
        if ft is None or name not in self.fmesh.face_ids:
            known = ", ".join(self.fmesh.face_ids) or "(none: the mesh has no facet tags)"
            raise SceneError(key, name, f"known faces: {known}")
        facets = np.sort(ft.find(self.fmesh.face_ids[name])).astype(np.int32)
        mt = dmesh.meshtags(self.mesh, self._fdim, facets, np.ones(facets.size, dtype=np.int32))
        ds = ufl.Measure("ds", domain=self.mesh, subdomain_data=mt)(1)
        return facets, ds

    def _face_geometry(self, name: str, ds, key: str):
        """Area and the integrals of n_k^2 over a face; refuses faces with no boundary facets."""
        n = ufl.FacetNormal(self.mesh)
        nsq = self._lump(ufl.as_vector([n[0] ** 2, n[1] ** 2, n[2] ** 2]), ds).reshape(-1, 3)
        n2 = np.array(self.comm.allreduce(nsq.sum(axis=0), op=MPI.SUM))
        area = float(n2.sum())
        if area <= 0.0:
            raise SceneError(key, name, "has no boundary facets (interior or empty face)")
        return area, n2

    def face_nodes(self, name: str) -> np.ndarray:
        """Owned node indices on a named face (dofs 3i, 3i+1, 3i+2)."""
        facets, _ = self._face(name, "fem.face")
        nodes = fem.locate_dofs_topological(self.V, self._fdim, facets)
        return np.sort(nodes[nodes < self.n_nodes])

    # ---------------------------------------------------------------- boundaries and sources
    def _apply_boundaries(self, bnd: dict, sources: list) -> dict:
        for s in sources:
            if not isinstance(s, PlaneWaveSource):
                raise SceneError("fem.source", s, "must be a PlaneWaveSource")
            kind = bnd.get(s.face, "viscous")
            if kind != "viscous":
                raise SceneError(f"boundary.{s.face}", kind,
                                 "a source face must be viscous (it absorbs returning waves)")
            bnd[s.face] = "viscous"
        n = ufl.FacetNormal(self.mesh)
        ones = ufl.as_vector([1.0, 1.0, 1.0])
        for name, kind in bnd.items():
            key = f"boundary.{name}"
            if kind not in BOUNDARY_KINDS:
                raise SceneError(key, kind, f"allowed {', '.join(BOUNDARY_KINDS)}")
            facets, ds = self._face(name, key)
            area, n2 = self._face_geometry(name, ds, key)
            if kind == "free":
                continue
            nodes = fem.locate_dofs_topological(self.V, self._fdim, facets)
            nodes = nodes[nodes < self.n_nodes]
            if kind == "fixed":
                for k in range(3):
                    self.fixed[3 * nodes + k] = True
            elif kind == "roller":
                axis = int(np.argmax(n2))
                if n2[axis] < area * (1.0 - 1e-9):
                    raise SceneError(key, kind, "roller needs an axis-aligned plane face")
                self.fixed[3 * nodes + axis] = True
            else:  # viscous: diagonal of A (Zp n n^T + Zs (I - n n^T))
                nsq = ufl.as_vector([n[0] ** 2, n[1] ** 2, n[2] ** 2])
                self.damping += self._lump(self._zs * ones + (self._zp - self._zs) * nsq, ds)
                if n2.max() < area * (1.0 - 1e-9):
                    log.warning("face %s is not axis-aligned: diagonal Lysmer dashpot is an "
                                "approximation there", name)
        for s in sources:
            facets, ds = self._face(s.face, f"source.{s.face}")
            if s.wave == "P":
                b = 2.0 * self._lump(-self._zp * n, ds)          # inward normal = -n
            elif s.wave == "S":
                if s.direction is None:
                    raise SceneError(f"source.{s.face}.direction", None,
                                     "an S source needs a tangential polarisation vector")
                d = np.asarray(s.direction, dtype=float).reshape(3)
                if not np.linalg.norm(d) > 0:
                    raise SceneError(f"source.{s.face}.direction", s.direction, "must be non-zero")
                d = d / np.linalg.norm(d)
                area, _ = self._face_geometry(s.face, ds, f"source.{s.face}")
                dn = self._lump(ufl.dot(ufl.as_vector(d.tolist()), n) ** 2 * ones, ds)
                if self.comm.allreduce(float(dn.sum()), op=MPI.SUM) / 3.0 > 1e-10 * area:
                    raise SceneError(f"source.{s.face}.direction", s.direction,
                                     "must be tangential to the face")
                b = 2.0 * self._lump(self._zs * ufl.as_vector(d.tolist()), ds)
            else:
                raise SceneError(f"source.{s.face}.wave", s.wave, "allowed 'P' or 'S'")
            b[self.fixed] = 0.0
            self._sources.append((s.pulse, b))
        return bnd

    @property
    def source_forces(self) -> list[tuple[Callable, np.ndarray]]:
        """(pulse, b) per source: the force is ``pulse(t) * b`` [N per m/s]."""
        return list(self._sources)

    # ---------------------------------------------------------------- Region protocol
    def internal_force(self, u: np.ndarray, f: np.ndarray) -> None:
        """Overwrite ``f`` with -K u [N] (one sparse product with the pre-assembled K)."""
        if self._parallel:
            x = self._xcol
            x.array[: self.n_dof] = u
            x.scatter_forward()
            f[:] = self._Kneg @ x.array
        else:
            f[:] = self._Kneg @ u

    def external_force(self, t: float, f: np.ndarray) -> None:
        """Add the plane-wave source forces 2 Z v_in(t) A_node n_in at time ``t`` [N]."""
        for pulse, b in self._sources:
            a = float(pulse(t))
            if a != 0.0:
                f += a * b

    def stable_dt(self, method: str = "auto") -> float:
        """Critical step 2 / sqrt(lambda_max(M^-1 K)) over the free dofs [s] (no safety factor).

        Args:
            method: ``"eig"`` (dense for small models, else ``scipy.sparse.linalg.eigsh`` on
                M^-1/2 K M^-1/2), ``"gershgorin"`` (a guaranteed upper bound on lambda_max, so a
                smaller, safe step) or ``"auto"`` (eig on one rank, gershgorin on several).
        """
        if method == "auto":
            method = "gershgorin" if self._parallel else "eig"
        if method == "eig" and self._dt_crit is not None:
            return self._dt_crit
        if method not in ("eig", "gershgorin"):
            raise SceneError("fem.stable_dt.method", method, "allowed 'auto', 'eig', 'gershgorin'")
        lam = self._lambda_max_gershgorin() if method == "gershgorin" else self._lambda_max_eig()
        dt = 2.0 / math.sqrt(lam) if lam > 0 else math.inf
        if method == "eig":
            self._dt_crit = dt
        log.info("FEM stable dt (%s): %.6g s", method, dt)
        return dt

    def _lambda_max_eig(self) -> float:
        if self._parallel:
            raise NotImplementedError("eig stable_dt is serial; use method='gershgorin'")
        free = np.flatnonzero(~self.fixed)
        if free.size == 0:
            return 0.0
        d = 1.0 / np.sqrt(self.mass[free])
        A = sp.diags(d) @ self.K[free][:, free] @ sp.diags(d)
        if free.size <= 600:
            return float(np.linalg.eigvalsh(A.toarray())[-1])
        v0 = np.random.default_rng(0).standard_normal(free.size)
        return float(spla.eigsh(A, k=1, which="LA", tol=1e-10, v0=v0,
                                return_eigenvectors=False)[0])

    def _lambda_max_gershgorin(self) -> float:
        x = self._xcol
        x.array[:] = 0.0
        x.array[: self.n_dof] = np.where(self.fixed, 0.0, 1.0 / np.sqrt(self.mass))
        x.scatter_forward()
        s = x.array.copy()
        A = abs(self.K)
        row = np.where(self.fixed, 0.0, s[: self.n_dof] * (A @ s))
        return self.comm.allreduce(float(row.max(initial=0.0)), op=MPI.MAX)

    # ---------------------------------------------------------------- energy
    def kinetic_energy(self, v: np.ndarray) -> float:
        """1/2 v.M v [J] (lumped M), summed over ranks."""
        return self.comm.allreduce(0.5 * float(np.dot(self.mass * v, v)), op=MPI.SUM)

    def potential_energy(self, u: np.ndarray) -> float:
        """1/2 u.K u [J], summed over ranks."""
        f = np.empty(self.n_dof)
        self.internal_force(u, f)
        return self.comm.allreduce(-0.5 * float(np.dot(u, f)), op=MPI.SUM)

    # ---------------------------------------------------------------- probes
    def probe_operator(self, points) -> sp.csr_matrix:
        """Interpolation matrix P (3 n_points x n_dof): ``(P @ u).reshape(-1, 3)`` is u at points.

        Built from the FE basis functions at the points (pull-back to the reference cell and
        basix tabulation), so it works for P1/P2 and for velocities too. Serial only.
        """
        if self._parallel:
            raise NotImplementedError("probe_operator is serial for now")
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if pts.shape[1] != 3:
            raise SceneError("probe.points", points, "must be (n, 3) coordinates in m")
        if self.V.element.needs_dof_transformations:
            raise NotImplementedError("elements with dof transformations are not supported")
        msh = self.mesh
        tree = dgeom.bb_tree(msh, msh.topology.dim)
        cand = dgeom.compute_collisions_points(tree, pts)
        hits = dgeom.compute_colliding_cells(msh, cand, pts)
        cmap = msh.geometry.cmaps[0]
        gdofs = msh.geometry.dofmaps[0]
        belem = self.V.element.basix_element
        rows, cols, vals = [], [], []
        for i, p in enumerate(pts):
            cells = hits.links(i)
            if len(cells) == 0:
                raise SceneError("probe.points", p.tolist(), "lies outside the FEM mesh")
            c = int(cells[0])
            X = cmap.pull_back(p.reshape(1, 3), msh.geometry.x[gdofs[c]])
            phi = belem.tabulate(0, X)[0, 0, :, 0]
            nodes = self.V.dofmap.cell_dofs(c)
            for k in range(3):
                rows.append(np.full(nodes.size, 3 * i + k))
                cols.append(3 * nodes + k)
                vals.append(phi)
        P = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(3 * len(pts), self.n_dof))
        P.eliminate_zeros()
        return P

    def plane_probe_operator(self, axis: str | int, value: float, tol: float | None = None
                             ) -> sp.csr_matrix:
        """Averaging matrix P (3 x n_dof): the mean of u over all nodes with x_axis = value +- tol."""
        a = _AXES[axis] if isinstance(axis, str) else int(axis)
        if tol is None:
            span = np.ptp(self.node_coordinates, axis=0).max()
            tol = 1e-8 * span
        nodes = np.flatnonzero(np.abs(self.node_coordinates[:, a] - value) <= tol)
        n_all = self.comm.allreduce(nodes.size, op=MPI.SUM)
        if n_all == 0:
            raise SceneError("probe.plane", value, f"no FEM node lies on that plane (tol {tol:g} m)")
        rows = np.repeat(np.arange(3), nodes.size)
        cols = np.concatenate([3 * nodes + k for k in range(3)])
        return sp.csr_matrix((np.full(cols.size, 1.0 / n_all), (rows, cols)), shape=(3, self.n_dof))

    def stress_operator(self, points) -> sp.csr_matrix:
        """Stress matrix S (6 n_points x n_dof): ``(S @ u).reshape(-1, 6)`` is the Cauchy stress
        (xx, yy, zz, yz, xz, xy) [Pa] at the points (the gradient in the first cell found, so
        one-sided on element faces). Serial only.
        """
        if self._parallel:
            raise NotImplementedError("stress_operator is serial for now")
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        msh = self.mesh
        tree = dgeom.bb_tree(msh, msh.topology.dim)
        hits = dgeom.compute_colliding_cells(msh, dgeom.compute_collisions_points(tree, pts), pts)
        cmap = msh.geometry.cmaps[0]
        gdofs = msh.geometry.dofmaps[0]
        belem = self.V.element.basix_element
        Q = self._lam.function_space
        voigt = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))
        rows, cols, vals = [], [], []
        for i, p in enumerate(pts):
            cells = hits.links(i)
            if len(cells) == 0:
                raise SceneError("probe.points", p.tolist(), "lies outside the FEM mesh")
            c = int(cells[0])
            geo = msh.geometry.x[gdofs[c]]
            X = cmap.pull_back(p.reshape(1, 3), geo)
            dX = 1e-3 * np.eye(3)   # the map is polynomial of degree <= 2 per axis: central
            J = np.column_stack([(cmap.push_forward(X + e, geo) - cmap.push_forward(X - e, geo))[0] / 2e-3
                                 for e in dX])          # differences are exact
            dphi = belem.tabulate(1, X)[1:4, 0, :, 0]    # (3, n) d/dX
            grad = np.linalg.solve(J.T, dphi)            # (3, n) d/dx
            nodes = self.V.dofmap.cell_dofs(c)
            q = Q.dofmap.cell_dofs(c)[0]
            lam, mu = float(self._lam.x.array[q]), float(self._mu.x.array[q])
            # eps_ab = (du_a/dx_b + du_b/dx_a)/2 = sum_n (u_n,a grad_b + u_n,b grad_a)/2
            E = np.zeros((6, 3, nodes.size))            # eps(voigt) per (component, node)
            for r, (a, b) in enumerate(voigt):
                E[r, a] += 0.5 * grad[b]
                E[r, b] += 0.5 * grad[a]
            S = 2.0 * mu * E
            S[:3] += lam * (grad[None, :, :] * 1.0)     # lambda tr(eps) on the normal stresses
            for r in range(6):
                for k in range(3):
                    rows.append(np.full(nodes.size, 6 * i + r))
                    cols.append(3 * nodes + k)
                    vals.append(S[r, k])
        St = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(6 * len(pts), self.n_dof))
        St.eliminate_zeros()
        return St

    # ---------------------------------------------------------------- output
    def functions(self) -> tuple[fem.Function, fem.Function]:
        """Fresh dolfinx Functions named displacement and velocity on this space."""
        return fem.Function(self.V, name="displacement"), fem.Function(self.V, name="velocity")


# --------------------------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------------------------
class FieldWriter:
    """Displacement and velocity fields every ``every`` steps through dolfinx's own writers.

    VTX (ADIOS2 ``<name>.bp``, any degree) is written as ``.<name>.bp.part`` and renamed on
    close, so a finished ``<name>.bp`` is always complete; XDMF (``<name>.xdmf`` + ``.h5``,
    degree-2 fields interpolated to P1) is written in place. Both stay inside ``folder``.
    Open both ``.bp`` and ``.xdmf`` in ParaView.

    Args:
        region: the FEM region.
        folder: output folder (created).
        every: write when ``step % every == 0``.
        engine: ``"vtx"`` or ``"xdmf"``.
        name: file stem.
    """

    def __init__(self, region: FEMRegion, folder, every: int = 1, engine: str = "vtx",
                 name: str = "fem_fields"):
        from dolfinx import io

        if int(every) < 1:
            raise SceneError("output.every", every, "allowed 1 <= every")
        if engine not in ("vtx", "xdmf"):
            raise SceneError("output.engine", engine, "allowed 'vtx', 'xdmf'")
        self.region, self.every, self.engine = region, int(every), engine
        self.folder = Path(folder)
        comm = region.comm
        if comm.rank == 0:
            self.folder.mkdir(parents=True, exist_ok=True)
        comm.barrier()
        self._u, self._v = region.functions()
        if engine == "vtx":
            if not io.has_adios2:
                raise SceneError("output.engine", engine, "dolfinx was built without ADIOS2")
            self.path = self.folder / f"{name}.bp"
            self._tmp = self.folder / f".{name}.bp.part"
            if comm.rank == 0 and self._tmp.exists():
                shutil.rmtree(self._tmp, ignore_errors=True)
            comm.barrier()
            self._writer = io.VTXWriter(comm, str(self._tmp), [self._u, self._v])
            self._out = (self._u, self._v)
        else:
            self.path = self.folder / f"{name}.xdmf"
            self._tmp = None
            self._writer = io.XDMFFile(comm, str(self.path), "w")
            self._writer.write_mesh(region.mesh)
            if region.degree == region.mesh.geometry.cmaps[0].degree:
                self._out = (self._u, self._v)
            else:
                V1 = fem.functionspace(region.mesh, ("Lagrange", region.mesh.geometry.cmaps[0].degree, (3,)))
                self._out = (fem.Function(V1, name="displacement"), fem.Function(V1, name="velocity"))
        self.n_written = 0

    def write(self, t: float, u: np.ndarray, v: np.ndarray) -> None:
        """Write u and v (owned-dof vectors) at time t [s]."""
        n = self.region.n_dof
        for fn, arr in ((self._u, u), (self._v, v)):
            fn.x.array[:n] = arr
            fn.x.scatter_forward()
        if self.engine == "vtx":
            self._writer.write(float(t))
        else:
            for src, dst in zip((self._u, self._v), self._out):
                if dst is not src:
                    dst.interpolate(src)
                self._writer.write_function(dst, float(t))
        self.n_written += 1

    def maybe_write(self, step: int, t: float, u: np.ndarray, v: np.ndarray) -> bool:
        """Write when ``step % every == 0``; returns whether it wrote."""
        if step % self.every == 0:
            self.write(t, u, v)
            return True
        return False

    def close(self) -> Path:
        """Close the writer (VTX: rename the finished .part folder) and return the file path."""
        if self._writer is None:
            return self.path
        self._writer.close()
        self._writer = None
        comm = self.region.comm
        comm.barrier()
        if self._tmp is not None and comm.rank == 0:
            if self.path.is_dir():
                shutil.rmtree(self.path)
            elif self.path.exists():
                self.path.unlink()
            os.replace(self._tmp, self.path)
        comm.barrier()
        log.info("wrote %d field frames to %s", self.n_written, self.path)
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --------------------------------------------------------------------------------------------
# FEM-only plane-wave column (the reference the particle model is compared against)
# --------------------------------------------------------------------------------------------
@dataclass
class ColumnResult:
    """Probe histories of a plane-wave column run; velocities along the propagation direction.

    Attributes:
        y: probe heights [m]; y_source: the source face (ymax) [m].
        t_v, v: times (n + 1/2) dt and particle velocity [m/s] (n_t, n_probes).
        t_u, u: times (n + 1) dt and displacement [m] (n_t, n_probes).
        energy: kinetic(t_v) + potential(t_u) [J] at each sample (n_t,).
        dt, dt_crit: the step used and the critical step [s]; n_dof; wall_time [s] of the loop.
        pulse, Cp: the incident pulse and the P-wave speed used for the exact solution.
        fields: path of the field output (or None).
    """

    y: np.ndarray
    y_source: float
    t_v: np.ndarray
    v: np.ndarray
    t_u: np.ndarray
    u: np.ndarray
    energy: np.ndarray
    dt: float
    dt_crit: float
    n_dof: int
    wall_time: float
    pulse: Callable
    Cp: float
    fields: Path | None = None

    def exact_velocity(self) -> np.ndarray:
        """The delayed incident pulse v_in(t - (y_source - y) / Cp) at each probe."""
        lag = (self.y_source - self.y) / self.Cp
        return np.asarray(self.pulse(self.t_v[:, None] - lag[None, :]), dtype=float)

    def errors(self) -> dict[str, np.ndarray]:
        """Per probe: relative peak error (|max v| vs |max v_exact|) and relative L2 error."""
        ve = self.exact_velocity()
        pk = np.abs(self.v).max(axis=0)
        pe = np.abs(ve).max(axis=0)
        l2 = np.linalg.norm(self.v - ve, axis=0) / np.linalg.norm(ve, axis=0)
        return {"peak": np.abs(pk - pe) / pe, "l2": l2}


def run_fem_column(pulse, *, length: float, h: float, material: Material = PAPER_ROCK,
                   width_cells: int = 2, cell: str = "hexahedron", degree: int = 1,
                   probes_y: Sequence[float] | None = None, t_end: float | None = None,
                   dt_factor: float = 0.9, plane_average: bool = False,
                   output: str | os.PathLike | None = None, output_every: int = 10,
                   wave_boundary: str = "viscous") -> ColumnResult:
    """FEM-only plane P-wave column: source on ymax, absorbing ymin, rollers on the four sides.

    The box is ``[0, w] x [0, length] x [0, w]`` with w = width_cells * h. Runs
    :class:`~dlsm_plugin.solver.integrator.CentralDifference` at ``dt_factor * stable_dt``.

    Args:
        pulse: incident particle velocity v_in(t) [m/s] (with ``.duration`` unless t_end given).
        length: column length along y [m]; h: element size [m].
        material, width_cells, cell, degree: the model.
        probes_y: probe heights [m] (default 0.75, 0.5, 0.25 of the length), on the column axis.
        t_end: run time [s]; default 1.2 length / Cp + pulse duration (the pulse has left).
        dt_factor: fraction of the critical step.
        plane_average: probe the mean over the node plane instead of the axis point.
        output: folder for VTX fields every ``output_every`` steps (None: no fields).
        wave_boundary: kind of the ymin face (``"viscous"``; ``"fixed"``/``"free"`` reflect).

    Returns:
        ColumnResult with the probe histories and the energy history.
    """
    if not 0 < dt_factor <= 1:
        raise SceneError("fem.dt_factor", dt_factor, "allowed 0 < dt_factor <= 1")
    if probes_y is None:
        probes_y = (0.75 * length, 0.5 * length, 0.25 * length)
    y = np.asarray(probes_y, dtype=float).reshape(-1)
    if np.any((y < 0) | (y > length)):
        raise SceneError("probe.y", y.tolist(), f"allowed 0 <= y <= length = {length:g}")
    if t_end is None:
        dur = getattr(pulse, "duration", None)
        if dur is None:
            raise SceneError("fem.t_end", None, "needed for a pulse without a duration")
        t_end = 1.2 * length / material.Cp + float(dur)
    w = width_cells * h
    fmesh = box_mesh(((0.0, 0.0, 0.0), (w, length, w)), (h, h, h), cell=cell)
    bnd = {"xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller",
           "ymin": wave_boundary}
    region = FEMRegion(fmesh, material, degree=degree, boundaries=bnd,
                       sources=[PlaneWaveSource("ymax", pulse, "P")])
    if plane_average:
        P = sp.vstack([region.plane_probe_operator("y", yy)[1] for yy in y]).tocsr()
    else:
        pts = np.column_stack([np.full(y.size, 0.5 * w), y, np.full(y.size, 0.5 * w)])
        P = region.probe_operator(pts)[1::3]         # y components
    sign = -1.0                                       # propagation along -y (inward from ymax)
    dt_crit = region.stable_dt()
    dt = dt_factor * dt_crit
    n_steps = int(math.ceil(t_end / dt))
    integ = CentralDifference(region, dt)
    U = np.empty((n_steps, y.size))
    Vv = np.empty((n_steps, y.size))
    E = np.empty(n_steps)
    writer = FieldWriter(region, output, every=output_every) if output is not None else None
    t0 = time.perf_counter()
    try:
        for n in range(n_steps):
            due = writer is not None and n % output_every == 0
            u_n, v_before = (integ.u.copy(), integ.v.copy()) if due else (None, None)
            integ.step()
            U[n] = sign * (P @ integ.u)
            Vv[n] = sign * (P @ integ.v)
            E[n] = region.kinetic_energy(integ.v) - 0.5 * float(np.dot(integ.u, _fint(region, integ.u)))
            if due:                     # fields of step n at t = n dt: u[n], v[n] = (v[n-1/2] + v[n+1/2]) / 2
                writer.write(n * dt, u_n, 0.5 * (v_before + integ.v))
    finally:
        path = writer.close() if writer is not None else None
    wall = time.perf_counter() - t0
    log.info("FEM column: %d steps of %.4g s, %d dofs, %.2f s", n_steps, dt, region.n_dof, wall)
    t_u = dt * np.arange(1, n_steps + 1)
    return ColumnResult(y=y, y_source=float(length), t_v=t_u - 0.5 * dt, v=Vv, t_u=t_u, u=U,
                        energy=E, dt=dt, dt_crit=dt_crit, n_dof=region.n_dof, wall_time=wall,
                        pulse=pulse, Cp=material.Cp, fields=path)


def _fint(region: FEMRegion, u: np.ndarray) -> np.ndarray:
    f = np.empty(region.n_dof)
    region.internal_force(u, f)
    return f
