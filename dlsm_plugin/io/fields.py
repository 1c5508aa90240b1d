"""Field output: particle snapshots as an XDMF time series over HDF5 files, and joints as a surface mesh.

Files in the output folder ``DIR``::

    fields.xdmf                 the time series (open it in ParaView, or meshio.xdmf.TimeSeriesReader)
    fields/mesh.h5              particle positions (Polyvertex topology), material index, volume
    fields/step_0000100.h5      one file per snapshot: displacement, velocity (n, 3), strain, stress
                                (n, 6, XDMF Tensor6 order xx, xy, xz, yy, yz, zz)
    joints.vtu                  joint surfaces (triangles) with cell data joint, kn, ks

The XDMF is written by hand: one Temporal collection whose grids all point at the same mesh
datasets (no xi:include), which meshio's ``TimeSeriesReader``, VTK's ``vtkXdmfReader`` and
ParaView read as one particle set over time. meshio's own writer puts its .h5 in the working folder and keeps the file open
for the whole run; one small file per snapshot instead is written atomically (temporary file +
rename), and ``fields.xdmf`` is rewritten atomically after each, so the series on disk is complete
at every moment, an interrupted run loses nothing, and a resumed run simply carries on.

Values are at whole steps t_n = n dt: u[n], v[n] = (v[n-1/2] + v[n+1/2]) / 2 (as for probes), and
strain/stress from the strain fit at u[n].
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
import numpy as np

from dlsm_plugin.io.files import atomic_path

log = logging.getLogger(__name__)

XDMF_NAME = "fields.xdmf"
FIELDS_DIR = "fields"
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


def _item(arr: np.ndarray, ref: str) -> str:
    kind = "Int" if np.issubdtype(arr.dtype, np.integer) else "Float"
    dims = " ".join(str(s) for s in arr.shape)
    return (f'<DataItem DataType="{kind}" Dimensions="{dims}" Format="HDF" '
            f'Precision="{arr.dtype.itemsize}">{ref}</DataItem>')


class FieldWriter:
    """Writes particle snapshots every ``every`` steps into ``out`` (see the module docstring).

    Args:
        out: output folder.
        region: the ParticleRegion (owned particles are written).
        fields: names among displacement, velocity, strain, stress.
        every: steps between snapshots (> 0).
        state: ``{"steps": [...], "times": [...]}`` of snapshots already on disk (resume); None
            starts a new series and clears old snapshot files.
    """

    def __init__(self, out: str | Path, region, fields, every: int, state: dict | None = None):
        self.out = Path(out)
        self.dir = self.out / FIELDS_DIR
        self.region = region
        self.fields = tuple(fields)
        self.every = int(every)
        self.n = int(getattr(region, "n_owned", region.n_particles))
        if state is None:
            if self.dir.exists():
                shutil.rmtree(self.dir)
            self.steps, self.times = [], []
        else:
            self.steps = [int(s) for s in state.get("steps", [])]
            self.times = [float(t) for t in state.get("times", [])]
        self.dir.mkdir(parents=True, exist_ok=True)
        self._write_mesh()

    def _write_mesh(self) -> None:
        r = self.region
        self._points = np.ascontiguousarray(r.X[:self.n], dtype=float)
        self._mesh = {
            "geometry": self._points,
            "topology": np.arange(self.n, dtype=np.int64).reshape(-1, 1),
            "material": np.asarray(r.material_of[:self.n], np.int32),
            "volume": np.asarray(r.lattice.volume[:self.n], float),
        }
        _h5_write(self.dir / "mesh.h5", self._mesh, {"diameter": r.lattice.diameter})

    def due(self, step: int) -> bool:
        return step % self.every == 0

    def state(self) -> dict:
        return {"steps": list(self.steps), "times": list(self.times)}

    def arrays(self, u2: np.ndarray, v2: np.ndarray) -> dict:
        """The snapshot arrays from u[n], v[n] (n, 3) views and the region's strain at u[n]."""
        n, out = self.n, {}
        if "displacement" in self.fields:
            out["displacement"] = np.ascontiguousarray(u2[:n])
        if "velocity" in self.fields:
            out["velocity"] = np.ascontiguousarray(v2[:n])
        if "strain" in self.fields:
            out["strain"] = np.ascontiguousarray(self.region.eps[:n][:, _TENSOR6])
        if "stress" in self.fields:
            out["stress"] = np.ascontiguousarray(self.region.stress(np.arange(n))[:, _TENSOR6])
        return out

    def write(self, step: int, t: float, u2: np.ndarray, v2: np.ndarray) -> Path:
        """One snapshot (atomic), then the XDMF index (atomic)."""
        path = self.dir / f"step_{step:07d}.h5"
        _h5_write(path, self.arrays(u2, v2), {"time": t, "step": step})
        if self.steps and step <= self.steps[-1]:         # a resumed run redoing a step: replace it
            keep = [k for k, s in enumerate(self.steps) if s < step]
            self.steps = [self.steps[k] for k in keep]
            self.times = [self.times[k] for k in keep]
        self.steps.append(int(step))
        self.times.append(float(t))
        self.write_xdmf()
        return path

    def write_xdmf(self) -> Path:
        m = self._mesh
        mesh_ref = f"{FIELDS_DIR}/mesh.h5"
        lines = ['<?xml version="1.0"?>',
                 '<Xdmf Version="3.0">', '  <Domain>',
                 '    <Grid Name="particles" GridType="Collection" CollectionType="Temporal">']
        geometry = (f'        <Geometry GeometryType="XYZ">{_item(m["geometry"], mesh_ref + ":/geometry")}</Geometry>\n'
                    f'        <Topology TopologyType="Polyvertex" NumberOfElements="{self.n}" NodesPerElement="1">'
                    f'{_item(m["topology"], mesh_ref + ":/topology")}</Topology>')
        shapes = {"displacement": (self.n, 3), "velocity": (self.n, 3), "strain": (self.n, 6), "stress": (self.n, 6)}
        atype = {3: "Vector", 6: "Tensor6"}
        for step, t in zip(self.steps, self.times):
            ref = f"{FIELDS_DIR}/step_{step:07d}.h5"
            lines.append('      <Grid Name="step" GridType="Uniform">')
            lines.append(geometry)          # every step names the same mesh datasets (no copies)
            lines.append(f'        <Time Value="{t!r}"/>')
            for name in ("material", "volume"):
                a = m[name]
                lines.append(f'        <Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
                             f'{_item(a, mesh_ref + ":/" + name)}</Attribute>')
            for name in self.fields:
                shape = shapes[name]
                item = (f'<DataItem DataType="Float" Dimensions="{shape[0]} {shape[1]}" Format="HDF" '
                        f'Precision="8">{ref}:/{name}</DataItem>')
                lines.append(f'        <Attribute Name="{name}" AttributeType="{atype[shape[1]]}" Center="Node">'
                             f'{item}</Attribute>')
            lines.append('      </Grid>')
        lines += ['    </Grid>', '  </Domain>', '</Xdmf>', '']
        path = self.out / XDMF_NAME
        with atomic_path(path) as tmp:
            tmp.write_text("\n".join(lines))
        return path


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
        else:   # a plane joint in a gmsh model: a square patch over the model's bounds, for display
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
    mesh = meshio.Mesh(np.concatenate(pts), [("triangle", np.concatenate(cells))],
                       cell_data={"joint": [np.concatenate(jid)], "kn": [np.concatenate(kn)],
                                  "ks": [np.concatenate(ks)]})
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
