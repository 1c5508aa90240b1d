"""Probe operators of the FEM region: the field at points, the mean over a node plane and the stress
at points, as sparse matrices on the FE dofs (from the basis functions at the points)."""

from __future__ import annotations

from typing import Any

import dolfinx_solver  # noqa: F401  (must be imported before dolfinx / petsc4py)

import numpy as np
import scipy.sparse as sp
from dolfinx import geometry as dgeom
from dolfinx import mesh as dmesh
from mpi4py import MPI

from dlsm_plugin.errors import SceneError

from .mesh import AXES

__all__ = ["NodeProbes"]


class NodeProbes:
    """The probe methods of :class:`coupling.fem.region.FEMRegion` (a base class of it: they use its
    ``mesh``, ``V``, ``n_dof``, ``n_dof_ghosted``, ``node_coordinates``, ``comm``, ``_lam``, ``_mu``)."""

    # what the region provides
    mesh: Any
    V: Any
    comm: Any
    n_dof: int
    n_dof_ghosted: int
    node_coordinates: np.ndarray
    _lam: Any
    _mu: Any

    def _locate(self, pts: np.ndarray):
        """Per point this rank reads: (its index, its cell, that cell's geometry nodes, the point's
        reference coordinates (1, 3)). A point's cell is, of the owned cells holding it on any
        rank, the one whose midpoint is first in (x, y, z) order (rounded to 1e-9 of the mesh: the
        same cell on one rank and on several), read by the rank owning it; refuses a point
        outside the mesh."""
        msh = self.mesh
        tdim = msh.topology.dim
        n_cells = msh.topology.index_map(tdim).size_local
        tree = dgeom.bb_tree(msh, tdim, entities=np.arange(n_cells, dtype=np.int32))
        hits = dgeom.compute_colliding_cells(msh, dgeom.compute_collisions_points(tree, pts), pts)
        offsets = np.asarray(hits.offsets)
        span = self.comm.allreduce(
            float(np.ptp(msh.geometry.x, axis=0).max()) if msh.geometry.x.size else 0.0, op=MPI.MAX
        )
        cells = [np.asarray(hits.array[offsets[i] : offsets[i + 1]], np.int32) for i in range(len(pts))]
        if n_cells and any(c.size == 0 for c in cells):
            # a point on the mesh's boundary whose coordinates carry round-off (a node of dolfinx's
            # geometry 1e-17 m past the face: compute_colliding_cells is exact): the cells within
            # 1e-9 of the mesh size
            tol = 1e-9 * span
            near = dgeom.compute_collisions_points(
                dgeom.bb_tree(msh, tdim, padding=tol, entities=np.arange(n_cells, dtype=np.int32)), pts
            )
            for i in (i for i, c in enumerate(cells) if c.size == 0):
                cand = np.asarray(near.links(i), np.int32)
                if cand.size:
                    d2 = dgeom.squared_distance(msh, tdim, cand, np.repeat(pts[i : i + 1], cand.size, axis=0))
                    cells[i] = cand[d2 <= tol * tol]
        found = np.concatenate(cells) if cells else np.zeros(0, np.int32)
        start = np.concatenate([[0], np.cumsum([c.size for c in cells])])
        mid = np.round(dmesh.compute_midpoints(msh, tdim, found) / (1e-9 * span)) if found.size else np.zeros((0, 3))
        key = np.full((len(pts), 3), np.inf)
        cell = np.full(len(pts), -1, np.int64)
        for i in range(len(pts)):
            m = np.arange(start[i], start[i + 1])
            if m.size:
                j = m[np.lexsort(mid[m].T[::-1])[0]]
                key[i], cell[i] = mid[j], found[j]
        keys = np.stack(self.comm.allgather(key)) if self.comm.size > 1 else key[None]
        reader = np.array([np.lexsort(keys[:, i].T[::-1])[0] for i in range(len(pts))], np.int64)
        outside = np.flatnonzero(~np.isfinite(keys[reader, np.arange(len(pts)), 0]))
        if outside.size:
            raise SceneError("probe.points", pts[outside[0]].tolist(), "lies outside the FEM mesh")
        cmap, gdofs = msh.geometry.cmaps[0], msh.geometry.dofmaps[0]
        for j in np.flatnonzero(reader == self.comm.rank):
            i, c = int(j), int(cell[j])
            geo = msh.geometry.x[gdofs[c]]
            yield i, c, geo, cmap.pull_back(pts[i].reshape(1, 3), geo)

    def _matrix(self, rows, cols, vals, n_rows: int) -> sp.csr_matrix:
        """(n_rows, n_dof_ghosted) CSR of the entries (empty on a rank that reads no point)."""
        cat = [np.concatenate(a) if a else np.zeros(0) for a in (rows, cols, vals)]
        A = sp.csr_matrix(
            (cat[2], (cat[0].astype(np.int64), cat[1].astype(np.int64))), shape=(n_rows, self.n_dof_ghosted)
        )
        A.eliminate_zeros()
        return A

    def probe_operator(self, points) -> sp.csr_matrix:
        """Interpolation matrix P (3 n_points x n_dof_ghosted): ``(P @ ghosted(u)).reshape(-1, 3)``
        is u at the points (under MPI this rank's share: the rows of the points it reads, summed
        over the ranks).

        Built from the FE basis functions at the points (pull-back to the reference cell and
        basix tabulation), so it works for P1/P2 and for velocities too.
        """
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        if pts.shape[1] != 3:
            raise SceneError("probe.points", points, "must be (n, 3) coordinates in m")
        if self.V.element.needs_dof_transformations:
            raise NotImplementedError("elements with dof transformations are not supported")
        belem = self.V.element.basix_element
        rows, cols, vals = [], [], []
        for i, c, _, X in self._locate(pts):
            phi = belem.tabulate(0, X)[0, 0, :, 0]
            nodes = self.V.dofmap.cell_dofs(c)
            for k in range(3):
                rows.append(np.full(nodes.size, 3 * i + k))
                cols.append(3 * nodes + k)
                vals.append(phi)
        return self._matrix(rows, cols, vals, 3 * len(pts))

    def plane_probe_operator(self, axis: str | int, value: float, tol: float | None = None) -> sp.csr_matrix:
        """Averaging matrix P (3 x n_dof): the mean of u over all nodes with x_axis = value +- tol."""
        a = AXES[axis] if isinstance(axis, str) else int(axis)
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
        """Stress matrix S (6 n_points x n_dof_ghosted): ``(S @ ghosted(u)).reshape(-1, 6)`` is the
        Cauchy stress (xx, yy, zz, yz, xz, xy) [Pa] at the points (the gradient in the cell
        :meth:`_locate` takes, so one-sided on element faces; under MPI this rank's rows).
        """
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        cmap = self.mesh.geometry.cmaps[0]
        belem = self.V.element.basix_element
        Q = self._lam.function_space
        voigt = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))
        rows, cols, vals = [], [], []
        for i, c, geo, X in self._locate(pts):
            dX = 1e-3 * np.eye(3)  # the map is polynomial of degree <= 2 per axis: central
            J = np.column_stack(
                [(cmap.push_forward(X + e, geo) - cmap.push_forward(X - e, geo))[0] / 2e-3 for e in dX]
            )  # differences are exact
            dphi = belem.tabulate(1, X)[1:4, 0, :, 0]  # (3, n) d/dX
            grad = np.linalg.solve(J.T, dphi)  # (3, n) d/dx
            nodes = self.V.dofmap.cell_dofs(c)
            q = Q.dofmap.cell_dofs(c)[0]
            lam, mu = float(self._lam.x.array[q]), float(self._mu.x.array[q])
            # eps_ab = (du_a/dx_b + du_b/dx_a)/2 = sum_n (u_n,a grad_b + u_n,b grad_a)/2
            E = np.zeros((6, 3, nodes.size))  # eps(voigt) per (component, node)
            for r, (a, b) in enumerate(voigt):
                E[r, a] += 0.5 * grad[b]
                E[r, b] += 0.5 * grad[a]
            S = 2.0 * mu * E
            S[:3] += lam * (grad[None, :, :] * 1.0)  # lambda tr(eps) on the normal stresses
            for r in range(6):
                for k in range(3):
                    rows.append(np.full(nodes.size, 6 * i + r))
                    cols.append(3 * nodes + k)
                    vals.append(S[r, k])
        return self._matrix(rows, cols, vals, 6 * len(pts))
