"""Per-particle shares of the joint area: the cut bonds balance the plane-wave state exactly.

:func:`dlsm_plugin.joints.cut.cut_bonds` gives cut bond b the share A_b = A w_b / sum(w_b) of its
joint's area (docs/theory.md "Joints", step 3): right on average, but on a rotated lattice the
particles beside the joint then carry forces that differ from those of the rock bonds they lost,
which adds 0.3-0.5 d/M of compliance. :func:`balance_shares` corrects the shares (JS-1 ... JS-5,
docs/theory.md "Per-particle shares"):

- JS-1, the state: u* = (sigma/M)(x.n) v + (sigma/kn) H(s) v for v = n (uniaxial strain, normal
  traction sigma) and u* = (tau/G)(x.n) t + (tau/ks) H(s) t for the two tangents t (simple shear),
  s the signed distance to the joint plane. The strain fits exclude cut bonds, so each sees a
  linear field and the rock bonds carry their intact forces; a cut bond carries exactly
  +-A_b sigma v (its series compliance is l*/M + 1/kn).
- JS-2, the residual: e_i = (f_rock(u*) - f_intact(u_lin)) . v / sigma + sum_b s_ib A_b at the
  particles near the joint, from the model's own force operator on a small sub-lattice around
  the cut bonds, with and without them (so faces, where even the intact model is not in
  equilibrium under a uniform strain, cancel out; the sub-lattice with the cut bonds takes the
  region's own constants, the intact one certifies only the stars its kept rows read). A
  particle without cut bonds (whose force changed through its neighbours' strain fits) hands its
  residual to its cut neighbours on its side, in equal parts: the net force on each side is kept.
- JS-3, the shares: sum_b s_ib A_b = sum_b s_ib A0_b - e_i at every particle with cut bonds
  (s_ib = +1 on the - side, -1 on the + side), the bipartite system particles - cut bonds, solved
  for A_b = A0_b exp((B^T lam)_b) (positive, the least change from A0 to first order) by Newton
  steps with a line search on a convex function whose stationary point this is.
- JS-3b, where no positive shares balance every particle: the shares A_b >= FLOOR A0_b closest
  to a balance (bounded least squares, pulled weakly towards A0); the particles left unbalanced
  are counted (``ShareBalance.unbalanced``).
- JS-4, what is kept: bonds cut by two joints, bonds at a particle whose state is not u*
  (within reach of another joint's bonds or of a rock bond across the plane outside a finite
  joint, a held dof along v, several materials) keep A0 and count as fixed terms.
- JS-5, the impedance: the balanced shares carry in all r_k A, what the intact lattice's bonds
  carry across the plane; a normally incident wave sees kn / (omega Z), and the lattice around the
  joint has the impedance Z A sqrt(r_m r_k) (r_m: its mass per unit length along n over rho A).
  Beside ragged faces both fall below 1, so the shares are scaled by sqrt(r_m / r_k)
  (:func:`_impedance_factor`; a plain box domain and a joint plane across it).

Normal shares scale kn_b; shear shares would scale ks_b (the mean of the two tangents' targets),
but they are not balanced by default (:data:`SHEAR`); a joint law with state has one area for
both: it takes the normal share. Under MPI every rank computes the rows of the particles it owns
and sends them to the root, which decides which take part, solves once and sends the shares back:
the same shares on any number of ranks (to round-off).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from itertools import product

import numpy as np

from dlsm_plugin.ranks import SERIAL, Ranks

log = logging.getLogger(__name__)

#: hops from a cut particle whose residual is handed to it (JS-2); hops of the strains a force
#: reads (two), of the displacements and constants it reads (three: partition.HALO_LAYERS), and
#: the further hops those constants depend on (four: partition.BUILD_MARGIN = 3 + 4)
LUMP_HOPS, STRAIN_HOPS, FORCE_HOPS, CONSTANT_HOPS = 1, 2, 3, 4
#: balance the shear shares too (JS-1's simple shear): off. It moves the static shear compliance of
#: rotated periodic columns by 0.1-0.2 d/G, but at oblique incidence on the aligned lattice (a 30 deg
#: joint, lr = 1/100) it takes the converted SV's peak from -0.97 % to -1.50 % of the reference
#: (benchmarks/oblique_study.py), past the suite's 1 % bar; normal incidence does not load ks_b
SHEAR = False
#: Newton steps of JS-3 (6-10 where positive shares exist) and their tolerance on the per-particle
#: force, relative to the mean share
MAX_STEPS, TOLERANCE = 60, 1e-11
#: |log(A / A0)| at most: shares stay within a factor e^5 = 150 of their provisional value
LOG_LIMIT = 5.0
#: where no positive shares balance every particle (JS-3b): the least A / A0, and the weight of
#: the pull towards A0 in the bounded least squares
FLOOR, PULL = 0.05, 1e-3
#: residuals below this fraction of the mean share are the float32 storage of the rock bonds' constants
ROUNDOFF = 1e-6
#: JS-5: the half-width, in d, of the Hann window over which the lattice's mass per unit length
#: along a joint's normal is measured (its sum over a lattice converges fast: exact on aligned
#: planes d apart), and the quadrature points of the box's sections under it
WINDOW_D, WINDOW_POINTS = 8.0, 400
#: the least half-width (in d) that measures it: a joint nearer than that to the box's extent along
#: its normal keeps its balanced shares as they are
MIN_WINDOW_D = 3.0
_BASE = 1 << 20  # grid indices within +-2^20 pack into one int64 key


@dataclass
class ShareBalance:
    """What :func:`balance_shares` did (``region.share_balance``)."""

    joints: int = 0  # joints corrected
    bonds: int = 0  # bonds whose shares were solved for (every rank)
    fixed: int = 0  # cut bonds kept at A0 (JS-4)
    residual_before: float = 0.0  # max |e_i| / mean share at the particles with equations
    residual_after: float = 0.0
    scale_range: tuple[float, float] = (1.0, 1.0)  # min, max of A / A0 (normal)
    unbalanced: int = 0  # particles left unbalanced by the closest shares (JS-3b)
    impedance_factor: float = 1.0  # the last joint's JS-5 factor sqrt(r_m / r_k) (1: none applied)
    notes: list[str] = field(default_factory=list)


def _pack(ijk: np.ndarray) -> np.ndarray:
    g = np.asarray(ijk, np.int64) + _BASE
    return (g[:, 0] << 42) | (g[:, 1] << 21) | g[:, 2]


def _expand(mask: np.ndarray, rows: np.ndarray, cols: np.ndarray, master: np.ndarray | None, hops: int) -> np.ndarray:
    """``mask`` grown by ``hops`` bonds (through periodic images: an image and its master go
    together; ``master`` None: there are none)."""
    m = mask.copy()
    for _ in range(hops):
        hit = m[rows] | m[cols]
        m[rows[hit]] = True
        m[cols[hit]] = True
        if master is not None:
            m[master] |= m
            m |= m[master]
    return m


@dataclass
class _Graph:
    """The lattice CSR entries a joint's stage reads: their rows and columns (particles) and
    ``ids``, their lattice entries (ascending: CSR order; None: every entry)."""

    rows: np.ndarray
    cols: np.ndarray
    ids: np.ndarray | None
    master: np.ndarray | None  # for _expand (None: no periodic images)

    def entries(self, at: np.ndarray) -> np.ndarray:
        """The lattice entries of this graph's entries ``at`` (indices)."""
        return at if self.ids is None else self.ids[at]


#: the slab of a joint's graph (:func:`_graph`), in longest bonds from the plane: the particles
#: balance_shares reads lie within 2 of it (the rows), their band FORCE_HOPS + CONSTANT_HOPS more
REACH = 2 + FORCE_HOPS + CONSTANT_HOPS + 1


def _graph(region, s: np.ndarray, longest: float | None) -> _Graph:
    """The entries between particles within REACH longest bonds of a joint's plane (``s``: the
    signed distance of each particle): a bond changes s by at most its length, so every path of
    the hops balance_shares grows from the cut particles (within one bond of the plane) stays
    among them, and so does every entry it reads; all entries where there are periodic images
    (an image's master may lie anywhere: ``longest`` None)."""
    lat = region.lattice
    if longest is None:
        return _Graph(lat.rows(), lat.neighbours, None, _masters(region))
    near = np.abs(s) <= REACH * longest
    ip = np.asarray(lat.indptr, np.int64)
    p = np.flatnonzero(near[: region.n_local])
    counts = ip[p + 1] - ip[p]
    ids = np.repeat(ip[p] - np.cumsum(counts) + counts, counts) + np.arange(int(counts.sum()))
    rows = np.repeat(p, counts)
    ok = near[lat.neighbours[ids]]
    ids, rows = ids[ok], rows[ok]
    return _Graph(rows, lat.neighbours[ids], ids, None)


def _masters(region) -> np.ndarray:
    """(n,) the particle each index stands for (itself, or a periodic image's master)."""
    n, nl = region.n_particles, region.n_local
    out = np.arange(n)
    if region.ghost_master.size:
        out[nl:] = region.ghost_master
    return out


@dataclass
class _Band:
    """The particles within FORCE_HOPS + CONSTANT_HOPS bonds of a joint's rows and the lattice
    entries among them: the sub-lattice of both sub-regions (:func:`_sub_region`), made once."""

    old: np.ndarray  # (m,) region index of each sub particle: the read rows, the other local ones, ghosts
    n_read: int  # the particles within STRAIN_HOPS of the rows (their rows are kept)
    n_local: int  # the sub particles with rows of their own (the rest are periodic images)
    ghosts: np.ndarray  # region indices of the images among them
    needed: np.ndarray  # (m,) bool: within FORCE_HOPS of the rows (the constants the kept rows read)
    rows: np.ndarray  # (m,) bool: the rows (whose forces are the whole model's)
    entries: np.ndarray  # lattice CSR entries between band particles, in the sub's row order
    indptr: np.ndarray  # (m + 1,) the sub-lattice's row pointers
    new: np.ndarray  # (n,) sub index of each region particle (-1: outside)


def _band(region, rows: np.ndarray, graph: _Graph) -> _Band:
    """The band of ``rows`` (bool (n,), the particles whose force is wanted; ``graph``: the joint's
    entries); the hops grow one after the other (STRAIN_HOPS, then to FORCE_HOPS, then to
    FORCE_HOPS + CONSTANT_HOPS: the same sets as growing each from ``rows``)."""
    nl = region.n_local
    rows_all, cols_all, master = graph.rows, graph.cols, graph.master
    read = _expand(rows, rows_all, cols_all, master, STRAIN_HOPS)
    needed = _expand(read, rows_all, cols_all, master, FORCE_HOPS - STRAIN_HOPS)
    keep_rows = _expand(needed, rows_all, cols_all, master, CONSTANT_HOPS)
    local = np.flatnonzero(keep_rows[:nl])
    local = np.concatenate([local[read[local]], local[~read[local]]])
    n_read = int(np.count_nonzero(read[local]))
    ghosts = np.flatnonzero(keep_rows[nl:]) + nl
    old = np.concatenate([local, ghosts])
    new = np.full(region.n_particles, -1, np.int64)
    new[old] = np.arange(old.size)
    take = np.flatnonzero(keep_rows[rows_all] & keep_rows[cols_all])
    # rows in the new order: sort the kept entries by their new row (stable: CSR order within a row)
    order = np.argsort(new[rows_all[take]], kind="stable")
    entries = graph.entries(take)[order]
    indptr = np.zeros(old.size + 1, np.int64)
    np.cumsum(np.bincount(new[rows_all[take]], minlength=old.size), out=indptr[1:])
    return _Band(old, n_read, local.size, ghosts, needed[old], rows[old], entries, indptr, new)


def _sub_region(region, band: _Band, rock: bool):
    """The region's model on the particles of ``band`` (within FORCE_HOPS + CONSTANT_HOPS bonds of
    the rows whose force is wanted): rock bonds only (``rock``: without the cut bonds; else every
    lattice bond, the intact model), the held dofs, alpha and formulation of the whole. As on an MPI
    rank's margin (parallel.partition), only the particles within STRAIN_HOPS of the rows keep their
    bond rows (their strains are what the rows' forces read), and those rows' constants are the whole
    model's: the forces at the rows are the whole model's, whatever lies further out.

    The constants: the rock sub-region takes the region's own (its kept rows' bonds and particles
    are the region's, and the region's constants are those of the whole model); the intact one makes
    them on the sub-lattice, certifying (hybrid) only the stars of the particles within FORCE_HOPS
    of the rows, whose constants the kept rows read (:func:`_band`'s ``needed``; the constants of a
    particle depend on the CONSTANT_HOPS around it, all in the band). Returns the sub-region."""
    from dlsm_plugin.lattice.cubic import Lattice

    lat = region.lattice
    nl = region.n_local
    old, entries, new, ghosts = band.old, band.entries, band.new, band.ghosts
    cols_all = lat.neighbours
    sub = Lattice(
        positions=np.ascontiguousarray(lat.positions[old]),
        volume=lat.volume[old],
        grid_index=lat.grid_index[old],
        indptr=band.indptr,
        neighbours=new[cols_all[entries]],
        bond_weight=lat.bond_weight[entries],
        diameter=lat.diameter,
        rotation=lat.rotation,
        global_id=np.arange(old.size, dtype=np.int64),
        n_owned=band.n_local,
        ghost_master=new[region.ghost_master[ghosts - nl]] if ghosts.size else np.zeros(0, np.int64),
        n_core=band.n_read,
    )
    keep = region._keep[entries] if rock else None
    r = type(region)(  # the region's own class (joints sit below regions: no import)
        sub, region.material_of[old], region.materials, rock_mask=keep, shear=region.shear,
        defer_formulation=True, bond_law=region.law,
    )  # fmt: skip
    r.alpha = region.alpha
    local = old[: band.n_local]
    dofs = (3 * local[:, None] + np.arange(3)).ravel()
    r.fixed[: 3 * local.size] = region.fixed[dofs]
    if rock:
        r._set_constants(_own_constants(region, band), r.fixed)
    else:
        r.update_formulation(needed=band.needed)
    idle = np.zeros(old.size, bool)
    idle[band.n_read : band.n_local] = True
    r.drop_rows(idle)  # the far particles: constants only (their fits may not exist)
    one_i, one_kappa, one_dx = r.one_sided  # and no one-sided terms (a stress without bonds to act on)
    live = one_i < band.n_read
    r.one_sided = (one_i[live], one_kappa[live], one_dx[live])
    r.n_owned = band.n_read
    return r


def _own_constants(region, band: _Band):
    """The region's constants on the rock sub-region of ``band`` (its rock entries in the sub's
    order, its particles' volumetric stiffness and formulation, the one-sided terms of the band's
    rows in the sub's row order: what the sub-lattice's own formulation makes for its kept rows)."""
    from dlsm_plugin.bonds.law import BondConstants

    keep = region._keep
    mine = band.entries[keep[band.entries]]
    rock = mine - np.searchsorted(np.flatnonzero(~keep), mine)  # its rock entry: less the cut ones before it
    one_i, one_kappa, one_dx = region.one_sided
    at = band.new[one_i]
    sel = np.flatnonzero((at >= 0) & (at < band.n_read))  # the kept rows' (_sub_region)
    sel = sel[np.argsort(at[sel], kind="stable")]  # by sub row; within a row the CSR order
    return BondConstants(
        kn=region.kn[rock],
        ks=region.ks[rock],
        vol=region.vol_stiffness[band.old],
        paper=region.paper_particle[band.old],
        one_i=at[sel],
        one_kappa=one_kappa[sel],
        one_dx=one_dx[sel],
    )


def _force(r, u: np.ndarray) -> np.ndarray:
    f = np.zeros_like(u)
    r.internal_force(u.ravel(), f.ravel())
    return f


def balance_shares(region, joints, ranks: Ranks = SERIAL, box=None) -> ShareBalance:
    """Correct the joint pair bonds' shares of ``region`` (JS-1 ... JS-5; in place: ``pairs.kn``,
    ``pairs.ks``, a state group's ``area`` and its force at rest). Call once the boundaries and the
    formulation are set (held dofs matter), before the region is distributed over MPI ranks.

    Under MPI each rank computes the rows of the particles it owns (``lattice.n_core``: its slab;
    the margin of BUILD_MARGIN planes holds everything they depend on) and the bonds of its own
    entries; which rows take part and how residuals are handed over is decided on the root from
    the gathered rows (:func:`_gather_rows`), so the shares are those of one rank to the bit.

    ``box``: the box the lattice fills (a plain box domain; None: another domain), for JS-5."""
    report = ShareBalance()
    pairs = region.pairs
    if not joints:
        return report
    if len(region.materials) > 1:
        report.notes.append("several materials: shares kept")
        return report
    X = region.X
    lat = region.lattice
    n, nl = region.n_particles, region.n_local
    n_core = int(lat.n_core)
    master = _masters(region)
    longest = None
    if not region.ghost_master.size:  # the longest bond: the reach of one hop across a plane (_graph)
        from dlsm_plugin.lattice.kernels import longest_bond

        longest = longest_bond(X, np.asarray(lat.indptr, np.int64), lat.neighbours)
    M, G = region.materials[0].p_modulus, region.materials[0].G
    pi, pj, pn = pairs.i, pairs.j, pairs.normal
    dxn = np.einsum("ij,ij->i", X[pj] - X[pi], pn)
    side = np.sign(dxn)
    lstar = np.abs(dxn)
    state_area = np.full(pi.size, np.nan)
    for g in pairs.groups:
        state_area[g.entries] = g.area
    # the joint of each entry: the one plane it crosses with that normal (JS-4: else fixed)
    planes = []
    for jt in joints:
        nk = np.asarray(jt.normal, float)
        nk = nk / np.linalg.norm(nk)
        planes.append((nk, float(np.asarray(jt.point, float) @ nk)))
    crossing = np.zeros((len(joints), pi.size), bool)
    for k, (nk, c) in enumerate(planes):
        crossing[k] = ((X[pi] @ nk - c >= 0) != (X[pj] @ nk - c >= 0)) & (np.abs(pn @ nk) > 1 - 1e-12)
    owner = np.where(crossing.sum(axis=0) == 1, np.argmax(crossing, axis=0), -1)
    # the bond of each entry: its - end's grid index and the offset to its + end (both ends agree)
    minus = np.where(side > 0, master[pi], master[pj])
    plus = np.where(side > 0, master[pj], master[pi])
    off = np.where(side[:, None] > 0, lat.grid_index[pj] - lat.grid_index[pi], lat.grid_index[pi] - lat.grid_index[pj])
    key_minus, key_plus = _pack(lat.grid_index[minus]), _pack(lat.grid_index[plus])
    code = (off[:, 0] + 1) * 9 + (off[:, 1] + 1) * 3 + (off[:, 2] + 1)
    bond_key = key_minus * 27 + code  # unique per bond: the - end and the offset
    row_key = _pack(lat.grid_index[master])
    mine = pi < n_core  # the entries this rank reports (its own rows)
    core = np.arange(n) < n_core
    scale_n = np.ones(pi.size)
    scale_s = np.ones(pi.size)
    for k, jt in enumerate(joints):
        on = owner == k
        if not ranks.sum(int(np.count_nonzero(on & mine))):
            continue
        nk, c = planes[k]
        s = X @ nk - c
        graph = _graph(region, s, longest)
        rows_all, cols_all = graph.rows, graph.cols
        keep = region._keep if graph.ids is None else region._keep[graph.ids]
        # JS-4: particles whose state is not u* for this joint
        other = np.zeros(n, bool)
        other[master[pi[~on]]] = True
        other[master[pj[~on]]] = True
        across = ((s[rows_all] >= 0) != (s[cols_all] >= 0)) & keep
        bad = np.zeros(n, bool)
        bad[rows_all[across]] = True
        bad[master[cols_all[across]]] = True
        bad |= other
        if bad.any():  # (none: one persistent joint)
            bad = _expand(bad, rows_all, cols_all, graph.master, FORCE_HOPS)
        cut_k = np.zeros(n, bool)
        cut_k[master[pi[on]]] = True
        cut_k[master[pj[on]]] = True
        rows = _expand(cut_k, rows_all, cols_all, graph.master, LUMP_HOPS) & core  # this rank's rows
        t1 = np.cross(nk, np.eye(3)[np.argmin(np.abs(nk))])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(nk, t1)
        cases = [("n", nk, M, 1.0 / jt.kn)]
        linear_entries = on & np.isnan(state_area)
        if SHEAR and ranks.sum(int(jt.ks > 0 and np.any(linear_entries & mine))):
            cases += [("s", t1, G, 1.0 / jt.ks), ("s", t2, G, 1.0 / jt.ks)]
        # JS-2's forces, f_rock(u*) - f_intact(u_lin) along v at this rank's rows; one sub-region
        # at a time (each holds the particles within 7 hops of the rows: a band some 17 layers deep)
        fv = [np.zeros(n) for _ in cases]
        if rows.any():  # (a rank may own none of this joint's rows)
            band = _band(region, rows, graph)
            for rock in (True, False):
                sub, old = _sub_region(region, band, rock=rock), band.old
                for f, (_, v, modulus, comp) in zip(fv, cases):
                    u = ((X[old] @ nk) / modulus)[:, None] * v[None, :]
                    if rock:
                        u = u + comp * (s[old] >= 0)[:, None] * v[None, :]
                    f[old] += (1.0 if rock else -1.0) * (_force(sub, u) @ v)
                del sub
        targets: dict[str, list] = {}
        A0: dict[str, np.ndarray] = {}
        fx = region.fixed.reshape(-1, 3)
        for f, (name, v, _, _) in zip(fv, cases):
            e = np.where(rows, f, 0.0)  # the forces beyond the rows are not the whole model's
            if name == "n":
                a0 = np.where(np.isnan(state_area), pairs.kn * (1.0 / jt.kn + lstar / M), state_area)
            else:
                a0 = pairs.ks * (1.0 / jt.ks + lstar / G)
            A0[name] = a0
            # the cut bonds' forces under u*: +A0 on the - end, -A0 on the + end (along v)
            np.add.at(e, pi[on], np.where(side[on] > 0, 1.0, -1.0) * a0[on])
            held = np.zeros(n, bool)
            held[:nl] = np.any(fx[:nl][:, np.abs(v) > 1e-12], axis=1)
            targets.setdefault(name, []).append((e, held))
        for name in ("n", "s"):
            if name not in targets:
                continue
            e = np.mean([t[0] for t in targets[name]], axis=0)
            held = np.any([t[1] for t in targets[name]], axis=0)
            valid = rows & ~(bad | held)
            R = np.flatnonzero(rows)
            # JS-2: a valid particle without cut bonds names its cut neighbours on its side; the
            # root keeps the valid ones and hands the residual over in equal parts
            giver = valid & ~cut_k
            link = giver[rows_all] & cut_k[master[cols_all]] & ((s[rows_all] >= 0) == (s[cols_all] >= 0))
            rows_msg = (
                row_key[R], e[R], (cut_k & valid)[R], giver[R],
                row_key[rows_all[link]], row_key[master[cols_all[link]]],
            )  # fmt: skip
            sel = on & mine
            bonds = (bond_key[sel], key_minus[sel], key_plus[sel], A0[name][sel])
            keys, scale = _solve_on_root(ranks, bonds, rows_msg, report, name)
            pos = np.searchsorted(keys, bond_key[on])
            hit = (pos < keys.size) & (keys[np.minimum(pos, keys.size - 1)] == bond_key[on])
            idx = np.flatnonzero(on)
            if name == "n":
                scale_n[idx[hit]] = scale[pos[hit]]
                factor = _impedance_factor(region, jt, s, A0[name], scale_n, on & mine, box, ranks)
                if factor is not None:
                    scale_n[on] *= factor
                    report.impedance_factor = factor
            else:
                scale_s[idx[hit]] = scale[pos[hit]]
        report.joints += 1
    _apply(pairs, scale_n, scale_s, state_area)
    region.share_balance = report
    return report


def _impedance_factor(
    region, jt, s: np.ndarray, a0: np.ndarray, scale: np.ndarray, mine: np.ndarray, box, ranks: Ranks
):
    """JS-5: sqrt(r_m / r_k), or None where it is 1 to round-off or cannot be measured (no plain box
    domain, a finite joint, nothing balanced). The balanced shares carry what the intact lattice's
    bonds carry across the plane, r_k A in all (A the joint's area; r_k the solved shares' total over
    the provisional one). A normally incident wave's transmission depends on kn / (omega Z), and the
    lattice around the joint has the impedance Z A sqrt(r_m r_k) (r_m its mass per unit length along
    n over rho A): beside a ragged face r_m and r_k fall below 1. So the joint's total stiffness must
    be kn A sqrt(r_m r_k): the balanced shares times sqrt(r_m / r_k). r_m is the particles' volume
    under a Hann window of half-width WINDOW_D d across the plane over the box's volume under it
    (its sections by the planes parallel to the joint, clipped like the joint's area)."""
    from dlsm_plugin.joints.cut import joint_polygon_in_box, polygon_area

    if box is None or getattr(jt, "polygon", None) is not None:
        return None
    total0 = ranks.sum(float(a0[mine].sum()))
    total = ranks.sum(float((a0 * scale)[mine].sum()))
    if total0 <= 0.0 or total == total0:  # nothing balanced (an aligned lattice keeps A0 to the bit)
        return None
    lat = region.lattice
    n = np.asarray(jt.normal, float)
    n = n / np.linalg.norm(n)
    corners = np.array(list(product(*zip(*box.bounds))))
    reach = (corners - np.asarray(jt.point, float)) @ n
    # the window stays off the faces the joint's plane meets last (their particles' volumes are not
    # what the joint sees)
    h = min(WINDOW_D * lat.diameter, -float(reach.min()), float(reach.max()))
    if h < MIN_WINDOW_D * lat.diameter:
        return None

    def hann(t: np.ndarray) -> np.ndarray:  # the window's weight at a distance t from the plane
        return np.where(np.abs(t) < h, np.cos(0.5 * np.pi * t / h) ** 2, 0.0)

    own = s[: int(lat.n_core)]
    mass = ranks.sum(float((lat.volume[: own.size] * hann(own)).sum()))
    offsets = h * (2.0 * (np.arange(WINDOW_POINTS) + 0.5) / WINDOW_POINTS - 1.0)  # midpoints over (-h, h)
    point = np.asarray(jt.point, float)
    # the box's sections by the joint's plane moved by t along n (clipped as the joint's area)
    areas = np.array(
        [
            polygon_area(joint_polygon_in_box(replace(jt, point=tuple(point + t * n), normal=tuple(n)), box))
            for t in offsets
        ]
    )
    volume = float((areas * hann(offsets)).sum()) * (2.0 * h / WINDOW_POINTS)
    if volume <= 0.0:
        return None
    factor = float(np.sqrt((mass / volume) / (total / total0)))
    return factor if abs(factor - 1.0) > ROUNDOFF else None


def _gather_rows(parts):
    """The equations of JS-3 from every rank's rows: (particle keys, terms, keys of the particles
    with equations). A row (key, e, has an equation, gives) of each particle near the joint, the
    links (giver, receiver) of the particles that give: a giver's e goes in equal parts to its
    links whose receiver has an equation (JS-2). The terms come sorted by (receiver, giver): their
    sums do not depend on how the particles were spread over the ranks."""
    key = np.concatenate([p[0] for p in parts])
    e = np.concatenate([p[1] for p in parts])
    eq = np.concatenate([p[2] for p in parts])
    gives = np.concatenate([p[3] for p in parts])
    lg = np.concatenate([p[4] for p in parts])
    lr = np.concatenate([p[5] for p in parts])
    valid = np.unique(key[eq])
    ok = np.isin(lr, valid)
    lg, lr = lg[ok], lr[ok]
    givers, count = np.unique(lg, return_counts=True)
    order = np.argsort(key, kind="stable")
    e_of = e[order[np.searchsorted(key[order], lg)]]
    w = 1.0 / count[np.searchsorted(givers, lg)]
    assert not np.any(gives & eq)
    rk = np.concatenate([key[eq], lr])
    gk = np.concatenate([key[eq], lg])
    rv = np.concatenate([e[eq], e_of * w])
    order = np.lexsort((gk, rk))
    return rk[order], rv[order], valid


def _solve_on_root(ranks: Ranks, bonds, rows_msg, report: ShareBalance, name: str):
    """Gather every rank's bonds and rows, solve JS-3 on the root, send (bond keys, A / A0) and
    the report back."""
    parts_b = ranks.gather(bonds)
    parts_r = ranks.gather(rows_msg)
    out = None
    if parts_b is not None and parts_r is not None:
        bkey = np.concatenate([p[0] for p in parts_b])
        km = np.concatenate([p[1] for p in parts_b])
        kp = np.concatenate([p[2] for p in parts_b])
        a0 = np.concatenate([p[3] for p in parts_b])
        bkey, first = np.unique(bkey, return_index=True)
        km, kp, a0 = km[first], kp[first], a0[first]
        rk, rv, valid = _gather_rows(parts_r)
        out = (bkey, _solve(bkey, km, kp, a0, rk, rv, valid, report, name), report)
    bkey, scale, solved = ranks.bcast(out)
    if solved is not report:
        vars(report).update(vars(solved))
    return bkey, scale


def _solve(bkey, km, kp, a0, rk, rv, valid, report: ShareBalance, name: str) -> np.ndarray:
    """A / A0 of every bond (JS-3)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    scale = np.ones(bkey.size)
    if rk.size == 0 or bkey.size == 0:
        return scale
    nodes, inv = np.unique(rk, return_inverse=True)
    e = np.bincount(inv.ravel(), weights=rv, minlength=nodes.size)
    isvalid = np.isin(nodes, np.asarray(valid))

    def node(keys):
        p = np.minimum(np.searchsorted(nodes, keys), nodes.size - 1)
        return np.where(nodes[p] == keys, p, -1)

    im, ip = node(km), node(kp)
    free = (im >= 0) & (ip >= 0)
    free &= np.where(im >= 0, isvalid[np.maximum(im, 0)], False) & np.where(ip >= 0, isvalid[np.maximum(ip, 0)], False)
    fb = np.flatnonzero(free)
    if fb.size == 0:
        return scale
    eq = np.unique(np.concatenate([im[fb], ip[fb]]))
    loc = np.full(nodes.size, -1, np.int64)
    loc[eq] = np.arange(eq.size)
    nb = fb.size
    B = sp.csr_matrix(
        (
            np.concatenate([np.ones(nb), -np.ones(nb)]),
            (np.concatenate([loc[im[fb]], loc[ip[fb]]]), np.tile(np.arange(nb), 2)),
        ),
        shape=(eq.size, nb),
    )
    A0 = a0[fb]
    delta = -e[eq]  # the change of sum_b s_ib A_b each particle needs
    _, comp = connected_components(B @ B.T, directed=False)
    delta -= (np.bincount(comp, weights=delta) / np.bincount(comp))[comp]  # in the range of B (JS-3)
    mean = float(A0.mean())
    if np.abs(delta).max() <= ROUNDOFF * mean:  # balanced already (an aligned lattice): A0 kept to the bit
        return scale
    target = B @ A0 + delta
    report.residual_before = max(report.residual_before, float(np.abs(delta).max()) / mean)
    A = _exact_shares(B, A0, target, comp, mean)
    if A is None:  # no positive shares balance every particle (beside a roller face, say): JS-3b
        if name != "n":  # a shear solve in part moves more than it balances: all or none
            report.notes.append(f"{name}: no positive shares balance every particle: shares kept")
            return scale
        A = _closest_shares(B, A0, target, mean)
        report.unbalanced = max(report.unbalanced, int(np.count_nonzero(np.abs(B @ A - target) > 1e-6 * mean)))
    g = B @ A - target
    report.residual_after = max(report.residual_after, float(np.abs(g).max()) / mean)
    scale[fb] = A / A0
    if name == "n":
        report.fixed += int(np.count_nonzero(~free))
        report.bonds += nb
        report.scale_range = (float(scale[fb].min()), float(scale[fb].max()))
    return scale


def _exact_shares(B, A0: np.ndarray, target: np.ndarray, comp: np.ndarray, mean: float):
    """Positive shares A = A0 exp(B^T lam) with B A = target (JS-3), or None where there are none
    within a factor e^LOG_LIMIT of A0. They make the convex f(lam) = sum_b A_b - target . lam
    (gradient B A - target, Hessian B diag(A) B^T) stationary: Newton steps with a backtracking
    (Armijo) line search on f, one node pinned per connected part (f is flat along it)."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    pin = np.zeros(B.shape[0])
    _, first = np.unique(comp, return_index=True)
    pin[first] = mean
    lam = np.zeros(B.shape[0])
    A = A0.copy()
    g = B @ A - target
    f = float(A.sum()) / mean
    for _ in range(MAX_STEPS):
        if np.abs(g).max() <= TOLERANCE * mean:
            return A
        J = (B @ sp.diags(A) @ B.T).tocsc()
        step = spsolve(J + sp.diags(pin), -g)
        slope = float(g @ step) / mean
        t = 1.0
        while t > 1e-12:
            trial_lam = lam + t * step
            z = B.T @ trial_lam
            if np.abs(z).max() <= LOG_LIMIT:
                trial = A0 * np.exp(z)
                ft = (float(trial.sum()) - float(target @ trial_lam)) / mean
                gt = B @ trial - target  # near the solution f's decrease is below its round-off
                if ft <= f + 0.25 * t * slope or np.linalg.norm(gt) < 0.5 * np.linalg.norm(g):
                    break
            t *= 0.5
        else:
            return None  # no descent within LOG_LIMIT: f unbounded below, no positive shares
        lam, A, f, g = trial_lam, trial, ft, gt
    return A if np.abs(g).max() <= 1e3 * TOLERANCE * mean else None


def _closest_shares(B, A0: np.ndarray, target: np.ndarray, mean: float) -> np.ndarray:
    """JS-3b: the shares A >= FLOOR A0 closest to a balance, min |B A - target|^2 + PULL^2 |A / A0 - 1|^2
    (in units of the mean share), where no positive shares balance every particle."""
    import scipy.sparse as sp
    from scipy.optimize import lsq_linear

    nb = A0.size
    system = sp.vstack([B @ sp.diags(A0 / mean), PULL * sp.eye(nb)]).tocsr()
    rhs = np.concatenate([target / mean, np.full(nb, PULL)])
    fit = lsq_linear(system, rhs, bounds=(FLOOR, np.inf), tol=1e-12, lsmr_tol="auto", max_iter=5000)
    return A0 * fit.x


def _apply(pairs, scale_n: np.ndarray, scale_s: np.ndarray, state_area: np.ndarray) -> None:
    """kn_b, ks_b of the linear entries scale with their normal and shear shares; a state group's
    area (and its stiffest kn_b, ks_b) with the normal share, its force at rest taken again."""
    stateful = ~np.isnan(state_area)
    pairs.kn *= scale_n
    pairs.ks *= np.where(stateful, scale_n, scale_s)
    for g in pairs.groups:
        g.area = np.ascontiguousarray(g.area * scale_n[g.entries])
        g.settle()
    if pairs.groups:
        pairs.__post_init__()  # the linear entries' arrays again


__all__ = ["ShareBalance", "balance_shares"]
