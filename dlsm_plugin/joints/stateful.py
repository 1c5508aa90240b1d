"""Joint laws with state: the kernel interface, and the Python side of the built-in kernel.

A joint law with state (:mod:`dlsm_plugin.joints.laws`) names a :class:`JointKernel`: a compiled
function that, given the displacements, updates the state of its cut bonds (one row each) and adds
their forces, plus the NumPy functions that set the state up. The cut bonds of every joint on one
kernel form one group (:class:`dlsm_plugin.joints.pairs.StatefulBonds`); the region calls the
kernel once per step over the group (no Python loop over bonds), the fused path calls the built-in
one from its compiled span, and checkpoints save the state with the rest.

Every kernel's state starts with :data:`STATE_COLUMNS` (what probes and fields read):
closure delta (m, positive closing, total: with the initial stress), slip (3, m: the plastic
slip of the joint's + side against its - side), normal stress sigma_n (Pa, compression
positive), shear traction tau (3, Pa: on the - side's face, from the + side) and the energy
dissipated (J/m^2). Its other columns are its own.

A kernel's ``force`` has the signature of :func:`dlsm_plugin.joints.kernels.joint_plane_forces`
(plain arrays, updated in place)::

    force(u, i, j, normal, side, area, rock_n, rock_s, params, state, fref, f)

u, f (n, 3); per bond entry: owner i, partner j, the joint normal (3), side = sign((x_j - x_i).n),
its share of the joint area A_b (m^2), the compliances of the rock layer the bond replaced,
rock_n = l*/M and rock_s = l*/G (m/Pa, the series form of docs/theory.md), the law's parameters
(one row per entry), the state, and fref (3): the force it gives at u = 0 (taken once when the
group is made), which it subtracts so that the initial state is at rest.
"""

from __future__ import annotations

import math
from typing import Callable, Protocol, runtime_checkable

import numpy as np

#: the state columns every joint kernel keeps first (module docstring)
STATE_COLUMNS = (
    "closure",
    "slip_x",
    "slip_y",
    "slip_z",
    "normal_stress",
    "shear_x",
    "shear_y",
    "shear_z",
    "dissipated",
)


@runtime_checkable
class JointKernel(Protocol):
    """A joint law's state kernel (module docstring)."""

    name: str
    columns: tuple[str, ...]  # its state columns, :data:`STATE_COLUMNS` first

    @property
    def force(self) -> Callable:
        """The compiled force and state update (module docstring)."""

    def initial_state(
        self, params: np.ndarray, sigma_n: np.ndarray, tau: np.ndarray, rock_n: np.ndarray, rock_s: np.ndarray
    ) -> np.ndarray:
        """(m, len(columns)) state of bonds whose joint starts under the normal stress sigma_n (m,)
        and the shear traction tau (m, 3) (``[initial_stress]``; zeros without it)."""


class JointPlaneKernel:
    """The built-in laws' kernel (:func:`dlsm_plugin.joints.kernels.joint_plane_forces`): a
    Barton-Bandis (or linear) normal law with an optional tensile strength, in series with the rock
    layer, and a Coulomb (or linear) shear law with dilation (docs/theory.md, JP-1 ... JP-4)."""

    name = "joint-plane"
    columns = STATE_COLUMNS + (
        "broken",
        "slip_path",
        "bond_closure0",
        "bond_shear0_x",
        "bond_shear0_y",
        "bond_shear0_z",
    )

    @property
    def force(self) -> Callable:
        from dlsm_plugin.joints.kernels import joint_plane_forces

        return joint_plane_forces

    @staticmethod
    def parameters(
        kn: float,
        max_closure: float,
        tensile_strength: float,
        ks: float,
        tan_phi: float = 0.0,
        cohesion: float = math.inf,
        tan_psi: float = 0.0,
    ) -> tuple[float, ...]:
        """The parameter row (inf: no limit; a law without tension has tensile_strength 0)."""
        return (float(kn), float(max_closure), float(tensile_strength), float(ks), tan_phi, cohesion, tan_psi)

    def initial_state(self, params, sigma_n, tau, rock_n, rock_s) -> np.ndarray:
        """The static bond closure and shear of the initial stress (JP-5): the closure the law
        gives at sigma_n plus the rock layer's sigma_n rock_n, and tau (1/ks + rock_s)."""
        params = np.asarray(params, float)
        sigma_n = np.asarray(sigma_n, float)
        kn, dm, ks = params[:, 0], params[:, 1], params[:, 3]
        state = np.zeros((sigma_n.shape[0], len(self.columns)))
        with np.errstate(divide="ignore", invalid="ignore"):
            hyper = sigma_n * dm / (kn * dm + sigma_n)
        delta = np.where(np.isinf(dm) | (sigma_n < 0.0), sigma_n / kn, hyper)
        state[:, 11] = delta + sigma_n * rock_n
        state[:, 12:15] = np.asarray(tau, float) * (1.0 / ks + rock_s)[:, None]
        return state

    def stored(self, params, state, rock_n, rock_s) -> np.ndarray:
        """(m,) elastic energy (J/m^2) of each bond's joint and rock layer, from the unloaded joint:
        W(delta_e) + sigma^2 rock_n / 2 in compression (W = kn dm^2 (-ln(1 - delta_e/dm) - delta_e/dm),
        the law's closure delta_e = delta + dilation), sigma^2 (1/kn + rock_n) / 2 in tension, and
        |tau|^2 (1/ks + rock_s) / 2."""
        kn, dm, ks, tpsi = params[:, 0], params[:, 1], params[:, 3], params[:, 6]
        sigma = state[:, 4]
        de = state[:, 0] + tpsi * state[:, 10]
        with np.errstate(divide="ignore", invalid="ignore"):
            e = np.where(np.isinf(dm), 0.0, de / dm)
            w_bb = kn * dm**2 * (-np.log1p(-e) - e)
        w_comp = np.where(np.isinf(dm) | (e < 1e-4), 0.5 * kn * de**2 * (1.0 + e * (2.0 / 3.0 + 0.5 * e)), w_bb)
        normal = np.where(sigma > 0.0, w_comp + 0.5 * sigma**2 * rock_n, 0.5 * sigma**2 * (1.0 / kn + rock_n))
        tau2 = np.sum(state[:, 5:8] ** 2, axis=1)
        return normal + 0.5 * tau2 * (1.0 / ks + rock_s)


#: the kernel of the built-in laws
JOINT_PLANE = JointPlaneKernel()

__all__ = ["JOINT_PLANE", "STATE_COLUMNS", "JointKernel", "JointPlaneKernel"]
