"""Joint pair bonds: the cut bonds of :func:`dlsm_plugin.joints.cut.cut_bonds` as pair springs (Eqs 5-6).

f_i += kn_b (du.n) n + ks_b (du - (du.n) n),    du = u_j - u_i, n the joint normal

for the linear law; the bonds of a joint law with state run on its kernel instead, in a
:class:`StatefulBonds` group (:mod:`dlsm_plugin.joints.stateful`). Every bond has two entries,
one in each end's row, which keep the same state: the joint frame (side, normal) is the bond's,
not the entry's, so the two compute the same closure and slip to the bit.
"""

from __future__ import annotations

from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field

import numpy as np

from dlsm_plugin.joints.stateful import STATE_COLUMNS, JointKernel

#: the leading state columns probes and fields read
N_SHARED = len(STATE_COLUMNS)


@dataclass
class StatefulBonds:
    """The cut bonds of the joints whose law runs on one state kernel (one row per entry)."""

    kernel: JointKernel
    entries: np.ndarray  # (m,) int64: their rows in the PairBonds arrays
    joint: np.ndarray  # (m,) int64: the scene's joint of each
    i: np.ndarray  # (m,) int64 owning particle
    j: np.ndarray  # (m,) int64 partner
    normal: np.ndarray  # (m, 3) joint normal
    side: np.ndarray  # (m,) sign((x_j - x_i).n)
    area: np.ndarray  # (m,) the bond's share of the joint area A_b [m^2]
    rock_n: np.ndarray  # (m,) l*/M of the rock layer the bond replaced [m/Pa]
    rock_s: np.ndarray  # (m,) l*/G [m/Pa]
    params: np.ndarray  # (m, p) the law's parameters
    state: np.ndarray  # (m, s) the kernel's state
    fref: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (m, 3) the force at u = 0

    def settle(self) -> None:
        """Take the force at u = 0 (``fref``; the kernel subtracts it) and the state there: each
        entry once, on a layout of its own (entry e owns particle e, partner m + e)."""
        m = self.i.shape[0]
        own = np.arange(m, dtype=np.int64)
        f = np.zeros((2 * m, 3))
        self.fref = np.zeros((m, 3))
        self.kernel.force(
            np.zeros((2 * m, 3)), own, own + m, self.normal, self.side, self.area, self.rock_n, self.rock_s,
            self.params, self.state, self.fref, f,
        )  # fmt: skip
        self.fref = np.ascontiguousarray(f[:m])

    def add_forces(self, u2: np.ndarray, f2: np.ndarray, j: np.ndarray | None = None) -> None:
        """f2 += the group's forces at u2, its state updated (``j``: partners to read instead)."""
        self.kernel.force(
            u2, self.i, self.j if j is None else j, self.normal, self.side, self.area, self.rock_n, self.rock_s,
            self.params, self.state, self.fref, f2,
        )  # fmt: skip

    def arrays(self, j: np.ndarray | None = None) -> tuple:
        """The kernel's arrays after u (the fused path's tuple)."""
        return (
            self.i, self.j if j is None else j, self.normal, self.side, self.area, self.rock_n, self.rock_s,
            self.params, self.state, self.fref,
        )  # fmt: skip


@dataclass
class PairBonds:
    """Joint bonds (virtual joint plane): one row per direction of each cut bond.

    ``kn``, ``ks`` of a bond in a state group are its stiffest (the law's ``stiffest()`` through the
    series form): the critical step is found with them (:meth:`linearised`)."""

    i: np.ndarray  # (m,) int64 owning particle
    j: np.ndarray  # (m,) int64 partner
    normal: np.ndarray  # (m, 3) joint normal
    kn: np.ndarray  # (m,) normal stiffness [N/m]
    ks: np.ndarray  # (m,) shear stiffness [N/m]
    groups: tuple[StatefulBonds, ...] = ()
    _linear: tuple | None = field(default=None, repr=False)  # the linear entries' arrays (with groups)
    _frozen: bool = field(default=False, repr=False)

    def __post_init__(self):
        if self.groups:
            rest = np.ones(self.i.shape[0], bool)
            for g in self.groups:
                rest[g.entries] = False
            self._linear = tuple(
                np.ascontiguousarray(a[rest]) for a in (self.i, self.j, self.normal, self.kn, self.ks)
            ) + (np.flatnonzero(rest),)

    @classmethod
    def empty(cls) -> "PairBonds":
        z = np.zeros(0, dtype=np.int64)
        return cls(z, z.copy(), np.zeros((0, 3)), np.zeros(0), np.zeros(0))

    @property
    def n_bonds(self) -> int:
        """Physical joint bonds (each has one entry in each owner's row)."""
        return self.i.shape[0] // 2

    def partners(self, ghost_master: np.ndarray, n_owned: int, j: np.ndarray | None = None) -> np.ndarray:
        """(m,) int64 partner of every entry (of ``j``, default the bonds' own) with a periodic image
        [n_owned, n) replaced by its master (``ghost_master``, -1: none, kept): the same du where the
        halo copies u, without reading the images."""
        j = np.asarray(self.j if j is None else j, np.int64)
        gm = np.asarray(ghost_master, np.int64)
        g = j - int(n_owned)
        image = g >= 0
        m = gm[g[image]] if gm.size else np.zeros(0, np.int64)
        out = j.copy()
        out[np.flatnonzero(image)[m >= 0]] = m[m >= 0]
        return out

    def linear_part(self) -> tuple:
        """(i, j, normal, kn, ks) of the entries on the linear kernel (all of them without groups)."""
        if self._linear is None:
            return self.i, self.j, self.normal, self.kn, self.ks
        return self._linear[:5]

    def add_forces(self, u2: np.ndarray, f2: np.ndarray) -> None:
        """f2 (n, 3) += the pair-bond forces of the displacement u2 (n, 3) (nothing without bonds);
        the state groups' states advance to u2."""
        if not self.i.size:
            return
        from dlsm_plugin.joints.kernels import pair_forces

        if self._frozen or not self.groups:
            pair_forces(u2, self.i, self.j, self.normal, self.kn, self.ks, f2)
            return
        li, lj, ln, lkn, lks = self.linear_part()
        if li.size:
            pair_forces(u2, li, lj, ln, lkn, lks, f2)
        for g in self.groups:
            g.add_forces(u2, f2)

    @contextmanager
    def linearised(self):
        """Within it every bond is the linear spring of its ``kn``, ``ks`` (the stiffest a state
        group's law reaches) and no state changes: for the critical step and eigenvalue checks."""
        frozen, self._frozen = self._frozen, True
        try:
            yield self
        finally:
            self._frozen = frozen

    # state: checkpoints, probes, fields, energy ---------------------------------------------
    def state(self) -> dict:
        """The groups' states (checkpoint arrays)."""
        return {f"joint_state{k}": g.state for k, g in enumerate(self.groups)}

    def load_state(self, arrays: dict) -> None:
        for k, g in enumerate(self.groups):
            a = arrays.get(f"joint_state{k}")
            if a is None or a.shape != g.state.shape:
                raise ValueError(f"joint state {k}: expected {g.state.shape}, got {None if a is None else a.shape}")
            g.state[...] = a

    def tracked_joints(self) -> set[int]:
        """The scene joints (indices) whose bonds keep state here."""
        return {int(k) for g in self.groups for k in np.unique(g.joint)}

    def probe_rows(self, joint: int, n_owned: int) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """[(group, rows, area weights)] of a joint's entries in owned rows (unnormalised)."""
        out = []
        for k, g in enumerate(self.groups):
            rows = np.flatnonzero((g.joint == joint) & (g.i < n_owned))
            if rows.size:
                out.append((k, rows, g.area[rows]))
        return out

    def particle_means(self, n: int) -> np.ndarray:
        """(n, N_SHARED) the area-weighted mean shared state over each particle's stateful entries
        (0 where it has none)."""
        num = np.zeros((n, N_SHARED))
        den = np.zeros(n)
        for g in self.groups:
            own = g.i < n
            np.add.at(num, g.i[own], g.area[own, None] * g.state[own, :N_SHARED])
            np.add.at(den, g.i[own], g.area[own])
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(den[:, None] > 0, num / den[:, None], 0.0)

    def energy(self, n_owned: int) -> tuple[float, float]:
        """(stored, dissipated) J in the state groups' bonds of the owned rows (a bond's two entries
        share it); a group whose kernel has no ``stored`` counts dissipation only."""
        stored = dissipated = 0.0
        for g in self.groups:
            own = g.i < n_owned
            a = 0.5 * g.area[own]
            dissipated += float(np.sum(a * g.state[own, N_SHARED - 1]))
            fn = getattr(g.kernel, "stored", None)
            if fn is not None:
                stored += float(np.sum(a * fn(g.params[own], g.state[own], g.rock_n[own], g.rock_s[own])))
        return stored, dissipated


@contextmanager
def linear_joints(region):
    """Within it the joint bonds of ``region`` (a particle region, or the particle part of a coupled
    one) are linear at their stiffest and keep their state (:meth:`PairBonds.linearised`): what
    the critical step and eigenvalue checks of K see."""
    parts = (getattr(region, "pairs", None), getattr(getattr(region, "particles", None), "pairs", None))
    with ExitStack() as stack:
        for p in parts:
            if isinstance(p, PairBonds):
                stack.enter_context(p.linearised())
        yield


__all__ = ["N_SHARED", "PairBonds", "StatefulBonds", "linear_joints"]
