"""dlsm-plugin: Distinct Lattice Spring Model for stress waves in jointed rock.

The public API (imported on first use, so ``import dlsm_plugin`` stays cheap)::

    from dlsm_plugin import load_scene, Simulation
    result = Simulation(load_scene("examples/intact_column.toml")).run()
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

from dlsm_plugin.errors import RunFailed, SceneError  # noqa: E402
from dlsm_plugin.material import PAPER_ROCK, Material  # noqa: E402

_LAZY = {
    "load_scene": "dlsm_plugin.scene.parse",
    "parse_scene": "dlsm_plugin.scene.parse",
    "Scene": "dlsm_plugin.scene.parse",
    "Simulation": "dlsm_plugin.solver.simulation",
    "RunResult": "dlsm_plugin.solver.simulation",
    "run_scene": "dlsm_plugin.solver.simulation",
    "write_run": "dlsm_plugin.solver.simulation",
}

__all__ = ["PAPER_ROCK", "Material", "RunFailed", "SceneError", "__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))
