"""Field output of a coupled run: the particles and the FE mesh as two series of the one field writer.

In the run folder ``DIR`` (:mod:`dlsm_plugin.io.fields`)::

    fields.xdmf, fields/            the particles, as in a particle run (``[output] fields``)
    fem_fields.xdmf, fem_fields/    the FE mesh: degree-1 nodal displacement and velocity
                                    (:class:`coupling.fem.FEMFieldWriter`)

Both series hold the same steps and times (t = n dt, u[n] and v[n] = (v[n-1/2] + v[n+1/2]) / 2),
so ParaView shows the two files opened together as one model. The particle values of interface
particles are those the FE nodes give them (:meth:`coupling.interface.CoupledRegion.particle_displacement`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dlsm_plugin.io.fields import ParticleFieldWriter

__all__ = ["CoupledFieldWriter"]


class CoupledFieldWriter:
    """Both regions' fields every ``every`` steps into ``out`` (see the module docstring).

    Args:
        region: the :class:`coupling.interface.CoupledRegion`.
        out: the run folder.
        every: write when ``step % every == 0`` (>= 1).
        fields: particle fields, among displacement, velocity, strain, stress (the FE series
            holds displacement and velocity).
        engine: ``[fem] engine`` (``"vtx"`` or ``"xdmf"``: both write ``fem_fields.xdmf``).
        state: ``{"steps": [...], "times": [...]}`` of snapshots already on disk (resume);
            None starts new series.
    """

    def __init__(
        self,
        region,
        out: str | Path,
        every: int,
        fields=("displacement", "velocity"),
        engine: str = "xdmf",
        state: dict | None = None,
    ):
        from .fem import FEMFieldWriter

        self.region = region
        self.every = int(every)
        self.fem_writer = FEMFieldWriter(region.fem, out, every=self.every, engine=engine, state=state)
        self.particle_writer = None
        if region.n_p3:
            self.particle_writer = ParticleFieldWriter(out, region.particles, fields, self.every, state=state)
        self._up = np.zeros(region.n_p3)
        self._vp = np.zeros(region.n_p3)

    def due(self, step: int) -> bool:
        return step % self.every == 0

    def state(self) -> dict:
        """The snapshots on disk (the same steps in both series): ``state=`` resumes."""
        return self.fem_writer.state()

    def write(self, step: int, t: float, u: np.ndarray, v: np.ndarray) -> None:
        """The snapshot of step ``step`` at time t = step dt from the coupled unknowns u[n], v[n]."""
        r = self.region
        self.fem_writer.write(step, t, r.fem_part(u), r.fem_part(v))
        if self.particle_writer is not None:
            r.particle_displacement(u, self._up)
            r.particle_displacement(v, self._vp)
            self.particle_writer.write(step, t, self._up, self._vp)

    def close(self) -> dict[str, str]:
        """Complete both indexes; ``{"particles": "fields.xdmf", "fem": "fem_fields.xdmf"}``."""
        paths = self.fem_writer.close()
        if self.particle_writer is not None:
            paths = {**self.particle_writer.close(), **paths}
        return paths
