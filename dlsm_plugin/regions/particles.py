"""The DLSM particle region: lattice + material -> the bond law's constants, masses and plan.

Implements the :class:`~dlsm_plugin.regions.base.Region` interface (lumped mass, dashpots, fixed dofs,
internal force, source force, stable step) so the one integrator advances it. The rock bonds'
physics is the bond law's (``[lattice] bond_law``, a :class:`~dlsm_plugin.bonds.law.BondLaw` from the
registry; default the DLSM): the region calls only its interface. Joint bonds are
:class:`~dlsm_plugin.joints.pairs.PairBonds`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, cast

import numpy as np

from dlsm_plugin import registry
from dlsm_plugin.heap import trim
from dlsm_plugin.bonds.law import BondLaw, BondPlan
from dlsm_plugin.joints.pairs import PairBonds
from dlsm_plugin.lattice.cubic import Lattice
from dlsm_plugin.material import Material
from dlsm_plugin.ranks import SERIAL, Ranks
from dlsm_plugin.regions.critical_step import CriticalStep

log = logging.getLogger(__name__)

#: the bond law of a region (and of a scene without ``[lattice] bond_law``)
DEFAULT_BOND_LAW = "dlsm"


@dataclass
class SourceTerm:
    """Force F_i(t) = amplitude_i * direction * pulse(t) on a set of particles."""

    particles: np.ndarray  # (k,) int64
    weights: np.ndarray  # (k,) N per unit of pulse value (e.g. 2 Z A_i for a velocity pulse)
    direction: np.ndarray  # (3,) unit vector of the applied force
    pulse: Callable  # v_in(t)


class ParticleRegion:
    """DLSM region. Build with :func:`particle_region`; arrays are plain numpy."""

    def __init__(
        self,
        lattice: Lattice,
        material_of: np.ndarray,
        materials: list[Material],
        pairs: PairBonds | None = None,
        rock_mask: np.ndarray | None = None,
        shear: str | None = None,
        defer_formulation: bool = False,
        bond_law=DEFAULT_BOND_LAW,
    ):
        self.lattice = lattice
        # the bond law: a registered name (``[lattice] bond_law``) or a BondLaw object
        law = registry.get(registry.BOND_LAWS, bond_law, "lattice.bond_law") if isinstance(bond_law, str) else bond_law
        self.law = cast(BondLaw, law)
        self.shear = self.law.default_formulation if shear is None else shear
        self.law.check_materials(materials)
        self.materials = materials
        self.material_of = material_of.astype(np.int32)
        n = lattice.n_particles
        self.n_particles = n
        self.n_owned = lattice.n_owned
        # particles with bonds of their own: [0, n_local) (n_owned until an MPI rank's margin is
        # attached, attach_halo); [n_local, n) are periodic images, copying ghost_master's state
        self.n_local = lattice.n_owned
        self.ghost_master = lattice.ghost_master
        self.ranks = SERIAL  # where the model lives (its sums run over every rank)
        # particles the builder trimmed for want of a strain fit (lattice.trim), over every rank
        self.trimmed_particles = 0
        self.halo = None  # MPI: fills the margin's displacements from the ranks owning them
        self.window_bounds: np.ndarray | None = None  # MPI: the critical step's bounds of the own particles
        self.n_dof = 3 * n
        self.X = np.ascontiguousarray(lattice.positions)
        rho = np.array([m.rho for m in materials])[self.material_of]
        self.mass3 = rho * lattice.volume  # (n,) kg
        self.mass = np.repeat(self.mass3, 3)  # (3n,)
        self.damping = np.zeros(self.n_dof)
        self.fixed = np.zeros(self.n_dof, dtype=bool)
        self.fixed[3 * self.n_owned :] = True  # ghosts copy their master's state (see _halo)
        self.sources: list[SourceTerm] = []
        # extra forces, each called by the integrator as term(t, u, v, f) (adds into the flat f), e.g.
        # the explicit off-diagonal dashpot of an inclined viscous surface (boundaries.dashpot)
        self.force_terms: list = []
        # rock bonds: all lattice bonds except those cut by joints (rock_mask False)
        if n >= 2**31:
            raise ValueError(f"{n} particles: at most 2**31 - 1 (bond neighbours are int32)")
        self._rock_mask = rock_mask  # None: every lattice bond is rock (the mask is made on demand)
        # the rows and constants of the rock bonds (nbr, indptr, kn, ks): released after set-up where
        # the plan keeps its own (release_rows), then re-made on first use from the lattice
        self._rows: dict[str, np.ndarray] = {}
        self._rows_remade = True  # the rows are the lattice's rock bonds (not dropped or set by hand)
        self._rows_released = False
        self._constants_fixed: np.ndarray | None = None  # the held dofs the constants saw (packed bits)
        self._kn_max = 0.0
        self._set_rows()
        # alpha = sum(l^2)/V (Eq 3) of the intact lattice: joint-cut bonds still count.
        self.alpha = lattice.alpha()
        # defer_formulation: the builder calls update_formulation() once the boundaries are on, and
        # the bond constants (the hybrid's per-star certificate with them) are made once, there
        self.paper_particle = None
        if not defer_formulation:
            self._set_constants(self._constants())
        self.pairs = PairBonds.empty() if pairs is None else pairs
        self._check_fits()
        self._share_lattice_rows()
        trim()  # the lattice's, the joints' and the fits' work
        self._plan: BondPlan | None = None  # built on first use (self.plan)
        # how the last stable_dt() found the step (regions.critical_step.CriticalStep)
        self.critical_step: CriticalStep | None = None
        self.force_path = "auto"  # [solver] path: the bond law's force path ("auto", "csr", "stencil")
        # [initial_stress] (6,) Pa: added to the stress outputs (the run steps the motion from it)
        self.initial_stress: np.ndarray | None = None

    @property
    def _keep(self) -> np.ndarray:
        """(nnz,) rock mask of the lattice's CSR entries (False: cut by a joint)."""
        if self._rock_mask is None:
            return np.ones(self.lattice.neighbours.shape[0], bool)
        return self._rock_mask

    def _set_rows(self) -> None:
        """indptr, nbr (int32) of the rock bonds from the lattice's CSR and the rock mask."""
        from dlsm_plugin.lattice.kernels import kept_int32, row_counts

        lattice, keep = self.lattice, self._keep
        indptr = np.zeros(self.n_particles + 1, dtype=np.int64)
        np.cumsum(row_counts(lattice.indptr, keep), out=indptr[1:])
        self._rows["indptr"] = indptr
        if self._rock_mask is None and lattice.neighbours.dtype == np.int32:  # the lattice holds them
            self._rows["nbr"] = lattice.neighbours
            return
        self._rows["nbr"] = kept_int32(
            np.asarray(lattice.indptr, np.int64),
            indptr,
            np.asarray(lattice.neighbours, np.int64),
            np.asarray(keep, np.bool_),
        )

    def _share_lattice_rows(self) -> None:
        """Where every lattice bond is rock the lattice's int64 neighbours equal the int32 ``nbr``:
        the lattice keeps ``nbr`` itself (one copy of 4 B per CSR entry instead of 12; the
        formulation's kernels get an int64 copy while they run, :meth:`_constants`)."""
        lat = self.lattice
        if self._rock_mask is None and lat.neighbours.dtype == np.int64 and lat.neighbours.shape == self.nbr.shape:
            lat.neighbours = self.nbr

    def _row_array(self, name: str) -> np.ndarray:
        if name not in self._rows:
            self._remake_rows()
        return self._rows[name]

    def _put_row_array(self, name: str, value: np.ndarray) -> None:
        if self._rows_released:
            self._remake_rows()
        self._rows[name] = value
        self._rows_remade = False  # set by hand: release_rows keeps them from now on

    nbr = property(lambda self: self._row_array("nbr"), lambda self, v: self._put_row_array("nbr", v))
    indptr = property(lambda self: self._row_array("indptr"), lambda self, v: self._put_row_array("indptr", v))
    kn = property(lambda self: self._row_array("kn"), lambda self, v: self._put_row_array("kn", v))
    ks = property(lambda self: self._row_array("ks"), lambda self, v: self._put_row_array("ks", v))

    def release_rows(self) -> bool:
        """Drop the rock bonds' neighbours and constants (``nbr``, ``kn``, ``ks``: 12 B per CSR
        entry; 8 where the lattice keeps ``nbr`` as its own neighbours) once the plan is built, where the plan keeps its own data (the stencil's grid plan:
        class constants) and the rows are the lattice's (not dropped, set by hand or an MPI rank's);
        they are re-made, to the bit, on first use (the same kernels on the same lattice, rock mask
        and held dofs). Returns whether they were dropped."""
        from dlsm_plugin.bonds.dlsm.paths import plan_path

        if self._rows_released:
            return True
        if self._plan is None or plan_path(self._plan) != "stencil" or not self._rows_remade or self.halo is not None:
            return False
        if self.paper_particle is None:
            return False
        self._kn_max = self.max_kn()
        for name in ("nbr", "kn", "ks"):  # indptr stays (8 B per particle: the bond counts)
            del self._rows[name]
        self._rows_released = True
        trim()
        return True

    def max_kn(self) -> float:
        """The largest rock-bond kn of this part (0 without bonds; kept when the rows are released)."""
        if self._rows_released:
            return self._kn_max
        kn = self.kn
        return float(np.max(kn)) if kn.size else 0.0

    def _remake_rows(self) -> None:
        self._rows_released = False
        self._set_rows()  # (indptr again, the same)
        fixed = None if self._constants_fixed is None else np.unpackbits(self._constants_fixed)[: self.n_dof]
        bc = self._constants(None if fixed is None else fixed.astype(bool))
        self._rows["kn"], self._rows["ks"] = bc.kn, bc.ks

    def _constants(self, fixed: np.ndarray | None = None, needed: np.ndarray | None = None):
        lat = self.lattice
        nb = lat.neighbours
        lat.neighbours = np.asarray(nb, np.int64)  # the int64 CSR the formulation's kernels read (a copy if shared)
        extra = {} if needed is None else {"needed": needed}
        try:
            return self.law.constants(
                lat, self._keep, self.material_of, self.materials, self.alpha, self.shear, fixed=fixed, **extra
            )
        finally:
            lat.neighbours = nb

    def _set_constants(self, bc, fixed: np.ndarray | None = None) -> None:
        self._rows["kn"] = bc.kn
        self._rows["ks"] = bc.ks
        self._constants_fixed = None if fixed is None else np.packbits(fixed)
        # volumetric energy 1/2 lambda_v V_i (tr eps_i)^2 per particle: lambda_v V_i [N m] (float64)
        self.vol_stiffness = bc.vol
        self.paper_particle = bc.paper
        # one-sided shear shares (hybrid: paper particles beside volumetric ones), S_i += C_i eps_i
        self.one_sided = (bc.one_i, bc.one_kappa, bc.one_dx)

    def update_formulation(self, needed: np.ndarray | None = None) -> bool:
        """Make (or re-decide) the bond constants with the held dofs now in ``fixed``: call after the
        boundaries are applied (a roller face holds dofs, which can certify the hybrid's stars beside
        it; a region built with ``defer_formulation`` has no constants before). Drops the plan if
        anything changed; returns whether it did. ``needed`` (n,) bool: only those particles'
        constants need be right (the law's ``constants``; a sub-region whose other rows are dropped)."""
        if self.paper_particle is not None and not self.law.depends_on_fixed(self.shear):
            return False
        if self._rows_released:
            self._remake_rows()
        bc = self._constants(fixed=self.fixed, needed=needed)
        if self.paper_particle is not None and np.array_equal(bc.paper, self.paper_particle):
            return False
        self._set_constants(bc, self.fixed)
        self._plan = None
        trim()  # the certificates' work
        return True

    def _check_fits(self) -> None:
        """Every owned particle's rock bonds span 3D (its least-squares strain fit exists: |det A_i|
        above 1e-9 d^6, a fit of the lattice's bonds has det ~ d^6, :func:`~dlsm_plugin.lattice.trim.has_fit`);
        an MPI rank checks its own particles (its margin's are its neighbours' own). The scene builder
        trims the particles without one first (:mod:`dlsm_plugin.lattice.trim`): this is its guard."""
        from dlsm_plugin.lattice.kernels import fit_determinants
        from dlsm_plugin.lattice.trim import has_fit

        det = fit_determinants(self.X, self.indptr, self.nbr, int(self.lattice.n_core))
        bad = np.flatnonzero(~has_fit(det, self.lattice.diameter))
        if bad.size:
            b = int(bad[0])
            raise ValueError(f"particle {b} at {self.X[b]} has too few bonds for a strain fit")

    @property
    def plan(self):
        """The bond law's plan of the rock bonds (built on first use; the DLSM's CSR plan: NumPy,
        ~5 s per 1e6 particles)."""
        if self.paper_particle is None:
            raise RuntimeError("ParticleRegion(defer_formulation=True): call update_formulation() first")
        if self._plan is None:
            self.rebuild_plan()
        return self._plan

    def rebuild_plan(self) -> None:
        """Compile the rock bonds into the bond law's kernels now (call again after changing
        ``kn``, ``ks``, ``vol_stiffness``, ``one_sided``, ``nbr`` or ``indptr``)."""
        self._plan = self.law.plan(self)
        trim()  # the planning's work

    def use_path(self, path: str) -> None:
        """Run the rock bonds on force path ``path`` (``[solver] path``); drops a plan of another."""
        if path != self.force_path:
            self.force_path = path
            self._plan = None

    @property
    def eps(self) -> np.ndarray:
        """(n, 6) strain (xx,yy,zz,yz,xz,xy) of the last force evaluation (local fit, caller order)."""
        return self.plan.strain()

    def attach_halo(self, halo, ranks: Ranks) -> None:
        """Make this region one MPI rank's part (:func:`dlsm_plugin.parallel.halo.distribute`): it owns
        [0, lattice.n_core); its margin [n_core, n_local) is held, filled by ``halo`` every step."""
        self.n_owned = int(self.lattice.n_core)
        self.fixed[3 * self.n_owned : 3 * self.n_local] = True
        self.halo, self.ranks = halo, ranks
        self._plan = None

    def drop_rows(self, idle: np.ndarray) -> None:
        """Empty the rock-bond rows of the particles where ``idle`` (n,) is true: an MPI rank's far
        margin, whose strains and forces no owned particle reads (``parallel.partition``)."""
        counts = np.diff(self.indptr)
        keep = np.repeat(~idle, counts)
        self.nbr, self.kn, self.ks = self.nbr[keep], self.kn[keep], self.ks[keep]  # (no longer the lattice's)
        self.indptr = np.zeros_like(self.indptr)
        np.cumsum(np.where(idle, 0, counts), out=self.indptr[1:])
        self._plan = None

    def _halo(self, a: np.ndarray) -> None:
        """Ghost rows: the MPI margin from its owners (``halo``), then periodic images from their masters."""
        if self.halo is not None:
            self.halo.fill(a)
        if self.ghost_master.size:
            np.take(a, self.ghost_master, axis=0, out=a[self.n_local :])

    # Region interface ---------------------------------------------------------------------
    def internal_force(self, u: np.ndarray, f: np.ndarray) -> None:
        u2 = u.reshape(-1, 3)
        f2 = f.reshape(-1, 3)
        self._halo(u2)  # ghost images (read by joint pair bonds and outputs)
        self.plan.force(u2, f2)
        self.pairs.add_forces(u2, f2)
        if self.halo is not None:  # an MPI rank's margin: held, and its own forces unused (not even a NaN
            f2[self.n_owned :] = 0.0  # of an edge row without a strain fit may reach v = 0 * f)

    def external_force(self, t: float, f: np.ndarray) -> None:
        f2 = f.reshape(-1, 3)
        for s in self.sources:
            value = float(s.pulse(t))
            if value != 0.0:
                f2[s.particles] += (s.weights * value)[:, None] * s.direction[None, :]

    def stable_dt(
        self,
        iterations: int = 200,
        rtol: float = 1e-4,
        seed: int = 0,
        slack_limit: float | None = None,
        any_ranks: bool = False,
    ) -> float:
        """2/omega_max [s] (includes joint bonds): from the rigorous bound where it is within
        ``slack_limit`` (default :data:`~dlsm_plugin.regions.critical_step.SLACK_LIMIT`) of the
        alternating modes' Rayleigh quotient, else Lanczos, power iteration's Krylov form
        (``iterations``, ``rtol``), x 1.02, never above the bound. How it was found: ``self.critical_step``
        (:class:`~dlsm_plugin.regions.critical_step.CriticalStep`). ``any_ranks``: the step any
        number of MPI ranks finds (no reweighting sweeps, a start keyed by lattice index; see
        :func:`~dlsm_plugin.regions.critical_step.critical_step`)."""
        from dlsm_plugin.regions import critical_step as cs

        limit = cs.SLACK_LIMIT if slack_limit is None else slack_limit
        step = cs.critical_step(self, limit, iterations=iterations, rtol=rtol, seed=seed, any_ranks=any_ranks)
        self.critical_step = step
        trim()  # the bound's per-particle work
        return step.dt

    # Convenience ----------------------------------------------------------------------------
    def stress(self, particles: np.ndarray | None = None) -> np.ndarray:
        """Cauchy stress (k, 6) (xx,yy,zz,yz,xz,xy) [Pa] from the last computed strain."""
        idx = np.arange(self.n_particles) if particles is None else np.asarray(particles)
        return self.strain_stress(self.plan.strain(idx), idx)

    def strain_stress(self, eps: np.ndarray, particles: np.ndarray) -> np.ndarray:
        """Cauchy stress (..., k, 6) = lambda tr(eps) I + 2 mu eps of strains (..., k, 6) of ``particles``
        (plus ``initial_stress``, where the scene has one)."""
        lam = np.array([m.lame_lambda for m in self.materials])[self.material_of[particles]]
        mu = np.array([m.G for m in self.materials])[self.material_of[particles]]
        tr = eps[..., 0] + eps[..., 1] + eps[..., 2]
        s = 2.0 * mu[:, None] * eps
        s[..., :3] += (lam * tr)[..., None]
        if self.initial_stress is not None:
            s += self.initial_stress
        return s

    def potential_energy(self, u: np.ndarray) -> float:
        f = np.empty_like(u)
        self.internal_force(u, f)
        m = u.size if self.halo is None else 3 * self.n_owned  # the owned dofs (the margin's forces are not used)
        return -0.5 * float(self.ranks.sum(float(np.dot(u[:m], f[:m]))))

    def kinetic_energy(self, v: np.ndarray) -> float:
        m = v.size if self.halo is None else 3 * self.n_owned
        return 0.5 * float(self.ranks.sum(float(np.dot(self.mass[:m] * v[:m], v[:m]))))


def max_eigenvalue(region, iterations: int = 200, rtol: float = 1e-4, seed: int = 0) -> float:
    """Largest eigenvalue of M^-1 K on the free dofs by Lanczos (power iteration's Krylov form,
    :func:`dlsm_plugin.regions.critical_step.power_iteration`), raised by 2 % to cover its
    approach from below; any Region (the coupled one too). Deterministic start: the lattice's
    best alternating mode weighted by the bound where the region has them, plus a hash of each
    particle's global id (or of the dof index)."""
    from dlsm_plugin.regions import critical_step as cs

    lam, _ = cs.power_iteration(region, iterations=iterations, rtol=rtol, seed=seed)
    return cs.POWER_MARGIN * lam


__all__ = ["DEFAULT_BOND_LAW", "ParticleRegion", "SourceTerm", "max_eigenvalue"]
