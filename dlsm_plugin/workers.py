"""Threads for the step kernels: serial ``nogil`` Numba kernels run over chunks in a thread pool.

Why not ``prange``: a ``parallel=True`` kernel compiles about 3x slower than the same loop
compiled serially (Numba's parfor lowering plus a second LLVM pipeline for the gufunc), which
put the cold start of a run at 10-14 s. The step kernels are therefore serial loops over an
item range ``[lo, hi)`` (runs, particles, dofs or slabs); this module splits the items into one
contiguous chunk per thread, balanced by a per-item cost, and calls the kernel on each chunk in a
pool of Python threads (the kernels release the GIL). Small models run on the calling thread:
below :data:`MIN_ITEMS_PER_THREAD` work items a thread costs more than it saves (and an idle OpenMP
pool spinning on a shared machine cannot slow them down).

The thread count is Numba's (``NUMBA_NUM_THREADS``, ``numba.set_num_threads``), so the usual
Numba setting governs these kernels.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

#: below this much work per extra thread (in cost units: particles of a force pass), stay serial
MIN_ITEMS_PER_THREAD = 4096
#: the same for streaming loops over array entries (a few flops each: the update, the triad)
MIN_STREAM_PER_THREAD = 65536

_pool: ThreadPoolExecutor | None = None
_pool_size = 0
_lock = threading.Lock()


def _forget_pool() -> None:
    """In a forked child the pool's threads do not exist: start a new pool on first use."""
    global _pool, _pool_size, _lock
    _pool, _pool_size, _lock = None, 0, threading.Lock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def n_threads() -> int:
    """Threads the step kernels may use (Numba's current setting)."""
    return max(1, int(numba.get_num_threads()))


def _executor(k: int) -> ThreadPoolExecutor:
    global _pool, _pool_size
    with _lock:
        if _pool is None or _pool_size < k:
            if _pool is not None:
                _pool.shutdown(wait=True)
            _pool = ThreadPoolExecutor(max_workers=k, thread_name_prefix="dlsm-kernel")
            _pool_size = k
        return _pool


def split(cost: np.ndarray | int, k: int) -> np.ndarray:
    """Boundaries (k'+1,) cutting items into k' <= k contiguous chunks of about equal cost.

    ``cost`` is either the number of items (unit cost each) or a per-item cost array.
    """
    if np.isscalar(cost):
        n = int(cost)
        b = np.linspace(0, n, k + 1).round().astype(np.int64)
    else:
        w = np.asarray(cost, np.float64)
        c = np.cumsum(w)
        n = c.shape[0]
        if n == 0:
            return np.zeros(1, np.int64)
        targets = c[-1] * np.arange(1, k) / k
        # cut before the first item whose middle lies past the target (an item goes to the chunk
        # holding most of it: two items of cost 51 and 50 make two chunks, not one)
        b = np.concatenate([[0], np.searchsorted(c - 0.5 * w, targets, side="right"), [n]]).astype(np.int64)
    return np.unique(b)


class Chunks:
    """Chunk boundaries of one item list for the current thread count (recomputed if it changes)."""

    def __init__(self, cost: np.ndarray | int, min_per_thread: int = MIN_ITEMS_PER_THREAD):
        self.cost = cost
        self.total = float(cost if np.isscalar(cost) else np.sum(cost))
        self.min_per_thread = min_per_thread
        self._k = -1
        self._bounds = np.zeros(1, np.int64)

    def bounds(self) -> np.ndarray:
        k = 1 if self.total < 2 * self.min_per_thread else n_threads()
        k = max(1, min(k, int(self.total // self.min_per_thread)))
        if k != self._k:
            self._bounds = split(self.cost, k)
            self._k = k
        return self._bounds


def _launch(kernel: Callable[..., None], b: np.ndarray, args: tuple) -> None:
    """kernel(*args, b[c], b[c+1]) for every chunk c; chunks after the first go to the pool."""
    nchunk = b.shape[0] - 1
    if nchunk < 1:
        return
    if nchunk == 1:
        kernel(*args, int(b[0]), int(b[1]))
        return
    pool = _executor(nchunk - 1)
    futures = [pool.submit(kernel, *args, int(b[c]), int(b[c + 1])) for c in range(1, nchunk)]
    kernel(*args, int(b[0]), int(b[1]))  # the calling thread takes the first chunk
    for fu in futures:
        fu.result()


def run(kernel: Callable[..., None], chunks: Chunks, *args) -> None:
    """kernel(*args, lo, hi) over every chunk of ``chunks``."""
    _launch(kernel, chunks.bounds(), args)


def run_items(kernel, n: int, *args, min_per_thread: int = MIN_ITEMS_PER_THREAD) -> None:
    """kernel(*args, lo, hi) over items [0, n) of unit cost, one chunk per thread."""
    if n < 2 * min_per_thread:  # one chunk: no thread, no split
        if n > 0:
            kernel(*args, 0, n)
        return
    _launch(kernel, split(n, min(n_threads(), n // min_per_thread)), args)


__all__ = ["MIN_ITEMS_PER_THREAD", "MIN_STREAM_PER_THREAD", "Chunks", "n_threads", "run", "run_items", "split"]
