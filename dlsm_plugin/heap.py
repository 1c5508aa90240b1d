"""Give the heap's free pages back to the system after a set-up stage (glibc ``malloc_trim``).

NumPy's arrays below glibc's mmap threshold (which rises, as arrays are freed, up to 32 MiB) live
in the process heap; what a set-up stage frees there stays resident until later allocations reuse
it, so on models of ~1e5-1e6 particles the resident set grows by the freed work of every stage
(the star certificates, the plans' per-entry work). :func:`trim` after such a stage returns those
pages (``malloc_trim(0)`` releases every free page of every arena, not only the heap's top); it
changes no number, costs a walk of the heap (milliseconds), and is a no-op without glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools


@functools.cache
def _malloc_trim():
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name).malloc_trim if name else None
    except (OSError, AttributeError):
        return None


def trim() -> None:
    """Return the heap's free memory to the system (see the module docstring)."""
    f = _malloc_trim()
    if f is not None:
        f(0)


__all__ = ["trim"]
