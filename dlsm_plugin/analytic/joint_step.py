"""One joint's ODE over one step of the characteristics solver, with the arriving waves known.

Over a step [0, h] the joint sees u(s) = a(s) - b(s) (right-going minus left-going arriving
particle velocity), sampled at s = 0, h/2, h and taken as the quadratic through them (JS-1):

    u(s) = c0 + c1 s + c2 s^2,   c0 = u0,  c1 = (4 um - 3 u0 - u1) / h,  c2 = 2 (u0 - 2 um + u1) / h^2.

Every joint law here is, branch by branch, one of two ODEs for a jump y (closure, shear jump):

* linear, y' = 2 u(s) - y / theta (theta = Z / (2 k), a linear spring; theta = inf: no stress).
  Solved exactly for the quadratic u with the phi functions phi_k(z) = sum_m z^m / (m + k)!
  (JS-2):
      y(s) = e^z y0 + 2 s (c0 phi_1(z) + c1 s phi_2(z) + 2 c2 s^2 phi_3(z)),   z = -s / theta,
  since int_0^s e^{-(s-r)/theta} r^k dr = k! s^(k+1) phi_(k+1)(z). It is stable for every theta.
* nonlinear, y' = 2 (u(s) - sigma(y) / Z) with sigma increasing: one step of the 3-stage Lobatto
  IIIC method (order 4, L-stable and stiffly accurate, nodes 0, 1/2, 1), whose stage equations
  are solved by Newton; sigma' > 0 makes them uniquely solvable (the method is algebraically
  stable) and the iterates are kept below the law's singular closure (JS-3).

Branch changes (a joint closing or opening, slip starting or ending) are located as the first
sign change of an event function on the branch's own solution (:func:`first_root`), and the step
restarts there on the new branch, so no step integrates across a kink of the law.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from scipy.optimize import brentq

__all__ = [
    "Quadratic",
    "ahead",
    "cached_phis",
    "first_root",
    "lobatto_step",
    "phis",
    "quadratic",
    "relax",
    "shift",
    "value",
]

Quadratic = tuple[float, float, float]  # (c0, c1, c2): u(s) = c0 + c1 s + c2 s^2


def quadratic(u0: float, um: float, u1: float, h: float) -> Quadratic:
    """The quadratic through (0, u0), (h/2, um), (h, u1) (JS-1)."""
    return (u0, (4.0 * um - 3.0 * u0 - u1) / h, 2.0 * (u0 - 2.0 * um + u1) / (h * h))


def shift(c: Quadratic, s0: float) -> Quadratic:
    """The same quadratic about s0: u(s0 + r) = c0' + c1' r + c2' r^2."""
    return (c[0] + s0 * (c[1] + s0 * c[2]), c[1] + 2.0 * s0 * c[2], c[2])


def value(c: Quadratic, s: float) -> float:
    return c[0] + s * (c[1] + s * c[2])


# Taylor coefficients of phi_1..phi_3 for |z| < 0.5 (18 terms: 0.5^18 / 18! ~ 6e-22)
_TAYLOR = 18


def phis(z: float) -> tuple[float, float, float, float]:
    """(e^z, phi_1(z), phi_2(z), phi_3(z)), accurate to round-off for every z <= 0."""
    if abs(z) < 0.5:
        p1 = p2 = p3 = 0.0
        term = 1.0  # z^m / m!
        for m in range(_TAYLOR):
            p1 += term / (m + 1)
            p2 += term / ((m + 1) * (m + 2))
            p3 += term / ((m + 1) * (m + 2) * (m + 3))
            term *= z / (m + 1)
        return math.exp(z), p1, p2, p3
    e = math.exp(z)
    p1 = (e - 1.0) / z
    p2 = (p1 - 1.0) / z
    p3 = (p2 - 0.5) / z
    return e, p1, p2, p3


def relax(y0: float, c: Quadratic, s: float, theta: float, cache: dict | None = None) -> float:
    """y(s) of y' = 2 u - y / theta, y(0) = y0, u = c about 0 (JS-2); theta = inf: y0 + 2 int u."""
    if s == 0.0:
        return y0
    if math.isinf(theta):
        return y0 + 2.0 * s * (c[0] + s * (c[1] / 2.0 + s * c[2] / 3.0))
    e, p1, p2, p3 = phis(-s / theta) if cache is None else cached_phis(cache, s, theta)
    return e * y0 + 2.0 * s * (c[0] * p1 + c[1] * s * p2 + 2.0 * c[2] * s * s * p3)


def first_root(g: Callable[[float], float], s0: float, s1: float, sign: float, samples: int = 2) -> float | None:
    """The first s in (s0, s1] where sign * g(s) turns negative (sign * g >= 0 at s0), found in the
    first of ``samples`` equal sub-intervals where it does, by Brent's method to 1e-15 of the
    interval; None if sign * g >= 0 at every sample point (an excursion between two sample
    points is not seen: its depth is O(h^2) of the jump's second derivative). Where g(s0) = 0
    (a branch just entered) the bracket starts at the first point s0 + (hi - s0) / 2^m with
    sign * g > 0."""
    lo = s0
    for i in range(1, samples + 1):
        hi = s1 if i == samples else s0 + (s1 - s0) * i / samples
        if sign * g(hi) < 0.0:
            if sign * g(lo) <= 0.0:
                if lo > s0:
                    return lo
                for m in range(1, 60):
                    r = s0 + (hi - s0) * 0.5**m
                    if r <= s0:
                        break
                    if sign * g(r) > 0.0:
                        lo = r
                        break
                else:
                    return None
                if lo == s0:
                    return None
            return float(brentq(g, lo, hi, xtol=1e-15 * max(s1 - s0, abs(s1)), rtol=1e-15))
        lo = hi
    return None


def ahead(c: Quadratic, L: float) -> float:
    """The sign of u just after s = 0 on a sub-step of length L: of u(1e-9 L) (so a round-off
    c0 at a root does not decide it), else of c0, c1, c2 in turn (0.0 if u vanishes)."""
    v = value(c, 1e-9 * L)
    if v != 0.0:
        return 1.0 if v > 0.0 else -1.0
    for v in c:
        if v != 0.0:
            return 1.0 if v > 0.0 else -1.0
    return 0.0


def cached_phis(cache: dict, s: float, theta: float) -> tuple[float, float, float, float]:
    """:func:`phis` of -s/theta through a small cache (the standard sub-steps repeat exactly)."""
    key = (s, theta)
    ph = cache.get(key)
    if ph is None:
        if len(cache) > 64:
            cache.clear()
        ph = cache[key] = phis(-s / theta)
    return ph


# Lobatto IIIC, 3 stages: nodes 0, 1/2, 1; x_{n+1} is the last stage (stiffly accurate)
_A = ((1.0 / 6.0, -1.0 / 3.0, 1.0 / 6.0), (1.0 / 6.0, 5.0 / 12.0, -1.0 / 12.0), (1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0))


def lobatto_step(
    y0: float,
    s: float,
    u: tuple[float, float, float],
    rate: Callable[[float], tuple[float, float]],
    upper: float,
    scale: float,
) -> tuple[float, float] | None:
    """One Lobatto IIIC step of y' = 2 (u(t) - g(y)) over [0, s] (JS-3).

    Args:
        y0: the state at 0.
        s: the step.
        u: the input at 0, s/2, s.
        rate: y -> (g(y), g'(y)), g = sigma / Z increasing (g' > 0), defined for y < upper.
        upper: the singular state (inf if none); the iterates stay below it.
        scale: the size of y for the convergence test (|dy| <= 1e-14 scale).

    Returns:
        (y(s/2), y(s)), or None when Newton does not converge in 40 iterations (the caller halves
        the step).
    """
    (a11, a12, a13), (a21, a22, a23), (a31, a32, a33) = _A
    u1, u2, u3 = u
    g0, dg0 = rate(y0)
    f0 = 2.0 * (u1 - g0)
    if 2.0 * s * dg0 < 0.5:  # not stiff: explicit predictor y0 + c s y'(0)
        x1, x2, x3 = y0, y0 + 0.5 * s * f0, y0 + s * f0
        if x3 >= upper or x2 >= upper:
            x2 = x3 = y0
    else:
        x1 = x2 = x3 = y0
    tol = 1e-14 * max(scale, abs(y0))
    for _ in range(40):
        g1, d1 = rate(x1)
        g2, d2 = rate(x2)
        g3, d3 = rate(x3)
        f1, f2, f3 = 2.0 * (u1 - g1), 2.0 * (u2 - g2), 2.0 * (u3 - g3)
        r1 = y0 + s * (a11 * f1 + a12 * f2 + a13 * f3) - x1
        r2 = y0 + s * (a21 * f1 + a22 * f2 + a23 * f3) - x2
        r3 = y0 + s * (a31 * f1 + a32 * f2 + a33 * f3) - x3
        # J = I + s A diag(2 g'): solve J dx = r by Cramer's rule
        e1, e2, e3 = 2.0 * s * d1, 2.0 * s * d2, 2.0 * s * d3
        j11, j12, j13 = 1.0 + a11 * e1, a12 * e2, a13 * e3
        j21, j22, j23 = a21 * e1, 1.0 + a22 * e2, a23 * e3
        j31, j32, j33 = a31 * e1, a32 * e2, 1.0 + a33 * e3
        m1 = j22 * j33 - j23 * j32
        m2 = j21 * j33 - j23 * j31
        m3 = j21 * j32 - j22 * j31
        det = j11 * m1 - j12 * m2 + j13 * m3
        if not (det != 0.0 and math.isfinite(det)):
            return None
        dx1 = (r1 * m1 - j12 * (r2 * j33 - j23 * r3) + j13 * (r2 * j32 - j22 * r3)) / det
        dx2 = (j11 * (r2 * j33 - j23 * r3) - r1 * m2 + j13 * (j21 * r3 - r2 * j31)) / det
        dx3 = (j11 * (j22 * r3 - r2 * j32) - j12 * (j21 * r3 - r2 * j31) + r1 * m3) / det
        if not (math.isfinite(dx1) and math.isfinite(dx2) and math.isfinite(dx3)):
            return None
        lam = 1.0
        while x1 + lam * dx1 >= upper or x2 + lam * dx2 >= upper or x3 + lam * dx3 >= upper:
            lam *= 0.5  # stay in the law's domain
            if lam < 1e-12:
                return None
        x1, x2, x3 = x1 + lam * dx1, x2 + lam * dx2, x3 + lam * dx3
        if lam == 1.0 and max(abs(dx1), abs(dx2), abs(dx3)) <= tol:
            return x2, x3
    return None
