"""Numba kernel of the joint pair bonds (virtual joint plane, paper Eqs 5-6).

Numba options from :mod:`dlsm_plugin.bonds.jit`; imported only when a region with joints steps.
"""

from __future__ import annotations

from numba import njit

from dlsm_plugin.bonds.jit import CHUNK as _CHUNK


@njit(**_CHUNK)
def pair_forces(u, pair_i, pair_j, normal, kn, ks, f):
    """Joint bonds (virtual joint plane, Eqs 5-6): f_i += kn (du.n) n + ks (du - (du.n) n).

    One entry per particle that owns joint bonds: rows ``pair_i`` (sorted, unique per row
    block via CSR is not needed: each row index appears in one contiguous block), so the
    loop over entries is serial-safe per row. ``normal`` (m, 3) is the joint normal.
    """
    m = pair_i.shape[0]
    for e in range(m):
        i = pair_i[e]
        j = pair_j[e]
        d0 = u[j, 0] - u[i, 0]
        d1 = u[j, 1] - u[i, 1]
        d2 = u[j, 2] - u[i, 2]
        n0 = normal[e, 0]
        n1 = normal[e, 1]
        n2 = normal[e, 2]
        dn = d0 * n0 + d1 * n1 + d2 * n2
        a = kn[e] * dn
        b = ks[e]
        f[i, 0] += a * n0 + b * (d0 - dn * n0)
        f[i, 1] += a * n1 + b * (d1 - dn * n1)
        f[i, 2] += a * n2 + b * (d2 - dn * n2)


__all__ = ["pair_forces"]
