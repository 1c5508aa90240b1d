"""gmsh builders for the tests (``[geometry] builder = "gmsh_models.py:<function>"``).

Each is called with gmsh initialised and an empty model, with the scene's ``[geometry]
parameters`` as keyword arguments; it builds the geometry and its physical groups.
"""

import math

import gmsh


def _name_box_faces(volumes, lo, hi, names=("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")):
    """Physical surfaces for the faces of an axis-aligned box made of ``volumes``."""
    faces = {n: [] for n in names}
    for _, tag in gmsh.model.getBoundary([(3, v) for v in volumes], oriented=False, combined=True):
        c = gmsh.model.occ.getCenterOfMass(2, tag)
        for axis in range(3):
            for side, val in (("min", lo[axis]), ("max", hi[axis])):
                if abs(c[axis] - val) < 1e-9 * max(1.0, abs(val)) + 1e-12:
                    faces["xyz"[axis] + side].append(tag)
    for n, tags in faces.items():
        if tags:
            gmsh.model.addPhysicalGroup(2, tags, name=n)
    return faces


def box(size=(0.02, 0.02, 0.02), mesh_size=0.01):
    """One box volume "rock" with its six faces named xmin ... zmax."""
    occ = gmsh.model.occ
    v = occ.addBox(0, 0, 0, *size)
    occ.synchronize()
    gmsh.model.addPhysicalGroup(3, [v], name="rock")
    _name_box_faces([v], (0, 0, 0), size)
    gmsh.option.setNumber("Mesh.MeshSizeMax", mesh_size)


def cylinder(radius=0.01, length=0.02, mesh_size=0.004):
    """A cylinder along x: volume "rock", surfaces "end0", "end1", "mantle"."""
    occ = gmsh.model.occ
    v = occ.addCylinder(0, 0, 0, length, 0, 0, radius)
    occ.synchronize()
    gmsh.model.addPhysicalGroup(3, [v], name="rock")
    ends, mantle = {0: [], 1: []}, []
    for _, tag in gmsh.model.getBoundary([(3, v)], oriented=False):
        x = occ.getCenterOfMass(2, tag)[0]
        if abs(x) < 1e-12:
            ends[0].append(tag)
        elif abs(x - length) < 1e-12:
            ends[1].append(tag)
        else:
            mantle.append(tag)
    gmsh.model.addPhysicalGroup(2, ends[0], name="end0")
    gmsh.model.addPhysicalGroup(2, ends[1], name="end1")
    gmsh.model.addPhysicalGroup(2, mantle, name="mantle")
    gmsh.option.setNumber("Mesh.MeshSizeMax", mesh_size)


def two_layer_column(width=1e-3, length=0.14, interface=0.0605, mesh_size=0.01):
    """A column along y split at y = interface: volumes "lower", "upper"; faces xmin ... zmax."""
    occ = gmsh.model.occ
    lower = occ.addBox(0, 0, 0, width, interface, width)
    upper = occ.addBox(0, interface, 0, width, length - interface, width)
    out, _ = occ.fragment([(3, lower)], [(3, upper)])
    occ.synchronize()
    vols = [t for _, t in out]
    cy = {t: occ.getCenterOfMass(3, t)[1] for t in vols}
    gmsh.model.addPhysicalGroup(3, [t for t in vols if cy[t] < interface], name="lower")
    gmsh.model.addPhysicalGroup(3, [t for t in vols if cy[t] > interface], name="upper")
    _name_box_faces(vols, (0, 0, 0), (width, length, width))
    gmsh.option.setNumber("Mesh.MeshSizeMax", mesh_size)


def block_with_joint(size=0.03, joint=(0.01, 0.02, 0.01, 0.02), height=0.0155, tilt_deg=0.0, mesh_size=0.01):
    """A cube "rock" with an embedded finite rectangular joint "joint" at y = height (x0, x1, z0, z1),
    optionally tilted about the x axis; faces xmin ... zmax."""
    occ = gmsh.model.occ
    v = occ.addBox(0, 0, 0, size, size, size)
    x0, x1, z0, z1 = joint
    r = occ.addRectangle(x0, z0, 0, x1 - x0, z1 - z0)  # in the xy plane of its own frame
    occ.rotate([(2, r)], 0, 0, 0, 1, 0, 0, math.pi / 2)  # -> the xz plane (y = 0), normal -y
    occ.translate([(2, r)], 0, height, 0)
    # rotate maps (x, y) -> (x, 0, y): z = y, as wanted
    if tilt_deg:
        c = occ.getCenterOfMass(2, r)
        occ.rotate([(2, r)], c[0], c[1], c[2], 1, 0, 0, math.radians(tilt_deg))
    out, pieces = occ.fragment([(3, v)], [(2, r)])
    occ.synchronize()
    vols = [t for d, t in out if d == 3]
    gmsh.model.addPhysicalGroup(3, vols, name="rock")
    gmsh.model.addPhysicalGroup(2, [t for _, t in pieces[1]], name="joint")
    _name_box_faces(vols, (0, 0, 0), (size, size, size))
    gmsh.option.setNumber("Mesh.MeshSizeMax", mesh_size)


def rotated_box(size=(0.06, 0.06, 0.002), angle_deg=30.0, mesh_size=0.01):
    """A box rotated about z through the origin by angle_deg; its faces keep their lattice-frame names."""
    occ = gmsh.model.occ
    v = occ.addBox(0, 0, 0, *size)
    occ.synchronize()
    lo, hi = (0, 0, 0), size
    names = {}
    for _, tag in gmsh.model.getBoundary([(3, v)], oriented=False):
        c = occ.getCenterOfMass(2, tag)
        for axis in range(3):
            for side, val in (("min", lo[axis]), ("max", hi[axis])):
                if abs(c[axis] - val) < 1e-12:
                    names.setdefault("xyz"[axis] + side, []).append(tag)
    occ.rotate([(3, v)], 0, 0, 0, 0, 0, 1, math.radians(angle_deg))
    occ.synchronize()
    gmsh.model.addPhysicalGroup(3, [v], name="rock")
    for n, tags in names.items():
        gmsh.model.addPhysicalGroup(2, tags, name=n)
    gmsh.option.setNumber("Mesh.MeshSizeMax", mesh_size)


def no_volume():
    """Only a surface: no physical volume."""
    occ = gmsh.model.occ
    r = occ.addRectangle(0, 0, 0, 0.01, 0.01)
    occ.synchronize()
    gmsh.model.addPhysicalGroup(2, [r], name="plate")


def empty_volume():
    """A box "rock" and an empty physical volume "void" (no entities)."""
    box()
    gmsh.model.addPhysicalGroup(3, [], name="void")


def broken():
    raise RuntimeError("this builder fails on purpose")
