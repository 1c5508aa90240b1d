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
degree 2 (negative N) uses Lanczos on the coupled operator. Both are the same on any number of MPI
ranks (:meth:`CoupledRegion.stable_dt`).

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
        ties: under MPI, the :class:`Ties` (N's columns: this rank's nodes, then the ghosts of
            ``ties.index_map``); None on one rank (N's columns: the FE nodes).
    """

    particles: np.ndarray
    N: sp.csr_matrix
    nodes: np.ndarray
    coincident: int
    ties: "Ties | None" = None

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


def _pull_back(fem, pts: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(reference coordinates (k, 3), signed distance to the cell boundary [~m] (k,)) of points
    ``pts`` (k, 3) in the local cells ``cells`` (k,) (one pull-back call per cell)."""
    msh = fem.mesh
    cell_type = msh.topology.cell_type.name
    cmap, gdofs, gx = msh.geometry.cmaps[0], msh.geometry.dofmaps[0], msh.geometry.x
    dist = np.full(cells.size, -np.inf)
    Xref = np.zeros((cells.size, 3))
    order = np.argsort(cells, kind="stable")
    bounds = np.flatnonzero(np.diff(cells[order])) + 1
    for group in np.split(order, bounds) if cells.size else ():
        geo = gx[gdofs[int(cells[group[0]])]]
        X = cmap.pull_back(pts[group], geo)
        Xref[group] = X
        dist[group] = _reference_distance(X, cell_type) * float(np.ptp(geo, axis=0).max())  # ~ metres
    return Xref, dist


def _basis(fem, Xref: np.ndarray, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N_i(x) (k, nb), local node of each (k, nb)) of the FE basis of ``cells`` at their points."""
    cell_type = fem.mesh.topology.cell_type.name
    dofs = np.asarray(fem.V.dofmap.list)
    if cells.size == 0:
        return np.zeros((0, dofs.shape[1])), np.zeros((0, dofs.shape[1]), np.int32)
    X = _clip_reference(Xref, cell_type)
    return fem.V.element.basix_element.tabulate(0, X)[0, :, :, 0], dofs[cells]


def _overlap_error(particles, p: int, cell) -> SceneError:
    return SceneError(
        "coupling.interface",
        particles.X[p].tolist(),
        f"particle {p} lies inside FE cell {int(cell)}: the particle region "
        "and the FEM mesh overlap (they may only touch on faces)",
    )


def _tied(slaves: np.ndarray, N: sp.csr_matrix, ties=None) -> Interface:
    """The :class:`Interface` of the ``slaves`` and their rows of N (checked, sorted)."""
    order = np.argsort(slaves)
    slaves, N = slaves[order], N[order].tocsr()
    N.sum_duplicates()
    rowsum = np.asarray(N.sum(axis=1)).ravel()
    if np.any(np.abs(rowsum - 1.0) > 1e-8):
        raise RuntimeError("interface shape functions do not sum to one (bad pull-back)")
    unit = (np.diff(N.indptr) == 1) & np.isclose(N.max(axis=1).toarray().ravel(), 1.0) if slaves.size else np.zeros(0)
    nodes = np.unique(N.indices)
    log.info(
        "interface: %d particles on %d FE nodes (%d coincide with a node)", slaves.size, nodes.size, int(unit.sum())
    )
    return Interface(slaves.astype(np.int64), N, nodes.astype(np.int64), int(unit.sum()), ties)


def _rows(phi: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> sp.csr_matrix:
    """CSR of the rows phi (k, nb) at columns cols (k, nb), entries below 1e-10 dropped."""
    keep = np.abs(phi) > 1e-10
    r = np.repeat(np.arange(phi.shape[0]), keep.sum(axis=1))
    return sp.csr_matrix((phi[keep], (r, cols[keep])), shape=shape)


def find_interface(particles, fem, tol: float | None = None) -> Interface:
    """Interface particles: the lattice's boundary particles that lie on the FEM mesh.

    Args:
        particles: a :class:`dlsm_plugin.regions.particles.ParticleRegion`.
        fem: a :class:`coupling.fem.FEMRegion` (anything with ``mesh``, ``V``, ``n_nodes``).
        tol: distance [m] within which a particle counts as on the FE mesh (default 1e-6 d).

    Returns:
        The :class:`Interface` (empty when the regions do not touch). Under MPI (the FE mesh on
        several ranks) each rank's own particles, tied to FE nodes of any rank
        (:func:`_find_interface_ranks`).

    Raises:
        SceneError: a particle lies strictly inside an FE cell (the regions overlap).
    """
    from dolfinx import geometry as dgeom

    d = particles.lattice.diameter
    tol = 1e-6 * d if tol is None else float(tol)
    if fem.mesh.comm.size > 1:
        return _find_interface_ranks(particles, fem, tol)
    n_nodes = fem.n_nodes
    full = particles.lattice.volume >= d**3 * (1.0 - 1e-9)
    cand = np.flatnonzero(~full)
    if cand.size == 0:
        return Interface.empty(n_nodes)
    msh = fem.mesh
    pts = np.ascontiguousarray(particles.X[cand], dtype=msh.geometry.x.dtype)
    tree = dgeom.bb_tree(msh, msh.topology.dim, padding=tol)
    coll = dgeom.compute_collisions_points(tree, pts)
    cells_of = np.asarray(coll.array)
    if cells_of.size == 0:
        return Interface.empty(n_nodes)
    pt_of = np.repeat(np.arange(pts.shape[0]), np.diff(np.asarray(coll.offsets)))
    # pull every (point, candidate cell) pair back to the reference cell
    Xref, dist = _pull_back(fem, pts[pt_of], cells_of)
    if np.any(dist > tol):
        k = int(np.flatnonzero(dist > tol)[0])
        raise _overlap_error(particles, int(cand[pt_of[k]]), cells_of[k])
    # first containing cell per point
    hit = np.flatnonzero(dist >= -tol)
    if hit.size == 0:
        return Interface.empty(n_nodes)
    hit = hit[np.unique(pt_of[hit], return_index=True)[1]]
    phi, nodes = _basis(fem, Xref[hit], cells_of[hit])
    return _tied(cand[pt_of[hit]], _rows(phi, nodes, (hit.size, n_nodes)))


def _find_interface_ranks(particles, fem, tol: float) -> Interface:
    """:func:`find_interface` with the FE mesh partitioned by dolfinx: this rank's own particles
    [0, n_owned) are located among every rank's cells (``dolfinx.geometry.determine_point_ownership``);
    the rank owning a particle's cell answers with N_i(x_p), the cell's nodes' global indices and
    their owners (one ``alltoall`` of small arrays); the nodes of other ranks become the ghosts of
    the :class:`Ties` IndexMap."""
    from dolfinx import geometry as dgeom

    from mpi4py import MPI

    comm, d = fem.mesh.comm, particles.lattice.diameter
    n_nodes = fem.n_nodes
    own = int(getattr(particles, "n_owned", particles.n_particles))
    full = particles.lattice.volume[:own] >= d**3 * (1.0 - 1e-9)
    cand = np.flatnonzero(~full)
    pts = np.ascontiguousarray(particles.X[cand], dtype=fem.mesh.geometry.x.dtype)
    pod = dgeom.determine_point_ownership(fem.mesh, pts, tol)
    src = np.asarray(pod.src_owner)  # per point of this rank: the rank holding its cell, or -1
    asked_by = np.asarray(pod.dest_owner)  # the points other ranks ask of this one (sorted by rank)
    Xref, dist = _pull_back(fem, np.asarray(pod.dest_points).reshape(-1, 3), np.asarray(pod.dest_cells, np.int32))
    phi, nodes = _basis(fem, Xref, np.asarray(pod.dest_cells, np.int32))
    imap = fem.V.dofmap.index_map
    flat = nodes.ravel().astype(np.int32)
    glob = np.asarray(imap.local_to_global(flat), np.int64).reshape(nodes.shape)
    owner = np.full(flat.size, comm.rank, np.int32)
    ghost = flat >= n_nodes
    owner[ghost] = np.asarray(imap.owners)[flat[ghost] - n_nodes]
    owners = owner.reshape(nodes.shape)
    replies = [(dist[m], phi[m], glob[m], owners[m]) for m in (np.flatnonzero(asked_by == q) for q in range(comm.size))]
    got = comm.alltoall(replies)
    inside = np.zeros(cand.size, bool)
    nb = int(np.asarray(fem.V.dofmap.list).shape[1])
    P = np.zeros((cand.size, nb))
    G = np.zeros((cand.size, nb), np.int64)
    R = np.zeros((cand.size, nb), np.int32)
    bad = -1
    for q, (dq, pq, gq, oq) in enumerate(got):
        mine = np.flatnonzero(src == q)  # in this rank's order (the order they were asked in)
        if mine.size:
            over = np.flatnonzero(dq > tol)
            if over.size and bad < 0:
                bad = int(cand[mine[over[0]]])
            inside[mine] = dq >= -tol
            P[mine], G[mine], R[mine] = pq, gq, oq
    first_bad = comm.allreduce(comm.rank if bad >= 0 else comm.size, op=MPI.MIN)
    if first_bad < comm.size:  # every rank raises
        if bad >= 0:
            raise _overlap_error(particles, bad, -1)
        raise SceneError("coupling.interface", f"a particle of rank {first_bad}", "lies inside an FE cell (overlap)")
    hit = np.flatnonzero(inside)
    P, G, R = P[hit], G[hit], R[hit]
    lo = int(imap.local_range[0])
    mine = (G >= lo) & (G < lo + n_nodes)
    far = ~mine & (np.abs(P) > 1e-10)  # the entries _rows keeps on other ranks' nodes
    ghosts, pos = np.unique(G[far], return_index=True)
    cols = np.where(mine, G - lo, 0)
    cols[far] = n_nodes + np.searchsorted(ghosts, G[far])
    ties = Ties(comm, n_nodes, ghosts, R[far][pos])
    N = _rows(P, cols, (hit.size, n_nodes + ghosts.size))
    return _tied(cand[hit], N, ties)


#: MPI tag of the ties' IndexMap set-up messages
_TAG = 4343


class Ties:
    """The FE node values this rank's interface particles read and the forces they give back.

    A dolfinx ``IndexMap`` over the FE nodes: owned entries this rank's owned nodes (the FE
    dofmap's numbering), ghosts the nodes of other ranks that the FE cells holding this rank's
    interface particles have; a ``dolfinx.la.Vector`` of block size 3 over it. ``forward``:
    u_nodes with the ghosts filled (``scatter_forward``, for u_p = N u); ``add_back``: N^T f added
    into the owners' entries (``scatter_reverse``, add).
    """

    def __init__(self, comm, n_nodes: int, ghosts: np.ndarray, owners: np.ndarray):
        from dolfinx import common, la

        self.index_map = common.IndexMap(
            comm, int(n_nodes), np.ascontiguousarray(ghosts, np.int64), np.ascontiguousarray(owners, np.int32), _TAG
        )
        self.vector = la.vector(self.index_map, 3, dtype=np.float64)
        self.n3 = 3 * int(n_nodes)
        self.n_ghosts = int(ghosts.size)

    def forward(self, u_nodes: np.ndarray) -> np.ndarray:
        """u over the owned nodes and the ghosts (3 (n_nodes + n_ghosts),); a collective call."""
        a = self.vector.array
        a[: self.n3] = u_nodes
        self.vector.scatter_forward()
        return a

    def add_back(self, dofs: np.ndarray, values: np.ndarray, f_nodes: np.ndarray) -> None:
        """f_nodes (owned, 3 n_nodes) += the ``values`` at tie dofs ``dofs`` of every rank; collective."""
        from dolfinx import la

        a = self.vector.array
        a[:] = 0.0
        a[dofs] = values
        self.vector.scatter_reverse(la.InsertMode.add)
        f_nodes += a[: self.n3]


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
        from dlsm_plugin.ranks import SERIAL, Ranks

        self.particles = particles
        self.fem = fem
        n_p = 0 if particles is None else particles.n_particles
        self.n_particles = n_p
        self.n_nodes = fem.n_nodes
        self.n_p3 = 3 * n_p
        self.n_dof = self.n_p3 + fem.n_dof
        comm = getattr(fem, "comm", None)
        distributed = comm is not None and comm.size > 1
        #: where the model lives: the particles' ranks (slabs) and the FE mesh's, one communicator
        self.ranks = (
            particles.ranks if particles is not None and distributed else (Ranks(comm) if distributed else SERIAL)
        )
        if interface is None:
            interface = Interface.empty(fem.n_nodes) if particles is None else find_interface(particles, fem)
        self.interface = interface
        self._ties = interface.ties if distributed else None
        if distributed and particles is not None and self._ties is None:
            raise ValueError("an interface under MPI needs its Ties (find_interface)")
        s = interface.particles
        self._slave_dofs = (3 * s[:, None] + np.arange(3)[None, :]).ravel()
        self._N3 = sp.kron(interface.N, sp.identity(3, format="csr"), format="csr")
        sl, n3 = self._slave_dofs, self.n_p3
        # the interface nodes' dofs (of the Ties' numbering under MPI) and N restricted to them:
        # dense when small (a numpy product costs microseconds where a scipy call costs tens)
        self._itf3 = (3 * interface.nodes[:, None] + np.arange(3)[None, :]).ravel()
        self._itf_dofs = n3 + self._itf3
        Nc = self._N3[:, self._itf3]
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
            held = np.zeros(self.n_dof)  # a held interface particle holds its nodes
            held[sl] = particles.fixed[sl]
            self._add_back(abs(self._NcT) @ held[sl], held)
            self.fixed[n3:] |= held[n3:] > 0.0
            self.fixed[sl] = True
        bad = (~self.fixed) & (self.mass <= 0.0)
        if self.ranks.max(int(np.any(bad))):
            k = int(np.flatnonzero(bad)[0]) if np.any(bad) else -1
            raise SceneError(
                "coupling.mass",
                float(self.mass[k]) if k >= 0 else "<= 0 on another rank",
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
        if self._ties is not None:  # every rank fills the ghosts (a collective call)
            nodes = self._ties.forward(z[self.n_p3 :])
            if self._slave_dofs.size:
                out[self._slave_dofs] = self._Nc @ nodes[self._itf3]
        elif self._slave_dofs.size:
            out[self._slave_dofs] = self._Nc @ z[self._itf_dofs]
        return out

    def fem_part(self, z: np.ndarray) -> np.ndarray:
        """View of the FE node block of z (3 n_nodes,)."""
        return z[self.n_p3 :]

    def fold(self, f: np.ndarray) -> None:
        """Move the force on interface particles onto the FE nodes (N^T) and clear it there
        (under MPI onto nodes of any rank: a collective call)."""
        if self._slave_dofs.size or self._ties is not None:
            self._add_back(self._NcT @ f[self._slave_dofs], f)
            f[self._slave_dofs] = 0.0

    def _add_back(self, g: np.ndarray, f: np.ndarray) -> None:
        """f's FE block += ``g`` (values on the interface nodes' dofs), summed on their owners."""
        if self._ties is not None:
            self._ties.add_back(self._itf3, g, f[self.n_p3 :])
        elif g.size:
            f[self._itf_dofs] += g

    def particle_operator(self) -> sp.csr_matrix:
        """T_p (3 n_p, n_dof): z -> displacement of every particle (see particle_displacement)."""
        if self._ties is not None:
            raise NotImplementedError("particle_operator is one-rank only (probes read particle_displacement)")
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

    def particle_weights(self, particles: np.ndarray, weights: np.ndarray) -> sp.csr_matrix:
        """(3, 3 n_p) on the particle displacements: the weighted sum over some particles."""
        idx = np.asarray(particles, np.int64)
        w = np.asarray(weights, float)
        rows = np.repeat(np.arange(3), idx.size)
        cols = np.concatenate([3 * idx + k for k in range(3)])
        return sp.csr_matrix((np.tile(w, 3), (rows, cols)), shape=(3, self.n_p3))

    def particle_rows(self, particles: np.ndarray, weights: np.ndarray) -> sp.csr_matrix:
        """Operator (3, n_dof): the weighted sum of the displacements of some particles (one rank)."""
        return (self.particle_weights(particles, weights) @ self.particle_operator()).tocsr()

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
        """Critical step of the coupled system [s] (no safety factor), the same on any number of
        MPI ranks (to round-off: the sums over the ranks).

        Args:
            method: ``"bound"``: min(dt_dlsm, dt_fem), a safe step when every interface weight
                N_i(x_p) >= 0 (degree 1; see the module docstring); dt_dlsm is the particle part's
                bound of its initial weights or Lanczos (``any_ranks``: what every rank's window
                gives), dt_fem the FE part's eigenvalue (one rank) or converged Lanczos (several);
                ``"power"``: Lanczos on the coupled M^-1 K (2 % margin; its dot products summed over
                the ranks, its start a hash of the particles' lattice indices and the FE nodes'
                positions); ``"auto"``: bound when N >= 0, else the smaller of both.
        """
        if method not in ("auto", "bound", "power"):
            raise SceneError("coupling.stable_dt.method", method, "allowed 'auto', 'bound', 'power'")
        if method == "auto" and self._dt is not None:
            return self._dt
        dts = []
        if method in ("auto", "bound"):
            dt_p = self.particles.stable_dt(any_ranks=True) if self.n_p3 else math.inf
            dts.append(dt_p)
            # the FE step matters only when it is the smaller one: a Gershgorin bound (cheap, safe)
            # settles that without an eigenvalue solve when the lattice is finer than the mesh
            dt_g = self.fem.stable_dt("gershgorin") if self.n_p3 and hasattr(self.fem, "K") else 0.0
            dts.append(dt_g if dt_g >= dt_p else self.fem.stable_dt())
        N = self.interface.N
        negative = self.ranks.max(int(N.nnz > 0 and N.data.min() < 0.0))
        if method == "power" or (method == "auto" and negative):
            lam = max_eigenvalue(self)  # the particle region's Lanczos, on M_z, K_z
            dts.append(2.0 / math.sqrt(lam) if lam > 0 else math.inf)
        dt = min(dts)
        if method == "auto":
            self._dt = dt
        return dt

    def dof_keys(self) -> np.ndarray:
        """(n_dof,) uint64 keys of z's dofs that no partition changes (the start of the coupled
        Lanczos iteration, :func:`dlsm_plugin.regions.critical_step.hashed_noise`): the particles'
        lattice indices (:func:`~dlsm_plugin.regions.critical_step.grid_keys`) and the FE nodes'
        positions (:meth:`coupling.fem.FEMRegion.dof_keys`), the two kept apart by their top bit."""
        from dlsm_plugin.regions.critical_step import grid_keys

        parts = []
        if self.n_p3:
            gk = grid_keys(self.particles.lattice)[: self.n_particles]
            with np.errstate(over="ignore"):
                gk = np.repeat(gk, 3) * np.uint64(3) + np.tile(np.arange(3, dtype=np.uint64), gk.size)
            parts.append(gk >> np.uint64(1))
        fem_keys = self.fem.dof_keys() if hasattr(self.fem, "dof_keys") else np.arange(self.fem.n_dof, dtype=np.uint64)
        parts.append((fem_keys >> np.uint64(1)) | np.uint64(1 << 63))
        return np.concatenate(parts)

    # ---------------------------------------------------------------- energy
    def kinetic_energy(self, v: np.ndarray) -> float:
        """1/2 v.M_z v [J], summed over the ranks (an MPI margin's velocities are zero)."""
        return 0.5 * float(self.ranks.sum(float(np.dot(self.mass * v, v))))

    def potential_energy(self, u: np.ndarray) -> float:
        f = np.empty(self.n_dof)
        self.internal_force(u, f)
        return -0.5 * float(self.ranks.sum(float(np.dot(u, f))))

    @property
    def n_owned_particles(self) -> int:
        """This rank's own particles (all of them on one rank)."""
        p = self.particles
        return 0 if p is None else int(getattr(p, "n_owned", p.n_particles))

    def summary(self) -> dict:
        """Sizes of both regions and the interface (for summary.json), summed over the ranks; under
        MPI also ``particles_per_rank`` and ``fem_nodes_per_rank`` (owned)."""
        p, ranks = self.particles, self.ranks
        own = self.n_owned_particles
        if p is None:
            bonds = joints = 0
        elif ranks.distributed:  # the entries of owned rows, each bond in two rows
            joints = int(ranks.sum(int(np.count_nonzero(p.pairs.i < own))))
            bonds = (int(ranks.sum(int(p.indptr[own]))) + joints) // 2
            joints //= 2
        else:
            bonds, joints = int(p.nbr.shape[0] // 2 + p.pairs.n_bonds), int(p.pairs.n_bonds)
        n_itf_nodes = self.interface.nodes.size
        if self._ties is not None:  # the owned nodes any rank's interface particles are tied to
            hit = np.zeros(self.n_dof)
            self._add_back(np.ones(self._itf3.size), hit)
            n_itf_nodes = int(np.count_nonzero(hit[self.n_p3 :: 3] > 0.0))
        cells = self.fem.mesh.topology.index_map(3).size_local if hasattr(self.fem, "mesh") else None

        def total(x):
            return int(ranks.sum(int(x)))

        out = {
            "n_particles": total(own),
            "n_bonds": bonds,
            "n_joint_bonds": joints,
            "n_fem_nodes": total(self.n_nodes),
            "n_fem_dofs": total(self.fem.n_dof),
            "n_fem_cells": total(cells) if cells is not None else None,
            "fem_degree": int(getattr(self.fem, "degree", 1)),
            "n_interface_particles": total(self.interface.n_particles),
            "n_interface_nodes": total(n_itf_nodes),
            "n_interface_coincident": total(self.interface.coincident),
            "n_dof": int(self.n_dof) if not ranks.distributed else total(3 * own + self.fem.n_dof),
            "ranks": ranks.size,
        }
        if ranks.distributed:
            out["particles_per_rank"] = ranks.bcast(ranks.gather(own))
            out["fem_nodes_per_rank"] = ranks.bcast(ranks.gather(int(self.n_nodes)))
            out["interface_particles_per_rank"] = ranks.bcast(ranks.gather(int(self.interface.n_particles)))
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
