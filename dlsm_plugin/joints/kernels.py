"""Numba kernels of the joint pair bonds (virtual joint plane, paper Eqs 5-6).

:func:`pair_forces` is the linear law's; :func:`joint_plane_forces` that of the built-in laws with
state (Barton-Bandis closure, Coulomb slip, docs/theory.md "Joint laws with state"). Numba options
from :mod:`dlsm_plugin.bonds.jit` for the linear kernel; the stateful one is compiled without
fast-math (its parameters use inf for "no limit", which fast-math may assume away). Imported only
when a region with joints steps.
"""

from __future__ import annotations

import math

from numba import njit

from dlsm_plugin.bonds.jit import CHUNK as _CHUNK

#: state columns of :func:`joint_plane_forces` (docs/theory.md); the first nine are the ones every
#: joint kernel keeps (:data:`dlsm_plugin.joints.stateful.STATE_COLUMNS`)
CLOSURE, SLIP, NORMAL, SHEAR, DISSIPATED, BROKEN, PATH, CLOSURE0, SHEAR0 = 0, 1, 4, 5, 8, 9, 10, 11, 12
N_COLUMNS = 15
#: parameter columns of :func:`joint_plane_forces`: kn, max_closure, tensile_strength, ks,
#: tan(friction angle), cohesion, tan(dilation angle) (inf: no limit)
KN, MAX_CLOSURE, TENSILE, KS, TAN_PHI, COHESION, TAN_PSI = 0, 1, 2, 3, 4, 5, 6
N_PARAMS = 7

_STATEFUL = dict(cache=True, nogil=True, error_model="numpy")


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


@njit(**_STATEFUL)
def series_stress(c, kn, dm, r):
    """Compressive stress (Pa) of a joint (Barton-Bandis, kn, max_closure dm; dm = inf: linear) in
    series with a rock layer of compliance r (m/Pa) at the bond closure c >= 0 (m) (JP-2): the root
    of c = sigma dm / (kn dm + sigma) + sigma r, in the form without cancellation."""
    if math.isinf(dm):
        return c / (1.0 / kn + r)
    b = dm * (1.0 + r * kn) - c
    q = 4.0 * r * c * kn * dm
    root = math.sqrt(b * b + q)
    if b >= 0.0:
        return 2.0 * c * kn * dm / (b + root)
    return (root - b) / (2.0 * r)


@njit(**_STATEFUL)
def series_tangent(sigma, kn, dm, r):
    """d sigma / d c of :func:`series_stress` at the stress sigma >= 0: 1 / (d delta/d sigma + r)."""
    if math.isinf(dm):
        return 1.0 / (1.0 / kn + r)
    q = kn * dm + sigma
    return 1.0 / (dm * dm * kn / (q * q) + r)


@njit(**_STATEFUL)
def dilating_slip(tm, k, cohesion, tan_phi, tan_psi, ce, kn, dm, r, sigma):
    """(slip increment ds > 0, sigma after it) of a slipping joint that dilates (JP-4): the root of
    tm - k ds = cohesion + tan(phi) sigma(ce + tan(psi) ds), sigma(c) the series law (decreasing
    in ds, one root between 0 and (tm - cohesion - tan(phi) sigma) / k); Newton, kept in the
    bracket by bisection."""
    lo, hi = 0.0, (tm - cohesion - tan_phi * sigma) / k
    ds = hi
    for _ in range(60):
        sg = series_stress(ce + tan_psi * ds, kn, dm, r)
        g = tm - k * ds - cohesion - tan_phi * sg
        if g > 0.0:
            lo = ds
        else:
            hi = ds
        if abs(g) <= 1e-15 * tm or hi - lo <= 1e-16 * hi:
            return ds, sg
        step = g / (k + tan_phi * tan_psi * series_tangent(sg, kn, dm, r))
        nxt = ds + step
        ds = nxt if lo < nxt < hi else 0.5 * (lo + hi)
    return ds, series_stress(ce + tan_psi * ds, kn, dm, r)


@njit(**_STATEFUL)
def joint_plane_forces(u, pair_i, pair_j, normal, side, area, rock_n, rock_s, params, state, fref, f):
    """The built-in joint laws with state on their cut bonds (docs/theory.md, JP-1 ... JP-4).

    Per entry e (owner i, partner j, side = sign((x_j - x_i).n): the joint frame's + side):
    bond closure c = c0 - side du.n and shear w = w0 + side (du - (du.n) n) (c0, w0: the static
    bond displacements of the initial stress); normal stress sigma of the joint in series with
    the rock layer at c + tan(psi) s (s: the slip path, dilation), no tension past the tensile
    strength (then broken for good, T^2/(2 kn) dissipated); shear tau = k (w - slip) with
    k = 1/(1/ks + rock_s), returned to |tau| <= cohesion + sigma tan(phi) (the slip takes the
    excess; with dilation sigma and the slip increment are solved together, implicitly).
    Adds f_i += area (-side (sigma n) + side tau) - fref_e (fref: the force at u = 0, so the
    initial state is at rest) and keeps closure, slip, sigma, tau and the dissipation in
    ``state``; a second call at the same u changes nothing but round-off.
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
        s = side[e]
        st = state[e]
        p = params[e]
        kn = p[KN]
        dm = p[MAX_CLOSURE]
        tpsi = p[TAN_PSI]
        rn = rock_n[e]
        sigma_old = st[NORMAL]
        # normal (JP-2): the law's closure is the bond's minus the rock layer's, plus the dilation
        ce = st[CLOSURE0] - s * dn + tpsi * st[PATH]
        if ce >= 0.0:
            sigma = series_stress(ce, kn, dm, rn)
        elif st[BROKEN] != 0.0:
            sigma = 0.0
        else:
            sigma = ce / (1.0 / kn + rn)
            if -sigma > p[TENSILE]:  # breaks: the bond's stored tension is lost (JP-6)
                st[BROKEN] = 1.0
                if sigma_old < 0.0:
                    st[DISSIPATED] += 0.5 * sigma_old * ce
                sigma = 0.0
        # shear (JP-3): elastic trial, returned to the strength
        k = 1.0 / (1.0 / p[KS] + rock_s[e])
        w0 = st[SHEAR0] + s * (d0 - dn * n0)
        w1 = st[SHEAR0 + 1] + s * (d1 - dn * n1)
        w2 = st[SHEAR0 + 2] + s * (d2 - dn * n2)
        t0 = k * (w0 - st[SLIP])
        t1 = k * (w1 - st[SLIP + 1])
        t2 = k * (w2 - st[SLIP + 2])
        strength = p[COHESION] + sigma * p[TAN_PHI]
        if strength < 0.0:
            strength = 0.0
        tm = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
        if tm > strength:
            if tpsi > 0.0 and sigma > 0.0:  # dilation, under compression only (JP-4)
                sigma_slip = sigma
                ds, sigma = dilating_slip(tm, k, p[COHESION], p[TAN_PHI], tpsi, ce, kn, dm, rn, sigma)
                ce += tpsi * ds
                st[PATH] += ds
                # the work of lifting the normal stress over the dilation, stored (JP-6)
                st[DISSIPATED] -= 0.5 * (sigma_slip + sigma) * tpsi * ds
            else:
                ds = (tm - strength) / k  # the slip increment, along tau
            e0 = t0 / tm
            e1 = t1 / tm
            e2 = t2 / tm
            st[SLIP] += ds * e0
            st[SLIP + 1] += ds * e1
            st[SLIP + 2] += ds * e2
            tn = tm - k * ds  # = the strength
            # friction's work over the slip increment, tau at its two ends (JP-6)
            st[DISSIPATED] += 0.5 * ds * (st[SHEAR] * e0 + st[SHEAR + 1] * e1 + st[SHEAR + 2] * e2 + tn)
            t0 = tn * e0
            t1 = tn * e1
            t2 = tn * e2
        if ce >= 0.0:
            delta = sigma / kn if math.isinf(dm) else sigma * dm / (kn * dm + sigma)
        else:
            delta = ce if sigma == 0.0 else sigma / kn  # open (or broken), or in tension
        st[CLOSURE] = delta - tpsi * st[PATH]
        st[NORMAL] = sigma
        st[SHEAR] = t0
        st[SHEAR + 1] = t1
        st[SHEAR + 2] = t2
        a = area[e] * s
        fn = -a * sigma
        f[i, 0] += (fn * n0 + a * t0) - fref[e, 0]
        f[i, 1] += (fn * n1 + a * t1) - fref[e, 1]
        f[i, 2] += (fn * n2 + a * t2) - fref[e, 2]


__all__ = ["N_COLUMNS", "N_PARAMS", "dilating_slip", "joint_plane_forces", "pair_forces", "series_stress"]
