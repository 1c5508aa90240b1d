"""Normally incident P wave across N nonlinear joints, time domain (exact reference).

Closure delta = u(x-) - u(x+) (positive when the joint closes), normal stress sigma positive in
compression. Laws sigma(delta):

* ``linear``: sigma = kn delta in compression and tension (the VWS joint).
* ``barton-bandis`` (hyperbolic closure, Bandis et al. 1983; Barton et al. 1985) (NP-1):

      sigma = kn delta / (1 - delta / max_closure)        for delta >= 0,

  kn the initial stiffness (Pa/m), max_closure the closure the joint approaches under infinite
  stress (m); the tangent stiffness kn / (1 - delta/max_closure)^2 grows without bound, so the
  closure never reaches max_closure. For delta < 0 (opening) the joint carries no stress, unless
  a ``tensile_strength`` T is given: then sigma = kn delta while -sigma < T, and when the tension
  reaches T the joint breaks (the stored T^2 / (2 kn) is dissipated) and carries no tension
  again; closing (delta >= 0) still follows the compressive law.

Each joint obeys (MC-1 of :mod:`dlsm_plugin.analytic.characteristics`) d delta/dt =
2 (a - b - sigma(delta) / Z), Z = rho Cp; for one joint and the incident pulse alone
d delta/dt = 2 (v_in - sigma / Z), v_t = sigma / Z, v_r = v_in - v_t. The compressive branch is
stepped by the L-stable Lobatto IIIC method in delta (JS-3: the iterates stay below max_closure),
the tensile and open branches exactly (JS-2), and every change of branch is located in time.
The pulse is a particle velocity (m/s): the result depends on its amplitude (the incident stress
is Z v_in).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.analytic.characteristics import JointTransient, LinearSpring, transient
from dlsm_plugin.analytic.joint_step import ahead, first_root, lobatto_step, relax, shift, value
from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.material import PAPER_ROCK, Material

__all__ = ["NORMAL_LAWS", "BartonBandis", "LinearSpring", "normal_law", "p_transient"]

#: Normal joint laws by name (the CLI's ``--law``).
NORMAL_LAWS = ("linear", "barton-bandis")

_CLOSED, _TENSION, _OPEN = 0, 1, 2


@dataclass(frozen=True)
class BartonBandis:
    """Hyperbolic normal closure (NP-1); ``max_closure`` = inf is linear in compression.

    Args:
        kn: initial normal stiffness (Pa/m), > 0.
        max_closure: maximum closure (m), > 0 (inf allowed).
        tensile_strength: None (no tension) or the tension (Pa, >= 0) at which the joint breaks.
    """

    kn: float
    max_closure: float
    tensile_strength: float | None = None
    name: str = "barton-bandis"

    def __post_init__(self):
        object.__setattr__(self, "kn", require_range("joint.kn", self.kn, 0.0, None))
        dm = self.max_closure
        if not (isinstance(dm, (int, float)) and math.isinf(dm) and dm > 0):
            dm = require_range("joint.max_closure", dm, 0.0, None)
        object.__setattr__(self, "max_closure", float(dm))
        if self.tensile_strength is not None:
            ts = require_range("joint.tensile_strength", self.tensile_strength, 0.0, None, lo_open=False)
            object.__setattr__(self, "tensile_strength", ts)

    @property
    def initial_stiffness(self) -> float:
        return self.kn

    def stress(self, closure):
        """sigma(delta) of the unbroken joint (NP-1), for an array of closures (m)."""
        d = np.asarray(closure, dtype=float)
        if np.any(d >= self.max_closure):
            raise SceneError("joint.closure", float(np.max(d)), f"allowed value < max_closure = {self.max_closure:g} m")
        comp = self.kn * d / (1.0 - d / self.max_closure)
        ts = self.tensile_strength
        tens = np.zeros_like(d) if ts is None else np.where(self.kn * d > -ts, self.kn * d, 0.0)
        return np.where(d >= 0.0, comp, tens)

    def stepper(self, impedance: float, peak: float, duration: float) -> _BBStepper:
        return _BBStepper(self, impedance, peak, duration)


class _BBStepper:
    """The Barton-Bandis joint's state (closure, broken) and its branch-wise integration."""

    #: local error accepted per step on a stiff compressive step, relative to the closure and the
    #: velocity scales (step doubling; the Lobatto step's error is far below it when not stiff)
    TOL = 1e-11

    def __init__(self, law: BartonBandis, Z: float, peak: float, duration: float):
        self.kn, self.dm, self.ts = law.kn, law.max_closure, law.tensile_strength
        self.Z, self.theta = Z, Z / (2.0 * law.kn)
        self.scale = min(2.0 * peak * duration, self.dm)
        self.v_scale = peak
        self.jump = self.stress = self.slip = self.dissipated = 0.0
        self.events = 0
        self.broken = False
        self._cache: dict = {}

    # ---- the law
    def _sigma(self, d: float) -> float:
        if d >= 0.0:
            return self.kn * d / (1.0 - d / self.dm)
        if self.ts is None or self.broken:
            return 0.0
        return self.kn * d

    def _rate(self, d: float) -> tuple[float, float]:
        """(sigma/Z, sigma'/Z) of the compressive branch (analytic also for delta < 0)."""
        y = 1.0 - d / self.dm
        return self.kn * d / (y * self.Z), self.kn / (y * y * self.Z)

    def stored(self) -> float:
        d = self.jump
        if d < 0.0:
            return 0.0 if (self.ts is None or self.broken) else 0.5 * self.kn * d * d
        if math.isinf(self.dm):
            return 0.5 * self.kn * d * d
        e = d / self.dm  # W = kn dm^2 (-ln(1 - e) - e)
        w = -math.log1p(-e) - e if e > 1e-3 else sum(e**m / m for m in range(2, 12))
        return self.kn * self.dm**2 * w

    # ---- branches
    def _branch(self, c, L: float) -> int:
        d = self.jump
        if d > 0.0 or (d == 0.0 and ahead(c, L) > 0.0):
            return _CLOSED
        return _TENSION if (self.ts is not None and not self.broken) else _OPEN

    def _lobatto(self, d0: float, c, s: float) -> tuple[float, float] | None:
        return lobatto_step(d0, s, (c[0], value(c, 0.5 * s), value(c, s)), self._rate, self.dm, self.scale)

    def _closed(self, d0: float, c, s: float, depth: int = 0) -> float:
        """delta(s) on the compressive branch from d0. A stiff step (2 s sigma'/Z >= 0.05), or
        one that moves 1 - delta/max_closure by more than 1e-3 of itself, is checked against two
        half steps (step doubling: their difference within TOL of the closure
        and velocity scales); a step is halved where that fails, Newton fails or the tangent
        stiffness changes by more than 4x over it."""
        res = self._lobatto(d0, c, s)
        if depth < 40 and res is not None:
            y0, y1 = 1.0 - d0 / self.dm, 1.0 - res[1] / self.dm
            if 0.5 <= y0 / y1 <= 2.0:
                if 2.0 * s * self._rate(d0)[1] < 0.05 and abs(y1 - y0) <= 1e-3 * y1:
                    return res[1]  # neither stiff nor far into the nonlinearity
                half = 0.5 * s
                a = self._lobatto(d0, c, half)
                b = None if a is None else self._lobatto(a[1], shift(c, half), half)
                if b is not None:
                    err_d = abs(b[1] - res[1])
                    err_v = abs(self._rate(b[1])[0] - self._rate(res[1])[0])
                    if err_d <= self.TOL * self.scale and err_v <= self.TOL * self.v_scale:
                        return b[1]
        elif res is not None:
            return res[1]
        if depth >= 40:
            raise RuntimeError("barton-bandis step did not converge")  # not reached: Newton converges for small s
        half = 0.5 * s
        d_half = self._closed(d0, c, half, depth + 1)
        return self._closed(d_half, shift(c, half), half, depth + 1)

    def _solve(self, br: int, d0: float, c, s: float, cache: dict | None = None) -> float:
        """delta(s) from d0 on branch ``br`` (c about the start)."""
        if br == _CLOSED:
            return self._closed(d0, c, s)
        return relax(d0, c, s, self.theta if br == _TENSION else math.inf, cache)

    def _event(self, br: int, d0: float, c, L: float, end: float) -> tuple[float, float, bool] | None:
        """The first change of branch in (0, L] from d0 as (time, closure there, whether the joint
        breaks), or None; ``end`` is the branch's closure at L."""
        if br == _CLOSED:
            if end >= 0.0:
                return None
            r = first_root(lambda s: self._closed(d0, c, s), 0.0, L, 1.0, samples=1)  # opens
            return None if r is None else (r, 0.0, False)
        mid = self._solve(br, d0, c, 0.5 * L, self._cache)
        fail = -self.ts / self.kn if br == _TENSION else -math.inf  # type: ignore[operator]
        if max(end, mid) <= 0.0 and min(end, mid) >= fail:
            return None
        r_close = first_root(lambda s: self._solve(br, d0, c, s), 0.0, L, -1.0)
        r_fail = first_root(lambda s: self._solve(br, d0, c, s) - fail, 0.0, L, 1.0) if br == _TENSION else None
        if r_fail is not None and (r_close is None or r_fail < r_close):
            return r_fail, fail, True
        return None if r_close is None else (r_close, 0.0, False)

    def advance(self, c, s0: float, s1: float) -> None:
        for _ in range(16):  # branch changes in one sub-step (then finish on the last branch)
            cs = shift(c, s0) if s0 else c
            L = s1 - s0
            br = self._branch(cs, L)
            d0 = self.jump
            end = self._solve(br, d0, cs, L, self._cache)
            nxt = self._event(br, d0, cs, L, end)
            if nxt is None:  # no change of branch (or one too short to bracket)
                self.jump = end
                break
            r, self.jump, breaks = nxt
            self.events += 1
            if breaks:
                self.broken = True
                self.dissipated += 0.5 * self.ts**2 / self.kn  # type: ignore[operator]
            s0 = s0 + r
            if s0 >= s1:
                break
        else:
            cs = shift(c, s0)
            self.jump = self._solve(self._branch(cs, s1 - s0), self.jump, cs, s1 - s0)
        self.stress = self._sigma(self.jump)


def normal_law(
    name: str, kn: float, max_closure: float | None = None, tensile_strength: float | None = None, key: str = "--law"
):
    """The normal law ``name`` (``linear`` or ``barton-bandis``) with its parameters; SceneError
    naming the key for an unknown name or a parameter the law does not take or needs."""
    if name == "linear":
        for k, v in (("max_closure", max_closure), ("tensile_strength", tensile_strength)):
            if v is not None:
                raise SceneError(f"joint.{k}", v, "only for law 'barton-bandis'")
        return LinearSpring(require_range("joint.kn", kn, 0.0, None))
    if name == "barton-bandis":
        if max_closure is None:
            raise SceneError("joint.max_closure", None, "law 'barton-bandis' needs 0 < max_closure (m)")
        return BartonBandis(kn, max_closure, tensile_strength)
    raise SceneError(key, name, f"allowed {', '.join(NORMAL_LAWS)}")


def p_transient(
    pulse,
    dt: float,
    law,
    positions,
    material: Material | None = None,
    *,
    t_end: float | None = None,
) -> JointTransient:
    """P wave at normal incidence across joints with nonlinear laws (time domain).

    Args:
        pulse: incident particle velocity (callable with ``duration``, m/s; amplitude matters).
        dt: output step (s).
        law: a law (:class:`BartonBandis`, :class:`LinearSpring`) or one per joint.
        positions: joint positions (m), strictly increasing.
        material: the rock (Z = rho Cp, Cp); the paper's rock by default.
        t_end: end of the window (s); default as :func:`dlsm_plugin.analytic.vws.transmitted_transient`
            with the initial stiffnesses: the delay, twice the pulse, ten relaxation times
            sum(Z / (2 kn)) capped at 100 pulse durations.

    Returns:
        A :class:`~dlsm_plugin.analytic.characteristics.JointTransient`: transmitted velocity after
        the last joint, reflected before the first, closure (``jump``) and stress of every joint.
    """
    mat = PAPER_ROCK if material is None else material
    return transient(pulse, dt, law, positions, mat.Z, mat.Cp, t_end)
