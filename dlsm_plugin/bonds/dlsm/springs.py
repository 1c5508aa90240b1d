"""The DLSM bond constants of a material (paper Eqs 1-3) and of its volumetric split.

    alpha lattice geometry coefficient sum(l_i^2)/V [1/m]    (Eq 3; 15/d for the 6+12 cubic lattice)
    kn    bond normal stiffness 3E/(alpha(1-2nu)) [N/m]       (Eq 1)
    ks    bond shear stiffness 3(1-4nu)E/(alpha(1+nu)(1-2nu)) [N/m] (Eq 2; < 0 for nu > 0.25)
    lambda_v  volumetric modulus of the split formulation [Pa]: lambda - G for nu > 0.25, else 0

Lattice formulations (``[lattice] shear``, formulation.py and docs/theory.md "A formulation that
cannot go unstable"): :func:`lattice_constants` gives the two building blocks, the paper's Eqs 1-2
and, for nu > 0.25, the volumetric split (the bonds carry the Cauchy solid of the same G,
nu' = 0.25: kn = 15 G / alpha, ks = 0; the rest of lambda, lambda - G > 0, is a per-particle
energy 1/2 lambda_v V_i (tr eps_i)^2). The default hybrid uses the paper's where a star
certificate proves it safe and the split elsewhere.
"""

from __future__ import annotations

#: Lattice formulations (``[lattice] shear``, see ``formulation.py``): the default hybrid and the
#: volumetric split (positive semi-definite by construction), and the paper's Eqs 1-2 for every nu
#: (indefinite models refused; see ``certificates.py`` and ``regions/stability.py``).
SHEAR_FORMULATIONS = ("hybrid", "volumetric", "paper")
DEFAULT_SHEAR = "hybrid"


def spring_constants(material, alpha: float) -> tuple[float, float]:
    """Bond stiffnesses (kn, ks) in N/m of ``material`` on a lattice with coefficient alpha (Eqs 1-2)."""
    E, nu = material.E, material.nu
    kn = 3.0 * E / (alpha * (1.0 - 2.0 * nu))
    ks = 3.0 * (1.0 - 4.0 * nu) * E / (alpha * (1.0 + nu) * (1.0 - 2.0 * nu))
    return kn, ks


def lattice_constants(material, alpha: float, shear: str = "volumetric") -> tuple[float, float, float]:
    """(kn [N/m], ks [N/m], lambda_v [Pa]) of the lattice formulation ``shear``.

    ``"paper"``, or nu <= 0.25: Eqs 1-2 and lambda_v = 0. ``"volumetric"`` with nu > 0.25:
    Eqs 1-2 of (E' = 2.5 G, nu' = 0.25), i.e. kn = 15 G / alpha and ks = 0, plus the volumetric
    modulus lambda_v = lambda - G, so a uniform strain still has the energy of (E, nu).
    """
    if shear not in ("paper", "volumetric"):
        raise ValueError(f"lattice_constants: shear = {shear!r} (per-particle choices: formulation.py)")
    if shear == "paper" or material.nu <= 0.25:
        kn, ks = spring_constants(material, alpha)
        return kn, ks, 0.0
    return 15.0 * material.G / alpha, 0.0, material.lame_lambda - material.G


__all__ = ["DEFAULT_SHEAR", "SHEAR_FORMULATIONS", "lattice_constants", "spring_constants"]
