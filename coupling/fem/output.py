"""The FE mesh's fields as a series of the one field writer (:class:`dlsm_plugin.io.fields.SeriesWriter`).

``DIR/fem_fields.xdmf`` + ``DIR/fem_fields/{mesh.h5, step_*.h5}``: the mesh's vertices and cells
(tetrahedra or hexahedra) and, per snapshot, the degree-1 nodal displacement and velocity [m, m/s].

- Degree 1: the points are the dofs' nodes (``V.tabulate_dof_coordinates()``: the P1/Q1 dof order
  is not the geometry node order) and the cells the dofmap, so values are written as they are.
- Degree 2: the vertex values (the degree-2 field interpolated to degree 1 on the same mesh, which
  takes its values at the vertices: a basix Lagrange element numbers its vertex dofs first, in
  the reference vertex order of the degree-1 element). Mid-edge values are not written.
- Hexahedra: dolfinx numbers a cell's vertices in tensor-product order, VTK / XDMF around each
  face: cell columns ``0, 1, 3, 2, 4, 5, 7, 6`` (:data:`HEX_TO_VTK`).

``engine`` (``[fem] engine``): ``"xdmf"`` and ``"vtx"`` both write this series now (``"vtx"``, the
old default, once meant dolfinx's ADIOS2 ``.bp`` writer; it is accepted so older scenes run).
Under MPI the root rank writes the whole mesh: every rank's owned nodes (in rank order: the
dofmap's global numbering) and owned cells (their nodes numbered globally), gathered.
"""

from __future__ import annotations

from pathlib import Path

import dolfinx_solver  # noqa: F401  (must be imported before dolfinx / petsc4py)
import numpy as np
from dolfinx import fem

from dlsm_plugin.errors import SceneError
from dlsm_plugin.io.fields import SeriesWriter, gathered

from ..scene_keys import ENGINES

__all__ = ["FEMFieldWriter", "HEX_TO_VTK"]

#: dolfinx (tensor-product) vertex order of a hexahedron -> VTK / XDMF order.
HEX_TO_VTK = [0, 1, 3, 2, 4, 5, 7, 6]
_CELLS = {"tetrahedron": ("Tetrahedron", 4), "hexahedron": ("Hexahedron", 8)}


class FEMFieldWriter:
    """Displacement and velocity of a :class:`coupling.fem.region.FEMRegion` every ``every`` steps.

    Args:
        region: the FEM region.
        folder: output folder (created).
        every: write when ``step % every == 0`` (>= 1).
        engine: ``"xdmf"`` or ``"vtx"`` (the same series; see the module docstring).
        name: the series' name (``<name>.xdmf``).
        state: ``{"steps": [...], "times": [...]}`` of snapshots already on disk (resume).

    Attributes:
        path: ``folder/<name>.xdmf``.
    """

    def __init__(
        self, region, folder, every: int = 1, engine: str = "xdmf", name: str = "fem_fields", state: dict | None = None
    ):
        if isinstance(every, bool) or int(every) < 1:
            raise SceneError("output.fields_every", every, "allowed 1 <= every")
        if engine not in ENGINES:
            raise SceneError("fem.engine", engine, f"allowed: {', '.join(ENGINES)}")
        from dlsm_plugin.ranks import SERIAL, Ranks

        self.ranks = ranks = Ranks(region.comm) if region.comm.size > 1 else SERIAL
        self.region, self.every, self.engine = region, int(every), engine
        msh = region.mesh
        cell = msh.topology.cell_type.name
        if cell not in _CELLS:
            raise SceneError("fem.cell", cell, f"field output knows {', '.join(_CELLS)}")
        cell_type, nv = _CELLS[cell]
        V = region.V
        V1 = V if region.degree == 1 else fem.functionspace(msh, ("Lagrange", 1, (3,)))
        imap1 = V1.dofmap.index_map
        n1 = imap1.size_local
        self.n1 = n1
        cells = np.asarray(V1.dofmap.list)
        if region.degree == 1:
            self._take = None
        else:  # P1 node -> the degree-2 node at the same vertex (local, with ghosts)
            self._take = np.empty(n1 + imap1.num_ghosts, np.int64)
            self._take[cells[:, :nv]] = np.asarray(V.dofmap.list)[:, :nv]
        if ranks.distributed:  # owned cells, their nodes in the global numbering
            n_cells = msh.topology.index_map(msh.topology.dim).size_local
            cells = np.asarray(imap1.local_to_global(cells[:n_cells].ravel().astype(np.int32))).reshape(n_cells, -1)
        if cell == "hexahedron":
            cells = cells[:, HEX_TO_VTK]
        points = gathered(ranks, V1.tabulate_dof_coordinates()[:n1])
        topology = gathered(ranks, cells)
        self.series = None
        if ranks.root:
            assert points is not None and topology is not None  # gathered on the root
            self.series = SeriesWriter(
                folder, name, points, topology, cell_type, {"displacement": 3, "velocity": 3}, title="fem", state=state
            )
        self.path: Path = Path(folder) / f"{name}.xdmf"

    def due(self, step: int) -> bool:
        return step % self.every == 0

    def state(self) -> dict:
        return self.ranks.bcast(self.series.state() if self.series is not None else None)

    def _nodal(self, x: np.ndarray) -> np.ndarray:
        if self._take is None:
            return np.asarray(x).reshape(-1, 3)
        return np.array(self.region.ghosted(x)).reshape(-1, 3)[self._take[: self.n1]]

    def write(self, step: int, t: float, u: np.ndarray, v: np.ndarray) -> Path | None:
        """The snapshot of step ``step`` at time t [s] from u[n], v[n] (owned-dof vectors); under
        MPI a collective call, the root rank writes (and returns the path)."""
        arrays = {
            "displacement": gathered(self.ranks, self._nodal(u)),
            "velocity": gathered(self.ranks, self._nodal(v)),
        }
        return None if self.series is None else self.series.write(step, t, arrays)

    def close(self) -> dict[str, str]:
        """Complete the index; ``{"fem": "<name>.xdmf"}`` (relative to ``folder``)."""
        name = self.series.close().name if self.series is not None else None
        return {"fem": self.ranks.bcast(name)}
