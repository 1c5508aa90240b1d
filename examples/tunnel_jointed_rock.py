"""gmsh builder for examples/tunnel_jointed_rock.toml: a circular tunnel in a rock mass crossed by two
joint sets near it; particles in the jointed zone around the tunnel, finite elements beyond.

All lengths are whole multiples of the lattice spacing ``d`` (the scene's ``lattice.diameter``),
so the jointed zone's faces lie on lattice planes (the coupled scene's interface rules).

Physical groups (the scene refers to them by name):
    volume  "jointed_zone"   the square zone around the tunnel (particles)
    volume  "far_field"      the rest of the rock mass (gmsh tetrahedra, graded away from the zone)
    surface "xmin"           the face the plane P wave enters through
    surface "xmax", "ymin", "ymax"   the other outer faces (absorbing)
    surface "zmin", "zmax"   the faces across the tunnel axis (rollers: plane strain)
    surface "tunnel_wall"    the opening (free)
    surface "joint_a<k>"     set A: persistent joints across the zone (dip ``dip_a_deg``)
    surface "joint_b<k>"     set B: finite joints beside the tunnel (dip ``dip_b_deg``)

Called by ``dlsm run`` with gmsh initialised and an empty model; it builds the model and sets the
mesh sizes (``dlsm`` meshes it, with the zone's faces as lattice grids). The all-particle
reference is the same builder with no ``[fem]`` section.
"""

import math

import gmsh


def build(
    d: float = 0.25,
    size_d: int = 300,
    zone_half_d: int = 32,
    radius_d: int = 12,
    thickness_d: int = 4,
    near_h_d: float = 2.0,
    far_h_d: float = 6.0,
    spacing_a_d: int = 16,
    dip_a_deg: float = 60.0,
    dip_b_deg: float = -30.0,
    length_b_d: int = 20,
):
    occ = gmsh.model.occ
    L, T = size_d * d, thickness_d * d
    c = 0.5 * L  # the tunnel axis: x = y = L / 2
    a = zone_half_d * d
    r = radius_d * d
    outer = occ.addBox(0, 0, 0, L, L, T)
    zone = occ.addBox(c - a, c - a, 0, 2 * a, 2 * a, T)
    far, _ = occ.cut([(3, outer)], [(3, zone)], removeTool=False)
    tunnel = occ.addCylinder(c, c, 0, 0, 0, T, r)
    rock, _ = occ.cut([(3, zone)], [(3, tunnel)])
    _, parts = occ.fragment(far, rock)  # the zone and the far field share their four faces
    occ.synchronize()
    vols = {
        "far_field": sorted({v for p in parts[: len(far)] for _, v in p}),
        "jointed_zone": sorted({v for p in parts[len(far) :] for _, v in p}),
    }

    # joints: planes through the zone (normals in the x-y plane), kept where they cross the rock
    # of the zone; separate surfaces, not fragmented with the volumes (a joint only says which
    # bonds it cuts)
    def joint(px, py, dip_deg, half_length):
        t = math.radians(dip_deg)
        ux, uy = math.cos(t), math.sin(t)  # along the joint trace in the x-y plane
        rect = occ.addRectangle(-half_length, 0, 0, 2 * half_length, T)  # in x-y first: x along u, y along z
        occ.rotate([(2, rect)], 0, 0, 0, 1, 0, 0, math.pi / 2)  # into the x-z plane
        occ.rotate([(2, rect)], 0, 0, 0, 0, 0, 1, math.atan2(uy, ux))
        occ.translate([(2, rect)], px, py, 0)
        cut, _ = occ.intersect([(2, rect)], [(3, v) for v in vols["jointed_zone"]], removeTool=False)
        return [t for _, t in cut]

    joints = {}
    n_a = int(2 * a / (spacing_a_d * d))
    for k in range(n_a):  # set A: persistent, spaced along x through the zone
        off = (k - (n_a - 1) / 2) * spacing_a_d * d
        tags = joint(c + off, c, dip_a_deg, 2 * a)
        if tags:
            joints[f"joint_a{k}"] = tags
    for k, side in enumerate((-1, 1)):  # set B: two finite joints, above and below the tunnel
        tags = joint(c + 0.5 * side * r, c + side * (r + 0.5 * (a - r)), dip_b_deg, 0.5 * length_b_d * d)
        if tags:
            joints[f"joint_b{k}"] = tags
    occ.synchronize()

    faces = {k: [] for k in ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax", "tunnel_wall")}
    tol = 1e-6 * L
    for _, s in gmsh.model.getBoundary([(3, v) for v in vols["far_field"] + vols["jointed_zone"]], oriented=False):
        s = abs(s)
        x, y, z = occ.getCenterOfMass(2, s)
        if gmsh.model.getType(2, s) != "Plane":
            faces["tunnel_wall"].append(s)
        elif abs(z) < tol:
            faces["zmin"].append(s)
        elif abs(z - T) < tol:
            faces["zmax"].append(s)
        elif abs(x) < tol:
            faces["xmin"].append(s)
        elif abs(x - L) < tol:
            faces["xmax"].append(s)
        elif abs(y) < tol:
            faces["ymin"].append(s)
        elif abs(y - L) < tol:
            faces["ymax"].append(s)
    for name, v in vols.items():
        gmsh.model.addPhysicalGroup(3, v, name=name)
    for name, s in {**faces, **joints}.items():
        gmsh.model.addPhysicalGroup(2, sorted(set(s)), name=name)

    # sizes: near_h_d d at the zone (its faces, the tunnel wall and the joints), growing to far_h_d d
    zone_faces = [
        s
        for _, s in gmsh.model.getBoundary([(3, v) for v in vols["jointed_zone"]], oriented=False)
        if abs(s) not in faces["zmin"] + faces["zmax"]
    ]
    dist = gmsh.model.mesh.field.add("Distance")
    gmsh.model.mesh.field.setNumbers(dist, "SurfacesList", [abs(s) for s in zone_faces])
    grade = gmsh.model.mesh.field.add("Threshold")
    gmsh.model.mesh.field.setNumber(grade, "InField", dist)
    gmsh.model.mesh.field.setNumber(grade, "SizeMin", near_h_d * d)
    gmsh.model.mesh.field.setNumber(grade, "SizeMax", far_h_d * d)
    gmsh.model.mesh.field.setNumber(grade, "DistMin", 4 * near_h_d * d)
    gmsh.model.mesh.field.setNumber(grade, "DistMax", 0.5 * (L / 2 - a))
    gmsh.model.mesh.field.setAsBackgroundMesh(grade)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.MeshSizeMax", far_h_d * d)
