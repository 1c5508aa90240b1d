"""Regular-lattice fast path: the DLSM force of a box-aligned cubic 6+12 lattice as a stencil.

Same physics as the CSR kernels (:mod:`dlsm_plugin.bonds.dlsm.kernels`), including the boundary bond weights
(1/2 in a box face, 1/4 on an edge) and the strain fits of boundary particles, but written for
the structure of the lattice:

* particles live on a dense padded grid (nz+2, ny+2, nxp) with one layer of ghost cells, whose
  displacement, strain and Q are zero and whose bonds have zero stiffness, so a boundary
  particle runs the same code as an interior one;
* the 18 neighbour offsets are compile-time constants (9 pairs o / -o), so the strain, shear
  and force sums reduce to the few components each direction touches;
* state is structure-of-arrays (3 or 6 or 9 rows of the flattened grid) and the inner loops run
  along x with unit stride (SIMD);
* per-row constants: every grid row has one *class* (its y/z boundary situation) whose 18 normal
  and shear stiffnesses, A^-1 and sum(dx) are looked up once; the two x-end particles of a row
  have their own classes (scalar loop);
* the three passes are fused in a wavefront over z-planes: pass A on plane k+1, B on k, C on
  k-1, with strain, Q and the normal force in per-thread rings of 3 planes, so only u is read
  and f written per step (each thread owns a slab of planes and recomputes the 2 + 1 halo
  planes of passes A and B at each slab boundary).

Use: ``st = stencil_plan_from_region(region)`` (or :func:`stencil_plan` from CSR arrays);
``U = st.to_grid(u)``, ``F = st.field()``; ``st.force(U, F)``; ``st.from_grid(F)``; the time
update runs on the flattened grid fields (a = b = 0 on ghost cells keeps them 0). ``st.internal_force(u, f)`` does the conversions both ways (for tests).

Stiffnesses are read from the CSR arrays the converter is given (so they equal the CSR path's
values bit for bit) and checked to be a pure function of the class.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numba import njit

from dlsm_plugin import workers
from dlsm_plugin.bonds.dlsm.csr_plan import soa_stride
from dlsm_plugin.bonds.dlsm.kernels import one_sided_q
from dlsm_plugin.bonds.jit import CHUNK as _CHUNK
from dlsm_plugin.bonds.jit import PIECE as _PT

# inline="always" matters beyond call overhead: inlined into the slab loop, the loops get the
# kernel's noalias array arguments (jit.CHUNK), so LLVM vectorizes them without runtime
# alias checks (as separate functions they need hundreds of checks and stay scalar).
_INL = dict(fastmath=True, inline="always")

# Constants table columns (one row per class): kn of the 18 bonds (pair k: + side 2k, - side
# 2k+1), K = ks d^2 / 4 of the 18 bonds, A^-1 (xx,yy,zz,yz,xz,xy), s = sum_j dx_ij, and the
# volumetric stiffness c = lambda_v V of the class's particles (volumetric formulation).
C_KN = 0
C_K = 18
C_AI = 36
C_S = 42
C_CV = 45
NCONST = 46
_U1 = np.uint64(1)


# ---------------------------------------------------------------------------------------------
# per-point pieces (inlined; o = pair direction, literal)
# ---------------------------------------------------------------------------------------------


@njit(**_PT)
def _a_pair(U0, U1, U2, jp, jm, u, o0, o1, o2, il2, knp, knm, g):
    p0 = U0[jp]
    p1 = U1[jp]
    p2 = U2[jp]
    m0 = U0[jm]
    m1 = U1[jm]
    m2 = U2[jm]
    d0 = p0 - m0
    d1 = p1 - m1
    d2 = p2 - m2
    cp = (p0 - u[0]) * o0 + (p1 - u[1]) * o1 + (p2 - u[2]) * o2
    cm = (m0 - u[0]) * o0 + (m1 - u[1]) * o1 + (m2 - u[2]) * o2
    c = (knp * cp + knm * cm) * il2
    return (
        g[0] + d0 * o0,
        g[1] + d0 * o1,
        g[2] + d0 * o2,
        g[3] + d1 * o0,
        g[4] + d1 * o1,
        g[5] + d1 * o2,
        g[6] + d2 * o0,
        g[7] + d2 * o1,
        g[8] + d2 * o2,
        g[9] + c * o0,
        g[10] + c * o1,
        g[11] + c * o2,
    )


@njit(**_PT)
def _b_pair(ER, t, jp, jm, e, o0, o1, o2, il2, kp, km, s):
    ks = kp + km
    b0 = ks * e[0] + kp * ER[t, 0, jp] + km * ER[t, 0, jm]
    b1 = ks * e[1] + kp * ER[t, 1, jp] + km * ER[t, 1, jm]
    b2 = ks * e[2] + kp * ER[t, 2, jp] + km * ER[t, 2, jm]
    b3 = ks * e[3] + kp * ER[t, 3, jp] + km * ER[t, 3, jm]
    b4 = ks * e[4] + kp * ER[t, 4, jp] + km * ER[t, 4, jm]
    b5 = ks * e[5] + kp * ER[t, 5, jp] + km * ER[t, 5, jm]
    t0 = b0 * o0 + b5 * o1 + b4 * o2
    t1 = b5 * o0 + b1 * o1 + b3 * o2
    t2 = b4 * o0 + b3 * o1 + b2 * o2
    c = (t0 * o0 + t1 * o1 + t2 * o2) * il2
    w0 = t0 - c * o0
    w1 = t1 - c * o1
    w2 = t2 - c * o2
    return (
        s[0] + w0 * o0,
        s[1] + w1 * o1,
        s[2] + w2 * o2,
        s[3] + 0.5 * (w1 * o2 + w2 * o1),
        s[4] + 0.5 * (w0 * o2 + w2 * o0),
        s[5] + 0.5 * (w0 * o1 + w1 * o0),
    )


@njit(**_PT)
def _c_pair(QR, t, jp, jm, o0, o1, o2, f):
    return (
        f[0]
        + (QR[t, 0, jp] - QR[t, 0, jm]) * o0
        + (QR[t, 1, jp] - QR[t, 1, jm]) * o1
        + (QR[t, 2, jp] - QR[t, 2, jm]) * o2,
        f[1]
        + (QR[t, 3, jp] - QR[t, 3, jm]) * o0
        + (QR[t, 4, jp] - QR[t, 4, jm]) * o1
        + (QR[t, 5, jp] - QR[t, 5, jm]) * o2,
        f[2]
        + (QR[t, 6, jp] - QR[t, 6, jm]) * o0
        + (QR[t, 7, jp] - QR[t, 7, jm]) * o1
        + (QR[t, 8, jp] - QR[t, 8, jm]) * o2,
    )


_Z6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
_Z3 = (0.0, 0.0, 0.0)
_Z12 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(**_PT)
def _a_point(U0, U1, U2, R, i, cst, d, ER, FR, t, w):
    """Pass A at column i of the row with neighbour-row offsets R; writes strain/normal force at w."""
    c = R[4] + i
    u = (U0[c], U1[c], U2[c])
    # pairs: x, y, z, xy+, xy-, xz+, xz-, yz+, yz-   (R index = (dz+1)*3 + (dy+1))
    g = _a_pair(U0, U1, U2, c + _U1, c - _U1, u, 1.0, 0.0, 0.0, 1.0, cst[0], cst[1], _Z12)
    g = _a_pair(U0, U1, U2, R[5] + i, R[3] + i, u, 0.0, 1.0, 0.0, 1.0, cst[2], cst[3], g)
    g = _a_pair(U0, U1, U2, R[7] + i, R[1] + i, u, 0.0, 0.0, 1.0, 1.0, cst[4], cst[5], g)
    g = _a_pair(U0, U1, U2, R[5] + i + _U1, R[3] + i - _U1, u, 1.0, 1.0, 0.0, 0.5, cst[6], cst[7], g)
    g = _a_pair(U0, U1, U2, R[3] + i + _U1, R[5] + i - _U1, u, 1.0, -1.0, 0.0, 0.5, cst[8], cst[9], g)
    g = _a_pair(U0, U1, U2, R[7] + i + _U1, R[1] + i - _U1, u, 1.0, 0.0, 1.0, 0.5, cst[10], cst[11], g)
    g = _a_pair(U0, U1, U2, R[1] + i + _U1, R[7] + i - _U1, u, 1.0, 0.0, -1.0, 0.5, cst[12], cst[13], g)
    g = _a_pair(U0, U1, U2, R[8] + i, R[0] + i, u, 0.0, 1.0, 1.0, 0.5, cst[14], cst[15], g)
    g = _a_pair(U0, U1, U2, R[2] + i, R[6] + i, u, 0.0, 1.0, -1.0, 0.5, cst[16], cst[17], g)
    s0 = cst[42]
    s1 = cst[43]
    s2 = cst[44]
    g00 = d * g[0] - u[0] * s0
    g01 = d * g[1] - u[0] * s1
    g02 = d * g[2] - u[0] * s2
    g10 = d * g[3] - u[1] * s0
    g11 = d * g[4] - u[1] * s1
    g12 = d * g[5] - u[1] * s2
    g20 = d * g[6] - u[2] * s0
    g21 = d * g[7] - u[2] * s1
    g22 = d * g[8] - u[2] * s2
    a00 = cst[36]
    a11 = cst[37]
    a22 = cst[38]
    a12 = cst[39]
    a02 = cst[40]
    a01 = cst[41]
    h01 = g00 * a01 + g01 * a11 + g02 * a12
    h02 = g00 * a02 + g01 * a12 + g02 * a22
    h10 = g10 * a00 + g11 * a01 + g12 * a02
    h12 = g10 * a02 + g11 * a12 + g12 * a22
    h20 = g20 * a00 + g21 * a01 + g22 * a02
    h21 = g20 * a01 + g21 * a11 + g22 * a12
    ER[t, 0, w] = g00 * a00 + g01 * a01 + g02 * a02
    ER[t, 1, w] = g10 * a01 + g11 * a11 + g12 * a12
    ER[t, 2, w] = g20 * a02 + g21 * a12 + g22 * a22
    ER[t, 3, w] = 0.5 * (h12 + h21)
    ER[t, 4, w] = 0.5 * (h02 + h20)
    ER[t, 5, w] = 0.5 * (h01 + h10)
    FR[t, 0, w] = g[9]
    FR[t, 1, w] = g[10]
    FR[t, 2, w] = g[11]


@njit(**_PT)
def _b_point(ER, t, R, i, cst, QR, w):
    """Pass B at column i (R: ring row offsets); writes Q = S A^-1 at w."""
    c = R[4] + i
    e = (ER[t, 0, c], ER[t, 1, c], ER[t, 2, c], ER[t, 3, c], ER[t, 4, c], ER[t, 5, c])
    s = _b_pair(ER, t, c + _U1, c - _U1, e, 1.0, 0.0, 0.0, 1.0, cst[18], cst[19], _Z6)
    s = _b_pair(ER, t, R[5] + i, R[3] + i, e, 0.0, 1.0, 0.0, 1.0, cst[20], cst[21], s)
    s = _b_pair(ER, t, R[7] + i, R[1] + i, e, 0.0, 0.0, 1.0, 1.0, cst[22], cst[23], s)
    s = _b_pair(ER, t, R[5] + i + _U1, R[3] + i - _U1, e, 1.0, 1.0, 0.0, 0.5, cst[24], cst[25], s)
    s = _b_pair(ER, t, R[3] + i + _U1, R[5] + i - _U1, e, 1.0, -1.0, 0.0, 0.5, cst[26], cst[27], s)
    s = _b_pair(ER, t, R[7] + i + _U1, R[1] + i - _U1, e, 1.0, 0.0, 1.0, 0.5, cst[28], cst[29], s)
    s = _b_pair(ER, t, R[1] + i + _U1, R[7] + i - _U1, e, 1.0, 0.0, -1.0, 0.5, cst[30], cst[31], s)
    s = _b_pair(ER, t, R[8] + i, R[0] + i, e, 0.0, 1.0, 1.0, 0.5, cst[32], cst[33], s)
    s = _b_pair(ER, t, R[2] + i, R[6] + i, e, 0.0, 1.0, -1.0, 0.5, cst[34], cst[35], s)
    cv = cst[45] * (e[0] + e[1] + e[2])
    s00 = s[0] + cv
    s11 = s[1] + cv
    s22 = s[2] + cv
    s12 = s[3]
    s02 = s[4]
    s01 = s[5]
    a00 = cst[36]
    a11 = cst[37]
    a22 = cst[38]
    a12 = cst[39]
    a02 = cst[40]
    a01 = cst[41]
    QR[t, 0, w] = s00 * a00 + s01 * a01 + s02 * a02
    QR[t, 1, w] = s00 * a01 + s01 * a11 + s02 * a12
    QR[t, 2, w] = s00 * a02 + s01 * a12 + s02 * a22
    QR[t, 3, w] = s01 * a00 + s11 * a01 + s12 * a02
    QR[t, 4, w] = s01 * a01 + s11 * a11 + s12 * a12
    QR[t, 5, w] = s01 * a02 + s11 * a12 + s12 * a22
    QR[t, 6, w] = s02 * a00 + s12 * a01 + s22 * a02
    QR[t, 7, w] = s02 * a01 + s12 * a11 + s22 * a12
    QR[t, 8, w] = s02 * a02 + s12 * a12 + s22 * a22


@njit(**_PT)
def _c_point(QR, FR, t, R, i, cst, d, wn, F, w):
    """Pass C at column i: f = F_normal + Q_i s + sum_pairs (Q_+ - Q_-) d o, written at w."""
    c = R[4] + i
    f = _c_pair(QR, t, c + _U1, c - _U1, 1.0, 0.0, 0.0, _Z3)
    f = _c_pair(QR, t, R[5] + i, R[3] + i, 0.0, 1.0, 0.0, f)
    f = _c_pair(QR, t, R[7] + i, R[1] + i, 0.0, 0.0, 1.0, f)
    f = _c_pair(QR, t, R[5] + i + _U1, R[3] + i - _U1, 1.0, 1.0, 0.0, f)
    f = _c_pair(QR, t, R[3] + i + _U1, R[5] + i - _U1, 1.0, -1.0, 0.0, f)
    f = _c_pair(QR, t, R[7] + i + _U1, R[1] + i - _U1, 1.0, 0.0, 1.0, f)
    f = _c_pair(QR, t, R[1] + i + _U1, R[7] + i - _U1, 1.0, 0.0, -1.0, f)
    f = _c_pair(QR, t, R[8] + i, R[0] + i, 0.0, 1.0, 1.0, f)
    f = _c_pair(QR, t, R[2] + i, R[6] + i, 0.0, 1.0, -1.0, f)
    s0 = cst[42]
    s1 = cst[43]
    s2 = cst[44]
    F[0, w] = FR[t, 0, wn] + d * f[0] + QR[t, 0, c] * s0 + QR[t, 1, c] * s1 + QR[t, 2, c] * s2
    F[1, w] = FR[t, 1, wn] + d * f[1] + QR[t, 3, c] * s0 + QR[t, 4, c] * s1 + QR[t, 5, c] * s2
    F[2, w] = FR[t, 2, wn] + d * f[2] + QR[t, 6, c] * s0 + QR[t, 7, c] * s1 + QR[t, 8, c] * s2


@njit(**_PT)
def _rows9(b_m, b_0, b_p, j, nxp):
    """Offsets of the 9 rows (dz, dy) in {-1,0,1}^2 around row j of the planes at b_m, b_0, b_p."""
    r = np.uint64(j) * nxp
    return (
        b_m + r - nxp,
        b_m + r,
        b_m + r + nxp,
        b_0 + r - nxp,
        b_0 + r,
        b_0 + r + nxp,
        b_p + r - nxp,
        b_p + r,
        b_p + r + nxp,
    )


@njit(**_PT)
def _cst(C, k):
    return (
        C[k, 0],
        C[k, 1],
        C[k, 2],
        C[k, 3],
        C[k, 4],
        C[k, 5],
        C[k, 6],
        C[k, 7],
        C[k, 8],
        C[k, 9],
        C[k, 10],
        C[k, 11],
        C[k, 12],
        C[k, 13],
        C[k, 14],
        C[k, 15],
        C[k, 16],
        C[k, 17],
        C[k, 18],
        C[k, 19],
        C[k, 20],
        C[k, 21],
        C[k, 22],
        C[k, 23],
        C[k, 24],
        C[k, 25],
        C[k, 26],
        C[k, 27],
        C[k, 28],
        C[k, 29],
        C[k, 30],
        C[k, 31],
        C[k, 32],
        C[k, 33],
        C[k, 34],
        C[k, 35],
        C[k, 36],
        C[k, 37],
        C[k, 38],
        C[k, 39],
        C[k, 40],
        C[k, 41],
        C[k, 42],
        C[k, 43],
        C[k, 44],
        C[k, 45],
    )


# ---------------------------------------------------------------------------------------------
# plane stages (inlined into the slab loop: no array views are made inside it, so the
# loop body keeps the kernel's noalias arrays and LLVM vectorizes the x-loops without runtime
# alias checks); the two x-end particles of a row run the same point code in scalar form.
# ---------------------------------------------------------------------------------------------


@njit(**_INL)
def _next_scalar(i, lo, hi):
    """The next column after i that a row runs in scalar form: those outside its vectorized
    span [lo, hi] of one class (lo > hi: none)."""
    i += 1
    if i >= lo and i <= hi:
        return hi + 1
    return i


@njit(**_INL)
def _plane_strain(U0, U1, U2, k, ny, nx, nxp, pl, C, rcls, rspan, pcls, d, ER, FR, t, slot):
    bk = np.uint64(k) * pl
    wb = np.uint64(slot) * pl
    for j in range(1, ny + 1):
        R = _rows9(bk - pl, bk, bk + pl, j, nxp)
        wr = wb + np.uint64(j) * nxp
        lo = rspan[k, j, 0]
        hi = rspan[k, j, 1]
        if lo <= hi:
            cst = _cst(C, rcls[k, j])
            for i in range(lo, hi + 1):
                ii = np.uint64(i)
                _a_point(U0, U1, U2, R, ii, cst, d, ER, FR, t, wr + ii)
        i = _next_scalar(0, lo, hi)
        while i <= nx:
            ii = np.uint64(i)
            _a_point(U0, U1, U2, R, ii, _cst(C, pcls[k, j, i]), d, ER, FR, t, wr + ii)
            i = _next_scalar(i, lo, hi)


@njit(**_INL)
def _plane_shear(ER, t, k, ny, nx, nxp, pl, C, rcls, rspan, pcls, sm, s0, sp, QR, lptr, lcell, lC, lA):
    bm = np.uint64(sm) * pl
    b0 = np.uint64(s0) * pl
    bp = np.uint64(sp) * pl
    for j in range(1, ny + 1):
        R = _rows9(bm, b0, bp, j, nxp)
        lo = rspan[k, j, 0]
        hi = rspan[k, j, 1]
        if lo <= hi:
            cst = _cst(C, rcls[k, j])
            for i in range(lo, hi + 1):
                ii = np.uint64(i)
                _b_point(ER, t, R, ii, cst, QR, R[4] + ii)
        i = _next_scalar(0, lo, hi)
        while i <= nx:
            ii = np.uint64(i)
            _b_point(ER, t, R, ii, _cst(C, pcls[k, j, i]), QR, R[4] + ii)
            i = _next_scalar(i, lo, hi)
    # one-sided shear shares of this plane's particles: Q_i += (C_i eps_i) A_i^-1 (hybrid)
    for q in range(lptr[k], lptr[k + 1]):
        _one_sided(ER, QR, t, b0 + lcell[q], lC, lA, q)


@njit(**_PT)
def _one_sided(ER, QR, t, w, lC, lA, q):
    """Q_i += (C_q eps_i) A_i^-1 at ring entry w (as the csr plan's ``kernels._local_stiffness``)."""
    dq = one_sided_q(ER[t, 0, w], ER[t, 1, w], ER[t, 2, w], ER[t, 3, w], ER[t, 4, w], ER[t, 5, w], lC, q, lA)
    for c in range(9):
        QR[t, c, w] += dq[c]


@njit(**_INL)
def _plane_force(QR, FR, t, k, ny, nx, nxp, pl, C, rcls, rspan, pcls, d, sm, s0, sp, F):
    bm = np.uint64(sm) * pl
    b0 = np.uint64(s0) * pl
    bp = np.uint64(sp) * pl
    bk = np.uint64(k) * pl
    for j in range(1, ny + 1):
        R = _rows9(bm, b0, bp, j, nxp)
        wr = bk + np.uint64(j) * nxp
        lo = rspan[k, j, 0]
        hi = rspan[k, j, 1]
        if lo <= hi:
            cst = _cst(C, rcls[k, j])
            for i in range(lo, hi + 1):
                ii = np.uint64(i)
                _c_point(QR, FR, t, R, ii, cst, d, R[4] + ii, F, wr + ii)
        i = _next_scalar(0, lo, hi)
        while i <= nx:
            ii = np.uint64(i)
            _c_point(QR, FR, t, R, ii, _cst(C, pcls[k, j, i]), d, R[4] + ii, F, wr + ii)
            i = _next_scalar(i, lo, hi)


@njit(**_INL)
def _zero_slot(A, t, slot, pl):
    b = slot * pl
    for c in range(A.shape[1]):
        for q in range(pl):
            A[t, c, b + q] = 0.0


@njit(**_CHUNK)
def _stencil_force(U, F, nx, ny, nz, nxp, d, C, rcls, rspan, pcls, slabs, ER, FR, QR, lptr, lcell, lC, lA, lo, hi):
    """F = -K U on the padded grid (U, F: (3, >= (nz+2)(ny+2)nxp)).

    A loop over z-slabs [lo, hi) (one chunk per thread); in its slab [k0, k1) a thread runs a wavefront over
    planes: step s does pass A on plane s+1, B on plane s, C on plane s-1, keeping strain,
    normal force and Q in its own rings of three planes (ER[t] (6, 3 pl), FR[t] (3, 3 pl),
    QR[t] (9, 3 pl); ghost entries stay zero). B is needed on [k0-1, k1] and A on
    [k0-2, k1+1], so 3 halo planes per slab boundary are computed twice.
    """
    pl_i = (ny + 2) * nxp
    pl = np.uint64(pl_i)
    nxp_u = np.uint64(nxp)
    U0 = U[0]
    U1 = U[1]
    U2 = U[2]
    for t in range(lo, hi):
        k0 = slabs[t]
        k1 = slabs[t + 1]
        for s in range(k0 - 3, k1 + 1):
            ka = s + 1
            if ka >= k0 - 2:
                if ka < 1 or ka > nz:
                    _zero_slot(ER, t, ka % 3, pl_i)
                    _zero_slot(FR, t, ka % 3, pl_i)
                else:
                    _plane_strain(U0, U1, U2, ka, ny, nx, nxp_u, pl, C, rcls, rspan, pcls, d, ER, FR, t, ka % 3)
            kb = s
            if kb >= k0 - 1:
                if kb < 1 or kb > nz:
                    _zero_slot(QR, t, kb % 3, pl_i)
                else:
                    _plane_shear(
                        ER,
                        t,
                        kb,
                        ny,
                        nx,
                        nxp_u,
                        pl,
                        C,
                        rcls,
                        rspan,
                        pcls,
                        (kb - 1) % 3,
                        kb % 3,
                        (kb + 1) % 3,
                        QR,
                        lptr,
                        lcell,
                        lC,
                        lA,
                    )
            kc = s - 1
            if kc >= k0 and kc < k1:
                _plane_force(
                    QR, FR, t, kc, ny, nx, nxp_u, pl, C, rcls, rspan, pcls, d, (kc - 1) % 3, kc % 3, (kc + 1) % 3, F
                )


def stencil_force(U, F, nx, ny, nz, nxp, d, C, rcls, rspan, pcls, slabs, ER, FR, QR, lptr, lcell, lC, lA):
    """F = -K U on the padded grid: one z-slab per thread (:mod:`workers`)."""
    cost = np.diff(slabs) * (ny * nx)
    workers.run(
        _stencil_force,
        workers.Chunks(cost),
        U,
        F,
        nx,
        ny,
        nz,
        nxp,
        d,
        C,
        rcls,
        rspan,
        pcls,
        slabs,
        ER,
        FR,
        QR,
        lptr,
        lcell,
        lC,
        lA,
    )


@njit(**_CHUNK)
def _strain_points(U, cells, ny, nxp, d, C, pcls, E, FN, lo, hi):
    """Pass A at the listed grid cells: strain into E[0, :, q], normal force into FN[0, :, q]."""
    U0 = U[0]
    U1 = U[1]
    U2 = U[2]
    nxp_u = np.uint64(nxp)
    pl = np.uint64((ny + 2) * nxp)
    for q in range(lo, hi):
        c = cells[q]
        k = c // pl
        j = (c - k * pl) // nxp_u
        i = c - k * pl - j * nxp_u
        R = _rows9((k - _U1) * pl, k * pl, (k + _U1) * pl, j, nxp_u)
        _a_point(U0, U1, U2, R, i, _cst(C, pcls[k, j, i]), d, E, FN, 0, np.uint64(q))


def strain_points(U, cells, ny, nxp, d, C, pcls, E, FN):
    """:func:`_strain_points` over threads."""
    workers.run_items(_strain_points, cells.shape[0], U, cells, ny, nxp, d, C, pcls, E, FN)


@njit(**_CHUNK)
def _scatter_to_grid(a, idx, G, lo, hi):
    """G[c, idx[p]] = a[p, c] (a (n, 3) particle order -> grid)."""
    for p in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no wraparound check
        q = idx[p]
        for c in range(a.shape[1]):
            G[c, q] = a[p, c]


def scatter_to_grid(a, idx, G):
    """G[c, idx[p]] = a[p, c] for every particle."""
    workers.run_items(_scatter_to_grid, idx.shape[0], a, idx, G)


@njit(**_CHUNK)
def _gather_from_grid(G, idx, a, lo, hi):
    """a[p, c] = G[c, idx[p]]."""
    for p in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no wraparound check
        q = idx[p]
        for c in range(a.shape[1]):
            a[p, c] = G[c, q]


def gather_from_grid(G, idx, a):
    """a[p, c] = G[c, idx[p]] for every particle."""
    workers.run_items(_gather_from_grid, idx.shape[0], G, idx, a)


# ---------------------------------------------------------------------------------------------
# Plan: CSR lattice -> padded grid, classes, rings (NumPy, and the class hashes' one pass over
# the entries compiled with the set-up kernels: setup_kernels.stencil_class_keys)
# ---------------------------------------------------------------------------------------------

#: the 9 pair directions (+ side); bond 2k is +PAIRS[k], bond 2k+1 is -PAIRS[k]
PAIRS = np.array(
    [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, -1, 0), (1, 0, 1), (1, 0, -1), (0, 1, 1), (0, 1, -1)],
    dtype=np.int64,
)
DIRS = np.empty((18, 3), dtype=np.int64)
DIRS[0::2] = PAIRS
DIRS[1::2] = -PAIRS


def _dir_codes(gi0: np.ndarray, ext) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integer code of every grid point (gi0 = grid index - box corner) and the 18 direction codes.

    code[q] - code[p] is a mixed-radix number whose digits are the offsets gi[q] - gi[p] (each
    in [-ext, ext], radix 2 ext + 1), so it equals the code of DIRS[k] exactly when the offset
    is DIRS[k]. Returns (code (n,), sorted direction codes (18,), their direction numbers (18,)).
    """
    s1 = 2 * int(ext[0]) + 1
    s2 = s1 * (2 * int(ext[1]) + 1)
    code = gi0[:, 0] + s1 * gi0[:, 1] + s2 * gi0[:, 2]
    vals = DIRS @ np.array([1, s1, s2], np.int64)
    order = np.argsort(vals)
    return code, vals[order], order


def _dirs_of(diff: np.ndarray, sv: np.ndarray, order: np.ndarray) -> np.ndarray:
    """Direction number (0..17) of each code difference, -1 where it is not a 6+12 bond."""
    j = np.minimum(np.searchsorted(sv, diff), sv.shape[0] - 1)
    return np.where(sv[j] == diff, order[j], -1)


_PLAN_ROWS = 1 << 16  # particles per chunk of the position check
_SEED1 = np.uint64(0x243F6A8885A308D3)
_SEED2 = np.uint64(0x13198A2E03707344)
_NOT_LATTICE = "stencil path: a CSR entry is not a 6+12 lattice bond"


def _chunks(n: int, size: int):
    """(a, b) ranges of at most ``size`` covering [0, n)."""
    return ((a, min(n, a + size)) for a in range(0, n, size))


def _class_keys(gi0, ext, code, sv, order, indptr, nbr, kn, ks):
    """Per particle: two independent 64-bit hashes of its (direction, kn, ks) bond set, and a flag
    for particles that do not bond to exactly their in-box grid neighbours (or have NaN stiffness).

    The hash of a particle is the (wrapping) sum of the hashes of its entries' (direction, kn bits,
    ks bits): a direction occurs at most once per row, so two particles get the same sum when
    they have the same 18 stiffness pairs and presences (bonds to exactly the in-box neighbours:
    present ones are in the box, so it is enough that the row has as many distinct bonds as
    in-box directions). One compiled pass (``setup_kernels.stencil_class_keys``). Raises
    ValueError if an entry is not a 6+12 bond or a row repeats one.
    """
    from dlsm_plugin.bonds.dlsm.hashing import WORD_MULTIPLIERS
    from dlsm_plugin.bonds.dlsm.setup_kernels import stencil_class_keys

    n = gi0.shape[0]
    if n and int(np.diff(indptr).max()) > 18:  # > 18 entries: one repeats or is no lattice bond
        raise ValueError(_NOT_LATTICE)
    h, h2, flag = stencil_class_keys(
        np.ascontiguousarray(gi0, np.int64),
        np.asarray(ext, np.int64),
        np.ascontiguousarray(code, np.int64),
        np.ascontiguousarray(sv, np.int64),
        np.ascontiguousarray(order, np.int64),
        np.ascontiguousarray(indptr, np.int64),
        np.ascontiguousarray(nbr),
        np.ascontiguousarray(kn),
        np.ascontiguousarray(ks),
        WORD_MULTIPLIERS,
        _SEED1,
        _SEED2,
    )
    if np.any(flag == 2):
        raise ValueError(_NOT_LATTICE)
    return h, h2, flag == 1


def _class_rows(reps, code, sv, order, indptr, nbr, kn, ks) -> np.ndarray:
    """(m, 54) rows kn(18), ks(18), presence(18) of the particles ``reps``."""
    m = reps.shape[0]
    out = np.zeros((m, 54))
    cnt = indptr[reps + 1] - indptr[reps]
    off = np.cumsum(cnt) - cnt
    e = np.repeat(indptr[reps] - off, cnt) + np.arange(int(cnt.sum()))
    r = np.repeat(np.arange(m), cnt)
    k = _dirs_of(code[nbr[e]] - code[reps[r]], sv, order)
    out[r, k] = np.asarray(kn[e], np.float64)
    out[r, 18 + k] = np.asarray(ks[e], np.float64)
    out[r, 36 + k] = 1.0
    return out


def _class_constants(rows: np.ndarray, d: float) -> np.ndarray:
    """(ncls, 54) kn/ks/presence rows -> (ncls, NCONST) kernel constants."""
    m = rows.shape[0]
    C = np.zeros((m, NCONST))
    C[:, C_KN : C_KN + 18] = rows[:, 0:18]
    C[:, C_K : C_K + 18] = rows[:, 18:36] * (d * d / 4.0)
    pres = rows[:, 36:54]
    x = DIRS.astype(np.float64) * d
    A = np.einsum("ck,ka,kb->cab", pres, x, x)
    S = pres @ x
    with np.errstate(divide="ignore", invalid="ignore"):
        Ai = np.linalg.inv(np.where(np.abs(np.linalg.det(A))[:, None, None] > 0, A, np.nan))
    C[:, C_AI : C_AI + 6] = np.stack(
        [Ai[:, 0, 0], Ai[:, 1, 1], Ai[:, 2, 2], Ai[:, 1, 2], Ai[:, 0, 2], Ai[:, 0, 1]], axis=1
    )
    C[:, C_S : C_S + 3] = S
    return C


@dataclass
class StencilPlan:
    """A box lattice on a padded grid; see :func:`stencil_plan`."""

    nx: int
    ny: int
    nz: int
    nxp: int  # row stride (>= nx + 2)
    m: int  # row length of the (k, m) grid field arrays
    d: float
    idx: np.ndarray  # (n,) int64 flat grid cell of every particle (caller order)
    C: np.ndarray  # (ncls, NCONST) class constants
    rcls: np.ndarray  # (nz+2, ny+2) class of the vectorized span of each grid row
    rspan: np.ndarray  # (nz+2, ny+2, 2) that span [lo, hi] of columns (lo > hi: none); the rest runs scalar
    pcls: np.ndarray  # (nz+2, ny+2, nxp) int32 class of every grid cell (x-ends, mixed rows)
    slabs: np.ndarray  # (t+1,) z-plane ranges of the per-thread wavefronts
    ER: np.ndarray  # (t, 6, 3 pl) strain rings (3 planes)
    FR: np.ndarray  # (t, 3, 3 pl) normal-force rings
    QR: np.ndarray  # (t, 9, 3 pl) Q rings
    # one-sided shear shares (hybrid formulation), sorted by z-plane: entries lptr[k]:lptr[k+1]
    # ((nz+3,)) are in plane k, at cell lcell (within the plane), S_i += lC eps_i, A_i^-1 = lA
    lptr: np.ndarray
    lcell: np.ndarray
    lC: np.ndarray
    lA: np.ndarray

    @property
    def n(self) -> int:
        return self.idx.shape[0]

    @property
    def shape(self) -> tuple[int, int, int]:
        """Padded grid (nz+2, ny+2, nxp)."""
        return (self.nz + 2, self.ny + 2, self.nxp)

    def field(self, rows: int = 3) -> np.ndarray:
        """A zeroed (rows, m) grid field."""
        return np.zeros((rows, self.m))

    def to_grid(self, a: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """(n, 3) or flat (3n,) particle array (caller order) -> (3, m) grid field (ghosts 0)."""
        a2 = np.ascontiguousarray(np.asarray(a, np.float64).reshape(self.n, -1))
        G = self.field(a2.shape[1]) if out is None else out
        scatter_to_grid(a2, self.idx, G)
        return G

    def from_grid(self, G: np.ndarray) -> np.ndarray:
        """(k, m) grid field -> (n, k) particle array (caller order)."""
        out = np.empty((self.n, G.shape[0]))
        gather_from_grid(G, self.idx, out)
        return out

    def force(self, U: np.ndarray, F: np.ndarray) -> None:
        """F = -K U on grid fields (3, m)."""
        stencil_force(
            U,
            F,
            self.nx,
            self.ny,
            self.nz,
            self.nxp,
            self.d,
            self.C,
            self.rcls,
            self.rspan,
            self.pcls,
            self.slabs,
            self.ER,
            self.FR,
            self.QR,
            self.lptr,
            self.lcell,
            self.lC,
            self.lA,
        )

    def strain_at(self, U: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """(k, 6) strain (xx, yy, zz, yz, xz, xy) of the grid field U at the grid cells ``cells``
        (pass A of the stencil at those points only)."""
        cells = np.ascontiguousarray(cells, np.uint64)
        k = cells.shape[0]
        E = np.zeros((1, 6, k))
        FN = np.zeros((1, 3, k))
        strain_points(U, cells, self.ny, self.nxp, self.d, self.C, self.pcls, E, FN)
        return E[0].T.copy()

    def internal_force(self, u: np.ndarray, f: np.ndarray) -> None:
        """Region-style call: flat u (caller order) -> flat f (converts both ways; for tests)."""
        U = self.to_grid(u)
        F = self.field(3)
        self.force(U, F)
        f.reshape(self.n, 3)[:] = self.from_grid(F)


def stencil_plan(
    X, grid_index, indptr, nbr, kn, ks, diameter, n_threads: int | None = None, vol=None, one_sided=None
) -> StencilPlan:
    """Build the stencil plan of a box-aligned 6+12 lattice from its CSR arrays.

    ``kn``/``ks`` are the per-entry stiffnesses of the CSR path (e.g. ParticleRegion.kn/ks) and
    ``vol`` the per-particle volumetric stiffness (ParticleRegion.vol_stiffness; None: zeros),
    ``one_sided`` the hybrid's one-sided shear shares (ParticleRegion.one_sided: particle, kappa,
    dx); they are taken over as they are. Rows whose x-interior mixes bond classes (the hybrid's
    volumetric particles beside box edges) run scalar, each particle with its own class. Raises ValueError if the particles do not fill a box of
    the grid, the lattice is rotated, or the bonds are not the complete 6+12 set of the box.
    """
    X = np.asarray(X, np.float64)
    gi = np.ascontiguousarray(np.asarray(grid_index, np.int64))
    n = gi.shape[0]
    d = float(diameter)
    from dlsm_plugin.lattice.kernels import index_bounds

    lo, top = index_bounds(gi) if n else (np.zeros(3, np.int64), np.full(3, -1, np.int64))
    ext = top - lo + 1
    nx, ny, nz = (int(v) for v in ext)
    if n != nx * ny * nz:
        raise ValueError(f"stencil path: {n} particles do not fill the {nx}x{ny}x{nz} grid box")
    gi0 = gi - lo
    x0 = X[np.argmin(np.einsum("ij,j->i", gi0, np.array([1, 1 << 20, 1 << 40])))]
    dev = max((float(np.abs(X[a:b] - (x0 + gi0[a:b] * d)).max()) for a, b in _chunks(n, _PLAN_ROWS)), default=0.0)
    if dev > 1e-9 * d * max(nx, ny, nz):
        raise ValueError(f"stencil path: positions are not an axis-aligned grid of spacing d (dev {dev:g})")
    indptr = np.asarray(indptr, np.int64)
    nbr = np.asarray(nbr)
    kn = np.asarray(kn)
    ks = np.asarray(ks)
    code, sv, order = _dir_codes(gi0, ext)
    h, h2, bad_p = _class_keys(gi0, ext, code, sv, order, indptr, nbr, kn, ks)
    # classes: particles with equal hash; a second, independent hash must agree within each
    srt = np.sort(h)
    uh = srt[np.concatenate([[True], srt[1:] != srt[:-1]])]
    cls = np.searchsorted(uh, h).astype(np.int64)
    reps = np.empty(uh.shape[0], np.int64)
    reps[cls] = np.arange(n)  # one particle of each class
    if not np.array_equal(h2, h2[reps][cls]):  # pragma: no cover
        raise RuntimeError("stencil path: bond-class hash collision")
    rows = _class_rows(reps, code, sv, order, indptr, nbr, kn, ks)
    bad_list = np.flatnonzero(bad_p)
    if bad_list.size:
        bad = int(bad_list[0])
        raise ValueError(
            f"stencil path: particle {bad} at {X[bad]} has bonds the box stencil cannot "
            "represent (joints, holes or mixed stiffnesses along a row)"
        )
    C = _class_constants(rows, d)
    cv = np.zeros(n) if vol is None else np.asarray(vol, np.float64)
    C[:, C_CV] = cv[reps]
    if not np.array_equal(cv, cv[reps][cls]):
        raise ValueError("stencil path: the volumetric stiffness is not a function of the bond class")
    if not np.all(np.isfinite(C)):
        raise ValueError("stencil path: a particle has too few bonds for a strain fit")
    nxp = nx + 2
    nxp += (-nxp) % 4
    ny2, nz2 = ny + 2, nz + 2
    pos = gi0 + 1  # padded coordinates
    idx = (pos[:, 2] * ny2 + pos[:, 1]) * nxp + pos[:, 0]
    m = soa_stride(nz2 * ny2 * nxp)
    grid_cls = np.zeros((nz2, ny2, nxp), np.int32)
    grid_cls[pos[:, 2], pos[:, 1], pos[:, 0]] = cls
    rcls, rspan = _row_spans(grid_cls, nx)
    pl = ny2 * nxp
    t = numba.config.NUMBA_NUM_THREADS if n_threads is None else int(n_threads)
    t = max(1, min(t, nz))
    slabs = np.round(np.linspace(1, nz + 1, t + 1)).astype(np.int64)
    r = soa_stride(3 * pl)
    return StencilPlan(
        nx=nx,
        ny=ny,
        nz=nz,
        nxp=nxp,
        m=m,
        d=d,
        idx=idx.astype(np.int64),
        C=C,
        rcls=rcls,
        rspan=rspan,
        pcls=grid_cls,
        slabs=slabs,
        ER=np.zeros((t, 6, r)),
        FR=np.zeros((t, 3, r)),
        QR=np.zeros((t, 9, r)),
        **_one_sided_lists(one_sided, pos, nz2, nxp, C, cls),
    )


def _row_spans(grid_cls: np.ndarray, nx: int) -> tuple[np.ndarray, np.ndarray]:
    """Per grid row: the class of its middle particle and the widest span [lo, hi] of columns
    around it with that class, excluding the two x-ends (the hybrid's volumetric particles beside
    box edges give rows whose ends differ over a few particles; those run scalar)."""
    nz2, ny2 = grid_cls.shape[:2]
    rcls = np.zeros((nz2, ny2), np.int64)
    rspan = np.zeros((nz2, ny2, 2), np.int64)
    rspan[:, :, 0] = 1
    if nx < 3:
        return rcls, rspan
    seg = grid_cls[1:-1, 1:-1, 2:nx]  # columns 2..nx-1
    mid = (nx - 2) // 2
    c = seg[:, :, mid]
    eq = seg == c[:, :, None]
    left = np.cumprod(eq[:, :, mid::-1], axis=2).sum(axis=2)  # equal columns from mid leftwards
    right = np.cumprod(eq[:, :, mid:], axis=2).sum(axis=2)
    rcls[1:-1, 1:-1] = c
    rspan[1:-1, 1:-1, 0] = 2 + mid - left + 1
    rspan[1:-1, 1:-1, 1] = 2 + mid + right - 1
    return rcls, rspan


def _one_sided_lists(one_sided, pos, nz2, nxp, C, cls) -> dict:
    """The plan's one-sided arrays (lptr, lcell, lC, lA) from (particle, kappa, dx), sorted by plane
    (A^-1 from the constants ``C`` of each particle's class ``cls``)."""
    if one_sided is None or len(one_sided[0]) == 0:
        z = np.zeros(0, np.int64)
        return {
            "lptr": np.zeros(nz2 + 1, np.int64),
            "lcell": z.astype(np.uint64),
            "lC": np.zeros((0, 36)),
            "lA": np.zeros((0, 6)),
        }
    from dlsm_plugin.bonds.dlsm.formulation import one_sided_matrices

    parts, Cm = one_sided_matrices(*one_sided)
    p = pos[parts]
    order = np.argsort(p[:, 2], kind="stable")
    parts, Cm, p = parts[order], Cm[order], p[order]
    return {
        "lptr": np.searchsorted(p[:, 2], np.arange(nz2 + 1)).astype(np.int64),
        "lcell": (p[:, 1] * nxp + p[:, 0]).astype(np.uint64),
        "lC": np.ascontiguousarray(Cm),
        "lA": np.ascontiguousarray(C[cls[parts]][:, C_AI : C_AI + 6]),
    }


def stencil_plan_from_region(region, n_threads: int | None = None) -> StencilPlan:
    """Stencil plan of a :class:`~dlsm_plugin.regions.particles.ParticleRegion` (box, no joints/ghosts;
    the hybrid's one-sided shear shares included)."""
    if getattr(region, "pairs", None) is not None and region.pairs.i.size:
        raise ValueError("stencil path: the region has joint bonds; use the CSR path")
    if getattr(region, "n_owned", region.n_particles) != region.n_particles:
        raise ValueError("stencil path: the region has periodic ghosts; use the CSR path")
    lat = region.lattice
    return stencil_plan(
        region.X,
        lat.grid_index,
        region.indptr,
        region.nbr,
        region.kn,
        region.ks,
        lat.diameter,
        n_threads=n_threads,
        vol=getattr(region, "vol_stiffness", None),
        one_sided=getattr(region, "one_sided", None),
    )


__all__ = ["StencilPlan", "stencil_force", "stencil_plan", "stencil_plan_from_region"]
