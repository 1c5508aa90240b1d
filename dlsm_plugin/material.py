"""Elastic material (paper Eq 9); the bond constants a bond law makes of it live with the law
(the DLSM's Eqs 1-3: :mod:`dlsm_plugin.bonds.dlsm.springs`).

Symbols (defined once here, used everywhere):
    rho   density [kg/m^3]
    E     Young's modulus [Pa]
    nu    Poisson's ratio [-]
    K, G  bulk and shear moduli [Pa]
    M     constrained (P-wave) modulus K + 4G/3 [Pa]
    Cp    P-wave speed sqrt((K + 4G/3)/rho) [m/s]            (Eq 9)
    Cs    S-wave speed sqrt(G/rho) [m/s]                     (Eq 9)
    Z     P-wave impedance rho Cp [kg/(m^2 s)]
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dlsm_plugin.errors import require_range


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
        object.__setattr__(self, "youngs_modulus", require_range(f"{p}.youngs_modulus", self.youngs_modulus, 0.0, None))
        object.__setattr__(self, "poisson_ratio", require_range(f"{p}.poisson_ratio", self.poisson_ratio, -1.0, 0.5))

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


#: The seed paper's rock (Zhu et al. 2011, section 4.1).
PAPER_ROCK = Material(density=2120.0, youngs_modulus=27.878e9, poisson_ratio=0.2987)


__all__ = ["PAPER_ROCK", "Material"]
