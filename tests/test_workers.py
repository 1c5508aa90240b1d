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
