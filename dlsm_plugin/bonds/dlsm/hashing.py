"""64-bit hashes of uint64 words (NumPy only): bond types of the CSR plan, stencil classes, star
signatures of the hybrid's certificate (one word or row in compiled loops: ``setup_kernels``)."""

from __future__ import annotations

import numpy as np

_GOLD = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
#: the per-word multipliers of :func:`hash_words`
WORD_MULTIPLIERS = np.array(
    [0xD6E8FEB86659FD93, 0xA0761D6478BD642F, 0xE7037ED1A0B428DB, 0x8EBC6AF09C88C6E3, 0x589965CC75374CC3], np.uint64
)
_K = list(WORD_MULTIPLIERS)


def mix64(h, x):
    """splitmix64 finaliser of h ^ x (uint64 arrays, wrapping arithmetic)."""
    z = (h ^ x) * _GOLD
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def hash_words(bits, seed):
    """64-bit hash of each row of a (k, 5) uint64 array (multiply-xorshift per word, full mix)."""
    hv = np.full(bits.shape[0], seed, np.uint64)
    for c in range(bits.shape[1]):
        hv ^= bits[:, c]
        hv *= _K[c]
        hv ^= hv >> np.uint64(29)
    return mix64(hv, np.uint64(0))


__all__ = ["WORD_MULTIPLIERS", "hash_words", "mix64"]
