"""Boundary kinds: what a named face or surface does, registered by name (group ``dlsm_plugin.boundaries``).

A kind holds displacement components (none, the face's normal one, all, or given global
components x, y, z), may absorb (the Lysmer-Kuhlemeyer dashpot of Eqs 7-8,
t_n = -rho Cp v_n, t_s = -rho Cs v_s) and may be periodic (made by the lattice: ghost images).
The same objects drive the particle faces (:func:`dlsm_plugin.boundaries.apply.apply_boundary`)
and the FE faces (``coupling.fem.FEMRegion``). A plugin adds one by declaring a
:class:`BoundaryKind` under a new name in its entry points (or :func:`dlsm_plugin.registry.register`).
"""

from __future__ import annotations

from dataclasses import dataclass

from dlsm_plugin import registry
from dlsm_plugin.errors import SceneError

#: The ``holds`` values besides a string of global components ("x", "yz", ...).
HOLDS = ("none", "normal", "all")


@dataclass(frozen=True)
class BoundaryKind:
    """A boundary condition by what it does.

    Attributes:
        name: the scene name (``[boundaries] ymin = "<name>"``).
        holds: ``"none"``, ``"normal"`` (the displacement along the face normal: needs a face
            normal to x, y or z), ``"all"``, or the held global components, e.g. ``"yz"``.
        absorbing: adds the viscous dashpot A (rho Cp n n^T + rho Cs (I - n n^T)) (Eqs 7-8).
        periodic: the face is periodic (its opposite face must be too; box scenes only).
    """

    name: str
    holds: str = "none"
    absorbing: bool = False
    periodic: bool = False

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"a boundary kind needs a name, got {self.name!r}")
        h = self.holds
        if not isinstance(h, str) or not (h in HOLDS or (h and set(h) <= set("xyz") and len(set(h)) == len(h))):
            raise ValueError(
                f"boundary kind {self.name!r}: holds must be one of {', '.join(HOLDS)} "
                f"or global components such as 'yz', got {h!r}"
            )
        if self.periodic and (h != "none" or self.absorbing):
            raise ValueError(f"boundary kind {self.name!r}: a periodic face neither holds nor absorbs")

    @property
    def acts(self) -> bool:
        """Whether the kind puts anything on a face's particles or nodes (free and periodic do not)."""
        return not self.periodic and (self.holds != "none" or self.absorbing)

    def components(self, axis: int | None = None) -> tuple[int, ...]:
        """The held global components (0, 1, 2); ``axis``: the face normal's axis (for ``"normal"``)."""
        if self.holds == "none":
            return ()
        if self.holds == "all":
            return (0, 1, 2)
        if self.holds == "normal":
            if axis is None:
                raise ValueError(f"boundary kind {self.name!r} holds the normal component: give the face's axis")
            return (axis,)
        return tuple("xyz".index(c) for c in self.holds)


FREE = BoundaryKind("free")
ROLLER = BoundaryKind("roller", holds="normal")
FIXED = BoundaryKind("fixed", holds="all")
VISCOUS = BoundaryKind("viscous", absorbing=True)
PERIODIC = BoundaryKind("periodic", periodic=True)
#: Component-wise holds, e.g. "fixed-yz" holds u_y and u_z and leaves u_x free (a plane S wave
#: polarised along x needs this on the faces normal to x).
FIXED_X = BoundaryKind("fixed-x", holds="x")
FIXED_Y = BoundaryKind("fixed-y", holds="y")
FIXED_Z = BoundaryKind("fixed-z", holds="z")
FIXED_XY = BoundaryKind("fixed-xy", holds="xy")
FIXED_XZ = BoundaryKind("fixed-xz", holds="xz")
FIXED_YZ = BoundaryKind("fixed-yz", holds="yz")


def boundary_kind(kind: str | BoundaryKind, key: str) -> BoundaryKind:
    """The registered kind of a name (a :class:`BoundaryKind` passes through); a SceneError naming
    ``key`` and listing the known names otherwise."""
    if isinstance(kind, BoundaryKind):
        return kind
    if not isinstance(kind, str) or kind not in registry.names(registry.BOUNDARIES):
        raise SceneError(key, kind, f"allowed: {', '.join(kind_names())}")
    obj = registry.get(registry.BOUNDARIES, kind, key)
    if not isinstance(obj, BoundaryKind):
        raise SceneError(key, kind, f"is registered as {obj!r}, not a BoundaryKind")
    return obj


#: The built-in kinds, in the order error messages list them (registered plugins follow, sorted).
BUILT_IN = (FREE, ROLLER, FIXED, VISCOUS, PERIODIC, FIXED_X, FIXED_Y, FIXED_Z, FIXED_XY, FIXED_XZ, FIXED_YZ)
_ORDER = {k.name: i for i, k in enumerate(BUILT_IN)}


def kind_names(periodic: bool = True) -> list[str]:
    """The registered names, built-in ones first; ``periodic=False`` leaves the periodic kinds out."""
    names = sorted(registry.names(registry.BOUNDARIES), key=lambda n: (_ORDER.get(n, len(_ORDER)), n))
    if periodic:
        return names
    return [n for n in names if not boundary_kind(n, "boundaries").periodic]


__all__ = [
    "HOLDS",
    "BoundaryKind",
    "FREE",
    "ROLLER",
    "FIXED",
    "VISCOUS",
    "PERIODIC",
    "FIXED_X",
    "FIXED_Y",
    "FIXED_Z",
    "FIXED_XY",
    "FIXED_XZ",
    "FIXED_YZ",
    "BUILT_IN",
    "boundary_kind",
    "kind_names",
]
