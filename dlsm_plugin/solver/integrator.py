"""Explicit central differences with a diagonal dashpot, written once for every region.

With velocities at half steps (paper Fig 1b: forces -> accelerations -> velocities -> positions):

    m (v[n+1/2] - v[n-1/2]) / dt = f_int(u[n]) + f_ext(t[n]) - c (v[n+1/2] + v[n-1/2]) / 2
    u[n+1] = u[n] + dt v[n+1/2]

so v[n+1/2] = ((m/dt - c/2) v[n-1/2] + f) / (m/dt + c/2); fixed dofs keep v = 0.
The scheme is second-order and, undamped, conserves the discrete energy

    H[n+1/2] = 1/2 v[n+1/2].M v[n+1/2] + 1/2 u[n].K u[n+1]

exactly for a symmetric K (see docs/theory.md); :func:`shadow_energy` evaluates it.
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.solver.kernels import central_difference_update
from dlsm_plugin.regions.base import Region


class CentralDifference:
    """State and one step of the scheme for a single region (coupled regions share dofs)."""

    def __init__(self, region: Region, dt: float):
        self.region = region
        self.dt = float(dt)
        n = region.n_dof
        self.u = np.zeros(n)
        self.v = np.zeros(n)  # v[n-1/2]
        self.f = np.zeros(n)
        self.t = 0.0
        self.step_index = 0
        self.terms = getattr(region, "force_terms", [])  # regions.base.ForceTerm: term(t, u, v, f)
        self._ab: tuple[np.ndarray, np.ndarray] | None = None
        self._ab = self.coefficients()

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """(a, b) of the update v[n+1/2] = a v[n-1/2] + b f, per dof (0 on held dofs), from the
        region's mass, dashpots and held dofs (re-made from them, to the bit, after
        :meth:`release_coefficients`: a run does not change them)."""
        if self._ab is None:
            m, c = self.region.mass, self.region.damping
            free = ~self.region.fixed
            with np.errstate(divide="ignore", invalid="ignore"):
                denom = m / self.dt + 0.5 * c
                self._ab = (np.where(free, (m / self.dt - 0.5 * c) / denom, 0.0), np.where(free, 1.0 / denom, 0.0))
        return self._ab

    def release_coefficients(self) -> None:
        """Drop a and b (2 x 24 B per particle) while a stepper holds its own copy (the grid's)."""
        self._ab = None

    @property
    def _a(self) -> np.ndarray:
        return self.coefficients()[0]

    @property
    def _b(self) -> np.ndarray:
        return self.coefficients()[1]

    def compute_force(self) -> np.ndarray:
        """f = f_int(u[n]) + f_ext(t[n]) + the region's force terms at (t[n], u[n], v[n-1/2]);
        returns the force array (reused)."""
        self.region.internal_force(self.u, self.f)
        self.region.external_force(self.t, self.f)
        for term in self.terms:
            term(self.t, self.u, self.v, self.f)
        return self.f

    def advance(self) -> None:
        """One step from t[n] to t[n+1]: the force at u[n] must be in ``self.f``."""
        a, b = self.coefficients()
        central_difference_update(self.u, self.v, self.f, a, b, self.dt)
        self.t = (self.step_index + 1) * self.dt
        self.step_index += 1

    def step(self) -> None:
        self.compute_force()
        self.advance()


def shadow_energy(mass: np.ndarray, v_half: np.ndarray, u_n: np.ndarray, f_int_next: np.ndarray) -> float:
    """H[n+1/2] = 1/2 v.M v - 1/2 u[n].f_int(u[n+1]), the energy central differences conserve."""
    return 0.5 * float(np.dot(mass * v_half, v_half)) - 0.5 * float(np.dot(u_n, f_int_next))


__all__ = ["CentralDifference", "shadow_energy"]
