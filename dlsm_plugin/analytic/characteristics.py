"""Plane waves across N joints at normal incidence, in the time domain (method of characteristics).

Between the joints the rock is linear elastic, so the field in interval j (between joints j and
j+1, length s_j) is a right-going wave d_j(t - x/C) and a left-going wave c_(j+1)(t + x/C), C the
wave speed along the normal and Z the impedance. With the stress counted positive in compression
(normal) or as tau = -sigma_xy (shear), a right-going wave of particle velocity v carries the
stress Z v and a left-going one -Z v. At joint j arrive a_j (right-going, from the left) and b_j
(left-going, from the right); it sends c_j to the left and d_j to the right. Stress continuity
and the jump w = u(x_j-) - u(x_j+) (closure, or shear jump) give (MC-1):

    Z (a_j - c_j) = sigma_j = Z (d_j - b_j)   =>   c_j = a_j - sigma_j / Z,   d_j = b_j + sigma_j / Z,
    dw_j/dt = v(x_j-) - v(x_j+) = (a_j + c_j) - (d_j + b_j) = 2 (a_j - b_j - sigma_j / Z),

sigma_j = sigma(w_j) the joint's law (its state). The intervals are pure delays (MC-2):

    a_1(t) = v_in(t),   a_(j+1)(t) = d_j(t - s_j / C),   b_j(t) = c_(j+1)(t - s_j / C),   b_N = 0.

One joint with an incident pulse alone: dw/dt = 2 (v_in - sigma / Z), transmitted v_t = sigma / Z,
reflected v_r = v_in - sigma / Z. For sigma = kn w this is the VWS joint (Z / 2kn) v_t' + v_t = v_in.

The solver steps a grid t_n = n h; each joint advances over [t_n, t_n + h] with the arriving waves
at t_n, t_n + h/2, t_n + h taken from the stored histories (half-step grid) as a quadratic
(:mod:`dlsm_plugin.analytic.joint_step`). A delay s_j / C that is a whole number of steps is read
exactly; otherwise the history is interpolated (cubic Lagrange on the half-step grid, h <=
delay / 2), whose error O(h^4) on the smooth waves between joints is integrated by the next joint.
h = dt / k with k the smallest integer that puts every delay on the grid (or makes h <= delay / 2).

Energy per unit joint area (MC-3): the waves carry the power Z v^2 through a plane; the joints
store W_j(w_j) and dissipate D_j (friction, tensile failure), so

    Z int v_in^2 = Z int v_t^2 + Z int v_r^2 + sum_j (W_j + D_j) + (energy still between joints),

integrated per step by Simpson's rule on the half-step samples (exact for the quadratic inputs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from dlsm_plugin.analytic.joint_step import Quadratic, quadratic, relax, shift
from dlsm_plugin.analytic.spectral import default_t_end
from dlsm_plugin.analytic.vws import _positions
from dlsm_plugin.errors import SceneError, require_range

__all__ = ["JointStepper", "JointTransient", "LinearSpring", "propagate", "pulse_duration", "transient"]

#: Most internal steps times joints one solve may take (the solver is a Python loop).
MAX_WORK = 4_000_000


class JointStepper(Protocol):
    """One joint's state and its integrator over a sub-interval of a step (stateful)."""

    stress: float  # sigma (compression positive) or tau, Pa
    jump: float  # closure or shear jump w, m
    slip: float  # accumulated slip (m); 0 for a normal joint
    dissipated: float  # energy dissipated so far (J/m^2)
    events: int  # branch changes so far

    def advance(self, c: Quadratic, s0: float, s1: float) -> None:
        """Advance from s0 to s1 of a step whose input u = a - b is c (about the step's start)."""

    def stored(self) -> float:
        """Elastic energy stored in the joint now (J/m^2)."""


class JointLaw(Protocol):
    """A joint law: ``stepper(Z, peak, duration)`` gives a fresh stepper for waves of impedance Z
    (peak: the incident peak velocity, m/s; duration: the pulse's, s; they set the scales of the
    error tests of implicit steps)."""

    name: str
    initial_stiffness: float  # Pa/m: sets the default window (relaxation time Z / (2 k))

    def stepper(self, impedance: float, peak: float, duration: float) -> JointStepper: ...


@dataclass(frozen=True)
class LinearSpring:
    """The linear displacement-discontinuity joint sigma = k w (k = kn for P, ks for S waves; Pa/m),
    in tension and compression; solved exactly per step (JS-2)."""

    k: float
    name: str = "linear"

    def __post_init__(self):
        object.__setattr__(self, "k", require_range("joint.k", self.k, 0.0, None))

    @property
    def initial_stiffness(self) -> float:
        return self.k

    def stepper(self, impedance: float, peak: float, duration: float) -> _LinearStepper:
        return _LinearStepper(self.k, impedance)


class _LinearStepper:
    def __init__(self, k: float, Z: float):
        self.k, self.theta = k, Z / (2.0 * k)
        self.jump = self.stress = self.slip = self.dissipated = 0.0
        self.events = 0
        self._cache: dict = {}

    def advance(self, c, s0, s1):
        self.jump = relax(self.jump, shift(c, s0) if s0 else c, s1 - s0, self.theta, self._cache)
        self.stress = self.k * self.jump

    def stored(self):
        return 0.5 * self.k * self.jump**2


@dataclass(frozen=True)
class JointTransient:
    """Time-domain waves across N joints on the output grid t = n dt (t = 0: the incident wave
    reaches the first joint).

    Attributes:
        time, incident: t (s) and v_in(t) at the first joint (m/s).
        transmitted: particle velocity just after the last joint (its delay (x_N - x_1)/C included).
        reflected: particle velocity just before the first joint (along the same axis as v_in).
        stress, jump, slip: (N, nt) per joint: sigma or tau (Pa), closure or shear jump (m),
            accumulated slip (m; zero for normal joints).
        T, R: peak ratios max|transmitted| / max|incident|, max|reflected| / max|incident|.
        delay: (x_N - x_1) / C (s).
        step: the internal step h (s); delays_on_grid: whether every delay is a whole number of
            steps (else the histories are interpolated).
        energy: J/m^2: incident, transmitted, reflected, stored (in the joints at the end),
            dissipated, in_transit (between joints at the end) and balance (the residual of MC-3
            relative to the incident energy).
        events: branch changes of all joints (closing, opening, slip starting or ending).
    """

    time: np.ndarray
    incident: np.ndarray
    transmitted: np.ndarray
    reflected: np.ndarray
    stress: np.ndarray
    jump: np.ndarray
    slip: np.ndarray
    T: float
    R: float
    delay: float
    step: float
    delays_on_grid: bool
    energy: dict
    events: int

    @property
    def dt(self) -> float:
        return float(self.time[1] - self.time[0]) if self.time.size > 1 else 0.0


def _simpson(y: np.ndarray, h: float) -> float:
    """Simpson's rule over whole steps of a half-step series y (odd length)."""
    return float(h / 6.0 * (y[0:-1:2] + 4.0 * y[1::2] + y[2::2]).sum()) if y.size >= 3 else 0.0


def _lagrange_weights(t: float) -> tuple[float, float, float, float]:
    """Cubic Lagrange weights of the points i-1, i, i+1, i+2 at i + t."""
    return (
        -t * (t - 1.0) * (t - 2.0) / 6.0,
        (t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0,
        -(t + 1.0) * t * (t - 2.0) / 2.0,
        (t + 1.0) * t * (t - 1.0) / 6.0,
    )


def _grid(dt: float, delays: np.ndarray) -> tuple[int, np.ndarray | None, float]:
    """(k, half-step shifts or None, h = dt / k): the smallest k that puts every delay on the grid
    of h, else (None) the smallest with h <= min(delay) / 2 for interpolation."""
    if delays.size == 0:
        return 1, np.zeros(0, dtype=int), dt
    tmin = float(delays.min())
    k = max(1, math.ceil(dt / tmin - 1e-9))
    for kk in range(k, k + 64):
        m = delays / (dt / kk)
        if np.all(np.abs(m - np.round(m)) <= 1e-9 * np.maximum(m, 1.0)) and np.all(np.round(m) >= 1):
            return kk, 2 * np.round(m).astype(int), dt / kk
    k = max(1, math.ceil(2.0 * dt / tmin - 1e-9))
    return k, None, dt / k


def pulse_duration(pulse, key: str) -> float:
    """The duration (s) of a pulse; SceneError unless it is a callable v(t) with ``duration`` > 0
    (the time-domain references sample it at the half steps, so samples are not enough)."""
    if not callable(pulse):
        raise SceneError(f"{key}.pulse", type(pulse).__name__, "must be a pulse: a callable v(t) with a duration")
    return require_range(f"{key}.pulse.duration", getattr(pulse, "duration", None), 0.0, None)


def transient(
    pulse, dt: float, law, positions, impedance: float, speed: float, t_end: float | None, key: str = "vws"
) -> JointTransient:
    """:func:`propagate` with one law for every joint or a list of them, and the default window
    of :func:`dlsm_plugin.analytic.spectral.default_t_end` (relaxation times from the laws'
    initial stiffnesses) when ``t_end`` is None."""
    x = _positions(positions, f"{key}.positions")
    laws = list(law) if isinstance(law, (list, tuple)) else [law] * x.size
    if t_end is None:
        dur = pulse_duration(pulse, key)
        relax = sum(impedance / (2.0 * float(lw.initial_stiffness)) for lw in laws)
        t_end = default_t_end(float(x[-1] - x[0]) / speed, dur, relax)
    return propagate(pulse, dt, laws, x, impedance, speed, t_end, key)


def propagate(
    pulse, dt: float, laws, positions, impedance: float, speed: float, t_end: float, key: str
) -> JointTransient:
    """Waves across the joints at ``positions`` (MC-1, MC-2) for the incident pulse ``pulse``.

    Args:
        pulse: callable v_in(t) (m/s) with a ``duration`` (s) (a pulse of
            :mod:`dlsm_plugin.sources.pulses`); its kinks should fall on the grid t = n dt for the
            full accuracy (the half-sine's do at the CLI's default step).
        dt: output step (s), > 0.
        laws: the joint laws, one per joint (objects with ``stepper(Z, peak, duration)``).
        positions: joint positions along the normal (m), strictly increasing.
        impedance: Z of the wave along the normal (kg/(m^2 s)); speed: C along the normal (m/s).
        t_end: end of the output window (s), > 0.
        key: prefix of the keys named in errors.
    """
    dur = pulse_duration(pulse, key)
    dt = require_range(f"{key}.dt", dt, 0.0, None)
    t_end = require_range(f"{key}.t_end", t_end, 0.0, None)
    x = _positions(positions, f"{key}.positions")
    n_j = x.size
    if len(laws) != n_j:
        raise SceneError(f"{key}.law", f"{len(laws)} laws", f"give one law or one per joint ({n_j})")
    Z, C = float(impedance), float(speed)
    delays = np.diff(x) / C
    k, shifts, h = _grid(dt, delays)
    n_out = int(math.floor(t_end / dt + 1e-9)) + 1
    nt = (n_out - 1) * k
    if nt * n_j > MAX_WORK:
        raise SceneError(
            f"{key}.t_end",
            t_end,
            f"needs {nt} steps of {h:.3g} s for {n_j} joints: allowed steps x joints <= {MAX_WORK}",
        )
    n_half = 2 * nt + 1
    inc_arr = np.asarray(pulse(np.arange(n_half) * (0.5 * h)), dtype=float)
    peak = float(np.max(np.abs(inc_arr)))
    if not np.all(np.isfinite(inc_arr)) or peak == 0.0:
        raise SceneError(f"{key}.pulse", "all zero or not finite", "the incident pulse must be finite and not vanish")
    inc = inc_arr.tolist()
    steppers = [law.stepper(Z, peak, max(dur, dt)) for law in laws]
    c_hist = [[0.0] * n_half for _ in range(n_j)]  # left-going, leaving joint j
    d_hist = [[0.0] * n_half for _ in range(n_j)]  # right-going, leaving joint j
    c_hist[0][0] = inc[0]
    rec = np.zeros((3, n_j, nt + 1))
    g = 1.0 / Z

    if shifts is None:  # fractional delays: cubic Lagrange on the half-step grid
        q = 2.0 * delays / h  # the delay in half steps, >= 4
        first = [int(math.floor(qq)) + 2 for qq in q]  # kk - first: the oldest of the 4 points
        weights = [_lagrange_weights(1.0 - (float(qq) - math.floor(qq))) for qq in q]

        def delayed(hist, i, kk):
            # kk - q = (kk - floor(q) - 1) + (1 - frac(q)): points kk - floor(q) - 2 ... + 1
            i0 = kk - first[i]
            out = 0.0
            for off, wk in enumerate(weights[i]):
                if i0 + off >= 0:
                    out += wk * hist[i0 + off]
            return out

    else:
        sh = [int(v) for v in shifts]

        def delayed(hist, i, kk):
            idx = kk - sh[i]
            return hist[idx] if idx >= 0 else 0.0

    half = 0.5 * h
    for n in range(nt):
        k0, km, k1 = 2 * n, 2 * n + 1, 2 * n + 2
        for j in range(n_j):
            if j == 0:
                a0, am, a1 = inc[k0], inc[km], inc[k1]
            else:
                hj = d_hist[j - 1]
                a0, am, a1 = delayed(hj, j - 1, k0), delayed(hj, j - 1, km), delayed(hj, j - 1, k1)
            if j == n_j - 1:
                b0 = bm = b1 = 0.0
            else:
                hj = c_hist[j + 1]
                b0, bm, b1 = delayed(hj, j, k0), delayed(hj, j, km), delayed(hj, j, k1)
            st = steppers[j]
            cq = quadratic(a0 - b0, am - bm, a1 - b1, h)
            st.advance(cq, 0.0, half)
            sm = st.stress
            st.advance(cq, half, h)
            s1 = st.stress
            c_hist[j][km], c_hist[j][k1] = am - sm * g, a1 - s1 * g
            d_hist[j][km], d_hist[j][k1] = bm + sm * g, b1 + s1 * g
            rec[0, j, n + 1], rec[1, j, n + 1], rec[2, j, n + 1] = s1, st.jump, st.slip

    reflected_h = np.asarray(c_hist[0])
    transmitted_h = np.asarray(d_hist[-1])
    in_transit = 0.0
    for j in range(n_j - 1):
        tau = float(delays[j])
        lo = max(0.0, nt * h - tau)
        tt = np.arange(n_half) * half
        sel = tt >= lo - 1e-12 * h
        for hist in (d_hist[j], c_hist[j + 1]):
            y = np.asarray(hist)[sel] ** 2
            if shifts is not None and y.size % 2 == 1:
                in_transit += Z * _simpson(y, h)
            else:
                in_transit += Z * float(np.trapezoid(y, tt[sel]))
    e_in = Z * _simpson(inc_arr**2, h)
    e_t = Z * _simpson(transmitted_h**2, h)
    e_r = Z * _simpson(reflected_h**2, h)
    stored = float(sum(st.stored() for st in steppers))
    dissipated = float(sum(st.dissipated for st in steppers))
    energy = {
        "incident": e_in,
        "transmitted": e_t,
        "reflected": e_r,
        "stored": stored,
        "dissipated": dissipated,
        "in_transit": in_transit,
        "balance": (e_in - e_t - e_r - stored - dissipated - in_transit) / e_in,
    }
    out = slice(0, 2 * nt + 1, 2 * k)
    transmitted = transmitted_h[out]
    reflected = reflected_h[out]
    incident = inc_arr[out]
    return JointTransient(
        time=np.arange(n_out) * dt,
        incident=incident,
        transmitted=transmitted,
        reflected=reflected,
        stress=rec[0][:, ::k],
        jump=rec[1][:, ::k],
        slip=rec[2][:, ::k],
        T=float(np.max(np.abs(transmitted))) / peak,
        R=float(np.max(np.abs(reflected))) / peak,
        delay=float(x[-1] - x[0]) / C,
        step=h,
        delays_on_grid=shifts is not None,
        energy=energy,
        events=int(sum(st.events for st in steppers)),
    )
