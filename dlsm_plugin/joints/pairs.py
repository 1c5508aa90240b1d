"""Joint pair bonds: the cut bonds of :func:`dlsm_plugin.joints.cut.cut_bonds` as pair springs (Eqs 5-6).

f_i += kn_b (du.n) n + ks_b (du - (du.n) n),    du = u_j - u_i, n the joint normal
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PairBonds:
    """Joint bonds (virtual joint plane): one row per direction of each cut bond."""

    i: np.ndarray  # (m,) int64 owning particle
    j: np.ndarray  # (m,) int64 partner
    normal: np.ndarray  # (m, 3) joint normal
    kn: np.ndarray  # (m,) normal stiffness [N/m]
    ks: np.ndarray  # (m,) shear stiffness [N/m]

    @classmethod
    def empty(cls) -> "PairBonds":
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z.copy(), np.zeros((0, 3)), np.zeros(0), np.zeros(0))

    @property
    def n_bonds(self) -> int:
        """Physical joint bonds (each has one entry in each owner's row)."""
        return self.i.shape[0] // 2

    def partners(self, ghost_master: np.ndarray, n_owned: int) -> np.ndarray:
        """(m,) int64 partner of every entry with a periodic image [n_owned, n) replaced by its
        master (``ghost_master``, -1: none, kept): the same du where the halo copies u, without
        reading the images."""
        j = np.asarray(self.j, np.int64)
        gm = np.asarray(ghost_master, np.int64)
        g = j - int(n_owned)
        image = g >= 0
        m = gm[g[image]] if gm.size else np.zeros(0, np.int64)
        out = j.copy()
        out[np.flatnonzero(image)[m >= 0]] = m[m >= 0]
        return out

    def add_forces(self, u2: np.ndarray, f2: np.ndarray) -> None:
        """f2 (n, 3) += the pair-bond forces of the displacement u2 (n, 3) (nothing without bonds)."""
        if self.i.size:
            from dlsm_plugin.joints.kernels import pair_forces

            pair_forces(u2, self.i, self.j, self.normal, self.kn, self.ks, f2)


__all__ = ["PairBonds"]
