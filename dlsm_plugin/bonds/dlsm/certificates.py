"""Star certificates of the DLSM law (docs/theory.md, "Why the bulk is safe"): is a particle's
star form positive semi-definite?

The paper's energy is a sum over particles of star forms Phi (normal springs shared among the
stars that contain them, plus the centre's one-sided shear energy) and of non-negative squares;
a star whose form is PSD on its free dofs may carry the paper's (possibly negative) shear springs.
The hybrid formulation (formulation.py) makes such particles paper particles; a ``shear = "paper"``
model whose stars all pass needs no spectrum (:func:`paper_stars_certified`).
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.bonds.dlsm.springs import lattice_constants


def needs_check(shear: str, materials) -> bool:
    """Only the paper's formulation with some nu > 0.25 can be indefinite."""
    return shear == "paper" and any(m.nu > 0.25 for m in materials)


def _bulk_star():
    """The 6+12 star of the simple cubic lattice (d = 1): nodes (19, 3) (centre first), its
    bonds (a, b) and how many stars of the infinite lattice contain each bond."""
    from dlsm_plugin.lattice.cubic import CUBIC_OFFSETS

    nodes = np.vstack([np.zeros((1, 3), np.int64), CUBIC_OFFSETS])
    star = {tuple(p) for p in nodes}
    bonds, counts = [], []
    for a in range(19):
        for b in range(a + 1, 19):
            v = nodes[b] - nodes[a]
            if 0 < np.abs(v).sum() <= 2 and np.abs(v).max() <= 1:
                bonds.append((a, b))
                # stars centred at c contain both ends iff a - c and b - c are in the star
                c = nodes[a][None, :] - nodes
                counts.append(sum(tuple(x + v) in star for x in nodes[a] - c))
    return nodes.astype(float), np.array(bonds), np.array(counts, float)


def bulk_star_form(kn_springs: float, ks: float) -> np.ndarray:
    """(57, 57) star form Phi of a particle with a complete neighbourhood (d = 1):

        Phi = sum_{bonds b of the star} (1 / c_b) 1/2 kn (du_b . n_b)^2 + (ks / 4) sum_j l_j^2 |P eps_0 n_j|^2

    (c_b: stars containing b; eps_0 the centre's least-squares strain). The paper's energy is
    sum_stars Phi + sum_bonds (-ks / 8) l^2 |P (eps_i - eps_j) n|^2 exactly on the infinite lattice.
    """
    nodes, bonds, counts = _bulk_star()
    H = np.zeros((57, 57))
    for (a, b), c in zip(bonds, counts):
        v = nodes[b] - nodes[a]
        g = np.zeros(57)
        g[3 * b : 3 * b + 3] = v / np.linalg.norm(v)
        g[3 * a : 3 * a + 3] -= v / np.linalg.norm(v)
        H += (kn_springs / c) * np.outer(g, g)
    dx = nodes[1:]
    Ainv = np.linalg.inv(dx.T @ dx)
    # eps_0 as a linear map of the 57 star dofs: G_ab = sum_j (u_j - u_0)_a (dx_j A^-1)_b
    L = np.zeros((3, 3, 57))
    for j, x in enumerate(dx, start=1):
        y = x @ Ainv
        for a in range(3):
            L[a, :, 3 * j + a] += y
            L[a, :, a] -= y
    E = 0.5 * (L + L.transpose(1, 0, 2))
    for x in dx:
        l2 = x @ x
        n = x / np.sqrt(l2)
        P = np.eye(3) - np.outer(n, n)
        M = np.einsum("ab,bcx,c->ax", P, E, n)
        H += (ks / 2.0) * l2 * (M.T @ M)  # (ks/4) l^2 |M u|^2 = 1/2 u^T (ks/2 l^2 M^T M) u
    return H


_CERT: dict = {}


def bulk_star_certified(material) -> tuple[bool, float]:
    """Whether the paper's shear is provably safe in the bulk of ``material``: the star form with
    every spring at the volumetric formulation's kn (the smallest a bond of the hybrid has) and
    the paper's ks is positive semi-definite. Returns (certified, smallest/largest eigenvalue)."""
    key = round(float(material.nu), 12)
    if key not in _CERT:
        alpha = 15.0  # d = 1: the form scales with E d
        _, ks, _ = lattice_constants(material, alpha, "paper")
        kn_v, _, _ = lattice_constants(material, alpha, "volumetric")
        w = np.linalg.eigvalsh(bulk_star_form(kn_v, ks))
        ratio = float(w[0] / w[-1])
        _CERT[key] = (ratio > -1e-10, ratio)
    return _CERT[key]


def star_certified(lattice, keep, centres, kn_v, ks, held) -> np.ndarray:
    """(k,) bool: is the star form Phi of each particle in ``centres`` positive semi-definite?

    Stars on the exact lattice (no jitter) whose nodes, bonds, weights, held dofs and constants
    agree have the same form: they are grouped by that signature first and one of each group is
    solved (:func:`_star_forms_certified`, which describes the form).
    """
    from dlsm_plugin.bonds.dlsm.setup_kernels import star_signatures
    from dlsm_plugin.lattice.kernels import bond_counts

    centres = np.asarray(centres, np.int64)
    keep = np.asarray(keep, bool)
    out = np.zeros(centres.size, bool)
    if not centres.size:
        return out
    rock = _rock_bonds(lattice, keep)
    ip, nb, w, codes = rock
    exact = bond_counts(lattice, keep, centres)[:, 1] == 0
    rng = np.random.default_rng(20261216)
    mult = rng.integers(1, 2**63, size=(2, 19 * 18 + 57 + 2), dtype=np.uint64) | np.uint64(1)
    sig_h = star_signatures(
        centres,
        ip,
        nb,
        codes,
        w,
        np.ascontiguousarray(held, np.bool_),
        np.ascontiguousarray(kn_v, np.float64),
        np.ascontiguousarray(ks, np.float64),
        mult,
    )
    ex = np.flatnonzero(exact)
    if ex.size:
        key = sig_h[ex, 0]
        _, first, inv = np.unique(key, return_index=True, return_inverse=True)
        inv = inv.reshape(-1)
        if not np.array_equal(sig_h[ex, 1], sig_h[ex[first], 1][inv]):  # pragma: no cover
            raise RuntimeError("star signature hash collision")
        res = _star_forms_certified(lattice, rock, centres[ex[first]], kn_v, ks, held)
        out[ex] = res[inv]
    rest = np.flatnonzero(~exact)
    if rest.size:
        out[rest] = _star_forms_certified(lattice, rock, centres[rest], kn_v, ks, held)
    return out


def _rock_bonds(lattice, keep: np.ndarray):
    """(ip, nb, w, codes): the rock bonds (``keep``) as a CSR of their own: row pointers, int64
    neighbours, float64 weights, int8 lattice offset codes (``lattice.kernels.offset_codes``).
    Where every bond is rock these are the lattice's own arrays (no copies)."""
    from dlsm_plugin.lattice.kernels import offset_codes, row_counts

    if keep.all():
        ip = np.asarray(lattice.indptr, np.int64)
        nb = np.ascontiguousarray(lattice.neighbours, np.int64)
        w = np.ascontiguousarray(lattice.bond_weight, np.float64)
    else:
        nb = np.ascontiguousarray(lattice.neighbours[keep], np.int64)
        w = np.ascontiguousarray(lattice.bond_weight[keep], np.float64)
        ip = np.zeros(lattice.n_particles + 1, np.int64)
        np.cumsum(row_counts(lattice.indptr, keep), out=ip[1:])
    codes = offset_codes(np.ascontiguousarray(lattice.grid_index, np.int64), ip, nb)
    return ip, nb, w, codes


def _star_forms_certified(lattice, rock, centres, kn_v, ks, held, chunk: int = 1024, part: int = 128) -> np.ndarray:
    """(k,) bool: is the star form Phi of each particle in ``centres`` positive semi-definite?

    Phi_s = sum_{rock bonds b among s and its rock neighbours} (1 / c_b) 1/2 kn_v w_b (du . n)^2
            + (ks_s / 4) sum_j w_sj l^2 |P eps_s n_j|^2
    on the star's free dofs (``held``: (3n,) dofs held at zero, dropped), with c_b the number of
    stars of the complete lattice that contain b (8 for an edge bond, 10 for a face bond: no more
    stars contain it here, so the shares sum to at most 1), ``kn_v`` (n,) the smallest spring the
    hybrid gives a bond (the volumetric kn) and ``ks`` (n,) the paper's ks of each particle's
    material. The lattice's real positions are used (rotations, jitter). Equal forms within a
    chunk of ``chunk`` centres are solved once (hash of the rounded form; the first of them: a
    borderline group's verdict depends on which, so ``chunk`` is part of the result); the forms
    are made ``part`` centres at a time (57 x 57 floats and their work arrays, ~100 kB per centre;
    any ``part`` gives the same verdicts). ``rock``: :func:`_rock_bonds`.
    """
    import hashlib

    from dlsm_plugin.bonds.dlsm.setup_kernels import row_entries

    n = lattice.n_particles
    ip, nb, w, codes = rock
    X = lattice.positions
    gi = lattice.grid_index
    # bonds are looked up by (owning row, lattice offset): a ghost image's bonds are its master's,
    # so a reduced periodic column certifies exactly like the full-width one
    master = np.arange(n, dtype=np.int64)
    if lattice.ghost_master.size:
        master[lattice.n_owned :] = lattice.ghost_master

    def code(off):
        return ((off + 1) * np.array([1, 3, 9])).sum(axis=-1)

    _, _, counts = _bulk_star()
    c_face, c_edge = counts.max(), counts.min()  # 10 (|o| = 1), 8 (|o| = sqrt 2)
    la, lb = np.triu_indices(19, 1)
    out = np.zeros(len(centres), bool)
    d = lattice.diameter
    verdict: dict[str, bool] = {}  # of the forms seen in this chunk (its first star's)
    for c0 in range(0, len(centres), part):
        if c0 % chunk == 0:
            verdict = {}
        cs = np.asarray(centres[c0 : min(c0 + part, (c0 // chunk + 1) * chunk)])
        m = cs.size
        deg = ip[cs + 1] - ip[cs]
        nodes = np.full((m, 19), -1, np.int64)
        nodes[:, 0] = cs
        for k in range(18):
            has = deg > k
            nodes[has, k + 1] = nb[ip[cs[has]] + k]
        ga, gb = nodes[:, la], nodes[:, lb]
        off = gi[np.maximum(gb, 0)] - gi[np.maximum(ga, 0)]
        near = (ga >= 0) & (gb >= 0) & (np.abs(off).max(axis=2) <= 1)
        found = row_entries(master[np.maximum(ga, 0)], code(np.clip(off, -1, 1)), ip, codes)
        exists = near & (found >= 0)
        wp = np.where(exists, w[np.maximum(found, 0)], 0.0)
        dv = X[np.maximum(gb, 0)] - X[np.maximum(ga, 0)]
        nv = dv / np.maximum(np.linalg.norm(dv, axis=2), 1e-300)[:, :, None]
        o2 = np.sum((gi[np.maximum(gb, 0)] - gi[np.maximum(ga, 0)]) ** 2, axis=2)
        coef = wp * kn_v[cs][:, None] / np.where(o2 == 1, c_face, c_edge)
        H = np.zeros((m, 57, 57))
        for p in range(la.size):
            if not exists[:, p].any():
                continue
            K = coef[:, p, None, None] * nv[:, p, :, None] * nv[:, p, None, :]
            a, b = 3 * la[p], 3 * lb[p]
            H[:, a : a + 3, a : a + 3] += K
            H[:, b : b + 3, b : b + 3] += K
            H[:, a : a + 3, b : b + 3] -= K
            H[:, b : b + 3, a : a + 3] -= K
        # the centre's least-squares strain as a map of the 57 dofs, and its one-sided shear energy
        valid = nodes[:, 1:] >= 0
        dx = np.where(valid[:, :, None], X[np.maximum(nodes[:, 1:], 0)] - X[cs][:, None, :], 0.0)
        A = np.einsum("mja,mjb->mab", dx, dx)
        Ainv = np.linalg.inv(A + np.where(np.abs(np.linalg.det(A)) > 0, 0.0, 1.0)[:, None, None] * np.eye(3))
        y = np.einsum("mja,mab->mjb", dx, Ainv)  # dx_j A^-1
        L = np.zeros((m, 3, 3, 57))
        for a in range(3):
            L[:, a, :, 3 + a :: 3] = np.swapaxes(y, 1, 2)
            L[:, a, :, a] = -y.sum(axis=1)
        Es = 0.5 * (L + np.swapaxes(L, 1, 2))
        l2 = np.einsum("mja,mja->mj", dx, dx)
        nj = dx / np.sqrt(np.where(l2 > 0, l2, 1.0))[:, :, None]
        P = np.eye(3)[None, None] - nj[:, :, :, None] * nj[:, :, None, :]
        Mj = np.einsum("mjab,mbcx,mjc->mjax", P, Es, nj)  # P eps n_j: (m, 18, 3, 57)
        wj = np.zeros((m, 18))
        for k in range(18):
            has = deg > k
            wj[has, k] = w[ip[cs[has]] + k]
        fac = 0.5 * ks[cs][:, None] * wj * l2 * valid
        H += np.einsum("mj,mjax,mjay->mxy", fac, Mj, Mj)
        # held dofs and padding: dropped (a large diagonal keeps them out of the spectrum's bottom)
        drop = np.zeros((m, 57), bool)
        nodes_ok = nodes >= 0
        for c in range(3):
            drop[:, c::3] = ~nodes_ok | held[3 * np.maximum(nodes, 0) + c]
        scale = np.abs(H).max(axis=(1, 2))
        H[drop[:, :, None] | drop[:, None, :]] = 0.0
        di = np.arange(57)
        H[:, di, di] += np.where(drop, scale[:, None], 0.0)
        Hq = np.round(H / scale[:, None, None], 11) + 0.0
        flat = np.ascontiguousarray(Hq.reshape(m, -1))
        h = np.array([hashlib.blake2b(r.tobytes(), digest_size=16).hexdigest() for r in flat])
        uh, first = np.unique(h, return_index=True)
        new = np.array([x not in verdict for x in uh], bool)
        first = first[new]
        wmin = np.linalg.eigvalsh(H[first])[:, 0] / scale[first]
        # PSD up to round-off (rigid modes are exact zeros); a star without a 3D fit is not certified
        ok = (wmin > -1e-10) & (np.abs(np.linalg.det(A[first])) > 1e-12 * d**6)
        verdict.update(zip(uh[new].tolist(), ok.tolist()))
        out[c0 : c0 + m] = [verdict[x] for x in h.tolist()]
    return out


def paper_stars_certified(region) -> bool:
    """Whether every star of a ``shear = "paper"`` particle region passes the star certificate
    with the paper's own springs (then U >= 0 by the decomposition of docs/theory.md)."""
    lat = region.lattice
    if not hasattr(region, "_keep"):
        return False
    mats = region.materials
    kn_p = np.array([lattice_constants(m, region.alpha, "paper")[0] for m in mats])[region.material_of]
    ks_p = np.array([lattice_constants(m, region.alpha, "paper")[1] for m in mats])[region.material_of]
    if np.all(ks_p >= 0):
        return True
    held = np.asarray(region.fixed, bool).copy()
    held[3 * region.n_owned :] = False
    centres = np.flatnonzero(ks_p[: region.n_owned] < 0)
    if centres.size > 2_000_000:
        return False
    # the kernels give mixed-material bonds the series kn; a star's certificate uses its centre's
    return bool(np.all(star_certified(lat, region._keep, centres, kn_p, ks_p, held)))


__all__ = ["bulk_star_certified", "bulk_star_form", "needs_check", "paper_stars_certified", "star_certified"]
