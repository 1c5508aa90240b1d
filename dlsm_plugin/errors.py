"""Errors raised by the Python layer before any kernel runs, and :class:`RunFailed` after."""

from __future__ import annotations

from typing import SupportsFloat, cast


class SceneError(ValueError):
    """A scene, CLI or API value is wrong.

    The message always names the key, the value given and what is allowed, e.g.
    ``material.poisson_ratio = 0.5: allowed -1 < value < 0.5``.
    """

    def __init__(self, key: str, value: object, allowed: str):
        self.key = key
        self.value = value
        self.allowed = allowed
        super().__init__(f"{key} = {value!r}: {allowed}")


class RunFailed(RuntimeError):
    """A run its guard stopped (:mod:`dlsm_plugin.solver.run_guard`), raised where a failed run cannot be
    reported otherwise (``dlsm validate``); ``failure`` is the :class:`~dlsm_plugin.solver.run_guard.RunFailure`."""

    def __init__(self, failure):
        self.failure = failure
        super().__init__(failure.message())


def require_range(
    key: str,
    value: object,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = True,
    hi_open: bool = True,
) -> float:
    """Check ``lo < value < hi`` (open or closed ends) and return ``float(value)``; ``value`` may be
    anything a scene gives (not a number: a SceneError)."""
    try:
        v = float(cast(SupportsFloat, value))  # not float-convertible: TypeError / ValueError, caught
    except (TypeError, ValueError):
        raise SceneError(key, value, "must be a number") from None
    if v != v or v in (float("inf"), float("-inf")):
        raise SceneError(key, value, "must be a finite number")
    lo_s = "" if lo is None else f"{lo:g} {'<' if lo_open else '<='} "
    hi_s = "" if hi is None else f" {'<' if hi_open else '<='} {hi:g}"
    allowed = f"allowed {lo_s}value{hi_s}"
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise SceneError(key, value, allowed)
    if hi is not None and (v >= hi if hi_open else v > hi):
        raise SceneError(key, value, allowed)
    return v


def check_keys(section: str, table, allowed: set[str]) -> None:
    """Refuse a ``section`` that is not a table, or holds a key outside ``allowed`` (the nearest
    known key suggested)."""
    import difflib

    if not isinstance(table, dict):
        raise SceneError(section, table, "must be a table")
    for key in table:
        if key not in allowed:
            near = difflib.get_close_matches(key, sorted(allowed), n=1)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            raise SceneError(f"{section}.{key}", table[key], f"unknown key{hint} (known: {', '.join(sorted(allowed))})")


__all__ = ["RunFailed", "SceneError", "check_keys", "require_range"]
