"""The CSR plan: a bond list compiled into the arrays of the fast run kernels (NumPy only).

:func:`plan_csr` turns CSR rows (any order, any lattice) into a :class:`CSRPlan`: a bond-type
table, pair slots and runs of equal rows (see :mod:`dlsm_plugin.bonds.dlsm.kernels` for what they are and
for the kernels); :func:`internal_force_csr` evaluates f = -K u with it. Planning is plain NumPy,
so a cold start compiles only the step kernels (docs/performance.md, "Start-up").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from dlsm_plugin import workers
from dlsm_plugin.bonds.dlsm.hashing import WORD_MULTIPLIERS
from dlsm_plugin.bonds.dlsm.kernels import (
    NSLOT,
    _copy_columns,
    _gather_soa,
    _local_stiffness,
    _rows_force,
    _rows_shear,
    _rows_strain,
    _runs_force,
    _runs_shear,
    _runs_strain,
    _runs_volumetric,
    add_shear_forces,
    gather_soa,
    inverse_fit_matrices,
    shear_stress_pass,
    strain_and_normal_forces,
)
from dlsm_plugin.bonds.dlsm.setup_kernels import hash_row


def _entry_keys(X, nbr, kn, ks, rows, src, q):
    """(k, 5) keys (dx snapped to multiples of q, kn, ks) of caller entries ``src`` of rows ``rows``."""
    key = np.empty((5, src.shape[0]))  # component-major: contiguous columns of the view
    np.subtract(X[nbr[src]], X[rows], out=key[:3].T)
    if q > 0.0:
        np.multiply(np.round(key[:3] / q), q, out=key[:3])
    key[3] = kn[src]
    key[4] = ks[src]
    key[key == 0.0] = 0.0  # -0.0 -> 0.0
    return key.T


@njit(cache=True, inline="always")
def _entry_words(X, i, j, kn_e, ks_e, q, key):  # pragma: no cover - compiled
    """key (5 float64) = the :func:`_entry_keys` words of the entry i -> j: dx snapped to
    multiples of q, kn, ks; -0 as +0."""
    for c in range(3):
        key[c] = X[j, c] - X[i, c]
        if q > 0.0:
            key[c] = np.rint(key[c] / q) * q
    key[3] = kn_e
    key[4] = ks_e
    for c in range(5):
        if key[c] == 0.0:
            key[c] = 0.0


@njit(cache=True, nogil=True)
def _entry_hashes(X, indptr, nbr, kn, ks, perm, pinv, alias, ip, q, K, uh, nb, h, et):  # pragma: no cover - compiled
    """Every plan entry (plan order) by its words' hash (``setup_kernels.hash_row``): with ``uh``
    empty, its plan neighbour into ``nb`` and its hash into ``h``; else its type into ``et`` (the
    hash's index in the sorted unique ``uh``), returning (the last entry of each type, whether a
    second hash agrees within every type). Equal words repeat row after row (a row's k-th entry
    of a lattice), so the last words and hashes of every entry slot are kept.

    The neighbour is ``pinv[alias[j]]``: a folded periodic image j reads its master alias[j], while
    dx stays the image's X_j - X_i."""
    types = uh.shape[0] > 0
    last = np.full(uh.shape[0], -1, np.int64)
    h2_of = np.zeros(uh.shape[0], np.uint64)
    agree = True
    key = np.empty(5)
    w = key.view(np.uint64)
    memo = np.zeros((64, 7), np.uint64)
    known = np.zeros(64, np.bool_)
    for a in range(perm.shape[0]):
        i = perm[a]
        for k in range(ip[a + 1] - ip[a]):
            src = indptr[i] + k
            j = nbr[src]
            e = ip[a] + k
            _entry_words(X, i, j, kn[src], ks[src], q, key)
            m = min(k, 63)
            hit = known[m]
            for c in range(5):
                hit = hit and memo[m, c] == w[c]
            if not hit:
                for c in range(5):
                    memo[m, c] = w[c]
                memo[m, 5] = hash_row(w, np.uint64(0x243F6A8885A308D3), K, False)
                memo[m, 6] = hash_row(w, np.uint64(0x13198A2E03707344), K, True)
                known[m] = True
            if not types:
                nb[e] = pinv[alias[j]]
                h[e] = memo[m, 5]
                continue
            t = np.searchsorted(uh, memo[m, 5])
            et[e] = t
            if last[t] < 0:
                h2_of[t] = memo[m, 6]
            elif memo[m, 6] != h2_of[t]:
                agree = False
            last[t] = e
    return last, agree


def _bond_types(X, indptr, nbr, kn, ks, perm, pinv, alias, ip, q):
    """(plan neighbour index, type id per entry (0-based), unique keys (nt, 5): dx, kn, ks).

    Entries are grouped by a 64-bit hash of their key; a second, independent 64-bit hash must
    agree within every group (a collision of both for two different keys: ~nt^2 2^-128). Two
    passes (hashes, then types): one (nnz,) array of hashes at a time; neighbours and types are
    int32 where the counts allow (the plan's arrays made of them are int64).
    """
    nnz, n = int(ip[-1]), X.shape[0]
    small = np.int32 if max(n, nnz) < 2**31 else np.int64
    args = (X, indptr, nbr, kn, ks, perm, pinv, alias, ip, q, WORD_MULTIPLIERS)
    nb, h, et = np.empty(nnz, small), np.empty(nnz, np.uint64), np.empty(nnz, small)
    _entry_hashes(*args, np.zeros(0, np.uint64), nb, h, et)
    h.sort()
    uh = h[np.concatenate([[True], h[1:] != h[:-1]])] if nnz else h
    del h
    if not nnz:
        return nb, et, np.zeros((0, 5))
    first, agree = _entry_hashes(*args, uh, nb, np.zeros(0, np.uint64), et)  # first: one entry of each type
    if not agree:  # pragma: no cover
        raise RuntimeError("bond-type hash collision")
    a_of = np.searchsorted(ip, first, side="right") - 1
    i_of = perm[a_of]
    rep = _entry_keys(X, nbr, kn, ks, i_of, first + (indptr[i_of] - ip[a_of]), q)
    return nb, et, rep


@njit(cache=True, nogil=True)
def _row_slots(ip, nb, et, opp, slow, P, M, Tt, L):  # pragma: no cover - compiled
    """Pair slots of every row into P, M, Tt, L (n, nslot); marks rows that fit none in ``slow``.

    A bond and its opposite (type opp[t]) share the key min(t, opp t); a row's entries sorted by
    (key, entry) put the two entries of a pair slot side by side, the earlier one owning it.
    Three bonds on one key, a repeated bond vector or more than nslot slots: a fallback row.
    """
    nslot = P.shape[1]
    key = np.empty(64, np.int64)
    loc = np.empty(64, np.int64)
    partner = np.empty(64, np.int64)
    owner = np.empty(64, np.bool_)
    for r in range(ip.shape[0] - 1):
        if slow[r]:
            continue
        e0 = ip[r]
        c = ip[r + 1] - e0
        for k in range(c):  # insertion sort by (key, entry)
            t = et[e0 + k]
            o = opp[t]
            pid = min(t, o) if o >= 0 else t
            m = k
            while m > 0 and key[m - 1] > pid:
                key[m] = key[m - 1]
                loc[m] = loc[m - 1]
                m -= 1
            key[m] = pid
            loc[m] = k
        partner[:c] = -1
        owner[:c] = True
        bad = False
        k = 0
        while k < c:
            g = k
            while g + 1 < c and key[g + 1] == key[k]:
                g += 1
            if g - k >= 2:  # three bonds on one axis: not a slot pattern
                bad = True
            elif g - k == 1:
                a, b = loc[k], loc[k + 1]
                if et[e0 + a] == et[e0 + b]:  # a repeated bond vector
                    bad = True
                partner[a] = b
                owner[b] = False
            k = g + 1
        nsl = 0
        for k in range(c):
            nsl += owner[k]
        if bad or nsl > nslot:
            slow[r] = True
            continue
        rank = 0
        for k in range(c):
            if not owner[k]:
                continue
            P[r, rank] = nb[e0 + k] - r
            if partner[k] >= 0:
                M[r, rank] = nb[e0 + partner[k]] - r
            Tt[r, rank] = et[e0 + k]
            L[r, rank] = partner[k] < 0
            rank += 1


def _build_runs(ip, nb, et, opp, n, nslot):
    """Pair slots of every row, cut into runs of equal consecutive rows.

    A slot is a bond and, if the row has it, its opposite (type ``opp``); the earlier entry of
    the two owns the slot. Rows with more than ``nslot`` slots, more than 64 entries or a
    repeated bond vector go to the fallback list and end runs; rows without entries (periodic
    ghost images, which take their master's values) are in neither.
    Returns (starts, stops, slot +offset, -offset, type, lone flag, fallback rows).
    """
    cnt = np.diff(ip)
    slow = cnt > 64
    # int32 while every row is compared with the next (offsets < n, types < nnz: checked); the
    # runs' slots come out as int64
    small = np.int32 if max(n, int(ip[-1])) < 2**31 else np.int64
    P = np.zeros((n, nslot), small)
    M = np.zeros((n, nslot), small)
    Tt = np.zeros((n, nslot), small)
    L = np.zeros((n, nslot), bool)
    _row_slots(ip, nb, et, opp, slow, P, M, Tt, L)
    fast = ~slow & (cnt > 0)  # rows without bonds (ghost images) are in no run
    same = np.zeros(n, bool)
    if n > 1:
        same[1:] = fast[1:] & fast[:-1]
        for A in (P, M, Tt, L):
            same[1:] &= np.all(A[1:] == A[:-1], axis=1)
    start = fast & ~same
    starts = np.flatnonzero(start)
    run_id = np.cumsum(start) - 1
    lens = np.bincount(run_id[fast], minlength=starts.size)
    stops = starts + lens
    return (
        starts,
        stops,
        P[starts].reshape(-1).astype(np.int64),
        M[starts].reshape(-1).astype(np.int64),
        Tt[starts].reshape(-1).astype(np.int64),
        L[starts].reshape(-1),
        np.flatnonzero(slow),
    )


def _merge_round_off(et, uniq, tol):
    """Bond types whose bond vectors differ by at most ``tol`` per component (equal kn, ks) as one.

    Snapping dx to multiples of q groups a direction into one type only while the round-off of
    X_j - X_i stays below q/2; far from the origin (|X| ~ 1e3 d: the top of a long column) it does
    not, and a bond and its opposite no longer pair (their rows fall back to the scalar kernels).
    Such near-duplicates (and their negatives, so opposite bonds stay exact opposites) take the
    bond vector of the lowest type of their group. A plan without near-duplicates is unchanged.
    Returns (type per entry: ``et`` itself, overwritten where types merge; unique keys).
    """
    nt = uniq.shape[0]
    if nt < 2:
        return et, uniq
    dx = uniq[:, :3]
    big = np.abs(dx) > tol
    first = np.where(big.any(axis=1), np.argmax(big, axis=1), 0)
    sgn = np.where(dx[np.arange(nt), first] < 0.0, -1.0, 1.0)
    canon = dx * sgn[:, None]
    consts = np.ascontiguousarray(uniq[:, 3:]).view(np.uint64).reshape(nt, -1)
    groups = []
    for shift in np.ndindex(2, 2, 2):  # pairs within tol share a cell of one of 8 staggered grids
        cell = np.floor(canon / (4.0 * tol) + 0.5 * np.asarray(shift)).astype(np.int64)
        _, group = np.unique(np.column_stack([cell.view(np.uint64), consts]), axis=0, return_inverse=True)
        groups.append(group.reshape(-1))
    label = np.arange(nt)
    changed = True
    while changed:  # every member of a cell takes the lowest label in it, until none changes
        changed = False
        for group in groups:
            low = np.full(nt, nt, np.int64)
            np.minimum.at(low, group, label)
            new = np.minimum(label, low[group])
            new = new[new]
            if not np.array_equal(new, label):
                label, changed = new, True
    if np.all(label == np.arange(nt)):
        return et, uniq
    keys = uniq.copy()
    keys[:, :3] = canon[label] * sgn[:, None]
    keys[keys == 0.0] = 0.0
    merged, inv = np.unique(keys, axis=0, return_inverse=True)
    np.take(inv.reshape(-1).astype(et.dtype), et, out=et)  # in place: no second (nnz,) array
    return et, merged


def _own_image_slots_out(s_p, s_m, s_t):
    """The slots of passes A and C per run: those whose two partners are both the particle itself
    (the bonds of a one-period column to its own images; empty slots) add exact zeros to the
    strain, the normal and the shear forces, so they are left out, the others keeping their order
    (the same sums); null slots (offset 0, type 0) fill each run's NSLOT.
    Returns (sp, sm, st, slots that count per run)."""
    nr = s_p.shape[0] // NSLOT
    own = ((s_p == 0) & (s_m == 0)).reshape(nr, NSLOT)
    order = np.argsort(own, axis=1, kind="stable")  # the others first, in their order
    take = (order + NSLOT * np.arange(nr)[:, None]).reshape(-1)
    keep = ~own.reshape(-1)[take]
    xp = np.where(keep, s_p[take], 0).astype(np.uint64)
    xm = np.where(keep, s_m[take], 0).astype(np.uint64)
    xt = np.where(keep, s_t[take], 0).astype(np.int64)
    return xp, xm, xt, (~own).sum(axis=1).astype(np.int64)


def _row_fit(ip, et, T, rows, chunk: int = 4096):
    """A = sum dx dx (6) and s = sum dx (3) of each listed internal row (``chunk`` rows at a time:
    each row's sums in its entries' order, whatever the chunk)."""
    k = rows.shape[0]
    A = np.zeros((k, 6))
    S = np.zeros((k, 3))
    for r0 in range(0, k, chunk):
        r = rows[r0 : r0 + chunk]
        lens = ip[r + 1] - ip[r]
        off = np.cumsum(lens) - lens
        idx = np.repeat(ip[r] - off, lens) + np.arange(int(lens.sum()))
        x = T[et[idx], :3]
        prod = np.column_stack(
            [
                x[:, 0] * x[:, 0],
                x[:, 1] * x[:, 1],
                x[:, 2] * x[:, 2],
                x[:, 1] * x[:, 2],
                x[:, 0] * x[:, 2],
                x[:, 0] * x[:, 1],
            ]
        )
        ne = lens > 0
        if ne.any():
            A[r0 : r0 + r.size][ne] = np.add.reduceat(prod, off[ne], axis=0)
            S[r0 : r0 + r.size][ne] = np.add.reduceat(x, off[ne], axis=0)
    return A, S


def _fit_inverse(A):
    """A (k, 6) as (xx,yy,zz,yz,xz,xy) -> A^-1 in the same layout (nan where singular)."""
    a00, a11, a22, a12, a02, a01 = (A[:, c] for c in range(6))
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    with np.errstate(divide="ignore", invalid="ignore"):
        det = np.where(det == 0.0, np.nan, det)
        out = np.stack(
            [
                c00 / det,
                (a00 * a22 - a02 * a02) / det,
                (a00 * a11 - a01 * a01) / det,
                (a01 * a02 - a00 * a12) / det,
                c02 / det,
                c01 / det,
            ],
            axis=1,
        )
    return out


@dataclass
class CSRPlan:
    """Everything the run kernels need, plus the work arrays (see :func:`plan_csr`).

    ``mode`` is "runs" (the fast kernels) or "rows" (irregular packings with too many distinct
    bond vectors: the scalar row kernels on the caller's arrays).
    """

    mode: str
    n: int
    perm: np.ndarray  # (n,) uint64: plan index -> caller index
    pinv: np.ndarray  # (n,) int64: caller index -> plan index
    T: np.ndarray  # (2 nt, 6) bond types; rows nt.. have halved shear constants
    run_start: np.ndarray  # (nr,) int64
    run_stop: np.ndarray  # (nr,) int64 (runs need not tile: fallback rows sit between)
    sp: np.ndarray  # (nr*NSLOT,) uint64
    sm: np.ndarray  # (nr*NSLOT,) uint64
    st: np.ndarray  # (nr*NSLOT,) int64
    mb: np.ndarray  # (nr*NSLOT,) uint64
    sb: np.ndarray  # (nr*NSLOT,) int64
    ra: np.ndarray  # (nr, 6) A^-1 per run
    rz: np.ndarray  # (nr, 3) 2 sum dx per run
    slow_rows: np.ndarray  # (k,) int64 plan indices of the fallback rows
    slow_ip: np.ndarray  # (k+1,) int64
    slow_nb: np.ndarray  # (m,) int64
    slow_et: np.ndarray  # (m,) int64
    slow_ra: np.ndarray  # (k, 6)
    ghost: np.ndarray  # (g,) int64 plan indices of ghost images
    master: np.ndarray  # (g,) int64 plan indices of their masters
    Ainv: np.ndarray  # (n, 6) caller order (nan for rows without a fit: empty/singular)
    U: np.ndarray  # work: (3, m) displacement, plan order ("rows": unused)
    E: np.ndarray  # work: (6, m) strain, plan order ("rows": (n, 6) caller order)
    Q: np.ndarray  # work: (9, m) S A^-1, plan order ("rows": (n, 9))
    F: np.ndarray  # work: (3, m) normal forces, plan order
    rows_args: tuple = ()  # "rows": (X, indptr, nbr, kn, ks)
    run_chunks: workers.Chunks | None = None  # runs split over threads by particle count
    slow_chunks: workers.Chunks | None = None  # fallback rows split over threads
    idle: np.ndarray | None = None  # caller indices of rows without bonds (ghosts): f = 0 there
    CV: np.ndarray | None = None  # volumetric c_i = lambda_v V_i, plan order ("rows": caller order)
    has_shear: bool = True  # some bond has ks != 0 (else pass B is the streaming volumetric one)
    loc_idx: np.ndarray | None = None  # (k,) particles with one-sided shear shares (plan order; "rows": caller)
    loc_C: np.ndarray | None = None  # (k, 36) their S += C eps matrices
    loc_A: np.ndarray | None = None  # (k, 6) their A^-1
    xp: np.ndarray | None = None  # (nr*NSLOT,) uint64: sp of passes A and C, slots to the particle itself left out
    xm: np.ndarray | None = None  # (nr*NSLOT,) uint64: their sm
    xt: np.ndarray | None = None  # (nr*NSLOT,) int64: their st (null slots, type 0, after the rest)
    nx: np.ndarray | None = None  # (nr,) int64: slots of passes A and C that count per run
    n_live: int = -1  # plan rows [0, n_live) are gathered and computed; the folded images follow (-1: n)
    alias: np.ndarray | None = None  # (n,) caller index whose strain each particle shows (folded images: master)

    def __post_init__(self):
        if self.n_live < 0:
            self.n_live = self.n

    @property
    def n_runs(self) -> int:
        return self.run_start.shape[0]

    @property
    def n_fallback(self) -> int:
        return self.slow_rows.shape[0]

    def strain(self, particles=None) -> np.ndarray:
        """(k, 6) strain of the last force evaluation for ``particles`` (caller indices; default all)."""
        idx = np.arange(self.n) if particles is None else np.asarray(particles)
        if self.mode == "rows":
            return self.E[idx]
        if self.alias is not None:  # a folded periodic image shows its master's strain
            idx = self.alias[idx]
        return np.ascontiguousarray(self.E[:, self.pinv[idx]].T)

    def force(self, u: np.ndarray, f: np.ndarray) -> None:
        """f = -K u of the rock bonds (:func:`internal_force_csr`)."""
        internal_force_csr(u, f, self)

    def describe(self) -> dict:
        lens = self.run_stop - self.run_start
        return {
            "mode": self.mode,
            "n": self.n,
            "bond_types": max(0, self.T.shape[0] // 2 - 1),
            "runs": int(lens.size),
            "mean_run": float(lens.mean()) if lens.size else 0.0,
            "fallback_rows": int(self.n_fallback),
            "folded_images": int(self.n - self.n_live),
        }


def soa_stride(n: int) -> int:
    """Row length >= n for (k, n) work arrays whose rows start 64 B apart modulo 4 KiB.

    Rows a multiple of 4 KiB apart (n = 40^3, 2^k, ...) put every component of a particle in
    the same L1 set and make loads alias stores: pass C then runs ~30 % slower.
    """
    return int(n + ((8 - n) % 512))


def lattice_order(grid_index: np.ndarray, n_owned: int | None = None) -> np.ndarray:
    """Permutation (plan index -> particle) putting a lattice in row order along its longest
    axis (x on ties; then z slowest), ghosts last.

    With it each lattice row of a box is one run of the fast kernels (Morton order gives runs
    of one particle: correct, about 4x slower); a column's rows run along it (a 3 x 3 column
    along y: 9 runs of its length instead of runs of one particle across it). The order changes
    no float: a row's sums run in its own slot order.
    """
    gi = np.asarray(grid_index)
    n = gi.shape[0]
    no = n if n_owned is None else int(n_owned)
    ext = np.ptp(gi[:no], axis=0) if no else np.zeros(3, np.int64)
    fast = int(np.argmax(ext))
    slow, mid = (a for a in (2, 1, 0) if a != fast)
    own = np.lexsort((gi[:no, fast], gi[:no, mid], gi[:no, slow]))
    gh = no + np.lexsort((gi[no:, fast], gi[no:, mid], gi[no:, slow]))
    return np.concatenate([own, gh]).astype(np.int64)


def _rows_plan(X, indptr, nbr, kn, ks, cv, ghost, master) -> CSRPlan:
    n = X.shape[0]
    z = np.zeros(0, np.int64)
    zu = np.zeros(0, np.uint64)
    nbr32 = np.ascontiguousarray(nbr, dtype=np.int32)
    Ainv = np.zeros((n, 6))
    inverse_fit_matrices(X, indptr, nbr32, Ainv)
    if ghost.size:
        Ainv[ghost] = Ainv[master]
    ident = np.arange(n)
    return CSRPlan(
        mode="rows",
        n=n,
        perm=ident.astype(np.uint64),
        pinv=ident,
        T=np.zeros((0, 6)),
        run_start=z,
        run_stop=z,
        sp=zu,
        sm=zu,
        st=z,
        mb=zu,
        sb=z,
        ra=np.zeros((0, 6)),
        rz=np.zeros((0, 3)),
        slow_rows=z,
        slow_ip=np.zeros(1, np.int64),
        slow_nb=z,
        slow_et=z,
        slow_ra=np.zeros((0, 6)),
        ghost=ghost,
        master=master,
        Ainv=Ainv,
        U=np.zeros((0, 0)),
        E=np.zeros((n, 6)),
        Q=np.zeros((n, 9)),
        F=np.zeros((0, 0)),
        rows_args=(X, indptr, nbr32, np.ascontiguousarray(kn), np.ascontiguousarray(ks)),
        CV=np.ascontiguousarray(cv, np.float64),
        has_shear=bool(np.any(ks != 0)),
    )


def plan_csr(
    X,
    indptr,
    nbr,
    kn,
    ks,
    order=None,
    ghost_master=None,
    n_owned=None,
    snap: float = 2.0**-42,
    max_types: int | None = None,
    vol=None,
    one_sided=None,
    fold: bool = True,
    merge: bool = True,
) -> CSRPlan:
    """Compile a CSR bond list into run-kernel arrays.

    Args:
        X: (n, 3) reference positions; indptr (n+1,), nbr (nnz,): CSR rows (caller order);
        kn, ks: (nnz,) bond stiffnesses per entry (as in :func:`strain_and_normal_forces`).
        vol: (n,) volumetric stiffness c_i = lambda_v V_i of each particle [N m] (None: zeros).
        one_sided: (particle (k,), kappa (k,), dx (k, 3)) one-sided shear shares (hybrid formulation).
        order: optional permutation (plan index -> caller index), e.g. :func:`lattice_order`.
        ghost_master, n_owned: ghosts [n_owned, n) (their rows must be empty) and the owned
            particle each one images (-1: none here, e.g. a halo particle of another rank).
        fold: a bond to a ghost with a master becomes a bond to the master with the image's bond
            vector (the types keep X_ghost - X_i), so images take no part in the passes and the
            rows of a periodic column form long runs: the same floats as copying U, E and Q to
            the images (``fold=False``, the path ghosts without a master use: their U is
            gathered from u, their E and Q are left to whoever fills the ghosts).
        merge: bond types whose snapped bond vectors still differ by the positions' round-off
            are one type (:func:`_merge_round_off`; False: the types as snapped, the floats of
            plans before the merge).
        snap: bond vectors are rounded to multiples of ``snap`` x (a power of 2 >= the largest
            |dx| component) before they are grouped into types, so the round-off of rotated or
            offset lattices does not split one direction into many types (0: exact grouping).
        max_types: above this many bond types (irregular packings) the plan falls back to the
            row kernels (default max(4096, nnz/16)).
    The physics is that of the row kernels; A^-1 is refitted from the bond types.
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    n = X.shape[0]
    indptr = np.asarray(indptr, np.int64)
    nbr_in = nbr
    nbr = np.ascontiguousarray(nbr)  # int32 or int64: read as it is (no (nnz,) int64 copy)
    kn = np.ascontiguousarray(kn)
    ks = np.ascontiguousarray(ks)
    cv = np.zeros(n) if vol is None else np.asarray(vol, np.float64)
    nnz = int(indptr[-1])
    ghost_c = np.zeros(0, np.int64)
    master_c = np.zeros(0, np.int64)
    if ghost_master is not None and len(ghost_master):
        gm = np.asarray(ghost_master, np.int64)
        ghost_c = np.arange(int(n_owned), n, dtype=np.int64)[gm >= 0]  # images of local particles
        master_c = gm[gm >= 0]
    folds = fold & (np.diff(indptr)[ghost_c] == 0) if ghost_c.size else np.zeros(0, bool)
    alias = np.arange(n, dtype=np.int64)
    alias[ghost_c[folds]] = master_c[folds]
    perm = np.arange(n, dtype=np.int64) if order is None else np.asarray(order, np.int64)
    if folds.any():  # the folded images last (stable): the passes read the rows before them only
        folded = np.zeros(n, bool)
        folded[ghost_c[folds]] = True
        perm = np.concatenate([perm[~folded[perm]], perm[folded[perm]]])
    n_live = n - int(folds.sum())
    ghost_c, master_c = ghost_c[~folds], master_c[~folds]  # copied between the passes
    pinv = np.empty(n, np.int64)
    pinv[perm] = np.arange(n)
    cnt = np.diff(indptr)[perm]
    ip = np.zeros(n + 1, np.int64)
    np.cumsum(cnt, out=ip[1:])
    q = 0.0
    if snap and nnz:
        k = min(nnz, 1 << 16)
        rows = np.searchsorted(indptr, np.arange(k), side="right") - 1
        lmax = float(np.abs(X[nbr[:k]] - X[rows]).max())
        if lmax > 0:
            q = float(2.0 ** np.ceil(np.log2(lmax)) * snap)
    nb, et, uniq = _bond_types(X, indptr, nbr, kn, ks, perm, pinv, alias, ip, q)
    limit = max(4096, nnz // 16) if max_types is None else int(max_types)
    if merge and q > 0.0 and uniq.shape[0] <= limit:  # types split by the positions' round-off: one type
        et, uniq = _merge_round_off(et, uniq, q + 8.0 * np.finfo(float).eps * float(np.abs(X).max()))
    if uniq.shape[0] > limit:  # the row kernels on the caller's arrays: images copied, not folded
        if ghost_master is not None and len(ghost_master):
            gm = np.asarray(ghost_master, np.int64)
            ghost_c = np.arange(int(n_owned), n, dtype=np.int64)[gm >= 0]
            master_c = gm[gm >= 0]
        return _with_local(_rows_plan(X, indptr, nbr_in, kn, ks, cv, ghost_c, master_c), one_sided)
    et += 1
    nt = uniq.shape[0] + 1
    l2 = np.einsum("ij,ij->i", uniq[:, :3], uniq[:, :3])
    T = np.zeros((2 * nt, 6))
    T[1:nt, 0:3] = uniq[:, 0:3]
    T[1:nt, 3] = uniq[:, 3] / l2
    T[1:nt, 4] = 0.5 * uniq[:, 4]
    T[1:nt, 5] = 0.5 * uniq[:, 4] / l2
    T[nt:, :] = T[:nt, :]
    T[nt:, 4:6] *= 0.5  # a lone bond counted as a pair with itself
    # opposite type (-dx, same constants), -1 if none
    neg = uniq.copy()
    neg[:, :3] *= -1.0
    neg[neg == 0.0] = 0.0
    both, inv = np.unique(np.concatenate([uniq, neg]), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    rev = np.full(both.shape[0], -1, np.int64)
    rev[inv[: uniq.shape[0]]] = np.arange(uniq.shape[0]) + 1
    opp = np.full(nt, -1, np.int64)
    opp[1:] = rev[inv[uniq.shape[0] :]]

    starts, stops, s_p, s_m, s_t, s_1, slow = _build_runs(ip, nb, et, opp, n, NSLOT)
    sp = s_p.astype(np.uint64)  # two's complement offsets
    sm = s_m.astype(np.uint64)
    xp, xm, xt, nx = _own_image_slots_out(s_p, s_m, s_t)
    sb = np.where(s_1, s_t + nt, s_t)
    mb = np.where(s_1, s_p, s_m).astype(np.uint64)
    A_run, S_run = _row_fit(ip, et, T, starts)
    A_slow, _ = _row_fit(ip, et, T, slow)
    ra = _fit_inverse(A_run)
    slow_ra = _fit_inverse(A_slow)
    rz = 2.0 * S_run
    scnt = ip[slow + 1] - ip[slow]  # fallback rows, compact CSR
    sip = np.zeros(slow.size + 1, np.int64)
    np.cumsum(scnt, out=sip[1:])
    sidx = np.repeat(ip[slow] - sip[:-1], scnt) + np.arange(int(sip[-1]))
    lens = stops - starts  # per-particle A^-1 in caller order
    first = np.cumsum(lens) - lens
    members = np.repeat(starts - first, lens) + np.arange(int(lens.sum()))
    Ainv_plan = np.full((n, 6), np.nan)
    Ainv_plan[members] = np.repeat(ra, lens, axis=0)
    Ainv_plan[slow] = slow_ra
    Ainv = np.empty_like(Ainv_plan)
    Ainv[perm] = Ainv_plan
    if ghost_c.size:
        Ainv[ghost_c] = Ainv[master_c]
    if n_live < n:
        Ainv = Ainv[alias]  # folded images: their master's
    m = soa_stride(n_live)
    CV = np.zeros(m)
    CV[:n_live] = cv[perm[:n_live]]
    plan = CSRPlan(
        mode="runs",
        n=n,
        perm=perm.astype(np.uint64),
        pinv=pinv,
        T=T,
        run_start=starts,
        run_stop=stops,
        sp=sp,
        sm=sm,
        st=s_t,
        mb=mb,
        sb=sb,
        ra=ra,
        rz=rz,
        slow_rows=slow,
        slow_ip=sip,
        slow_nb=nb[sidx].astype(np.int64),
        slow_et=et[sidx].astype(np.int64),
        slow_ra=slow_ra,
        ghost=pinv[ghost_c],
        master=pinv[master_c],
        Ainv=Ainv,
        U=np.zeros((3, m)),
        E=np.zeros((6, m)),
        Q=np.zeros((9, m)),
        F=np.zeros((3, m)),
        run_chunks=workers.Chunks(stops - starts),
        slow_chunks=workers.Chunks(int(slow.size)),
        idle=np.sort(perm[np.diff(ip) == 0]).astype(np.int64),
        CV=CV,
        has_shear=bool(np.any(ks != 0)),
        xp=xp,
        xm=xm,
        xt=xt,
        nx=nx,
        n_live=n_live,
        alias=alias if n_live < n else None,
    )
    del nb, et, sidx, members, Ainv_plan, s_p, s_m, s_t, s_1  # per entry / row work: gone before the shares
    return _with_local(plan, one_sided)


def _with_local(plan: CSRPlan, one_sided) -> CSRPlan:
    """Attach the one-sided shear shares (S_i += C_i eps_i) to a plan."""
    from dlsm_plugin.bonds.dlsm.formulation import one_sided_matrices

    if one_sided is None or len(one_sided[0]) == 0:
        return plan
    parts, C = one_sided_matrices(*one_sided)
    if plan.alias is not None:  # a folded image's Q is its master's: its own share is never read
        live = plan.alias[parts] == parts
        parts, C = parts[live], C[live]
        if parts.size == 0:
            return plan
    plan.loc_A = np.ascontiguousarray(plan.Ainv[parts])
    plan.loc_idx = parts if plan.mode == "rows" else plan.pinv[parts].astype(np.int64)
    plan.loc_C = np.ascontiguousarray(C)
    return plan


def plan_region(region, order: str | np.ndarray | None = "lattice", **kw) -> CSRPlan:
    """:func:`plan_csr` of a ParticleRegion's rock bonds (joint pair bonds stay separate).

    ``order="lattice"`` runs the kernels in x-fastest lattice order (:func:`lattice_order` of the
    lattice's grid index), whatever order the region stores its particles in.
    """
    if isinstance(order, str):
        if order != "lattice":
            raise ValueError(f"order must be 'lattice', None or a permutation, not {order!r}")
        order = lattice_order(region.lattice.grid_index, getattr(region, "n_local", getattr(region, "n_owned", None)))
    return plan_csr(
        region.X,
        region.indptr,
        region.nbr,
        region.kn,
        region.ks,
        order=order,
        vol=getattr(region, "vol_stiffness", None),
        one_sided=getattr(region, "one_sided", None),
        ghost_master=getattr(region, "ghost_master", None),
        n_owned=getattr(region, "n_local", getattr(region, "n_owned", None)),
        **kw,
    )


def internal_force_csr(u: np.ndarray, f: np.ndarray, plan: CSRPlan) -> None:
    """f = -K u of the rock bonds (flat (3n,) or (n, 3) arrays, caller order), one call.

    Ghost images get their master's displacement, strain and Q (folded: read in its place);
    f of ghosts is zero.
    The strain of this evaluation stays in the plan (see :meth:`CSRPlan.strain`).
    """
    u2 = u.reshape(-1, 3)
    f2 = f.reshape(-1, 3)
    p = plan
    if p.mode == "rows":
        X, indptr, nbr, kn, ks = p.rows_args
        if p.ghost.size:
            u2 = u2.copy()
            u2[p.ghost] = u2[p.master]
        strain_and_normal_forces(u2, X, indptr, nbr, kn, p.Ainv, p.E, f2)
        if p.ghost.size:
            p.E[p.ghost] = p.E[p.master]
        shear_stress_pass(p.E, X, indptr, nbr, ks, p.CV, p.Ainv, p.Q)
        if p.loc_idx is not None:
            _local_stiffness(p.E.T, p.loc_idx, p.loc_C, p.loc_A, p.Q.T, 0, p.loc_idx.shape[0])
        if p.ghost.size:
            p.Q[p.ghost] = p.Q[p.master]
        add_shear_forces(p.Q, X, indptr, nbr, f2)
        return
    gather_soa(u2, p.perm[: p.n_live], p.U)
    if p.ghost.size:
        _copy_columns(p.U, p.ghost, p.master, 0, p.ghost.shape[0])
    strain_pass(p)
    if p.ghost.size:
        _copy_columns(p.E, p.ghost, p.master, 0, p.ghost.shape[0])
    shear_pass(p)
    if p.loc_idx is not None:
        _local_stiffness(p.E, p.loc_idx, p.loc_C, p.loc_A, p.Q, 0, p.loc_idx.shape[0])
    if p.ghost.size:
        _copy_columns(p.Q, p.ghost, p.master, 0, p.ghost.shape[0])
    force_pass(p, f2)
    if p.idle is not None and p.idle.size:
        lo, hi = int(p.idle[0]), int(p.idle[-1]) + 1
        if hi - lo == p.idle.size:  # ghosts: the contiguous tail
            f2[lo:hi] = 0.0
        else:
            f2[p.idle] = 0.0


def serial_force_args(p: CSRPlan) -> tuple | None:
    """The arrays :func:`internal_force_serial` reads for a "runs" plan (None for a "rows" plan).

    Taken anew for every run: they are the plan's own arrays (its work arrays included)."""
    if p.mode != "runs":
        return None
    z = np.zeros(0, np.int64)
    if p.loc_idx is None or p.loc_C is None or p.loc_A is None:
        loc: tuple = (z, np.zeros((0, 36)), np.zeros((0, 6)))
    else:
        loc = (p.loc_idx, p.loc_C, p.loc_A)
    idle = z if p.idle is None else p.idle
    return (
        *(p.perm, p.U, p.ghost, p.master, p.run_start, p.run_stop, p.xp, p.xm, p.xt, p.T, p.ra, p.E, p.F),
        *(p.slow_rows, p.slow_ip, p.slow_nb, p.slow_et, p.slow_ra, p.has_shear, p.mb, p.sb, p.CV, p.Q),
        *loc,
        *(p.rz, idle, np.int64(p.n_live), p.sp, p.nx),
    )


@njit(cache=True, nogil=True)
def internal_force_serial(u2, f2, a, zero_idle):
    """:func:`internal_force_csr` of a "runs" plan on the calling thread, callable from compiled code
    (``a``: :func:`serial_force_args`): the same kernels in the same order, so the same floats
    (every kernel writes its own items only, so threads never change a result). ``zero_idle``:
    set f = 0 on the rows without bonds (ghosts); no kernel writes there, so a caller that did
    once may skip it."""
    perm, U, ghost, master, r0, r1, xp, xm, xt, T, ra, E, F = a[:13]
    rows, ip, nb, et, sra, has_shear, mb, sb, CV, Q, lidx, lC, lA, rz, idle, n_live, sp, nx = a[13:]
    zero = np.int64(0)
    ng, nr, ns = ghost.shape[0], r0.shape[0], rows.shape[0]
    _gather_soa(u2, perm, U, zero, n_live)
    if ng:
        _copy_columns(U, ghost, master, zero, ng)
    if nr:
        _runs_strain(U, r0, r1, xp, xm, xt, nx, T, ra, E, F, zero, nr)
    if ns:
        _rows_strain(U, rows, ip, nb, et, T, sra, E, F, zero, ns)
    if ng:
        _copy_columns(E, ghost, master, zero, ng)
    if nr:
        if has_shear:
            _runs_shear(E, r0, r1, sp, mb, sb, T, ra, CV, Q, zero, nr)
        else:
            _runs_volumetric(E, r0, r1, ra, CV, Q, zero, nr)
    if ns:
        _rows_shear(E, rows, ip, nb, et, T, sra, CV, Q, zero, ns)
    if lidx.shape[0]:
        _local_stiffness(E, lidx, lC, lA, Q, zero, lidx.shape[0])
    if ng:
        _copy_columns(Q, ghost, master, zero, ng)
    if nr:
        _runs_force(Q, F, r0, r1, xp, xm, xt, nx, T, rz, perm, f2, zero, nr)
    if ns:
        _rows_force(Q, F, rows, ip, nb, et, T, perm, f2, zero, ns)
    if zero_idle:
        for k in idle:
            f2[k, 0] = 0.0
            f2[k, 1] = 0.0
            f2[k, 2] = 0.0


def strain_pass(p: CSRPlan) -> None:
    """Pass A of a "runs" plan: strain E and normal forces F from U (threads: :mod:`workers`)."""
    assert p.run_chunks is not None and p.slow_chunks is not None  # set for a "runs" plan
    workers.run(_runs_strain, p.run_chunks, p.U, p.run_start, p.run_stop, p.xp, p.xm, p.xt, p.nx, p.T, p.ra, p.E, p.F)
    if p.slow_rows.size:
        workers.run(
            _rows_strain, p.slow_chunks, p.U, p.slow_rows, p.slow_ip, p.slow_nb, p.slow_et, p.T, p.slow_ra, p.E, p.F
        )


def shear_pass(p: CSRPlan) -> None:
    """Pass B of a "runs" plan: Q = S A^-1 from the strain E (streaming when no bond has ks != 0)."""
    assert p.run_chunks is not None and p.slow_chunks is not None  # set for a "runs" plan
    if p.has_shear:
        workers.run(_runs_shear, p.run_chunks, p.E, p.run_start, p.run_stop, p.sp, p.mb, p.sb, p.T, p.ra, p.CV, p.Q)
    else:
        workers.run(_runs_volumetric, p.run_chunks, p.E, p.run_start, p.run_stop, p.ra, p.CV, p.Q)
    if p.slow_rows.size:
        workers.run(
            _rows_shear, p.slow_chunks, p.E, p.slow_rows, p.slow_ip, p.slow_nb, p.slow_et, p.T, p.slow_ra, p.CV, p.Q
        )


def force_pass(p: CSRPlan, f2: np.ndarray) -> None:
    """Pass C of a "runs" plan: f (n, 3), caller order, from F and Q."""
    assert p.run_chunks is not None and p.slow_chunks is not None  # set for a "runs" plan
    workers.run(
        _runs_force, p.run_chunks, p.Q, p.F, p.run_start, p.run_stop, p.xp, p.xm, p.xt, p.nx, p.T, p.rz, p.perm, f2
    )
    if p.slow_rows.size:
        workers.run(_rows_force, p.slow_chunks, p.Q, p.F, p.slow_rows, p.slow_ip, p.slow_nb, p.slow_et, p.T, p.perm, f2)


__all__ = [
    "CSRPlan",
    "force_pass",
    "internal_force_csr",
    "internal_force_serial",
    "lattice_order",
    "plan_csr",
    "plan_region",
    "serial_force_args",
    "shear_pass",
    "soa_stride",
    "strain_pass",
]
