"""Field output: any point set or mesh as an XDMF time series over HDF5 files; joints as a surface mesh.

One writer, :class:`SeriesWriter`, writes every series. A series named ``NAME`` in the folder ``DIR``::

    NAME.xdmf                   the time series (open it in ParaView, or meshio.xdmf.TimeSeriesReader)
    NAME/mesh.h5                points (geometry), cells (topology) and the static point data
    NAME/step_0000100.h5        one file per snapshot: its point data, e.g. displacement,
                                velocity (n, 3), strain, stress (n, 6, XDMF Tensor6 order xx, xy,
                                xz, yy, yz, zz), joint_closure (n,), joint_slip (n, 3) (the mean
                                state of a particle's joint bonds, 0 elsewhere)

Series of a run (``[output] fields_every``):

    fields.xdmf, fields/        particles (:class:`ParticleFieldWriter`): Polyvertex cells, static material
                                index and volume, the fields of ``[output] fields``
    fem_fields.xdmf, fem_fields/  the FE mesh of a coupled run or an FEM column
                                (:class:`coupling.fem.FEMFieldWriter`): tetrahedra or hexahedra,
                                degree-1 nodal displacement and velocity
    joints.vtu                  joint surfaces (triangles) with cell data joint, kn, ks

A coupled run writes both series into the run folder at the same steps and times: ParaView opens
``fields.xdmf`` and ``fem_fields.xdmf`` together as one model; ``dlsm plot`` reads ``fields.xdmf``
as for a particle run.

The XDMF is written by hand: one Temporal collection whose grids all point at the same mesh
datasets (no xi:include), which meshio's ``TimeSeriesReader``, VTK's ``vtkXdmfReader`` and
ParaView read as one point set or mesh over time. meshio's own writer puts its .h5 in the working
folder and keeps the file open for the whole run; one small file per snapshot instead is written
atomically (:func:`dlsm_plugin.io.files.atomic_path`), and so is the index, so the series on disk
is complete at every moment, an interrupted run loses nothing, and a resumed run simply carries on
(``state()`` / ``state=``).

The index names every snapshot, so rewriting it whole after each one costs O(N^2) bytes over N
snapshots. It is rewritten after every snapshot up to :data:`INDEX_EVERY_UP_TO` of them, then
whenever the snapshots not yet in it reach :data:`INDEX_GROWTH` of those in it (a geometric
schedule: O(N) bytes in all), and by :meth:`SeriesWriter.flush` / ``close()``. On disk it always
lists complete snapshots only; after a hard kill of a long series it may lack the last tenth,
whose step files are there (and a resumed run re-indexes them).

Values are at whole steps t_n = n dt: u[n], v[n] = (v[n-1/2] + v[n+1/2]) / 2 (as for probes), and
strain/stress from the strain fit at u[n].
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

import numpy as np

from dlsm_plugin.ranks import SERIAL

from dlsm_plugin.io.files import atomic_path

log = logging.getLogger(__name__)

__all__ = [
    "CELL_TYPES",
    "ParticleFieldWriter",
    "PARTICLE_FIELDS",
    "SeriesWriter",
    "gathered",
    "joint_surfaces",
    "read_fields",
    "write_joints_mesh",
]

XDMF_NAME = "fields.xdmf"
FIELDS_DIR = "fields"
#: snapshots up to which the index is rewritten after every one
INDEX_EVERY_UP_TO = 100
#: beyond that, the index is rewritten once the unindexed snapshots reach this share of the indexed
INDEX_GROWTH = 0.1
#: XDMF topology types and their nodes per cell (cells in VTK / XDMF node order)
CELL_TYPES = {"Polyvertex": 1, "Tetrahedron": 4, "Hexahedron": 8}
#: particle fields and their components per point
PARTICLE_FIELDS = {"displacement": 3, "velocity": 3, "strain": 6, "stress": 6, "joint_closure": 1, "joint_slip": 3}
_ATTRIBUTE = {1: "Scalar", 3: "Vector", 6: "Tensor6", 9: "Tensor"}
# ours (xx, yy, zz, yz, xz, xy) -> XDMF Tensor6 (xx, xy, xz, yy, yz, zz)
_TENSOR6 = [0, 5, 4, 1, 3, 2]


def _h5_write(path: Path, arrays: dict, attrs: dict | None = None) -> None:
    import h5py

    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as h5:
            for k, a in arrays.items():
                h5.create_dataset(k, data=a)
            for k, v in (attrs or {}).items():
                h5.attrs[k] = v


def _item(dtype, shape, ref: str) -> str:
    dtype = np.dtype(dtype)
    kind = "Int" if np.issubdtype(dtype, np.integer) else "Float"
    dims = " ".join(str(s) for s in shape)
    return f'<DataItem DataType="{kind}" Dimensions="{dims}" Format="HDF" Precision="{dtype.itemsize}">{ref}</DataItem>'


class SeriesWriter:
    """One time series of point data on a fixed point set or mesh (see the module docstring).

    Args:
        out: output folder.
        name: the series' name: ``out/<name>.xdmf`` and ``out/<name>/``.
        points: (n, 3) positions [m].
        cells: (n_cells, k) node indices per cell, in VTK / XDMF order.
        cell_type: a key of :data:`CELL_TYPES` (``Polyvertex``: one cell per point).
        fields: snapshot field name -> components per point (1, 3, 6 (Tensor6) or 9).
        static: point data written once with the mesh (name -> (n,) array).
        attrs: HDF5 attributes of ``mesh.h5``.
        title: the collection's name in the index (readers show it; default ``name``).
        state: ``{"steps": [...], "times": [...]}`` of snapshots already on disk (resume); None
            starts a new series and clears old snapshot files.
    """

    def __init__(
        self,
        out: str | Path,
        name: str,
        points: np.ndarray,
        cells: np.ndarray,
        cell_type: str,
        fields: dict[str, int],
        static: dict | None = None,
        attrs: dict | None = None,
        title: str | None = None,
        state: dict | None = None,
    ):
        if cell_type not in CELL_TYPES:
            raise ValueError(f"cell_type {cell_type!r}: allowed {', '.join(CELL_TYPES)}")
        self.out = Path(out)
        self.name = name
        self.title = name if title is None else title
        self.dir = self.out / name
        self.path = self.out / f"{name}.xdmf"
        self.fields = {k: int(c) for k, c in fields.items()}
        if state is None:
            if self.dir.exists():
                shutil.rmtree(self.dir)
            self.steps, self.times = [], []
        else:
            self.steps = [int(s) for s in state.get("steps", [])]
            self.times = [float(t) for t in state.get("times", [])]
        self.dir.mkdir(parents=True, exist_ok=True)
        mesh = {
            "geometry": np.ascontiguousarray(points, dtype=float),
            "topology": np.ascontiguousarray(cells, dtype=np.int64),
        }
        mesh.update({k: np.ascontiguousarray(a) for k, a in (static or {}).items()})
        self.n = mesh["geometry"].shape[0]
        if mesh["topology"].shape[1] != CELL_TYPES[cell_type]:
            raise ValueError(f"{cell_type} cells have {CELL_TYPES[cell_type]} nodes, not {mesh['topology'].shape[1]}")
        _h5_write(self.dir / "mesh.h5", mesh, attrs)
        ref = f"{name}/mesh.h5:/"
        g, top = mesh["geometry"], mesh["topology"]
        self._mesh_xml = (
            f'        <Geometry GeometryType="XYZ">{_item(g.dtype, g.shape, ref + "geometry")}</Geometry>\n'
            f'        <Topology TopologyType="{cell_type}" NumberOfElements="{top.shape[0]}" '
            f'NodesPerElement="{top.shape[1]}">{_item(top.dtype, top.shape, ref + "topology")}</Topology>'
        )
        self._static_xml = [
            f'        <Attribute Name="{key}" AttributeType="Scalar" Center="Node">'
            f"{_item(a.dtype, a.shape, ref + key)}</Attribute>"
            for key, a in mesh.items()
            if key not in ("geometry", "topology")
        ]
        self._blocks = [self._step_xml(s, t) for s, t in zip(self.steps, self.times)]
        self._write_index()  # now: an old index never names files this series replaces

    def _step_xml(self, step: int, t: float) -> str:
        """One step's Grid: the mesh datasets every step names (no copies), its time and its files."""
        ref = f"{self.name}/step_{step:07d}.h5:/"
        lines = [
            '      <Grid Name="step" GridType="Uniform">',
            self._mesh_xml,
            f'        <Time Value="{float(t)!r}"/>',
            *self._static_xml,
        ]
        for name, k in self.fields.items():
            lines.append(
                f'        <Attribute Name="{name}" AttributeType="{_ATTRIBUTE[k]}" Center="Node">'
                f"{_item(np.float64, (self.n, k), ref + name)}</Attribute>"
            )
        lines.append("      </Grid>")
        return "\n".join(lines)

    def state(self) -> dict:
        """The snapshots on disk, ``{"steps": [...], "times": [...]}`` (JSON-able; ``state=`` resumes)."""
        return {"steps": list(self.steps), "times": list(self.times)}

    def write(self, step: int, t: float, arrays: dict) -> Path:
        """One snapshot (atomic) of the declared fields, each (n, components); then the index when due."""
        data = {
            name: np.ascontiguousarray(arrays[name], dtype=float).reshape(self.n, k) for name, k in self.fields.items()
        }
        path = self.dir / f"step_{step:07d}.h5"
        _h5_write(path, data, {"time": t, "step": step})
        redo = bool(self.steps) and step <= self.steps[-1]
        if redo:  # a resumed run redoing a step: replace it
            keep = sum(1 for s in self.steps if s < step)
            del self.steps[keep:], self.times[keep:], self._blocks[keep:]
        self.steps.append(int(step))
        self.times.append(float(t))
        self._blocks.append(self._step_xml(step, t))
        self._stale = True
        n, done = len(self.steps), self._indexed
        if redo or n <= INDEX_EVERY_UP_TO or n - done >= INDEX_GROWTH * done:
            self._write_index()
        return path

    def flush(self) -> Path:
        """Write the index (atomic) if it lacks a snapshot; returns its path."""
        if self._stale:
            self._write_index()
        return self.path

    def _write_index(self) -> None:
        head = [
            '<?xml version="1.0"?>',
            '<Xdmf Version="3.0">',
            "  <Domain>",
            f'    <Grid Name="{self.title}" GridType="Collection" CollectionType="Temporal">',
        ]
        with atomic_path(self.path) as tmp, open(tmp, "w") as f:  # step by step: no copy of the whole
            f.writelines(line + "\n" for line in (*head, *self._blocks, "    </Grid>", "  </Domain>", "</Xdmf>"))
        self._indexed, self._stale = len(self.steps), False

    def close(self) -> Path:
        """Complete the index; returns its path."""
        path = self.flush()
        log.info("wrote %d snapshots to %s", len(self.steps), path)
        return path


class ParticleFieldWriter:
    """Particle snapshots every ``every`` steps into ``out`` as the series ``fields`` (module docstring).

    Args:
        out: output folder.
        region: the ParticleRegion (owned particles are written).
        fields: names among displacement, velocity, strain, stress, joint_closure, joint_slip.
        every: steps between snapshots (> 0).
        state: ``{"steps": [...], "times": [...]}`` of snapshots already on disk (resume); None
            starts a new series and clears old snapshot files.
        name: the series' name.
    """

    def __init__(self, out: str | Path, region, fields, every: int, state: dict | None = None, name: str = FIELDS_DIR):
        self.region = region
        self.fields = tuple(fields)
        self.every = int(every)
        self.n = n = int(getattr(region, "n_owned", region.n_particles))
        # under MPI the root rank writes every rank's owned particles (gathered, in rank order)
        self.ranks = ranks = getattr(region, "ranks", SERIAL)
        X, mat, vol = (
            gathered(ranks, a[:n])
            for a in (region.X, np.asarray(region.material_of, np.int32), np.asarray(region.lattice.volume, float))
        )
        self.series = None
        if ranks.root:
            assert X is not None and mat is not None and vol is not None  # gathered on the root
            self.series = SeriesWriter(
                out,
                name,
                X,
                np.arange(X.shape[0], dtype=np.int64).reshape(-1, 1),
                "Polyvertex",
                {f: PARTICLE_FIELDS[f] for f in self.fields},
                static={"material": mat, "volume": vol},
                attrs={"diameter": region.lattice.diameter},
                title="particles",
                state=state,
            )

    def due(self, step: int) -> bool:
        return step % self.every == 0

    def state(self) -> dict:
        return self.ranks.bcast(self.series.state() if self.series is not None else None)

    def arrays(self, u2: np.ndarray, v2: np.ndarray) -> dict:
        """The snapshot arrays from u[n], v[n] ((n, 3) or flat) and the region's strain at u[n]."""
        n, out = self.n, {}
        if "displacement" in self.fields:
            out["displacement"] = np.asarray(u2).reshape(-1, 3)[:n]
        if "velocity" in self.fields:
            out["velocity"] = np.asarray(v2).reshape(-1, 3)[:n]
        if "strain" in self.fields:
            out["strain"] = self.region.eps[:n][:, _TENSOR6]
        if "stress" in self.fields:
            out["stress"] = self.region.stress(np.arange(n))[:, _TENSOR6]
        if "joint_closure" in self.fields or "joint_slip" in self.fields:
            # the mean state of each particle's joint bonds (0 away from the joints)
            means = self.region.pairs.particle_means(n)
            out["joint_closure"] = means[:, 0]
            out["joint_slip"] = means[:, 1:4]
        return {k: out[k] for k in self.fields}

    def write(self, step: int, t: float, u2: np.ndarray, v2: np.ndarray) -> Path | None:
        """The snapshot of step ``step`` at time t from u[n], v[n] (atomic; see the module docstring).
        Under MPI a collective call; the root rank writes (and returns the path)."""
        arrays = self.arrays(u2, v2)
        if self.ranks.distributed:
            arrays = {k: gathered(self.ranks, a) for k, a in arrays.items()}
        return None if self.series is None else self.series.write(step, t, arrays)

    def close(self) -> dict[str, str]:
        """Complete the index; ``{"particles": "<name>.xdmf"}`` (relative to ``out``)."""
        names = {"particles": self.series.close().name} if self.series is not None else None
        return self.ranks.bcast(names)


def gathered(ranks, a: np.ndarray) -> np.ndarray | None:
    """``a`` of every rank stacked on the root rank (rank order; ``a`` itself on one rank), None elsewhere."""
    if not ranks.distributed:
        return np.asarray(a)
    parts = ranks.gather(np.ascontiguousarray(a))
    return None if parts is None else np.concatenate(parts)


def joint_surfaces(scene, region=None) -> list[tuple[str, np.ndarray, float, float]]:
    """(name, triangles (k, 3, 3), kn, ks) of every joint: gmsh triangles, or the plane/polygon
    clipped to the box and fanned into triangles."""
    from dlsm_plugin.joints.cut import joint_polygon_in_box

    out = []
    dom = scene.domain
    for k, jt in enumerate(scene.joints):
        if getattr(jt, "surface", "") and scene.geometry is not None:
            tri = scene.geometry.triangles(jt.surface)
        elif hasattr(dom, "size"):
            poly = joint_polygon_in_box(jt, dom)
            if len(poly) < 3:
                continue
            tri = np.stack([np.repeat(poly[:1], len(poly) - 2, axis=0), poly[1:-1], poly[2:]], axis=1)
        else:  # a plane joint in a gmsh model: a square patch over the model's bounds, for display
            lo, hi = dom.bounds
            n = np.asarray(jt.normal)
            a = np.eye(3)[np.argmin(np.abs(n))]
            t1 = np.cross(n, a)
            t1 /= np.linalg.norm(t1)
            t2 = np.cross(n, t1)
            r = 0.5 * float(np.linalg.norm(hi - lo))
            p0 = np.asarray(jt.point)
            q = [p0 + r * (sx * t1 + sy * t2) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            tri = np.array([[q[0], q[1], q[2]], [q[0], q[2], q[3]]])
        out.append((jt.name or f"joint{k}", tri, jt.kn, jt.ks))
    return out


def write_joints_mesh(path: str | Path, scene, region=None) -> Path | None:
    """Joints as a triangle surface mesh (VTU, or XDMF by suffix) with cell data joint, kn, ks."""
    import meshio

    surfs = joint_surfaces(scene, region)
    if not surfs:
        return None
    pts, cells, jid, kn, ks = [], [], [], [], []
    base = 0
    for k, (_, tri, kn_k, ks_k) in enumerate(surfs):
        pts.append(tri.reshape(-1, 3))
        cells.append(base + np.arange(3 * len(tri)).reshape(-1, 3))
        base += 3 * len(tri)
        jid.append(np.full(len(tri), k, np.int32))
        kn.append(np.full(len(tri), kn_k))
        ks.append(np.full(len(tri), ks_k))
    mesh = meshio.Mesh(
        np.concatenate(pts),
        [("triangle", np.concatenate(cells))],
        cell_data={"joint": [np.concatenate(jid)], "kn": [np.concatenate(kn)], "ks": [np.concatenate(ks)]},
    )
    path = Path(path)
    fmt = "vtu" if path.suffix == ".vtu" else "xdmf"
    if fmt == "xdmf":
        # meshio's xdmf writer puts its .h5 beside the file: write into the folder itself
        import contextlib

        path.parent.mkdir(parents=True, exist_ok=True)
        with contextlib.chdir(path.parent):
            meshio.write(path.name, mesh, file_format="xdmf")
        return path
    with atomic_path(path) as tmp:
        meshio.write(str(tmp), mesh, file_format="vtu")
    return path


def read_fields(xdmf: str | Path) -> tuple[np.ndarray, list[tuple[float, dict]]]:
    """(points, [(t, point_data), ...]) of a field series, through meshio."""
    import meshio

    with meshio.xdmf.TimeSeriesReader(str(xdmf)) as reader:
        points, _ = reader.read_points_cells()
        steps = []
        for k in range(reader.num_steps):
            t, pd, _ = reader.read_data(k)
            steps.append((t, pd))
    return points, steps
