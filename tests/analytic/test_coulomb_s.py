"""S waves across Coulomb joints (dlsm_plugin.analytic.coulomb_s) and the S form of VWS.

Independent references: the linear S-wave VWS (frequency domain, vws.shear_transient) for
strength -> inf; the exact single-joint ODE of tests/analytic/test_vws.py with Zs cos(theta) for
SH; the rigid-plastic closed form v_t = clip(v_in, +-S/Zs) for ks -> inf; the energy budget from
the output waveforms alone (Simpson's rule), and sign checks on the slip.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import simpson

from dlsm_plugin.analytic import vws
from dlsm_plugin.analytic.coulomb_s import Coulomb, LinearSpring, s_transient, shear_law
from dlsm_plugin.errors import SceneError
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.sources.pulses import HalfSine, SineCycles
from tests.analytic.test_vws import single_joint_ode

F = 20e3
CS, ZS = PAPER_ROCK.Cs, PAPER_ROCK.Zs
DT = 1.0 / (1000 * F)
KS = 400e9
# sigma_n = 2 MPa, phi = 30 deg, c = 0.5 MPa: S = 1.65 MPa, a third of the 4.77 MPa stress of a
# 1 m/s S wave, so the joint slips over most of the pulse
SLIPPING = Coulomb(KS, 2e6, 30.0, 0.5e6)


def shear_fine(ks, x, t_end, k=8, incidence_deg=0.0):
    """The linear S-wave VWS on a k times finer grid, every k-th sample (its FFT error at the
    half-sine's kinks, 5e-6 of the peak at 1000 samples per period, drops to ~1e-7)."""
    ref = vws.shear_transient(HalfSine(F), DT / k, ks, x, PAPER_ROCK, incidence_deg=incidence_deg, t_end=t_end)
    return ref.transmitted[::k], ref.reflected[::k]


# --------------------------------------------------------------------------- linear limits
def test_shear_vws_is_the_single_joint_ode_with_zs_cos_theta():
    """vws.shear_transient (Z -> Zs cos theta) against the exact time integration of
    (Zs cos theta / 2 ks) v_t' + v_t = v_i; the same O((omega dt)^2) sampling error as the P
    joint of test_vws (bound 1e-4 relative L2, measured 1e-6). A wrong impedance (Zs, not
    Zs cos 50 deg) is 0.16 off."""
    dt = 1.0 / (2000 * F)
    for theta in (0.0, 50.0):
        res = vws.shear_transient(HalfSine(F), dt, KS, [0.0], incidence_deg=theta, t_end=6.0 / F)
        ref = single_joint_ode(res.incident, dt, KS, ZS * math.cos(math.radians(theta)))
        assert np.linalg.norm(res.transmitted - ref) / np.linalg.norm(ref) < 1e-4
        assert np.max(np.abs(res.reflected - (res.incident - res.transmitted))) < 1e-12


@pytest.mark.parametrize("n", [1, 3])
def test_infinite_strength_reduces_to_linear_s_vws(n):
    """Cohesion 1e30 Pa: the joints never slip and the waves are the linear S-wave VWS, to 1e-6
    of the peak (measured 7e-8 for N = 1 and 3, with the joint-to-joint delays of the set on the
    grid)."""
    x = vws.joint_set_positions(n, 0.25 * CS / F) if n > 1 else [0.0]
    t_end = 10.0 / F
    t_ref, r_ref = shear_fine(KS, x, t_end)
    res = s_transient(HalfSine(F), DT, Coulomb(KS, 1e6, 30.0, cohesion=1e30), x, t_end=t_end)
    assert res.events == 0 and np.all(res.slip == 0.0)
    assert np.max(np.abs(res.transmitted - t_ref)) < 1e-6
    assert np.max(np.abs(res.reflected - r_ref)) < 1e-6


def test_sh_at_an_angle_is_the_linear_sh_vws():
    """A linear SH joint set at 40 deg: impedance Zs cos(40), delays s cos(40) / Cs, against
    vws.shear_transient at the same angle, to 1e-6 of the peak (measured 9e-8; the delays are off
    the grid, so the histories are interpolated)."""
    x = vws.joint_set_positions(2, 0.3 * CS / F)
    t_end = 10.0 / F
    t_ref, r_ref = shear_fine(KS, x, t_end, incidence_deg=40.0)
    res = s_transient(HalfSine(F), DT, LinearSpring(KS), x, incidence_deg=40.0, t_end=t_end)
    assert np.max(np.abs(res.transmitted - t_ref)) < 1e-6
    assert np.max(np.abs(res.reflected - r_ref)) < 1e-6


def test_rigid_plastic_limit_clips_the_pulse():
    """ks -> inf (1e17 Pa/m: elastic relaxation time Zs / (2 ks) = 2.4e-11 s, 1/1000 of a step):
    the joint is rigid until |tau| = S and then slips, so v_t = clip(v_in, -S/Zs, S/Zs) exactly
    in the limit; the lag O(theta |dv/dt|) is 3e-6 of the peak, bound 1e-5."""
    res = s_transient(SineCycles(F, 1.0, 1.0), DT, Coulomb(1e17, 2e6, 30.0, 0.5e6), [0.0], t_end=1.5 / F)
    S = SLIPPING.strength
    assert np.max(np.abs(res.transmitted - np.clip(res.incident, -S / ZS, S / ZS))) < 1e-5


# --------------------------------------------------------------------------- slip
def test_slipping_joint_energy_budget_from_the_waveforms():
    """Incident = transmitted + reflected + friction (+ the elastic energy left, tau^2 / 2 ks,
    here 0), all computed from the outputs alone: Simpson's rule on Zs v^2 and D = sum of
    tau dslip (tau constant while slipping). At 2000 samples per period to 1e-6 of the incident
    (measured 1.1e-8; 4.5e-7 at 1000, where the kinks at slip onset cost Simpson on the output
    grid most; the internal budget, Simpson on the half steps, 9e-10). Friction takes 40 % of
    the energy: the check fails by 0.4 without it."""
    res = s_transient(HalfSine(F), DT / 2, SLIPPING, [0.0], t_end=3.0 / F)
    e_in = ZS * simpson(res.incident**2, x=res.time)
    e_t = ZS * simpson(res.transmitted**2, x=res.time)
    e_r = ZS * simpson(res.reflected**2, x=res.time)
    tau, slip = res.stress[0], res.slip[0]
    friction = float(np.sum(0.5 * (tau[1:] + tau[:-1]) * np.diff(slip)))
    stored = tau[-1] ** 2 / (2 * KS)
    assert friction / e_in == pytest.approx(0.40, abs=0.01)
    assert abs(e_in - e_t - e_r - friction - stored) / e_in < 1e-6
    assert abs(res.energy["balance"]) < 1e-8
    assert res.energy["dissipated"] == pytest.approx(friction, rel=1e-6)  # measured 3e-8


def test_slip_never_runs_against_the_shear_stress():
    """Two sine cycles (slip both ways): |tau| <= S everywhere (to round-off), S is reached,
    every slip increment has the sign of tau (tau dslip >= 0: no energy created), and the joint
    sticks between the slip episodes (slip constant there)."""
    res = s_transient(SineCycles(F, 1.0, 2.0), DT, SLIPPING, [0.0], t_end=3.0 / F)
    S = SLIPPING.strength
    tau, dslip = res.stress[0], np.diff(res.slip[0])
    assert np.max(np.abs(tau)) <= S * (1 + 1e-14)
    assert np.max(np.abs(tau)) == pytest.approx(S, rel=1e-12)
    moving = dslip != 0.0
    assert np.all(dslip[moving] * np.sign(tau[1:][moving]) > 0.0)
    assert np.any(dslip > 0) and np.any(dslip < 0) and np.sum(~moving) > 100
    assert res.events == 8  # four slip episodes, each starting and ending
    assert abs(res.energy["balance"]) < 1e-6


def test_zero_strength_reflects_everything():
    """S = 0 (no cohesion, no normal stress): the joint slips freely, transmits nothing and the
    incident wave is reflected whole."""
    res = s_transient(HalfSine(F), DT, Coulomb(KS, 0.0, 30.0), [0.0], t_end=1.0 / F)
    assert np.max(np.abs(res.transmitted)) == 0.0
    assert np.max(np.abs(res.reflected - res.incident)) < 1e-15


@pytest.mark.parametrize(
    "call, key",
    [
        (lambda: Coulomb(KS, 1e6, 30.0, dilation_angle_deg=5.0), "joint.dilation_angle_deg"),
        (lambda: Coulomb(KS, -1e6, 30.0), "joint.normal_stress"),
        (lambda: Coulomb(KS, 1e6, 90.0), "joint.friction_angle_deg"),
        (lambda: Coulomb(KS, 1e6, 30.0, cohesion=-1.0), "joint.cohesion"),
        (lambda: Coulomb(0.0, 1e6, 30.0), "joint.ks"),
        (lambda: shear_law("coulomb", KS, normal_stress=1e6), "joint.friction_angle_deg"),
        (lambda: shear_law("linear", KS, cohesion=1e6), "joint.cohesion"),
        (lambda: shear_law("mohr", KS), "--law"),
        (lambda: s_transient(HalfSine(F), DT, SLIPPING, [0.0], incidence_deg=90.0), "vws.incidence_deg"),
    ],
)
def test_bad_inputs_name_the_key(call, key):
    with pytest.raises(SceneError) as exc:
        call()
    assert exc.value.key == key
