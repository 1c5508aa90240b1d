"""P waves across nonlinear (Barton-Bandis) joints: dlsm_plugin.analytic.nonlinear_p and the
characteristics solver under it.

Independent references: the linear VWS (frequency domain, vws.transmitted_transient) in the limit
max_closure -> inf; scipy's Radau on the single-joint ODE d delta/dt = 2 (v_in - sigma/Z); the
energy budget (MC-3); the closed forms of the law.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dlsm_plugin.analytic import vws
from dlsm_plugin.analytic.characteristics import LinearSpring, propagate
from dlsm_plugin.analytic.nonlinear_p import BartonBandis, normal_law, p_transient
from dlsm_plugin.errors import SceneError
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.sources.pulses import HalfSine, SineCycles

F = 20e3
CP, Z = PAPER_ROCK.Cp, PAPER_ROCK.Z
LAM = CP / F
DT = 1.0 / (1000 * F)  # 500 samples per half-sine
KN, DM = 1e12, 1e-5  # kn dm = 10 MPa: a 1 m/s pulse (8.9 MPa) closes the joint to ~dm/2


def vws_fine(kn, x, t_end, k=8):
    """VWS on a k times finer grid, taken every k samples: the FFT's own O(dt^2) error at the
    kinks of the half-sine (3e-6 of the peak at 1000 samples per period, tests/analytic/
    test_vws.py) drops to ~5e-8, below what the comparisons test."""
    ref = vws.transmitted_transient(HalfSine(F), DT / k, kn, x, PAPER_ROCK, t_end=t_end)
    return ref.transmitted[::k], ref.reflected[::k]


# --------------------------------------------------------------------------- the law
def test_barton_bandis_law():
    """sigma = kn d / (1 - d/dm): tangent kn at 0, sigma(dm/2) = kn dm, unbounded towards dm;
    no tension without a tensile strength, linear tension up to it, zero beyond."""
    law = BartonBandis(KN, DM)
    assert law.stress([0.0, DM / 2, -1e-6]) == pytest.approx([0.0, KN * DM, 0.0])
    assert law.stress(1e-9 * DM) / (1e-9 * DM) == pytest.approx(KN, rel=1e-8)
    assert law.stress(DM * (1 - 1e-9)) > 1e8 * KN * DM
    tens = BartonBandis(KN, DM, tensile_strength=2e6)
    assert tens.stress([-1e-6, -3e-6]) == pytest.approx([-1e6, 0.0])
    with pytest.raises(SceneError, match="max_closure"):
        law.stress(DM)


@pytest.mark.parametrize(
    "call, key",
    [
        (lambda: BartonBandis(-1.0, DM), "joint.kn"),
        (lambda: BartonBandis(KN, 0.0), "joint.max_closure"),
        (lambda: BartonBandis(KN, DM, -1.0), "joint.tensile_strength"),
        (lambda: normal_law("barton-bandis", KN), "joint.max_closure"),
        (lambda: normal_law("linear", KN, max_closure=DM), "joint.max_closure"),
        (lambda: normal_law("hyperbolic", KN), "--law"),
        (lambda: p_transient(np.ones(10), DT, LinearSpring(KN), [0.0]), "vws.pulse"),
        (lambda: p_transient(HalfSine(F), DT, [LinearSpring(KN)] * 2, [0.0]), "vws.law"),
        (lambda: p_transient(HalfSine(F), DT, LinearSpring(KN), [0.0, 0.0]), "vws.positions"),
        (lambda: p_transient(HalfSine(F), DT, LinearSpring(KN), [0.0], t_end=1.0), "vws.t_end"),
    ],
)
def test_bad_inputs_name_the_key(call, key):
    with pytest.raises(SceneError) as exc:
        call()
    assert exc.value.key == key


# --------------------------------------------------------------------------- reduction to VWS
@pytest.mark.parametrize("n", [1, 4])
def test_reduces_to_linear_vws_when_max_closure_is_infinite(n):
    """max_closure = 1e6 m (the closures are ~1e-5 m: the law departs from linear by 1e-11) and a
    huge tensile strength (the joints of a set go into tension between reflections): the
    Lobatto-stepped nonlinear joints give the linear VWS waves to 1e-6 of the peak (measured
    4e-8 / 9e-8 for N = 1 / 4 at 500 samples per half-sine, against VWS at 8x finer sampling).
    Without the tensile strength the set differs by 0.19 (its joints open): the check can fail."""
    kn = 400e9 if n == 1 else 1000e9
    x = vws.joint_set_positions(n, 0.2 * LAM) if n > 1 else [0.0]
    ref = vws.transmitted_transient(HalfSine(F), DT, kn, x, PAPER_ROCK)
    t_ref, r_ref = vws_fine(kn, x, ref.time[-1])
    res = p_transient(HalfSine(F), DT, BartonBandis(kn, 1e6, tensile_strength=1e30), x, t_end=ref.time[-1])
    assert res.delays_on_grid
    assert np.max(np.abs(res.transmitted - t_ref)) < 1e-6
    assert np.max(np.abs(res.reflected - r_ref)) < 1e-6
    assert res.T == pytest.approx(ref.T, abs=1e-5)  # ref.T at DT carries the FFT's 3e-6
    if n == 4:
        opened = p_transient(HalfSine(F), DT, BartonBandis(kn, 1e6), x, t_end=ref.time[-1])
        assert np.min(opened.jump) < 0.0 and np.max(np.abs(opened.transmitted - t_ref)) > 0.05


def test_linear_joint_is_the_closed_form_response():
    """One linear joint and a half-sine: (Z/2kn) v_t' + v_t = sin(omega t) has the closed form
    below (and free decay after the pulse). The exact stepper (JS-2) with the pulse's kinks on
    the grid matches it to round-off (measured 9e-13 of the peak at 500 samples per half-sine;
    VWS's FFT is 3e-6 off at this sampling, a stiffness off by 1 % is 3e-3 off)."""
    kn = 400e9
    tau, w, t_half = Z / (2 * kn), 2 * np.pi * F, 0.5 / F
    res = p_transient(HalfSine(F), DT, LinearSpring(kn), [0.0], t_end=3.0 / F)
    t = res.time

    def during(tt):
        return (np.sin(w * tt) - w * tau * np.cos(w * tt) + w * tau * np.exp(-tt / tau)) / (1 + (w * tau) ** 2)

    exact = np.where(t <= t_half, during(t), during(t_half) * np.exp(-(t - t_half) / tau))
    assert np.max(np.abs(res.transmitted - exact)) < 1e-11


def test_linear_spring_and_off_grid_delays_match_vws():
    """The exact linear stepper (JS-2) with spacings that are no whole number of steps (the
    histories are interpolated, cubic Lagrange): VWS to 1e-6 of the peak (measured 1.2e-8 and
    8e-8, transmitted and reflected, at 500 samples per half-sine)."""
    x = [0.0, 0.013, 0.0371, 0.05]
    t_end = 8.0 / F
    t_ref, r_ref = vws_fine(800e9, x, t_end)
    res = propagate(HalfSine(F), DT, [LinearSpring(800e9)] * 4, x, Z, CP, t_end, "vws")
    assert not res.delays_on_grid
    assert np.max(np.abs(res.transmitted - t_ref)) < 1e-6
    assert np.max(np.abs(res.reflected - r_ref)) < 1e-6


# --------------------------------------------------------------------------- the nonlinear joint
def radau_single_joint(pulse, law, t):
    """d delta/dt = 2 (v_in - sigma/Z) by Radau (rtol 1e-10), in two pieces split at the
    half-sine's end (its kink)."""
    kn, dm = law.kn, law.max_closure

    def rhs(tt, y):
        return [2.0 * (pulse(tt) - kn * y[0] / (1.0 - y[0] / dm) / Z)]

    def jac(tt, y):
        return [[-2.0 * kn / (1.0 - y[0] / dm) ** 2 / Z]]

    t_half = pulse.duration
    out, y0 = [], [0.0]
    for lo, hi, sel in ((0.0, t_half, t <= t_half), (t_half, t[-1], t > t_half)):
        sol = solve_ivp(rhs, (lo, hi), y0, method="Radau", jac=jac, rtol=1e-10, atol=1e-22, t_eval=t[sel])
        out.append(sol.y[0])
        y0 = [sol.y[0, -1]]
    return np.concatenate(out)


def test_single_nonlinear_joint_matches_radau():
    """A 5 m/s pulse closes the joint to 0.82 max_closure (tangent stiffness up to 30 kn): the
    characteristics solver against Radau at rtol 1e-10, closure and transmitted velocity to 1e-8
    (measured 3e-11 and 9e-11 of dm and of the peak)."""
    pulse, law = HalfSine(F, 5.0), BartonBandis(KN, DM)
    res = p_transient(pulse, DT, law, [0.0], t_end=1.0 / F)
    d = radau_single_joint(pulse, law, res.time)
    assert 0.8 < res.jump.max() / DM < 0.83
    assert np.max(np.abs(res.jump[0] - d)) / DM < 1e-8
    assert np.max(np.abs(res.transmitted - law.stress(d) / Z)) / 5.0 < 1e-8
    assert np.max(np.abs(res.reflected - (res.incident - res.transmitted))) < 1e-12  # v_r = v_in - v_t


def test_closure_never_reaches_max_closure_at_a_huge_amplitude():
    """10^4 m/s (incident stress 8.9e10 Pa, 8900 kn dm): the closure comes within 1.1e-4 dm of
    max_closure and stays below it; the waves are finite, |v_t| <= max|v_in| (to 1e-9: sigma/Z
    cannot pass the drive), and halving the step changes the waves by < 1e-8 of the peak and
    the closure by < 1e-6 dm (measured 6e-10 and 3e-8 at 1000 -> 2000 samples per period)."""
    amp = 1e4
    a = p_transient(HalfSine(F, amp), DT, BartonBandis(KN, DM), [0.0], t_end=1.5 / F)
    b = p_transient(HalfSine(F, amp), DT / 2, BartonBandis(KN, DM), [0.0], t_end=1.5 / F)
    gap = 1.0 - a.jump.max() / DM
    assert 0.0 < gap < 2e-4
    assert np.all(np.isfinite(a.transmitted)) and a.T <= 1.0 + 1e-9
    assert np.max(np.abs(a.transmitted - b.transmitted[::2])) / amp < 1e-8
    assert np.max(np.abs(a.jump - b.jump[:, ::2])) / DM < 1e-6


def test_nonlinear_joint_conserves_energy():
    """A lossless nonlinear joint: incident = transmitted + reflected + stored (MC-3), the stored
    energy kn dm^2 (-ln(1 - d/dm) - d/dm) decaying to ~0, to 1e-9 of the incident (measured
    3e-11); the stiffening joint transmits more than a linear one of its initial kn (T = 0.9998
    against 0.883)."""
    res = p_transient(HalfSine(F, 5.0), DT, BartonBandis(KN, DM), [0.0], t_end=2.0 / F)
    e = res.energy
    assert abs(e["balance"]) < 1e-9
    assert e["dissipated"] == 0.0 and e["stored"] < 1e-6 * e["incident"]
    assert res.T > 0.99


def test_tensile_failure_dissipates_its_stored_energy():
    """One sine cycle of 1 m/s: the tension phase breaks a joint of 1 MPa tensile strength once;
    T^2 / (2 kn) = 0.5 J/m^2 is dissipated (exactly) and the budget holds to 1e-4 (measured
    9e-6, 2e-5, 2e-6 at 1000, 2000, 4000 samples per period: the stress jumps by T inside a step,
    where Simpson's rule on v^2 errs by O(h (T/Z)^2), wherever the break falls; dropping the
    dissipation would leave 8e-3). Broken, it transmits no tension afterwards."""
    law = BartonBandis(KN, DM, tensile_strength=1e6)
    res = p_transient(SineCycles(F, 1.0, 1.0), DT, law, [0.0], t_end=3.0 / F)
    assert res.energy["dissipated"] == pytest.approx(0.5 * 1e6**2 / KN, rel=1e-14)
    assert abs(res.energy["balance"]) < 1e-4
    assert res.stress.min() >= -1e6 * (1 + 1e-12)
    k_break = np.argmax(res.stress[0] == res.stress[0].min())
    assert np.all(res.stress[0, k_break + 1 :] >= 0.0)


def test_open_joint_transmits_nothing():
    """No tensile strength: during the tensile half of a sine cycle the joint opens (closure < 0)
    and carries no stress, so nothing is transmitted while it is open and the incident wave is
    reflected whole (v_r = v_in)."""
    res = p_transient(SineCycles(F, 1.0, 1.0), DT, BartonBandis(KN, DM), [0.0], t_end=3.0 / F)
    open_ = res.jump[0] < 0.0
    assert open_.sum() > 100 and res.events >= 1
    assert np.all(res.transmitted[open_] == 0.0)
    assert np.max(np.abs(res.reflected[open_] - res.incident[open_])) < 1e-15
