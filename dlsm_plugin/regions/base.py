"""The small interface every region (DLSM particles, dolfinx FEM) offers to the one integrator.

Unknowns are flat float64 vectors of length ``n_dof`` (3 per particle or node, ordered
x0, y0, z0, x1, ...). A region contributes a lumped mass, a diagonal dashpot (absorbing
boundaries, Eqs 7-8), fixed dofs, the internal force -K u and its source forces, and optionally
``force_terms`` (:class:`ForceTerm`: forces that need u[n] or v[n-1/2]); the central-difference loop in :mod:`dlsm_plugin.solver.integrator` is written once for all of them.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Region(Protocol):
    n_dof: int
    mass: np.ndarray  # (n_dof,) lumped mass [kg]
    damping: np.ndarray  # (n_dof,) diagonal dashpot coefficients [N s/m] (absorbing faces)
    fixed: np.ndarray  # (n_dof,) bool, dofs held at zero displacement

    def internal_force(self, u: np.ndarray, f: np.ndarray) -> None:
        """Overwrite ``f`` with the internal force -K u [N]."""

    def external_force(self, t: float, f: np.ndarray) -> None:
        """Add the source (and other applied) forces at time ``t`` to ``f`` [N]."""

    def stable_dt(self) -> float:
        """Critical central-difference step 2/omega_max of the undamped region [s]."""


@runtime_checkable
class ForceTerm(Protocol):
    """An extra force a region lists in its optional ``force_terms`` (e.g. the explicit
    off-diagonal dashpot of an inclined viscous gmsh face, -C_off v[n]).

    The integrator calls every term once per step, after ``internal_force`` and
    ``external_force``, as ``term(t, u, v, f)``: t = t[n] [s], u = u[n] [m], v = v[n-1/2] [m/s]
    (the integrator's own arrays: read only) and f the flat force [N] it adds into. A term with
    state across steps also offers ``state() -> dict`` of arrays and ``load_state(dict)``, which
    go into checkpoints (:mod:`dlsm_plugin.solver.checkpoint`).
    """

    def __call__(self, t: float, u: np.ndarray, v: np.ndarray, f: np.ndarray) -> None:
        """Add this term's force at t[n] to ``f`` [N]."""


__all__ = ["ForceTerm", "Region"]
