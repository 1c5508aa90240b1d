"""Where a model lives: one process, or the ranks of an MPI communicator.

A :class:`Ranks` is what the layers below the run loop need to know about MPI: sums, maxima and
minima over the ranks (one ``allreduce`` each) and whether this rank speaks for the run (writes
files, prints progress). :data:`SERIAL` is one process and imports nothing; :func:`world` gives
the ranks of ``mpiexec -n N`` (the ``mpiexec`` in ``.venv/bin``: MPICH, the MPI that mpi4py and
dolfinx-solver-real are built with) and imports mpi4py only when the launcher says N > 1.
"""

from __future__ import annotations

import os

import numpy as np

#: environment variables through which MPI launchers say how many ranks they started
_SIZE_VARIABLES = ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "MPI_LOCALNRANKS", "PMIX_SIZE")


class Ranks:
    """Reductions over the ranks of ``comm`` (an mpi4py communicator; None: one process)."""

    def __init__(self, comm=None):
        self.comm = comm
        self.size = 1 if comm is None else int(comm.size)
        self.rank = 0 if comm is None else int(comm.rank)

    @property
    def distributed(self) -> bool:
        return self.size > 1

    @property
    def root(self) -> bool:
        """This rank writes the run's files and prints its progress."""
        return self.rank == 0

    def _reduce(self, x, op):
        if self.comm is None:
            return x
        from mpi4py import MPI

        if np.ndim(x) == 0:
            return self.comm.allreduce(x, op=getattr(MPI, op))
        a = np.ascontiguousarray(x)
        out = np.empty_like(a)
        self.comm.Allreduce(a, out, op=getattr(MPI, op))
        return out

    def sum(self, x):
        """x summed over the ranks (a number or an array; the same on every rank)."""
        return self._reduce(x, "SUM")

    def max(self, x):
        return self._reduce(x, "MAX")

    def min(self, x):
        return self._reduce(x, "MIN")

    def gather(self, x) -> list | None:
        """Every rank's ``x`` on the root rank (in rank order), None elsewhere."""
        if self.comm is None:
            return [x]
        return self.comm.gather(x, root=0)

    def bcast(self, x):
        """The root rank's ``x`` on every rank."""
        return x if self.comm is None else self.comm.bcast(x, root=0)

    def barrier(self) -> None:
        if self.comm is not None:
            self.comm.Barrier()


#: one process
SERIAL = Ranks()


def launched_size() -> int:
    """How many ranks the MPI launcher started (1 without one), read from its environment."""
    for name in _SIZE_VARIABLES:
        value = os.environ.get(name)
        if value and value.isdigit():
            return int(value)
    return 1


def world() -> Ranks:
    """The ranks of this run: ``MPI.COMM_WORLD`` under ``mpiexec -n N`` (N > 1), else :data:`SERIAL`."""
    if launched_size() <= 1:
        return SERIAL
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    return SERIAL if comm.size == 1 else Ranks(comm)


__all__ = ["Ranks", "SERIAL", "launched_size", "world"]
