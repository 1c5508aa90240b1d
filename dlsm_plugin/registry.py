"""Named parts, registered through entry points (``importlib.metadata``), the built-in ones too.

A group is an entry-point group of the installed distributions; a third-party package adds a part
by declaring it in its own pyproject.toml, e.g.

    [project.entry-points."dlsm_plugin.pulses"]
    gaussian = "my_package.pulses:Gaussian"

and a scene then names it (``[source] pulse = "gaussian"``). An unknown name is refused with the
known names listed. Groups in use: ``dlsm_plugin.sources.pulses`` (a pulse class with a ``from_params``
classmethod, see :mod:`dlsm_plugin.sources.pulses`).

:func:`register` adds a part for this process only (tests, notebooks): the registry's test hook.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from dlsm_plugin.errors import SceneError

PULSES = "dlsm_plugin.pulses"
REGIONS = "dlsm_plugin.regions"  # model builders: build(scene) -> a solver Model
SCENE_SECTIONS = "dlsm_plugin.scene_sections"  # scene sections the core does not know ([fem])
BOUNDARIES = "dlsm_plugin.boundaries"  # boundary kinds: dlsm_plugin.boundaries.kinds.BoundaryKind
LATTICES = "dlsm_plugin.lattices"  # lattices: an object with build(geometry, ...) -> Lattice
BOND_LAWS = "dlsm_plugin.bond_laws"  # bond laws: dlsm_plugin.bonds.law.BondLaw objects
JOINT_LAWS = "dlsm_plugin.joint_laws"  # joint laws: classes with keys, from_params (joints/laws.py)

_LOCAL: dict[str, dict[str, object]] = {}
_LOADED: dict[tuple[str, str], object] = {}


def register(group: str, name: str, obj: object) -> None:
    """Make ``obj`` known as ``name`` in ``group`` for this process (over an installed part)."""
    _LOCAL.setdefault(group, {})[name] = obj


def unregister(group: str, name: str) -> None:
    _LOCAL.get(group, {}).pop(name, None)


_FOUND: dict[tuple[str, tuple[str, ...]], dict] = {}


def _entry_points(group: str) -> dict:
    """The group's installed entry points by name, read once per group and ``sys.path`` (reading
    the installed distributions' metadata takes ~10 ms; a scene and its build ask ~60 times)."""
    import sys

    key = (group, tuple(sys.path))
    if key not in _FOUND:
        _FOUND[key] = {ep.name: ep for ep in entry_points(group=group)}
    return _FOUND[key]


def names(group: str) -> list[str]:
    """Every name in ``group`` (installed entry points and :func:`register`ed parts), sorted."""
    known = set(_entry_points(group)) | set(_LOCAL.get(group, {}))
    if not known:
        raise RuntimeError(
            f"no parts registered in {group!r}: dlsm-plugin's entry points are missing; reinstall it (pip install -e .)"
        )
    return sorted(known)


def get(group: str, name: object, key: str) -> object:
    """The part ``name`` of ``group``; a SceneError naming ``key`` (and the known names) if unknown."""
    if isinstance(name, str) and name in _LOCAL.get(group, {}):
        return _LOCAL[group][name]
    eps = _entry_points(group)
    if not isinstance(name, str) or name not in eps:
        raise SceneError(key, name, f"allowed: {', '.join(names(group))}")
    if (group, name) not in _LOADED:
        _check_own_package(eps[name])
        _LOADED[(group, name)] = eps[name].load()
    return _LOADED[(group, name)]


def _check_own_package(ep) -> None:
    """A part of this distribution must load from this distribution: its top-level package (e.g.
    ``coupling``, a name other packages may use too) carries ``__dlsm_plugin__``; another package of
    the same name earlier on sys.path would otherwise be loaded in its place."""
    import importlib

    dist = getattr(ep, "dist", None)
    top = ep.value.split(":")[0].split(".")[0]
    if dist is None or dist.name != "dlsm-plugin" or top == "dlsm_plugin":
        return
    module = importlib.import_module(top)
    if not getattr(module, "__dlsm_plugin__", False):
        raise RuntimeError(
            f"the package {top!r} found at {getattr(module, '__file__', '?')} is not "
            f"dlsm-plugin's (another installed package has the same name and comes first on "
            f"sys.path); uninstall it or put dlsm-plugin's first"
        )


__all__ = [
    "PULSES",
    "REGIONS",
    "SCENE_SECTIONS",
    "BOUNDARIES",
    "LATTICES",
    "BOND_LAWS",
    "JOINT_LAWS",
    "get",
    "names",
    "register",
    "unregister",
]
