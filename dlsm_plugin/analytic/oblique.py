"""Oblique plane P or SV wave on one linear displacement-discontinuity joint (Schoenberg 1980).

The joint is the plane x = 0 between two half-spaces of the same rock (rho, Cp, Cs); the
incidence plane is (x, y), the wave comes from x < 0 at the angle theta from the normal x.
Time dependence exp(+i omega t) (numpy's inverse-FFT convention, as in
:mod:`dlsm_plugin.analytic.vws`). Every wave shares the slowness along the joint
p = sin(theta) / c_in (Snell); its slowness along x is +-q with

    q_P = sqrt(1/Cp^2 - p^2),   q_S = sqrt(1/Cs^2 - p^2)                                  (OB-1)

(for incident SV beyond the critical angle asin(Cs/Cp), q_P = -i sqrt(p^2 - 1/Cp^2): the P
waves decay away from the joint and carry no energy). A wave of particle-velocity amplitude V
along its polarisation d has displacement V d / (i omega) and, on the plane x = 0, the traction
(sigma_xx, sigma_xy) = -V (lambda (d.s) + 2 mu d_x s_x, mu (d_x s_y + d_y s_x)), s its
slowness. Polarisations (the signs of the coefficients; all reduce to the 1-D conventions of
VWS at theta = 0, where P is along +x and S along +y):

    incident, transmitted P: d = Cp (q_P, p)  (along the propagation)
    reflected P:             d = Cp (q_P, -p) (at theta = 0 along +x, like VWS's R1)
    incident, transmitted SV: d = Cs (-p, q_S)
    reflected SV:             d = Cs (p, q_S)

The joint (Schoenberg's linear slip interface): traction continuous and the displacement jump
u(0+) - u(0-) = (sigma_xx / kn, sigma_xy / ks). For velocities, with the unknowns
(R_P, R_S, T_P, T_S) per unit incident amplitude (OB-2):

    t_inc + R_P t_rP + R_S t_rS = T_P t_tP + T_S t_tS                         (traction, 2 rows)
    (T_P d_tP + T_S d_tS) - (d_inc + R_P d_rP + R_S d_rS) = i omega C (T_P t_tP + T_S t_tS)

with C = diag(1/kn, 1/ks): a 4 x 4 linear system per frequency. Energy flux along x per unit
area of a wave is Z_m cos(theta_m) |V|^2 = rho c_m^2 Re(q_m) |V|^2, so for the lossless joint
(OB-3)

    sum over the four outgoing waves of rho c_m^2 Re(q_m) |C_m|^2 = rho c_in^2 q_in.

At theta = 0 the system splits into the VWS joint for P (T_P = 2 kn / (2 kn + i omega Z)) and the
same form for S with ks and Zs = rho Cs. kn = ks = inf is the welded interface (everything
transmitted); kn = ks = 0 two free surfaces (Aki and Richards' free-surface coefficients).
Transients are the inverse FFT of the incident spectrum times each coefficient (VWS-4); the
coefficients are causal (rational in i omega), so the exponential window of
:mod:`dlsm_plugin.analytic.spectral` is exact. Beyond the critical angle they are not (the
evanescent P needs q_P = +i sqrt(...) for omega < 0), and the transient is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.analytic.spectral import default_t_end, filtered_transients, incident_samples
from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.material import PAPER_ROCK, Material

__all__ = ["WAVES", "Coefficients", "ObliqueResult", "coefficients", "critical_angle", "oblique_transient"]

#: Incident waves of this reference.
WAVES = ("p", "sv")

#: Output order of the coefficients and waveforms.
OUTPUTS = ("reflected_p", "reflected_s", "transmitted_p", "transmitted_s")


def critical_angle(material: Material) -> float:
    """asin(Cs/Cp) in degrees: beyond it an incident SV's converted P is evanescent."""
    return math.degrees(math.asin(material.Cs / material.Cp))


def _stiffness(key: str, k) -> float:
    """A joint stiffness (Pa/m) > 0; inf (welded) allowed."""
    if isinstance(k, (int, float)) and math.isinf(k) and k > 0:
        return math.inf
    return require_range(key, k, 0.0, None)


def _setup(material: Material, wave: str, incidence_deg: float):
    """(p, q_P, q_S, Cp, Cs, lambda, mu) for the incident ``wave`` at ``incidence_deg`` (OB-1)."""
    if wave not in WAVES:
        raise SceneError("vws.wave", wave, f"allowed {', '.join(WAVES)} for oblique incidence")
    theta = require_range("vws.incidence_deg", incidence_deg, 0.0, 90.0, lo_open=False)
    Cp, Cs = material.Cp, material.Cs
    p = math.sin(math.radians(theta)) / (Cp if wave == "p" else Cs)
    qP2, qS2 = 1.0 / Cp**2 - p * p, 1.0 / Cs**2 - p * p
    qP = complex(math.sqrt(qP2)) if qP2 >= 0.0 else complex(0.0, -math.sqrt(-qP2))
    qS = complex(math.sqrt(qS2))
    return p, qP, qS, Cp, Cs, material.lame_lambda, material.G


@dataclass(frozen=True)
class Coefficients:
    """Reflection and transmission coefficients over frequency (OB-2) for particle velocity along
    each wave's polarisation (module docstring): ``reflected_p`` R_P ... ``transmitted_s`` T_S,
    complex arrays shaped like ``omega``; ``angles`` the angles from the normal (deg) of the P and
    S waves (nan for an evanescent P); ``weights`` the flux weights rho c^2 Re(q) of the four
    outgoing waves over the incident's (OB-3)."""

    omega: np.ndarray
    reflected_p: np.ndarray
    reflected_s: np.ndarray
    transmitted_p: np.ndarray
    transmitted_s: np.ndarray
    angles: dict
    weights: tuple[float, float, float, float]
    wave: str

    def flux(self) -> np.ndarray:
        """sum_m weight_m |C_m|^2: 1 at every frequency for the lossless joint (OB-3)."""
        cs = (self.reflected_p, self.reflected_s, self.transmitted_p, self.transmitted_s)
        return sum(w * np.abs(c) ** 2 for w, c in zip(self.weights, cs))  # type: ignore[return-value]


def _solve(omega, kn: float, ks: float, material: Material, wave: str, incidence_deg: float):
    """The four coefficients (R_P, R_S, T_P, T_S) at the (complex) frequencies omega (OB-2)."""
    p, qP, qS, Cp, Cs, lam, mu = _setup(material, wave, incidence_deg)
    modes = {
        "iP": (Cp * np.array([qP, p]), np.array([qP, p])),
        "iS": (Cs * np.array([-p, qS]), np.array([qS, p])),
        "rP": (Cp * np.array([qP, -p]), np.array([-qP, p])),
        "rS": (Cs * np.array([p, qS]), np.array([-qS, p])),
        "tP": (Cp * np.array([qP, p]), np.array([qP, p])),
        "tS": (Cs * np.array([-p, qS]), np.array([qS, p])),
    }

    def traction(m):
        d, s = modes[m]
        return np.array([-(lam * (d @ s) + 2.0 * mu * d[0] * s[0]), -mu * (d[0] * s[1] + d[1] * s[0])])

    Z = material.Z
    t = {m: traction(m) / Z for m in modes}  # tractions over Z: the rows are O(1)
    d = {m: modes[m][0] for m in modes}
    inc = "iP" if wave == "p" else "iS"
    w = np.atleast_1d(np.asarray(omega, dtype=complex))
    n = w.size
    M = np.zeros((n, 4, 4), dtype=complex)
    rhs = np.zeros((n, 4), dtype=complex)
    comp = (0.0 if math.isinf(kn) else Z / kn, 0.0 if math.isinf(ks) else Z / ks)  # Z C
    for i in range(2):
        M[:, i, :] = [t["rP"][i], t["rS"][i], -t["tP"][i], -t["tS"][i]]
        rhs[:, i] = -t[inc][i]
        iwc = 1j * w * comp[i]
        M[:, 2 + i, 0] = -d["rP"][i]
        M[:, 2 + i, 1] = -d["rS"][i]
        M[:, 2 + i, 2] = d["tP"][i] - iwc * t["tP"][i]
        M[:, 2 + i, 3] = d["tS"][i] - iwc * t["tS"][i]
        rhs[:, 2 + i] = d[inc][i]
    # equilibrate the jump rows (entries ~ 1 + |omega| Z / k): LU keeps its digits for stiffness
    # contrasts kn / ks of 1e5 and more
    scale = 1.0 + np.abs(w)[:, None] * np.array(comp)[None, :]
    M[:, 2:, :] /= scale[:, :, None]
    rhs[:, 2:] /= scale
    x = np.linalg.solve(M, rhs[..., None])[..., 0]
    shape = np.shape(omega)
    return tuple(x[:, k].reshape(shape) for k in range(4)), (p, qP, qS, Cp, Cs)


def coefficients(
    omega, kn, ks, material: Material | None = None, *, wave: str = "p", incidence_deg: float = 0.0
) -> Coefficients:
    """Reflection and transmission coefficients of one joint for an oblique P or SV wave (OB-2).

    Args:
        omega: angular frequencies (rad/s), >= 0 (array or scalar).
        kn, ks: joint normal and shear stiffness (Pa/m), > 0 (inf: welded).
        material: the rock on both sides; the paper's rock by default.
        wave: "p" or "sv", the incident wave.
        incidence_deg: angle of incidence from the joint normal, 0 <= theta < 90 (for SV beyond
            the critical angle asin(Cs/Cp) the converted P is evanescent).
    """
    mat = PAPER_ROCK if material is None else material
    kn, ks = _stiffness("vws.kn", kn), _stiffness("vws.ks", ks)
    w = np.asarray(omega, dtype=float)
    if np.any(~np.isfinite(w)) or np.any(w < 0.0):
        raise SceneError("vws.omega", "negative or not finite", "allowed 0 <= omega (finite, rad/s)")
    (rp, rs, tp, ts), (p, qP, qS, Cp, Cs) = _solve(w, kn, ks, mat, wave, incidence_deg)
    c_in, q_in = (Cp, qP.real) if wave == "p" else (Cs, qS.real)
    w_in = c_in**2 * q_in
    weights = (Cp**2 * qP.real / w_in, Cs**2 * qS.real / w_in, Cp**2 * qP.real / w_in, Cs**2 * qS.real / w_in)
    return Coefficients(w, rp, rs, tp, ts, _angles(p, Cp, Cs), weights, wave)


def _angles(p: float, Cp: float, Cs: float) -> dict:
    """Angles from the normal (deg) of the P and S waves of slowness p along the joint (P: nan
    where it is evanescent)."""
    return {"p": math.degrees(math.asin(p * Cp)) if p * Cp <= 1.0 else math.nan, "s": math.degrees(math.asin(p * Cs))}


@dataclass(frozen=True)
class ObliqueResult:
    """Transient waves at the joint (x = 0- for the reflected, 0+ for the transmitted, y = 0),
    particle velocity along each wave's polarisation; t = 0 when the incident wave reaches the
    joint there. ``peaks``: max|output| / max|incident| per output; ``angles`` as in
    :class:`Coefficients`."""

    time: np.ndarray
    incident: np.ndarray
    reflected_p: np.ndarray
    reflected_s: np.ndarray
    transmitted_p: np.ndarray
    transmitted_s: np.ndarray
    peaks: dict
    angles: dict
    wave: str
    incidence_deg: float
    wrap_error: float


def oblique_transient(
    pulse_or_samples,
    dt: float,
    kn,
    ks,
    material: Material | None = None,
    *,
    wave: str = "p",
    incidence_deg: float = 0.0,
    t_end: float | None = None,
    wrap_tol: float = 1e-8,
    max_fft: int = 1 << 23,
) -> ObliqueResult:
    """Reflected and transmitted P and SV waveforms of one joint for an oblique incident pulse.

    Args:
        pulse_or_samples: the incident particle velocity along its polarisation (a pulse or
            samples at t = n dt, m/s).
        dt: sampling step (s).
        kn, ks: joint stiffnesses (Pa/m).
        material: the rock; the paper's by default.
        wave, incidence_deg: as in :func:`coefficients`; SV beyond the critical angle is refused.
        t_end: end of the window (s); default twice the pulse and ten relaxation times
            Z / (2 kn) + Zs / (2 ks), capped at 100 pulse durations.
        wrap_tol, max_fft: as in :func:`dlsm_plugin.analytic.vws.transmitted_transient`.
    """
    mat = PAPER_ROCK if material is None else material
    kn, ks = _stiffness("vws.kn", kn), _stiffness("vws.ks", ks)
    dt = require_range("vws.dt", dt, 0.0, None)
    p, qP, qS, Cp, Cs, _, _ = _setup(mat, wave, incidence_deg)
    if wave == "sv" and qP.imag != 0.0:
        raise SceneError(
            "vws.incidence_deg",
            incidence_deg,
            f"an SV wave beyond the critical angle asin(Cs/Cp) = {critical_angle(mat):.4g} deg has an evanescent "
            f"converted P: allowed 0 <= value < {critical_angle(mat):.4g} for the transient "
            "(the coefficients are available beyond it)",
        )
    _, dur, _ = incident_samples(pulse_or_samples, dt)
    if t_end is None:
        relax = (0.0 if math.isinf(kn) else mat.Z / (2.0 * kn)) + (0.0 if math.isinf(ks) else mat.Zs / (2.0 * ks))
        t_end = default_t_end(0.0, dur, relax)

    def transfer(w):
        return _solve(w, kn, ks, mat, wave, incidence_deg)[0]

    res = filtered_transients(pulse_or_samples, dt, transfer, (0.0,) * 4, t_end, wrap_tol=wrap_tol, max_fft=max_fft)
    out = dict(zip(OUTPUTS, res.outputs))
    return ObliqueResult(
        time=res.time,
        incident=res.incident,
        peaks={k: float(np.max(np.abs(v))) / res.peak_in for k, v in out.items()},
        angles=_angles(p, Cp, Cs),
        wave=wave,
        incidence_deg=float(incidence_deg),
        wrap_error=res.wrap_error,
        **out,
    )
