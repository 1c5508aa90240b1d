"""Elastic material and its lattice spring constants (paper Eqs 1-3 and 9).

Symbols (defined once here, used everywhere):
    rho   density [kg/m^3]
    E     Young's modulus [Pa]
    nu    Poisson's ratio [-]
    K, G  bulk and shear moduli [Pa]
    Cp    P-wave speed sqrt((K + 4G/3)/rho) [m/s]            (Eq 9)
    Cs    S-wave speed sqrt(G/rho) [m/s]                     (Eq 9)
    Z     P-wave impedance rho Cp [kg/(m^2 s)]
    alpha lattice geometry coefficient sum(l_i^2)/V [1/m]    (Eq 3)
    kn    bond normal stiffness 3E/(alpha(1-2nu)) [N/m]       (Eq 1)
    ks    bond shear stiffness 3(1-4nu)E/(alpha(1+nu)(1-2nu)) [N/m] (Eq 2; < 0 for nu > 0.25)
    lambda_v  volumetric modulus of the split formulation [Pa]: lambda - G for nu > 0.25, else 0

Lattice formulations (``[lattice] shear``, formulation.py and docs/theory.md "A formulation that
cannot go unstable"): :meth:`Material.lattice_constants` gives the two building blocks, the
paper's Eqs 1-2 and, for nu > 0.25, the volumetric split (the bonds carry the Cauchy solid of the
same G, nu' = 0.25: kn = 15 G / alpha, ks = 0; the rest of lambda, lambda - G > 0, is a per-particle
energy 1/2 lambda_v V_i (tr eps_i)^2). The default hybrid uses the paper's where a star
certificate proves it safe and the split elsewhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dlsm_plugin.errors import require_range

#: Lattice formulations (``[lattice] shear``, see ``formulation.py``): the default hybrid and the
#: volumetric split (positive semi-definite by construction), and the paper's Eqs 1-2 for every nu
#: (indefinite models refused; see ``stability.py``).
SHEAR_FORMULATIONS = ("hybrid", "volumetric", "paper")


@dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic rock. Validated on construction."""

    density: float
    youngs_modulus: float
    poisson_ratio: float
    name: str = "rock"

    def __post_init__(self):
        p = f"material{'.' + self.name if self.name != 'rock' else ''}"
        object.__setattr__(self, "density", require_range(f"{p}.density", self.density, 0.0, None))
        object.__setattr__(self, "youngs_modulus",
                           require_range(f"{p}.youngs_modulus", self.youngs_modulus, 0.0, None))
        object.__setattr__(self, "poisson_ratio",
                           require_range(f"{p}.poisson_ratio", self.poisson_ratio, -1.0, 0.5))

    # Short aliases with the paper's symbols.
    @property
    def rho(self) -> float:
        return self.density

    @property
    def E(self) -> float:
        return self.youngs_modulus

    @property
    def nu(self) -> float:
        return self.poisson_ratio

    @property
    def G(self) -> float:
        """Shear modulus E / (2(1+nu))."""
        return self.E / (2.0 * (1.0 + self.nu))

    @property
    def K(self) -> float:
        """Bulk modulus E / (3(1-2nu))."""
        return self.E / (3.0 * (1.0 - 2.0 * self.nu))

    @property
    def lame_lambda(self) -> float:
        return self.E * self.nu / ((1.0 + self.nu) * (1.0 - 2.0 * self.nu))

    @property
    def p_modulus(self) -> float:
        """Constrained (uniaxial-strain) modulus K + 4G/3."""
        return self.K + 4.0 * self.G / 3.0

    @property
    def Cp(self) -> float:
        """P-wave speed, Eq 9."""
        return math.sqrt(self.p_modulus / self.rho)

    @property
    def Cs(self) -> float:
        """S-wave speed, Eq 9."""
        return math.sqrt(self.G / self.rho)

    @property
    def Z(self) -> float:
        """P-wave impedance rho Cp."""
        return self.rho * self.Cp

    @property
    def Zs(self) -> float:
        """S-wave impedance rho Cs."""
        return self.rho * self.Cs

    def spring_constants(self, alpha: float) -> tuple[float, float]:
        """Bond stiffnesses (kn, ks) in N/m for a lattice with coefficient alpha (Eqs 1-2)."""
        E, nu = self.E, self.nu
        kn = 3.0 * E / (alpha * (1.0 - 2.0 * nu))
        ks = 3.0 * (1.0 - 4.0 * nu) * E / (alpha * (1.0 + nu) * (1.0 - 2.0 * nu))
        return kn, ks

    def lattice_constants(self, alpha: float, shear: str = "volumetric") -> tuple[float, float, float]:
        """(kn [N/m], ks [N/m], lambda_v [Pa]) of the lattice formulation ``shear``.

        ``"paper"``, or nu <= 0.25: Eqs 1-2 and lambda_v = 0. ``"volumetric"`` with nu > 0.25:
        Eqs 1-2 of (E' = 2.5 G, nu' = 0.25), i.e. kn = 15 G / alpha and ks = 0, plus the volumetric
        modulus lambda_v = lambda - G, so a uniform strain still has the energy of (E, nu).
        """
        if shear not in ("paper", "volumetric"):
            raise ValueError(f"lattice_constants: shear = {shear!r} (per-particle choices: formulation.py)")
        if shear == "paper" or self.nu <= 0.25:
            kn, ks = self.spring_constants(alpha)
            return kn, ks, 0.0
        return 15.0 * self.G / alpha, 0.0, self.lame_lambda - self.G


#: The seed paper's rock (Zhu et al. 2011, section 4.1).
PAPER_ROCK = Material(density=2120.0, youngs_modulus=27.878e9, poisson_ratio=0.2987)
