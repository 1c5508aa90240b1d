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

MPI (the mesh partitioned by dolfinx, ``mpiexec -n N``): the arrays hold owned dofs only, the
sparse product scatters K's column ghosts first (``la.Vector.scatter_forward``), energies are
summed over ranks, stable_dt is a Lanczos iteration converged to round-off on several ranks (its
dot products summed over the ranks, its start a hash of the node positions: the same on any number
of ranks; one rank: the eigenvalue solver), and a probe point is
read by the rank owning its cell (:mod:`coupling.fem.probes`, values on :meth:`FEMRegion.ghosted`).
tests/parallel/test_mpi_coupled.py runs it on 2 and 3 ranks against one.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping, Sequence

import dolfinx_solver  # noqa: F401  (must be imported before dolfinx / petsc4py)

import basix  # noqa: F401
import dolfinx  # noqa: F401  (after dolfinx_solver: loads the real-PETSc build)
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import ufl
from dolfinx import fem, la
from mpi4py import MPI

from dlsm_plugin.errors import SceneError
from dlsm_plugin.material import Material
from dlsm_plugin.ranks import Ranks

from .boundaries import FaceTerms, PlaneWaveSource
from .mesh import FEMMesh
from .probes import NodeProbes

log = logging.getLogger(__name__)

__all__ = ["FEMRegion"]

#: the distributed Lanczos estimate of lambda_max(M^-1 K) stops when its Ritz residual is below
#: this times the Ritz value: the eigenvalue is then within that of the Ritz value (symmetric B),
#: in practice to round-off (the error is ~ residual^2 / gap), so several ranks give one rank's step
LANCZOS_RTOL = 1e-12
#: at most this many Lanczos iterations (one sparse product each) for the FE step
LANCZOS_ITERATIONS = 2000


class FEMRegion(FaceTerms, NodeProbes):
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

    def __init__(
        self,
        fmesh: FEMMesh,
        material,
        *,
        degree: int = 1,
        boundaries: Mapping[str, str] | None = None,
        sources: Sequence[PlaneWaveSource] = (),
        lumping: str = "auto",
        space: fem.FunctionSpace | None = None,
    ):
        t0 = time.perf_counter()
        self.fmesh = fmesh
        msh = fmesh.mesh
        self.mesh = msh
        self.comm = msh.comm
        if msh.topology.dim != 3 or msh.geometry.dim != 3:
            raise SceneError("fem.mesh", f"tdim={msh.topology.dim}", "a 3D volume mesh is required")
        if space is not None:  # the user's own vector Lagrange space on this mesh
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
        self.ranks = Ranks(self.comm)  # the sums of the critical step's Lanczos iteration

        self._set_materials(material)
        u, w = ufl.TrialFunction(self.V), ufl.TestFunction(self.V)
        eps = lambda z: ufl.sym(ufl.grad(z))  # noqa: E731
        sig = 2.0 * self._mu * eps(u) + self._lam * ufl.tr(eps(u)) * ufl.Identity(3)
        K, colmap = self._assemble_matrix(ufl.inner(sig, eps(w)) * ufl.dx, colmap=True)
        # ghosted vector on K's column map (on several ranks the sparsity pattern adds ghosts
        # beyond the dofmap's, so a Function's ghost layout does not fit K's columns)
        self._xcol = la.vector(colmap, bs=3)
        # the dofmap's own ghosts (what a probe's cell reads): owned dofs, then the ghosts
        self._xdof = la.vector(imap, bs=3) if self._parallel else None
        self.n_dof_ghosted = 3 * (imap.size_local + imap.num_ghosts) if self._parallel else self.n_dof
        if not self._parallel:
            K = (0.5 * (K + K.T)).tocsr()  # exact symmetry: the scheme then conserves energy
        K.sort_indices()
        self.K = K
        self._Kneg = (-K).tocsr()

        ones = ufl.as_vector([1.0, 1.0, 1.0])
        self.mass = self._lump(self._rho * ones, ufl.dx)
        if np.any(self.mass <= 0.0):
            raise SceneError(
                "fem.lumping",
                self.lumping,
                f"gives {int(np.sum(self.mass <= 0))} non-positive nodal masses; use 'hrz' for degree 2",
            )
        self.damping = np.zeros(self.n_dof)
        self.fixed = np.zeros(self.n_dof, dtype=bool)
        self._sources: list[tuple[Callable, np.ndarray]] = []
        self.boundaries = self._apply_boundaries(dict(boundaries or {}), list(sources))
        self._dt_crit: float | None = None
        self._dt_method = ""
        log.info(
            "FEM region: P%d, %d nodes, %d dofs, %s lumping, K nnz %d, built in %.2f s",
            self.degree,
            self.n_nodes,
            self.n_dof,
            self.lumping,
            self.K.nnz,
            time.perf_counter() - t0,
        )

    # ---------------------------------------------------------------- materials
    def _set_materials(self, material) -> None:
        msh, tdim = self.mesh, self.mesh.topology.dim
        cmap = msh.topology.index_map(tdim)
        n_cells = cmap.size_local + cmap.num_ghosts
        props = np.full((n_cells, 5), np.nan)  # rho, lambda, G, Zp, Zs per cell

        def row(m: Material):
            return [m.rho, m.lame_lambda, m.G, m.Z, m.Zs]

        if isinstance(material, Material):
            props[:] = row(material)
            self.materials = {None: material}
        elif isinstance(material, Mapping) and len(material) > 0:
            ct = self.fmesh.cell_tags
            if ct is None:
                raise SceneError(
                    "fem.material", list(material), "a per-volume material mapping needs cell tags on the mesh"
                )
            self.materials = {}
            for key, mat in material.items():
                if not isinstance(mat, Material):
                    raise SceneError(f"fem.material.{key}", mat, "must be a Material")
                if isinstance(key, (int, np.integer)):
                    tag = int(key)
                elif key in self.fmesh.cell_ids:
                    tag = self.fmesh.cell_ids[key]
                else:
                    raise SceneError(
                        "fem.material", key, f"known volumes: {', '.join(self.fmesh.cell_ids) or '(none)'}"
                    )
                cells = ct.find(tag)
                if self.comm.allreduce(cells.size, op=MPI.SUM) == 0:
                    raise SceneError("fem.material", key, "tags no cell of the mesh")
                props[cells] = row(mat)
                self.materials[key] = mat
        else:
            raise SceneError("fem.material", material, "must be a Material or a non-empty mapping volume -> Material")
        missing = int(np.isnan(props[: cmap.size_local, 0]).sum())
        if self.comm.allreduce(missing, op=MPI.SUM):
            raise SceneError(
                "fem.material", list(self.materials), f"every cell needs a material: {missing} cells are not covered"
            )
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
        S = A.to_scipy().tocsr()  # BSR (3x3 blocks) -> CSR, owned rows, local columns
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
        D = self._assemble_matrix(ufl.inner(ufl.as_vector([coef[i] * u[i] for i in range(3)]), w) * measure).diagonal()[
            : self.n_dof
        ]
        M1 = self._assemble_matrix(ufl.inner(u, w) * measure)
        tot = self.comm.allreduce(float(M1.sum()), op=MPI.SUM)
        tr = self.comm.allreduce(float(M1.diagonal()[: self.n_dof].sum()), op=MPI.SUM)
        return (tot / tr) * D if tr > 0 else D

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

    def ghosted(self, u: np.ndarray) -> np.ndarray:
        """``u`` (owned dofs) with the dofmap's ghosts after it (``n_dof_ghosted``; ``u`` itself on
        one rank); a collective call under MPI."""
        if self._xdof is None:
            return u
        x = self._xdof
        x.array[: self.n_dof] = u
        x.scatter_forward()
        return x.array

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
                M^-1/2 K M^-1/2; one rank), ``"lanczos"`` (the Lanczos iteration of
                :func:`dlsm_plugin.regions.critical_step.power_iteration` on any number of ranks,
                to :data:`LANCZOS_RTOL`), ``"gershgorin"`` (a guaranteed upper bound on
                lambda_max, so a smaller, safe step) or ``"auto"`` (eig on one rank, lanczos on
                several: the same step to round-off).
        """
        if method == "auto":
            method = "lanczos" if self._parallel else "eig"
        if method not in ("eig", "lanczos", "gershgorin"):
            raise SceneError("fem.stable_dt.method", method, "allowed 'auto', 'eig', 'lanczos', 'gershgorin'")
        exact = method != "gershgorin"
        if exact and self._dt_crit is not None and self._dt_method == method:
            return self._dt_crit
        lam = {
            "gershgorin": self._lambda_max_gershgorin,
            "eig": self._lambda_max_eig,
            "lanczos": self._lambda_max_lanczos,
        }[method]()
        dt = 2.0 / math.sqrt(lam) if lam > 0 else math.inf
        if exact:
            self._dt_crit, self._dt_method = dt, method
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
        return float(spla.eigsh(A, k=1, which="LA", tol=1e-10, v0=v0, return_eigenvectors=False)[0])

    def _lambda_max_lanczos(self) -> float:
        """lambda_max(M^-1 K) on the free dofs by Lanczos (no margin: converged to
        :data:`LANCZOS_RTOL`, it is the eigenvalue to round-off); the start is
        :func:`~dlsm_plugin.regions.critical_step.hashed_noise` of :meth:`dof_keys`."""
        from dlsm_plugin.regions import critical_step as cs

        lam, its = cs.power_iteration(self, iterations=LANCZOS_ITERATIONS, rtol=LANCZOS_RTOL)
        if its >= LANCZOS_ITERATIONS:
            log.warning("FEM stable dt: Lanczos not converged to %g in %d iterations", LANCZOS_RTOL, its)
        log.info("FEM lambda_max by Lanczos: %.17g (%d iterations)", lam, its)
        return lam

    def dof_keys(self) -> np.ndarray:
        """(n_dof,) uint64 keys of the owned dofs that no partition changes: a hash of the node's
        position (on a grid of 2^-32 of the mesh's extent; the dofmap's numbering depends on the
        ranks) and the component. The start vector of :meth:`_lambda_max_lanczos`."""
        from dlsm_plugin.bonds.dlsm.hashing import mix64

        x = self.node_coordinates
        lo = np.asarray(self.ranks.min(x.min(axis=0) if x.size else np.full(3, np.inf)), float)
        hi = np.asarray(self.ranks.max(x.max(axis=0) if x.size else np.full(3, -np.inf)), float)
        step = max(float(np.max(hi - lo)), 1e-300) * 2.0**-32
        q = np.rint((x - lo) / step).astype(np.uint64)
        with np.errstate(over="ignore"):
            h = mix64(q[:, 0], np.uint64(0xFE0001))
            h = mix64(h ^ q[:, 1], np.uint64(0xFE0002))
            h = mix64(h ^ q[:, 2], np.uint64(0xFE0003))
            return (np.repeat(h, 3) * np.uint64(3) + np.tile(np.arange(3, dtype=np.uint64), h.size)).astype(np.uint64)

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

    @property
    def X(self) -> np.ndarray:
        """(n_nodes, 3) positions of the points carrying dofs 3i, 3i+1, 3i+2 (``node_coordinates``;
        the name every region's points have, e.g. where the run guard reports a failure)."""
        return self.node_coordinates
