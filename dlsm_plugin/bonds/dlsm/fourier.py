"""The Fourier symbol of the complete 6+12 DLSM lattice: its dispersion and the critical step of
the bulk (the law's stable-step estimate). A finite model's edges and corners can ring above the
bulk, so this is not an upper bound on its lambda_max; the region's own step comes from the
rigorous bound of :mod:`dlsm_plugin.regions.critical_step`, which equals the bulk value for the
paper's springs on complete stars (docs/theory.md)."""

from __future__ import annotations

import numpy as np

from dlsm_plugin.bonds.dlsm.springs import lattice_constants


def bulk_symbol_eigenvalues(kn: float, ks: float, lam_v: float, d: float, k: np.ndarray) -> np.ndarray:
    """(m, 3) eigenvalues of the Fourier symbol D(k) of the complete 6+12 lattice [N/m] per particle
    (omega^2 = eig / m), for wave vectors ``k`` (m, 3) [1/m]: normal springs kn, the paper's shear
    ks on the bond-mean strain, the volumetric energy lam_v d^3 (tr eps)^2 / 2 (docs/theory.md)."""
    from dlsm_plugin.lattice.cubic import CUBIC_OFFSETS

    dx = CUBIC_OFFSETS * d
    A_inv = np.linalg.inv(dx.T @ dx)
    ph = np.asarray(k, float) @ dx.T  # (m, 18)
    gam = np.einsum("ab,mb->ma", A_inv, np.sin(ph) @ dx)  # eps = sym(a (x) i gam)
    l2 = np.einsum("ja,ja->j", dx, dx)
    n = dx / np.sqrt(l2)[:, None]
    D = np.einsum("mj,ja,jb->mab", kn * (1.0 - np.cos(ph)), n, n)
    if ks:
        P = np.eye(3)[None] - n[:, :, None] * n[:, None, :]  # (18, 3, 3)
        gn = gam @ n.T  # (m, 18)
        Pg = np.einsum("jab,mb->mja", P, gam)
        B = 0.5 * (gn[:, :, None, None] * P[None] + Pg[:, :, :, None] * n[None, :, None, :])
        D += np.einsum("mj,mjca,mjcb->mab", 0.5 * ks * l2 * np.cos(0.5 * ph) ** 2, B, B)
    D += lam_v * d**3 * gam[:, :, None] * gam[:, None, :]
    return np.linalg.eigvalsh(D)


def bulk_critical_step(material, d: float, shear: str, grid: int = 17) -> float:
    """dt_crit = 2 / omega_max of the complete lattice of ``material`` in formulation ``shear``
    ("paper" or "volumetric"), from its Fourier symbol over the Brillouin zone."""
    kn, ks, lv = lattice_constants(material, 15.0 / d, shear)
    g = np.linspace(0.0, np.pi / d, grid)
    k = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    w = bulk_symbol_eigenvalues(kn, ks, lv, d, k).max()
    return 2.0 / np.sqrt(w / (material.rho * d**3))


__all__ = ["bulk_critical_step", "bulk_symbol_eigenvalues"]
