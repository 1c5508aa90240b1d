"""Virtual wave source (VWS): analytical P-wave transmission across parallel joints.

A normally incident P-wave crosses N parallel linear-elastic joints in an elastic rock of
impedance Z = rho Cp (formulation.md section 5; Zhu et al. 2011, section 3). Each joint follows the
displacement-discontinuity law: stress continuous, u+ - u- = sigma / kn (kn in Pa/m). With the time
dependence exp(+i omega t) (numpy's inverse-FFT convention) a single joint has, for particle
velocity,

    T1 = 2 kn / (2 kn + i omega Z),   R1 = i omega Z / (2 kn + i omega Z) = 1 - T1,     (VWS-1)
    |T1| = 2 Kn / sqrt(1 + 4 Kn^2),   Kn = kn / (omega Z).                               (VWS-2)

In the time domain the transmitted velocity of one joint obeys (Z / (2 kn)) dv_t/dt + v_t = v_i.

Each arrival at a joint is a virtual wave source emitting one reflected and one transmitted wave;
summing all inter-joint reflections per frequency gives the stack coefficients. They are built
from the last joint backwards with bounded coefficients (never a product of 2x2 transfer
matrices, which loses all digits at high frequency and large N):

    R_N = r_N,  T_N = t_N,
    D_j = 1 - r_j R_{j+1} p_j^2,   p_j = exp(-i omega s_j / Cp),  s_j = x_{j+1} - x_j,
    R_j = r_j + t_j^2 p_j^2 R_{j+1} / D_j,   T_j = t_j p_j T_{j+1} / D_j.                (VWS-3)

T = T_1 maps the incident velocity at joint 1 to the transmitted velocity just after joint N
(so it contains the delay sum(s_j)/Cp); R = R_1 is the reflected velocity at joint 1. The
transient (VWS-4) is the inverse FFT of the incident spectrum times T (or R).

Everything is in SI units: omega in rad/s, kn in Pa/m, positions in m, Z in kg/(m^2 s), Cp in m/s.
This module is the analytic reference only; it does not touch the particle solver.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.analytic.spectral import default_t_end, filtered_transients, incident_samples
from dlsm_plugin.material import PAPER_ROCK, Material

__all__ = [
    "VWSResult",
    "joint_set_positions",
    "normalized_stiffness",
    "shear_transient",
    "spacing_from_xi",
    "t1_complex",
    "t1_harmonic",
    "transfer_functions",
    "transmitted_transient",
    "wavelength",
]


# --------------------------------------------------------------------------- validation helpers
def _array_check(key: str, values, lo: float, lo_open: bool, allow_inf: bool = False) -> np.ndarray:
    """Return ``values`` as a float array, raising SceneError naming the first bad entry."""
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise SceneError(key, values, "must be a number or an array of numbers") from None
    bad = np.isnan(arr) | (arr <= lo if lo_open else arr < lo)
    if not allow_inf:
        bad |= np.isinf(arr)
    if np.any(bad):
        v = arr.reshape(-1)[np.flatnonzero(bad.reshape(-1))[0]]
        op = "<" if lo_open else "<="
        fin = "" if allow_inf else " (finite)"
        raise SceneError(key, float(v), f"allowed {lo:g} {op} value{fin}")
    return arr


def _check_int(key: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if not (isinstance(value, float) and value.is_integer()):
            raise SceneError(key, value, f"must be an integer >= {lo}")
    if int(value) < lo:
        raise SceneError(key, value, f"must be an integer >= {lo}")
    return int(value)


def _positions(positions, key: str = "vws.positions") -> np.ndarray:
    try:
        x = np.atleast_1d(np.asarray(positions, dtype=float))
    except (TypeError, ValueError):
        raise SceneError(key, positions, "must be an array of joint positions (m)") from None
    if x.ndim != 1 or x.size < 1:
        raise SceneError(key, positions, "must be a 1-D array of at least one joint position (m)")
    if not np.all(np.isfinite(x)):
        raise SceneError(key, positions, "positions must be finite numbers (m)")
    if x.size > 1 and np.any(np.diff(x) <= 0.0):
        raise SceneError(key, positions, "positions must increase strictly (spacing > 0)")
    return x


def _kn_per_joint(kn, n: int, key: str = "vws.kn") -> np.ndarray:
    k = _array_check(key, kn, 0.0, True)
    if k.ndim == 0:
        return np.full(n, float(k))
    k = k.reshape(-1)
    if k.size == 1:
        return np.full(n, float(k[0]))
    if k.size != n:
        raise SceneError(key, kn, f"give one kn (Pa/m) or one per joint ({n} values)")
    return k


# --------------------------------------------------------------------------- single joint
def normalized_stiffness(kn: float, frequency: float, Z: float) -> float:
    """Normalised joint stiffness Kn = kn / (omega Z), omega = 2 pi f (Fig 7 abscissa)."""
    kn = require_range("vws.kn", kn, 0.0, None)
    f = require_range("vws.frequency", frequency, 0.0, None)
    Z = require_range("vws.Z", Z, 0.0, None)
    return kn / (2.0 * math.pi * f * Z)


def t1_harmonic(Kn):
    """Closed-form |T1| = 2 Kn / sqrt(1 + 4 Kn^2) (VWS-2).

    Args:
        Kn: normalised stiffness kn / (omega Z) >= 0 (scalar or array; inf gives 1).

    Returns:
        |T1| with the shape of ``Kn`` (float for a scalar), evaluated as
        1 / sqrt(1 + 1/(2 Kn)^2) so huge Kn does not overflow.
    """
    k = _array_check("vws.Kn", Kn, 0.0, False, allow_inf=True)
    with np.errstate(divide="ignore"):
        out = 1.0 / np.sqrt(1.0 + (0.5 / k) ** 2)
    return float(out) if out.ndim == 0 else out


def t1_complex(omega, kn, Z):
    """Complex single-joint coefficients for particle velocity (VWS-1).

    Args:
        omega: angular frequency (rad/s), scalar or array; 0 gives T1 = 1, R1 = 0.
        kn: joint normal stiffness (Pa/m), > 0.
        Z: rock impedance rho Cp (kg/(m^2 s)), > 0.

    Returns:
        (T1, R1): T1 = 2kn/(2kn + i omega Z), R1 = i omega Z/(2kn + i omega Z), both complex,
        each computed directly (not as 1 - other) so tiny values keep their digits.
    """
    w = _array_check("vws.omega", omega, -np.inf, True)
    k = _array_check("vws.kn", kn, 0.0, True)
    Z = require_range("vws.Z", Z, 0.0, None)
    den = 2.0 * k + 1j * w * Z
    T1, R1 = 2.0 * k / den, 1j * w * Z / den
    if T1.ndim == 0:
        return complex(T1), complex(R1)
    return T1, R1


# --------------------------------------------------------------------------- joint stack
def _stack(
    omega: np.ndarray,
    kn: np.ndarray,
    spacings: np.ndarray,
    Z: float,
    Cp: float,
    include_delay: bool = True,
    block: int = 4096,
):
    """Backward recursion (VWS-3) over the joints; returns (T, R) arrays over omega.

    ``omega`` may be complex with Im(omega) <= 0 (the causal half-plane): then |p_j| <= 1 and the
    coefficients stay bounded. With ``include_delay=False`` the pure propagation factor
    exp(-i omega sum(s)/Cp) is left out of T (the transient solver applies it as a time shift).
    The frequencies are processed in blocks of ``block`` so the work arrays stay in cache.
    """
    w = np.asarray(omega).reshape(-1)  # real, or complex omega - i sigma (exponential window)
    T_out = np.empty(w.shape, dtype=complex)
    R_out = np.empty(w.shape, dtype=complex)
    kn = np.asarray(kn, dtype=float)
    spacings = np.asarray(spacings, dtype=float)
    for lo in range(0, w.size, block):
        T_out[lo : lo + block], R_out[lo : lo + block] = _stack_block(
            w[lo : lo + block], kn, spacings, Z, Cp, include_delay
        )
    return T_out, R_out


def _stack_block(
    w: np.ndarray, kn, spacings, Z: float, Cp: float, include_delay: bool
) -> tuple[np.ndarray, np.ndarray]:
    iwZ = 1j * w * Z
    joint_cache: dict[float, tuple] = {}  # kn -> (t, r, t^2): joint sets usually share kn
    phase_cache: dict[float, tuple] = {}  # s -> (p, p^2)

    def joint(kj):
        if kj not in joint_cache:
            x = iwZ * (0.5 / kj)  # i omega Z / (2 kn)
            t = 1.0 / (1.0 + x)  # = 2kn / (2kn + i omega Z); t(0) = 1 exactly
            joint_cache[kj] = (t, x * t, t * t)  # r = x t, full relative accuracy when small
        return joint_cache[kj]

    def phase(sj):
        if sj not in phase_cache:
            p = np.exp(-1j * w * (sj / Cp))
            phase_cache[sj] = (p, p * p)
        return phase_cache[sj]

    t, r, _ = joint(float(kn[-1]))
    T, R = t.copy(), r.copy()
    p2R = np.empty_like(R)
    inv_D = np.empty_like(R)
    for j in range(kn.size - 2, -1, -1):
        t, r, t2 = joint(float(kn[j]))
        p, p2 = phase(float(spacings[j]))
        np.multiply(p2, R, out=p2R)
        np.multiply(r, p2R, out=inv_D)
        np.subtract(1.0, inv_D, out=inv_D)
        np.divide(1.0, inv_D, out=inv_D)  # 1/D; |r|, |R|, |p| <= 1 and D = 0 only if all are 1
        np.multiply(p2R, inv_D, out=p2R)
        np.multiply(p2R, t2, out=p2R)
        np.add(r, p2R, out=R)
        np.multiply(T, inv_D, out=T)
        np.multiply(T, t, out=T)
        if include_delay:
            np.multiply(T, p, out=T)
    return T, R


def transfer_functions(omega, kn, positions, Z, Cp):
    """Stack transmission and reflection coefficients for N parallel joints (VWS-3).

    All inter-joint multiple reflections are included, for any spacings and per-joint kn.

    Args:
        omega: angular frequencies (rad/s), scalar or array (0 gives T = 1, R = 0).
        kn: joint normal stiffness (Pa/m), one value or one per joint, each > 0.
        positions: joint positions along the propagation direction (m), strictly increasing.
        Z: rock impedance rho Cp (kg/(m^2 s)).
        Cp: P-wave speed (m/s).

    Returns:
        (T, R) complex arrays shaped like ``omega``: T is the transmitted particle velocity just
        after the last joint per unit incident velocity at the first joint (it includes the
        phase exp(-i omega (x_N - x_1)/Cp)); R is the reflected particle velocity at the first
        joint. |T|^2 + |R|^2 = 1 for every omega.
    """
    x = _positions(positions)
    k = _kn_per_joint(kn, x.size)
    Z = require_range("vws.Z", Z, 0.0, None)
    Cp = require_range("vws.Cp", Cp, 0.0, None)
    w = _array_check("vws.omega", omega, -np.inf, True)
    T, R = _stack(np.atleast_1d(w), k, np.diff(x), Z, Cp, include_delay=True)
    if w.ndim == 0:
        return complex(T[0]), complex(R[0])
    return T.reshape(w.shape), R.reshape(w.shape)


# --------------------------------------------------------------------------- geometry helpers
def wavelength(frequency: float, Cp: float) -> float:
    """Incident wavelength lambda = Cp / f (m)."""
    f = require_range("vws.frequency", frequency, 0.0, None)
    return require_range("vws.Cp", Cp, 0.0, None) / f


def spacing_from_xi(xi: float, frequency: float, Cp: float) -> float:
    """Joint spacing s = xi lambda = xi Cp / f from the paper's xi = s / lambda (Fig 9)."""
    xi = require_range("vws.xi", xi, 0.0, None)
    return xi * wavelength(frequency, Cp)


def joint_set_positions(n_joints: int, spacing: float | None = None, start: float = 0.0):
    """Positions start + j * spacing, j = 0..n_joints-1, of an evenly spaced joint set (m).

    ``spacing`` may be omitted for a single joint.
    """
    n = _check_int("vws.n_joints", n_joints, 1)
    start = require_range("vws.start", start)
    if n == 1 and spacing is None:
        return np.array([start])
    if spacing is None:
        raise SceneError("vws.spacing", None, f"needed for {n} joints: allowed 0 < value (m)")
    s = require_range("vws.spacing", spacing, 0.0, None)
    return start + s * np.arange(n, dtype=float)


# --------------------------------------------------------------------------- transient (VWS-4)
@dataclass(frozen=True)
class VWSResult:
    """Transient VWS solution on a uniform time grid.

    Attributes:
        time: t (s); t = 0 is when the incident pulse starts at the first joint.
        incident: incident particle velocity at the first joint.
        transmitted: transmitted particle velocity observed ``observe_offset`` after the last
            joint (delay (x_N - x_1 + offset)/Cp included).
        reflected: reflected particle velocity observed ``observe_offset`` before the first joint.
        T: peak ratio max|transmitted| / max|incident| (the paper's |T_N|).
        R: peak ratio max|reflected| / max|incident|.
        delay: pure propagation delay (x_N - x_1 + observe_offset) / Cp of the transmitted wave (s).
        observe_offset: observation distance from the outer joints (m).
        wrap_error: estimated circular-convolution (wrap-around) error relative to max|incident|.
    """

    time: np.ndarray
    incident: np.ndarray
    transmitted: np.ndarray
    reflected: np.ndarray
    T: float
    R: float
    delay: float
    observe_offset: float
    wrap_error: float

    @property
    def dt(self) -> float:
        return float(self.time[1] - self.time[0]) if self.time.size > 1 else 0.0


def transmitted_transient(
    pulse_or_samples,
    dt: float,
    kn,
    positions,
    material: Material | None = None,
    *,
    observe_offset: float = 0.0,
    t_end: float | None = None,
    wrap_tol: float = 1e-8,
    max_fft: int = 1 << 23,
) -> VWSResult:
    """Transient transmitted and reflected waves across the joints (VWS-4).

    The incident velocity is sampled, Fourier transformed (zero padded), multiplied by T or R
    (VWS-3) and transformed back. The pure delays (x_N - x_1 + offset)/Cp and offset/Cp are applied
    exactly: a callable pulse is sampled on the shifted grid t - delay, an array is shifted by whole
    samples plus a phase for the fraction. Wrap-around is suppressed by an exponential window
    (complex frequency omega - i sigma, exact for the causal T and R; images weighted by 1e-10)
    and checked: the FFT length doubles until the change on the output window is below
    ``wrap_tol`` times the peak incident velocity.

    Args:
        pulse_or_samples: a pulse (callable v(t) with ``duration``, e.g. from
            :func:`dlsm_plugin.sources.pulses.make_pulse`) or incident velocity samples at t = n dt.
        dt: sampling step (s), > 0.
        kn: joint normal stiffness (Pa/m), one value or one per joint.
        positions: joint positions (m), strictly increasing.
        material: the rock (Cp, Z); defaults to the paper's rock.
        observe_offset: distance (m, >= 0) after the last joint where the transmitted wave is
            observed and before the first joint where the reflected wave is observed.
        t_end: end of the output window (s); default covers the delay, twice the pulse and ten
            joint relaxation times sum(Z / (2 kn)) (capped at 100 pulse durations).
        wrap_tol: accepted wrap-around error relative to max|incident|.
        max_fft: largest FFT length: a window that needs more raises SceneError; if the
            wrap-around check has not converged there, a RuntimeWarning is issued.

    Returns:
        A :class:`VWSResult`.
    """
    mat = PAPER_ROCK if material is None else material
    return _transient(
        pulse_or_samples, dt, kn, positions, float(mat.Z), float(mat.Cp), observe_offset, t_end, wrap_tol, max_fft
    )


def shear_transient(
    pulse_or_samples,
    dt: float,
    ks,
    positions,
    material: Material | None = None,
    *,
    incidence_deg: float = 0.0,
    observe_offset: float = 0.0,
    t_end: float | None = None,
    wrap_tol: float = 1e-8,
    max_fft: int = 1 << 23,
) -> VWSResult:
    """The S-wave form of :func:`transmitted_transient`: an S wave polarised along the joints
    (normal incidence, or SH at ``incidence_deg`` from the normal) across N linear joints of
    shear stiffness ks (Pa/m).

    The shear traction tau = -sigma_xz (-sigma_xy) and the jump w = u(x-) - u(x+) play the parts
    of the normal stress and the closure: tau = ks w, and a right-going wave of particle velocity
    v carries tau = Zs cos(theta) v (Zs = rho Cs). So (VWS-1, VWS-3) hold with

        Z -> Zs cos(theta),   Cp -> Cs / cos(theta)   (the apparent speed along the normal),

    T1 = 2 ks / (2 ks + i omega Zs cos(theta)). SH does not convert at a joint between equal rocks
    (it is the only wave polarised along z), so this is exact at every angle below 90 deg. The
    velocities are along the polarisation (+y at normal incidence, +z for SH); ``observe_offset``
    is measured along the joint normal.
    """
    mat = PAPER_ROCK if material is None else material
    theta = require_range("vws.incidence_deg", incidence_deg, 0.0, 90.0, lo_open=False)
    c = math.cos(math.radians(theta))
    return _transient(
        pulse_or_samples,
        dt,
        ks,
        positions,
        float(mat.Zs) * c,
        float(mat.Cs) / c,
        observe_offset,
        t_end,
        wrap_tol,
        max_fft,
        key_k="vws.ks",
    )


def _transient(
    pulse_or_samples, dt, kn, positions, Z, Cp, observe_offset, t_end, wrap_tol, max_fft, key_k="vws.kn"
) -> VWSResult:
    """(VWS-4) for a wave of impedance Z and speed Cp along the normal (both modes)."""
    dt = require_range("vws.dt", dt, 0.0, None)
    x = _positions(positions)
    k = _kn_per_joint(kn, x.size, key_k)
    offset = require_range("vws.observe_offset", observe_offset, 0.0, None, lo_open=False)
    wrap_tol = require_range("vws.wrap_tol", wrap_tol, 0.0, None)
    spacings = np.diff(x)
    _, dur, _ = incident_samples(pulse_or_samples, dt)
    delay_t = (float(x[-1] - x[0]) + offset) / Cp
    delay_r = offset / Cp
    if t_end is None:
        t_end = default_t_end(delay_t, dur, float(np.sum(Z / (2.0 * k))))

    def transfer(w):
        return _stack(w, k, spacings, Z, Cp, include_delay=False)

    res = filtered_transients(
        pulse_or_samples, dt, transfer, (delay_t, delay_r), t_end, wrap_tol=wrap_tol, max_fft=max_fft
    )
    transmitted, reflected = res.outputs
    return VWSResult(
        time=res.time,
        incident=res.incident,
        transmitted=transmitted,
        reflected=reflected,
        T=float(np.max(np.abs(transmitted))) / res.peak_in,
        R=float(np.max(np.abs(reflected))) / res.peak_in,
        delay=delay_t,
        observe_offset=offset,
        wrap_error=res.wrap_error,
    )
