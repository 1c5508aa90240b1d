"""Normally incident S wave (or SH at an angle) across N Coulomb joints, time domain (exact reference).

The S wave is polarised along the joints (velocity v along y; SH: along z). The shear traction
tau = -sigma_xy and the shear jump w = u_y(x-) - u_y(x+) play the parts of the normal stress and
the closure of :mod:`dlsm_plugin.analytic.nonlinear_p`: a right-going wave of velocity v carries
tau = Zs v (Zs = rho Cs), and MC-1 gives dw/dt = 2 (a - b - tau / Zs).

The joint (CS-1): the jump is an elastic part and a slip, w = w_e + w_s, tau = ks w_e, and
|tau| <= S = cohesion + sigma_n tan(phi) under the constant normal stress sigma_n (compressive,
Pa). While |tau| < S (or the joint unloads) it sticks: dw_s/dt = 0, so

    dtau/dt = 2 ks (a - b - tau / Zs)                                                      (CS-2)

(the linear joint, solved exactly per step, JS-2). When |tau| reaches S and the waves drive it
further, sign(tau) (a - b - tau / Zs) > 0, it slips rigid-plastically at tau = +-S:

    dw_s/dt = dw/dt = 2 (a - b - tau / Zs),   dtau/dt = 0,                                  (CS-3)

until the drive changes sign; then it sticks (unloads elastically) at tau = +-S. The slip rate
has the sign of tau throughout, so the friction dissipates D = int tau dw_s >= 0, and

    Zs int v_in^2 = Zs int v_t^2 + Zs int v_r^2 + tau^2 / (2 ks) + D   (one joint, MC-3).

SH at incidence theta (from the normal) is the same problem with Zs cos(theta) and the apparent
speed Cs / cos(theta) along the normal: every wave of the problem shares the slowness along the
joint, so each joint sees the same history shifted in time by its position along the joint.

Dilation is excluded: under a normally incident S wave with sigma_n held constant the joint's
normal displacement cannot change without radiating P waves: a joint that opens by tan(psi) |dw_s|
pushes the rock on both sides apart, each side takes a P wave of velocity tan(psi) |dw_s/dt| / 2,
and sigma_n (so the strength) rises by up to Z tan(psi) |dw_s/dt| / 2 (all of it for a normally
rigid joint, less as its normal compliance takes part of the opening). That coupled P-S problem is
not this reference, which refuses ``dilation_angle_deg != 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dlsm_plugin.analytic.characteristics import JointTransient, LinearSpring, transient
from dlsm_plugin.analytic.joint_step import ahead, first_root, relax, shift
from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.material import PAPER_ROCK, Material

__all__ = ["SHEAR_LAWS", "Coulomb", "LinearSpring", "s_transient", "shear_law"]

#: Shear joint laws by name (the CLI's ``--law`` for S waves).
SHEAR_LAWS = ("linear", "coulomb")


@dataclass(frozen=True)
class Coulomb:
    """Elastic-perfectly plastic (Coulomb) shear joint under a constant normal stress (CS-1).

    Args:
        ks: shear stiffness (Pa/m), > 0.
        normal_stress: sigma_n (Pa, compression positive), >= 0.
        friction_angle_deg: phi (deg), 0 <= phi < 90.
        cohesion: c (Pa), >= 0.
        dilation_angle_deg: must be 0 (dilation is excluded, see the module docstring).
    """

    ks: float
    normal_stress: float
    friction_angle_deg: float
    cohesion: float = 0.0
    dilation_angle_deg: float = 0.0
    name: str = "coulomb"

    def __post_init__(self):
        object.__setattr__(self, "ks", require_range("joint.ks", self.ks, 0.0, None))
        object.__setattr__(
            self, "normal_stress", require_range("joint.normal_stress", self.normal_stress, 0.0, None, lo_open=False)
        )
        phi = require_range("joint.friction_angle_deg", self.friction_angle_deg, 0.0, 90.0, lo_open=False)
        object.__setattr__(self, "friction_angle_deg", phi)
        object.__setattr__(self, "cohesion", require_range("joint.cohesion", self.cohesion, 0.0, None, lo_open=False))
        psi = require_range("joint.dilation_angle_deg", self.dilation_angle_deg)
        if psi != 0.0:
            raise SceneError(
                "joint.dilation_angle_deg",
                psi,
                "only 0: a dilating joint under a normally incident S wave radiates a P wave "
                "and changes its own normal stress (a coupled problem this reference excludes)",
            )

    @property
    def initial_stiffness(self) -> float:
        return self.ks

    @property
    def strength(self) -> float:
        """S = cohesion + sigma_n tan(phi) (Pa)."""
        return self.cohesion + self.normal_stress * math.tan(math.radians(self.friction_angle_deg))

    def stepper(self, impedance: float, peak: float, duration: float) -> _CoulombStepper:
        return _CoulombStepper(self.ks, self.strength, impedance)


class _CoulombStepper:
    """tau, slip and the mode (0 stick, +-1 slipping with tau = +-S) of one Coulomb joint."""

    def __init__(self, ks: float, S: float, Zs: float):
        self.ks, self.S, self.Zs = ks, S, Zs
        self.theta = Zs / (2.0 * ks)
        self.stress = self.slip = self.dissipated = 0.0
        self.mode = 0
        self.events = 0
        self._cache: dict = {}

    @property
    def jump(self) -> float:
        return self.stress / self.ks + self.slip

    def stored(self) -> float:
        return 0.5 * self.stress**2 / self.ks

    def _stick(self, tau0: float, c, s: float, cache: dict | None = None) -> float:
        """tau(s) while sticking (CS-2, exact)."""
        return self.ks * relax(tau0 / self.ks, c, s, self.theta, cache)

    def _drive(self, sign: float, c) -> tuple[float, float, float]:
        """sign (u - sign S / Zs) as a quadratic: > 0 while the joint slips with tau = sign S."""
        return (sign * c[0] - self.S / self.Zs, sign * c[1], sign * c[2])

    def _slip_to(self, sign: float, c, s: float) -> None:
        """Slip over [0, s] at tau = sign S (CS-3): w_s += 2 int (u - tau / Zs)."""
        dw = sign * relax(0.0, self._drive(sign, c), s, math.inf)
        self.slip += dw
        self.dissipated += self.S * abs(dw)

    def _choose(self, c, L: float) -> None:
        """At |tau| = S: slip if the waves drive it further, else stick."""
        sign = math.copysign(1.0, self.stress) if self.stress != 0.0 else ahead(c, L)  # S = 0: the way u drives
        self.mode = int(sign) if sign != 0.0 and ahead(self._drive(sign, c), L) > 0.0 else 0

    def _reaches_strength(self, tau0: float, c, L: float) -> tuple[float, float] | None:
        """(time, tau = +-S) where sticking first reaches the strength in (0, L], or None."""
        S = self.S
        r_up = first_root(lambda s: S - self._stick(tau0, c, s), 0.0, L, 1.0)
        r_dn = first_root(lambda s: S + self._stick(tau0, c, s), 0.0, L, 1.0)
        hits = [(r, v) for r, v in ((r_up, S), (r_dn, -S)) if r is not None]
        return min(hits) if hits else None

    def _drive_ends(self, sign: float, c, L: float) -> float | None:
        """The first time in (0, L] where the slip's drive turns negative, or None."""
        d = self._drive(sign, c)
        return first_root(lambda s: d[0] + s * (d[1] + s * d[2]), 0.0, L, 1.0)

    def advance(self, c, s0: float, s1: float) -> None:
        S = self.S
        for _ in range(16):  # branch changes in one sub-step (then finish on the last branch)
            cs = shift(c, s0) if s0 else c
            L = s1 - s0
            if self.mode == 0 and abs(self.stress) >= S:
                self._choose(cs, L)  # at the strength: slips on if the waves drive it outwards
            if self.mode == 0:
                tau0 = self.stress
                end = self._stick(tau0, cs, L, self._cache)
                mid = self._stick(tau0, cs, 0.5 * L, self._cache)
                if max(abs(end), abs(mid)) <= S:
                    self.stress = end
                    return
                hit = self._reaches_strength(tau0, cs, L)
                if hit is None:  # not bracketed: clip to the strength
                    self.stress = max(-S, min(S, end))
                    return
                r, self.stress = hit
                self.events += 1
                s0 += r
                self._choose(shift(c, s0), s1 - s0)
            else:
                sign = float(self.mode)
                r_end = self._drive_ends(sign, cs, L)
                if r_end is None:
                    self._slip_to(sign, cs, L)
                    return
                self._slip_to(sign, cs, r_end)
                self.mode = 0
                self.events += 1
                s0 += r_end
            if s0 >= s1:
                return
        cs = shift(c, s0)  # many changes in one sub-step: finish on the last branch
        if self.mode == 0:
            self.stress = max(-S, min(S, self._stick(self.stress, cs, s1 - s0)))
        else:
            self._slip_to(float(self.mode), cs, s1 - s0)


def shear_law(
    name: str,
    ks: float,
    normal_stress: float | None = None,
    friction_angle_deg: float | None = None,
    cohesion: float | None = None,
    dilation_angle_deg: float | None = None,
    key: str = "--law",
):
    """The shear law ``name`` (``linear`` or ``coulomb``) with its parameters; SceneError naming
    the key for an unknown name or a parameter the law does not take or needs."""
    coulomb = {
        "normal_stress": normal_stress,
        "friction_angle_deg": friction_angle_deg,
        "cohesion": cohesion,
        "dilation_angle_deg": dilation_angle_deg,
    }
    if name == "linear":
        for k, v in coulomb.items():
            if v is not None:
                raise SceneError(f"joint.{k}", v, "only for law 'coulomb'")
        return LinearSpring(require_range("joint.ks", ks, 0.0, None))
    if name == "coulomb":
        for k in ("normal_stress", "friction_angle_deg"):
            if coulomb[k] is None:
                raise SceneError(f"joint.{k}", None, f"law 'coulomb' needs {k}")
        return Coulomb(
            ks,
            normal_stress,  # type: ignore[arg-type]
            friction_angle_deg,  # type: ignore[arg-type]
            0.0 if cohesion is None else cohesion,
            0.0 if dilation_angle_deg is None else dilation_angle_deg,
        )
    raise SceneError(key, name, f"allowed {', '.join(SHEAR_LAWS)}")


def s_transient(
    pulse,
    dt: float,
    law,
    positions,
    material: Material | None = None,
    *,
    incidence_deg: float = 0.0,
    t_end: float | None = None,
) -> JointTransient:
    """S wave at normal incidence (SH at ``incidence_deg``) across Coulomb or linear joints.

    Args:
        pulse: incident particle velocity along the polarisation (callable with ``duration``, m/s).
        dt: output step (s).
        law: a law (:class:`Coulomb`, :class:`LinearSpring` with k = ks) or one per joint.
        positions: joint positions along the normal (m), strictly increasing.
        material: the rock (Zs = rho Cs, Cs); the paper's rock by default.
        incidence_deg: SH incidence angle from the joint normal, 0 <= theta < 90.
        t_end: end of the window (s); default: the delay, twice the pulse and ten elastic
            relaxation times sum(Zs cos(theta) / (2 ks)) capped at 100 pulse durations.

    Returns:
        A :class:`~dlsm_plugin.analytic.characteristics.JointTransient` with ``stress`` = tau,
        ``jump`` = w and ``slip`` = w_s per joint, and the friction in ``energy["dissipated"]``.
    """
    mat = PAPER_ROCK if material is None else material
    theta = require_range("vws.incidence_deg", incidence_deg, 0.0, 90.0, lo_open=False)
    cos = math.cos(math.radians(theta))
    return transient(pulse, dt, law, positions, mat.Zs * cos, mat.Cs / cos, t_end)
