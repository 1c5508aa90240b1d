"""The classic lattice spring model: central (normal) springs only (``[lattice] bond_law = "central"``).

    U = sum_bonds 1/2 kn (du.n)^2,    kn = 3 E / (alpha (1 - 2 nu))   (Eq 1; Eq 3 for alpha)

A lattice of central springs obeys the Cauchy relation lambda = G, i.e. nu = 1/4 (on the 6+12 cubic
lattice with equal kn in both bond families: Eq 2 gives ks = 0 exactly there), so every material
must have nu = 0.25; other values are refused naming ``material.poisson_ratio``. The force is
evaluated by the DLSM's CSR run kernels with ks = 0 and no volumetric energy (their strain pass also
gives the strain of the outputs); :mod:`.reference` is this law's own NumPy force and energy.
Between two materials kn is two half-springs in series (as in the DLSM).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dlsm_plugin.bonds.central import reference
from dlsm_plugin.bonds.law import BondConstants
from dlsm_plugin.errors import SceneError

#: the one Poisson's ratio a central-force cubic lattice has
CAUCHY_NU = 0.25


@dataclass(frozen=True)
class CentralLaw:
    """Normal springs only (the classic LSM); no ``[lattice] shear`` formulations."""

    name: str = "central"
    formulations: tuple[str, ...] = ()
    default_formulation: str = ""
    formulation_help: str = ""

    def check_materials(self, materials, key: str = "material") -> None:
        for m in materials:
            if abs(m.nu - CAUCHY_NU) > 1e-12:
                raise SceneError(
                    f"{key}.poisson_ratio",
                    m.nu,
                    "the bond law 'central' (normal springs only) "
                    "models nu = 0.25 only (the Cauchy relation of a central-force lattice); use "
                    "lattice.bond_law = 'dlsm' for any other nu",
                )

    def constants(self, lattice, keep, material_of, materials, alpha, formulation_name="", fixed=None, needed=None):
        """kn per rock entry (Eq 1, boundary weight w; series between materials), ks = 0, no volumetric
        energy (local: every particle's are right, ``needed`` or not)."""
        self.check_materials(materials)
        kn_m = np.array([3.0 * m.E / (alpha * (1.0 - 2.0 * m.nu)) for m in materials])
        rows = lattice.rows()[keep]
        nb = lattice.neighbours[keep]
        w = lattice.bond_weight[keep]
        a, b = kn_m[material_of[rows]], kn_m[material_of[nb]]
        kn_b = np.where(material_of[rows] == material_of[nb], 0.5 * (a + b), 2.0 * a * b / (a + b))
        n = lattice.n_particles
        return BondConstants(
            kn=(w * kn_b).astype(np.float32),
            ks=np.zeros(rows.size, np.float32),
            vol=np.zeros(n),
            paper=np.zeros(n, bool),
            one_i=np.zeros(0, np.int64),
            one_kappa=np.zeros(0),
            one_dx=np.zeros((0, 3)),
        )

    def depends_on_fixed(self, formulation_name: str) -> bool:
        return False

    def plan(self, region):
        """The DLSM's CSR plan of the springs (ks = 0: its pass B is the streaming volumetric one, here 0)."""
        from dlsm_plugin.bonds.dlsm import LAW as DLSM

        return DLSM.plan(region)

    def reference_force(self, region, u) -> np.ndarray:
        return reference.internal_force(region.X, region.indptr, region.nbr, region.kn, u)

    def energy(self, region, u) -> float:
        return reference.energy(region.X, region.indptr, region.nbr, region.kn, u)

    def may_be_indefinite(self, formulation_name: str, materials) -> bool:
        """Springs with kn > 0: K is a sum of squares."""
        return False

    def certified_definite(self, region) -> bool:
        return True


#: The central-spring bond law (the registry's ``central``)
LAW = CentralLaw()

__all__ = ["CAUCHY_NU", "LAW", "CentralLaw"]
