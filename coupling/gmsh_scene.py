"""A coupled scene drawn in gmsh: ``[fem] volumes`` are finite elements, the other physical volumes
particles (no dolfinx import here).

    [geometry]
    builder = "tunnel_jointed_rock.py:build"
    [fem]
    volumes = ["far_field"]     # these physical volumes are finite elements (the gmsh mesh)
    degree = 1                  # 1, or 2 (interface_h a multiple of 2 d)
    interface_h = 0.004         # FE size on the interface [m], a whole multiple of d (default d)
    # mesh = "far_field.msh"    # the FE mesh made elsewhere (its physical volumes of these names)

Interface rules (checked here, docs/theory-coupling.md "Interface rules"): the finite elements and
the particles meet on faces that lie on lattice planes, and the FE faces there form one uniform
grid per plane through lattice nodes -- squares (hexahedra) or squares cut by parallel diagonals
(tetrahedra; gmsh's transfinite "Left" surfaces), of side h a whole multiple of d. Then the lattice
points on a face carry exactly the consistent nodal forces of a uniform stress (the patch test).
When the model is meshed here the interface surfaces are made so (geometry.gmsh_file.StructuredInterface);
a mesh given as a file must already be so. Joints must lie in the particle volumes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.geometry.gmsh import TET_FACES, GmshDomain, GmshModel, check_name, single_faces

from .scene_keys import check_keys, parse_discretisation

GMSH_FEM_KEYS = {"volumes", "degree", "lumping", "interface_h", "mesh", "engine"}
BOX_ONLY_KEYS = {"h", "cell", "regions"}

#: Faces of a hexahedron (gmsh corner order), as corner positions (a tetrahedron's: TET_FACES).
HEX_FACES = np.array([[0, 3, 2, 1], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7], [4, 5, 6, 7]])


@dataclass(frozen=True)
class FEMCells:
    """The finite-element cells of a coupled gmsh scene, as plain arrays.

    Attributes:
        nodes: (N, 3) coordinates [m] (of the whole model: cells index into it).
        cells: (k, 4) tetrahedra or (k, 8) hexahedra (gmsh corner order).
        kind: ``"tetrahedron"`` or ``"hexahedron"``.
        volume: (k,) index into ``names`` of each cell's physical volume.
        names: the FEM volume names.
        model: the gmsh model the cells come from (its physical surfaces tag the FE faces).
    """

    nodes: np.ndarray
    cells: np.ndarray
    kind: str
    volume: np.ndarray
    names: tuple[str, ...]
    model: GmshModel

    def boundary_faces(self) -> tuple[np.ndarray, np.ndarray]:
        """(faces, cell): the faces (k, 3 or 4 node indices, outward order) that belong to one cell."""
        return single_faces(self.cells, TET_FACES if self.kind == "tetrahedron" else HEX_FACES)


@dataclass(frozen=True)
class GmshFEMSpec:
    """A validated ``[fem]`` section of a gmsh scene.

    Attributes:
        volumes: the physical volumes that are finite elements.
        degree, lumping, engine: as :class:`coupling.scene_fem.FEMSpec`.
        interface_h: the FE size on the interface [m] (a whole multiple of d).
        mesh: a .msh file holding the FE mesh (None: the geometry's own mesh of ``volumes``).
        cells: the finite-element cells (from the geometry or ``mesh``).
        interface: (k, 3 or 4) node indices of the FE faces shared with the particles.
        particle_volumes: the geometry's other physical volumes.
    """

    volumes: tuple[str, ...]
    degree: int
    lumping: str
    interface_h: float
    mesh: str | None
    cells: FEMCells
    interface: np.ndarray
    particle_volumes: tuple[str, ...]
    engine: str = "vtx"

    def summary(self) -> dict:
        return {
            "fem_volumes": list(self.volumes),
            "fem_cell": self.cells.kind,
            "fem_degree": self.degree,
            "fem_interface_h": self.interface_h,
            "fem_mesh": self.mesh,
        }


def fem_cells(model: GmshModel, volumes: tuple[str, ...], key: str) -> FEMCells:
    """The cells of the physical ``volumes`` of ``model``: all tetrahedra or all hexahedra."""
    tets = [np.zeros((0, 4), np.int64)]
    hexes = [np.zeros((0, 8), np.int64)]
    tet_vol, hex_vol = [], []
    for k, name in enumerate(volumes):
        h = model.hexahedra.get(name)
        if h is not None and len(h):
            hexes.append(h)
            hex_vol.append(np.full(len(h), k))
            if len(model.volumes[name]) != 6 * len(h):  # tetrahedra beside the hexahedra
                raise SceneError(key, name, "mixes tetrahedra and hexahedra: mesh a volume with one cell kind")
        else:
            tets.append(model.volumes[name])
            tet_vol.append(np.full(len(model.volumes[name]), k))
    t, h = np.concatenate(tets), np.concatenate(hexes)
    if len(t) and len(h):
        raise SceneError(key, list(volumes), "mix tetrahedra and hexahedra: mesh all of them with one cell kind")
    if len(h):
        return FEMCells(model.nodes, h, "hexahedron", np.concatenate(hex_vol), volumes, model)
    if not len(t):
        raise SceneError(key, list(volumes), "hold no finite element (no tetrahedron or hexahedron)")
    return FEMCells(model.nodes, t, "tetrahedron", np.concatenate(tet_vol), volumes, model)


def interface_faces(cells: FEMCells, geometry: GmshDomain, particle_volumes: tuple[str, ...]) -> np.ndarray:
    """The FE boundary faces with a particle volume of ``geometry`` right outside them."""
    faces, owner = cells.boundary_faces()
    if not len(faces) or not particle_volumes:
        return faces[:0]
    x = cells.nodes
    cen = x[faces].mean(axis=1)
    nrm = np.cross(x[faces[:, 1]] - x[faces[:, 0]], x[faces[:, 2]] - x[faces[:, 0]])
    size = np.sqrt(np.linalg.norm(nrm, axis=1))
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
    inward = x[cells.cells[owner]].mean(axis=1) - cen
    nrm[np.einsum("ij,ij->i", nrm, inward) > 0] *= -1.0
    outside = geometry.locate(cen + 0.05 * size[:, None] * nrm)
    pid = np.array([geometry.volume_names.index(v) for v in particle_volumes])
    return faces[np.isin(outside, pid)]


def check_interface(
    faces: np.ndarray, nodes: np.ndarray, d: float, origin, rotation_deg: float, degree: int, key: str
) -> float:
    """Refuse an interface that breaks the rules of the module docstring; return its FE size h [m].

    Every face must have its corners on lattice nodes of one lattice plane and be an axis-aligned
    square cell (hexahedra) or half of one cut by its diagonal (tetrahedra) of side m d; the cells
    of one plane share m and, for triangles, the direction of the diagonal.
    """
    if not len(faces):
        return 0.0
    c, s = np.cos(np.radians(rotation_deg)), np.sin(np.radians(rotation_deg))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    q = (nodes[faces] - np.asarray(origin, float)) @ rot / d  # (k, corners, 3) lattice coordinates
    qi = np.round(q)

    def refuse(mask, why: str):
        bad = np.flatnonzero(mask)
        where = np.round(nodes[faces[bad[0]]], 9).tolist()
        raise SceneError(
            key,
            f"{bad.size} of {len(faces)} interface faces",
            f"{why} (first at corners {where} m); the interface rules: faces on lattice planes, FE "
            "nodes on lattice nodes, one uniform grid of side a whole multiple of d per plane "
            "(gmsh: transfinite interface surfaces, arrangement 'Left'), see docs/user-guide-coupling.md",
        )

    off = np.abs(q - qi).max(axis=(1, 2)) > 1e-6
    if off.any():
        refuse(off, "have corners off the lattice nodes (lattice.origin + whole multiples of d)")
    span = qi.max(axis=1) - qi.min(axis=1)  # (k, 3)
    flat = span == 0
    if np.any(flat.sum(axis=1) != 1):
        refuse(flat.sum(axis=1) != 1, "do not lie on a lattice plane")
    axis = np.argmax(flat, axis=1)
    inplane = np.array([[1, 2], [0, 2], [0, 1]])[axis]
    rows = np.arange(len(faces))
    ma, mb = span[rows, inplane[:, 0]], span[rows, inplane[:, 1]]
    ncorner = faces.shape[1]
    if ncorner == 3:
        # a half square: exactly one corner shares neither in-plane coordinate with the others'
        # hypotenuse; its direction is +1 when the hypotenuse runs (min, min)-(max, max)
        qa = qi[rows[:, None], np.arange(3)[None, :], inplane[:, :1]].reshape(-1, 3)
        qb = qi[rows[:, None], np.arange(3)[None, :], inplane[:, 1:]].reshape(-1, 3)
        lo_a, lo_b = qa.min(axis=1, keepdims=True), qb.min(axis=1, keepdims=True)
        corner = (qa == lo_a).astype(int) * 2 + (qb == lo_b)  # 3: (min, min), 0: (max, max), 2, 1
        has = np.stack([(corner == v).any(axis=1) for v in range(4)], axis=1)
        shape_ok = (has.sum(axis=1) == 3) & (ma == mb)
        if not shape_ok.all():
            refuse(~shape_ok, "are not half squares with their legs along the lattice axes")
        direction = np.where(has[:, 0] & has[:, 3], 1, -1)  # hypotenuse (min, min)-(max, max): +1
    else:
        rect = np.ones(len(faces), bool)
        for k in range(4):
            for a in (0, 1):
                col = inplane[:, a]
                v = qi[rows, k, col]
                rect &= (v == qi[rows].min(axis=1)[rows, col]) | (v == qi[rows].max(axis=1)[rows, col])
        shape_ok = rect & (ma == mb)
        if not shape_ok.all():
            refuse(~shape_ok, "are not squares with their sides along the lattice axes")
        direction = np.zeros(len(faces), int)
    plane = qi[rows, 0, axis]
    group = np.stack([axis, plane], axis=1)
    _, gid = np.unique(group, axis=0, return_inverse=True)
    gid = gid.ravel()
    for g in range(int(gid.max()) + 1):
        mine = gid == g
        m = ma[mine]
        if np.ptp(m) != 0 or np.ptp(direction[mine]) != 0:
            refuse(mine, "of one lattice plane are not one uniform grid (cell sizes or diagonals differ)")
        a0 = qi[rows[mine], :, inplane[mine, 0]].min(axis=1)
        b0 = qi[rows[mine], :, inplane[mine, 1]].min(axis=1)
        if np.ptp(np.mod(a0, m[0])) != 0 or np.ptp(np.mod(b0, m[0])) != 0:
            refuse(mine, "of one lattice plane do not lie on one grid")
    m_all = np.unique(ma)
    if degree == 2 and np.any(m_all % 2):
        raise SceneError(
            "fem.degree", degree, "degree 2 next to particles needs interface cells of side a multiple of 2 d"
        )
    return float(m_all.max() * d)


def check_joints(scene, geometry: GmshDomain, cells: FEMCells) -> None:
    """Refuse joints that enter a finite-element volume (joints must lie in the particle volumes)."""
    fem_ids = np.array([geometry.volume_names.index(v) for v in cells.names if v in geometry.volume_names])
    x = cells.nodes
    for k, jt in enumerate(scene.joints):
        if jt.surface:
            tri = geometry.triangles(jt.surface)
            inside = geometry.locate(tri.mean(axis=1))
            if np.isin(inside, fem_ids).any():
                raise SceneError(
                    f"joints[{k}].surface",
                    jt.surface,
                    "enters the finite-element volumes "
                    f"{list(cells.names)}: joints must lie in the particle volumes (fem.volumes)",
                )
            continue
        side = (x[cells.cells] - np.asarray(jt.point)) @ np.asarray(jt.normal)  # (k, corners)
        tol = 1e-9 * float(np.ptp(x, axis=0).max())
        if np.any((side.min(axis=1) < -tol) & (side.max(axis=1) > tol)):
            raise SceneError(
                f"joints[{k}]",
                {"point": list(jt.point), "normal": list(jt.normal)},
                f"crosses the finite-element volumes {list(cells.names)}: a persistent joint plane cuts "
                "them; give the joint as a gmsh surface inside the particle volumes",
            )


def parse_gmsh_fem(table: dict, scene, key: str = "fem") -> GmshFEMSpec:
    """Validate the ``[fem]`` table of a gmsh scene (see the module docstring)."""
    from dlsm_plugin.geometry.gmsh_file import load_gmsh_model, resolve_path

    geometry: GmshDomain = scene.geometry
    for k in BOX_ONLY_KEYS & set(table):
        raise SceneError(
            f"{key}.{k}",
            table[k],
            "is for box scenes: with [geometry] the finite elements are the gmsh mesh of fem.volumes",
        )
    check_keys(key, table, GMSH_FEM_KEYS)
    vols = table.get("volumes")
    if not isinstance(vols, list) or not vols or not all(isinstance(v, str) for v in vols):
        raise SceneError(f"{key}.volumes", vols, "must list the physical volumes that are finite elements")
    for v in vols:
        check_name(geometry, f"{key}.volumes", v, "volume")
    volumes = tuple(dict.fromkeys(vols))
    degree, lumping, engine = parse_discretisation(table, key)
    d = scene.diameter
    h = require_range(f"{key}.interface_h", table.get("interface_h", d), 0.0, None)
    m = round(h / d)
    if m < 1 or abs(h / d - m) > 1e-6:
        raise SceneError(f"{key}.interface_h", h, f"must be a whole multiple (>= 1) of lattice.diameter d = {d:g} m")
    if degree == 2 and m % 2:
        raise SceneError(
            f"{key}.degree", degree, f"degree 2 next to particles needs fem.interface_h a multiple of 2 d (h/d = {m})"
        )
    if scene.jitter:
        raise SceneError(
            "lattice.jitter", scene.jitter, "must be 0 with a [fem] section (the interface particles sit on FE nodes)"
        )
    particle_volumes = tuple(v for v in geometry.volume_names if v not in volumes)

    mesh = table.get("mesh")
    model = geometry.model
    if mesh is not None:
        base = Path(scene.path).parent if scene.path else Path(".")
        path = resolve_path(mesh, base, f"{key}.mesh")
        if path.suffix.lower() != ".msh":
            raise SceneError(f"{key}.mesh", mesh, "must be a gmsh .msh file")
        model = load_gmsh_model(str(path), None, base)
        for v in volumes:
            if v not in model.volumes:
                raise SceneError(
                    f"{key}.mesh", mesh, f"has no physical volume '{v}' (it has: {', '.join(model.volumes) or 'none'})"
                )
    cells = fem_cells(model, volumes, f"{key}.mesh" if mesh else f"{key}.volumes")
    if mesh is not None:  # the file's cells must fill the geometry's FEM volumes
        in_file = GmshDomain(model)  # its tetrahedra (hexahedra split) give the volumes
        vol = sum(in_file.volume_of(v) for v in volumes)
        want = sum(geometry.volume_of(v) for v in volumes)
        if abs(vol - want) > 1e-3 * want:
            raise SceneError(
                f"{key}.mesh", mesh, f"fills {vol:.6g} m^3, the geometry's volumes {list(volumes)} {want:.6g} m^3"
            )
    faces = interface_faces(cells, geometry, particle_volumes)
    if particle_volumes and len(faces):
        if scene.lattice_origin is None:
            raise SceneError(
                "lattice.origin",
                None,
                "is required with [fem] volumes: a lattice node the interface grid passes through",
            )
        check_interface(
            faces,
            cells.nodes,
            d,
            scene.lattice_origin,
            scene.rotation_deg,
            int(degree),
            f"{key}.mesh" if mesh else f"{key}.volumes",
        )
    check_joints(scene, geometry, cells)
    return GmshFEMSpec(volumes, int(degree), lumping, float(h), mesh, cells, faces, particle_volumes, engine)


__all__ = ["FEMCells", "GmshFEMSpec", "parse_gmsh_fem", "check_interface", "interface_faces", "fem_cells"]
