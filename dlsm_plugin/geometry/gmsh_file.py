"""Loading a gmsh model: a ``.geo`` script (meshed here), a ``.msh`` file, or a Python builder
(``"file.py:function"``) that makes it with the gmsh API; read into plain arrays
(:class:`~dlsm_plugin.geometry.gmsh.GmshModel`), cached per file version and options.

gmsh itself is imported only inside :func:`load_gmsh_model` (optional dependency).
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.gmsh import GmshDomain, GmshModel

# ----------------------------------------------------------------------------------------------
# Loading (.geo, .msh, Python builder), cached per file version
# ----------------------------------------------------------------------------------------------

_CACHE: dict = {}
_TET_TYPES = {4: 4, 11: 4, 29: 4, 30: 4}  # gmsh element type -> corner nodes used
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
) -> GmshModel:
    """Read a gmsh model (``.geo`` meshed here, ``.msh``) or build one with ``"file.py:function"``.

    The builder is called as ``function(**parameters)`` with gmsh initialised and an empty model;
    it creates the geometry and the physical groups, and may mesh it (else it is meshed here).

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
    cache_key = (str(path), digest, func, mesh_size, json.dumps(parameters or {}, sort_keys=True, default=str))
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
        if not _has_elements(gmsh, 3):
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


def _has_elements(gmsh, dim: int) -> bool:
    for _, tag in gmsh.model.getEntities(dim):
        types, _, _ = gmsh.model.mesh.getElements(dim, tag)
        if len(types):
            return True
    return False


def _extract(gmsh, source: str) -> GmshModel:
    tags, coords, _ = gmsh.model.mesh.getNodes()
    tags = np.asarray(tags, np.int64)
    nodes = np.asarray(coords, float).reshape(-1, 3)
    index = np.full(int(tags.max()) + 1 if tags.size else 1, -1, np.int64)
    index[tags] = np.arange(tags.size)
    volumes: dict[str, np.ndarray] = {}
    surfaces: dict[str, np.ndarray] = {}
    surface_blocks: dict[str, list] = {}
    for dim, ptag in gmsh.model.getPhysicalGroups():
        if dim not in (2, 3):
            continue
        name = gmsh.model.getPhysicalName(dim, ptag) or str(ptag)
        table = _TET_TYPES if dim == 3 else _TRI_TYPES
        blocks = []
        for ent in gmsh.model.getEntitiesForPhysicalGroup(dim, ptag):
            types, _, enodes = gmsh.model.mesh.getElements(dim, int(ent))
            ent_blocks = []
            for etype, en in zip(types, enodes):
                etype = int(etype)
                if etype not in table:
                    continue
                nper = gmsh.model.mesh.getElementProperties(etype)[3]
                conn = np.asarray(en, np.int64).reshape(-1, nper)[:, : table[etype]]
                ent_blocks.append(index[conn])
            if ent_blocks:
                blocks.append(np.concatenate(ent_blocks))
                if dim == 2:
                    surface_blocks.setdefault(name, []).append(blocks[-1])
        arr = np.concatenate(blocks) if blocks else np.zeros((0, 4 if dim == 3 else 3), np.int64)
        target = volumes if dim == 3 else surfaces
        target[name] = np.concatenate([target[name], arr]) if name in target else arr
    return GmshModel(nodes=nodes, volumes=volumes, surfaces=surfaces, source=source, surface_blocks=surface_blocks)


def load_domain(table: dict, base_dir: Path | str = ".") -> GmshDomain:
    """The ``[geometry]`` table of a scene -> :class:`GmshDomain` (validated)."""
    mesh_size = table.get("mesh_size")
    if mesh_size is not None:
        from dlsm_plugin.errors import require_range

        mesh_size = require_range("geometry.mesh_size", mesh_size, 0.0, None)
    params = table.get("parameters", {})
    if not isinstance(params, dict):
        raise SceneError("geometry.parameters", params, "must be a table of keyword arguments for the builder")
    if params and "builder" not in table:
        raise SceneError("geometry.parameters", params, "are arguments for a builder; a gmsh file takes none")
    model = load_gmsh_model(table.get("gmsh"), table.get("builder"), base_dir, mesh_size, params)
    key = "geometry.gmsh" if "gmsh" in table else "geometry.builder"
    for name, tets in model.volumes.items():
        if len(tets) == 0:
            raise SceneError(
                key, table.get("gmsh") or table.get("builder"), f"physical volume '{name}' is empty (no tetrahedra)"
            )
    return GmshDomain(model)


__all__ = ["resolve_path", "load_gmsh_model", "load_domain"]
