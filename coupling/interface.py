"""One explicit time loop over a DLSM particle region and a dolfinx FEM region (shared interface).

Method (docs/theory-coupling.md): the particle region and the FEM region each own a half-space
(or any volumes) that touch on interface faces. Every particle that lies on the FEM mesh's
boundary is an *interface particle*: it is not an unknown of its own but is tied to the FE face by
the FE shape functions (a multi-point constraint)

    u_p = sum_i N_i(x_p) u_i            (N: the FE basis at the particle, N_i(x_p) = 1 on a node).

With the combined unknowns z = [u_particles (interface entries unused), u_nodes] and the map
q = T z onto all particle and node displacements, the coupled model is

    K_z = T^T (K_dlsm (+) K_fem) T,   f_z = T^T f_q,   M_z = diag(T^T M_q T 1) = M_fem + N^T m_p,
    C_z = C_fem + N^T c_p (dashpots lumped the same way).

K_z is symmetric, so central differences conserve the discrete energy exactly
(:func:`dlsm_plugin.solver.integrator.shadow_energy` over the coupled arrays). When every interface
particle coincides with a node (h = d) T is a selection: interface particles ARE the FE nodes, their
masses (half tributary volume + FE lumped mass) and forces are summed. With a coarser FE face
(h = 2d, 4d, ...) the in-between particles follow the FE face and give their force and mass back
with N^T. The interface particles carry the lattice's face weights (volume 1/2, in-plane bonds 1/2)
so each side contributes its half and a uniform stress passes the interface without spurious
force (exactly for Q1 faces and aligned lattices; see the theory note for P1 triangles).

Stable step: with N >= 0 (degree-1 faces) the row-sum lumped M_z dominates T^T M_q T, so
lambda_max(M_z^-1 K_z) <= max(lambda_max of each region) and min(dt_dlsm, dt_fem) is a safe step;
degree 2 (negative N) uses power iteration on the coupled operator.

Example::

    from coupling.interface import couple
    coupled = couple(particle_region, fem_region)       # finds the interface itself
    integ = CentralDifference(coupled, 0.8 * coupled.stable_dt())
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from dlsm_plugin.errors import SceneError
from dlsm_plugin.regions.particles import max_eigenvalue

log = logging.getLogger(__name__)

__all__ = ["Interface", "CoupledRegion", "find_interface", "couple"]


# --------------------------------------------------------------------------------------------
# Interface detection
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Interface:
    """Interface particles and the FE shape functions that tie them to the FE face.

    Attributes:
        particles: (k,) sorted indices of the interface particles in the particle region.
        N: (k, n_nodes) CSR, row p holds N_i(x_p) for the nodes i of the FE face (rows sum to 1).
        nodes: (m,) FE nodes that carry interface particles (columns of N with an entry).
        coincident: number of interface particles sitting on an FE node (row = one unit entry).
    """

    particles: np.ndarray
    N: sp.csr_matrix
    nodes: np.ndarray
    coincident: int

    @property
    def n_particles(self) -> int:
        return int(self.particles.size)

    @classmethod
    def empty(cls, n_nodes: int) -> "Interface":
        return cls(np.zeros(0, np.int64), sp.csr_matrix((0, n_nodes)), np.zeros(0, np.int64), 0)


def _reference_distance(X: np.ndarray, cell_type: str) -> np.ndarray:
    """Signed distance (reference units) of reference points to the reference cell boundary."""
    if cell_type == "hexahedron":
        return np.minimum(X, 1.0 - X).min(axis=1)
    if cell_type == "tetrahedron":
        return np.minimum(X.min(axis=1), 1.0 - X.sum(axis=1))
    raise SceneError("fem.cell", cell_type, "interfaces need tetrahedron or hexahedron cells")


def _clip_reference(X: np.ndarray, cell_type: str) -> np.ndarray:
    X = np.clip(X, 0.0, 1.0)
    if cell_type == "tetrahedron":
        s = X.sum(axis=1)
        over = s > 1.0
        X[over] /= s[over, None]
    return X


def find_interface(particles, fem, tol: float | None = None) -> Interface:
    """Interface particles: the lattice's boundary particles that lie on the FEM mesh.

    Args:
        particles: a :class:`dlsm_plugin.regions.particles.ParticleRegion`.
        fem: a :class:`coupling.fem.FEMRegion` (anything with ``mesh``, ``V``, ``n_nodes``).
        tol: distance [m] within which a particle counts as on the FE mesh (default 1e-6 d).

    Returns:
        The :class:`Interface` (empty when the regions do not touch).

    Raises:
        SceneError: a particle lies strictly inside an FE cell (the regions overlap).
    """
    from dolfinx import geometry as dgeom

    d = particles.lattice.diameter
    tol = 1e-6 * d if tol is None else float(tol)
    n_nodes = fem.n_nodes
    full = particles.lattice.volume >= d**3 * (1.0 - 1e-9)
    cand = np.flatnonzero(~full)
    if cand.size == 0:
        return Interface.empty(n_nodes)
    msh = fem.mesh
    pts = np.ascontiguousarray(particles.X[cand], dtype=msh.geometry.x.dtype)
    tree = dgeom.bb_tree(msh, msh.topology.dim, padding=tol)
    coll = dgeom.compute_collisions_points(tree, pts)
    offsets = np.asarray(coll.offsets)
    cells_of = np.asarray(coll.array)
    counts = np.diff(offsets)
    if cells_of.size == 0:
        return Interface.empty(n_nodes)
    pt_of = np.repeat(np.arange(pts.shape[0]), counts)
    cell_type = msh.topology.cell_type.name
    cmap = msh.geometry.cmaps[0]
    gdofs = msh.geometry.dofmaps[0]
    gx = msh.geometry.x
    # pull every (point, candidate cell) pair back to the reference cell, one call per cell
    dist = np.full(cells_of.size, -np.inf)
    Xref = np.zeros((cells_of.size, 3))
    order = np.argsort(cells_of, kind="stable")
    bounds = np.flatnonzero(np.diff(cells_of[order])) + 1
    for group in np.split(order, bounds):
        c = int(cells_of[group[0]])
        geo = gx[gdofs[c]]
        X = cmap.pull_back(pts[pt_of[group]], geo)
        Xref[group] = X
        dist[group] = _reference_distance(X, cell_type) * float(np.ptp(geo, axis=0).max())  # ~ metres
    inside = dist >= -tol
    if np.any(dist > tol):
        k = int(np.flatnonzero(dist > tol)[0])
        p = int(cand[pt_of[k]])
        raise SceneError(
            "coupling.interface",
            particles.X[p].tolist(),
            f"particle {p} lies inside FE cell {int(cells_of[k])}: the particle region "
            "and the FEM mesh overlap (they may only touch on faces)",
        )
    # first containing cell per point
    hit = np.flatnonzero(inside)
    if hit.size == 0:
        return Interface.empty(n_nodes)
    first = np.unique(pt_of[hit], return_index=True)[1]
    hit = hit[first]
    slaves = cand[pt_of[hit]]
    belem = fem.V.element.basix_element
    rows, cols, vals = [], [], []
    X = _clip_reference(Xref[hit], cell_type)
    for r, c in enumerate(cells_of[hit]):
        phi = belem.tabulate(0, X[r : r + 1])[0, 0, :, 0]
        nodes = fem.V.dofmap.cell_dofs(int(c))
        keep = np.abs(phi) > 1e-10
        rows.append(np.full(int(keep.sum()), r))
        cols.append(nodes[keep])
        vals.append(phi[keep])
    N = sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(slaves.size, n_nodes)
    )
    N.sum_duplicates()
    order = np.argsort(slaves)
    slaves, N = slaves[order], N[order].tocsr()
    rowsum = np.asarray(N.sum(axis=1)).ravel()
    if np.any(np.abs(rowsum - 1.0) > 1e-8):
        raise RuntimeError("interface shape functions do not sum to one (bad pull-back)")
    unit = (np.diff(N.indptr) == 1) & np.isclose(N.max(axis=1).toarray().ravel(), 1.0)
    nodes = np.unique(N.indices)
    log.info(
        "interface: %d particles on %d FE nodes (%d coincide with a node)", slaves.size, nodes.size, int(unit.sum())
    )
    return Interface(slaves.astype(np.int64), N, nodes.astype(np.int64), int(unit.sum()))


# --------------------------------------------------------------------------------------------
# Coupled region
# --------------------------------------------------------------------------------------------
class CoupledRegion:
    """A particle region and an FEM region as one :class:`dlsm_plugin.regions.base.Region`.

    Unknowns: ``z = [u_particles (3 n_p), u_nodes (3 n_nodes)]``. The interface particles' entries
    of the particle block are not unknowns (fixed, zero mass; their displacement is N u_nodes, see
    :meth:`particle_displacement`).

    Args:
        particles: the DLSM :class:`~dlsm_plugin.regions.particles.ParticleRegion`, or None (FEM only).
        fem: the FEM region (:class:`coupling.fem.FEMRegion` or anything with the Region arrays,
            ``internal_force``, ``external_force``, ``stable_dt`` and ``n_nodes``).
        interface: from :func:`find_interface` (found here when None).

    Attributes:
        n_dof, mass, damping, fixed: the Region arrays over z.
        n_p3: length of the particle block (3 n_particles).
        time_particles, time_fem: wall time [s] spent in each region's internal force.
    """

    def __init__(self, particles, fem, interface: Interface | None = None):
        self.particles = particles
        self.fem = fem
        n_p = 0 if particles is None else particles.n_particles
        self.n_particles = n_p
        self.n_nodes = fem.n_nodes
        self.n_p3 = 3 * n_p
        self.n_dof = self.n_p3 + fem.n_dof
        if interface is None:
            interface = Interface.empty(fem.n_nodes) if particles is None else find_interface(particles, fem)
        self.interface = interface
        s = interface.particles
        self._slave_dofs = (3 * s[:, None] + np.arange(3)[None, :]).ravel()
        self._N3 = sp.kron(interface.N, sp.identity(3, format="csr"), format="csr")
        sl, n3 = self._slave_dofs, self.n_p3
        # the interface nodes' dofs and N restricted to them: dense when small (a numpy product
        # costs microseconds where a scipy call costs tens)
        self._itf_dofs = n3 + (3 * interface.nodes[:, None] + np.arange(3)[None, :]).ravel()
        Nc = self._N3[:, self._itf_dofs - n3]
        small = Nc.shape[0] * Nc.shape[1] <= 20_000
        self._Nc = Nc.toarray() if small else Nc.tocsr()
        self._NcT = self._Nc.T.copy() if small else Nc.T.tocsr()

        def combine(p_arr, f_arr):  # M_fem + N^T m_p (and the same for the dashpots)
            out = np.zeros(self.n_dof)
            if n_p:
                out[:n3] = p_arr
            out[n3:] += f_arr
            self.fold(out)
            return out

        self.mass = combine(particles.mass if n_p else None, fem.mass)
        self.damping = combine(particles.damping if n_p else None, fem.damping)
        self.fixed = np.zeros(self.n_dof, dtype=bool)
        self.fixed[n3:] = fem.fixed
        if n_p:
            self.fixed[:n3] = particles.fixed
            held = particles.fixed[sl].astype(float)  # a held interface particle holds its nodes
            self.fixed[self._itf_dofs] |= (abs(self._NcT) @ held) > 0.0
            self.fixed[sl] = True
        bad = (~self.fixed) & (self.mass <= 0.0)
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            raise SceneError(
                "coupling.mass",
                float(self.mass[k]),
                f"dof {k} has non-positive lumped mass: the FE face shape functions give "
                "negative interface weights; use degree 1 or h = d at the interface",
            )
        self._up = np.zeros(self.n_p3)
        self._sources: list[tuple[Callable, np.ndarray, np.ndarray]] = []
        self.time_particles = 0.0
        self.time_fem = 0.0
        self._dt: float | None = None
        self._Tp: sp.csr_matrix | None = None

    # ---------------------------------------------------------------- maps
    def particle_displacement(self, z: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Displacement of every particle (interface ones from N u_nodes), (3 n_p,)."""
        out = np.empty(self.n_p3) if out is None else out
        out[:] = z[: self.n_p3]
        if self._slave_dofs.size:
            out[self._slave_dofs] = self._Nc @ z[self._itf_dofs]
        return out

    def fem_part(self, z: np.ndarray) -> np.ndarray:
        """View of the FE node block of z (3 n_nodes,)."""
        return z[self.n_p3 :]

    def fold(self, f: np.ndarray) -> None:
        """Move the force on interface particles onto the FE nodes (N^T) and clear it there."""
        if self._slave_dofs.size:
            f[self._itf_dofs] += self._NcT @ f[self._slave_dofs]
            f[self._slave_dofs] = 0.0

    def particle_operator(self) -> sp.csr_matrix:
        """T_p (3 n_p, n_dof): z -> displacement of every particle (see particle_displacement)."""
        if self._Tp is None:
            n3, sl = self.n_p3, self._slave_dofs
            keep = np.ones(n3)
            keep[sl] = 0.0
            E = sp.csr_matrix((n3, self.fem.n_dof))
            if sl.size:
                S = sp.csr_matrix((np.ones(sl.size), (sl, np.arange(sl.size))), shape=(n3, sl.size))
                E = (S @ self._N3).tocsr()
            self._Tp = sp.hstack([sp.diags(keep, format="csr"), E], format="csr")
        return self._Tp

    def particle_rows(self, particles: np.ndarray, weights: np.ndarray) -> sp.csr_matrix:
        """Operator (3, n_dof): the weighted sum of the displacements of some particles."""
        idx = np.asarray(particles, np.int64)
        w = np.asarray(weights, float)
        rows = np.repeat(np.arange(3), idx.size)
        cols = np.concatenate([3 * idx + k for k in range(3)])
        W = sp.csr_matrix((np.tile(w, 3), (rows, cols)), shape=(3, self.n_p3))
        return (W @ self.particle_operator()).tocsr()

    def fem_rows(self, P: sp.spmatrix) -> sp.csr_matrix:
        """Embed an operator on the FE dofs (rows x 3 n_nodes) into z."""
        P = sp.csr_matrix(P)
        return sp.hstack([sp.csr_matrix((P.shape[0], self.n_p3)), P], format="csr")

    # ---------------------------------------------------------------- sources
    def add_force(self, pulse: Callable, dofs: np.ndarray, values: np.ndarray) -> None:
        """Add the force ``pulse(t) * values`` [N] on dofs of z (e.g. a source on part of a face)."""
        dofs = np.asarray(dofs, np.int64)
        values = np.asarray(values, float)
        keep = ~self.fixed[dofs]
        self._sources.append((pulse, dofs[keep], values[keep]))

    def source_dofs(self) -> list[tuple[Callable, np.ndarray, np.ndarray]] | None:
        """(pulse, dofs, values) of every source over z, folded as the forces are (the force is
        ``pulse(t) * values`` on ``dofs``); None when the FE part does not list its sources."""
        if not hasattr(self.fem, "source_forces"):
            return None
        n3 = self.n_p3
        dense = []
        for s in self.particles.sources if n3 else ():
            b = np.zeros(self.n_dof)
            b[:n3].reshape(-1, 3)[s.particles] += s.weights[:, None] * s.direction[None, :]
            self.fold(b)
            dense.append((s.pulse, b))
        for pulse, values in self.fem.source_forces:
            b = np.zeros(self.n_dof)
            b[n3:] = values
            dense.append((pulse, b))
        for pulse, dofs, values in self._sources:
            b = np.zeros(self.n_dof)
            np.add.at(b, dofs, values)
            dense.append((pulse, b))
        return [(pulse, np.flatnonzero(b), b[b != 0.0]) for pulse, b in dense]

    # ---------------------------------------------------------------- Region protocol
    def internal_force(self, u: np.ndarray, f: np.ndarray) -> None:
        """Overwrite f with T^T f_int(T u)."""
        n3 = self.n_p3
        if n3:
            t0 = time.perf_counter()
            self.particle_displacement(u, self._up)
            self.particles.internal_force(self._up, f[:n3])
            self.time_particles += time.perf_counter() - t0
        t0 = time.perf_counter()
        self.fem.internal_force(u[n3:], f[n3:])
        self.time_fem += time.perf_counter() - t0
        self.fold(f)

    def external_force(self, t: float, f: np.ndarray) -> None:
        n3 = self.n_p3
        if n3 and self.particles.sources:
            self.particles.external_force(t, f[:n3])
            self.fold(f)
        self.fem.external_force(t, f[n3:])
        for pulse, dofs, values in self._sources:
            a = float(pulse(t))
            if a != 0.0:
                f[dofs] += a * values

    def stable_dt(self, method: str = "auto") -> float:
        """Critical step of the coupled system [s] (no safety factor).

        Args:
            method: ``"bound"``: min(dt_dlsm, dt_fem), a safe step when every interface weight
                N_i(x_p) >= 0 (degree 1; see the module docstring); ``"power"``: power iteration
                on the coupled M^-1 K (2 % margin); ``"auto"``: bound when N >= 0, else the
                smaller of both.
        """
        if method not in ("auto", "bound", "power"):
            raise SceneError("coupling.stable_dt.method", method, "allowed 'auto', 'bound', 'power'")
        if method == "auto" and self._dt is not None:
            return self._dt
        dts = []
        if method in ("auto", "bound"):
            dt_p = self.particles.stable_dt() if self.n_p3 else math.inf
            dts.append(dt_p)
            # the FE step matters only when it is the smaller one: a Gershgorin bound (cheap, safe)
            # settles that without an eigenvalue solve when the lattice is finer than the mesh
            dt_g = self.fem.stable_dt("gershgorin") if self.n_p3 and hasattr(self.fem, "K") else 0.0
            dts.append(dt_g if dt_g >= dt_p else self.fem.stable_dt())
        negative = self.interface.N.nnz and self.interface.N.data.min() < 0.0
        if method == "power" or (method == "auto" and negative):
            lam = max_eigenvalue(self)  # the particle region's power iteration, on M_z, K_z
            dts.append(2.0 / math.sqrt(lam) if lam > 0 else math.inf)
        dt = min(dts)
        if method == "auto":
            self._dt = dt
        return dt

    # ---------------------------------------------------------------- energy
    def kinetic_energy(self, v: np.ndarray) -> float:
        return 0.5 * float(np.dot(self.mass * v, v))

    def potential_energy(self, u: np.ndarray) -> float:
        f = np.empty(self.n_dof)
        self.internal_force(u, f)
        return -0.5 * float(np.dot(u, f))

    def summary(self) -> dict:
        """Sizes of both regions and the interface (for summary.json)."""
        p = self.particles
        out = {
            "n_particles": int(self.n_particles),
            "n_bonds": int(p.nbr.shape[0] // 2 + p.pairs.n_bonds) if p is not None else 0,
            "n_joint_bonds": int(p.pairs.n_bonds) if p is not None else 0,
            "n_fem_nodes": int(self.n_nodes),
            "n_fem_dofs": int(self.fem.n_dof),
            "n_fem_cells": int(self.fem.mesh.topology.index_map(3).size_local) if hasattr(self.fem, "mesh") else None,
            "fem_degree": int(getattr(self.fem, "degree", 1)),
            "n_interface_particles": int(self.interface.n_particles),
            "n_interface_nodes": int(self.interface.nodes.size),
            "n_interface_coincident": int(self.interface.coincident),
            "n_dof": int(self.n_dof),
        }
        return out


def couple(particles, fem, tol: float | None = None) -> CoupledRegion:
    """Couple a particle region and an FEM region that touch on faces (interface found here).

    Args:
        particles: :class:`dlsm_plugin.regions.particles.ParticleRegion` whose domain ends on the FE
            boundary (interface particles carry face weights there).
        fem: :class:`coupling.fem.FEMRegion` on a mesh that ends on the particle domain.
        tol: on-mesh tolerance [m] (default 1e-6 d).

    Returns:
        The :class:`CoupledRegion`; raises SceneError when the regions overlap or do not touch.
    """
    itf = find_interface(particles, fem, tol)
    if itf.n_particles == 0:
        raise SceneError("coupling.interface", 0, "no particle lies on the FEM mesh: the regions do not touch")
    return CoupledRegion(particles, fem, itf)
