"""Numba kernels of the DLSM step. Plain arrays and scalars in, no defaults, no checks.

Conventions: u, X are (n, 3) float64; CSR rows ``indptr`` (int64), ``nbr`` (int32); per-entry
stiffness ``kn``, ``ks`` (float32, the same value in both rows of a bond); du = u_j - u_i,
dx = X_j - X_i, l = |dx|, n = dx / l. Strains are stored as (n, 6) in the order
xx, yy, zz, yz, xz, xy. Joint bonds live in a separate pair list (:mod:`dlsm_plugin.joints.kernels`).

The multi-body shear spring is written as a potential (docs/theory.md, "Multi-body shear"):

    eps_i = sym( sum_j (u_j - u_i) (x) dx_ij  A_i^-1 ),   A_i = sum_j dx_ij (x) dx_ij
    U = sum_bonds 1/2 kn (du.n)^2 + 1/2 ks l^2 |P (eps_ij n)|^2,  eps_ij = (eps_i + eps_j)/2

(P = I - n n), plus, in the volumetric formulation (nu > 0.25, docs/theory.md), the per-particle
energy 1/2 c_i (tr eps_i)^2 with c_i = lambda_v V_i (array ``cv``; ks = 0 there). The forces are
exactly -dU/du, so K is symmetric and central differences conserve energy. Both energies enter
the forces through Q_i = S_i A_i^-1, S_i = dU/d eps_i (the shear sum, plus c_i tr(eps_i) I). For a uniform strain the shear displacement l P eps n is the paper's
local-strain shear spring and Eqs 1-2 give the exact E and nu for every nu.

Two implementations of the same force live here:

* the *row kernels* ``strain_and_normal_forces`` / ``shear_stress_pass`` / ``add_shear_forces``:
  one scalar loop per CSR row (simple, any order; ~3-4 M particle-steps/s on 2 cores);
* the *run kernels* behind :mod:`dlsm_plugin.bonds.dlsm.csr_plan` (``plan_csr`` / ``plan_region``, then
  ``internal_force_csr``), the fast general path that runs use (~25-29 M particle-steps/s for
  10^6 particles on 2 quiet cores, see docs/performance.md). A plan compresses the CSR into

  - a **bond-type table** ``T`` (dx, kn/l^2, ks/2, ks/(2 l^2)): one row per distinct bond, so
    the kernels read no per-entry floats and divide nothing;
  - **pair slots**: the two opposite bonds (dx, -dx) of a particle with equal constants are one
    slot, because their strain and force terms only need u_+ - u_- and the shear term only
    2 eps_i + eps_+ + eps_- (half the flops); a lone bond is a slot whose partner is the
    particle itself. A row of the 6+12 lattice is 9 slots (interior and boundary alike);
  - **runs**: consecutive particles whose rows are the same list of (index offset, type)
    slots. In lattice order (rows along the longest axis, ``csr_plan.lattice_order``) a box's
    lattice row is one run, so the loop over a run's particles is SIMD along it with unit-stride
    loads, 9 slots unrolled (5 in passes A and C where the others reach the particle's own
    periodic images: a one-period column, whose images the plan folds into their masters);
  - rows that do not fit (more than 9 slots) go to per-row scalar kernels; an irregular packing
    (a type per entry) falls back to the row kernels altogether (``plan.mode == "rows"``).

  The internal state is structure-of-arrays (U (3, n), strain (6, n), Q (9, n)) in the plan's
  particle order; u and f stay (n, 3) in the caller's order, permuted on the way in and out.

Every step kernel is a serial loop over an item range [lo, hi) (``_name``); the function of the
same name without the underscore runs it over all items on :mod:`dlsm_plugin.workers`' threads.
Importing this module switches off LLVM's loop strength reduction for the process
(:mod:`dlsm_plugin.bonds.jit`, which also holds the kernels' Numba options).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dlsm_plugin import workers
from dlsm_plugin.bonds.jit import CHUNK as _CHUNK
from dlsm_plugin.bonds.jit import PIECE as _PT

#: pair slots per run (a 6+12 lattice row needs 9; rows with more go to the row fallback)
NSLOT = 9


# ---------------------------------------------------------------------------------------------
# Row kernels (the simple scalar path; any CSR, any order)
# ---------------------------------------------------------------------------------------------


@njit(**_CHUNK)
def _strain_and_normal_forces(u, X, indptr, nbr, kn, Ainv, eps, f, lo, hi):
    """Pass A: local strain eps_i (least squares) and normal bond forces f_i (overwritten)."""
    for i in range(lo, hi):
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


def strain_and_normal_forces(u, X, indptr, nbr, kn, Ainv, eps, f):
    """Pass A of the row kernels over all particles (threads: :mod:`workers`)."""
    workers.run_items(_strain_and_normal_forces, u.shape[0], u, X, indptr, nbr, kn, Ainv, eps, f)


@njit(**_CHUNK)
def _shear_stress_pass(eps, X, indptr, nbr, ks, cv, Ainv, Q, lo, hi):
    """Pass B: Q_i = S_i A_i^-1, S_i = sum_j (ks l^2 / 2) sym(w (x) n) + cv_i tr(eps_i) I, w = P eps_ij n."""
    for i in range(lo, hi):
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
        c = cv[i] * (e0 + e1 + e2)
        s00 += c
        s11 += c
        s22 += c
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


def shear_stress_pass(eps, X, indptr, nbr, ks, cv, Ainv, Q):
    """Pass B of the row kernels over all particles (``cv``: (n,) volumetric c_i, zeros if none)."""
    workers.run_items(_shear_stress_pass, eps.shape[0], eps, X, indptr, nbr, ks, cv, Ainv, Q)


@njit(**_CHUNK)
def _add_shear_forces(Q, X, indptr, nbr, f, lo, hi):
    """Pass C: f_i += sum_j (Q_i + Q_j) dx_ij, the exact -dU_shear/du_i."""
    for i in range(lo, hi):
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


def add_shear_forces(Q, X, indptr, nbr, f):
    """Pass C of the row kernels over all particles."""
    workers.run_items(_add_shear_forces, Q.shape[0], Q, X, indptr, nbr, f)


@njit(**_CHUNK)
def _inverse_fit_matrices(X, indptr, nbr, Ainv, lo, hi):
    """A_i = sum_j dx (x) dx over the strain-fit neighbours; store A_i^-1 as (xx,yy,zz,yz,xz,xy)."""
    for i in range(lo, hi):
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


def inverse_fit_matrices(X, indptr, nbr, Ainv):
    """A_i^-1 of every particle (nan rows where A_i is singular)."""
    workers.run_items(_inverse_fit_matrices, X.shape[0], X, indptr, nbr, Ainv)


# ---------------------------------------------------------------------------------------------
# Run kernels (the fast general path)
# ---------------------------------------------------------------------------------------------
# Plan arrays (see CSRPlan): run r covers internal particles [r0[r], r1[r]); its NSLOT slots
# are sp/sm (index offsets of the + and - partner as uint64 two's complement, so i + offset
# wraps to the right index and no negative-index check is compiled; a lone bond has sm = 0,
# i.e. the partner is the particle itself), st (type for strain and force), and for the shear
# pass mb (sm, or sp for a lone bond, which then counts twice with halved constants, type sb). T (nt, 6): dx0 dx1 dx2, kn/l^2, ks/2, ks/(2 l^2);
# row 0 is the null bond. ra (nr, 6) A^-1 of the run's rows, rz (nr, 3) 2 sum_j dx_ij.
# Passes A and C read the plan's xp/xm/xt instead of sp/sm/st: the same slots less those whose
# two partners are the particle itself (exact zeros there), null slots after; ns = how many count.


@njit(**_PT)
def _slot_x(sp, sm, st, T, s):
    t = st[s]
    return (sp[s], sm[s], T[t, 0], T[t, 1], T[t, 2], T[t, 3])


@njit(**_PT)
def _slot_b(sp, mb, sb, T, s):
    t = sb[s]
    return (sp[s], mb[s], T[t, 0], T[t, 1], T[t, 2], T[t, 4], T[t, 5])


@njit(**_PT)
def _strain_slot(U0, U1, U2, i, u, c, g):
    jp = i + c[0]
    jm = i + c[1]
    p0 = U0[jp]
    p1 = U1[jp]
    p2 = U2[jp]
    m0 = U0[jm]
    m1 = U1[jm]
    m2 = U2[jm]
    x0 = c[2]
    x1 = c[3]
    x2 = c[4]
    d0 = p0 - m0  # (u+ - u) (x) dx + (u- - u) (x) (-dx)
    d1 = p1 - m1
    d2 = p2 - m2
    s0 = p0 + m0 - u[0]  # u[0..2] hold 2 u_i: kn ((u+ - u).dx) dx + kn ((u- - u).(-dx)) (-dx)
    s1 = p1 + m1 - u[1]
    s2 = p2 + m2 - u[2]
    cc = c[5] * (s0 * x0 + s1 * x1 + s2 * x2)
    return (
        g[0] + d0 * x0,
        g[1] + d0 * x1,
        g[2] + d0 * x2,
        g[3] + d1 * x0,
        g[4] + d1 * x1,
        g[5] + d1 * x2,
        g[6] + d2 * x0,
        g[7] + d2 * x1,
        g[8] + d2 * x2,
        g[9] + cc * x0,
        g[10] + cc * x1,
        g[11] + cc * x2,
    )


@njit(**_PT)
def _shear_slot(E0, E1, E2, E3, E4, E5, i, e, c, s):
    jp = i + c[0]
    jm = i + c[1]
    x0 = c[2]
    x1 = c[3]
    x2 = c[4]
    h = c[5]
    hl = c[6]
    # b = 2 eps_i + eps_+ + eps_- (= 4x the two bonds' mean strain, both bonds share dx dx)
    b0 = e[0] + E0[jp] + E0[jm]
    b1 = e[1] + E1[jp] + E1[jm]
    b2 = e[2] + E2[jp] + E2[jm]
    b3 = e[3] + E3[jp] + E3[jm]
    b4 = e[4] + E4[jp] + E4[jm]
    b5 = e[5] + E5[jp] + E5[jm]
    t0 = b0 * x0 + b5 * x1 + b4 * x2
    t1 = b5 * x0 + b1 * x1 + b3 * x2
    t2 = b4 * x0 + b3 * x1 + b2 * x2
    cc = (t0 * x0 + t1 * x1 + t2 * x2) * hl
    w0 = h * t0 - cc * x0
    w1 = h * t1 - cc * x1
    w2 = h * t2 - cc * x2
    return (
        s[0] + w0 * x0,
        s[1] + w1 * x1,
        s[2] + w2 * x2,
        s[3] + (w1 * x2 + w2 * x1),
        s[4] + (w0 * x2 + w2 * x0),
        s[5] + (w0 * x1 + w1 * x0),
    )


@njit(**_PT)
def _force_slot(Q, i, c, f):
    jp = i + c[0]
    jm = i + c[1]
    x0 = c[2]
    x1 = c[3]
    x2 = c[4]
    return (
        f[0] + (Q[0, jp] - Q[0, jm]) * x0 + (Q[1, jp] - Q[1, jm]) * x1 + (Q[2, jp] - Q[2, jm]) * x2,
        f[1] + (Q[3, jp] - Q[3, jm]) * x0 + (Q[4, jp] - Q[4, jm]) * x1 + (Q[5, jp] - Q[5, jm]) * x2,
        f[2] + (Q[6, jp] - Q[6, jm]) * x0 + (Q[7, jp] - Q[7, jm]) * x1 + (Q[8, jp] - Q[8, jm]) * x2,
    )


_Z6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_Z12 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


# Pieces shared by the 5- and 9-slot loops, inlined in Numba's IR (inline="always"): compiled
# apart and inlined by LLVM (as the slot pieces are) they were contracted differently, which
# changed the floats of rows with null slots.
_INLINE = dict(inline="always", fastmath=True, cache=True)


@njit(**_INLINE)
def _strain_first5(U0, U1, U2, i, c0, c1, c2, c3, c4):
    """(2 u_i, the strain and normal-force sums g over the first 5 slots)."""
    u = (2.0 * U0[i], 2.0 * U1[i], 2.0 * U2[i])
    g = _strain_slot(U0, U1, U2, i, u, c0, _Z12)
    g = _strain_slot(U0, U1, U2, i, u, c1, g)
    g = _strain_slot(U0, U1, U2, i, u, c2, g)
    g = _strain_slot(U0, U1, U2, i, u, c3, g)
    g = _strain_slot(U0, U1, U2, i, u, c4, g)
    return u, g


@njit(**_INLINE)
def _strain_store(E, F, i, g, a00, a11, a22, a12, a02, a01):
    """E[:, i] = sym(g A^-1) (A^-1 as xx,yy,zz,yz,xz,xy), F[:, i] = the normal force sum g[9:12]."""
    h00 = g[0] * a00 + g[1] * a01 + g[2] * a02
    h01 = g[0] * a01 + g[1] * a11 + g[2] * a12
    h02 = g[0] * a02 + g[1] * a12 + g[2] * a22
    h10 = g[3] * a00 + g[4] * a01 + g[5] * a02
    h11 = g[3] * a01 + g[4] * a11 + g[5] * a12
    h12 = g[3] * a02 + g[4] * a12 + g[5] * a22
    h20 = g[6] * a00 + g[7] * a01 + g[8] * a02
    h21 = g[6] * a01 + g[7] * a11 + g[8] * a12
    h22 = g[6] * a02 + g[7] * a12 + g[8] * a22
    E[0, i] = h00
    E[1, i] = h11
    E[2, i] = h22
    E[3, i] = 0.5 * (h12 + h21)
    E[4, i] = 0.5 * (h02 + h20)
    E[5, i] = 0.5 * (h01 + h10)
    F[0, i] = g[9]
    F[1, i] = g[10]
    F[2, i] = g[11]


@njit(**_CHUNK)
def _runs_strain(U, r0, r1, sp, sm, st, ns, T, ra, E, F, lo, hi):
    """Pass A over runs: strain E (6, n) and normal forces F (3, n) from U (3, n).

    ``ns`` (nr,): slots of each run that count; a run with at most 5 (a one-period column,
    whose bonds to its own images add exact zeros and are left out by the plan) takes a
    5-slot loop, the others all :data:`NSLOT`."""
    U0 = U[0]
    U1 = U[1]
    U2 = U[2]
    for r in range(lo, hi):
        i0 = np.uint64(r0[r])
        m = r1[r] - r0[r]
        s = NSLOT * r
        c0 = _slot_x(sp, sm, st, T, s)
        c1 = _slot_x(sp, sm, st, T, s + 1)
        c2 = _slot_x(sp, sm, st, T, s + 2)
        c3 = _slot_x(sp, sm, st, T, s + 3)
        c4 = _slot_x(sp, sm, st, T, s + 4)
        c5 = _slot_x(sp, sm, st, T, s + 5)
        c6 = _slot_x(sp, sm, st, T, s + 6)
        c7 = _slot_x(sp, sm, st, T, s + 7)
        c8 = _slot_x(sp, sm, st, T, s + 8)
        a00 = ra[r, 0]
        a11 = ra[r, 1]
        a22 = ra[r, 2]
        a12 = ra[r, 3]
        a02 = ra[r, 4]
        a01 = ra[r, 5]
        if ns[r] <= 5:
            for q in range(m):
                i = i0 + np.uint64(q)
                u, g = _strain_first5(U0, U1, U2, i, c0, c1, c2, c3, c4)
                _strain_store(E, F, i, g, a00, a11, a22, a12, a02, a01)
        else:
            for q in range(m):
                i = i0 + np.uint64(q)
                u, g = _strain_first5(U0, U1, U2, i, c0, c1, c2, c3, c4)
                g = _strain_slot(U0, U1, U2, i, u, c5, g)
                g = _strain_slot(U0, U1, U2, i, u, c6, g)
                g = _strain_slot(U0, U1, U2, i, u, c7, g)
                g = _strain_slot(U0, U1, U2, i, u, c8, g)
                _strain_store(E, F, i, g, a00, a11, a22, a12, a02, a01)


@njit(**_CHUNK)
def _runs_shear(E, r0, r1, sp, mb, sb, T, ra, CV, Q, lo, hi):
    """Pass B over runs: Q (9, n) = S A^-1 from the strain E (6, n) (S: shear sum + CV tr(E) I)."""
    E0 = E[0]
    E1 = E[1]
    E2 = E[2]
    E3 = E[3]
    E4 = E[4]
    E5 = E[5]
    for r in range(lo, hi):
        i0 = np.uint64(r0[r])
        m = r1[r] - r0[r]
        s = NSLOT * r
        c0 = _slot_b(sp, mb, sb, T, s)
        c1 = _slot_b(sp, mb, sb, T, s + 1)
        c2 = _slot_b(sp, mb, sb, T, s + 2)
        c3 = _slot_b(sp, mb, sb, T, s + 3)
        c4 = _slot_b(sp, mb, sb, T, s + 4)
        c5 = _slot_b(sp, mb, sb, T, s + 5)
        c6 = _slot_b(sp, mb, sb, T, s + 6)
        c7 = _slot_b(sp, mb, sb, T, s + 7)
        c8 = _slot_b(sp, mb, sb, T, s + 8)
        a00 = ra[r, 0]
        a11 = ra[r, 1]
        a22 = ra[r, 2]
        a12 = ra[r, 3]
        a02 = ra[r, 4]
        a01 = ra[r, 5]
        for q in range(m):
            i = i0 + np.uint64(q)
            e = (2.0 * E0[i], 2.0 * E1[i], 2.0 * E2[i], 2.0 * E3[i], 2.0 * E4[i], 2.0 * E5[i])
            a = _shear_slot(E0, E1, E2, E3, E4, E5, i, e, c0, _Z6)
            a = _shear_slot(E0, E1, E2, E3, E4, E5, i, e, c1, a)
            a = _shear_slot(E0, E1, E2, E3, E4, E5, i, e, c2, a)
            a = _shear_slot(E0, E1, E2, E3, E4, E5, i, e, c3, a)
            a = _shear_slot(E0, E1, E2, E3, E4, E5, i, e, c4, a)
            a = _shear_slot(E0, E1, E2, E3, E4, E5, i, e, c5, a)
            a = _shear_slot(E0, E1, E2, E3, E4, E5, i, e, c6, a)
            a = _shear_slot(E0, E1, E2, E3, E4, E5, i, e, c7, a)
            a = _shear_slot(E0, E1, E2, E3, E4, E5, i, e, c8, a)
            # S = sum (ks/2) sym(w l (x) dx): b was 4x the bond strain -> diag / 4 * 2, offdiag / 8 * 2
            c = CV[i] * (E0[i] + E1[i] + E2[i])
            s00 = 0.5 * a[0] + c
            s11 = 0.5 * a[1] + c
            s22 = 0.5 * a[2] + c
            s12 = 0.25 * a[3]
            s02 = 0.25 * a[4]
            s01 = 0.25 * a[5]
            Q[0, i] = s00 * a00 + s01 * a01 + s02 * a02
            Q[1, i] = s00 * a01 + s01 * a11 + s02 * a12
            Q[2, i] = s00 * a02 + s01 * a12 + s02 * a22
            Q[3, i] = s01 * a00 + s11 * a01 + s12 * a02
            Q[4, i] = s01 * a01 + s11 * a11 + s12 * a12
            Q[5, i] = s01 * a02 + s11 * a12 + s12 * a22
            Q[6, i] = s02 * a00 + s12 * a01 + s22 * a02
            Q[7, i] = s02 * a01 + s12 * a11 + s22 * a12
            Q[8, i] = s02 * a02 + s12 * a12 + s22 * a22


@njit(**_CHUNK)
def _runs_volumetric(E, r0, r1, ra, CV, Q, lo, hi):
    """Pass B over runs without shear springs (ks = 0): Q_i = CV_i tr(E_i) A^-1 (streaming)."""
    for r in range(lo, hi):
        i0 = np.uint64(r0[r])
        m = r1[r] - r0[r]
        a00 = ra[r, 0]
        a11 = ra[r, 1]
        a22 = ra[r, 2]
        a12 = ra[r, 3]
        a02 = ra[r, 4]
        a01 = ra[r, 5]
        for q in range(m):
            i = i0 + np.uint64(q)
            c = CV[i] * (E[0, i] + E[1, i] + E[2, i])
            Q[0, i] = c * a00
            Q[1, i] = c * a01
            Q[2, i] = c * a02
            Q[3, i] = c * a01
            Q[4, i] = c * a11
            Q[5, i] = c * a12
            Q[6, i] = c * a02
            Q[7, i] = c * a12
            Q[8, i] = c * a22


@njit(**_PT)
def one_sided_q(e0, e1, e2, e3, e4, e5, C, k, Ai):
    """The 9 components of (C_k eps) A_k^-1 (a one-sided shear share's Q; C (k, 36) Voigt 6x6
    row-major, Ai (k, 6) A^-1 as xx, yy, zz, yz, xz, xy)."""
    s00 = C[k, 0] * e0 + C[k, 1] * e1 + C[k, 2] * e2 + C[k, 3] * e3 + C[k, 4] * e4 + C[k, 5] * e5
    s11 = C[k, 6] * e0 + C[k, 7] * e1 + C[k, 8] * e2 + C[k, 9] * e3 + C[k, 10] * e4 + C[k, 11] * e5
    s22 = C[k, 12] * e0 + C[k, 13] * e1 + C[k, 14] * e2 + C[k, 15] * e3 + C[k, 16] * e4 + C[k, 17] * e5
    s12 = C[k, 18] * e0 + C[k, 19] * e1 + C[k, 20] * e2 + C[k, 21] * e3 + C[k, 22] * e4 + C[k, 23] * e5
    s02 = C[k, 24] * e0 + C[k, 25] * e1 + C[k, 26] * e2 + C[k, 27] * e3 + C[k, 28] * e4 + C[k, 29] * e5
    s01 = C[k, 30] * e0 + C[k, 31] * e1 + C[k, 32] * e2 + C[k, 33] * e3 + C[k, 34] * e4 + C[k, 35] * e5
    a00 = Ai[k, 0]
    a11 = Ai[k, 1]
    a22 = Ai[k, 2]
    a12 = Ai[k, 3]
    a02 = Ai[k, 4]
    a01 = Ai[k, 5]
    return (
        s00 * a00 + s01 * a01 + s02 * a02,
        s00 * a01 + s01 * a11 + s02 * a12,
        s00 * a02 + s01 * a12 + s02 * a22,
        s01 * a00 + s11 * a01 + s12 * a02,
        s01 * a01 + s11 * a11 + s12 * a12,
        s01 * a02 + s11 * a12 + s12 * a22,
        s02 * a00 + s12 * a01 + s22 * a02,
        s02 * a01 + s12 * a11 + s22 * a12,
        s02 * a02 + s12 * a12 + s22 * a22,
    )


@njit(**_CHUNK)
def _local_stiffness(E, idx, C, Ai, Q, lo, hi):
    """Q_i += (C_k eps_i) A_i^-1 for listed particles i = idx[k] (one-sided shear shares of the
    hybrid formulation; C (k, 36) Voigt 6x6 row-major, Ai (k, 6) A^-1; E (6, n), Q (9, n))."""
    for k in range(lo, hi):
        i = idx[k]
        dq = one_sided_q(E[0, i], E[1, i], E[2, i], E[3, i], E[4, i], E[5, i], C, k, Ai)
        for c in range(9):
            Q[c, i] += dq[c]


@njit(**_INLINE)
def _force_first5(Q, F, i, z0, z1, z2, c0, c1, c2, c3, c4):
    """F_i + 2 Q_i sum_j dx + the first 5 slots' (Q_+ - Q_-) dx."""
    a = (
        F[0, i] + Q[0, i] * z0 + Q[1, i] * z1 + Q[2, i] * z2,
        F[1, i] + Q[3, i] * z0 + Q[4, i] * z1 + Q[5, i] * z2,
        F[2, i] + Q[6, i] * z0 + Q[7, i] * z1 + Q[8, i] * z2,
    )
    a = _force_slot(Q, i, c0, a)
    a = _force_slot(Q, i, c1, a)
    a = _force_slot(Q, i, c2, a)
    a = _force_slot(Q, i, c3, a)
    return _force_slot(Q, i, c4, a)


@njit(**_INLINE)
def _force_store(F, i, a):
    F[0, i] = a[0]
    F[1, i] = a[1]
    F[2, i] = a[2]


@njit(**_CHUNK)
def _runs_force(Q, F, r0, r1, sp, sm, st, ns, T, rz, perm, f, lo, hi):
    """Pass C over runs: f[perm[i]] = F_i + sum_slots (Q_+ - Q_-) dx + 2 Q_i sum_j dx (f (n, 3)).

    The total goes to F first (a unit-stride SIMD loop), then to f in the caller's order;
    ``ns`` as in :func:`_runs_strain` (the slots to its own images add exact zeros here too).
    """
    for r in range(lo, hi):
        i0 = np.uint64(r0[r])
        m = r1[r] - r0[r]
        s = NSLOT * r
        c0 = _slot_x(sp, sm, st, T, s)
        c1 = _slot_x(sp, sm, st, T, s + 1)
        c2 = _slot_x(sp, sm, st, T, s + 2)
        c3 = _slot_x(sp, sm, st, T, s + 3)
        c4 = _slot_x(sp, sm, st, T, s + 4)
        c5 = _slot_x(sp, sm, st, T, s + 5)
        c6 = _slot_x(sp, sm, st, T, s + 6)
        c7 = _slot_x(sp, sm, st, T, s + 7)
        c8 = _slot_x(sp, sm, st, T, s + 8)
        z0 = rz[r, 0]
        z1 = rz[r, 1]
        z2 = rz[r, 2]
        if ns[r] <= 5:
            for q in range(m):
                i = i0 + np.uint64(q)
                a = _force_first5(Q, F, i, z0, z1, z2, c0, c1, c2, c3, c4)
                _force_store(F, i, a)
        else:
            for q in range(m):
                i = i0 + np.uint64(q)
                a = _force_first5(Q, F, i, z0, z1, z2, c0, c1, c2, c3, c4)
                a = _force_slot(Q, i, c5, a)
                a = _force_slot(Q, i, c6, a)
                a = _force_slot(Q, i, c7, a)
                a = _force_slot(Q, i, c8, a)
                _force_store(F, i, a)
        for q in range(m):
            i = i0 + np.uint64(q)
            p = perm[i]
            f[p, 0] = F[0, i]
            f[p, 1] = F[1, i]
            f[p, 2] = F[2, i]


@njit(**_CHUNK)
def _rows_strain(U, rows, ip, nb, et, T, ra, E, F, lo, hi):
    """Pass A for the fallback rows (internal CSR ip/nb/et of rows ``rows``; ra (k, 6))."""
    for k in range(lo, hi):
        i = rows[k]
        u0 = U[0, i]
        u1 = U[1, i]
        u2 = U[2, i]
        g00 = g01 = g02 = g10 = g11 = g12 = g20 = g21 = g22 = 0.0
        f0 = f1 = f2 = 0.0
        for e in range(ip[k], ip[k + 1]):
            j = nb[e]
            t = et[e]
            x0 = T[t, 0]
            x1 = T[t, 1]
            x2 = T[t, 2]
            d0 = U[0, j] - u0
            d1 = U[1, j] - u1
            d2 = U[2, j] - u2
            g00 += d0 * x0
            g01 += d0 * x1
            g02 += d0 * x2
            g10 += d1 * x0
            g11 += d1 * x1
            g12 += d1 * x2
            g20 += d2 * x0
            g21 += d2 * x1
            g22 += d2 * x2
            c = T[t, 3] * (d0 * x0 + d1 * x1 + d2 * x2)
            f0 += c * x0
            f1 += c * x1
            f2 += c * x2
        a00 = ra[k, 0]
        a11 = ra[k, 1]
        a22 = ra[k, 2]
        a12 = ra[k, 3]
        a02 = ra[k, 4]
        a01 = ra[k, 5]
        h01 = g00 * a01 + g01 * a11 + g02 * a12
        h02 = g00 * a02 + g01 * a12 + g02 * a22
        h10 = g10 * a00 + g11 * a01 + g12 * a02
        h12 = g10 * a02 + g11 * a12 + g12 * a22
        h20 = g20 * a00 + g21 * a01 + g22 * a02
        h21 = g20 * a01 + g21 * a11 + g22 * a12
        E[0, i] = g00 * a00 + g01 * a01 + g02 * a02
        E[1, i] = g10 * a01 + g11 * a11 + g12 * a12
        E[2, i] = g20 * a02 + g21 * a12 + g22 * a22
        E[3, i] = 0.5 * (h12 + h21)
        E[4, i] = 0.5 * (h02 + h20)
        E[5, i] = 0.5 * (h01 + h10)
        F[0, i] = f0
        F[1, i] = f1
        F[2, i] = f2


@njit(**_CHUNK)
def _rows_shear(E, rows, ip, nb, et, T, ra, CV, Q, lo, hi):
    """Pass B for the fallback rows (shear sum + CV tr(E) I)."""
    for k in range(lo, hi):
        i = rows[k]
        e0 = E[0, i]
        e1 = E[1, i]
        e2 = E[2, i]
        e3 = E[3, i]
        e4 = E[4, i]
        e5 = E[5, i]
        s00 = s11 = s22 = s12 = s02 = s01 = 0.0
        for e in range(ip[k], ip[k + 1]):
            j = nb[e]
            t = et[e]
            x0 = T[t, 0]
            x1 = T[t, 1]
            x2 = T[t, 2]
            h = T[t, 4]
            hl = T[t, 5]
            b0 = e0 + E[0, j]
            b1 = e1 + E[1, j]
            b2 = e2 + E[2, j]
            b3 = e3 + E[3, j]
            b4 = e4 + E[4, j]
            b5 = e5 + E[5, j]
            t0 = b0 * x0 + b5 * x1 + b4 * x2
            t1 = b5 * x0 + b1 * x1 + b3 * x2
            t2 = b4 * x0 + b3 * x1 + b2 * x2
            c = (t0 * x0 + t1 * x1 + t2 * x2) * hl
            w0 = h * t0 - c * x0
            w1 = h * t1 - c * x1
            w2 = h * t2 - c * x2
            s00 += w0 * x0
            s11 += w1 * x1
            s22 += w2 * x2
            s12 += w1 * x2 + w2 * x1
            s02 += w0 * x2 + w2 * x0
            s01 += w0 * x1 + w1 * x0
        s00 *= 0.5
        s11 *= 0.5
        s22 *= 0.5
        s12 *= 0.25
        s02 *= 0.25
        s01 *= 0.25
        c = CV[i] * (e0 + e1 + e2)
        s00 += c
        s11 += c
        s22 += c
        a00 = ra[k, 0]
        a11 = ra[k, 1]
        a22 = ra[k, 2]
        a12 = ra[k, 3]
        a02 = ra[k, 4]
        a01 = ra[k, 5]
        Q[0, i] = s00 * a00 + s01 * a01 + s02 * a02
        Q[1, i] = s00 * a01 + s01 * a11 + s02 * a12
        Q[2, i] = s00 * a02 + s01 * a12 + s02 * a22
        Q[3, i] = s01 * a00 + s11 * a01 + s12 * a02
        Q[4, i] = s01 * a01 + s11 * a11 + s12 * a12
        Q[5, i] = s01 * a02 + s11 * a12 + s12 * a22
        Q[6, i] = s02 * a00 + s12 * a01 + s22 * a02
        Q[7, i] = s02 * a01 + s12 * a11 + s22 * a12
        Q[8, i] = s02 * a02 + s12 * a12 + s22 * a22


@njit(**_CHUNK)
def _rows_force(Q, F, rows, ip, nb, et, T, perm, f, lo, hi):
    """Pass C for the fallback rows: f[perm[i]] = F_i + sum_j (Q_i + Q_j) dx."""
    for k in range(lo, hi):
        i = rows[k]
        q0 = Q[0, i]
        q1 = Q[1, i]
        q2 = Q[2, i]
        q3 = Q[3, i]
        q4 = Q[4, i]
        q5 = Q[5, i]
        q6 = Q[6, i]
        q7 = Q[7, i]
        q8 = Q[8, i]
        f0 = F[0, i]
        f1 = F[1, i]
        f2 = F[2, i]
        for e in range(ip[k], ip[k + 1]):
            j = nb[e]
            t = et[e]
            x0 = T[t, 0]
            x1 = T[t, 1]
            x2 = T[t, 2]
            f0 += (q0 + Q[0, j]) * x0 + (q1 + Q[1, j]) * x1 + (q2 + Q[2, j]) * x2
            f1 += (q3 + Q[3, j]) * x0 + (q4 + Q[4, j]) * x1 + (q5 + Q[5, j]) * x2
            f2 += (q6 + Q[6, j]) * x0 + (q7 + Q[7, j]) * x1 + (q8 + Q[8, j]) * x2
        p = perm[i]
        f[p, 0] = f0
        f[p, 1] = f1
        f[p, 2] = f2


@njit(**_CHUNK)
def _gather_soa(u, perm, U, lo, hi):
    """U[c, i] = u[perm[i], c] (u (n, 3) caller order -> U (3, >= n) plan order)."""
    for i in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no wraparound check
        p = perm[i]
        U[0, i] = u[p, 0]
        U[1, i] = u[p, 1]
        U[2, i] = u[p, 2]


def gather_soa(u, perm, U):
    """U[c, i] = u[perm[i], c] for every particle."""
    workers.run_items(_gather_soa, perm.shape[0], u, perm, U)


@njit(**_CHUNK)
def _copy_columns(A, dst, src, lo, hi):
    """A[:, dst[k]] = A[:, src[k]] (ghost images take their master's values)."""
    for k in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no wraparound check
        d = dst[k]
        s = src[k]
        for c in range(A.shape[0]):
            A[c, d] = A[c, s]


__all__ = [
    "NSLOT",
    "add_shear_forces",
    "gather_soa",
    "inverse_fit_matrices",
    "one_sided_q",
    "shear_stress_pass",
    "strain_and_normal_forces",
]
