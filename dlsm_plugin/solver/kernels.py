"""Numba kernels of the time loop: the central-difference update and the bandwidth probe.

Serial loops over an item range [lo, hi) (``_name``), run over all items on
:mod:`dlsm_plugin.workers`' threads by the function of the same name without the underscore;
Numba options from :mod:`dlsm_plugin.bonds.jit`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from dlsm_plugin import workers
from dlsm_plugin.bonds.jit import CHUNK as _CHUNK


@njit(**_CHUNK)
def _central_difference_update(u, v, f, a, b, dt, lo, hi):
    """v = a v + b f; u += dt v (flat arrays; a, b fold mass, dashpot and fixed dofs)."""
    for k in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no wraparound check
        vk = a[k] * v[k] + b[k] * f[k]
        v[k] = vk
        u[k] += dt * vk


def central_difference_update(u, v, f, a, b, dt):
    """v = a v + b f; u += dt v over all dofs (flat arrays)."""
    workers.run_items(
        _central_difference_update, u.shape[0], u, v, f, a, b, dt, min_per_thread=workers.MIN_STREAM_PER_THREAD
    )


@njit(**_CHUNK)
def _stream_triad(a, b, c, s, lo, hi):
    """a = b + s c (the STREAM triad; the bandwidth probe of ``dlsm bench``)."""
    for k in range(np.uint64(lo), np.uint64(hi)):  # unsigned: no wraparound check
        a[k] = b[k] + s * c[k]


def stream_triad(a, b, c, s):
    """a = b + s c over all entries (the bandwidth probe, threaded like the step kernels)."""
    workers.run_items(_stream_triad, a.shape[0], a, b, c, s, min_per_thread=workers.MIN_STREAM_PER_THREAD)


__all__ = ["central_difference_update", "stream_triad"]
