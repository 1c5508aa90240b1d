"""A plane-wave source on a rectangular patch of an absorbing box face, for particles and FEM.

The incident velocity v_in(t) enters as the traction 2 Z v_in(t) along the inward normal on the
patch only (formulation.md section 3, restricted to a patch); the face itself stays viscous, so
waves coming back are absorbed there. Both discretisations take the exact share of the patch:

* a particle on the face owns the square of side d around it (clipped to the face); its force
  is 2 Z v_in times the part of that square inside the patch (the rest of
  :func:`dlsm_plugin.boundaries.faces.add_plane_wave_source` is reused unchanged);
* an FE node gets 2 Z v_in times the integral of its basis function over the patch facets
  (a dolfinx facet form; the patch edges must lie on element edges).
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.boundaries.faces import FaceLayer, add_plane_wave_source, face_layer
from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.box import BoxPart, face_axis_side


def _in_plane_axes(face: str) -> tuple[int, int, int]:
    axis, _ = face_axis_side(face)
    a, b = (k for k in range(3) if k != axis)
    return axis, a, b


def patch_layer(region, domain, face: str, patch) -> FaceLayer:
    """Face particles of ``region`` with their area inside ``patch``.

    Args:
        region: a :class:`dlsm_plugin.regions.particles.ParticleRegion` on an aligned lattice.
        domain: the :class:`dlsm_plugin.geometry.box.Box` whose face carries the patch.
        face: face name (``"ymax"``...).
        patch: ``((a0, b0), (a1, b1))``: the rectangle in the face's two in-plane axes (x, y, z
            order without the normal axis) [m].
    """
    axis, a, b = _in_plane_axes(face)
    (a0, b0), (a1, b1) = (np.asarray(p, float) for p in patch)
    if not (a1 > a0 and b1 > b0):
        raise SceneError("source.patch", patch, "needs a0 < a1 and b0 < b1")
    d = region.lattice.diameter
    lo, hi = domain.bounds
    on_face = face_layer(region, BoxPart(domain, domain), face)  # the particles on the face plane
    idx = on_face.particles if on_face is not None else np.zeros(0, np.int64)
    X = region.X[idx]

    def overlap(x, k, p0, p1):
        left = np.maximum(np.maximum(x - 0.5 * d, lo[k]), p0)
        right = np.minimum(np.minimum(x + 0.5 * d, hi[k]), p1)
        return np.clip(right - left, 0.0, None)

    area = overlap(X[:, a], a, a0, a1) * overlap(X[:, b], b, b0, b1)
    keep = area > 1e-12 * d * d
    if not np.any(keep):
        raise SceneError("source.patch", patch, f"covers no particle of face {face}")
    return FaceLayer(idx[keep], area[keep], domain.face_normal(face))


def add_particle_patch_source(region, domain, face: str, patch, pulse, quantity: str = "velocity"):
    """Add the patch source to a particle region (a :class:`dlsm_plugin.regions.particles.SourceTerm`)."""
    return add_plane_wave_source(region, patch_layer(region, domain, face, patch), pulse, quantity)


def fem_patch_force(fem_region, domain, face: str, patch, impedance: float) -> tuple[np.ndarray, np.ndarray]:
    """(dofs, values): the FE nodal force per unit v_in of the patch source, 2 Z int_patch N (-n).

    Args:
        fem_region: a :class:`coupling.fem.FEMRegion`.
        domain: the box whose face carries the patch; face, patch: as :func:`patch_layer`.
        impedance: Z = rho Cp [kg/(m^2 s)] (pass 1/2 for a stress source: then 2 A sigma_in).
    """
    import ufl
    from dolfinx import fem, la
    from dolfinx import mesh as dmesh

    axis, a, b = _in_plane_axes(face)
    _, side = face_axis_side(face)
    (a0, b0), (a1, b1) = (np.asarray(p, float) for p in patch)
    lo, hi = domain.bounds
    plane = hi[axis] if side > 0 else lo[axis]
    msh = fem_region.mesh
    fdim = msh.topology.dim - 1
    tol = 1e-9 * float(domain.size.max())

    def on_patch(x):
        return (
            (np.abs(x[axis] - plane) < tol)
            & (x[a] > a0 - tol)
            & (x[a] < a1 + tol)
            & (x[b] > b0 - tol)
            & (x[b] < b1 + tol)
        )

    facets = np.sort(dmesh.locate_entities_boundary(msh, fdim, on_patch)).astype(np.int32)
    if facets.size == 0:
        raise SceneError("source.patch", patch, f"covers no facet of the FE face {face}")
    mt = dmesh.meshtags(msh, fdim, facets, np.ones(facets.size, dtype=np.int32))
    ds = ufl.Measure("ds", domain=msh, subdomain_data=mt)(1)
    w = ufl.TestFunction(fem_region.V)
    n = ufl.FacetNormal(msh)
    vec = fem.assemble_vector(fem.form(ufl.inner(-2.0 * impedance * n, w) * ds))
    vec.scatter_reverse(la.InsertMode.add)
    values = vec.array[: fem_region.n_dof].copy()
    dofs = np.flatnonzero(values)
    return dofs, values[dofs]


__all__ = ["patch_layer", "add_particle_patch_source", "fem_patch_force"]
