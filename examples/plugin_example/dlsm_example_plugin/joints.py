"""A filled joint: a thin infill layer of thickness t and elastic infill (E_f, nu_f) (example plugin).

    kn = M_f / t,    ks = G_f / t,    M_f = E_f (1 - nu_f) / ((1 + nu_f)(1 - 2 nu_f)),  G_f = E_f / (2 (1 + nu_f))

(the layer in uniaxial strain and in simple shear). Registered in the entry-point group
``dlsm_plugin.joint_laws`` by this package's pyproject.toml; what a joint law needs (see
dlsm_plugin/joints/laws.py): ``keys`` (its keys in a [[joints]] table), ``from_params(table, key)``
and the stiffnesses ``kn``, ``ks`` [Pa/m].
"""

from __future__ import annotations

from dataclasses import dataclass

from dlsm_plugin.errors import require_range
from dlsm_plugin.joints.laws import require_key


@dataclass(frozen=True)
class Infilled:
    thickness: float  # t [m]
    fill_youngs_modulus: float  # E_f [Pa]
    fill_poisson_ratio: float  # nu_f [-]

    keys = ("thickness", "fill_youngs_modulus", "fill_poisson_ratio")

    @classmethod
    def from_params(cls, table: dict, key: str) -> "Infilled":
        vals = [
            require_range(f"{key}.{k}", require_key(key, table, k), *lim)
            for k, lim in zip(cls.keys, ((0.0, None), (0.0, None), (-1.0, 0.5)))
        ]
        return cls(*vals)

    @property
    def kn(self) -> float:
        E, nu = self.fill_youngs_modulus, self.fill_poisson_ratio
        return E * (1.0 - nu) / ((1.0 + nu) * (1.0 - 2.0 * nu)) / self.thickness

    @property
    def ks(self) -> float:
        return self.fill_youngs_modulus / (2.0 * (1.0 + self.fill_poisson_ratio)) / self.thickness


__all__ = ["Infilled"]
