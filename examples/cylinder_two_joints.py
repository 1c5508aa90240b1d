"""gmsh builder for examples/cylinder_two_joints.toml: a rock cylinder (50 mm diameter, 100 mm long,
axis along x) crossed by two inclined persistent joints.

Physical groups (the scene refers to them by name):
    volume  "rock"                         the three pieces between the joints
    surface "loaded_end" (x = 0)           the pulse enters here
    surface "far_end"    (x = 0.1 m)       absorbing
    surface "mantle"                        the curved side (free)
    surface "joint_a", "joint_b"           the joints: planes through the axis at x = 35 mm and 70 mm,
                                            their normals tilted 30 deg and -25 deg from the axis

Called by ``dlsm run`` with gmsh initialised and an empty model; it builds and meshes the model.
"""

import math

import gmsh

LENGTH = 0.100
RADIUS = 0.025
JOINTS = {"joint_a": (0.035, 30.0), "joint_b": (0.070, -25.0)}  # x of the centre (m), tilt about z (deg)
MESH_SIZE = 0.005


def build():
    occ = gmsh.model.occ
    cyl = occ.addCylinder(0, 0, 0, LENGTH, 0, 0, RADIUS)
    disks = {}
    for name, (xc, tilt) in JOINTS.items():
        dk = occ.addDisk(xc, 0, 0, 2.5 * RADIUS, 2.5 * RADIUS)  # in the xy plane, normal z
        occ.rotate([(2, dk)], xc, 0, 0, 0, 1, 0, math.pi / 2)  # normal along x
        occ.rotate([(2, dk)], xc, 0, 0, 0, 0, 1, math.radians(tilt))  # tilted about z
        disks[name] = dk
    _, pieces = occ.fragment([(3, cyl)], [(2, t) for t in disks.values()])
    occ.synchronize()
    volumes = [t for _, t in pieces[0]]
    # keep only the parts of the disks inside the cylinder (they bound a volume)
    joints = {}
    for (name, _), children in zip(disks.items(), pieces[1:]):
        inside = [t for _, t in children if len(gmsh.model.getAdjacencies(2, t)[0]) > 0]
        joints[name] = inside
        occ.remove([(2, t) for _, t in children if t not in inside], recursive=True)
    occ.synchronize()
    loaded, far, mantle = [], [], []
    for _, tag in gmsh.model.getBoundary([(3, v) for v in volumes], oriented=False):
        x = occ.getCenterOfMass(2, tag)[0]
        if any(tag in t for t in joints.values()):
            continue
        if abs(x) < 1e-9:
            loaded.append(tag)
        elif abs(x - LENGTH) < 1e-9:
            far.append(tag)
        else:
            mantle.append(tag)
    gmsh.model.addPhysicalGroup(3, volumes, name="rock")
    gmsh.model.addPhysicalGroup(2, loaded, name="loaded_end")
    gmsh.model.addPhysicalGroup(2, far, name="far_end")
    gmsh.model.addPhysicalGroup(2, sorted(set(mantle)), name="mantle")
    for name, tags in joints.items():
        gmsh.model.addPhysicalGroup(2, tags, name=name)
    gmsh.option.setNumber("Mesh.MeshSizeMax", MESH_SIZE)
    gmsh.model.mesh.generate(3)
