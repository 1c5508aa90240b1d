"""The DLSM bond law (entry point ``dlsm_plugin.bond_laws: dlsm``): :data:`LAW`.

Its pieces, one module each: the bond constants of a material (Eqs 1-3, :mod:`.springs`), the
lattice formulations that choose them per particle (``[lattice] shear``: hybrid, volumetric,
paper; :mod:`.formulation`), the star certificates of the hybrid (:mod:`.certificates`), the
bulk lattice's Fourier symbol (:mod:`.fourier`), the NumPy reference (:mod:`.reference`), the
kernels and their plan (:mod:`.kernels`, :mod:`.csr_plan`; the box stencil :mod:`.kernels_stencil`; which of
the two a region runs: :mod:`.paths`).
Importing this package loads no kernels: :meth:`DLSMLaw.plan` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dlsm_plugin.bonds.dlsm import certificates, formulation, reference, springs


@dataclass(frozen=True)
class DLSMLaw:
    """The Distinct Lattice Spring Model: normal springs and the multi-body shear spring on the
    particles' least-squares strain (docs/theory.md), plus the volumetric split for nu > 0.25."""

    name: str = "dlsm"
    formulations: tuple[str, ...] = springs.SHEAR_FORMULATIONS
    default_formulation: str = springs.DEFAULT_SHEAR
    formulation_help: str = "('hybrid' and 'volumetric' are stable for every nu; 'paper' is the seed paper's Eqs 1-2)"

    def check_materials(self, materials, key: str = "material") -> None:
        """Every isotropic material (-1 < nu < 0.5) is allowed."""

    def constants(self, lattice, keep, material_of, materials, alpha, formulation_name, fixed=None, needed=None):
        """kn, ks per rock entry, the volumetric stiffness per particle and the one-sided terms
        (:func:`.formulation.bond_constants`; ``needed``: the particles whose stars are certified)."""
        return formulation.bond_constants(
            lattice, keep, material_of, materials, alpha, formulation_name, fixed=fixed, needed=needed
        )

    def depends_on_fixed(self, formulation_name: str) -> bool:
        """The hybrid's star certificates see the held dofs."""
        return formulation_name == "hybrid"

    def plan(self, region):
        """The region's rock bonds compiled for its force path (``region.force_path``, ``[solver]
        path``: :func:`.paths.choose_plan`): the box stencil or the CSR run-kernel plan (NumPy,
        ~5 s per 1e6 particles)."""
        from dlsm_plugin.bonds.dlsm.paths import choose_plan

        return choose_plan(region, getattr(region, "force_path", "auto"), lambda: self._csr_plan(region))

    def _csr_plan(self, region):
        from dlsm_plugin.bonds.dlsm.csr_plan import plan_region

        plan = plan_region(region)
        owned = plan.Ainv[: region.n_owned]
        if not np.all(np.isfinite(owned)):
            bad = int(np.flatnonzero(~np.isfinite(owned).all(axis=1))[0])
            raise ValueError(f"particle {bad} at {region.X[bad]} has too few bonds for a strain fit")
        return plan

    def reference_force(self, region, u) -> np.ndarray:
        return reference.internal_force(
            region.X, region.indptr, region.nbr, region.kn, region.ks, u, region.vol_stiffness, region.one_sided
        )

    def energy(self, region, u) -> float:
        return reference.energy(
            region.X, region.indptr, region.nbr, region.kn, region.ks, u, region.vol_stiffness, region.one_sided
        )

    def may_be_indefinite(self, formulation_name: str, materials) -> bool:
        """Only the paper's formulation with some nu > 0.25 can be indefinite."""
        return certificates.needs_check(formulation_name, materials)

    def certified_definite(self, region) -> bool:
        """Every star of a paper region passes the star certificate with the paper's springs."""
        return certificates.paper_stars_certified(region)

    def bulk_critical_step(self, material, d: float, formulation_name: str) -> float:
        """2 / omega_max of the complete lattice (its Fourier symbol; "paper" or "volumetric")."""
        from dlsm_plugin.bonds.dlsm.fourier import bulk_critical_step

        return bulk_critical_step(material, d, formulation_name)


#: The DLSM bond law (the registry's ``dlsm``)
LAW = DLSMLaw()

__all__ = ["LAW", "DLSMLaw"]
