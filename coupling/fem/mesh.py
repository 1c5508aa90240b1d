"""FE meshes for the FEM region: a structured box with its six faces named, or a gmsh model's
physical groups (volumes as cell tags, surfaces as facet tags)."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import dolfinx_solver  # noqa: F401  (must be imported before dolfinx / petsc4py)

import dolfinx  # noqa: F401  (after dolfinx_solver: loads the real-PETSc build)
import numpy as np
from dolfinx import mesh as dmesh
from mpi4py import MPI

from dlsm_plugin.errors import SceneError

log = logging.getLogger(__name__)

__all__ = ["AXES", "BOX_FACES", "FEMMesh", "box_mesh", "mesh_from_cells", "mesh_from_gmsh"]

#: Names of the six faces of a box mesh and their facet tag values.
BOX_FACES = {"xmin": 1, "xmax": 2, "ymin": 3, "ymax": 4, "zmin": 5, "zmax": 6}
#: Axis names and their index.
AXES = {"x": 0, "y": 1, "z": 2}


@dataclass
class FEMMesh:
    """A dolfinx mesh with its tags and the names of its tagged faces and volumes.

    Attributes:
        mesh: the dolfinx mesh (3D).
        facet_tags: facet MeshTags (may be None: then no face can be named).
        cell_tags: cell MeshTags (None: a single material for all cells).
        face_ids: face name -> facet tag value.
        cell_ids: volume name -> cell tag value.
    """

    mesh: dmesh.Mesh
    facet_tags: dmesh.MeshTags | None = None
    cell_tags: dmesh.MeshTags | None = None
    face_ids: dict[str, int] = field(default_factory=dict)
    cell_ids: dict[str, int] = field(default_factory=dict)


def box_mesh(box, h, cell: str = "tetrahedron", comm: MPI.Comm | None = None) -> FEMMesh:
    """Structured box mesh (``dolfinx.mesh.create_box``) with its six faces tagged.

    Args:
        box: ``((x0, y0, z0), (x1, y1, z1))`` corners [m].
        h: target element size [m], a number or one per axis; each edge gets round(L/h) >= 1 cells.
        cell: ``"tetrahedron"`` (6 per brick) or ``"hexahedron"``.
        comm: MPI communicator (default COMM_WORLD).

    Returns:
        FEMMesh whose faces are named xmin, xmax, ymin, ymax, zmin, zmax (tags 1..6).
    """
    comm = MPI.COMM_WORLD if comm is None else comm
    try:
        lo, hi = (np.asarray(c, dtype=float).reshape(3) for c in box)
    except (TypeError, ValueError):
        raise SceneError("fem.box", box, "must be ((x0, y0, z0), (x1, y1, z1)) in m") from None
    ext = hi - lo
    if not np.all(ext > 0):
        raise SceneError("fem.box", box, "needs x1 > x0, y1 > y0, z1 > z0")
    hs = np.broadcast_to(np.asarray(h, dtype=float), (3,))
    if not np.all(np.isfinite(hs) & (hs > 0)):
        raise SceneError("fem.h", h, "allowed 0 < h (m), one value or one per axis")
    cells = {"tetrahedron": dmesh.CellType.tetrahedron, "hexahedron": dmesh.CellType.hexahedron}
    if cell not in cells:
        raise SceneError("fem.cell", cell, f"known cells: {', '.join(cells)}")
    n = [max(1, int(round(e / hh))) for e, hh in zip(ext, hs)]
    msh = dmesh.create_box(comm, [lo.tolist(), hi.tolist()], n, cells[cell])
    tdim = msh.topology.dim
    fdim = tdim - 1
    msh.topology.create_connectivity(fdim, tdim)
    tol = 1e-9 * float(ext.max())
    found, tags = [], []
    for name, tag in BOX_FACES.items():
        axis = AXES[name[0]]
        x0 = lo[axis] if name.endswith("min") else hi[axis]
        f = dmesh.locate_entities_boundary(msh, fdim, lambda x, a=axis, c=x0: np.abs(x[a] - c) < tol)
        found.append(f)
        tags.append(np.full(f.size, tag, dtype=np.int32))
    idx = np.concatenate(found).astype(np.int32)
    val = np.concatenate(tags)
    order = np.argsort(idx, kind="stable")
    ft = dmesh.meshtags(msh, fdim, idx[order], val[order])
    log.info("box mesh %s cells of %s, %d x %d x %d", msh.topology.index_map(tdim).size_global, cell, *n)
    return FEMMesh(mesh=msh, facet_tags=ft, face_ids=dict(BOX_FACES))


def mesh_from_gmsh(model_or_path, comm: MPI.Comm | None = None, rank: int = 0, gdim: int = 3) -> FEMMesh:
    """Mesh, cell tags, facet tags and physical names from gmsh (``dolfinx.io.gmsh``).

    Args:
        model_or_path: a ``.msh`` file path, the ``gmsh`` module or ``gmsh.model`` (meshed,
            with physical groups: volumes become cell tags, surfaces facet tags).
        comm: MPI communicator (default COMM_WORLD).
        rank: rank holding the gmsh model.
        gdim: geometric dimension (3).

    Returns:
        FEMMesh with face_ids (dim-2 physical names) and cell_ids (dim-3 physical names).
    """
    from dolfinx.io import gmsh as dgmsh

    comm = MPI.COMM_WORLD if comm is None else comm
    if isinstance(model_or_path, (str, os.PathLike)):
        path = Path(model_or_path)
        if not path.is_file():
            raise SceneError("fem.mesh", str(path), "must name an existing gmsh .msh file")
        data = dgmsh.read_from_msh(str(path), comm, rank, gdim=gdim)
    else:
        model = getattr(model_or_path, "model", model_or_path)  # the gmsh module or gmsh.model
        data = dgmsh.model_to_mesh(model, comm, rank, gdim=gdim)
    tdim = data.mesh.topology.dim
    faces = {n: int(g.tag) for n, g in data.physical_groups.items() if g.dim == tdim - 1}
    vols = {n: int(g.tag) for n, g in data.physical_groups.items() if g.dim == tdim}
    data.mesh.topology.create_connectivity(tdim - 1, tdim)
    return FEMMesh(mesh=data.mesh, facet_tags=data.facet_tags, cell_tags=data.cell_tags, face_ids=faces, cell_ids=vols)


def _row_keys(rows: np.ndarray) -> np.ndarray:
    """One sortable key per row of node indices (order-free: the rows are sorted first)."""
    r = np.ascontiguousarray(np.sort(np.asarray(rows, np.int64), axis=1))
    return r.view(np.dtype((np.void, r.dtype.itemsize * r.shape[1]))).ravel()


def mesh_from_cells(
    nodes: np.ndarray,
    cells: np.ndarray,
    kind: str,
    cell_volume: np.ndarray,
    volume_names,
    faces: dict,
    comm: MPI.Comm | None = None,
) -> FEMMesh:
    """A dolfinx mesh from plain gmsh arrays, its cells tagged by volume and its faces by name
    (under MPI every rank passes the same arrays; dolfinx partitions the cells over ``comm``).

    Args:
        nodes: (N, 3) coordinates [m]; cells: (k, 4) tetrahedra or (k, 8) hexahedra in gmsh corner
            order, indexing ``nodes``; kind: ``"tetrahedron"`` or ``"hexahedron"``.
        cell_volume: (k,) index into ``volume_names`` per cell (cell tag = index + 1).
        faces: face name -> (m, 3 or 4) node indices; the mesh's boundary facets with these
            corners get the name's tag (1, 2, ... in order; a facet named twice keeps the first).
    """
    import basix.ufl
    import ufl
    from dolfinx.io.gmsh import cell_perm_array

    comm = MPI.COMM_WORLD if comm is None else comm
    used, local = np.unique(cells, return_inverse=True)
    local = local.reshape(cells.shape)
    ctype = {"tetrahedron": dmesh.CellType.tetrahedron, "hexahedron": dmesh.CellType.hexahedron}[kind]
    perm = np.asarray(cell_perm_array(ctype, cells.shape[1]))
    element = ufl.Mesh(basix.ufl.element("Lagrange", kind, 1, shape=(3,)))
    # every rank has the arrays; rank 0 hands them to dolfinx, which partitions the mesh
    first = comm.rank == 0
    topo = local[:, perm].astype(np.int64) if first else np.zeros((0, cells.shape[1]), np.int64)
    msh = dmesh.create_mesh(comm, topo, element, nodes[used] if first else np.zeros((0, 3)))
    tdim = msh.topology.dim
    fdim = tdim - 1
    msh.topology.create_connectivity(fdim, tdim)
    n_cells = msh.topology.index_map(tdim).size_local
    original = np.asarray(msh.topology.original_cell_index)[:n_cells]
    ct = dmesh.meshtags(
        msh, tdim, np.arange(n_cells, dtype=np.int32), (np.asarray(cell_volume)[original] + 1).astype(np.int32)
    )
    boundary = dmesh.exterior_facet_indices(msh.topology).astype(np.int32)
    geo = dmesh.entities_to_geometry(msh, fdim, boundary)
    inp = np.asarray(msh.geometry.input_global_indices, np.int64)
    keys = _row_keys(used[inp[geo]])  # the boundary facets as sorted model node indices
    order = np.argsort(keys)
    value = np.zeros(boundary.size, np.int32)
    face_ids = {}
    for tag, (name, rows) in enumerate(faces.items(), start=1):
        if not len(rows):
            continue
        want = _row_keys(rows)
        pos = np.searchsorted(keys[order], want)
        pos = np.minimum(pos, order.size - 1)
        hit = order[pos[keys[order][pos] == want]]
        hit = hit[value[hit] == 0]
        value[hit] = tag
        if comm.allreduce(int(hit.size), op=MPI.SUM):  # named where any rank has its facets
            face_ids[name] = tag
    mine = value > 0
    ft = dmesh.meshtags(msh, fdim, boundary[mine], value[mine])
    return FEMMesh(
        mesh=msh,
        facet_tags=ft,
        cell_tags=ct,
        face_ids=face_ids,
        cell_ids={name: k + 1 for k, name in enumerate(volume_names)},
    )
