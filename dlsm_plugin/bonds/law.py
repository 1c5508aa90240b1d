"""What a bond law is (entry-point group ``dlsm_plugin.bond_laws``, ``[lattice] bond_law = "<name>"``).

A bond law turns a lattice and its materials into the rock bonds' constants and compiles them into
a plan that evaluates the internal force; :class:`~dlsm_plugin.regions.particles.ParticleRegion`
calls nothing else of it. The built-in law is the DLSM (:mod:`dlsm_plugin.bonds.dlsm`); a law lives
in its own folder: parameters from the material, NumPy reference, kernels, plan.

Importing a law's object must stay cheap (no Numba): the scene reads its ``formulations`` and a
region its constants; only :meth:`BondLaw.plan` loads kernels.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass
class BondConstants:
    """Per-entry and per-particle constants of a region's rock bonds (CSR entries of the kept bonds)."""

    kn: np.ndarray  # (nnz,) float32 normal stiffness, N/m
    ks: np.ndarray  # (nnz,) float32 shear stiffness, N/m (0: no shear term)
    vol: np.ndarray  # (n,) float64 volumetric stiffness lambda_v V_i, N m (0: none)
    paper: np.ndarray  # (n,) bool: the particle carries the law's full form (DLSM: the paper's)
    one_i: np.ndarray  # (k,) int64 particle of each one-sided term
    one_kappa: np.ndarray  # (k,) stiffness of the one-sided term [N/m]
    one_dx: np.ndarray  # (k, 3) bond vector [m]


@runtime_checkable
class BondPlan(Protocol):
    """A region's rock bonds compiled for the kernels."""

    def force(self, u: np.ndarray, f: np.ndarray) -> None:
        """f = -K u of the rock bonds, (n, 3) arrays in the region's particle order (f overwritten)."""

    def strain(self, particles=None) -> np.ndarray:
        """(k, 6) strain (xx, yy, zz, yz, xz, xy) of the last force evaluation."""


@runtime_checkable
class BondLaw(Protocol):
    """A bond law (see the module docstring)."""

    name: str
    #: the law's ``[lattice] shear`` choices (empty: the key is refused) and the default one
    formulations: tuple[str, ...]
    default_formulation: str
    formulation_help: str  # appended to the list of formulations when ``shear`` is refused

    def check_materials(self, materials, key: str = "material") -> None:
        """Raise a SceneError naming ``key.<field>`` if the law cannot model a material."""

    def constants(
        self,
        lattice,
        keep: np.ndarray,
        material_of: np.ndarray,
        materials,
        alpha: float,
        formulation: str,
        fixed: np.ndarray | None = None,
        needed: np.ndarray | None = None,
    ) -> BondConstants:
        """The rock bonds' constants (``keep``: the lattice's CSR entries that are rock bonds;
        ``alpha``: Eq 3 of the intact lattice; ``fixed``: (3n,) held dofs, if the law uses them;
        ``needed``: (n,) bool, the particles whose own constants must be right, None: all; a law
        may give the others cheaper ones, e.g. on a sub-lattice whose far rows are dropped)."""

    def depends_on_fixed(self, formulation: str) -> bool:
        """Whether :meth:`constants` changes with the held dofs (then the region re-makes them)."""

    def plan(self, region) -> BondPlan:
        """The region's rock bonds compiled for the kernels (ValueError if a fit is singular)."""

    def reference_force(self, region, u: np.ndarray) -> np.ndarray:
        """(n, 3) f = -dU/du of the rock bonds in plain NumPy (tests)."""

    def energy(self, region, u: np.ndarray) -> float:
        """The rock bonds' energy U(u) in plain NumPy (tests)."""

    def may_be_indefinite(self, formulation: str, materials) -> bool:
        """Whether a model of this formulation and these materials can have an indefinite K."""

    def certified_definite(self, region) -> bool:
        """Whether a certificate proves the region's K positive semi-definite (no spectrum needed)."""


__all__ = ["BondConstants", "BondLaw", "BondPlan"]
