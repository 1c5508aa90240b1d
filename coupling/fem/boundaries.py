"""Faces of the FEM region: boundary kinds and plane-wave sources, lumped onto the face nodes.

- fixed / roller: all dofs, or the normal dof (axis-aligned faces only), of the face nodes held;
- viscous: Lysmer-Kuhlemeyer dashpots (paper Eqs 7-8), per node ``c = A (rho Cp n_k^2 +
  rho Cs (1 - n_k^2))`` on component k, the diagonal of ``A (Zp n n^T + Zs (I - n n^T))`` (exact
  for axis-aligned faces; on an inclined face the off-diagonal terms are dropped);
- plane-wave source (formulation.md section 3): traction ``2 rho Cp v_in(t)`` along the inward
  normal (P) or ``2 rho Cs v_in(t)`` along a tangential direction (S), lumped like the dashpot; the
  face is also absorbing.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import dolfinx_solver  # noqa: F401  (must be imported before dolfinx / petsc4py)

import numpy as np
import ufl
from dolfinx import fem
from dolfinx import mesh as dmesh
from mpi4py import MPI

from dlsm_plugin.errors import SceneError

log = logging.getLogger(__name__)

__all__ = ["FaceTerms", "PlaneWaveSource"]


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


class FaceTerms:
    """The face methods of :class:`coupling.fem.region.FEMRegion` (a base class of it: they use
    its ``mesh``, ``fmesh``, ``V``, ``n_nodes``, ``fixed``, ``damping``, ``_lump`` and ``_sources``)."""

    # what the region provides
    mesh: Any
    fmesh: Any
    V: Any
    comm: Any
    n_nodes: int
    fixed: np.ndarray
    damping: np.ndarray
    _fdim: int
    _zp: Any
    _zs: Any
    _sources: list[tuple[Callable, np.ndarray]]
    _lump: Callable[..., np.ndarray]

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
        from dlsm_plugin.boundaries.kinds import boundary_kind, kind_names

        for s in sources:
            if not isinstance(s, PlaneWaveSource):
                raise SceneError("fem.source", s, "must be a PlaneWaveSource")
            kind = bnd.get(s.face, "viscous")
            if kind != "viscous":
                raise SceneError(
                    f"boundary.{s.face}", kind, "a source face must be viscous (it absorbs returning waves)"
                )
            bnd[s.face] = "viscous"
        n = ufl.FacetNormal(self.mesh)
        ones = ufl.as_vector([1.0, 1.0, 1.0])
        for name, kind_name in bnd.items():  # dlsm_plugin.boundaries.kinds: what each kind holds, absorbs
            key = f"boundary.{name}"
            kind = boundary_kind(kind_name, key)
            if kind.periodic:
                raise SceneError(key, kind.name, f"allowed: {', '.join(kind_names(periodic=False))}")
            facets, ds = self._face(name, key)
            area, n2 = self._face_geometry(name, ds, key)
            if not kind.acts:
                continue
            nodes = fem.locate_dofs_topological(self.V, self._fdim, facets)
            nodes = nodes[nodes < self.n_nodes]
            axis = None
            if kind.holds == "normal":
                axis = int(np.argmax(n2))
                if n2[axis] < area * (1.0 - 1e-9):
                    raise SceneError(
                        key, kind.name, f"{kind.name} needs an axis-aligned plane face (it holds the normal component)"
                    )
            for k in kind.components(axis):
                self.fixed[3 * nodes + k] = True
            if kind.absorbing:  # diagonal of A (Zp n n^T + Zs (I - n n^T))
                nsq = ufl.as_vector([n[0] ** 2, n[1] ** 2, n[2] ** 2])
                self.damping += self._lump(self._zs * ones + (self._zp - self._zs) * nsq, ds)
                if n2.max() < area * (1.0 - 1e-9):
                    log.warning("face %s is not axis-aligned: diagonal Lysmer dashpot is an approximation there", name)
        for s in sources:
            facets, ds = self._face(s.face, f"source.{s.face}")
            if s.wave == "P":
                b = 2.0 * self._lump(-self._zp * n, ds)  # inward normal = -n
            elif s.wave == "S":
                if s.direction is None:
                    raise SceneError(
                        f"source.{s.face}.direction", None, "an S source needs a tangential polarisation vector"
                    )
                d = np.asarray(s.direction, dtype=float).reshape(3)
                if not np.linalg.norm(d) > 0:
                    raise SceneError(f"source.{s.face}.direction", s.direction, "must be non-zero")
                d = d / np.linalg.norm(d)
                area, _ = self._face_geometry(s.face, ds, f"source.{s.face}")
                dn = self._lump(ufl.dot(ufl.as_vector(d.tolist()), n) ** 2 * ones, ds)
                if self.comm.allreduce(float(dn.sum()), op=MPI.SUM) / 3.0 > 1e-10 * area:
                    raise SceneError(f"source.{s.face}.direction", s.direction, "must be tangential to the face")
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

    def source_dofs(self) -> list[tuple[Callable, np.ndarray, np.ndarray]]:
        """(pulse, dofs, values) of every source: the force is ``pulse(t) * values`` on ``dofs``
        (what :class:`dlsm_plugin.solver.run_guard.RunGuard` bounds the injected energy with)."""
        return [(pulse, np.flatnonzero(b), b[b != 0.0]) for pulse, b in self._sources]
