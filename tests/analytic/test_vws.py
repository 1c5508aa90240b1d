"""Tests of the virtual wave source (VWS) analytical solution and the ``dlsm vws`` command.

Independent references used here (none of them calls the VWS recursion):
  * the closed form |T1| = 2Kn/sqrt(1+4Kn^2) and a steady-state fit of a long sine;
  * a time-domain solution of the single-joint ODE (Z/(2kn)) dv_t/dt + v_t = v_i;
  * a time-domain characteristic (delay-line) solver for several joints;
  * a 2x2 transfer-matrix product at low frequency and small N (where it is still accurate).
"""

from __future__ import annotations

import argparse
import csv
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dlsm_plugin.cli import vws as cli_vws

from dlsm_plugin.analytic import vws
from dlsm_plugin.errors import SceneError
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.sources.pulses import HalfSine, SineCycles

F = 20e3  # the paper's pulse frequency (Hz)
W0 = 2.0 * math.pi * F
CP, Z = PAPER_ROCK.Cp, PAPER_ROCK.Z
LAM = CP / F  # wavelength (m)
DT = 1.0 / (2000 * F)  # 1000 samples per half-sine


def kn_of(Kn):
    """Joint stiffness (Pa/m) for a normalised stiffness Kn = kn/(omega Z) at 20 kHz."""
    return Kn * W0 * Z


# --------------------------------------------------------------------------- independent solvers
def single_joint_ode(v_i, dt, kn, Z):
    """Transmitted velocity of one joint by integrating its ODE exactly for linear-in-time input.

    Derivation (tension positive, right-going wave sigma = -Z v, left-going sigma = +Z v): at the
    joint, stress continuity -Z v_i + Z v_r = -Z v_t gives v_r = v_i - v_t; the time derivative of
    u+ - u- = sigma/kn gives v_t - (v_i + v_r) = -(Z/kn) dv_t/dt, hence
        tau dv_t/dt + v_t = v_i,  tau = Z / (2 kn).
    With v_i linear on each step the update is exact:
        y+ = E y + (1 - E) u_n + (u_{n+1} - u_n)(1 - tau (1 - E)/h),  E = exp(-h/tau).
    """
    tau = Z / (2.0 * kn)
    E = math.exp(-dt / tau)
    g = 1.0 - tau * (1.0 - E) / dt
    y = np.zeros_like(v_i)
    for n in range(v_i.size - 1):
        y[n + 1] = E * y[n] + (1.0 - E) * v_i[n] + (v_i[n + 1] - v_i[n]) * g
    return y


def joints_characteristics(v_i, dt, kn, delays, Z):
    """Time-domain delay-line solver for N joints (integer-sample spacings, >= 1 sample).

    At joint j with incoming right-going a and left-going b, w = sigma/Z + a obeys
    tau_j dw/dt + w = b - a (tau_j = Z/(2 kn_j)); the outgoing waves are c = a + w (to the left)
    and d = b - w (to the right). Derived like ``single_joint_ode``; for b = 0 it reduces to it.
    Returns (transmitted just after the last joint, reflected at the first joint).
    """
    kn = np.asarray(kn, float)
    n_j, nt = kn.size, v_i.size
    tau = Z / (2.0 * kn)
    E = np.exp(-dt / tau)
    g = 1.0 - tau * (1.0 - E) / dt
    d = np.zeros((n_j, nt))
    c = np.zeros((n_j, nt))
    w = np.zeros(n_j)
    u_prev = np.zeros(n_j)
    m = np.asarray(delays, int)
    for n in range(1, nt):
        a = np.empty(n_j)
        b = np.zeros(n_j)
        a[0] = v_i[n]
        for j in range(1, n_j):
            a[j] = d[j - 1, n - m[j - 1]] if n >= m[j - 1] else 0.0
            b[j - 1] = c[j, n - m[j - 1]] if n >= m[j - 1] else 0.0
        u = b - a
        w = E * w + (1.0 - E) * u_prev + (u - u_prev) * g
        u_prev = u
        d[:, n] = b - w
        c[:, n] = a + w
    return d[-1], c[0]


def transfer_matrix(omega, kn, positions, Z, Cp):
    """(T, R) by a product of 2x2 matrices on (right, left) amplitudes: exact but unstable at
    high frequency and large N, so only used here at low frequency for 3 joints."""
    A = np.array([[1.0, 1.0], [-Z, Z]], dtype=complex)  # (a, b) -> (v, sigma)
    Ai = np.linalg.inv(A)
    out_T, out_R = [], []
    for om in np.atleast_1d(omega):
        M = np.eye(2, dtype=complex)
        for j, k in enumerate(kn):
            J = np.array([[1.0, 1j * om / k], [0.0, 1.0]])  # v+ = v- + i omega sigma / kn
            M = Ai @ J @ A @ M
            if j < len(kn) - 1:
                s = positions[j + 1] - positions[j]
                M = np.diag([np.exp(-1j * om * s / Cp), np.exp(1j * om * s / Cp)]) @ M
        R = -M[1, 0] / M[1, 1]
        out_T.append(M[0, 0] + M[0, 1] * R)
        out_R.append(R)
    return np.array(out_T), np.array(out_R)


def rel_l2(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


# --------------------------------------------------------------------------- single joint
def test_t1_closed_form_and_complex_agree():
    Kn = np.array([1e-3, 0.1, 0.5, 1.0, 10.0, 1e6])
    T1, R1 = vws.t1_complex(W0, Kn * W0 * Z, Z)
    # same formula family, different algebra: agreement to round-off
    assert np.allclose(np.abs(T1), vws.t1_harmonic(Kn), rtol=1e-13, atol=0)
    assert np.allclose(R1, 1.0 - T1, rtol=0, atol=1e-15)
    assert vws.t1_harmonic(0.5) == pytest.approx(1 / math.sqrt(2), rel=1e-15)
    assert vws.t1_harmonic(0.0) == 0.0 and vws.t1_harmonic(np.inf) == 1.0
    assert vws.t1_complex(0.0, 1e9, Z) == (1 + 0j, 0j)


@pytest.mark.parametrize("Kn", [0.2, 0.5, 2.0])
def test_long_sine_steady_state_matches_t1(Kn):
    """A 40-cycle sine: after the start-up transient (decays as exp(-t/tau), tau = 1/(2 omega Kn),
    i.e. by e^-50 or more after 20 cycles) the transmitted wave is T1(omega) times the incident.
    The sampled sinusoid lies inside the band, so the FFT applies T1(omega) exactly; a
    least-squares fit of sin/cos over cycles 20-35 then recovers |T1| and its phase (measured
    errors ~1e-11). Tolerance 1e-8 leaves room for the aliasing of the start/end transients."""
    dt = 1.0 / (200 * F)
    res = vws.transmitted_transient(SineCycles(F, 1.0, 40.0), dt, kn_of(Kn), [0.0])
    sel = (res.time >= 20 / F) & (res.time <= 35 / F)
    t = res.time[sel]
    basis = np.column_stack([np.sin(W0 * t), np.cos(W0 * t)])
    (s, c), *_ = np.linalg.lstsq(basis, res.transmitted[sel], rcond=None)
    amp = math.hypot(s, c)
    assert amp == pytest.approx(vws.t1_harmonic(Kn), abs=1e-8)
    # phase: v_t = Im(T1 e^{i w t}) = |T1| sin(w t + arg T1)
    T1, _ = vws.t1_complex(W0, kn_of(Kn), Z)
    assert math.atan2(c, s) == pytest.approx(np.angle(T1), abs=1e-8)


@pytest.mark.parametrize("kn", [400e9, 2000e9, 50e9])
def test_single_joint_matches_time_domain_ode(kn):
    """VWS (FFT) against the exact integration of the joint ODE on the same samples. Both see
    the half-sine's slope jumps, so they differ by O((omega dt)^2): measured <= 6e-6 relative L2
    at 2000 samples per period. The bound 1e-4 is well inside the brief's 1e-3 and still far
    above round-off; a wrong relaxation time (e.g. Z/kn) gives ~1e-1."""
    t_end = 6.0 / F
    res = vws.transmitted_transient(HalfSine(F), DT, kn, [0.0], t_end=t_end)
    ref_t = single_joint_ode(res.incident, DT, kn, Z)
    assert rel_l2(res.transmitted, ref_t) < 1e-4
    assert rel_l2(res.reflected, res.incident - ref_t) < 1e-4  # R = 1 - T


def test_paper_table1_case():
    """Table 1 (kn = 400 GPa/m, 20 kHz half-sine, paper rock): the exact peak ratio is 0.6625
    (formulation.md section 4); the DLSM values 0.6518-0.6558 sit 1-1.6 % below it. The ratio
    changes by < 1e-5 between 500 and 8000 samples per period, so 1e-4 is a sampling-safe bound."""
    res = vws.transmitted_transient(HalfSine(F), DT, 400e9, [0.0], PAPER_ROCK)
    assert res.T == pytest.approx(0.6625, abs=1e-4)
    assert vws.t1_harmonic(vws.normalized_stiffness(400e9, F, Z)) == pytest.approx(0.58164, abs=1e-5)
    assert res.wrap_error < 1e-7


# --------------------------------------------------------------------------- limits
def test_soft_joint_transmits_nothing():
    """Kn = 1e-4: the joint passes only v_t ~ (2 kn / Z) * displacement, a peak of order
    2 Kn * 2 = 4e-4, so the peak ratio is below 1e-3, and it reflects the pulse like a free face
    (v_r = v_i - v_t, pointwise within 1e-3; an L2 norm would weigh the long weak tail)."""
    res = vws.transmitted_transient(HalfSine(F), DT, kn_of(1e-4), [0.0, 0.3 * LAM])
    assert res.T < 1e-3
    assert np.max(np.abs(res.reflected - res.incident)) < 1e-3


def test_stiff_joints_pass_intact_pulse_delayed():
    """Kn = 1e6 at three joints: 1 - T1 ~ 1/(2 Kn) = 5e-7 per joint, so the transmitted wave is
    the incident shifted by the travel time 2 s / Cp, to 1e-4 of the peak (and R ~ 0)."""
    s = 0.3 * LAM
    res = vws.transmitted_transient(HalfSine(F), DT, kn_of(1e6), [0.0, s, 2 * s])
    expected = HalfSine(F)(res.time - 2 * s / CP)
    assert np.max(np.abs(res.transmitted - expected)) < 1e-4
    assert res.T == pytest.approx(1.0, abs=1e-4)
    assert res.R < 1e-4
    assert res.delay == pytest.approx(2 * s / CP, rel=1e-14)


def test_close_joints_act_as_one_joint_of_kn_over_n():
    """N joints at spacing s << lambda are springs in series: kn/N. The stack thickness
    L = (N-1) s adds the delay L/Cp (removed below) and an O(omega s / Cp) error, amplified by the
    reverberations between the strongly reflecting joints: measured 2.6e-3 (T) and 3.9e-3 (R) at
    5 f for N = 5, s = lambda/20000, and 10x less at s/10 (first order). Bounds: 5e-3 on the
    spectrum, the error ratio at s/10 below 0.15, and 1e-3 on the peak ratio."""
    n, kn = 5, 1000e9
    w = np.linspace(0.0, 5 * W0, 501)
    T1, R1 = vws.t1_complex(w, kn / n, Z)

    def errors(s):
        x = vws.joint_set_positions(n, s)
        T, R = vws.transfer_functions(w, kn, x, Z, CP)
        return (np.max(np.abs(T - T1 * np.exp(-1j * w * x[-1] / CP))), np.max(np.abs(R - R1)))

    s = LAM / 20000
    eT, eR = errors(s)
    assert eT < 5e-3 and eR < 5e-3
    eT10, eR10 = errors(s / 10)
    assert eT10 < 0.15 * eT and eR10 < 0.15 * eR
    res_n = vws.transmitted_transient(HalfSine(F), DT, kn, vws.joint_set_positions(n, s))
    res_1 = vws.transmitted_transient(HalfSine(F), DT, kn / n, [0.0])
    assert res_n.T == pytest.approx(res_1.T, abs=1e-3)
    # and it differs clearly from a single joint of kn (the check can fail)
    assert abs(res_n.T - vws.transmitted_transient(HalfSine(F), DT, kn, [0.0]).T) > 0.1


# --------------------------------------------------------------------------- multi-joint checks
def test_recursion_matches_transfer_matrix_at_low_frequency():
    """For 3 joints and omega <= 3 omega_0 the matrix product keeps ~12 digits; the recursion must
    agree to 1e-9 (both are exact sums of all multiple reflections)."""
    x = np.array([0.0, 0.13 * LAM, 0.5 * LAM])
    kn = np.array([400e9, 1000e9, 2500e9])
    w = np.linspace(0.0, 3 * W0, 301)
    T, R = vws.transfer_functions(w, kn, x, Z, CP)
    Tm, Rm = transfer_matrix(w, kn, x, Z, CP)
    assert np.max(np.abs(T - Tm)) < 1e-9
    assert np.max(np.abs(R - Rm)) < 1e-9


def test_joints_match_time_domain_characteristics():
    """Three joints with different kn and spacings of 311 and 537 samples (all multiple
    reflections show up inside 8 periods): VWS against the delay-line ODE solver. Same
    O((omega dt)^2) sampling error as the single joint, measured 1e-5 at 1000 samples per
    period: bound 1e-4 relative L2 (dropping the multiple reflections costs ~1e-1)."""
    dt = 1.0 / (1000 * F)
    m = [311, 537]
    x = np.concatenate([[0.0], np.cumsum(m) * dt * CP])
    kn = [400e9, 1500e9, 800e9]
    res = vws.transmitted_transient(HalfSine(F), dt, kn, x, t_end=8.0 / F)
    ref_t, ref_r = joints_characteristics(res.incident, dt, kn, m, Z)
    assert rel_l2(res.transmitted, ref_t) < 1e-4
    assert rel_l2(res.reflected, ref_r) < 1e-4


def test_observe_offset_is_a_pure_delay():
    """Observing 40 samples of travel beyond the outer joints shifts both waves by 40 samples."""
    x = vws.joint_set_positions(4, 0.2 * LAM)
    base = vws.transmitted_transient(HalfSine(F), DT, 1000e9, x, t_end=8 / F)
    off = vws.transmitted_transient(HalfSine(F), DT, 1000e9, x, t_end=8 / F, observe_offset=40 * DT * CP)
    assert np.max(np.abs(off.transmitted[40:] - base.transmitted[:-40])) < 1e-9
    assert np.max(np.abs(off.reflected[40:] - base.reflected[:-40])) < 1e-9
    assert np.all(off.reflected[:40] == 0.0)


def test_sampled_input_equals_callable_input():
    """Samples instead of a pulse: same result up to the band-limited fractional delay (spacing
    is not a whole number of samples here): measured 7e-7 of the peak, bound 1e-5."""
    x = vws.joint_set_positions(8, 0.2 * LAM + 0.37 * DT * CP)
    a = vws.transmitted_transient(HalfSine(F), DT, 2000e9, x)
    b = vws.transmitted_transient(a.incident[:1002], DT, 2000e9, x, t_end=a.time[-1])
    assert np.max(np.abs(a.transmitted - b.transmitted)) < 1e-5
    assert b.T == pytest.approx(a.T, abs=1e-5)


# --------------------------------------------------------------------------- energy, stability
@pytest.mark.parametrize("n", [2, 7, 30])
def test_energy_conservation_per_frequency(n):
    """Lossless joints: |T|^2 + |R|^2 = 1 at every omega (velocity = energy flux / Z), to
    round-off (1e-10 for up to 30 joints)."""
    rng = np.random.default_rng(n)
    x = np.cumsum(rng.uniform(0.01, 1.0, n)) * LAM
    kn = kn_of(10.0 ** rng.uniform(-2, 2, n))
    w = np.linspace(0.0, 20 * W0, 4001)
    T, R = vws.transfer_functions(w, kn, x, Z, CP)
    assert np.max(np.abs(np.abs(T) ** 2 + np.abs(R) ** 2 - 1.0)) < 1e-10


@settings(max_examples=25, deadline=None)
@given(
    st.lists(st.floats(0.001, 2.0), min_size=1, max_size=12),
    st.lists(st.floats(-3.0, 6.0), min_size=1, max_size=12),
    st.floats(0.0, 100.0),
)
def test_energy_conservation_property(spacings_in_lambda, log_Kn, w_over_w0):
    n = min(len(spacings_in_lambda), len(log_Kn))
    x = np.concatenate([[0.0], np.cumsum(spacings_in_lambda[: n - 1])]) * LAM
    T, R = vws.transfer_functions(w_over_w0 * W0, kn_of(10.0 ** np.array(log_Kn[:n])), x, Z, CP)
    assert abs(abs(T) ** 2 + abs(R) ** 2 - 1.0) < 1e-10


@pytest.mark.parametrize("Kn", [1e-3, 1.0, 1e6])
def test_stability_100_joints_high_frequency(Kn):
    """N = 100, omega up to 100 omega_0: finite, bounded by 1 (+ round-off), energy kept."""
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.uniform(0.05, 1.0, 100)) * LAM
    w = np.linspace(0.0, 100 * W0, 20001)
    T, R = vws.transfer_functions(w, kn_of(Kn), x, Z, CP)
    assert np.all(np.isfinite(T)) and np.all(np.isfinite(R))
    assert np.max(np.abs(T)) <= 1.0 + 1e-12 and np.max(np.abs(R)) <= 1.0 + 1e-12
    assert np.max(np.abs(np.abs(T) ** 2 + np.abs(R) ** 2 - 1.0)) < 1e-9
    assert T[0] == 1.0 and R[0] == 0.0


def test_transient_stack_of_30_joints_is_clean():
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.uniform(0.05, 0.5, 30)) * LAM
    res = vws.transmitted_transient(HalfSine(F), 1.0 / (500 * F), 1000e9, x)
    assert np.all(np.isfinite(res.transmitted)) and 0.0 < res.T < 1.0
    assert res.wrap_error < 1e-7
    # nothing arrives before the travel time (causality; 1e-6 allows FFT round-off)
    assert np.max(np.abs(res.transmitted[res.time < res.delay - 1e-12])) < 1e-6


# --------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "call, key",
    [
        (lambda: vws.transfer_functions(W0, -1.0, [0.0], Z, CP), "vws.kn"),
        (lambda: vws.transfer_functions(W0, [1e9, 1e9], [0.0, 1.0, 2.0], Z, CP), "vws.kn"),
        (lambda: vws.transfer_functions(W0, 1e9, [0.0, 0.0], Z, CP), "vws.positions"),
        (lambda: vws.joint_set_positions(0, 1.0), "vws.n_joints"),
        (lambda: vws.joint_set_positions(2.5, 1.0), "vws.n_joints"),
        (lambda: vws.joint_set_positions(3, -0.1), "vws.spacing"),
        (lambda: vws.joint_set_positions(3), "vws.spacing"),
        (lambda: vws.spacing_from_xi(0.0, F, CP), "vws.xi"),
        (lambda: vws.spacing_from_xi(0.2, -F, CP), "vws.frequency"),
        (lambda: vws.wavelength(0.0, CP), "vws.frequency"),
        (lambda: vws.t1_harmonic(-1.0), "vws.Kn"),
        (lambda: vws.transmitted_transient(HalfSine(F), 0.0, 1e9, [0.0]), "vws.dt"),
        (lambda: vws.transmitted_transient(np.zeros(10), DT, 1e9, [0.0]), "vws.pulse"),
        (lambda: vws.transmitted_transient(HalfSine(F), DT, 1e9, [0.0], observe_offset=-1), "vws.observe_offset"),
    ],
)
def test_bad_inputs_raise_scene_error(call, key):
    with pytest.raises(SceneError) as exc:
        call()
    assert exc.value.key == key and key in str(exc.value)


# --------------------------------------------------------------------------- CLI
@pytest.fixture
def parser():
    p = argparse.ArgumentParser(prog="dlsm")
    cli_vws.add_parser(p.add_subparsers(dest="command"))
    return p


def run_cli(parser, argv, capsys):
    rc = cli_vws.run(parser.parse_args(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_json_paper_fig9_case(parser, capsys):
    rc, out, _ = run_cli(
        parser,
        [
            "vws",
            "--kn",
            "1000e9",
            "--joints",
            "8",
            "--xi",
            "0.2",
            "--frequency",
            "20e3",
            "--pulse",
            "half-sine",
            "--json",
        ],
        capsys,
    )
    assert rc == 0
    d = json.loads(out)
    spacing = 0.2 * LAM
    ref = vws.transmitted_transient(HalfSine(F), DT, 1000e9, vws.joint_set_positions(8, spacing))
    assert d["T"] == pytest.approx(ref.T, rel=1e-12)
    assert 0.0 < d["T"] < 1.0
    assert d["Kn"] == pytest.approx(1000e9 / (W0 * Z), rel=1e-12)
    assert d["T1_harmonic"] == pytest.approx(vws.t1_harmonic(d["Kn"]), rel=1e-12)
    assert d["spacing"] == pytest.approx(spacing, rel=1e-12)
    assert d["wavelength"] == pytest.approx(LAM, rel=1e-12)
    assert d["material"]["Cp"] == pytest.approx(CP) and d["material"]["Z"] == pytest.approx(Z)
    assert d["joints"] == 8


def test_cli_spacing_equals_xi_and_material_flags(parser, capsys):
    common = ["vws", "--kn", "2000e9", "--joints", "3", "--frequency", "20e3", "--json"]
    _, a, _ = run_cli(parser, common + ["--xi", "0.25"], capsys)
    _, b, _ = run_cli(parser, common + ["--spacing", str(0.25 * LAM)], capsys)
    assert json.loads(a)["T"] == pytest.approx(json.loads(b)["T"], abs=1e-9)
    _, c, _ = run_cli(
        parser,
        common + ["--xi", "0.25", "--density", "2700", "--youngs-modulus", "50e9", "--poisson-ratio", "0.25"],
        capsys,
    )
    mc = json.loads(c)["material"]
    assert mc["Cp"] == pytest.approx(Material(2700, 50e9, 0.25).Cp)
    assert json.loads(c)["T"] != pytest.approx(json.loads(a)["T"], abs=1e-3)


def test_cli_human_summary_and_files(parser, capsys, tmp_path):
    csv_path = tmp_path / "w.csv"
    rc, out, _ = run_cli(parser, ["vws", "--kn", "400e9", "--frequency", "20e3", "--out", str(csv_path)], capsys)
    assert rc == 0 and "peak ratio T = 0.6625" in out
    with open(csv_path) as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].startswith("#")]
    assert rows[0] == ["time", "incident", "transmitted", "reflected"]
    data = np.array(rows[1:], dtype=float)
    assert np.max(np.abs(data[:, 2])) / np.max(np.abs(data[:, 1])) == pytest.approx(0.6625, abs=1e-4)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # atomic: no leftovers
    h5py = pytest.importorskip("h5py")
    h5_path = tmp_path / "w.h5"
    assert (
        run_cli(
            parser,
            [
                "vws",
                "--kn",
                "400e9",
                "--frequency",
                "20e3",
                "--pulse",
                "sine",
                "--cycles",
                "2",
                "--amplitude",
                "3",
                "--out",
                str(h5_path),
            ],
            capsys,
        )[0]
        == 0
    )
    with h5py.File(h5_path) as h5:
        assert set(h5) == {"time", "incident", "transmitted", "reflected"}
        assert np.max(np.abs(h5["incident"][:])) == pytest.approx(3.0, rel=1e-6)
        assert h5.attrs["joints"] == 1


@pytest.mark.parametrize(
    "argv, key",
    [
        (["--kn", "-5", "--frequency", "20e3"], "--kn"),
        (["--kn", "1e12", "--joints", "3", "--frequency", "20e3"], "--xi/--spacing"),
        (["--kn", "1e12", "--joints", "3", "--xi", "0.2", "--spacing", "0.1", "--frequency", "20e3"], "--xi/--spacing"),
        (["--kn", "1e12", "--joints", "0", "--frequency", "20e3"], "--joints"),
        (["--kn", "1e12", "--joints", "2", "--xi", "-0.2", "--frequency", "20e3"], "vws.xi"),
        (["--kn", "1e12", "--frequency=-20e3"], "vws.frequency"),
        (["--kn", "1e12", "--frequency", "20e3", "--poisson-ratio", "0.5"], "material.poisson_ratio"),
        (["--kn", "1e12", "--frequency", "20e3", "--out", "w.txt"], "--out"),
    ],
)
def test_cli_errors_exit_2(parser, capsys, argv, key):
    rc, out, err = run_cli(parser, ["vws"] + argv, capsys)
    assert rc == 2 and out == ""
    assert err.startswith("error: ") and key in err
