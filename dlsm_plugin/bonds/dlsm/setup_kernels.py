"""Compiled loops of the DLSM set-up (Numba, ``cache=True``, no fastmath): the hashes of one word
or row (:mod:`~dlsm_plugin.bonds.dlsm.hashing`), the star signatures and bond look-ups of the
hybrid's certificate (:mod:`~dlsm_plugin.bonds.dlsm.certificates`), the per-entry constants of the
formulation (:mod:`~dlsm_plugin.bonds.dlsm.formulation`).

Each loop does the floating-point operations of the NumPy code it replaced, in the same order, so
constants and plans are bit-identical; the loops over particles run over chunks on the kernel
threads (:mod:`dlsm_plugin.workers`: a particle's result never depends on the chunk). Imported
only when a region is built (reading a scene loads no Numba).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dlsm_plugin import workers


@njit(cache=True, nogil=True)
def mix64_word(h, x):  # pragma: no cover - compiled
    """``hashing.mix64`` of one uint64 word."""
    z = (h ^ x) * np.uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@njit(cache=True, nogil=True)
def hash_row(w, seed, K, reverse):  # pragma: no cover - compiled
    """``hashing.hash_words`` of one row ``w`` of uint64 words (``K``: ``hashing.WORD_MULTIPLIERS``;
    ``reverse``: the row read last word first, as ``hash_words(bits[:, ::-1], seed)``)."""
    hv = seed
    m = w.shape[0]
    for c in range(m):
        hv ^= w[m - 1 - c] if reverse else w[c]
        hv *= K[c]
        hv ^= hv >> np.uint64(29)
    return mix64_word(hv, np.uint64(0))


@njit(cache=True, nogil=True)
def _star_signatures(centres, ip, nb, codes, w, held, kn_v, ks, mult, out, lo, hi):  # pragma: no cover - compiled
    """For stars [lo, hi): two 64-bit hashes of each star's signature: per node (centre, then its rock
    neighbours, -1 padding to 19) its rock row by slot (offset code + 27 w, -1 past its entries,
    -2 for a padding node), then the held flags of the 19 x 3 dofs, kn_v and ks of the centre;
    each word (float64 bits, -0 as +0) mixed with its multiplier, the words summed."""
    nodes = np.empty(19, np.int64)
    sig = np.empty(mult.shape[1], np.float64)
    bits = sig.view(np.uint64)
    for c in range(lo, hi):
        cs = centres[c]
        nodes[:] = -1
        nodes[0] = cs
        for s in range(min(ip[cs + 1] - ip[cs], 18)):
            nodes[s + 1] = nb[ip[cs] + s]
        for a in range(19):
            v = nodes[a]
            for s in range(18):
                if v < 0:
                    sig[18 * a + s] = -2.0
                elif s < ip[v + 1] - ip[v]:
                    e = ip[v] + s
                    sig[18 * a + s] = np.float64(codes[e]) + 27.0 * w[e]
                else:
                    sig[18 * a + s] = -1.0
            for q in range(3):
                sig[342 + 3 * a + q] = 1.0 if v >= 0 and held[3 * v + q] else 0.0
        sig[399] = kn_v[cs]
        sig[400] = ks[cs]
        for t in range(sig.shape[0]):
            sig[t] = sig[t] + 0.0
        for r in range(2):
            acc = np.uint64(0)
            for t in range(sig.shape[0]):
                acc += mix64_word(bits[t], mult[r, t])
            out[c, r] = acc


def star_signatures(centres, ip, nb, codes, w, held, kn_v, ks, mult) -> np.ndarray:
    """(k, 2) :func:`_star_signatures` of the stars ``centres`` (threads)."""
    out = np.zeros((centres.shape[0], 2), np.uint64)
    workers.run_items(_star_signatures, centres.shape[0], centres, ip, nb, codes, w, held, kn_v, ks, mult, out)
    return out


@njit(cache=True, nogil=True)
def row_entries(rows, codes_wanted, ip, codes):  # pragma: no cover - compiled
    """Index of the first entry of row ``rows[...]`` (CSR ``ip``) whose offset code is
    ``codes_wanted[...]``, -1 if the row has none (same shapes, 2D)."""
    out = np.full(rows.shape, -1, np.int64)
    for a in range(rows.shape[0]):
        for b in range(rows.shape[1]):
            r, c = rows[a, b], codes_wanted[a, b]
            for e in range(ip[r], ip[r + 1]):
                if codes[e] == c:
                    out[a, b] = e
                    break
    return out


@njit(cache=True, nogil=True)
def _star_depth(indptr, neighbours, keep, c1, material_of, deep, mixed, lo, hi):  # pragma: no cover - compiled
    for i in range(lo, hi):
        bad = False
        other = False
        for e in range(indptr[i], indptr[i + 1]):
            if keep[e]:
                j = neighbours[e]
                o = material_of[j] != material_of[i]
                other = other or o
                bad = bad or o or not c1[j]
        deep[i] = c1[i] and not bad
        mixed[i] = other


def star_depth(indptr, neighbours, keep, c1, material_of) -> tuple[np.ndarray, np.ndarray]:
    """(deep, mixed) per row: complete (``c1``) with every rock neighbour complete and of its own
    material; some rock neighbour of another material (threads)."""
    n = indptr.shape[0] - 1
    deep = np.zeros(n, np.bool_)
    mixed = np.zeros(n, np.bool_)
    workers.run_items(_star_depth, n, indptr, neighbours, keep, c1, material_of, deep, mixed)
    return deep, mixed


@njit(cache=True, nogil=True)
def _entry_constants(
    indptr, ip, neighbours, keep, w, material_of, kn_i, ks_i, paper, kn, ks, one, lo, hi
):  # pragma: no cover
    for i in range(lo, hi):
        k = ip[i]
        for e in range(indptr[i], indptr[i + 1]):
            if not keep[e]:
                continue
            j = neighbours[e]
            a, b = kn_i[i], kn_i[j]
            kn_b = 0.5 * (a + b) if material_of[i] == material_of[j] else 2.0 * a * b / (a + b)
            ks_b = 0.5 * (ks_i[i] + ks_i[j]) if paper[i] and paper[j] else 0.0
            kn[k] = np.float32(w[e] * kn_b)
            ks[k] = np.float32(w[e] * ks_b)
            one[e] = paper[i] and not paper[j] and ks_i[i] != 0.0
            k += 1


def entry_constants(indptr, ip, neighbours, keep, w, material_of, kn_i, ks_i, paper):
    """(kn, ks) float32 per rock entry (CSR order; ``ip``: the rock entries' row pointers) and the
    one-sided flag per lattice entry: kn_b = w (kn_i + kn_j) / 2 (two materials: w 2 kn_i kn_j /
    (kn_i + kn_j)), ks_b = w (ks_i + ks_j) / 2 between two paper particles, else 0; one-sided: i
    paper, j not, ks_i != 0 (threads)."""
    nk = int(ip[-1])
    kn = np.empty(nk, np.float32)
    ks = np.empty(nk, np.float32)
    one = np.zeros(keep.shape[0], np.bool_)
    workers.run_items(
        _entry_constants,
        indptr.shape[0] - 1,
        indptr,
        ip,
        neighbours,
        keep,
        w,
        material_of,
        kn_i,
        ks_i,
        paper,
        kn,
        ks,
        one,
    )
    return kn, ks, one


@njit(cache=True, nogil=True)
def _stencil_class_keys(
    gi0, ext, code, sv, order, indptr, nbr, kn, ks, K, seed1, seed2, h, h2, flag, lo, hi
):  # pragma: no cover
    w = np.empty(3, np.uint64)
    f = np.empty(2, np.float64)
    fb = f.view(np.uint64)
    seen = np.zeros(18, np.bool_)
    s = np.empty(3, np.int64)
    # the last words hashed per direction and their hashes (rows of one class repeat them)
    memo = np.zeros((18, 4), np.uint64)
    known = np.zeros(18, np.bool_)
    for p in range(lo, hi):
        for a in range(3):
            s[a] = (gi0[p, a] > 0) + (gi0[p, a] < ext[a] - 1)
        inside = s[0] + s[1] + s[2] + s[0] * s[1] + s[0] * s[2] + s[1] * s[2]
        cnt = indptr[p + 1] - indptr[p]
        flag[p] = cnt != inside
        seen[:] = False
        acc = np.uint64(0)
        acc2 = np.uint64(0)
        for e in range(indptr[p], indptr[p + 1]):
            diff = code[nbr[e]] - code[p]
            k = -1
            for t in range(sv.shape[0]):
                if sv[t] == diff:
                    k = order[t]
                    break
            if k < 0 or seen[k]:
                flag[p] = 2
                break
            seen[k] = True
            f[0] = np.float64(kn[e])
            f[1] = np.float64(ks[e])
            if np.isnan(f[0]) or np.isnan(f[1]):
                flag[p] = 1
            if not (known[k] and memo[k, 0] == fb[0] and memo[k, 1] == fb[1]):
                w[0] = np.uint64(k)
                w[1] = fb[0]
                w[2] = fb[1]
                memo[k, 0] = fb[0]
                memo[k, 1] = fb[1]
                memo[k, 2] = hash_row(w, seed1, K, False)
                memo[k, 3] = hash_row(w, seed2, K, True)
                known[k] = True
            acc += memo[k, 2]
            acc2 += memo[k, 3]
        h[p] = acc
        h2[p] = acc2


def stencil_class_keys(gi0, ext, code, sv, order, indptr, nbr, kn, ks, K, seed1, seed2):
    """(h, h2, flag) of the stencil plan's classes (``kernels_stencil._class_keys``): per row the
    wrapping sums of ``hash_row`` of its entries' words (direction, kn bits, ks bits as float64;
    h2 the words reversed), and a flag: 1 where it does not bond to exactly its in-box grid
    neighbours or has a NaN stiffness, 2 where an entry is no 6+12 bond (its code difference is
    none of ``sv``) or repeats a direction, else 0 (threads)."""
    n = gi0.shape[0]
    h = np.zeros(n, np.uint64)
    h2 = np.zeros(n, np.uint64)
    flag = np.zeros(n, np.int8)
    workers.run_items(
        _stencil_class_keys, n, gi0, ext, code, sv, order, indptr, nbr, kn, ks, K, seed1, seed2, h, h2, flag
    )
    return h, h2, flag


__all__ = [
    "entry_constants",
    "stencil_class_keys",
    "hash_row",
    "mix64_word",
    "row_entries",
    "star_depth",
    "star_signatures",
]
