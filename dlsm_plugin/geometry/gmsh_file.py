"""Loading a gmsh model: a ``.geo`` script (meshed here), a ``.msh`` file, or a Python builder
(``"file.py:function"``) that makes it with the gmsh API; read into plain arrays
(:class:`~dlsm_plugin.geometry.gmsh.GmshModel`), cached per file version and options.

gmsh itself is imported only inside :func:`load_gmsh_model` (optional dependency).

A coupled scene (``[fem] volumes``) asks for a structured interface: the surfaces between its
finite-element volumes and the particle volumes are meshed as transfinite grids of spacing
``h`` (a whole multiple of the lattice spacing d) through lattice nodes, with all triangle
diagonals one way (``"Left"``), so the interface particles sit on the FE faces the way the patch
test needs (docs/theory-coupling.md, "Interface rules"). :class:`StructuredInterface` is that
request; a surface that cannot be such a grid (not a rectangle on a lattice plane, corners off the
lattice nodes, sides not whole multiples of h) is refused with the key to change.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

from dataclasses import dataclass

from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.gmsh import GmshDomain, GmshModel

# ----------------------------------------------------------------------------------------------
# Loading (.geo, .msh, Python builder), cached per file version
# ----------------------------------------------------------------------------------------------

_CACHE: dict = {}
_TET_TYPES = {4: 4, 11: 4, 29: 4, 30: 4}  # gmsh element type -> corner nodes used
_HEX_TYPES = {5: 8, 12: 8, 17: 8}  # hexahedra (8, 27, 20 nodes): their 8 corners
#: The six tetrahedra of a hexahedron (gmsh corner order) around its 0-6 diagonal: the volumes
#: are located through tetrahedra, so a hexahedral volume is split for that only.
_HEX_TETS = np.array([[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6], [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]])
_QUAD_TYPES = {3: 4, 10: 4, 16: 4}  # quadrangles (4, 9, 8 nodes): their 4 corners
_QUAD_TRIS = np.array([[0, 1, 2], [0, 2, 3]])


@dataclass(frozen=True)
class StructuredInterface:
    """Mesh the surfaces between ``volumes`` and the other physical volumes as lattice-aligned grids.

    Attributes:
        volumes: the physical volumes on one side (a coupled scene's ``fem.volumes``).
        spacing: the grid spacing h [m] (a whole multiple of ``diameter``).
        diameter: the lattice spacing d [m].
        origin: a lattice node [m] (the scene's ``lattice.origin``; None: the model's min corner).
        rotation_deg: the lattice's rotation about z.
        key: the scene key of ``spacing`` (for errors).
    """

    volumes: tuple[str, ...]
    spacing: float
    diameter: float
    origin: tuple[float, float, float] | None = None
    rotation_deg: float = 0.0
    key: str = "fem.interface_h"


_TRI_TYPES = {2: 3, 9: 3, 20: 3, 21: 3}


def resolve_path(spec: str, base_dir: Path, key: str) -> Path:
    """A file relative to the scene's folder (then to the working folder)."""
    if not isinstance(spec, str) or not spec:
        raise SceneError(key, spec, "must be a file name (string)")
    for base in (Path(base_dir), Path.cwd()):
        p = (base / spec).resolve()
        if p.is_file():
            return p
    raise SceneError(key, spec, f"no such file (looked in {Path(base_dir).resolve()} and {Path.cwd()})")


def load_gmsh_model(
    gmsh_file: str | None = None,
    builder: str | None = None,
    base_dir: Path | str = ".",
    mesh_size: float | None = None,
    parameters: dict | None = None,
    structured: StructuredInterface | None = None,
) -> GmshModel:
    """Read a gmsh model (``.geo`` meshed here, ``.msh``) or build one with ``"file.py:function"``.

    The builder is called as ``function(**parameters)`` with gmsh initialised and an empty model;
    it creates the geometry and the physical groups, and may mesh it (else it is meshed here).
    ``structured``: the interface surfaces to mesh as lattice-aligned grids (the model is then
    meshed here again, with the builder's other mesh settings kept).

    Raises :class:`SceneError` naming ``geometry.gmsh`` / ``geometry.builder`` when the file is
    missing or gmsh cannot read it, and when the model has no physical volume.
    """
    base_dir = Path(base_dir)
    if (gmsh_file is None) == (builder is None):
        raise SceneError("geometry", {"gmsh": gmsh_file, "builder": builder}, "give exactly one of gmsh or builder")
    if gmsh_file is not None:
        key = "geometry.gmsh"
        path = resolve_path(gmsh_file, base_dir, key)
        if path.suffix.lower() not in (".geo", ".msh"):
            raise SceneError(key, gmsh_file, "must be a .geo or .msh file")
        func = None
    else:
        key = "geometry.builder"
        if not isinstance(builder, str) or ":" not in builder:
            raise SceneError(key, builder, "must be 'file.py:function'")
        fname, func = builder.rsplit(":", 1)
        path = resolve_path(fname, base_dir, key)
        if path.suffix != ".py" or not func.isidentifier():
            raise SceneError(key, builder, "must be 'file.py:function'")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    cache_key = (
        str(path),
        digest,
        func,
        mesh_size,
        json.dumps(parameters or {}, sort_keys=True, default=str),
        structured,
    )
    if cache_key in _CACHE:
        return _CACHE[cache_key]
    try:
        import gmsh
    except ImportError:  # pragma: no cover - optional dependency
        raise SceneError(key, str(path), "needs the gmsh Python package (pip install dlsm-plugin[gmsh])") from None
    started = not gmsh.isInitialized()
    if started:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("dlsm")
        if mesh_size is not None:
            gmsh.option.setNumber("Mesh.MeshSizeMax", float(mesh_size))
        if func is None:
            try:
                gmsh.open(str(path))
            except Exception as exc:
                raise SceneError(key, gmsh_file, f"gmsh could not read it ({exc})") from None
        else:
            assert builder is not None  # func comes from builder
            _run_builder(path, func, builder, key, parameters or {})
        if gmsh.model.getDimension() < 3 and not gmsh.model.getEntities(3):
            raise SceneError(key, gmsh_file or builder, "the model has no volume (dimension 3 entity)")
        remesh = False
        if structured is not None:
            remesh = _structure_interfaces(gmsh, structured)
        if remesh or not _has_elements(gmsh, 3):
            if remesh and _has_elements(gmsh, 3):
                gmsh.model.mesh.clear()
            if mesh_size is not None:
                b = np.array(gmsh.model.getBoundingBox(-1, -1), float)
                n_est = float(np.prod(np.maximum(b[3:] - b[:3], mesh_size))) / mesh_size**3 * 6.0
                if n_est > 2e7:
                    raise SceneError(
                        "geometry.mesh_size",
                        mesh_size,
                        f"would make about {n_est:.2g} tetrahedra "
                        f"for a model of {np.round(b[3:] - b[:3], 6).tolist()} m; use a larger size",
                    )
            try:
                gmsh.model.mesh.generate(3)
            except Exception as exc:
                raise SceneError(key, gmsh_file or builder, f"gmsh could not mesh it ({exc})") from None
        model = _extract(gmsh, str(path))
    finally:
        if started:
            gmsh.finalize()
    if not model.volumes:
        raise SceneError(key, gmsh_file or builder, 'defines no physical volume (Physical Volume("name") = {...})')
    _CACHE[cache_key] = model
    return model


def _run_builder(path: Path, func: str, spec: str, key: str, parameters: dict) -> None:
    name = f"_dlsm_builder_{hashlib.sha1(str(path).encode()).hexdigest()[:12]}"
    modspec = importlib.util.spec_from_file_location(name, path)
    assert modspec is not None and modspec.loader is not None  # a .py path has a source loader
    module = importlib.util.module_from_spec(modspec)
    sys.modules[name] = module
    try:
        modspec.loader.exec_module(module)
        fn = getattr(module, func, None)
        if fn is None or not callable(fn):
            raise SceneError(key, spec, f"{path.name} has no function '{func}'")
        fn(**parameters)
    except SceneError:
        raise
    except Exception as exc:
        raise SceneError(key, spec, f"the builder raised {type(exc).__name__}: {exc}") from None
    finally:
        sys.modules.pop(name, None)
    import gmsh

    gmsh.model.occ.synchronize()
    gmsh.model.geo.synchronize()


def _structure_interfaces(gmsh, req: StructuredInterface) -> bool:
    """Transfinite grids of spacing ``req.spacing`` on the surfaces between ``req.volumes`` and the
    other physical volumes (:func:`structure_surfaces`); True when there is such a surface."""
    groups: dict[str, set[int]] = {}
    for _, ptag in gmsh.model.getPhysicalGroups(3):
        name = gmsh.model.getPhysicalName(3, ptag) or str(ptag)
        groups.setdefault(name, set()).update(int(e) for e in gmsh.model.getEntitiesForPhysicalGroup(3, ptag))
    side = set().union(*(v for n, v in groups.items() if n in req.volumes))
    other = set().union(*(v for n, v in groups.items() if n not in req.volumes))
    if not side or not other:
        return False
    if req.origin is None:
        raise SceneError(
            "lattice.origin", None, "is required with [fem] volumes: a lattice node the interface grids pass through"
        )
    surfaces = []
    for _, surf in gmsh.model.getEntities(2):
        up = {int(v) for v in gmsh.model.getAdjacencies(2, surf)[0]}
        if up & side and up & other:
            surfaces.append(int(surf))
    structure_surfaces(surfaces, req)
    return bool(surfaces)


def structure_surfaces(surfaces, req: StructuredInterface) -> None:
    """Make the gmsh surfaces ``surfaces`` (entity tags of the current model, before meshing)
    transfinite grids of spacing ``req.spacing`` through the lattice nodes, diagonals "Left"
    from their corners in tag order (a builder may call it for surfaces it wants so, e.g. the same
    grid in an all-FEM reference). Refuses a surface that is not a rectangle on a lattice plane
    with lattice-node corners and sides whole multiples of the spacing."""
    import gmsh

    c, s_ = np.cos(np.radians(req.rotation_deg)), np.sin(np.radians(req.rotation_deg))
    rot = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    origin = np.asarray(req.origin if req.origin is not None else (0.0, 0.0, 0.0), float)
    d, h = req.diameter, req.spacing
    if round(h / d) < 1 or abs(h / d - round(h / d)) > 1e-6:
        raise SceneError(req.key, h, f"must be a whole multiple (>= 1) of lattice.diameter d = {d:g} m")
    for surf in surfaces:
        curves = [abs(int(t)) for _, t in gmsh.model.getBoundary([(2, surf)], oriented=False)]
        points = sorted({abs(int(t)) for _, t in gmsh.model.getBoundary([(2, surf)], oriented=False, recursive=True)})
        xyz = np.array([gmsh.model.getValue(0, p, []) for p in points], float).reshape(-1, 3)
        q = (xyz - origin) @ rot / d  # lattice coordinates of the corners
        flat = [a for a in range(3) if np.ptp(q[:, a]) < 1e-6]
        inplane = [a for a in range(3) if a not in flat]
        ok = (
            len(curves) == 4
            and len(points) == 4
            and all(gmsh.model.getType(1, t) == "Line" for t in curves)
            and len(flat) == 1
            and bool(np.all(np.abs(q - np.round(q)) < 1e-6))
            and all(np.unique(np.round(q[:, a])).size == 2 for a in inplane)
        )
        if not ok:
            raise SceneError(
                "fem.volumes",
                list(req.volumes),
                f"the interface surface {surf} between finite elements and particles (corners "
                f"{np.round(xyz, 9).tolist()} m) must be a rectangle on a lattice plane with its corners "
                f"on lattice nodes (lattice.origin + whole multiples of d = {d:g} m along the lattice "
                "axes): make the particle volumes boxes on lattice planes",
            )
        n_along = {}
        for a in inplane:
            span = float(np.ptp(q[:, a])) * d
            n = round(span / h)
            if n < 1 or abs(span / h - n) > 1e-6:
                raise SceneError(
                    req.key,
                    h,
                    f"must divide the interface surface {surf} ({span:g} m along lattice axis "
                    f"{'xyz'[a]}) into whole cells (L/h = {span / h:.6g})",
                )
            n_along[a] = n
        for t in curves:
            ends = [abs(int(p)) for _, p in gmsh.model.getBoundary([(1, t)], oriented=False)]
            e = (np.array([gmsh.model.getValue(0, p, []) for p in ends], float) - origin) @ rot / d
            gmsh.model.mesh.setTransfiniteCurve(t, n_along[int(np.argmax(np.abs(e[1] - e[0])))] + 1)
        gmsh.model.mesh.setTransfiniteSurface(surf, "Left", points)


def _has_elements(gmsh, dim: int) -> bool:
    for _, tag in gmsh.model.getEntities(dim):
        types, _, _ = gmsh.model.mesh.getElements(dim, tag)
        if len(types):
            return True
    return False


def _extract(gmsh, source: str) -> GmshModel:
    """Nodes and the physical groups' elements: tetrahedra and triangles (hexahedra split into six
    tetrahedra, quadrangles into two triangles, for the geometric questions), and the hexahedra and
    quadrangles themselves (a hexahedral finite-element mesh)."""
    tags, coords, _ = gmsh.model.mesh.getNodes()
    tags = np.asarray(tags, np.int64)
    nodes = np.asarray(coords, float).reshape(-1, 3)
    index = np.full(int(tags.max()) + 1 if tags.size else 1, -1, np.int64)
    index[tags] = np.arange(tags.size)
    volumes: dict[str, np.ndarray] = {}
    surfaces: dict[str, np.ndarray] = {}
    surface_blocks: dict[str, list] = {}
    hexes: dict[str, np.ndarray] = {}
    quads: dict[str, np.ndarray] = {}
    for dim, ptag in gmsh.model.getPhysicalGroups():
        if dim not in (2, 3):
            continue
        name = gmsh.model.getPhysicalName(dim, ptag) or str(ptag)
        simplex, cube = (_TET_TYPES, _HEX_TYPES) if dim == 3 else (_TRI_TYPES, _QUAD_TYPES)
        blocks, native = [], []
        for ent in gmsh.model.getEntitiesForPhysicalGroup(dim, ptag):
            types, _, enodes = gmsh.model.mesh.getElements(dim, int(ent))
            ent_blocks = []
            for etype, en in zip(types, enodes):
                etype = int(etype)
                if etype not in simplex and etype not in cube:
                    continue
                nper = gmsh.model.mesh.getElementProperties(etype)[3]
                corners = simplex.get(etype) or cube[etype]
                conn = index[np.asarray(en, np.int64).reshape(-1, nper)[:, :corners]]
                if etype in cube:
                    native.append(conn)
                    conn = conn[:, _HEX_TETS if dim == 3 else _QUAD_TRIS].reshape(-1, 4 if dim == 3 else 3)
                ent_blocks.append(conn)
            if ent_blocks:
                blocks.append(np.concatenate(ent_blocks))
                if dim == 2:
                    surface_blocks.setdefault(name, []).append(blocks[-1])
        arr = np.concatenate(blocks) if blocks else np.zeros((0, 4 if dim == 3 else 3), np.int64)
        target = volumes if dim == 3 else surfaces
        target[name] = np.concatenate([target[name], arr]) if name in target else arr
        if native:
            cubes = hexes if dim == 3 else quads
            cubes[name] = np.concatenate(([cubes[name]] if name in cubes else []) + native)
    return GmshModel(
        nodes=nodes,
        volumes=volumes,
        surfaces=surfaces,
        source=source,
        surface_blocks=surface_blocks,
        hexahedra=hexes,
        quadrangles=quads,
    )


def load_domain(table: dict, base_dir: Path | str = ".", structured: StructuredInterface | None = None) -> GmshDomain:
    """The ``[geometry]`` table of a scene -> :class:`GmshDomain` (validated); ``structured``: see
    :func:`load_gmsh_model`."""
    mesh_size = table.get("mesh_size")
    if mesh_size is not None:
        from dlsm_plugin.errors import require_range

        mesh_size = require_range("geometry.mesh_size", mesh_size, 0.0, None)
    params = table.get("parameters", {})
    if not isinstance(params, dict):
        raise SceneError("geometry.parameters", params, "must be a table of keyword arguments for the builder")
    if params and "builder" not in table:
        raise SceneError("geometry.parameters", params, "are arguments for a builder; a gmsh file takes none")
    model = load_gmsh_model(table.get("gmsh"), table.get("builder"), base_dir, mesh_size, params, structured)
    key = "geometry.gmsh" if "gmsh" in table else "geometry.builder"
    for name, tets in model.volumes.items():
        if len(tets) == 0:
            raise SceneError(
                key, table.get("gmsh") or table.get("builder"), f"physical volume '{name}' is empty (no tetrahedra)"
            )
    return GmshDomain(model)


__all__ = ["StructuredInterface", "resolve_path", "load_gmsh_model", "load_domain", "structure_surfaces"]
