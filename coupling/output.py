"""Field output of a coupled run: FEM fields through dolfinx's writers, particles as VTU + PVD.

ParaView opens ``fem_fields.bp`` (VTX, ADIOS2 reader) or ``fem_fields.xdmf`` and
``particles.pvd`` side by side; both are in the same coordinates and times, so the two regions
show as one model.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


class ParticleFieldWriter:
    """Particle displacement / velocity (and strain / stress) as a VTU series with a PVD index.

    Args:
        points: (n, 3) particle positions [m].
        folder: output folder (created).
        fields: names to write, from ``displacement, velocity, strain, stress``.
        name: file stem.
    """

    def __init__(self, points: np.ndarray, folder, fields=("displacement", "velocity"), name: str = "particles"):
        self.points = np.asarray(points, float)
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.fields = tuple(fields)
        self.name = name
        self.frames: list[tuple[float, str]] = []

    def write(self, t: float, data: dict) -> None:
        """Write one frame; ``data`` maps field names to (n, 3) or (n, 6) arrays."""
        import meshio

        fname = f"{self.name}_{len(self.frames):05d}.vtu"
        n = self.points.shape[0]
        cells = [("vertex", np.arange(n, dtype=np.int64).reshape(-1, 1))]
        pdata = {k: np.asarray(v, float) for k, v in data.items() if k in self.fields}
        meshio.write(self.folder / fname, meshio.Mesh(self.points, cells, point_data=pdata), binary=True)
        self.frames.append((float(t), fname))
        self._write_pvd()

    def _write_pvd(self) -> None:
        rows = "\n".join(f'    <DataSet timestep="{t:.9e}" part="0" file="{f}"/>' for t, f in self.frames)
        text = ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                f"{rows}\n  </Collection>\n</VTKFile>\n")
        tmp = self.folder / f".{self.name}.pvd.tmp"
        tmp.write_text(text)
        tmp.replace(self.folder / f"{self.name}.pvd")

    def close(self) -> Path:
        log.info("wrote %d particle frames to %s", len(self.frames), self.folder / f"{self.name}.pvd")
        return self.folder / f"{self.name}.pvd"


class CoupledFieldWriter:
    """Both regions' fields every ``every`` steps into one folder.

    Args:
        region: the :class:`coupling.interface.CoupledRegion`.
        folder: output folder.
        every: write when ``step % every == 0``.
        fields: particle fields to write (the FEM writer writes displacement and velocity).
        engine: ``"vtx"`` or ``"xdmf"`` for the FEM fields.
    """

    def __init__(self, region, folder, every: int, fields=("displacement", "velocity"), engine: str = "vtx"):
        from dolfinx import io

        from .fem import FieldWriter

        self.region = region
        self.every = int(every)
        self.folder = Path(folder)
        if engine == "vtx" and not io.has_adios2:
            engine = "xdmf"
        self.fem_writer = FieldWriter(region.fem, self.folder, every=self.every, engine=engine)
        self.particle_writer = None
        if region.n_p3:
            self.particle_writer = ParticleFieldWriter(region.particles.X, self.folder, fields)
        self._up = np.zeros(region.n_p3)
        self._vp = np.zeros(region.n_p3)

    def due(self, step: int) -> bool:
        return step % self.every == 0

    def maybe_write(self, step: int, t: float, u: np.ndarray, v: np.ndarray) -> bool:
        """Write the fields of step ``step`` at time t = step dt: u[n] and v[n] (the whole-step
        velocity (v[n-1/2] + v[n+1/2]) / 2, as every output of a run)."""
        if not self.due(step):
            return False
        r = self.region
        self.fem_writer.write(t, r.fem_part(u), r.fem_part(v))
        if self.particle_writer is not None:
            r.particle_displacement(u, self._up)
            r.particle_displacement(v, self._vp)
            data = {"displacement": self._up.reshape(-1, 3), "velocity": self._vp.reshape(-1, 3)}
            p = r.particles
            if "strain" in self.particle_writer.fields:
                data["strain"] = p.eps.copy()
            if "stress" in self.particle_writer.fields:
                data["stress"] = p.stress()
            self.particle_writer.write(t, data)
        return True

    def close(self) -> dict:
        paths = {"fem": str(self.fem_writer.close())}
        if self.particle_writer is not None:
            paths["particles"] = str(self.particle_writer.close())
        return paths
