"""The critical central-difference step of a particle region, dt_crit = 2 / sqrt(lambda_max(M^-1 K)),
from a cheap, safe upper bound on lambda_max, checked against a cheap lower bound; an iterative
estimate only where the bound is loose (docs/theory.md, "A cheap, safe bound on the critical step").

* :func:`lambda_bound` / :func:`particle_bounds`: a rigorous upper bound, the largest of
  per-particle values that each use the particle's own rows and its bond neighbours' data
  (masses, weights, fit matrices, strain-energy Hessians) in compiled passes
  (:mod:`dlsm_plugin.regions.kernels`), reweighted in up to :data:`MAX_SWEEPS` sweeps, then a max
  over the owned particles: under MPI each rank takes its own max after halo exchanges of the
  per-particle data, bitwise the serial values.
* :func:`lower_bound`: the largest Rayleigh quotient of the lattice's alternating modes
  (-1)^(g_a) e_a along its three axes (three force evaluations): lambda_lower <= lambda_max.
* :func:`critical_step`: slack = lambda_bound / lambda_lower - 1; the bound's step where
  slack <= :data:`SLACK_LIMIT`, else :func:`power_iteration` (Lanczos, power iteration's Krylov
  form) from :func:`power_start`, which may certify the bound, else its estimate x 1.02, never
  above the bound.

Every dot product and norm of the lower bound and the iteration goes through :func:`dot` (a sum
over the owned dofs and :func:`global_sum`), the max of the bound through :func:`global_max`: on
one rank the identity, under MPI an allreduce. Ghost dofs are held.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.heap import trim
from dlsm_plugin.joints.pairs import linear_joints
from dlsm_plugin.ranks import SERIAL, Ranks

log = logging.getLogger(__name__)

#: the bound's step is used when lambda_bound / lambda_lower - 1 is at most this: the step is then
#: at most 1 - 1/sqrt(1.1) = 4.7 % below the critical one (power iteration's own 2 % margin on
#: lambda costs 1 %), and a model of 2e6 particles saves the ~200 force evaluations of power iteration
SLACK_LIMIT = 0.10
#: power iteration approaches lambda_max from below; its estimate is raised by this factor
POWER_MARGIN = 1.02
#: exponent of the bound's per-particle values in power iteration's start (:func:`power_start`)
START_POWER = 8
#: power iteration's convergence test looks back this many iterations
WINDOW = 10
#: at most this many reweighting sweeps of the bound (each one pass over the particles)
MAX_SWEEPS = 16
#: a sweep multiplies each weight by (R_p / max R)^SWEEP_POWER: 2 is about two plain
#: (Collatz-Wielandt) steps in one, 3 oscillates (docs/theory.md, "Weights")
SWEEP_POWER = 2
#: a sweep leaves the weight of a particle whose bound is within this of the bulk's (the median)
#: as it is, and recomputes the bounds only where a weight moved: the bulk's reweighting is a
#: common factor (the bound does not depend on the weights' scale), so this is the full sweep up
#: to this tolerance (the 2.6e5 and 2.05e6 boxes: equal bounds to 7 digits over 9 sweeps, 2-8 %
#: of the 2.05e6 particles recomputed per sweep)
SWEEP_TOLERANCE = 1e-6
#: from this many owned particles on the sweeps are incremental (:data:`SWEEP_TOLERANCE`); below,
#: every weight moves and every bound is recomputed (a sweep of 2e4 particles takes a few ms)
SWEEP_INCREMENTAL_FROM = 20000
#: relative margin on the bound for the rounding of its closed-form 3 x 3 eigenvalues
ROUNDING_MARGIN = 1e-12


@dataclass
class CriticalStep:
    """How a region's critical step was found (``summary.json`` ``critical_step``)."""

    dt: float  # 2 / sqrt(lambda) [s]
    method: str  # "bound" | "power"
    lambda_bound: float  # rigorous upper bound on lambda_max(M^-1 K) [1/s^2] (inf: not available)
    lambda_lower: float  # Rayleigh quotient of the best alternating mode [1/s^2] (<= lambda_max)
    lambda_power: float | None  # power iteration's estimate (before its margin), if it ran [1/s^2]
    slack: float  # lambda_bound / lambda_lower - 1
    seconds: float  # wall time of the estimate [s]
    iterations: int = 0  # power iterations run
    sweeps: int = 0  # reweighting sweeps of the bound

    def summary(self) -> dict:
        """The ``critical_step`` object of summary.json (JSON-safe floats)."""

        def num(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "method": self.method,
            "lambda_bound": num(self.lambda_bound),
            "lambda_lower": num(self.lambda_lower),
            "lambda_power": num(self.lambda_power),
            "slack": num(self.slack),
            "iterations": int(self.iterations),
            "sweeps": int(self.sweeps),
            "seconds": float(self.seconds),
        }


# ------------------------------------------------------------------ reductions (MPI: allreduce)
def global_sum(x: float, ranks: Ranks = SERIAL) -> float:
    """Sum of ``x`` over the ranks (one rank: ``x``)."""
    return float(ranks.sum(x)) if ranks.distributed else x


def global_max(x: float, ranks: Ranks = SERIAL) -> float:
    """Max of ``x`` over the ranks (one rank: ``x``)."""
    return float(ranks.max(x)) if ranks.distributed else x


def owned_dofs(region) -> int:
    """Dofs [0, k) this rank owns (a particle region: 3 n_owned; other regions: all)."""
    return 3 * int(region.n_owned) if hasattr(region, "n_owned") else int(region.n_dof)


def dot(region, a: np.ndarray, b: np.ndarray) -> float:
    """a . b over the owned dofs, summed over the ranks (the one reduction of this module)."""
    k = owned_dofs(region)
    return global_sum(float(np.dot(a[:k], b[:k])), getattr(region, "ranks", SERIAL))


# ------------------------------------------------------------------ the upper bound
def supports_bound(region) -> bool:
    """Whether the bound applies: a particle region whose bond law has the DLSM's energy form
    (normal springs, shear on the fitted strains, volumetric and one-sided terms: the built-in
    ``dlsm`` and ``central`` laws). Other laws get power iteration."""
    from dlsm_plugin.bonds.central import CentralLaw
    from dlsm_plugin.bonds.dlsm import DLSMLaw

    return hasattr(region, "lattice") and isinstance(getattr(region, "law", None), (DLSMLaw, CentralLaw))


def _grouped(owner: np.ndarray, n: int, *arrays):
    """(ptr (n+1,), arrays sorted by owner): a short list as CSR rows per particle."""
    owner = np.asarray(owner, np.int64)
    order = np.argsort(owner, kind="stable")
    ptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(owner, minlength=n), out=ptr[1:])
    return (ptr,) + tuple(np.ascontiguousarray(np.asarray(a, np.float64)[order]) for a in arrays)


def initial_weights(region, inv_m: np.ndarray) -> np.ndarray:
    """(n,) the first weights w_q of the Cauchy-Schwarz splits: the particle's spring stiffness
    sum_j kn_j over its mass (0 where every dof is held). Equal across the faces, edges and bulk
    of a box with the boundary weights, so its bound there is the bulk's 12 kn / m."""
    from dlsm_plugin.lattice.kernels import row_sums

    rho = row_sums(np.asarray(region.indptr, np.int64), np.asarray(region.kn))  # (float32 kn: exact in the f64 sum)
    if region.pairs.i.size:
        np.add.at(rho, region.pairs.i, np.asarray(region.pairs.kn) + 2.0 * np.asarray(region.pairs.ks))
    w = np.where(inv_m > 0, np.maximum(rho, 1e-300) * inv_m, 0.0)
    region._halo(w)
    return w


def particle_bounds(region, sweeps: int = 0, target: float = 0.0) -> tuple[np.ndarray, int]:
    """((n_owned,) per-particle bounds lambda_max(D_p) / m_p [1/s^2], sweeps run): the max of
    the array bounds lambda_max(M^-1 K) on the free dofs from above (docs/theory.md).

    Any positive weights give a valid bound; up to ``sweeps`` times the weights are multiplied by
    (each particle's bound / the max)^:data:`SWEEP_POWER` (a Collatz-Wielandt step, squared: weight
    moves to where the bound is high) and the bound recomputed, keeping the lowest max; once the
    max falls by less than 0.2 % in a sweep the sweeps go on from the best weights with plain
    steps (power 1), and stop when one of those falls by less than 0.2 %, or the max is at most
    ``target``. From :data:`SWEEP_INCREMENTAL_FROM` particles on, a sweep moves only the weights of
    particles whose bound is off the bulk's by more than :data:`SWEEP_TOLERANCE` and recomputes
    the bounds that read them (:func:`_reached`). Each sweep needs the neighbours' new weights
    (one halo).
    """
    from dlsm_plugin.regions import kernels

    if getattr(region, "window_bounds", None) is not None:  # an MPI rank's part: made on its window
        return region.window_bounds, 0
    n, no = region.n_particles, region.n_owned
    free3 = np.ascontiguousarray(~np.asarray(region.fixed, bool).reshape(-1, 3))
    m = np.asarray(region.mass3, np.float64)
    inv_m = np.zeros(n)
    live = (free3[:no, 0] | free3[:no, 1] | free3[:no, 2]) & (m[:no] > 0.0)
    inv_m[:no][live] = 1.0 / m[:no][live]
    region._halo(inv_m)  # a ghost is its master (another rank's particle under MPI)
    X = np.ascontiguousarray(region.X, np.float64)
    indptr = np.asarray(region.indptr, np.int64)
    nbr = np.asarray(region.nbr)
    one_i, one_kappa, one_dx = region.one_sided
    op, okappa, odx = _grouped(one_i, n, one_kappa, one_dx)
    cv = np.ascontiguousarray(np.asarray(region.vol_stiffness, np.float64))
    pr = region.pairs
    pp, pj, pn, pkn, pks = _grouped(pr.i, n, pr.j, pr.normal, pr.kn, pr.ks)
    pj = pj.astype(np.int64)
    pn = pn.reshape(-1, 3)
    Ainv = np.empty((n, 6))
    from dlsm_plugin.bonds.dlsm.kernels import inverse_fit_matrices
    from dlsm_plugin.lattice.kernels import row_counts

    inverse_fit_matrices(X, indptr, nbr, Ainv)  # the force's fits (ghost rows: nan, then the halo)
    region._halo(Ainv)
    # a row of C (36 floats) only for the owned particles with a positive strain term (the
    # hybrid's paper bulk at nu > 0.25 has none); a ghost reads its master's row
    pos = (cv[:no] > 0) | (row_counts(indptr, np.asarray(region.ks) > 0)[:no] > 0)
    pos |= np.diff(_grouped(np.asarray(one_i)[np.asarray(one_kappa) > 0], n)[0])[:no] > 0
    crow = np.full(n, -1, np.int64)
    crow[:no][pos] = np.arange(int(pos.sum()))
    region._halo(crow)
    C = np.empty((int(pos.sum()), 36))
    has = np.empty(n)
    kernels.star_terms(X, indptr, nbr, region.ks, cv, op, okappa, odx.reshape(-1, 3), Ainv, crow, C, has, no)
    region._halo(has)  # pass-1 flags of the ghosts: their masters' (the halo exchange)
    w = initial_weights(region, inv_m)
    S = np.zeros(n)
    args = (X, indptr, nbr, region.kn, pp, pj, pn, pkn, pks, inv_m, w, free3, Ainv, crow, C, S)
    every = np.arange(no, dtype=np.int64)
    kernels.piece_sums(X, indptr, nbr, Ainv, w, has, every, S)
    region._halo(S)
    out = np.zeros(no)
    kernels.particle_bounds(*args, every, out)
    top = global_max(float(out.max()) if no else 0.0)
    best, best_max, done = out.copy(), top, 0
    if not sweeps or not no:
        return best, done
    best_w = w.copy()
    power = SWEEP_POWER
    live = inv_m[:no] > 0
    bulk = float(np.median(out[live])) if live.any() else 0.0
    bulk = bulk if bulk > 0 else top
    incremental = no >= SWEEP_INCREMENTAL_FROM
    full = not incremental
    off = np.zeros(no, bool)  # incremental: a bound off the bulk's (a function of the bound alone)
    b_idx = every
    for k in range(1, sweeps + 1):
        if top <= target:
            break
        # (scaled: the bound does not depend on the weights' scale; a free particle keeps w > 0)
        if incremental:  # relative to the bulk's bound: one within SWEEP_TOLERANCE of it keeps its w
            b = out[b_idx]  # the bounds recomputed last (all at first): where off can change
            off[b_idx] = live[b_idx] & (np.abs(np.maximum(b, 1e-12 * top) / bulk - 1.0) > SWEEP_TOLERANCE)
            moved = np.flatnonzero(off)
            w[moved] *= (np.maximum(out[moved], 1e-12 * top) / bulk) ** power
        else:
            w[:no] *= np.where(live, np.maximum(out / top, 1e-12) ** power, 0.0)
        region._halo(w)
        s_idx, b_idx = (every, every) if full else _reached(region, indptr, nbr, moved)
        full = not incremental
        kernels.piece_sums(X, indptr, nbr, Ainv, w, has, s_idx, S)
        region._halo(S)
        kernels.particle_bounds(*args, b_idx, out)
        trim()  # this sweep's index lists
        top = global_max(float(out.max()))
        done = k
        improved = top < best_max * (1.0 - 2e-3)
        if top < best_max:
            best[:], best_max, best_w[:] = out, top, w
        if not improved:
            if power == 1:
                break
            # the squared step overshot (or stalled): plain steps on from the best weights (whose
            # weight sums S are recomputed with the next bounds, everywhere)
            power, top, full = 1, best_max, True
            w[:], out[:] = best_w, best
            b_idx = every
    return best, done


def _reached(region, indptr, nbr, moved: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(owned particles whose weight sum S reads a moved weight, owned particles whose bound reads
    a moved weight or such an S; ``moved``: indices of owned particles): where a sweep recomputes
    S and the bound; every other value is that of the weights before it, exactly."""
    from dlsm_plugin.regions.kernels import spread

    nl = int(region.n_local)
    gm = np.asarray(region.ghost_master, np.int64)
    reads_w = np.zeros(nl, np.bool_)
    spread(indptr, nbr, gm, nl, np.asarray(moved, np.int64), reads_w)
    reads_s = np.zeros(nl, np.bool_)
    spread(indptr, nbr, gm, nl, np.flatnonzero(reads_w), reads_s)
    no = region.n_owned
    return np.flatnonzero(reads_w[:no]), np.flatnonzero(reads_s[:no])


def lambda_bound(region, sweeps: int = 0, target: float = 0.0) -> float:
    """A rigorous upper bound on lambda_max(M^-1 K) [1/s^2] (the max of :func:`particle_bounds`)."""
    b, _ = particle_bounds(region, sweeps, target)
    return global_max(float(b.max()) if b.size else 0.0, getattr(region, "ranks", SERIAL)) * (1.0 + ROUNDING_MARGIN)


# ------------------------------------------------------------------ lower bound and power iteration
def free_mask(region) -> np.ndarray:
    """(n_dof,) dofs that move: not held and with mass."""
    return ~np.asarray(region.fixed, bool) & (np.asarray(region.mass) > 0)


def rayleigh(region, u: np.ndarray) -> float:
    """u.K u / u.M u over the free dofs [1/s^2] (a lower bound on lambda_max for any u != 0)."""
    x = np.where(free_mask(region), u, 0.0)
    f = np.zeros(region.n_dof)
    with linear_joints(region):
        region.internal_force(x.copy(), f)
    den = dot(region, x, region.mass * x)
    return -dot(region, x, f) / den if den > 0 else 0.0


def alternating_modes(region):
    """The lattice's alternating modes u_p = (-1)^(g_a) r_a (g the grid index, r_a the lattice axis
    a in global axes), a = 0, 1, 2, one at a time: the top of the regular lattice's spectrum
    (12 kn / m for the paper's springs). Deterministic per particle."""
    lat = region.lattice
    g = np.asarray(lat.grid_index, np.int64)
    rot = np.asarray(lat.rotation, np.float64)
    for a in range(3):
        odd = (g[:, a] & 1).astype(bool)[:, None]
        yield np.where(odd, -rot[:, a][None, :], rot[:, a][None, :]).ravel()  # (+-1) r_a, exactly


def lower_bound(region) -> tuple[float, np.ndarray | None]:
    """(the largest Rayleigh quotient of :func:`alternating_modes`, that mode); (0, None) for a
    region without a lattice."""
    if not hasattr(region, "lattice"):
        return 0.0, None
    best, mode = 0.0, None
    for u in alternating_modes(region):
        r = rayleigh(region, u)
        if mode is None or r > best:
            best, mode = r, u
    return best, mode


def grid_keys(lattice) -> np.ndarray:
    """(n,) uint64 keys of the particles that no partition changes: a hash of the lattice index
    (i, j, k) (the global ids are numbered rank by rank under MPI, in the build's order on one)."""
    from dlsm_plugin.bonds.dlsm.hashing import mix64

    g = np.asarray(lattice.grid_index, np.int64).astype(np.uint64)  # (wrapping: negative indices too)
    with np.errstate(over="ignore"):
        h = mix64(g[:, 0], np.uint64(0x6A1D0001))
        h = mix64(h ^ g[:, 1], np.uint64(0x6A1D0002))
        return mix64(h ^ g[:, 2], np.uint64(0x6A1D0003))


def hashed_noise(region, seed: int = 0, any_ranks: bool = False) -> np.ndarray:
    """(n_dof,) deterministic values in [-1, 1) per dof: a hash of the region's ``dof_keys()``
    where it has them (an FE region: its nodes' positions; a coupled one: both parts' keys), else
    of the particle's global id (a lattice region; ``any_ranks``: of its lattice index,
    :func:`grid_keys`, the same on any number of ranks) or of the dof index."""
    from dlsm_plugin.bonds.dlsm.hashing import mix64

    if hasattr(region, "dof_keys"):
        key = np.asarray(region.dof_keys(), np.uint64)
    elif any_ranks and hasattr(region, "lattice"):
        gk = grid_keys(region.lattice)
        with np.errstate(over="ignore"):
            key = np.repeat(gk, 3) * np.uint64(3) + np.tile(np.arange(3, dtype=np.uint64), gk.size)
    elif hasattr(region, "lattice"):
        gid = np.asarray(region.lattice.global_id, np.int64)
        key = (np.repeat(gid, 3) * 3 + np.tile(np.arange(3), gid.size)).astype(np.uint64)
    else:
        key = np.arange(region.n_dof, dtype=np.uint64)
    with np.errstate(over="ignore"):
        h = mix64(key, np.uint64(0x5EED0000 + int(seed)))
    return (h >> np.uint64(11)).astype(np.float64) * (2.0 / 2.0**53) - 1.0


def power_iteration(
    region,
    start: np.ndarray | None = None,
    iterations: int = 200,
    rtol: float = 1e-4,
    seed: int = 0,
    stop_at: float = math.inf,
) -> tuple[float, int]:
    """(lambda, iterations run): the largest Ritz value of the Lanczos recursion (power iteration's
    Krylov form: the same one force evaluation per iteration, three vectors, no
    reorthogonalization) on B = M^-1/2 K M^-1/2 on the free dofs, from the displacement ``start``
    (default: :func:`power_start`). No margin added; every Ritz value is a lower bound on lambda_max.

    Plain power iteration needs ~1/gap iterations where Lanczos needs ~1/sqrt(gap): a finite
    model's top mode is often localized a few per cent above a dense bulk band, where power
    iteration's quotient rises too slowly for any stopping test (a 2.6e5-particle box stopped 5 %
    low). Stops when the Ritz residual beta_k |s_k| is below ``rtol`` x the Ritz value, or the
    Ritz value reaches ``stop_at``.
    """
    from scipy.linalg import eigh_tridiagonal

    free = free_mask(region)
    s = np.zeros(region.n_dof)
    s[free] = 1.0 / np.sqrt(region.mass[free])
    if start is None:
        bounds = particle_bounds(region)[0] if supports_bound(region) else None
        start = power_start(region, lower_bound(region)[1], bounds, seed)
    q = np.where(free, start / np.where(free, s, 1.0), 0.0)  # displacement -> B's coordinates (M^1/2 u)
    q /= math.sqrt(dot(region, q, q))
    q_old = np.zeros(region.n_dof)
    f = np.zeros(region.n_dof)
    alpha: list[float] = []
    beta: list[float] = []
    lam, k, b = 0.0, 0, 0.0
    for k in range(1, iterations + 1):
        with linear_joints(region):
            region.internal_force(s * q, f)
        w = np.where(free, -s * f, 0.0)  # B q
        a = dot(region, q, w)
        w -= a * q + b * q_old
        b = math.sqrt(max(dot(region, w, w), 0.0))
        alpha.append(a)
        if k == 1:
            lam, tail = a, 1.0
        else:
            ev, vec = eigh_tridiagonal(np.array(alpha), np.array(beta), select="i", select_range=(k - 1, k - 1))
            lam, tail = float(ev[0]), float(vec[-1, 0])
        if b == 0.0 or lam >= stop_at or (k > 2 and b * abs(tail) < rtol * abs(lam)):
            break
        beta.append(b)
        q_old, q = q, w / b
    return lam, k


def power_start(
    region, mode: np.ndarray | None, bounds: np.ndarray | None, seed: int = 0, any_ranks: bool = False
) -> np.ndarray:
    """The start of power iteration: (the best alternating mode + :func:`hashed_noise`) times
    (R_p / max R)^:data:`START_POWER` per particle, R_p the bound's per-particle values. The top
    mode of a finite model is often localized (edges, corners, a face layer) a few per cent above
    the bulk band; from the bulk mode alone its quotient rises too slowly to be seen (a 2.6e5
    particle box stopped 5 % low); weighted, it starts where the bound says the high frequencies
    are. Deterministic per particle (``any_ranks``: by lattice index, :func:`hashed_noise`)."""
    x = hashed_noise(region, seed, any_ranks) + (0.0 if mode is None else mode)
    if bounds is not None:
        # the max over every rank's particles (under MPI a rank's own max would scale its part alone)
        top = global_max(float(bounds.max()) if bounds.size else 0.0, getattr(region, "ranks", SERIAL))
        if top > 0:
            r = np.zeros(region.n_dof // 3)
            r[: bounds.size] = (bounds / top) ** START_POWER
            x *= np.repeat(r, 3)
    return x


def critical_step(
    region,
    slack_limit: float = SLACK_LIMIT,
    iterations: int = 200,
    rtol: float = 1e-4,
    seed: int = 0,
    any_ranks: bool = False,
) -> CriticalStep:
    """The region's critical step and how it was found (module docstring): the bound where it is
    within ``slack_limit`` of the alternating modes' Rayleigh quotient (the bound reweighted up to
    :data:`MAX_SWEEPS` times until it is); else power iteration from the best mode, which stops
    as soon as its quotient certifies the bound (method "bound") or at convergence (method
    "power": ``POWER_MARGIN`` x its estimate, never above the bound). Joints with state count at
    their stiffest tangents (:func:`dlsm_plugin.joints.pairs.linear_joints`).

    ``any_ranks``: the step that any number of MPI ranks finds, to round-off: the bound of the
    initial weights alone (no sweeps: what every rank's window makes, :func:`particle_bounds`) and
    Lanczos from a start keyed by lattice index (:func:`grid_keys`), its dot products summed over
    the ranks. The coupled model's particle part uses it."""
    with linear_joints(region):
        return _critical_step(region, slack_limit, iterations, rtol, seed, any_ranks)


def _critical_step(
    region, slack_limit: float, iterations: int, rtol: float, seed: int, any_ranks: bool
) -> CriticalStep:
    t0 = time.perf_counter()
    lam_l, mode = lower_bound(region)
    trim()  # the modes' forces (a plan built on the way: its work)
    sweeps = 0
    lam_b = math.inf
    b = None
    if supports_bound(region):
        b, sweeps = particle_bounds(region, 0 if any_ranks else MAX_SWEEPS, (1.0 + slack_limit) * lam_l)
        lam_b = global_max(float(b.max()) if b.size else 0.0, getattr(region, "ranks", SERIAL)) * (
            1.0 + ROUNDING_MARGIN
        )
    if lam_l > lam_b:
        log.warning("critical step: Rayleigh quotient %.6g above the bound %.6g; using power iteration", lam_l, lam_b)
        lam_b = math.inf
    lam_p, its = None, 0
    method, lam = "bound", lam_b
    if not lam_b <= (1.0 + slack_limit) * lam_l:
        lam_p, its = power_iteration(
            region,
            power_start(region, mode, b, seed, any_ranks),
            iterations,
            rtol,
            seed,
            stop_at=lam_b / (1.0 + slack_limit),
        )
        lam_l = max(lam_l, lam_p)
        if not lam_b <= (1.0 + slack_limit) * lam_l:
            method, lam = "power", min(lam_b, POWER_MARGIN * lam_l)
    slack = lam_b / lam_l - 1.0 if lam_l > 0 else math.inf
    dt = 2.0 / math.sqrt(lam) if lam > 0 else math.inf
    return CriticalStep(dt, method, lam_b, lam_l, lam_p, slack, time.perf_counter() - t0, its, sweeps)


def summary_of(region) -> dict | None:
    """The ``critical_step`` object of a region's last stable_dt() (a coupled region: that of its
    particle part, marked ``"of": "particles"``), or None."""
    cs = getattr(region, "critical_step", None)
    if isinstance(cs, CriticalStep):
        return cs.summary()
    part = getattr(region, "particles", None)
    cs = getattr(part, "critical_step", None)
    if isinstance(cs, CriticalStep):
        return {**cs.summary(), "of": "particles"}
    return None


__all__ = [
    "MAX_SWEEPS",
    "POWER_MARGIN",
    "WINDOW",
    "ROUNDING_MARGIN",
    "SLACK_LIMIT",
    "START_POWER",
    "SWEEP_POWER",
    "SWEEP_INCREMENTAL_FROM",
    "SWEEP_TOLERANCE",
    "CriticalStep",
    "alternating_modes",
    "critical_step",
    "dot",
    "free_mask",
    "global_max",
    "global_sum",
    "grid_keys",
    "hashed_noise",
    "initial_weights",
    "lambda_bound",
    "lower_bound",
    "owned_dofs",
    "particle_bounds",
    "power_iteration",
    "power_start",
    "rayleigh",
    "summary_of",
    "supports_bound",
]
