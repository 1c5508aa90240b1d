"""The Lysmer-Kuhlemeyer dashpot of an absorbing face (Eqs 7-8), for any face normal.

Each layer particle i, with face area A_i and outward unit normal n, gets the 3x3 dashpot

    C_i = A_i (rho Cp n n^T + rho Cs (I - n n^T))

(t_n = -rho Cp v_n, t_s = -rho Cs v_s). The integrator takes a diagonal dashpot only: the
diagonal of C_i goes there (treated implicitly, averaged over the half steps), and the
off-diagonal rest C_off is applied explicitly as the force -C_off v[n] with v[n] extrapolated
from the two previous half steps, (3 v[n-1/2] - v[n-3/2]) / 2 (:class:`OffDiagonalDashpot`, a
small numba kernel listed in ``ParticleRegion.force_terms``). The split is second order in dt
(the plain lagged v[n-1/2] would be first order: 1.6 % against 0.9 % at lambda = 15 d) and
stable because C_off is bounded by the diagonal part (|C_off| dt / m ~ (Cp - Cs) dt / d < 1 at
the Courant limit). A block rotated 30 deg with its lattice, every x/y face inclined, reproduces
the aligned block's probe histories to 0.5 % at lambda = 30 d (tests/geometry/test_gmsh.py). On a face
normal to x, y or z C_off vanishes and C_i is the diagonal box-face dashpot exactly (rho Cp A on
the normal dof, rho Cs A on the tangents). Rotating the dofs of surface particles into the face
frame would make it exact but needs a per-particle frame in the integrator, which all regions share.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@njit(cache=True)
def _off_diagonal_dashpot(particles, C, v, v_prev, f):
    """f_i -= C_i (3 v_i - v_prev_i) / 2 for the explicit off-diagonal dashpot blocks C (k, 3, 3).

    ``v`` is the flat v[n-1/2]; ``v_prev`` (k, 3) holds v[n-3/2] of the listed particles, so
    (3 v[n-1/2] - v[n-3/2]) / 2 is v[n] to second order.
    """
    for q in range(particles.shape[0]):
        i = particles[q]
        for a in range(3):
            s = 0.0
            for b in range(3):
                s += C[q, a, b] * (1.5 * v[3 * i + b] - 0.5 * v_prev[q, b])
            f[3 * i + a] -= s


@dataclass
class OffDiagonalDashpot:
    """Explicit force -C_off v[n] of the off-diagonal dashpot blocks (see the module docstring).

    v[n] is extrapolated from the two previous half steps, (3 v[n-1/2] - v[n-3/2]) / 2, second
    order like the scheme. Registered in ``region.force_terms``: the integrator calls it as
    ``term(t, u, v, f)`` with v = v[n-1/2] (:class:`dlsm_plugin.regions.base.ForceTerm`). Its one
    piece of state, v[n-3/2] of its particles, goes into checkpoints through :meth:`state` /
    :meth:`load_state`. Calls at the same ``t`` are idempotent.
    """

    particles: np.ndarray  # (k,) int64
    C: np.ndarray  # (k, 3, 3) off-diagonal parts, zero diagonal

    def __post_init__(self):
        self._v_prev = np.zeros((len(self.particles), 3))
        self._v_last = np.zeros((len(self.particles), 3))
        self._t_last = None

    def __call__(self, t: float, u: np.ndarray, v: np.ndarray, f: np.ndarray) -> None:
        if t != self._t_last:
            if self._t_last is not None:
                self._v_prev[:] = self._v_last
            self._v_last[:] = v.reshape(-1, 3)[self.particles]
            self._t_last = t
        _off_diagonal_dashpot(self.particles, self.C, v, self._v_prev, f)

    def state(self) -> dict:
        return {
            "v_prev": self._v_prev.copy(),
            "v_last": self._v_last.copy(),
            "t_last": np.float64(np.nan if self._t_last is None else self._t_last),
        }

    def load_state(self, state: dict) -> None:
        self._v_prev[:] = state["v_prev"]
        self._v_last[:] = state["v_last"]
        t = float(state["t_last"])
        self._t_last = None if np.isnan(t) else t


def dashpot_blocks(normals: np.ndarray, area: np.ndarray, Z: np.ndarray, Zs: np.ndarray) -> np.ndarray:
    """(k, 3, 3) C_i = A_i (Z n n^T + Zs (I - n n^T)) for unit normals (k, 3), areas A_i [m^2] and
    impedances Z = rho Cp, Zs = rho Cs [kg/(m^2 s)] per particle."""
    n = normals
    nn = n[:, :, None] * n[:, None, :]
    return area[:, None, None] * (Z[:, None, None] * nn + Zs[:, None, None] * (np.eye(3) - nn))


def add_dashpot(region, particles: np.ndarray, normals: np.ndarray, area: np.ndarray) -> None:
    """Add the dashpots C_i of a face layer: the diagonal to ``region.damping``, the off-diagonal
    rest (an inclined face) as an :class:`OffDiagonalDashpot` in ``region.force_terms``."""
    p = particles
    mat = region.material_of[p]
    Z = np.array([m.Z for m in region.materials])[mat]
    Zs = np.array([m.Zs for m in region.materials])[mat]
    C = dashpot_blocks(normals, area, Z, Zs)
    for c in range(3):
        region.damping[3 * p + c] += C[:, c, c]
    off = C.copy()
    off[:, [0, 1, 2], [0, 1, 2]] = 0.0
    big = np.abs(off).max(axis=(1, 2)) > 1e-12 * np.abs(C).max()
    if big.any():
        if not hasattr(region, "force_terms"):
            raise RuntimeError("this ParticleRegion has no force_terms hook for inclined dashpots")
        region.force_terms.append(OffDiagonalDashpot(p[big].astype(np.int64), np.ascontiguousarray(off[big])))


__all__ = ["OffDiagonalDashpot", "dashpot_blocks", "add_dashpot"]
