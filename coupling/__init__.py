"""The dolfinx FEM side of dlsm-plugin and its coupling to the particles.

Importing this package is cheap: :mod:`coupling.fem` (which imports dolfinx, mpi4py and
compiles forms) is loaded only when one of its names is first used, e.g.
``from coupling import FEMRegion`` or ``import coupling.fem``.

Coupling (:mod:`coupling.interface`): ``couple(particle_region, fem_region)`` returns a
:class:`CoupledRegion` for the one central-difference integrator; a scene with a ``[fem]``
section (:data:`coupling.scene_fem.FEM_SECTION`, entry point ``dlsm_plugin.scene_sections:fem``)
builds it through :mod:`coupling.model`, and ``dlsm run`` / ``Simulation`` run it as the
``coupled`` model (:mod:`coupling.run_model`, entry point ``dlsm_plugin.regions:coupled``).
"""

from __future__ import annotations

import importlib

#: Marks this package as dlsm-plugin's ``coupling`` (checked by dlsm_plugin.registry when it loads a part).
__dlsm_plugin__ = True

_FEM_NAMES = (
    "FEMMesh",
    "FEMRegion",
    "PlaneWaveSource",
    "FEMFieldWriter",
    "ColumnResult",
    "box_mesh",
    "mesh_from_gmsh",
    "run_fem_column",
    "BOX_FACES",
)

_INTERFACE_NAMES = ("CoupledRegion", "Interface", "couple", "find_interface")

__all__ = list(_FEM_NAMES) + list(_INTERFACE_NAMES)


def __getattr__(name: str):
    if name in _FEM_NAMES:
        return getattr(importlib.import_module(".fem", __name__), name)
    if name in _INTERFACE_NAMES:
        return getattr(importlib.import_module(".interface", __name__), name)
    if name == "fem":
        return importlib.import_module(".fem", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_FEM_NAMES) + list(_INTERFACE_NAMES) + ["fem"])
