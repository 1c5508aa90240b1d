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


__all__ = ["KEYS", "check_faces", "parse_initial_stress", "plane_stress"]
