"""One joint's step (dlsm_plugin.analytic.joint_step) against independent integrations.

References: scipy's quad for the phi functions (their integral form), solve_ivp (Radau, rtol
1e-12) for the relaxation ODE and the nonlinear ODE; a known root for the event finder.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from dlsm_plugin.analytic import joint_step as js


@pytest.mark.parametrize("z", [0.0, -1e-8, -0.3, -0.4999, -0.5, -0.5001, -2.0, -40.0, -1e6])
def test_phis_match_their_integral_form(z):
    """phi_k(z) = int_0^1 e^((1-r) z) r^(k-1) / (k-1)! dr; the Taylor branch (|z| < 0.5) and the
    recurrence branch meet at |z| = 0.5 (checked on both sides). quad gives ~1e-14 relative; the
    bound 1e-13 is far below any error that matters (a wrong term in the series is ~1e-3)."""
    e, *ph = js.phis(z)
    assert e == pytest.approx(math.exp(z), rel=1e-15)
    for k, val in enumerate(ph, start=1):
        # in t = 1 - r the integrand e^(t z) (1 - t)^(k-1) / (k-1)! sits within ~50/|z| of t = 0
        def f(t, k=k):
            return math.exp(t * z) * (1 - t) ** (k - 1) / math.factorial(k - 1)

        cut = min(1.0, 50.0 / abs(z)) if z else 1.0
        ref = sum(quad(f, a, b, epsabs=0, epsrel=2e-14)[0] for a, b in ((0.0, cut), (cut, 1.0)) if b > a)
        assert val == pytest.approx(ref, rel=1e-13, abs=1e-300)


def undetermined_coefficients(y0, c, s, theta):
    """y' = 2 u - y / theta by the polynomial particular solution plus the homogeneous one
    (a different route from the phi functions; it cancels digits only for theta >> s)."""
    c0, c1, c2 = c
    p2 = 2 * theta * c2
    p1 = theta * (2 * c1 - 2 * p2)
    p0 = theta * (2 * c0 - p1)
    return p0 + p1 * s + p2 * s * s + (y0 - p0) * math.exp(-s / theta)


@pytest.mark.parametrize("theta", [1e-4, 0.05, 1.0, 5.0, math.inf])
def test_relax_is_exact_for_a_quadratic_input(theta):
    """y' = 2 u - y/theta with u quadratic, from stiff (theta = h/1e4) to no stress (inf): the
    phi-function form (JS-2) against the undetermined-coefficient solution (its cancellation
    loses ~ theta^3 |c2| eps: 1e-13 at theta = 5 h; bound 1e-11) and, at theta = h, DOP853."""
    h = 1.0
    c = js.quadratic(0.3, 1.1, -0.4, h)
    for s in (0.25 * h, 0.5 * h, h):
        y = js.relax(0.7, c, s, theta)
        if math.isinf(theta):
            ref = 0.7 + 2 * (c[0] * s + c[1] * s**2 / 2 + c[2] * s**3 / 3)
        else:
            ref = undetermined_coefficients(0.7, c, s, theta)
        assert y == pytest.approx(ref, rel=1e-11, abs=1e-13)
    if theta == 1.0:
        sol = solve_ivp(lambda t, y: 2 * js.value(c, t) - y, (0, h), [0.7], method="DOP853", rtol=1e-13, atol=1e-15)
        assert js.relax(0.7, c, h, theta) == pytest.approx(sol.y[0, -1], rel=1e-11)
    # the quadratic passes through its three samples
    assert [js.value(c, s) for s in (0.0, 0.5, 1.0)] == pytest.approx([0.3, 1.1, -0.4], abs=1e-15)


def test_lobatto_step_is_fourth_order_and_stiffly_accurate():
    """y' = 2 (u - g(y)) with g(y) = y / (1 - y) (the Barton-Bandis form): the error of one step
    falls as s^5 (order 4: halving the step divides it by ~32; 20 allows for the s^6 term), and
    in a very stiff step (s g' = 1e6) the result is the quasi-static g(y) = u to 1e-6 of u."""
    u = (0.2, 0.35, 0.45)
    c = js.quadratic(*u, 1.0)

    def rate(y):
        return y / (1 - y), 1.0 / (1 - y) ** 2

    def exact(s):
        sol = solve_ivp(
            lambda t, y: 2 * (js.value(c, t) - y / (1 - y)), (0, s), [0.1], method="Radau", rtol=1e-13, atol=1e-15
        )
        return sol.y[0, -1]

    errs = []
    for s in (0.2, 0.1, 0.05):
        cs = js.quadratic(js.value(c, 0), js.value(c, s / 2), js.value(c, s), s)
        out = js.lobatto_step(0.1, s, (cs[0], js.value(cs, s / 2), js.value(cs, s)), rate, 1.0, 1.0)
        errs.append(abs(out[1] - exact(s)))
    assert errs[0] / errs[1] > 20 and errs[1] / errs[2] > 20

    def stiff(y):
        return 1e6 * y / (1 - y), 1e6 / (1 - y) ** 2

    out = js.lobatto_step(0.0, 1.0, (0.5, 0.5, 0.5), stiff, 1.0, 1.0)
    y = out[1]
    assert 0.0 < y < 1.0 and 1e6 * y / (1 - y) == pytest.approx(0.5, rel=1e-6)


def test_lobatto_iterates_stay_below_the_singularity():
    """A huge input drives y towards upper = 1 within one step: the result stays below it."""
    out = js.lobatto_step(0.0, 1.0, (1e8, 1e8, 1e8), lambda y: (y / (1 - y), 1 / (1 - y) ** 2), 1.0, 1.0)
    assert out is not None and 0.999 < out[1] < 1.0


def test_first_root_finds_the_first_sign_change():
    """sin has roots at pi and 2 pi in (0.1, 7): the first is found to 1e-14; none in (0.1, 3);
    from a zero start (a branch just entered) the bracket moves off it."""
    assert js.first_root(math.sin, 0.1, 7.0, 1.0, samples=4) == pytest.approx(math.pi, abs=1e-14)
    assert js.first_root(math.sin, 0.1, 3.0, 1.0) is None
    assert js.first_root(lambda s: s * (1 - s), 0.0, 2.0, 1.0) == pytest.approx(1.0, abs=1e-14)


def test_ahead_ignores_a_round_off_value_at_a_root():
    """u = 1e-300 - s: the sign just after 0 is negative (the round-off c0 does not decide)."""
    assert js.ahead((1e-300, -1.0, 0.0), 1.0) == -1.0
    assert js.ahead((0.0, 0.0, 2.0), 1.0) == 1.0
    assert js.ahead((0.0, 0.0, 0.0), 1.0) == 0.0
    assert np.isfinite(js.relax(1.0, (1.0, 0.0, 0.0), 1e-3, 1e-300))
