"""The ``[fem]`` scene section: which volumes are finite elements (no dolfinx import here).

    [fem]
    h = 1.0e-3                 # element size [m], one number or [hx, hy, hz]
    cell = "hexahedron"        # or "tetrahedron"
    degree = 1                 # 1 or 2
    [[fem.regions]]
    box = [[0.0, 0.0, 0.0], [0.002, 0.1, 0.002]]
    [[fem.regions]]
    box = [[0.0, 0.3, 0.0], [0.002, 0.4, 0.002]]

The FEM mesh is the structured grid of size h over ``domain.box`` restricted to the union of the
region boxes; particles fill the rest, and the interface is where the two meet (found by the
model builder, never listed by the user). Because interface particles must sit on the FE faces,
the grid must fit the domain (L / h whole on every axis), the region faces must lie on grid planes,
h must be a whole multiple of the lattice spacing d, and the lattice must not be rotated. Joints
must lie in the particle region.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.errors import SceneError, require_range
from dlsm_plugin.geometry.box import Box

from .scene_keys import ENGINES, LUMPINGS, check_keys, parse_discretisation

FEM_KEYS = {"regions", "h", "cell", "degree", "lumping", "engine"}
REGION_KEYS = {"box", "name"}
CELLS = ("hexahedron", "tetrahedron")
#: Largest FEM grid accepted from a scene (cells).
MAX_CELLS = 20_000_000


@dataclass(frozen=True)
class FEMSpec:
    """A validated ``[fem]`` section.

    Attributes:
        regions: the FEM volumes (boxes, inside the domain, on the grid).
        names: one name per region.
        h: element size per axis [m].
        shape: grid cells per axis over the domain.
        cell, degree, lumping: the FE discretisation (see :class:`coupling.fem.FEMRegion`).
        engine: ``"vtx"`` or ``"xdmf"``, accepted for older scenes: both write ``fem_fields.xdmf``
            (:mod:`coupling.fem.output`).
    """

    regions: tuple[Box, ...]
    names: tuple[str, ...]
    h: tuple[float, float, float]
    shape: tuple[int, int, int]
    cell: str = "hexahedron"
    degree: int = 1
    lumping: str = "auto"
    engine: str = "vtx"

    def summary(self) -> dict:
        """What summary.json reports of the FE part."""
        return {
            "fem_h": list(self.h),
            "fem_cell": self.cell,
            "fem_degree": self.degree,
            "fem_regions": [[list(b.lo), list(b.hi)] for b in self.regions],
        }

    def fem_cells(self, domain: Box) -> np.ndarray:
        """(nx, ny, nz) bool: grid cells that are finite elements."""
        lo = np.asarray(domain.lo, float)
        h = np.asarray(self.h)
        mask = np.zeros(self.shape, dtype=bool)
        for b in self.regions:
            i0 = np.rint((np.asarray(b.lo) - lo) / h).astype(int)
            i1 = np.rint((np.asarray(b.hi) - lo) / h).astype(int)
            mask[i0[0] : i1[0], i0[1] : i1[1], i0[2] : i1[2]] = True
        return mask


def _box(key: str, value) -> Box:
    if not (isinstance(value, list) and len(value) == 2):
        raise SceneError(key, value, "must be [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
    try:
        lo, hi = (np.asarray(v, dtype=float) for v in value)
    except (TypeError, ValueError):
        raise SceneError(key, value, "must be two 3-vectors of numbers") from None
    if lo.shape != (3,) or hi.shape != (3,) or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        raise SceneError(key, value, "must be two finite 3-vectors [[x,y,z],[x,y,z]]")
    if np.any(hi <= lo):
        raise SceneError(key, value, "needs min < max on every axis")
    return Box(tuple(lo.tolist()), tuple(hi.tolist()))


def _whole(x: float, tol: float = 1e-6) -> int | None:
    n = round(x)
    return int(n) if abs(x - n) <= tol * max(1.0, abs(x)) else None


def parse_fem(
    table: dict,
    *,
    domain: Box,
    diameter: float,
    rotation_deg: float = 0.0,
    joints=(),
    boundaries: dict | None = None,
    lattice_origin=None,
    key: str = "fem",
) -> FEMSpec:
    """Validate the ``[fem]`` table into a :class:`FEMSpec` (SceneError names key, value, range).

    Args:
        table: the parsed ``[fem]`` TOML table.
        domain: the scene's ``domain.box``.
        diameter: lattice spacing d [m] (h must be a whole multiple of it where particles remain).
        rotation_deg: the lattice rotation (must be 0 when particles remain).
        joints: the scene's joints (must not enter an FEM region).
        boundaries: the scene's face kinds (``periodic`` is not available with FEM).
        lattice_origin: the scene's lattice origin (must be a lattice node of the domain's corner).
    """
    check_keys(key, table, FEM_KEYS)
    if "h" not in table:
        raise SceneError(f"{key}.h", None, "is required: element size [m], a number or [hx, hy, hz]")
    hv = table["h"]
    if isinstance(hv, list):
        if len(hv) != 3:
            raise SceneError(f"{key}.h", hv, "must be one number or three [hx, hy, hz]")
        hx, hy, hz = (require_range(f"{key}.h[{i}]", x, 0.0, None) for i, x in enumerate(hv))
        h = (hx, hy, hz)
    else:
        h = (require_range(f"{key}.h", hv, 0.0, None),) * 3
    cell = table.get("cell", "hexahedron")
    if cell not in CELLS:
        raise SceneError(f"{key}.cell", cell, f"allowed: {', '.join(CELLS)}")
    degree, lumping, engine = parse_discretisation(table, key)

    lo, size = np.asarray(domain.lo, float), domain.size
    shape = []
    for a, name in enumerate("xyz"):
        n = _whole(size[a] / h[a])
        if n is None or n < 1:
            raise SceneError(
                f"{key}.h",
                hv,
                f"must divide the domain size {size[a]:g} m along {name} "
                f"into whole elements (L/h = {size[a] / h[a]:.6g})",
            )
        shape.append(n)
    if math.prod(shape) > MAX_CELLS:
        raise SceneError(f"{key}.h", hv, f"gives {math.prod(shape):.3g} grid cells; allowed at most {MAX_CELLS:.0e}")

    regs = table.get("regions")
    if not isinstance(regs, list) or not regs:
        raise SceneError(f"{key}.regions", regs, "must list at least one [[fem.regions]] table with a box")
    boxes, names = [], []
    for k, r in enumerate(regs):
        rk = f"{key}.regions[{k}]"
        check_keys(rk, r, REGION_KEYS)
        if "box" not in r:
            raise SceneError(f"{rk}.box", None, "is required: [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
        b = _box(f"{rk}.box", r["box"])
        tol = 1e-9 * float(size.max())
        if np.any(np.asarray(b.lo) < lo - tol) or np.any(np.asarray(b.hi) > lo + size + tol):
            raise SceneError(
                f"{rk}.box",
                [list(b.lo), list(b.hi)],
                f"must lie inside domain.box {[list(domain.lo), list(domain.hi)]}",
            )
        for a, name in enumerate("xyz"):
            for end, x in (("min", b.lo[a]), ("max", b.hi[a])):
                if _whole((x - lo[a]) / h[a]) is None:
                    raise SceneError(
                        f"{rk}.box",
                        [list(b.lo), list(b.hi)],
                        f"its {name}{end} = {x:g} m must lie on the element grid {lo[a]:g} + k * {h[a]:g} m",
                    )
        boxes.append(b)
        names.append(str(r.get("name", f"fem{k}")))
    spec = FEMSpec(tuple(boxes), tuple(names), h, (shape[0], shape[1], shape[2]), cell, int(degree), lumping, engine)

    for face, kind in (boundaries or {}).items():
        if kind == "periodic":
            raise SceneError(f"boundaries.{face}", kind, "periodic faces are not available with a [fem] section")
    if not spec.fem_cells(domain).all():  # particles remain: the interface must be lattice planes
        if lattice_origin is not None:
            off = (np.asarray(lattice_origin, float) - lo) / diameter
            if any(_whole(x) is None for x in off):
                raise SceneError(
                    "lattice.origin",
                    list(lattice_origin),
                    "with a [fem] section the lattice nodes must include the domain's min "
                    f"corner {list(domain.lo)} (origin = corner + whole multiples of d)",
                )
        if rotation_deg != 0.0:
            raise SceneError(
                "lattice.rotation_deg",
                rotation_deg,
                "must be 0 with a [fem] section (the interface is a lattice plane)",
            )
        for a, name in enumerate("xyz"):
            if _whole(h[a] / diameter) is None or h[a] < diameter * (1 - 1e-9):
                raise SceneError(
                    f"{key}.h",
                    hv,
                    f"must be a whole multiple (>= 1) of lattice.diameter "
                    f"d = {diameter:g} m along {name} (h/d = {h[a] / diameter:.6g})",
                )
            if degree == 2 and _whole(h[a] / (2 * diameter)) is None:
                raise SceneError(
                    f"{key}.degree",
                    degree,
                    f"degree 2 next to particles needs h a whole multiple "
                    f"of 2 d (every FE node of the interface on a particle); h/d = "
                    f"{h[a] / diameter:.6g} along {name}: use degree 1 or an even h/d",
                )
        _check_joints(joints, boxes, names, domain, key)
    return spec


def _check_joints(joints, boxes, names, domain: Box, key: str) -> None:
    from dlsm_plugin.joints.cut import joint_polygon_in_box, polygon_area

    shrink = 1e-9 * float(domain.size.max())
    for k, jt in enumerate(joints):
        for b, name in zip(boxes, names):
            inner = Box(tuple(np.asarray(b.lo) + shrink), tuple(np.asarray(b.hi) - shrink))
            inside = joint_polygon_in_box(jt, inner)  # the joint's surface inside the FEM box
            if polygon_area(inside) > 1e-12 * float(domain.size.max()) ** 2:
                raise SceneError(
                    f"joints[{k}]",
                    {"point": list(jt.point), "normal": list(jt.normal)},
                    f"crosses the FEM region '{name}' {[list(b.lo), list(b.hi)]}: joints must "
                    "lie in the particle region (give the joint a polygon or move the FEM box)",
                )


#: Rough bytes per FE node (not measured: dolfinx could not be loaded where the memory model of
#: :mod:`dlsm_plugin.solver.memory` was calibrated): the assembled stiffness in about five copies
#: (dolfinx BSR, scipy CSR, its transpose, symmetrised and negated), 81 (degree 1) or ~190
#: (degree 2) non-zeros per dof row at 12 B: 16 kB (degree 1) or 40 kB (degree 2) per node.
FEM_NODE_BYTES = {1: 16e3, 2: 40e3}


class FEMSection:
    """The ``[fem]`` scene section as the core sees it (entry point ``dlsm_plugin.scene_sections:fem``).

    ``parse(table, scene)`` validates the table against the rest of the scene (its domain box,
    lattice spacing, rotation, origin and jitter, joints and boundaries) into a :class:`FEMSpec`;
    ``model``: the run model it selects (``dlsm_plugin.regions:coupled``); ``memory``: the
    memory hook of :mod:`dlsm_plugin.solver.memory`; ``reducible``: a [fem] scene is never
    shrunk to a periodic column (:mod:`dlsm_plugin.scene.reduction`).
    """

    name = "fem"
    model = "coupled"
    reducible = False

    def parse(self, table, scene):
        if getattr(scene, "geometry", None) is not None:  # a gmsh scene: fem.volumes by name
            from .gmsh_scene import parse_gmsh_fem

            return parse_gmsh_fem(table, scene)
        if scene.jitter:
            raise SceneError(
                "lattice.jitter",
                scene.jitter,
                "must be 0 with a [fem] section (the interface particles sit on finite-element nodes)",
            )
        return parse_fem(
            table,
            domain=scene.domain,
            diameter=scene.diameter,
            rotation_deg=scene.rotation_deg,
            joints=scene.joints,
            boundaries=scene.boundaries,
            lattice_origin=scene.lattice_origin,
        )

    def memory(self, spec, scene) -> dict:
        """The particle share of the domain and the FE part's bytes (FEM_NODE_BYTES per node)."""
        if not isinstance(spec, FEMSpec):  # a gmsh scene's FE cells (coupling.gmsh_scene.GmshFEMSpec)
            geo = scene.geometry
            fem_volume = sum(geo.volume_of(v) for v in spec.volumes)
            nodes = float(np.unique(spec.cells.cells).size) * (8.0 if spec.degree == 2 else 1.0)
            return {
                "particle_fraction": max(0.0, 1.0 - fem_volume / geo.volume),
                "bytes": nodes * FEM_NODE_BYTES.get(spec.degree, 40e3),
                "count": nodes,
                "what": f"about {nodes:.3g} finite-element nodes",
                "key": "fem.volumes",
                "value": list(spec.volumes),
                "hint": "mesh the finite-element volumes coarser",
            }
        cells = spec.fem_cells(scene.domain)
        share = float(cells.mean()) if cells.size else 0.0
        nodes = float(np.prod(np.asarray(spec.shape) * spec.degree + 1.0)) * share
        return {
            "particle_fraction": 1.0 - share if cells.size else 1.0,
            "bytes": nodes * FEM_NODE_BYTES.get(spec.degree, 40e3),
            "count": nodes,
            "what": f"about {nodes:.3g} finite-element nodes",
            "key": "fem.h",
            "value": list(spec.h),
            "hint": "use a larger fem.h or smaller [[fem.regions]]",
        }


FEM_SECTION = FEMSection()

__all__ = ["FEMSpec", "FEMSection", "FEM_SECTION", "FEM_NODE_BYTES", "parse_fem", "ENGINES", "LUMPINGS"]
