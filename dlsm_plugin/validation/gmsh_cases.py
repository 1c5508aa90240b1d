"""gmsh builders of the validation studies (``[geometry] builder = "<this file>:<function>"``)."""

import gmsh


def cylinder(radius=0.0035, length=0.007):
    """A cylinder along x (curved free mantle, flat ends): volume "rock", surfaces "end0", "end1", "mantle"."""
    occ = gmsh.model.occ
    v = occ.addCylinder(0, 0, 0, length, 0, 0, radius)
    occ.synchronize()
    gmsh.model.addPhysicalGroup(3, [v], name="rock")
    ends, mantle = [], []
    for _, tag in gmsh.model.getBoundary([(3, v)], oriented=False):
        c = occ.getCenterOfMass(2, tag)
        (ends if abs(c[0]) < 1e-12 or abs(c[0] - length) < 1e-12 else mantle).append(tag)
    ends.sort(key=lambda t: occ.getCenterOfMass(2, t)[0])
    gmsh.model.addPhysicalGroup(2, [ends[0]], name="end0")
    gmsh.model.addPhysicalGroup(2, [ends[1]], name="end1")
    gmsh.model.addPhysicalGroup(2, mantle, name="mantle")
    gmsh.option.setNumber("Mesh.MeshSizeMax", radius)


__all__ = ["cylinder"]
