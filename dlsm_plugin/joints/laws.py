"""Joint laws by name (entry-point group ``dlsm_plugin.joint_laws``, ``[[joints]] law = "<name>"``).

A joint law is a class with

* ``keys``: the keys of a ``[[joints]]`` table it reads (the scene refuses any other key that is
  not one of the joint's placement keys, naming ``joints[k].<key>``);
* ``from_params(table, key) -> law``: the law of one ``[[joints]]`` table (``key`` = "joints[k]",
  errors name ``joints[k].<key>``);
* ``kn``, ``ks``: its normal and shear stiffness [Pa/m] (for a law with state: the initial ones,
  at zero closure and slip), the displacement-discontinuity law sigma = kn [u_n], tau = ks [u_s]
  that :func:`dlsm_plugin.joints.cut.cut_bonds` turns into pair bonds (Eqs 5-6, series form).

A law *with state* (closure, slip: what a joint's history decides) has in addition

* ``kernel``: a :class:`~dlsm_plugin.joints.stateful.JointKernel`, the compiled kernel that
  updates the state of its cut bonds and their forces every step (the built-in laws share
  :data:`~dlsm_plugin.joints.stateful.JOINT_PLANE`);
* ``parameters() -> tuple[float, ...]``: the joint's row of the kernel's parameters;
* ``stiffest() -> (kn, ks)``: the largest tangent stiffnesses [Pa/m] the law can reach (inf
  allowed): the critical step is found with them;
* ``check_preload(sigma_n, tau, key)``: a SceneError naming ``key`` if the law cannot carry the
  initial normal stress sigma_n (Pa, compression positive) and shear stress magnitude tau (Pa)
  of ``[initial_stress]`` on its plane.

The built-in laws are :class:`Linear` (the law of a table without ``law``), :class:`BartonBandis`
and :class:`Coulomb`; :class:`Linear` has the state kernel's methods too, for a linear joint whose
state is asked for (a joint probe, a joint field). A plugin package adds others the same way (e.g.
the ``infilled`` law of examples/plugin_example).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.joints.stateful import JOINT_PLANE

#: the ``normal_law`` behaviours of a Coulomb joint
NORMAL_LAWS = ("linear", "barton-bandis")


@runtime_checkable
class JointLaw(Protocol):
    """What a joint law's instances have (see the module docstring)."""

    keys: ClassVar[tuple[str, ...]]

    @property
    def kn(self) -> float:
        """Normal stiffness [Pa/m]."""

    @property
    def ks(self) -> float:
        """Shear stiffness [Pa/m]."""


def require_key(key: str, table: dict, name: str):
    """``table[name]``; a SceneError naming ``key.name`` if it is missing."""
    if name not in table:
        raise SceneError(f"{key}.{name}", None, "is required")
    return table[name]


def has_state(law) -> bool:
    """Whether a joint law keeps state (has a ``kernel``): its cut bonds always run on it."""
    return getattr(law, "kernel", None) is not None and getattr(law, "stateful", True)


def _stiffnesses(table: dict, key: str, zero_ks: bool) -> tuple[float, float]:
    kn = require_range(f"{key}.kn", require_key(key, table, "kn"), 0.0, None)
    ks = require_range(f"{key}.ks", table.get("ks", kn), 0.0, None, lo_open=not zero_ks)
    return kn, ks


def _tension(table: dict, key: str) -> float | None:
    ts = table.get("tensile_strength")
    return None if ts is None else require_range(f"{key}.tensile_strength", ts, 0.0, None, lo_open=False)


def _refuse_tension(key: str, sigma_n: float, strength: float | None, law: str) -> None:
    """A Barton-Bandis joint cannot start in a tension it cannot carry (none without a strength)."""
    limit = 0.0 if strength is None else strength
    if sigma_n < 0.0 and -sigma_n >= limit:
        raise SceneError(
            "initial_stress.sigma",
            f"normal stress {sigma_n:g} Pa on {key}",
            f"puts the joint ({law}) in a tension it cannot carry (allowed: compression, or tension "
            f"below {key}.tensile_strength = {strength if strength is not None else 0:g} Pa)",
        )


@dataclass(frozen=True)
class Linear:
    """Linear joint: kn [Pa/m] (required) and ks [Pa/m] (default kn; 0 allowed: no shear)."""

    kn: float
    ks: float

    keys = ("kn", "ks")
    #: a linear joint runs on the linear pair kernel unless its state is asked for
    stateful: ClassVar[bool] = False
    kernel: ClassVar = JOINT_PLANE

    @classmethod
    def from_params(cls, table: dict, key: str) -> "Linear":
        return cls(*_stiffnesses(table, key, zero_ks=True))

    def parameters(self) -> tuple[float, ...]:
        return JOINT_PLANE.parameters(self.kn, math.inf, math.inf, self.ks)

    def stiffest(self) -> tuple[float, float]:
        return self.kn, self.ks

    def check_preload(self, sigma_n: float, tau: float, key: str) -> None:
        """A linear joint carries any initial stress."""


@dataclass(frozen=True)
class BartonBandis:
    """Barton-Bandis normal closure (docs/theory.md, NP-1), linear shear.

    sigma = kn delta / (1 - delta / max_closure) for the closure delta >= 0; in tension no stress
    unless ``tensile_strength`` is given (then linear, kn delta, until the tension reaches it: the
    joint breaks and carries no tension from then on). Keys: ``kn`` (initial stiffness, Pa/m),
    ``max_closure`` (m), ``tensile_strength`` (Pa, optional), ``ks`` (Pa/m, default kn).
    """

    kn: float
    max_closure: float
    ks: float
    tensile_strength: float | None = None

    keys = ("kn", "max_closure", "tensile_strength", "ks")
    kernel: ClassVar = JOINT_PLANE

    @classmethod
    def from_params(cls, table: dict, key: str) -> "BartonBandis":
        kn, ks = _stiffnesses(table, key, zero_ks=False)
        dm = require_range(f"{key}.max_closure", require_key(key, table, "max_closure"), 0.0, None)
        return cls(kn, dm, ks, _tension(table, key))

    def parameters(self) -> tuple[float, ...]:
        ts = 0.0 if self.tensile_strength is None else self.tensile_strength
        return JOINT_PLANE.parameters(self.kn, self.max_closure, ts, self.ks)

    def stiffest(self) -> tuple[float, float]:
        return math.inf, self.ks  # the tangent kn / (1 - delta/max_closure)^2 has no bound

    def check_preload(self, sigma_n: float, tau: float, key: str) -> None:
        _refuse_tension(key, sigma_n, self.tensile_strength, "barton-bandis")


@dataclass(frozen=True)
class Coulomb:
    """Coulomb slip (docs/theory.md, CS-1, JP-3): elastic ks until |tau| reaches
    cohesion + sigma_n tan(friction_angle), then slip; optional dilation (the joint opens by
    tan(dilation_angle) per unit slip while it slips under compression).

    Keys: ``kn``, ``ks`` (Pa/m, ks default kn), ``friction_angle_deg`` (required), ``cohesion``
    (Pa, default 0), ``dilation_angle_deg`` (default 0, at most the friction angle: a joint that
    dilates more than its friction angle would give back more work than friction takes),
    ``normal_law`` ("linear", default: kn in tension and compression; "barton-bandis": with
    ``max_closure`` and optional ``tensile_strength``, as :class:`BartonBandis`).
    """

    kn: float
    ks: float
    friction_angle_deg: float
    cohesion: float = 0.0
    dilation_angle_deg: float = 0.0
    normal_law: str = "linear"
    max_closure: float | None = None
    tensile_strength: float | None = None

    keys = (
        "kn",
        "ks",
        "friction_angle_deg",
        "cohesion",
        "dilation_angle_deg",
        "normal_law",
        "max_closure",
        "tensile_strength",
    )
    kernel: ClassVar = JOINT_PLANE

    @classmethod
    def from_params(cls, table: dict, key: str) -> "Coulomb":
        kn, ks = _stiffnesses(table, key, zero_ks=False)
        phi = require_range(
            f"{key}.friction_angle_deg", require_key(key, table, "friction_angle_deg"), 0.0, 90.0, lo_open=False
        )
        c = require_range(f"{key}.cohesion", table.get("cohesion", 0.0), 0.0, None, lo_open=False)
        psi = require_range(f"{key}.dilation_angle_deg", table.get("dilation_angle_deg", 0.0), 0.0, phi, False, False)
        normal = table.get("normal_law", "linear")
        if normal not in NORMAL_LAWS:
            raise SceneError(f"{key}.normal_law", normal, f"allowed: {', '.join(NORMAL_LAWS)}")
        dm = None
        if normal == "barton-bandis":
            dm = require_range(f"{key}.max_closure", require_key(key, table, "max_closure"), 0.0, None)
        else:
            for k in ("max_closure", "tensile_strength"):
                if k in table:
                    raise SceneError(f"{key}.{k}", table[k], 'only with normal_law = "barton-bandis"')
        return cls(kn, ks, phi, c, psi, normal, dm, _tension(table, key))

    def parameters(self) -> tuple[float, ...]:
        if self.normal_law == "barton-bandis":
            dm = self.max_closure if self.max_closure is not None else math.inf
            ts = 0.0 if self.tensile_strength is None else self.tensile_strength
        else:
            dm, ts = math.inf, math.inf
        return JOINT_PLANE.parameters(
            self.kn,
            dm,
            ts,
            self.ks,
            math.tan(math.radians(self.friction_angle_deg)),
            self.cohesion,
            math.tan(math.radians(self.dilation_angle_deg)),
        )

    def stiffest(self) -> tuple[float, float]:
        return (math.inf if self.normal_law == "barton-bandis" else self.kn), self.ks

    def strength(self, sigma_n: float) -> float:
        """cohesion + sigma_n tan(phi) (Pa), at least 0."""
        return max(0.0, self.cohesion + sigma_n * math.tan(math.radians(self.friction_angle_deg)))

    def check_preload(self, sigma_n: float, tau: float, key: str) -> None:
        if self.normal_law == "barton-bandis":
            _refuse_tension(key, sigma_n, self.tensile_strength, "coulomb, normal_law barton-bandis")
        S = self.strength(sigma_n)
        if tau > S:
            raise SceneError(
                "initial_stress.sigma",
                f"shear stress {tau:g} Pa on {key}",
                f"exceeds the joint's strength cohesion + sigma_n tan(phi) = {S:g} Pa at its normal stress "
                f"{sigma_n:g} Pa (the joint would slip before the run starts; allowed: |tau| <= {S:g} Pa)",
            )


__all__ = ["NORMAL_LAWS", "BartonBandis", "Coulomb", "JointLaw", "Linear", "has_state", "require_key"]
