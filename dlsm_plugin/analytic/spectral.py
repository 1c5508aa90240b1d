"""Linear responses to a sampled incident pulse by FFT, with the wrap-around suppressed (VWS-4).

A linear, causal, time-invariant reference (the VWS joint stack, the oblique joint of
:mod:`dlsm_plugin.analytic.oblique`) is a set of transfer functions H_k(omega) that map the incident
particle velocity to output k. With the time dependence exp(+i omega t) (numpy's inverse-FFT
convention) output k is

    y_k(t) = IFFT[ FFT(v_in) H_k(omega) ](t - delay_k),                                   (VWS-4)

delay_k a pure propagation delay applied exactly (whole samples plus a band-limited fraction).
Wrap-around of the circular convolution is suppressed by an exponential window: the transforms
are evaluated at the complex frequency omega - i sigma, exact for causal H_k (analytic in the lower
half plane), so the n-th image is weighted by ``_WRAP_DAMP`` ** n; the FFT length doubles until
the output window changes by less than ``wrap_tol`` times the peak incident velocity.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.errors import SceneError, require_range

__all__ = ["Spectral", "default_t_end", "filtered_transients", "incident_samples"]

#: Weight e^{-sigma P} of the first wrap-around image in the exponentially windowed FFT.
_WRAP_DAMP = 1e-10


def _next_pow2(n: int) -> int:
    return 1 << max(int(n) - 1, 1).bit_length()


def default_t_end(delay: float, duration: float, relax: float) -> float:
    """The default output window of the references (s): the travel delay, twice the pulse and
    ten relaxation times ``relax`` (sum of Z / (2 k) over the joints), those capped at 100 pulse
    durations."""
    return delay + 2.0 * duration + min(10.0 * relax, 100.0 * duration)


@dataclass(frozen=True)
class Spectral:
    """Outputs of :func:`filtered_transients` on the grid t = n dt, n = 0 .. n_out - 1."""

    time: np.ndarray
    incident: np.ndarray  # the incident velocity at t = n dt (zero after its samples end)
    outputs: tuple[np.ndarray, ...]
    peak_in: float
    wrap_error: float


def incident_samples(pulse_or_samples, dt: float, key: str = "vws") -> tuple[np.ndarray, float, bool]:
    """(samples at t = n dt, duration, whether it is a callable pulse); SceneError for a pulse
    without a positive duration, fewer than 2 finite samples, or one that vanishes."""
    if callable(pulse_or_samples):
        dur = require_range(f"{key}.pulse.duration", getattr(pulse_or_samples, "duration", None), 0.0, None)
        n_in = int(math.ceil(dur / dt)) + 2
        samples = np.asarray(pulse_or_samples(np.arange(n_in) * dt), dtype=float)
        callable_pulse = True
    else:
        try:
            samples = np.asarray(pulse_or_samples, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise SceneError(
                f"{key}.pulse",
                type(pulse_or_samples).__name__,
                "must be a pulse (callable) or an array of velocity samples",
            ) from None
        if samples.size < 2 or not np.all(np.isfinite(samples)):
            raise SceneError(f"{key}.pulse", f"{samples.size} samples", "needs at least 2 finite velocity samples")
        dur = (samples.size - 1) * dt
        callable_pulse = False
    if float(np.max(np.abs(samples))) == 0.0:
        raise SceneError(f"{key}.pulse", "all zero", "the incident pulse must not vanish")
    return samples, dur, callable_pulse


def filtered_transients(
    pulse_or_samples,
    dt: float,
    transfer: Callable[[np.ndarray], Sequence[np.ndarray]],
    delays: Sequence[float],
    t_end: float,
    *,
    wrap_tol: float = 1e-8,
    max_fft: int = 1 << 23,
    key: str = "vws",
) -> Spectral:
    """Outputs y_k(t) = IFFT[FFT(v_in) H_k](t - delay_k) on [0, t_end] (VWS-4).

    Args:
        pulse_or_samples: a pulse (callable v(t) with ``duration``) or samples at t = n dt.
        dt: sampling step (s), > 0 (checked by the caller).
        transfer: maps an array of complex frequencies omega - i sigma (rad/s) to the tuple of
            transfer functions (H_0, H_1, ...) on them; each must be causal (analytic for
            Im(omega) < 0) for the exponential window to be exact.
        delays: pure delay of each output (s), >= 0.
        t_end: end of the output window (s), > 0.
        wrap_tol: accepted wrap-around error relative to max|incident|.
        max_fft: the largest FFT length; a window that needs more raises SceneError, a wrap-around
            check that has not converged there warns (RuntimeWarning).
        key: prefix of the keys named in errors.
    """
    incident_full, _, callable_pulse = incident_samples(pulse_or_samples, dt, key)
    n_in = incident_full.size
    peak_in = float(np.max(np.abs(incident_full)))
    t_end = require_range(f"{key}.t_end", t_end, 0.0, None)
    n_out = int(math.floor(t_end / dt + 1e-9)) + 1
    if n_out > max_fft:
        raise SceneError(f"{key}.t_end", t_end, f"gives {n_out} samples: allowed at most {max_fft} (raise dt)")
    time = np.arange(n_out) * dt

    def shifted_input(delay):
        """(samples, whole-sample shift m, residual fractional delay for an array input)."""
        m = int(math.floor(delay / dt + 1e-12))
        frac = delay - m * dt
        if frac < 1e-12 * dt:
            frac = 0.0
        if callable_pulse and frac > 0.0:
            n = n_in + 1
            return np.asarray(pulse_or_samples(np.arange(n) * dt - frac), dtype=float), m, 0.0
        return incident_full, m, frac

    shifted = [shifted_input(float(d)) for d in delays]
    need = [max(n_out - m, 0) for _, m, _ in shifted]
    longest = max(x.size for x, _, _ in shifted)

    def solve(n_fft: int) -> list[np.ndarray]:
        # Exponential window (complex frequency omega - i sigma): y(t) e^{-sigma t} is the inverse
        # FFT of FFT(x e^{-sigma t}) H(omega - i sigma), exactly, and the wrap-around terms
        # y(t + m P) are weighted by e^{-sigma m P} = WRAP_DAMP^m. Undoing the window amplifies
        # round-off by at most e^{sigma P / 2} = WRAP_DAMP^{-1/2} because n_out <= n_fft / 2.
        sigma = math.log(1.0 / _WRAP_DAMP) / (n_fft * dt)
        w = 2.0 * np.pi * np.fft.rfftfreq(n_fft, dt) - 1j * sigma
        H = transfer(w)
        spectra: dict[int, np.ndarray] = {}
        out = []
        for (x, _, frac), Hk, nk in zip(shifted, H, need):
            if id(x) not in spectra:
                spectra[id(x)] = np.fft.rfft(x * np.exp(-sigma * dt * np.arange(x.size)), n_fft)
            if frac:
                Hk = Hk * np.exp(-1j * w * frac)
            out.append(np.fft.irfft(spectra[id(x)] * Hk, n_fft)[:nk] * np.exp(sigma * dt * np.arange(nk)))
        return out

    n_fft = _next_pow2(2 * (longest + max(need)))
    if 2 * n_fft > max_fft:
        raise SceneError(
            f"{key}.t_end",
            t_end,
            f"needs an FFT of {2 * n_fft} points: allowed at most {max_fft} (raise dt or shorten t_end)",
        )
    prev = solve(n_fft)
    while True:
        n_fft *= 2
        cur = solve(n_fft)
        err = max(float(np.max(np.abs(c - p), initial=0.0)) for c, p in zip(cur, prev)) / peak_in
        prev = cur
        if err <= wrap_tol:
            break
        if 2 * n_fft > max_fft:
            warnings.warn(
                f"VWS wrap-around error {err:.2e} above wrap_tol {wrap_tol:.1e} at the FFT "
                f"length limit {n_fft}; raise dt or max_fft",
                RuntimeWarning,
                stacklevel=3,
            )
            break

    outputs = []
    for (_, m, _), y, nk in zip(shifted, prev, need):
        full = np.zeros(n_out)
        full[m : m + nk] = y
        outputs.append(full)
    incident = np.zeros(n_out)
    m_inc = min(n_in, n_out)
    incident[:m_inc] = incident_full[:m_inc]
    return Spectral(time=time, incident=incident, outputs=tuple(outputs), peak_in=peak_in, wrap_error=err)
