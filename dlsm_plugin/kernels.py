"""Numba kernels of the DLSM step. Plain arrays and scalars in, no defaults, no checks.

Conventions: u, X are (n, 3) float64; CSR rows ``indptr`` (int64), ``nbr`` (int32); per-entry
stiffness ``kn``, ``ks`` (float32, the same value in both rows of a bond); du = u_j - u_i,
dx = X_j - X_i, l = |dx|, n = dx / l. Strains are stored as (n, 6) in the order
xx, yy, zz, yz, xz, xy. Joint bonds live in a separate pair list (see ``pair_forces``).

The multi-body shear spring is written as a potential (docs/theory.md, "Multi-body shear"):

    eps_i = sym( sum_j (u_j - u_i) (x) dx_ij  A_i^-1 ),   A_i = sum_j dx_ij (x) dx_ij
    U = sum_bonds 1/2 kn (du.n)^2 + 1/2 ks l^2 |P (eps_ij n)|^2,  eps_ij = (eps_i + eps_j)/2

(P = I - n n), and the forces are exactly -dU/du, so K is symmetric and central differences
conserve energy. For a uniform strain the shear displacement l P eps n is the paper's
local-strain shear spring and Eqs 1-2 give the exact E and nu for every nu.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_OPTS = dict(parallel=True, fastmath=True, cache=True, nogil=True)


@njit(**_OPTS)
def strain_and_normal_forces(u, X, indptr, nbr, kn, Ainv, eps, f):
    """Pass A: local strain eps_i (least squares) and normal bond forces f_i (overwritten)."""
    n = u.shape[0]
    for i in prange(n):
        ui0 = u[i, 0]
        ui1 = u[i, 1]
        ui2 = u[i, 2]
        xi0 = X[i, 0]
        xi1 = X[i, 1]
        xi2 = X[i, 2]
        g00 = g01 = g02 = g10 = g11 = g12 = g20 = g21 = g22 = 0.0
        f0 = f1 = f2 = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            j = nbr[e]
            d0 = u[j, 0] - ui0
            d1 = u[j, 1] - ui1
            d2 = u[j, 2] - ui2
            x0 = X[j, 0] - xi0
            x1 = X[j, 1] - xi1
            x2 = X[j, 2] - xi2
            g00 += d0 * x0
            g01 += d0 * x1
            g02 += d0 * x2
            g10 += d1 * x0
            g11 += d1 * x1
            g12 += d1 * x2
            g20 += d2 * x0
            g21 += d2 * x1
            g22 += d2 * x2
            # kn (du.n) n = kn (du.dx) dx / l^2
            c = kn[e] * (d0 * x0 + d1 * x1 + d2 * x2) / (x0 * x0 + x1 * x1 + x2 * x2)
            f0 += c * x0
            f1 += c * x1
            f2 += c * x2
        a00 = Ainv[i, 0]
        a11 = Ainv[i, 1]
        a22 = Ainv[i, 2]
        a12 = Ainv[i, 3]
        a02 = Ainv[i, 4]
        a01 = Ainv[i, 5]
        h00 = g00 * a00 + g01 * a01 + g02 * a02
        h01 = g00 * a01 + g01 * a11 + g02 * a12
        h02 = g00 * a02 + g01 * a12 + g02 * a22
        h10 = g10 * a00 + g11 * a01 + g12 * a02
        h11 = g10 * a01 + g11 * a11 + g12 * a12
        h12 = g10 * a02 + g11 * a12 + g12 * a22
        h20 = g20 * a00 + g21 * a01 + g22 * a02
        h21 = g20 * a01 + g21 * a11 + g22 * a12
        h22 = g20 * a02 + g21 * a12 + g22 * a22
        eps[i, 0] = h00
        eps[i, 1] = h11
        eps[i, 2] = h22
        eps[i, 3] = 0.5 * (h12 + h21)
        eps[i, 4] = 0.5 * (h02 + h20)
        eps[i, 5] = 0.5 * (h01 + h10)
        f[i, 0] = f0
        f[i, 1] = f1
        f[i, 2] = f2


@njit(**_OPTS)
def shear_stress_pass(eps, X, indptr, nbr, ks, Ainv, Q):
    """Pass B: Q_i = S_i A_i^-1 with S_i = sum_j (ks l^2 / 2) sym(w (x) n), w = P eps_ij n."""
    n = eps.shape[0]
    for i in prange(n):
        e0 = eps[i, 0]
        e1 = eps[i, 1]
        e2 = eps[i, 2]
        e3 = eps[i, 3]
        e4 = eps[i, 4]
        e5 = eps[i, 5]
        xi0 = X[i, 0]
        xi1 = X[i, 1]
        xi2 = X[i, 2]
        s00 = s11 = s22 = s12 = s02 = s01 = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            j = nbr[e]
            b0 = 0.5 * (e0 + eps[j, 0])
            b1 = 0.5 * (e1 + eps[j, 1])
            b2 = 0.5 * (e2 + eps[j, 2])
            b3 = 0.5 * (e3 + eps[j, 3])
            b4 = 0.5 * (e4 + eps[j, 4])
            b5 = 0.5 * (e5 + eps[j, 5])
            # with dx unnormalised: t = eps dx, w l^2 = l^2 t - (dx.t) dx  (so w l = P eps dx)
            x0 = X[j, 0] - xi0
            x1 = X[j, 1] - xi1
            x2 = X[j, 2] - xi2
            t0 = b0 * x0 + b5 * x1 + b4 * x2
            t1 = b5 * x0 + b1 * x1 + b3 * x2
            t2 = b4 * x0 + b3 * x1 + b2 * x2
            l2 = x0 * x0 + x1 * x1 + x2 * x2
            c = (t0 * x0 + t1 * x1 + t2 * x2) / l2
            w0 = t0 - c * x0
            w1 = t1 - c * x1
            w2 = t2 - c * x2
            # (ks l^2/2) sym(w (x) n) with w = (P eps dx)/l, n = dx/l  ->  (ks/2) sym(wl (x) dx)
            h = 0.5 * ks[e]
            s00 += h * w0 * x0
            s11 += h * w1 * x1
            s22 += h * w2 * x2
            s12 += h * 0.5 * (w1 * x2 + w2 * x1)
            s02 += h * 0.5 * (w0 * x2 + w2 * x0)
            s01 += h * 0.5 * (w0 * x1 + w1 * x0)
        a00 = Ainv[i, 0]
        a11 = Ainv[i, 1]
        a22 = Ainv[i, 2]
        a12 = Ainv[i, 3]
        a02 = Ainv[i, 4]
        a01 = Ainv[i, 5]
        Q[i, 0] = s00 * a00 + s01 * a01 + s02 * a02
        Q[i, 1] = s00 * a01 + s01 * a11 + s02 * a12
        Q[i, 2] = s00 * a02 + s01 * a12 + s02 * a22
        Q[i, 3] = s01 * a00 + s11 * a01 + s12 * a02
        Q[i, 4] = s01 * a01 + s11 * a11 + s12 * a12
        Q[i, 5] = s01 * a02 + s11 * a12 + s12 * a22
        Q[i, 6] = s02 * a00 + s12 * a01 + s22 * a02
        Q[i, 7] = s02 * a01 + s12 * a11 + s22 * a12
        Q[i, 8] = s02 * a02 + s12 * a12 + s22 * a22


@njit(**_OPTS)
def add_shear_forces(Q, X, indptr, nbr, f):
    """Pass C: f_i += sum_j (Q_i + Q_j) dx_ij, the exact -dU_shear/du_i."""
    n = Q.shape[0]
    for i in prange(n):
        xi0 = X[i, 0]
        xi1 = X[i, 1]
        xi2 = X[i, 2]
        q0 = Q[i, 0]
        q1 = Q[i, 1]
        q2 = Q[i, 2]
        q3 = Q[i, 3]
        q4 = Q[i, 4]
        q5 = Q[i, 5]
        q6 = Q[i, 6]
        q7 = Q[i, 7]
        q8 = Q[i, 8]
        f0 = f1 = f2 = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            j = nbr[e]
            x0 = X[j, 0] - xi0
            x1 = X[j, 1] - xi1
            x2 = X[j, 2] - xi2
            f0 += (q0 + Q[j, 0]) * x0 + (q1 + Q[j, 1]) * x1 + (q2 + Q[j, 2]) * x2
            f1 += (q3 + Q[j, 3]) * x0 + (q4 + Q[j, 4]) * x1 + (q5 + Q[j, 5]) * x2
            f2 += (q6 + Q[j, 6]) * x0 + (q7 + Q[j, 7]) * x1 + (q8 + Q[j, 8]) * x2
        f[i, 0] += f0
        f[i, 1] += f1
        f[i, 2] += f2


@njit(**_OPTS)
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


@njit(**_OPTS)
def inverse_fit_matrices(X, indptr, nbr, Ainv):
    """A_i = sum_j dx (x) dx over the strain-fit neighbours; store A_i^-1 as (xx,yy,zz,yz,xz,xy)."""
    n = X.shape[0]
    for i in prange(n):
        a00 = a11 = a22 = a12 = a02 = a01 = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            j = nbr[e]
            x0 = X[j, 0] - X[i, 0]
            x1 = X[j, 1] - X[i, 1]
            x2 = X[j, 2] - X[i, 2]
            a00 += x0 * x0
            a11 += x1 * x1
            a22 += x2 * x2
            a12 += x1 * x2
            a02 += x0 * x2
            a01 += x0 * x1
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        det = a00 * c00 + a01 * c01 + a02 * c02
        if det == 0.0:
            det = np.nan
        Ainv[i, 0] = c00 / det
        Ainv[i, 1] = (a00 * a22 - a02 * a02) / det
        Ainv[i, 2] = (a00 * a11 - a01 * a01) / det
        Ainv[i, 3] = (a01 * a02 - a00 * a12) / det
        Ainv[i, 4] = c02 / det
        Ainv[i, 5] = c01 / det


@njit(**_OPTS)
def central_difference_update(u, v, f, a, b, dt):
    """v = a v + b f; u += dt v (flat arrays; a, b fold mass, dashpot and fixed dofs)."""
    n = u.shape[0]
    for k in prange(n):
        vk = a[k] * v[k] + b[k] * f[k]
        v[k] = vk
        u[k] += dt * vk
