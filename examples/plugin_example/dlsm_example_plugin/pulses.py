"""A Gaussian pulse v_in(t) = amplitude exp(-(pi f (t - t0))^2), t0 = 1.5 / f (example plugin).

Registered in the entry-point group ``dlsm_plugin.pulses`` by this package's pyproject.toml; what a
pulse needs: a frozen dataclass with ``duration`` and ``__call__(t)``, and ``from_params``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.sources.pulses import need_frequency


@dataclass(frozen=True)
class Gaussian:
    frequency: float
    amplitude: float = 1.0

    @property
    def t0(self) -> float:
        return 1.5 / self.frequency

    @property
    def duration(self) -> float:
        return 2.0 * self.t0  # exp(-(1.5 pi)^2) = 2e-10 of the peak at both ends

    @classmethod
    def from_params(cls, frequency=None, amplitude=1.0, key="source", **_):
        return cls(need_frequency("gaussian", frequency, key), amplitude)

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        tau = math.pi * self.frequency * (t - self.t0)
        return np.where((t >= 0.0) & (t <= self.duration), self.amplitude * np.exp(-(tau**2)), 0.0)


__all__ = ["Gaussian"]
