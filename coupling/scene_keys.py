"""Keys the two forms of the ``[fem]`` section share (box grid: :mod:`coupling.scene_fem`; gmsh
volumes: :mod:`coupling.gmsh_scene`): unknown keys refused with the nearest known one, and the
discretisation (degree, lumping, output engine)."""

from __future__ import annotations

from dlsm_plugin.errors import SceneError, check_keys

LUMPINGS = ("auto", "rowsum", "hrz")
ENGINES = ("vtx", "xdmf")


def parse_discretisation(table: dict, key: str = "fem") -> tuple[int, str, str]:
    """(degree, lumping, engine) of a ``[fem]`` table, each checked against its allowed values."""
    degree = table.get("degree", 1)
    if isinstance(degree, bool) or degree not in (1, 2):
        raise SceneError(f"{key}.degree", degree, "allowed: 1, 2")
    lumping = table.get("lumping", "auto")
    if lumping not in LUMPINGS:
        raise SceneError(f"{key}.lumping", lumping, f"allowed: {', '.join(LUMPINGS)}")
    engine = table.get("engine", "vtx")
    if engine not in ENGINES:
        raise SceneError(f"{key}.engine", engine, f"allowed: {', '.join(ENGINES)}")
    return int(degree), lumping, engine


__all__ = ["ENGINES", "LUMPINGS", "check_keys", "parse_discretisation"]
