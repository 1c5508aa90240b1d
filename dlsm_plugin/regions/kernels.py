"""Numba kernels of the critical-step bound (:mod:`dlsm_plugin.regions.critical_step`). Plain arrays
in, no defaults, no checks.

The bound (docs/theory.md, "A cheap, safe bound on the critical step"): the stiffness K is bounded
above, in the order of quadratic forms, by a block-diagonal D (one 3 x 3 block per particle), so
lambda_max(M^-1 K) <= max_p lambda_max(D_p) / m_p. Every positive term of the energy is a square
c (sum_q g_q . u_q)^2 over a few particles q; Cauchy-Schwarz with weights s_q > 0,

    (sum_q a_q)^2 <= (sum_q s_q) (sum_q a_q^2 / s_q),

splits it into one piece per particle. With s_q = |g_q| / m_q the mass cancels:
R_p = D_p / m_p = sum over the terms t at p of (sum_q |g_q| / m_q) (c_t / |g_p|) g_p g_p^T.

Two passes, each a serial loop over particles [lo, hi):

* ``_star_terms``: per particle i from its own row (and A_i^-1, Voigt xx,yy,zz,yz,xz,xy): the Hessian
  C_i (6 x 6, in the strain's independent components; a row of C only for the particles that
  have a positive strain term, ``crow``) of its strain energy Phi_i(eps_i) (its shares
  (ks l^2 / 4) |P eps_i n|^2 of the bonds with ks > 0, its one-sided shares with kappa > 0, and
  1/2 cv_i (tr eps_i)^2), and the weight sum S_i of Phi_i's pieces (its neighbours and itself);
* ``_particle_bounds``: per particle p from its own row and its neighbours' pass-1 data: R_p from
  its normal springs, the pieces at p of its neighbours' Phi_j and of its own, and its joint pair
  bonds, restricted to its free dofs; out[p] = lambda_max(R_p).

Terms with a negative coefficient (the paper's ks < 0) are left out: they lower K.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dlsm_plugin import workers

# plain IEEE arithmetic (no fastmath reassociation): the bound must not depend on the compiler's
# choices; the kernels release the GIL and run over chunks on workers' threads
_OPTS = dict(cache=True, nogil=True)
_INLINE = dict(cache=True, inline="always")

#: Voigt pairs (p, q) of the strain components xx, yy, zz, yz, xz, xy
_VP = np.array([0, 1, 2, 1, 0, 0], np.int64)
_VQ = np.array([0, 1, 2, 2, 2, 1], np.int64)


@njit(**_INLINE)
def _lmax3(a00, a11, a22, a12, a02, a01):  # pragma: no cover - compiled
    """Largest eigenvalue of a symmetric 3 x 3 matrix (closed form), never below its largest
    diagonal entry."""
    dmax = max(a00, a11, a22)
    p1 = a01 * a01 + a02 * a02 + a12 * a12
    if p1 == 0.0:
        return dmax
    q = (a00 + a11 + a22) / 3.0
    b00 = a00 - q
    b11 = a11 - q
    b22 = a22 - q
    p = math.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * p1) / 6.0)
    if p == 0.0:
        return dmax
    det = b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02)
    r = det / (2.0 * p * p * p)
    r = min(1.0, max(-1.0, r))
    lam = q + 2.0 * p * math.cos(math.acos(r) / 3.0)
    return max(lam, dmax)


@njit(**_INLINE)
def _fit_vector(Ainv, i, x0, x1, x2):  # pragma: no cover - compiled
    """A_i^-1 x (A_i^-1 stored as xx, yy, zz, yz, xz, xy)."""
    return (
        Ainv[i, 0] * x0 + Ainv[i, 5] * x1 + Ainv[i, 4] * x2,
        Ainv[i, 5] * x0 + Ainv[i, 1] * x1 + Ainv[i, 3] * x2,
        Ainv[i, 4] * x0 + Ainv[i, 3] * x1 + Ainv[i, 2] * x2,
    )


@njit(**_OPTS)
def _star_terms(X, indptr, nbr, ks, cv, op, okappa, odx, Ainv, crow, C, S, lo, hi):  # pragma: no cover
    """Pass 1 (see the module docstring; A_i^-1 given, the force kernels' ``inverse_fit_matrices``).
    For [lo, hi): C[crow[i]] (36) the Hessian of Phi_i where crow[i] >= 0 (a particle with a
    positive term has a row), S_i = 1 where Phi_i has a positive term, else 0 (its pieces are
    then skipped)."""
    L = np.zeros((3, 6))
    for i in range(lo, hi):
        S[i] = 0.0
        r = crow[i]
        if r < 0:
            continue
        for k in range(36):
            C[r, k] = 0.0
        e0 = indptr[i]
        e1 = indptr[i + 1]
        if e1 == e0 or not Ainv[i, 0] > 0.0:
            continue  # no strain fit (refused for owned particles when the region is built)
        xi0 = X[i, 0]
        xi1 = X[i, 1]
        xi2 = X[i, 2]
        # Hessian of Phi_i in the independent strain components e (eps_pq = eps_qp = e_k)
        anyterm = cv[i] > 0.0
        nt = e1 - e0 + op[i + 1] - op[i]
        for t in range(nt):
            if t < e1 - e0:
                e = e0 + t
                coef = float(ks[e])
                j = nbr[e]
                d0 = X[j, 0] - xi0
                d1 = X[j, 1] - xi1
                d2 = X[j, 2] - xi2
            else:
                o = op[i] + t - (e1 - e0)
                coef = okappa[o]
                d0 = odx[o, 0]
                d1 = odx[o, 1]
                d2 = odx[o, 2]
            if not coef > 0.0:
                continue
            anyterm = True
            # (coef l^2 / 4) |P eps n|^2 = (coef / 4) |P eps dx|^2: Hessian (coef / 2) L^T L with
            # L e = P eps dx (P = I - n n)
            l2 = d0 * d0 + d1 * d1 + d2 * d2
            dd = (d0, d1, d2)
            for a in range(3):
                for k in range(6):
                    p = _VP[k]
                    q = _VQ[k]
                    Pap = (1.0 if a == p else 0.0) - dd[a] * dd[p] / l2
                    if p == q:
                        L[a, k] = Pap * dd[p]
                    else:
                        Paq = (1.0 if a == q else 0.0) - dd[a] * dd[q] / l2
                        L[a, k] = Pap * dd[q] + Paq * dd[p]
            h = 0.5 * coef
            for k in range(6):
                for m in range(k, 6):
                    s = L[0, k] * L[0, m] + L[1, k] * L[1, m] + L[2, k] * L[2, m]
                    C[r, 6 * k + m] += h * s
        if not anyterm:
            continue
        for k in range(6):
            for m in range(k + 1, 6):
                C[r, 6 * m + k] = C[r, 6 * k + m]
        c = cv[i]
        if c > 0.0:
            for k in range(3):
                for m in range(3):
                    C[r, 6 * k + m] += c
        S[i] = 1.0  # Phi_i has a positive term: its weight sum comes from piece_sums


def star_terms(X, indptr, nbr, ks, cv, op, okappa, odx, Ainv, crow, C, S, n):
    """Pass 1 over particles [0, n) (threads)."""
    workers.run_items(_star_terms, n, X, indptr, nbr, ks, cv, op, okappa, odx, Ainv, crow, C, S)


@njit(**_OPTS)
def _piece_sums(X, indptr, nbr, Ainv, w, has, idx, S, lo, hi):  # pragma: no cover - compiled
    """S_i = sum_j |b_ij| w_j + |beta_i| w_i (b_ij = A_i^-1 dx_ij, beta_i = -sum_j b_ij): the weight
    sum of Phi_i's pieces, where ``has[i]`` (Phi_i has a positive term), else 0; for the
    particles i = idx[lo:hi]."""
    for t in range(lo, hi):
        i = idx[t]
        S[i] = 0.0
        if not has[i] > 0.0:
            continue
        xi0 = X[i, 0]
        xi1 = X[i, 1]
        xi2 = X[i, 2]
        s = 0.0
        g0 = g1 = g2 = 0.0
        for e in range(indptr[i], indptr[i + 1]):
            j = nbr[e]
            x0 = X[j, 0] - xi0
            x1 = X[j, 1] - xi1
            x2 = X[j, 2] - xi2
            b0, b1, b2 = _fit_vector(Ainv, i, x0, x1, x2)
            s += math.sqrt(b0 * b0 + b1 * b1 + b2 * b2) * w[j]
            g0 += b0
            g1 += b1
            g2 += b2
        S[i] = s + math.sqrt(g0 * g0 + g1 * g1 + g2 * g2) * w[i]


def piece_sums(X, indptr, nbr, Ainv, w, has, idx, S):
    """:func:`_piece_sums` over the particles ``idx`` (threads)."""
    workers.run_items(_piece_sums, idx.shape[0], X, indptr, nbr, Ainv, w, has, idx, S)


@njit(**_INLINE)
def _piece(C, j, b0, b1, b2):  # pragma: no cover - compiled
    """V(b)^T C_j V(b) as (xx, yy, zz, yz, xz, xy); V(b) u = sym(u (x) b) in the independent strain
    components (V[:, 0] = (b0, 0, 0, 0, b2/2, b1/2), V[:, 1] = (0, b1, 0, b2/2, 0, b0/2),
    V[:, 2] = (0, 0, b2, b1/2, b0/2, 0))."""
    h0 = 0.5 * b0
    h1 = 0.5 * b1
    h2 = 0.5 * b2
    r00 = r11 = r22 = r12 = r02 = r01 = 0.0
    for k in range(6):
        c0 = C[j, 6 * k] * b0 + C[j, 6 * k + 4] * h2 + C[j, 6 * k + 5] * h1  # (C V)[k, 0]
        c1 = C[j, 6 * k + 1] * b1 + C[j, 6 * k + 3] * h2 + C[j, 6 * k + 5] * h0
        c2 = C[j, 6 * k + 2] * b2 + C[j, 6 * k + 3] * h1 + C[j, 6 * k + 4] * h0
        if k == 0:
            v0, v1, v2 = b0, 0.0, 0.0
        elif k == 1:
            v0, v1, v2 = 0.0, b1, 0.0
        elif k == 2:
            v0, v1, v2 = 0.0, 0.0, b2
        elif k == 3:
            v0, v1, v2 = 0.0, h2, h1
        elif k == 4:
            v0, v1, v2 = h2, 0.0, h0
        else:
            v0, v1, v2 = h1, h0, 0.0
        r00 += v0 * c0
        r11 += v1 * c1
        r22 += v2 * c2
        r12 += v1 * c2
        r02 += v0 * c2
        r01 += v0 * c1
    return r00, r11, r22, r12, r02, r01


@njit(**_INLINE)
def _add_piece(r0, r1, r2, r3, r4, r5, C, row, b0, b1, b2, s):  # pragma: no cover - compiled
    """r + (s / |b|) V(b)^T C_row V(b): a piece with weight |b| w of a strain term whose weight
    sum is s (nothing for b = 0)."""
    nb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
    if not nb > 0.0:
        return r0, r1, r2, r3, r4, r5
    q = s / nb
    t0, t1, t2, t3, t4, t5 = _piece(C, row, b0, b1, b2)
    return r0 + q * t0, r1 + q * t1, r2 + q * t2, r3 + q * t3, r4 + q * t4, r5 + q * t5


@njit(**_INLINE)
def _spring(r0, r1, r2, r3, r4, r5, k, wsum, x0, x1, x2):  # pragma: no cover - compiled
    """r + the normal spring's block k (w_p + w_j) n n / |dx|^2 of a bond dx = X_j - X_p
    (1/2 kn (du . n)^2: pieces n . u_p and n . u_j)."""
    c = k * wsum / (x0 * x0 + x1 * x1 + x2 * x2)
    return r0 + c * x0 * x0, r1 + c * x1 * x1, r2 + c * x2 * x2, r3 + c * x1 * x2, r4 + c * x0 * x2, r5 + c * x0 * x1


@njit(**_INLINE)
def _spring_block(X, indptr, nbr, kn, w, S, p, wp):  # pragma: no cover - compiled
    """(p's normal springs' part of R_p m_p w_p (xx, yy, zz, yz, xz, xy), whether a neighbour's
    strain term has a piece at p)."""
    r0 = r1 = r2 = r3 = r4 = r5 = 0.0
    pieces = False
    xp0 = X[p, 0]
    xp1 = X[p, 1]
    xp2 = X[p, 2]
    for e in range(indptr[p], indptr[p + 1]):
        j = nbr[e]
        k = float(kn[e])
        pieces |= S[j] > 0.0
        if k > 0.0:
            r0, r1, r2, r3, r4, r5 = _spring(
                r0, r1, r2, r3, r4, r5, k, wp + w[j], X[j, 0] - xp0, X[j, 1] - xp1, X[j, 2] - xp2
            )
    return r0, r1, r2, r3, r4, r5, pieces


@njit(**_INLINE)
def _full_block(X, indptr, nbr, kn, w, Ainv, crow, C, S, p, wp, own):  # pragma: no cover - compiled
    """R_p m_p w_p of p's normal springs and the strain pieces at p: its neighbours' Phi_j (b =
    A_j^-1 (X_p - X_j)) and, where ``own``, its own Phi_p's (beta_p = -sum_j b_pj)."""
    xp0 = X[p, 0]
    xp1 = X[p, 1]
    xp2 = X[p, 2]
    r0 = r1 = r2 = r3 = r4 = r5 = 0.0
    g0 = g1 = g2 = 0.0
    for e in range(indptr[p], indptr[p + 1]):
        j = nbr[e]
        x0 = X[j, 0] - xp0
        x1 = X[j, 1] - xp1
        x2 = X[j, 2] - xp2
        k = float(kn[e])
        if k > 0.0:
            r0, r1, r2, r3, r4, r5 = _spring(r0, r1, r2, r3, r4, r5, k, wp + w[j], x0, x1, x2)
        if S[j] > 0.0:
            b0, b1, b2 = _fit_vector(Ainv, j, -x0, -x1, -x2)
            r0, r1, r2, r3, r4, r5 = _add_piece(r0, r1, r2, r3, r4, r5, C, crow[j], b0, b1, b2, S[j])
        if own:
            c0, c1, c2 = _fit_vector(Ainv, p, x0, x1, x2)
            g0 -= c0
            g1 -= c1
            g2 -= c2
    if own:
        r0, r1, r2, r3, r4, r5 = _add_piece(r0, r1, r2, r3, r4, r5, C, crow[p], g0, g1, g2, S[p])
    return r0, r1, r2, r3, r4, r5


@njit(**_OPTS)
def _particle_bounds(
    X, indptr, nbr, kn, pp, pj, pn, pkn, pks, inv_m, w, free3, Ainv, crow, C, S, idx, out, lo, hi
):  # pragma: no cover - compiled
    """Pass 2 (see the module docstring): out[p] = lambda_max of R_p on p's free dofs [1/s^2], for
    the particles p = idx[lo:hi]."""
    for t in range(lo, hi):
        p = idx[t]
        ip = inv_m[p]
        wp = w[p]
        out[p] = 0.0
        if ip == 0.0 or not wp > 0.0:
            continue  # every dof held
        f = ip / wp  # a piece's factor 1 / (m_p w_p)
        # R_p m_p w_p, accumulated in (xx, yy, zz, yz, xz, xy): the springs alone in a tight
        # loop (the bulk); where a strain term has a piece at p, the whole sum again in the
        # order of the entries (each neighbour's piece after its spring)
        own = S[p] > 0.0
        r0, r1, r2, r3, r4, r5, pieces = _spring_block(X, indptr, nbr, kn, w, S, p, wp)
        if own or pieces:
            r0, r1, r2, r3, r4, r5 = _full_block(X, indptr, nbr, kn, w, Ainv, crow, C, S, p, wp, own)
        for m in range(pp[p], pp[p + 1]):  # joint pair bonds: du^T (kn n n + ks (I - n n)) du / 2
            c = wp + w[pj[m]]
            a = max(pkn[m], 0.0) * c
            sh = max(pks[m], 0.0) * c
            n0 = pn[m, 0]
            n1 = pn[m, 1]
            n2 = pn[m, 2]
            r0 += sh + (a - sh) * n0 * n0
            r1 += sh + (a - sh) * n1 * n1
            r2 += sh + (a - sh) * n2 * n2
            r3 += (a - sh) * n1 * n2
            r4 += (a - sh) * n0 * n2
            r5 += (a - sh) * n0 * n1
        # held dofs leave the block (u_p has no component there)
        if not free3[p, 0]:
            r0 = r4 = r5 = 0.0
        if not free3[p, 1]:
            r1 = r3 = r5 = 0.0
        if not free3[p, 2]:
            r2 = r3 = r4 = 0.0
        out[p] = f * _lmax3(r0, r1, r2, r3, r4, r5)


def particle_bounds(X, indptr, nbr, kn, pp, pj, pn, pkn, pks, inv_m, w, free3, Ainv, crow, C, S, idx, out):
    """Pass 2 over the particles ``idx`` (threads)."""
    workers.run_items(
        _particle_bounds,
        idx.shape[0],
        X,
        indptr,
        nbr,
        kn,
        pp,
        pj,
        pn,
        pkn,
        pks,
        inv_m,
        w,
        free3,
        Ainv,
        crow,
        C,
        S,
        idx,
        out,
    )


@njit(**_OPTS)
def spread(indptr, nbr, ghost_master, n_local, idx, out):  # pragma: no cover - compiled
    """out[i] = True for the particles ``idx`` and every particle in their rows (a periodic image
    as its master: bonds are symmetric, so these are the particles whose rows hold one of ``idx``
    or one of its images)."""
    for t in range(idx.shape[0]):
        q = idx[t]
        out[q] = True
        for e in range(indptr[q], indptr[q + 1]):
            j = nbr[e]
            out[ghost_master[j - n_local] if j >= n_local else j] = True


__all__ = ["particle_bounds", "piece_sums", "spread", "star_terms"]
