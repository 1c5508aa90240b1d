"""The lattice formulation (``[lattice] shear``): bond and particle constants of a ParticleRegion.

Three formulations (docs/theory.md, "A formulation that cannot go unstable"); they coincide for
nu <= 0.25, where Eqs 1-2 give ks >= 0 and every term is a square:

* ``"paper"``: Eqs 1-2 everywhere (ks < 0 for nu > 0.25); indefinite where neighbourhoods are
  incomplete at high nu, so such models are refused (:mod:`dlsm_plugin.regions.stability`).
* ``"volumetric"``: for nu > 0.25 the bonds carry the Cauchy solid of the same G (kn = 15 G / alpha,
  ks = 0) and every particle the volumetric energy 1/2 lambda_v V_i (tr eps_i)^2, lambda_v = lambda - G.
* ``"hybrid"`` (default): the paper's form on *paper particles*, the volumetric form on the others.
  A particle is a paper particle when its star form is certified positive semi-definite on its free
  dofs (``certificates.star_certified``; a particle complete two bonds deep has the bulk star,
  certified once per material, up to nu of about 0.36). Each end of a bond carries half of it
  with its own formulation:

      kn_b = w (kn_i + kn_j) / 2                       (kn_i: kn_paper or kn_volumetric of particle i)
      shear: both ends paper -> the paper's bond term 1/2 ks l^2 |P eps_ij n|^2 (ks the bond's)
             one end paper   -> its one-sided share (ks w / 4) l^2 |P eps_i n|^2 ("one-sided" terms)
      volumetric particles: 1/2 lambda_v V_i (tr eps_i)^2

  so a uniform strain has exactly the energy of (E, nu) in every particle's share, the bulk is
  the paper's lattice (its dispersion), and the energy is a sum of certified star forms and
  squares (non-negative by construction).

Between two materials kn is two half-springs in series, ks the mean (as before).
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.bonds.dlsm.certificates import bulk_star_certified, star_certified
from dlsm_plugin.bonds.dlsm.springs import SHEAR_FORMULATIONS, lattice_constants
from dlsm_plugin.bonds.law import BondConstants
from dlsm_plugin.material import Material


def check_shear(shear: str) -> str:
    if shear not in SHEAR_FORMULATIONS:
        raise ValueError(f"lattice.shear = {shear!r}: allowed {', '.join(SHEAR_FORMULATIONS)}")
    return shear


def complete_neighbourhoods(lattice, keep: np.ndarray) -> np.ndarray:
    """(n,) bool: the particle has its 18 lattice bonds as rock bonds, at full weight, on exact
    lattice vectors (an irregular packing has none); ghosts take their master's value."""
    from dlsm_plugin.lattice.cubic import CUBIC_OFFSETS
    from dlsm_plugin.lattice.kernels import bond_counts

    ok = bond_counts(lattice, keep)[:, 0] == len(CUBIC_OFFSETS)
    if lattice.ghost_master.size:
        ok[lattice.n_owned :] = ok[lattice.ghost_master]
    return ok


def paper_particles(
    lattice,
    keep,
    material_of,
    materials: list[Material],
    shear: str,
    fixed: np.ndarray | None = None,
    alpha: float | None = None,
    max_stars: int = 200_000,
    needed: np.ndarray | None = None,
) -> np.ndarray:
    """(n,) bool: which particles carry the paper's form (see the module docstring).

    Hybrid: a particle is a paper particle when its star form (certificates.star_certified) is positive
    semi-definite on the free dofs (``fixed``: (3n,) held dofs, ghosts excluded) with every spring
    at the volumetric kn. Particles complete two bonds deep have the bulk star (certified once per
    material, ``certificates.bulk_star_certified``); the others are certified one by one (equal star
    forms once), up to ``max_stars`` of them (beyond that, e.g. a large irregular packing, they stay
    volumetric). ``needed`` (n,) bool: only those particles are certified, the others stay
    volumetric unless deep (a sub-lattice whose far rows are dropped: joints.shares).
    """
    n = lattice.n_particles
    low_nu = np.array([m.nu <= 0.25 for m in materials])[material_of]
    if shear == "paper":
        return np.ones(n, bool)
    if shear == "volumetric":
        return low_nu
    certified = np.array([bulk_star_certified(m)[0] for m in materials])[material_of]
    from dlsm_plugin.bonds.dlsm.setup_kernels import star_depth

    c1 = complete_neighbourhoods(lattice, keep)
    deep, mixed = star_depth(lattice.indptr, lattice.neighbours, np.asarray(keep, np.bool_), c1, material_of)
    if lattice.ghost_master.size:
        deep[lattice.n_owned :] = deep[lattice.ghost_master]
        mixed[lattice.n_owned :] = mixed[lattice.ghost_master]
    paper = low_nu | (certified & deep)
    cand = np.flatnonzero(certified & ~deep & ~mixed & ~low_nu)
    cand = cand[cand < lattice.n_owned]
    if needed is not None:
        cand = cand[np.asarray(needed, bool)[cand]]
    if 0 < cand.size <= max_stars:
        a = 15.0 / lattice.diameter if alpha is None else alpha
        kn_v = np.array([lattice_constants(m, a, "volumetric")[0] for m in materials])
        ks_p = np.array([lattice_constants(m, a, "paper")[1] for m in materials])
        held = np.zeros(3 * n, bool) if fixed is None else np.asarray(fixed, bool).copy()
        held[3 * lattice.n_owned :] = False  # ghosts: independent nodes (a weaker claim)
        ok = star_certified(lattice, keep, cand, kn_v[material_of], ks_p[material_of], held)
        paper[cand[ok]] = True
        if lattice.ghost_master.size:
            paper[lattice.n_owned :] = paper[lattice.ghost_master]
    return paper


def bond_constants(
    lattice,
    keep,
    material_of,
    materials: list[Material],
    alpha: float,
    shear: str,
    fixed: np.ndarray | None = None,
    needed: np.ndarray | None = None,
) -> BondConstants:
    """kn, ks per rock entry, the volumetric stiffness per particle and the one-sided terms
    (``needed``: the particles whose stars are certified, :func:`paper_particles`)."""
    check_shear(shear)
    m = len(materials)
    kn_p, ks_p, kn_v, lv = (np.zeros(m) for _ in range(4))
    for k, mat in enumerate(materials):
        kn_p[k], ks_p[k], _ = lattice_constants(mat, alpha, "paper")
        kn_v[k], _, lv[k] = lattice_constants(mat, alpha, "volumetric")
    from dlsm_plugin.bonds.dlsm.setup_kernels import entry_constants

    paper = paper_particles(lattice, keep, material_of, materials, shear, fixed, alpha, needed=needed)
    kn_i = np.where(paper, kn_p[material_of], kn_v[material_of])  # per particle
    ks_i = np.where(paper, ks_p[material_of], 0.0)
    w_all = np.ascontiguousarray(lattice.bond_weight, np.float64)
    keep = np.asarray(keep, np.bool_)
    ip = np.asarray(lattice.indptr, np.int64)
    if not keep.all():  # the rock entries' row pointers
        from dlsm_plugin.lattice.kernels import row_counts

        ip = np.zeros_like(ip)
        np.cumsum(row_counts(lattice.indptr, keep), out=ip[1:])
    kn, ks, one_flag = entry_constants(
        lattice.indptr, ip, lattice.neighbours, keep, w_all, material_of, kn_i, ks_i, paper
    )
    one = np.flatnonzero(one_flag)  # CSR entries (in order) with a one-sided share
    one_i = np.searchsorted(lattice.indptr, one, side="right") - 1
    dx = lattice.positions[lattice.neighbours[one]] - lattice.positions[one_i]
    vol = np.where(paper, 0.0, lv[material_of]) * (lattice.volume * volumetric_fraction(lattice, keep))
    return BondConstants(
        kn=kn,
        ks=ks,
        vol=vol,
        paper=paper,
        one_i=one_i.astype(np.int64),
        one_kappa=(w_all[one] * ks_i[one_i]).astype(np.float64),
        one_dx=dx,
    )


def volumetric_fraction(lattice, keep) -> np.ndarray:
    """(n,) share of each particle's volume that keeps its volumetric energy: 1 - lambda_max(A_all^-1 A_cut).

    A joint's cut bonds stand for the rock layer they span (the series form, joints.py: 1/kn_j +
    l*/M), volumetric part included; the particles beside the joint must not count that layer's
    volumetric energy again. A_all = sum dx (x) dx over all lattice bonds, A_cut over the cut ones;
    a particle whose bonds on one side of a joint between lattice planes are all cut loses half
    its volume (its half cell lies in the replaced layer), one between two such joints all of it.
    """
    n = lattice.n_particles
    frac = np.ones(n)
    cut = ~np.asarray(keep, bool)
    if not cut.any():
        return frac
    from dlsm_plugin.lattice.cubic import fit_matrices

    indptr = np.asarray(lattice.indptr, np.int64)
    e_cut = np.flatnonzero(cut)
    rows_cut = np.searchsorted(indptr, e_cut, side="right") - 1
    has = np.unique(rows_cut)
    # the entries of the rows in ``has`` (in CSR order), row by row: A_all of those particles only
    counts = indptr[has + 1] - indptr[has]
    start = np.repeat(indptr[has] - np.cumsum(counts) + counts, counts)
    e_has = start + np.arange(start.size)
    rows_has = np.repeat(has, counts)
    Aa = fit_matrices(
        lattice.positions, rows_has, lattice.neighbours[e_has], has.size, np.repeat(np.arange(has.size), counts)
    )
    Ac = fit_matrices(lattice.positions, rows_cut, lattice.neighbours[e_cut], has.size, np.searchsorted(has, rows_cut))
    ok = np.abs(np.linalg.det(Aa)) > 0
    lam = np.zeros(has.size)
    if ok.any():
        lam[ok] = np.linalg.eigvals(np.linalg.solve(Aa[ok], Ac[ok])).real.max(axis=1)
    frac[has] = np.clip(1.0 - lam, 0.0, 1.0)
    if lattice.ghost_master.size:
        frac[lattice.n_owned :] = frac[lattice.ghost_master]
    return frac


def one_sided_matrices(one_i, one_kappa, one_dx, chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """(particles (k,), C (k, 36)): S_i += C_i eps_i (Voigt xx,yy,zz,yz,xz,xy, tensor components)
    of the one-sided terms (kappa / 4) |P eps_i dx|^2, whose dU/d eps_i = (kappa / 2) sym((P eps_i dx) (x) dx);
    made ``chunk`` terms at a time (~2 kB of work each), summed per particle in the terms' order."""
    from dlsm_plugin.bonds.dlsm.reference import VOIGT, to_voigt

    if one_i.size == 0:
        return np.zeros(0, np.int64), np.zeros((0, 36))
    parts, inv = np.unique(one_i, return_inverse=True)
    inv = inv.reshape(-1)
    out = np.zeros((parts.size, 6, 6))
    for c0 in range(0, one_i.size, chunk):
        dx, kappa = one_dx[c0 : c0 + chunk], one_kappa[c0 : c0 + chunk]
        l2 = np.einsum("ij,ij->i", dx, dx)
        n = dx / np.sqrt(l2)[:, None]
        P = np.eye(3)[None] - n[:, :, None] * n[:, None, :]
        C = np.zeros((dx.shape[0], 6, 6))
        for k, (p, q) in enumerate(VOIGT):
            Ek = np.zeros((3, 3))
            Ek[p, q] = Ek[q, p] = 1.0
            t = np.einsum("mab,bc,mc->ma", P, Ek, dx)  # P E_k dx
            M = t[:, :, None] * dx[:, None, :]
            C[:, :, k] = to_voigt(0.25 * kappa[:, None, None] * (M + np.swapaxes(M, 1, 2)))
        np.add.at(out, inv[c0 : c0 + chunk], C)  # sum per particle
    return parts.astype(np.int64), out.reshape(parts.size, 36)


__all__ = [
    "bond_constants",
    "check_shear",
    "complete_neighbourhoods",
    "one_sided_matrices",
    "paper_particles",
    "volumetric_fraction",
]
