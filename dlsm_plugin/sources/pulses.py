"""Incident pulses v_in(t) for plane-wave sources and VWS (registered by name).

Every pulse is a frozen dataclass with ``__call__(t) -> ndarray`` (same units as ``amplitude``,
m/s for a velocity source or Pa for a stress source) and ``duration`` (s, the support; 0 outside
``[0, duration]`` except the Ricker wavelet, which decays smoothly). They are registered by name in
the entry-point group ``dlsm_plugin.sources.pulses`` (pyproject.toml; a plugin package adds its own the
same way, see :mod:`dlsm_plugin.registry`). Look one up with :func:`make_pulse`; an unknown name is
refused with the list of known ones.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, cast

import numpy as np

from dlsm_plugin import registry
from dlsm_plugin.errors import SceneError, require_range


class Pulse(Protocol):
    """An incident pulse: ``pulse(t)`` (ndarray, the amplitude's units) with support ``duration`` (s)."""

    @property
    def duration(self) -> float: ...

    def __call__(self, t) -> np.ndarray: ...


class PulseClass(Protocol):
    """What the group ``dlsm_plugin.pulses`` registers: a pulse class with a ``from_params`` classmethod."""

    def from_params(
        self,
        *,
        frequency: float | None,
        amplitude: float,
        cycles: float,
        file: str | None,
        delay: float | None,
        key: str,
    ) -> Pulse:
        """The pulse; :func:`make_pulse` passes every parameter by name (a class takes those it needs)."""


@dataclass(frozen=True)
class HalfSine:
    """Half-cycle sine: A sin(2 pi f t) for 0 <= t <= 1/(2f) (the paper's joint cases)."""

    frequency: float
    amplitude: float = 1.0

    @property
    def duration(self) -> float:
        return 0.5 / self.frequency

    @classmethod
    def from_params(cls, frequency=None, amplitude=1.0, key="source", **_):
        return cls(need_frequency("half-sine", frequency, key), amplitude)

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        return np.where(
            (t >= 0.0) & (t <= self.duration), self.amplitude * np.sin(2.0 * np.pi * self.frequency * t), 0.0
        )


@dataclass(frozen=True)
class SineCycles:
    """n-cycle sine: A sin(2 pi f t) for 0 <= t <= n/f (one cycle: the paper's intact study)."""

    frequency: float
    amplitude: float = 1.0
    cycles: float = 1.0

    @property
    def duration(self) -> float:
        return self.cycles / self.frequency

    @classmethod
    def from_params(cls, frequency=None, amplitude=1.0, cycles=1.0, key="source", **_):
        return cls(need_frequency("sine", frequency, key), amplitude, require_range(f"{key}.cycles", cycles, 0.0, None))

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        return np.where(
            (t >= 0.0) & (t <= self.duration), self.amplitude * np.sin(2.0 * np.pi * self.frequency * t), 0.0
        )


@dataclass(frozen=True)
class Ricker:
    """Ricker wavelet A (1 - 2 (pi f tau)^2) exp(-(pi f tau)^2), tau = t - delay.

    ``frequency`` is the peak frequency; the default delay 1.5/f makes the start negligible
    (|v(0)| < 1e-3 A).
    """

    frequency: float
    amplitude: float = 1.0
    delay: float | None = None

    @property
    def t0(self) -> float:
        return 1.5 / self.frequency if self.delay is None else self.delay

    @property
    def duration(self) -> float:
        return 2.0 * self.t0

    @classmethod
    def from_params(cls, frequency=None, amplitude=1.0, delay=None, key="source", **_):
        f = need_frequency("ricker", frequency, key)
        return cls(
            f, amplitude, None if delay is None else require_range(f"{key}.delay", delay, 0.0, None, lo_open=False)
        )

    def __call__(self, t):
        tau = np.pi * self.frequency * (np.asarray(t, dtype=float) - self.t0)
        return self.amplitude * (1.0 - 2.0 * tau**2) * np.exp(-(tau**2))


@dataclass(frozen=True)
class Tabulated:
    """A sampled pulse (time, value), linearly interpolated, zero outside the table.

    Read from a CSV file with two columns (time in s, value); a header row is allowed.
    ``amplitude`` scales the tabulated values.
    """

    times: tuple = field(repr=False)
    values: tuple = field(repr=False)
    amplitude: float = 1.0
    frequency: float = 0.0  # nominal, for resolution checks; 0 means "estimate from the table"

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    @classmethod
    def from_params(cls, file=None, amplitude=1.0, key="source", **_):
        if file is None:
            raise SceneError(f"{key}.file", None, "a tabulated pulse needs file = 'pulse.csv'")
        return cls.from_csv(file, amplitude=amplitude, key=f"{key}.file")

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        return self.amplitude * np.interp(t, self.times, self.values, left=0.0, right=0.0)

    @classmethod
    def from_csv(cls, path: str | Path, amplitude: float = 1.0, key: str = "source.file"):
        path = Path(path)
        if not path.is_file():
            raise SceneError(key, str(path), "must name an existing CSV file (time, value)")
        rows = []
        with open(path, newline="") as fh:
            for row in csv.reader(fh):
                if not row or row[0].strip().startswith("#"):
                    continue
                try:
                    rows.append((float(row[0]), float(row[1])))
                except (ValueError, IndexError):
                    if rows:
                        raise SceneError(key, str(path), f"row {row!r} is not two numbers") from None
        if len(rows) < 2:
            raise SceneError(key, str(path), "needs at least two (time, value) rows")
        arr = np.array(rows)
        if np.any(np.diff(arr[:, 0]) <= 0):
            raise SceneError(key, str(path), "times must increase strictly")
        return cls(times=tuple(arr[:, 0]), values=tuple(arr[:, 1]), amplitude=amplitude)


def pulse_names() -> list[str]:
    """Every registered pulse name (group ``dlsm_plugin.sources.pulses``, see :mod:`dlsm_plugin.registry`)."""
    return registry.names(registry.PULSES)


def make_pulse(
    name: str,
    frequency: float | None = None,
    amplitude: float = 1.0,
    cycles: float = 1.0,
    file: str | None = None,
    delay: float | None = None,
    key: str = "source",
) -> Pulse:
    """Build a registered pulse by name (its class's ``from_params``), validating its parameters.

    A pulse class registered in ``dlsm_plugin.sources.pulses`` is a frozen dataclass with ``duration`` and
    ``__call__(t)``, and a classmethod ``from_params(frequency, amplitude, cycles, file, delay, key)``
    that checks what it needs (errors name ``key.<parameter>``)."""
    cls = cast(PulseClass, registry.get(registry.PULSES, name, f"{key}.pulse"))
    amplitude = require_range(f"{key}.amplitude", amplitude)
    return cls.from_params(frequency=frequency, amplitude=amplitude, cycles=cycles, file=file, delay=delay, key=key)


def need_frequency(name: str, frequency, key: str) -> float:
    """The pulse's frequency, > 0 Hz (an error naming ``key.frequency`` otherwise)."""
    if frequency is None:
        raise SceneError(f"{key}.frequency", None, f"pulse '{name}' needs a frequency > 0 (Hz)")
    return require_range(f"{key}.frequency", frequency, 0.0, None)


__all__ = [
    "HalfSine",
    "Pulse",
    "PulseClass",
    "Ricker",
    "SineCycles",
    "Tabulated",
    "make_pulse",
    "need_frequency",
    "pulse_names",
]
