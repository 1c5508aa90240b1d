"""Particle lattices: simple cubic with 6 face + 12 edge neighbours (alpha = 15/d in bulk).

The lattice fills a domain (anything with ``contains`` and ``bounds``); it may be rotated about z
(Table 1 of the paper). Particles sit on lattice nodes, so a box face that falls on a lattice
plane carries particles; every particle owns the part of its cube cell (side d, lattice axes)
that lies inside the domain (tributary volume: a face particle of a box gets 1/2, an edge 1/4, a
corner 1/8), and every bond the part of the cube around its midpoint that lies inside (a bond in
a box face gets 1/2). These weights make the lattice carry exactly the continuum stress at
flat faces (see docs/theory.md, "Boundary weights").

Particles are ordered along a Morton (Z-order) curve of their lattice indices so neighbours are
close in memory; neighbour lists are CSR (each bond appears in both particles' rows).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.geometry.box import Box, BoxPart

#: Neighbour offsets of the simple cubic 6 + 12 lattice, in units of d.
CUBIC_OFFSETS = np.array(
    [o for o in itertools.product((-1, 0, 1), repeat=3) if 0 < sum(map(abs, o)) <= 2], dtype=np.int64
)

_SUBSAMPLES = 4  # per axis, for the volume fractions of boundary cells


@dataclass
class Lattice:
    """Particles and bonds of a lattice (plain arrays, SI units).

    Attributes:
        positions: (n, 3) reference positions [m].
        volume: (n,) tributary volumes [m^3].
        grid_index: (n, 3) integer lattice coordinates.
        indptr, neighbours: CSR neighbour lists (int64), both directions of each bond; once a
            ParticleRegion without joint cuts is made of the lattice, its int32 rock-bond
            neighbours (the same list: ``ParticleRegion._share_lattice_rows``).
        bond_weight: (nnz,) fraction of the bond's cell inside the domain (1 in bulk).
        diameter: particle diameter = lattice spacing d [m].
        rotation: (3, 3) rotation from lattice axes to global axes.
        global_id: (n,) stable ids (equal to the index on one rank; kept for MPI partitioning).
        n_owned: particles [0, n_owned) are owned; the rest are ghosts (periodic images now, halo
            particles of other ranks under MPI later) with empty CSR rows and zero volume.
        ghost_master: (n - n_owned,) owned particle each ghost copies its state from.
        n_core: under MPI, the particles [0, n_core) this rank owns; [n_core, n_owned) are its
            margin, built like owned ones (so their constants are the whole model's) and then
            filled from the ranks that own them (:mod:`dlsm_plugin.parallel`). n_owned on one rank.
    """

    positions: np.ndarray
    volume: np.ndarray
    grid_index: np.ndarray
    indptr: np.ndarray
    neighbours: np.ndarray
    bond_weight: np.ndarray
    diameter: float
    rotation: np.ndarray
    global_id: np.ndarray
    n_owned: int = -1
    ghost_master: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    n_core: int = -1

    def __post_init__(self):
        if self.n_owned < 0:
            self.n_owned = self.positions.shape[0]
        if self.n_core < 0:
            self.n_core = self.n_owned
        if self.ghost_master is None:
            self.ghost_master = np.zeros(0, dtype=np.int64)

    @property
    def n_particles(self) -> int:
        """All particles, ghosts included (the array length)."""
        return self.positions.shape[0]

    @property
    def n_bonds(self) -> int:
        """Physical bonds (each has an entry in both owners' rows; a bond to a ghost too)."""
        return self.neighbours.shape[0] // 2

    def rows(self) -> np.ndarray:
        """(nnz,) owning particle of every CSR entry (ghost rows are empty)."""
        return np.repeat(np.arange(self.n_particles), np.diff(self.indptr))

    def bond_vectors(self) -> np.ndarray:
        """(nnz, 3) reference vectors x_j - x_i of every CSR entry."""
        from dlsm_plugin.lattice.kernels import csr_bond_vectors

        return csr_bond_vectors(
            np.ascontiguousarray(self.positions, np.float64),
            np.asarray(self.indptr, np.int64),
            np.asarray(self.neighbours, np.int64),
        )

    def alpha(self) -> float:
        """Geometry coefficient sum(l_i^2)/V (Eq 3) of the lattice's real bonds and volume.

        Taken over the particles with complete neighbourhoods (each owns half of every bond it
        has, and its whole cell), so ragged boundary cells of rotated lattices do not bias the
        bulk springs; for a box-aligned lattice it equals the global weighted value 15/d.
        """
        n = self.n_owned
        count = np.diff(self.indptr)[:n]
        full = (count == count.max()) & (self.volume[:n] >= self.diameter**3 * (1 - 1e-12))
        if not full.any():
            bv = self.bond_vectors()
            l2 = np.einsum("ij,ij->i", bv, bv)
            return float(0.5 * np.sum(self.bond_weight * l2) / np.sum(self.volume[:n]))
        from dlsm_plugin.lattice.kernels import half_square_row_sums

        per_particle = half_square_row_sums(
            np.ascontiguousarray(self.positions, np.float64),
            np.asarray(self.indptr, np.int64),
            np.asarray(self.neighbours, np.int64),
        )[:n]
        return float(per_particle[full].sum() / (full.sum() * self.diameter**3))


def fit_matrices(
    positions: np.ndarray, rows: np.ndarray, neighbours: np.ndarray, n: int, slots: np.ndarray | None = None
) -> np.ndarray:
    """(n, 3, 3) A_i = sum_j dx_ij (x) dx_ij over the listed entries (the least-squares strain fit);
    with ``slots`` entry e of particle rows[e] goes into A[slots[e]] (a few particles' fits)."""
    from dlsm_plugin.lattice.kernels import fit_sums, fit_sums_at

    X, r, nb = np.ascontiguousarray(positions, np.float64), np.asarray(rows, np.int64), np.asarray(neighbours, np.int64)
    return fit_sums(X, r, nb, n) if slots is None else fit_sums_at(X, r, np.asarray(slots, np.int64), nb, n)


def rotation_z(deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def morton_order(ijk: np.ndarray) -> np.ndarray:
    """Permutation sorting distinct integer coordinates along a Z-order curve (21 bits per axis).
    Nodes less than 2^21 apart along every axis have distinct keys: then any sort gives the stable
    sort's permutation (the faster one runs); else the stable one (equal keys in input order)."""
    from dlsm_plugin.lattice.kernels import index_bounds

    if ijk.shape[0] == 0:
        return np.zeros(0, np.int64)
    base, top = index_bounds(ijk)
    unique = bool(np.all(top - base < 2**21))
    return np.argsort(morton_keys(ijk, base), kind=None if unique else "stable")


def morton_keys(ijk: np.ndarray, base: np.ndarray) -> np.ndarray:
    """(n,) uint64 Z-order keys of integer coordinates ``ijk`` counted from ``base`` (21 bits per axis)."""
    from dlsm_plugin.lattice.kernels import morton_key_loop

    return morton_key_loop(np.ascontiguousarray(ijk, np.int64), np.ascontiguousarray(base, np.int64))


def grid_positions(ijk: np.ndarray, d: float, rotation: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(n, 3) origin + (ijk d) R^T [m]: the nodes of lattice indices ``ijk``. Unrotated (R = I
    exactly) the product is skipped: x 1 + y 0 + z 0 is x to the bit, whatever the order."""
    x = ijk * d
    if not np.array_equal(rotation, np.eye(3)):
        x = x @ rotation.T
    return origin + x


def _cell_samples(d: float, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(corners (8, 3), sub-cell centres (4^3, 3)) of the cube of side d (lattice axes) around
    the origin, in global axes."""
    corners = np.array(list(itertools.product((-0.5, 0.5), repeat=3))) * d @ rotation.T
    s = (np.arange(_SUBSAMPLES) + 0.5) / _SUBSAMPLES - 0.5
    sub = np.array(list(itertools.product(s, s, s))) * d @ rotation.T
    return np.ascontiguousarray(corners), np.ascontiguousarray(sub)


def cell_fraction(domain, centres: np.ndarray, d: float, rotation: np.ndarray) -> np.ndarray:
    """Fraction of the cube (side d, lattice axes) around each centre that lies in ``domain``.

    Cells whose 8 corners are inside count as full (exact for convex domains); the others are
    sampled at 4^3 sub-cell centres, which is exact for faces on lattice planes.
    """
    corners, sub = _cell_samples(d, rotation)
    box = _as_box(domain)
    if box is not None:  # the same tests, compiled
        from dlsm_plugin.lattice.kernels import box_cell_fraction

        lo, hi, fixed, value = box
        return box_cell_fraction(
            np.ascontiguousarray(centres, np.float64), lo, hi, fixed, value, corners, sub, 1e-9 * d
        )
    frac = np.ones(len(centres))
    inside = np.ones(len(centres), dtype=bool)
    for c in corners:
        inside &= domain.contains(centres + c)
    todo = np.flatnonzero(~inside)
    if todo.size:
        for start in range(0, todo.size, 65536):
            idx = todo[start : start + 65536]
            pts = (centres[idx, None, :] + sub[None, :, :]).reshape(-1, 3)
            # sub-points on a face (45 deg lattices put some exactly there) count as inside,
            # whatever the last bit of their coordinates: equivalent cells get equal fractions
            hit = domain.contains(pts, tol=1e-9 * d) if _accepts_tol(domain) else domain.contains(pts)
            frac[idx] = hit.reshape(len(idx), -1).mean(axis=1)
    return frac


def bond_weights(domain, indptr, neighbours, frac, positions, d: float, rotation: np.ndarray) -> np.ndarray:
    """(nnz,) fraction of each bond's midpoint cell in ``domain``: 1 unless an end's cell is partial
    (``frac`` < 1; a bond's midpoint cell lies in the hull of its end cells: exact for convex
    domains). A box in one threaded pass (no list of the partial entries, no midpoints array)."""
    from dlsm_plugin.lattice.kernels import box_bond_weights, partial_entries

    box = _as_box(domain)
    if box is not None:
        corners, sub = _cell_samples(d, rotation)
        pos = np.ascontiguousarray(positions, np.float64)
        return box_bond_weights(indptr, neighbours, frac, pos, box, corners, sub, 1e-9 * d)
    weight = np.ones(neighbours.shape[0])
    edge, edge_row = partial_entries(indptr, neighbours, frac)
    if edge.size:
        mid = 0.5 * (positions[edge_row] + positions[neighbours[edge]])
        weight[edge] = cell_fraction(domain, mid, d, rotation)
    return weight


def _as_box(domain):
    """(lo, hi, fixed axes, their values) when ``domain`` is a :class:`Box` (also as the part of a
    :class:`BoxPart`, or seen through :class:`_Periodic`), else None (the generic path)."""
    fixed, value = np.zeros(3, np.bool_), np.zeros(3)
    if isinstance(domain, _Periodic):
        fixed, value = domain.periodic.copy(), domain.mid.copy()
        domain = domain.domain
    if isinstance(domain, BoxPart):
        domain = domain.part
    if type(domain) is not Box:
        return None
    lo, hi = domain.bounds
    return lo, hi, fixed, value


class _Periodic:
    """The domain seen by cell fractions: unbounded along periodic axes."""

    def __init__(self, domain, periodic):
        self.domain, self.periodic = domain, np.asarray(periodic, bool)
        lo, hi = domain.bounds
        self.mid = 0.5 * (lo + hi)

    def contains(self, points, tol=0.0):
        p = np.array(points, float, copy=True)
        p[..., self.periodic] = self.mid[self.periodic]
        return self.domain.contains(p, tol=tol) if _accepts_tol(self.domain) else self.domain.contains(p)


def lattice_period(size: float, axis: int, d: float, rotation: np.ndarray, key: str) -> np.ndarray:
    """Integer lattice vector of the period ``size`` along global ``axis``; error if not one."""
    e = np.zeros(3)
    e[axis] = size
    p = rotation.T @ e / d
    pi = np.round(p)
    if np.abs(p - pi).max() > 1e-6:
        raise SceneError(
            key,
            size,
            "a periodic side must be a lattice period: for rotation theta about z, "
            "width = d sqrt(a^2 + b^2) with tan(theta) = b/a integers (see lattice.periodic_width)",
        )
    return pi.astype(np.int64)


def periodic_width(rotation_deg: float, d: float, max_cells: int = 64) -> tuple[float, float]:
    """Smallest x-period of a lattice rotated about z by about ``rotation_deg``: (width, exact angle).

    Uses the best rational approximation b/a of tan(theta) with a + b <= max_cells.
    """
    t = math.tan(math.radians(rotation_deg))
    best: tuple[float, int, int] | None = None
    for a in range(1, max_cells + 1):
        b = round(t * a)
        if b < 0 or a + b > max_cells:
            continue
        err = abs(math.degrees(math.atan2(b, a)) - rotation_deg)
        if best is None or err < best[0] - 1e-9:
            best = (err, a, b)
    if best is None:  # tan(theta) < -1/2 or too steep: no b/a >= 0 with a + b <= max_cells
        raise ValueError(f"no lattice period for rotation_deg = {rotation_deg} with a + b <= {max_cells} cells")
    _, a, b = best
    g = math.gcd(a, b) or 1
    a, b = a // g, b // g
    return d * math.hypot(a, b), math.degrees(math.atan2(b, a))


def cubic_lattice(
    domain,
    diameter: float,
    rotation_deg: float = 0.0,
    origin=None,
    periodic=(False, False, False),
    jitter: float = 0.0,
    seed: int = 0,
    window: tuple[int, int, int, int, int] | None = None,
) -> Lattice:
    """Fill ``domain`` with a simple cubic 6+12 lattice of spacing ``diameter``.

    Args:
        domain: object with ``bounds`` and ``contains(points)``.
        diameter: particle diameter d = lattice spacing [m].
        rotation_deg: rotation of the lattice axes about z [deg].
        origin: a lattice node [m]; default the domain's min corner.
        periodic: per global axis, whether the box is periodic there (its side must be a lattice
            period); bonds across it go to ghost images of the particles on the other side.
        jitter: an irregular packing: every particle moved by up to ``jitter`` d along each axis
            (uniform, seeded by ``seed``), keeping the 6+12 topology; particles whose cells are
            cut by the boundary move only along it, so faces stay flat. Eqs 1-3 then hold only on
            average (alpha from the real bond lengths); tests measure the E and nu error.
        window: (axis, lo, hi, core_lo, core_hi): only the nodes with lo <= index[axis] < hi (lattice
            index along lattice axis ``axis``), those with core_lo <= index[axis] < core_hi first
            (``n_core`` of them): one MPI rank's part of the lattice and its margin
            (:mod:`dlsm_plugin.parallel.partition`). Everything else (weights, volumes, periodic
            images) is that of the whole domain's lattice.
    """
    from dlsm_plugin.lattice.kernels import csr_neighbours, index_bounds, neighbour_table

    d = require_range("lattice.diameter", diameter, 0.0, None)
    rot = rotation_z(require_range("lattice.rotation_deg", rotation_deg, -360.0, 360.0))
    periodic = np.asarray(periodic, bool)
    lo = domain.bounds[0]
    origin = lo if origin is None else np.asarray(origin, float)
    periods = lattice_periods(domain, d, rot, periodic)
    imin, imax = index_range(domain, d, rot, origin)
    if window is not None:
        if jitter:
            raise SceneError("lattice.jitter", jitter, "an irregular packing runs on one MPI rank only; allowed: 0")
        wa, wlo, whi = window[:3]  # candidates only in the window's planes
        imin[wa], imax[wa] = max(imin[wa], wlo), min(imax[wa], whi - 1)
    shape = imax - imin + 1
    n_grid = int(np.prod(shape))
    if n_grid > 400_000_000:
        raise SceneError("lattice.diameter", diameter, f"gives {n_grid:.3g} lattice nodes; allowed at most 4e8")
    ijk_all = []
    for ijk, keep in _candidates(domain, d, rot, origin, imin, imax, periodic):
        if window is not None:
            keep &= (ijk[:, window[0]] >= window[1]) & (ijk[:, window[0]] < window[2])
        ijk_all.append(ijk[keep])
    ijk = np.concatenate(ijk_all)
    if ijk.shape[0] == 0:
        raise SceneError("lattice.diameter", diameter, "no lattice node falls inside the domain; use a smaller d")
    ijk = ijk[morton_order(ijk)]
    n_core = -1
    if window is not None:  # the rank's own nodes first (each part in Morton order)
        core = (ijk[:, window[0]] >= window[3]) & (ijk[:, window[0]] < window[4])
        ijk = np.concatenate([ijk[core], ijk[~core]])
        n_core = int(np.count_nonzero(core))
    positions = grid_positions(ijk, d, rot, origin)
    n = ijk.shape[0]

    # Dense lookup grid from lattice index to particle index.
    base, top = index_bounds(ijk)
    ext = top - base + 1
    lookup = np.full(tuple(ext), -1, dtype=np.int64)
    rel = ijk - base
    lookup[rel[:, 0], rel[:, 1], rel[:, 2]] = np.arange(n)

    def find(c):
        ok = np.all((c >= 0) & (c < ext), axis=-1)
        out = np.full(c.shape[:-1], -1, dtype=np.int64)
        cc = c[ok]
        out[ok] = lookup[cc[:, 0], cc[:, 1], cc[:, 2]]
        return out

    ghost_master = np.zeros(0, dtype=np.int64)
    ghost_ijk = np.zeros((0, 3), dtype=np.int64)
    if not periods:  # the CSR rows straight from the grid (the (n, 18) table's entries >= 0)
        indptr, neighbours = csr_neighbours(lookup, rel, CUBIC_OFFSETS)
    else:
        nb = neighbour_table(lookup, rel, CUBIC_OFFSETS)
        shifts = [np.zeros(3, np.int64)]
        for p in periods:
            shifts = [s + m * p for s in shifts for m in (-1, 0, 1)]
        miss = np.argwhere(nb < 0)
        master = np.full(len(miss), -1, dtype=np.int64)
        cm = rel[miss[:, 0]] + CUBIC_OFFSETS[miss[:, 1]]
        for s in shifts:
            if not s.any():
                continue
            todo = master < 0
            master[todo] = find(cm[todo] + s)
        hit = master >= 0
        miss, master, cm = miss[hit], master[hit], cm[hit]
        keys, first, inverse = np.unique(cm, axis=0, return_index=True, return_inverse=True)
        ghost_ijk = keys + base
        ghost_master = master[first]
        nb[miss[:, 0], miss[:, 1]] = n + inverse.ravel()
        has = nb >= 0
        counts = has.sum(axis=1)
        indptr = np.zeros(n + ghost_master.size + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1 : n + 1])
        indptr[n + 1 :] = indptr[n]
        neighbours = nb[has]
    if ghost_master.size:
        all_ijk = np.concatenate([ijk, ghost_ijk])
        all_pos = grid_positions(all_ijk, d, rot, origin)
    else:  # the same product of the same rows
        all_ijk, all_pos = ijk, positions

    frac_domain = _Periodic(domain, periodic) if periods else domain
    frac = cell_fraction(frac_domain, positions, d, rot)
    volume = np.concatenate([d**3 * frac, np.zeros(ghost_master.size)])
    frac_all = np.concatenate([frac, frac[ghost_master]])
    bond_weight = bond_weights(frac_domain, indptr, neighbours, frac_all, all_pos, d, rot)
    if jitter:
        jitter = require_range("lattice.jitter", jitter, 0.0, 0.3, lo_open=False, hi_open=False)
        rng = np.random.default_rng(seed)
        move = rng.uniform(-jitter * d, jitter * d, size=(n, 3))
        if not periods:
            # faces stay flat: a particle whose cell is cut moves only along the faces it lies on
            lo_, hi_ = domain.bounds
            on_face = (np.abs(positions - lo_) < 1e-9 * d) | (np.abs(positions - hi_) < 1e-9 * d)
            move[on_face] = 0.0
        positions = positions + move
        all_pos = np.concatenate([positions, positions[ghost_master] + (all_pos[n:] - all_pos[ghost_master])])
    gid = np.concatenate([np.arange(n, dtype=np.int64), ghost_master])
    return Lattice(
        positions=all_pos,
        volume=volume,
        grid_index=all_ijk,
        indptr=indptr,
        neighbours=neighbours,
        bond_weight=bond_weight,
        diameter=d,
        rotation=rot,
        global_id=gid,
        n_owned=n,
        ghost_master=ghost_master,
        n_core=n_core,
    )


def _candidates(domain, d: float, rot: np.ndarray, origin, imin, imax, periodic, stride=(1, 1, 1)):
    """The lattice nodes imin..imax (every ``stride``-th along each lattice axis) plane k by plane
    k, to keep memory bounded: (ijk (m, 3), whether each falls in ``domain``, half-open [lo, hi)
    along the periodic axes)."""
    hi = domain.bounds[1]
    tol = 1e-9 * d
    gi, gj = np.meshgrid(
        np.arange(imin[0], imax[0] + 1, stride[0]), np.arange(imin[1], imax[1] + 1, stride[1]), indexing="ij"
    )
    for k in range(imin[2], imax[2] + 1, stride[2]):
        ijk = np.stack([gi.ravel(), gj.ravel(), np.full(gi.size, k)], axis=1)
        x = grid_positions(ijk, d, rot, origin)
        keep = domain.contains(x, tol=tol) if _accepts_tol(domain) else domain.contains(x)
        for a in np.flatnonzero(periodic):
            keep &= x[:, a] < hi[a] - tol
        yield ijk, keep


def plane_counts(
    domain, d: float, rotation_deg: float, origin, periodic, axis: int, max_samples: int = 250_000
) -> np.ndarray:
    """(planes,) nodes of :func:`cubic_lattice` in each lattice plane index[axis] = imin..imax,
    counted without building the lattice: the same candidates and ``contains`` test, on every
    s-th node along each other lattice axis (s = ceil(sqrt(grid nodes / max_samples)), at most
    1/32 of the axis' planes), the counts times the strides: exact for grids up to ``max_samples``
    nodes, a domain's point location on about that many points. Nodes a gmsh build prunes
    afterwards (sharp corners) count."""
    rot = rotation_z(rotation_deg)
    lo = domain.bounds[0]
    origin = lo if origin is None else np.asarray(origin, float)
    imin, imax = index_range(domain, d, rot, origin)
    shape = imax - imin + 1
    s = max(1, math.ceil(math.sqrt(float(np.prod(shape)) / max_samples)))
    stride = [1 if b == axis else min(s, max(1, int(shape[b]) // 32)) for b in range(3)]
    counts = np.zeros(int(shape[axis]), np.int64)
    for ijk, keep in _candidates(domain, d, rot, origin, imin, imax, np.asarray(periodic, bool), stride):
        counts += np.bincount(ijk[keep, axis] - imin[axis], minlength=counts.size)
    return counts * int(np.prod(stride))


def lattice_periods(domain, d: float, rot: np.ndarray, periodic) -> list[np.ndarray]:
    """The integer lattice vectors of the domain's periodic sides (:func:`lattice_period` of each)."""
    lo, hi = domain.bounds
    return [
        lattice_period(hi[a] - lo[a], a, d, rot, f"domain.box ({'xyz'[a]} side, periodic)")
        for a in range(3)
        if periodic[a]
    ]


def index_range(domain, d: float, rot: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(imin, imax): the lattice indices (along the lattice axes) of the nodes that can fall in ``domain``."""
    lo, hi = domain.bounds
    corners = np.array(list(itertools.product(*zip(lo, hi))))
    local = (corners - origin) @ rot  # corners in lattice coordinates
    imin = np.floor(local.min(axis=0) / d - 1e-9).astype(np.int64)
    imax = np.ceil(local.max(axis=0) / d + 1e-9).astype(np.int64)
    return imin, imax


def _accepts_tol(domain) -> bool:
    import inspect

    try:
        return "tol" in inspect.signature(domain.contains).parameters
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class CubicLattice:
    """The simple cubic 6+12 lattice, registered as ``cubic`` (group ``dlsm_plugin.lattices``,
    ``[lattice] kind``): :meth:`build` fills a geometry with it (:func:`cubic_lattice`)."""

    name: str = "cubic"

    def build(
        self,
        geometry,
        diameter: float,
        rotation_deg: float = 0.0,
        origin=None,
        periodic=(False, False, False),
        jitter: float = 0.0,
        seed: int = 0,
        window: tuple[int, int, int, int, int] | None = None,
    ) -> Lattice:
        """The lattice filling ``geometry`` (``bounds``, ``contains``); arguments as :func:`cubic_lattice`."""
        return cubic_lattice(
            geometry, diameter, rotation_deg, origin=origin, periodic=periodic, jitter=jitter, seed=seed, window=window
        )


CUBIC = CubicLattice()

__all__ = [
    "CUBIC_OFFSETS",
    "Lattice",
    "CubicLattice",
    "CUBIC",
    "cubic_lattice",
    "fit_matrices",
    "index_range",
    "lattice_periods",
    "rotation_z",
    "morton_keys",
    "morton_order",
    "bond_weights",
    "cell_fraction",
    "lattice_period",
    "periodic_width",
    "plane_counts",
]
