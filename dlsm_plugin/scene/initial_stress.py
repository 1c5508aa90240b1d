"""``[initial_stress] sigma = [xx, yy, zz, yz, xz, xy]`` (Pa, tension positive): a uniform in-situ stress.

The rock is linear, so the run superposes (docs/theory.md, "Initial stress"): the total
displacement is the static field of the uniform stress (a uniform strain per material, in
equilibrium with the face tractions sigma.n) plus the dynamic one the solver steps from rest.
Only what is not linear sees the initial stress: the joints with state start from the normal
stress sigma_n = -n.sigma.n (compression positive) and the shear traction tau = sigma.n - (n.sigma.n) n
on their plane, and their laws work on the total stresses. A face must be able to carry its
static traction: a periodic or viscous face can (a viscous face applies it as a constant force,
the dashpot acts on the motion), a face that holds components carries those, and the rest of the
traction must vanish (a free face carries none, a roller face no shear).
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.errors import SceneError

KEYS = {"sigma"}


def parse_initial_stress(data: dict, check_keys) -> np.ndarray | None:
    """The (3, 3) stress tensor of ``[initial_stress]`` (None without the section)."""
    if "initial_stress" not in data:
        return None
    table = data["initial_stress"]
    check_keys("initial_stress", table, KEYS)
    if "sigma" not in table:
        raise SceneError("initial_stress.sigma", None, "is required: [xx, yy, zz, yz, xz, xy] in Pa")
    v = table["sigma"]
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (6,) or not np.all(np.isfinite(a)):
        raise SceneError("initial_stress.sigma", v, "must be six finite numbers [xx, yy, zz, yz, xz, xy] (Pa)")
    xx, yy, zz, yz, xz, xy = a
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def plane_stress(sigma: np.ndarray | None, normal) -> tuple[float, float, float, float]:
    """(sigma_n, tau_x, tau_y, tau_z) on the plane of unit ``normal`` (module docstring); zeros
    without an initial stress."""
    if sigma is None:
        return 0.0, 0.0, 0.0, 0.0
    n = np.asarray(normal, float)
    t = sigma @ n
    tn = float(t @ n)
    tau = t - tn * n
    return -tn, float(tau[0]), float(tau[1]), float(tau[2])


def check_faces(sigma: np.ndarray | None, boundaries: dict, kind_of) -> None:
    """Every box face can carry its static traction sigma.n (module docstring); ``kind_of(name,
    key)`` gives a face's BoundaryKind."""
    if sigma is None:
        return
    scale = float(np.abs(sigma).max())
    for face, name in boundaries.items():
        kind = kind_of(name, f"boundaries.{face}")
        if kind.periodic or kind.absorbing:
            continue
        axis = "xyz".index(face[0])
        n = np.eye(3)[axis] * (1.0 if face.endswith("max") else -1.0)
        t = sigma @ n
        held = kind.components(axis)
        free = [c for c in range(3) if c not in held]
        bad = [c for c in free if abs(t[c]) > 1e-12 * scale]
        if bad:
            raise SceneError(
                f"boundaries.{face}",
                name,
                f"cannot carry the static traction sigma.n = {[float(f'{x:.6g}') for x in t]} Pa of "
                f"initial_stress.sigma (a {name!r} face carries no {'xyz'[bad[0]]} traction); "
                "use a viscous face (it keeps the static traction), a periodic pair or one that holds it",
            )


def _round(t) -> list[float]:
    return [float(f"{x:.6g}") for x in t]


#: the traction a plane gmsh face may leave uncarried, relative to max |sigma|: the round-off of
#: an outward normal from meshed node coordinates (a plane face's normal along an axis is exact)
SURFACE_RTOL = 1e-9


def check_surfaces(sigma: np.ndarray | None, domain, boundaries: dict, kind_of) -> None:
    """Every outer face of a gmsh model can carry its static traction sigma.n (module docstring),
    checked on each boundary triangle of the mesh with its outward normal (what the face particles
    get, :mod:`dlsm_plugin.boundaries.faces`; on a curved surface to the error of its facets'
    normals, :func:`dlsm_plugin.geometry.gmsh.outer_faces`): a viscous triangle carries all of it, a holding one
    its held components (holding the normal one: along the axis nearest its normal), a triangle on
    no acting surface of ``boundaries`` none. ``kind_of(name, key)`` gives a surface's BoundaryKind."""
    if sigma is None:
        return
    from dlsm_plugin.geometry.gmsh import outer_faces

    faces = outer_faces(domain)
    cen, nrm, size = faces["centroid"], faces["normal"], np.sqrt(faces["area"])
    if not len(cen):
        return
    traction = nrm @ sigma  # sigma is symmetric: row k is sigma n_k
    carried = np.zeros((len(cen), 3), bool)
    axis = np.argmax(np.abs(nrm), axis=1)
    kinds = {}
    for name, kname in boundaries.items():
        kind = kinds[name] = kind_of(kname, f"boundaries.{name}")
        if not kind.acts:
            continue
        dist, _ = domain.surface_distance(name, cen, radius=1e-6 * float(size.max()))
        on = np.flatnonzero(dist <= 1e-6 * size)
        if kind.absorbing:
            carried[on] = True
        elif kind.holds == "normal":
            carried[on, axis[on]] = True
        else:
            carried[np.ix_(on, kind.components())] = True
    # a curved surface's facets turn its normal by up to ``facet`` (|dn|): its traction is known to
    # |sigma|_2 |dn| (the largest principal stress's magnitude), the uncarried rest must stay below
    tol = SURFACE_RTOL * float(np.abs(sigma).max()) + float(np.abs(np.linalg.eigvalsh(sigma)).max()) * faces["facet"]
    bad = ~carried & (np.abs(traction) > tol[:, None])
    if bad.any():
        k = int(np.flatnonzero(bad.any(axis=1))[0])
        _refuse_face(domain, boundaries, kinds, cen[k], size[k], traction[k], int(np.argmax(bad[k])))


def _refuse_face(domain, boundaries: dict, kinds: dict, point, size: float, t, c: int) -> None:
    """The SceneError of an outer face at ``point`` that cannot carry the traction ``t``."""
    names = list(boundaries) + [n for n in domain.surface_names if n not in boundaries]
    where = f"at {_round(point)} m"
    for name in names:
        dist, _ = domain.surface_distance(name, np.asarray(point)[None, :], radius=1e-6 * size)
        if dist[0] <= 1e-6 * size:
            listed = name in boundaries
            raise SceneError(
                f"boundaries.{name}",
                boundaries.get(name),
                f"{'' if listed else 'is not listed (so free) and '}cannot carry the static traction sigma.n = "
                f"{_round(t)} Pa of initial_stress.sigma {where} (a {kinds[name].name if listed else 'free'!r} "
                f"surface carries no {'xyz'[c]} "
                "traction there); use a viscous surface (it keeps the static traction) or one that holds it",
            )
    raise SceneError(
        "initial_stress.sigma",
        _round(t),
        f"is the static traction sigma.n on an outer face {where} that is in no physical surface (so free): "
        "name that face in a physical surface and make it viscous, or one that holds it",
    )


def check_materials(sigma: np.ndarray | None, domain, materials: dict) -> None:
    """A uniform stress is the static field of volumes of different materials bonded together only
    where their strains eps = ((1 + nu) sigma - nu tr(sigma) I) / E agree in the plane of the
    surfaces they share (compatibility: the same stretch on both sides); refused otherwise."""
    if sigma is None or len({materials[v] for v in domain.volume_names}) < 2:
        return
    from dlsm_plugin.geometry.gmsh import volume_interfaces

    mats = [materials[v] for v in domain.volume_names]
    eps = np.array([((1 + m.nu) * sigma - m.nu * np.trace(sigma) * np.eye(3)) / m.E for m in mats])
    cen, nrm, a, b = volume_interfaces(domain)
    diff = eps[a] - eps[b]
    P = np.eye(3)[None] - nrm[:, :, None] * nrm[:, None, :]
    gap = np.abs(P @ diff @ P).max(axis=(1, 2), initial=0.0)
    scale = float(np.abs(eps).max())
    bad = np.flatnonzero(gap > 1e-9 * scale)
    if bad.size:
        k = int(bad[0])
        va, vb = domain.volume_names[a[k]], domain.volume_names[b[k]]
        raise SceneError(
            "initial_stress.sigma",
            _round([sigma[0, 0], sigma[1, 1], sigma[2, 2], sigma[1, 2], sigma[0, 2], sigma[0, 1]]),
            f"is not the static stress of volumes '{va}' and '{vb}' bonded together: their materials strain "
            f"differently in the plane of the surface they share at {_round(cen[k])} m (by {gap[k]:.3g}), so "
            "a uniform stress is not compatible there; give them one material or a stress that strains both alike",
        )


__all__ = ["KEYS", "check_faces", "check_materials", "check_surfaces", "parse_initial_stress", "plane_stress"]
