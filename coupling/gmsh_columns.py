"""gmsh builder of plane-wave columns for the coupled studies (a ``[geometry] builder``).

``column(length, width, layers, joints, mesh_size)`` makes a square column along y, 0 <= x, z <=
``width``, 0 <= y <= ``length``, cut into named physical volumes at the ``layers`` (name, y0, y1),
and square joint surfaces across it at the y of ``joints`` (physical surfaces ``joint0``, ...;
separate entities, not fragmented with the volumes: a joint only answers which bonds cross it).
Physical surfaces: ``ymin``, ``ymax`` (the ends) and ``xmin``, ``xmax``, ``zmin``, ``zmax`` (the
sides, over every layer). ``mesh_size`` is the largest element [m] (Mesh.MeshSizeMax). ``grid``
> 0: the surfaces between layers are lattice grids of that spacing (lattice nodes at 0, spacing
``grid``), as a coupled scene makes its interfaces: so an all-FEM reference has the same mesh. ``hexahedra``: every volume a structured grid of
hexahedra of about ``mesh_size`` (transfinite, recombined). ``layers_along = "x"``: the layers are
side by side across the column (x from y0 to y1), each the column's whole length. ``rotation_deg``: the whole column turned
about the z axis through the origin (a lattice rotated the same way keeps its faces on lattice planes).
"""

from __future__ import annotations

import math

import gmsh


def column(
    length: float,
    width: float,
    layers: list,
    joints: tuple | list = (),
    mesh_size: float = 0.0,
    grid: float = 0.0,
    hexahedra: bool = False,
    rotation_deg: float = 0.0,
    layers_along: str = "y",
):
    occ = gmsh.model.occ
    a = "xyz".index(layers_along)  # y: layers along the column; x: side by side across it
    if a == 1:
        boxes = [occ.addBox(0.0, y0, 0.0, width, y1 - y0, width) for _, y0, y1 in layers]
    else:
        boxes = [occ.addBox(y0, 0.0, 0.0, y1 - y0, length, width) for _, y0, y1 in layers]
    occ.fragment([(3, b) for b in boxes[:1]], [(3, b) for b in boxes[1:]])
    occ.synchronize()
    tol = 1e-9 * length
    named: dict[str, list[int]] = {}
    for _, vol in gmsh.model.getEntities(3):
        y = occ.getCenterOfMass(3, vol)[a]
        name = next(n for n, y0, y1 in layers if y0 - tol <= y <= y1 + tol)
        named.setdefault(name, []).append(vol)
    sides: dict[str, list[int]] = {k: [] for k in ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")}
    for _, surf in gmsh.model.getEntities(2):
        c = occ.getCenterOfMass(2, surf)
        for k, (axis, value) in {
            "xmin": (0, 0.0),
            "xmax": (0, width),
            "ymin": (1, 0.0),
            "ymax": (1, length),
            "zmin": (2, 0.0),
            "zmax": (2, width),
        }.items():
            if abs(c[axis] - value) < tol:
                sides[k].append(surf)
    joint_tags = [occ.addRectangle(0.0, 0.0, 0.0, width, width) for _ in joints]
    for tag, y in zip(joint_tags, joints):
        occ.rotate([(2, tag)], 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.5707963267948966)  # into the x-z plane
        occ.translate([(2, tag)], 0.0, y, 0.0)
    occ.synchronize()
    for name, vols in named.items():
        gmsh.model.addPhysicalGroup(3, vols, name=name)
    for name, surfs in sides.items():
        gmsh.model.addPhysicalGroup(2, surfs, name=name)
    for j, tag in enumerate(joint_tags):
        gmsh.model.addPhysicalGroup(2, [tag], name=f"joint{j}")
    if rotation_deg:
        occ.rotate(
            gmsh.model.getEntities(3) + [(2, t) for t in joint_tags], 0, 0, 0, 0, 0, 1, math.radians(rotation_deg)
        )
        occ.synchronize()
    if mesh_size > 0:
        gmsh.option.setNumber("Mesh.MeshSizeMax", mesh_size)
    if hexahedra:
        for _, c in gmsh.model.getEntities(1):
            lo = gmsh.model.getBoundingBox(1, c)
            span = max(lo[3] - lo[0], lo[4] - lo[1], lo[5] - lo[2])
            gmsh.model.mesh.setTransfiniteCurve(c, max(1, round(span / mesh_size)) + 1)
        for _, f in gmsh.model.getEntities(2):
            gmsh.model.mesh.setTransfiniteSurface(f)
            gmsh.model.mesh.setRecombine(2, f)
        for _, v in gmsh.model.getEntities(3):
            gmsh.model.mesh.setTransfiniteVolume(v)
    if grid > 0 and not hexahedra and a == 1:
        from dlsm_plugin.geometry.gmsh_file import StructuredInterface, structure_surfaces

        cuts = {y for _, y0, y1 in layers for y in (y0, y1)} - {0.0, length}
        sn, cs = math.sin(math.radians(rotation_deg)), math.cos(math.radians(rotation_deg))

        def along(s: int) -> float:  # y of a surface's centre in the column's own frame
            x, y, _ = occ.getCenterOfMass(2, s)
            return -sn * x + cs * y

        inner = [
            int(s)
            for _, s in gmsh.model.getEntities(2)
            if any(abs(along(s) - y) < tol for y in cuts) and len(gmsh.model.getAdjacencies(2, s)[0]) == 2
        ]
        structure_surfaces(inner, StructuredInterface(("",), grid, grid, (0.0, 0.0, 0.0), rotation_deg))


__all__ = ["column"]
