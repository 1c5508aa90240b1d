"""Fixtures of the coupled tests."""

import pytest


@pytest.fixture(autouse=True, scope="module")
def _one_numba_thread():
    # small models: the prange launch costs more than the work on a shared 2-core machine
    import numba

    n = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(n)
