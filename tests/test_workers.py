"""The worker thread pool (dlsm_plugin.workers) survives a fork."""

import numpy as np
import pytest

from dlsm_plugin.solver.kernels import central_difference_update


def _threaded_update(_):
    from dlsm_plugin import workers

    workers.MIN_STREAM_PER_THREAD = 16
    n = 1000
    u, v, f = np.zeros(n), np.ones(n), np.zeros(n)
    central_difference_update(u, v, f, np.ones(n), np.ones(n), 0.5)
    return float(u.sum())


@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_thread_pool_survives_fork(monkeypatch):
    """A forked child (multiprocessing on Linux) gets a new pool: the parent's threads are not in it."""
    import multiprocessing as mp

    from dlsm_plugin import workers

    if workers.n_threads() < 2:
        pytest.skip("one thread: the pool is never used")
    monkeypatch.setattr(workers, "MIN_STREAM_PER_THREAD", 16)
    assert _threaded_update(0) == 500.0  # the parent's pool now has threads
    with mp.get_context("fork").Pool(2) as pool:
        assert pool.map_async(_threaded_update, range(4)).get(timeout=60) == [500.0] * 4


def test_two_unequal_items_make_two_chunks():
    """Two z-slabs of 51 and 50 planes (the stencil of a box with 101 planes on 2 threads) are two
    chunks: an item goes to the chunk holding most of it (one chunk ran the whole force on one thread)."""
    from dlsm_plugin.workers import split

    assert split(np.array([51.0, 50.0]), 2).tolist() == [0, 1, 2]
    assert split(np.array([1.0, 1.0, 1.0, 100.0]), 2).tolist() == [0, 3, 4]
    assert split(10, 3).tolist() == [0, 3, 7, 10]
