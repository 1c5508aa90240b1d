"""Oblique P and SV waves on one linear slip joint (dlsm_plugin.analytic.oblique, Schoenberg 1980).

Independent references: the 1-D VWS coefficients at normal incidence (vws.t1_complex, also
for S with ks and Zs); the welded interface (kn = ks = inf); the free-surface reflection
coefficients of Aki and Richards (2002, section 5.2.3) in the limit kn, ks -> 0; the energy flux
(OB-3) and Parseval's theorem for the transients; reciprocity of the energy-normalised
conversion coefficients.
"""

from __future__ import annotations

import numpy as np
import pytest

from dlsm_plugin.analytic import oblique as ob
from dlsm_plugin.analytic import vws
from dlsm_plugin.errors import SceneError
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.sources.pulses import HalfSine

F = 20e3
W0 = 2 * np.pi * F
CP, CS, Z, ZS = PAPER_ROCK.Cp, PAPER_ROCK.Cs, PAPER_ROCK.Z, PAPER_ROCK.Zs
W = np.linspace(0.0, 50 * W0, 2001)
KN, KS = 1000e9, 400e9
CRIT = ob.critical_angle(PAPER_ROCK)  # 32.4 deg for nu = 0.2987


def free_surface(wave, theta):
    """|reflection| at a free surface (Aki and Richards' displacement coefficients; their signs
    follow other polarisation conventions, so moduli are compared): (same mode, converted)."""
    c_in = CP if wave == "p" else CS
    p = np.sin(np.radians(theta)) / c_in
    qa, qb = np.sqrt(1 / CP**2 - p**2 + 0j), np.sqrt(1 / CS**2 - p**2 + 0j)
    a = (1 / CS**2 - 2 * p**2) ** 2
    b = 4 * p**2 * qa * qb
    conv = 4 * p * (1 / CS**2 - 2 * p**2) * (qa * CP / CS if wave == "p" else qb * CS / CP)
    return abs((b - a) / (a + b)), abs(conv / (a + b))


def test_normal_incidence_is_vws():
    """theta = 0: P gives (T1, R1) of VWS with kn and Z, SV the same form with ks and Zs, and
    nothing converts; to round-off (1e-14)."""
    c = ob.coefficients(W, KN, KS, wave="p", incidence_deg=0.0)
    T1, R1 = vws.t1_complex(W, KN, Z)
    assert np.max(np.abs(c.transmitted_p - T1)) < 1e-14 and np.max(np.abs(c.reflected_p - R1)) < 1e-14
    assert np.max(np.abs(c.transmitted_s)) == 0.0 and np.max(np.abs(c.reflected_s)) == 0.0
    s = ob.coefficients(W, KN, KS, wave="sv", incidence_deg=0.0)
    T1s = 2 * KS / (2 * KS + 1j * W * ZS)
    assert np.max(np.abs(s.transmitted_s - T1s)) < 1e-14 and np.max(np.abs(s.reflected_s - (1 - T1s))) < 1e-14
    assert np.max(np.abs(s.transmitted_p)) == 0.0 and np.max(np.abs(s.reflected_p)) == 0.0


@pytest.mark.parametrize("wave", ["p", "sv"])
@pytest.mark.parametrize("theta", [5.0, 20.0, 31.0, 33.0, 45.0, 60.0, 80.0, 89.9])
def test_energy_flux_is_conserved(wave, theta):
    """Lossless joint: the outgoing fluxes rho c^2 Re(q) |C|^2 sum to the incident one at every
    frequency, to 1e-12 (measured 9e-15), for stiffness pairs up to a contrast kn / ks of 1e7
    (the jump rows are equilibrated: without that the last pairs lose digits to 1e-11); for SV
    beyond the critical angle (33 deg and up) the evanescent P carries none (its weight is 0).
    Conversions are not negligible (|C| up to ~0.3), so a wrong sign in one row breaks this by
    far more."""
    for kn, ks in ((KN, KS), (50e9, 2000e9), (1e14, 1e9), (1e8, 1e15)):
        c = ob.coefficients(W, kn, ks, wave=wave, incidence_deg=theta)
        assert np.max(np.abs(c.flux() - 1.0)) < 1e-12
    if wave == "sv" and theta > CRIT:
        assert c.weights[0] == 0.0 and np.isnan(c.angles["p"])


def test_conversion_is_reciprocal():
    """Energy-normalised conversion coefficients are reciprocal: |R_PS| sqrt(w_S) for incident P
    equals |R_SP| sqrt(w_P) / sqrt(w_S of the incident SV) ... i.e. the P -> S and S -> P
    conversions at the same slowness along the joint carry equal flux fractions."""
    theta_p = 25.0
    cp = ob.coefficients(W, KN, KS, wave="p", incidence_deg=theta_p)
    theta_s = cp.angles["s"]  # the SV angle with the same slowness
    cs = ob.coefficients(W, KN, KS, wave="sv", incidence_deg=theta_s)
    for a, b in (("reflected_s", "reflected_p"), ("transmitted_s", "transmitted_p")):
        flux_ps = cp.weights[1] * np.abs(getattr(cp, a)) ** 2
        flux_sp = cs.weights[0] * np.abs(getattr(cs, b)) ** 2
        assert np.max(np.abs(flux_ps - flux_sp)) < 1e-13
        assert np.max(flux_ps) > 1e-3  # a real conversion


def test_welded_and_stiff_joints_transmit_everything():
    """kn = ks = inf is a welded interface between equal rocks: T = 1, nothing else, to
    round-off. Finite but stiff (kn = ks = 1e20 Pa/m) departs by O(omega Z / k), 5.6e-7 at the
    top frequency: bound 1e-5."""
    for wave, theta in (("p", 40.0), ("sv", 20.0)):
        c = ob.coefficients(W, np.inf, np.inf, wave=wave, incidence_deg=theta)
        same = c.transmitted_p if wave == "p" else c.transmitted_s
        others = (c.reflected_p, c.reflected_s, c.transmitted_s if wave == "p" else c.transmitted_p)
        assert np.max(np.abs(same - 1.0)) < 1e-14 and max(np.max(np.abs(o)) for o in others) < 1e-14
        s = ob.coefficients(W, 1e20, 1e20, wave=wave, incidence_deg=theta)
        same = s.transmitted_p if wave == "p" else s.transmitted_s
        assert np.max(np.abs(same - 1.0)) < 1e-5


@pytest.mark.parametrize(
    "wave, theta", [("p", 10.0), ("p", 33.0), ("p", 70.0), ("sv", 10.0), ("sv", 30.0), ("sv", 45.0), ("sv", 60.0)]
)
def test_soft_joint_is_a_free_surface(wave, theta):
    """kn = ks = 1 Pa/m at 1e6 omega0: omega Z / k ~ 1e18, so each side is a free surface; the
    moduli of the reflections are Aki and Richards' to 1e-12 (pre- and postcritical; at 45 deg
    SV converts nothing) and nothing is transmitted."""
    c = ob.coefficients(np.array([1e6 * W0]), 1.0, 1.0, wave=wave, incidence_deg=theta)
    same, conv = (c.reflected_p, c.reflected_s) if wave == "p" else (c.reflected_s, c.reflected_p)
    ref_same, ref_conv = free_surface(wave, theta)
    assert abs(same[0]) == pytest.approx(ref_same, abs=1e-12)
    assert abs(conv[0]) == pytest.approx(ref_conv, abs=1e-12)
    assert abs(c.transmitted_p[0]) < 1e-12 and abs(c.transmitted_s[0]) < 1e-12


def test_transient_at_normal_incidence_is_vws():
    """The P and SV transients at theta = 0 equal VWS's (same FFT filter, same coefficients)."""
    dt = 1.0 / (1000 * F)
    r = ob.oblique_transient(HalfSine(F), dt, KN, KS, wave="p")
    ref = vws.transmitted_transient(HalfSine(F), dt, KN, [0.0], t_end=r.time[-1])
    assert np.max(np.abs(r.transmitted_p - ref.transmitted)) < 1e-12
    assert np.max(np.abs(r.reflected_p - ref.reflected)) < 1e-12
    s = ob.oblique_transient(HalfSine(F), dt, KN, KS, wave="sv")
    ref = vws.shear_transient(HalfSine(F), dt, KS, [0.0], t_end=s.time[-1])
    assert np.max(np.abs(s.transmitted_s - ref.transmitted)) < 1e-12
    assert np.max(np.abs(s.reflected_s - ref.reflected)) < 1e-12


def test_oblique_transient_conserves_energy():
    """A P pulse at 40 deg: by Parseval and OB-3 the four outgoing waves' weighted energies sum
    to the incident energy; the output window holds all of it (ten relaxation times) and the
    sampled filter conserves it exactly, so the sums agree to round-off (measured 4e-15, bound
    1e-10; a window cut at the pulse's end loses 7e-2). All four waves are present (the
    weakest, the transmitted S, peaks at 1.4 % of the incident)."""
    dt = 1.0 / (1000 * F)
    r = ob.oblique_transient(HalfSine(F), dt, KN, KS, wave="p", incidence_deg=40.0)
    w = ob.coefficients(0.0, KN, KS, wave="p", incidence_deg=40.0).weights
    outs = (r.reflected_p, r.reflected_s, r.transmitted_p, r.transmitted_s)
    total = sum(wk * np.sum(v**2) for wk, v in zip(w, outs))
    assert total / np.sum(r.incident**2) == pytest.approx(1.0, abs=1e-10)
    assert min(r.peaks.values()) > 0.01
    assert r.angles["p"] == pytest.approx(40.0) and r.angles["s"] == pytest.approx(20.14, abs=0.01)


def test_postcritical_sv_transient_is_refused_with_the_angle():
    with pytest.raises(SceneError, match="critical angle") as exc:
        ob.oblique_transient(HalfSine(F), 1e-8, KN, KS, wave="sv", incidence_deg=40.0)
    assert exc.value.key == "vws.incidence_deg" and "32.4" in str(exc.value)


@pytest.mark.parametrize(
    "call, key",
    [
        (lambda: ob.coefficients(W, KN, KS, wave="sh"), "vws.wave"),
        (lambda: ob.coefficients(W, KN, KS, incidence_deg=90.0), "vws.incidence_deg"),
        (lambda: ob.coefficients(W, KN, KS, incidence_deg=-1.0), "vws.incidence_deg"),
        (lambda: ob.coefficients(W, -1.0, KS), "vws.kn"),
        (lambda: ob.coefficients(W, KN, 0.0), "vws.ks"),
        (lambda: ob.coefficients(-W, KN, KS), "vws.omega"),
        (lambda: ob.oblique_transient(HalfSine(F), 0.0, KN, KS), "vws.dt"),
    ],
)
def test_bad_inputs_name_the_key(call, key):
    with pytest.raises(SceneError) as exc:
        call()
    assert exc.value.key == key


def test_other_rock_critical_angle():
    """nu = 0.25: Cp / Cs = sqrt(3), critical angle asin(1/sqrt(3)) = 35.26 deg."""
    assert ob.critical_angle(Material(2700.0, 50e9, 0.25)) == pytest.approx(35.264, abs=1e-3)
