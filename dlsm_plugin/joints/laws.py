"""Joint laws by name (entry-point group ``dlsm_plugin.joint_laws``, ``[[joints]] law = "<name>"``).

A joint law is a class with

* ``keys``: the keys of a ``[[joints]]`` table it reads (the scene refuses any other key that is
  not one of the joint's placement keys, naming ``joints[k].<key>``);
* ``from_params(table, key) -> law``: the law of one ``[[joints]]`` table (``key`` = "joints[k]",
  errors name ``joints[k].<key>``);
* ``kn``, ``ks``: its normal and shear stiffness [Pa/m], the displacement-discontinuity law
  sigma = kn [u_n], tau = ks [u_s] that :func:`dlsm_plugin.joints.cut.cut_bonds` turns into pair
  bonds (Eqs 5-6, series form).

The built-in one is :class:`Linear` (the law of a table without ``law``); a plugin package adds others the same way (e.g. the
``infilled`` law of examples/plugin_example).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

from dlsm_plugin.errors import SceneError, require_range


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


@dataclass(frozen=True)
class Linear:
    """Linear joint: kn [Pa/m] (required) and ks [Pa/m] (default kn; 0 allowed: no shear)."""

    kn: float
    ks: float

    keys = ("kn", "ks")

    @classmethod
    def from_params(cls, table: dict, key: str) -> "Linear":
        kn = require_range(f"{key}.kn", require_key(key, table, "kn"), 0.0, None)
        ks = require_range(f"{key}.ks", table.get("ks", kn), 0.0, None, lo_open=False)
        return cls(kn, ks)


__all__ = ["JointLaw", "Linear", "require_key"]
