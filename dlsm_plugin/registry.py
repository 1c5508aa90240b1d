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

_LOCAL: dict[str, dict[str, object]] = {}
_LOADED: dict[tuple[str, str], object] = {}


def register(group: str, name: str, obj: object) -> None:
    """Make ``obj`` known as ``name`` in ``group`` for this process (over an installed part)."""
    _LOCAL.setdefault(group, {})[name] = obj


def unregister(group: str, name: str) -> None:
    _LOCAL.get(group, {}).pop(name, None)


def _entry_points(group: str) -> dict:
    return {ep.name: ep for ep in entry_points(group=group)}


def names(group: str) -> list[str]:
    """Every name in ``group`` (installed entry points and :func:`register`ed parts), sorted."""
    known = set(_entry_points(group)) | set(_LOCAL.get(group, {}))
    if not known:
        raise RuntimeError(f"no parts registered in {group!r}: dlsm-plugin's entry points are missing; "
                           "reinstall it (pip install -e .)")
    return sorted(known)


def get(group: str, name: object, key: str) -> object:
    """The part ``name`` of ``group``; a SceneError naming ``key`` (and the known names) if unknown."""
    if isinstance(name, str) and name in _LOCAL.get(group, {}):
        return _LOCAL[group][name]
    eps = _entry_points(group)
    if not isinstance(name, str) or name not in eps:
        raise SceneError(key, name, f"allowed: {', '.join(names(group))}")
    if (group, name) not in _LOADED:
        _LOADED[(group, name)] = eps[name].load()
    return _LOADED[(group, name)]


__all__ = ["PULSES", "get", "names", "register", "unregister"]
