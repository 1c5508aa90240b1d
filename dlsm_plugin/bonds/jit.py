"""Numba options of every step kernel (bond laws, joint bonds, the time update).

Importing this module switches off LLVM's loop strength reduction for the process: it turns the
~50-160 address streams of the run and stencil loops into as many pointer induction variables
(spilled to the stack, reloaded on every use) and takes ~30 s to do it. Without it the kernels
compile 4x faster and run 10-25 % faster. The option is process-wide (it only changes code
generation of loops); DLSM_KEEP_LSR=1 keeps it. Only kernel modules import this one, so reading a
scene never sets it.

Step kernels are serial loops over an item range [lo, hi) that release the GIL; the Python
functions of the same name without the underscore split the items over threads (workers.py:
prange kernels compile ~3x slower, which made a cold start 10-14 s). They are compiled with
noalias array arguments (as Numba does for a prange body it has proved alias-free): LLVM then
vectorizes the run loops without runtime overlap checks, which it otherwise cannot do for ~50
address streams (4x slower). Callers never pass overlapping arrays.
"""

from __future__ import annotations

import os

import llvmlite.binding as _llvm
from numba.core import compiler as _numba_compiler

if os.environ.get("DLSM_KEEP_LSR", "") in ("", "0"):
    _llvm.set_option("", "-disable-lsr")


class NoAliasCompiler(_numba_compiler.Compiler):
    """Numba's standard pipeline with the ``noalias`` flag on (array arguments do not overlap)."""

    def __init__(self, typingctx, targetctx, library, args, return_type, flags, locals):
        flags = flags.copy()
        flags.noalias = True
        super().__init__(typingctx, targetctx, library, args, return_type, flags, locals)


#: ``njit`` options of a step kernel (a serial loop over [lo, hi), noalias, cached)
CHUNK = dict(fastmath=True, cache=True, nogil=True, pipeline_class=NoAliasCompiler)
#: ``njit`` options of a per-slot piece: compiled once, inlined by LLVM (numba-level inlining of
#: many call sites is slow)
PIECE = dict(fastmath=True, forceinline=True, no_cpython_wrapper=True, cache=True)

__all__ = ["CHUNK", "PIECE", "NoAliasCompiler"]
