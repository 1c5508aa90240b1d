"""Is a model's stiffness positive semi-definite? The smallest eigenvalues of K, and the check that
refuses an indefinite model (``[lattice] shear = "paper"`` with nu > 0.25) before it runs.

Which models can be indefinite, and which are proven definite without a spectrum, the bond law
says (``may_be_indefinite``, ``certified_definite``; the DLSM's star certificates:
:mod:`dlsm_plugin.bonds.dlsm.certificates`). The DLSM's hybrid (default) and volumetric formulations
are positive semi-definite by construction (the argument in docs/theory.md). The paper's Eqs 1-2
have ks < 0 for nu > 0.25, and wherever a particle's neighbourhood is incomplete (free faces,
joint-cut bonds, ragged rotated faces, irregular packings) K then has negative eigenvalues: central
differences grow those modes exponentially at any step. :func:`check_definite` finds the smallest
eigenvalue of B = M^-1/2 K M^-1/2 on the free dofs with ARPACK (Lanczos, matrix-free: one force
evaluation per iteration) and refuses the model if it is below -``tol`` x the largest.
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin import registry
from dlsm_plugin.errors import SceneError
from dlsm_plugin.joints.pairs import linear_joints

#: eigenvalue ratio below which a model counts as indefinite (round-off of K u is ~1e-15 of the
#: largest eigenvalue; an unstable mode with ratio -1e-8 grows by e in ~1e4 steps at 0.8 dt_crit)
INDEFINITE_RATIO = 1e-8


def mass_scaled_operator(region):
    """(LinearOperator B = M^-1/2 K M^-1/2 on the free dofs, free mask) of any Region."""
    from scipy.sparse.linalg import LinearOperator

    free = ~np.asarray(region.fixed, bool) & (np.asarray(region.mass) > 0)
    s = 1.0 / np.sqrt(region.mass[free])
    u = np.zeros(region.n_dof)
    f = np.zeros(region.n_dof)

    def matvec(x):
        u[free] = s * np.ravel(x)
        with linear_joints(region):  # joints with state: their stiffest tangents, no state change
            region.internal_force(u, f)
        return -s * f[free]

    k = int(free.sum())
    return LinearOperator((k, k), matvec=matvec, dtype=np.float64), free


def extreme_eigenvalues(region, k: int = 4, tol: float = 1e-9, dense_below: int = 3000) -> tuple[np.ndarray, float]:
    """(the ``k`` smallest eigenvalues of B, its largest eigenvalue) [1/s^2].

    Up to ``dense_below`` free dofs B is formed column by column and solved densely (exact, all
    multiplicities). Above, ARPACK's Lanczos on lambda_max I - B (no factorisation); a cluster of
    near-zero eigenvalues (a very soft joint) can keep it from converging, and then the Ritz values
    it has converged are returned (an isolated negative eigenvalue converges first).
    """
    from scipy.sparse.linalg import ArpackNoConvergence, LinearOperator, eigsh

    B, _ = mass_scaled_operator(region)
    n = B.shape[0]
    if n <= dense_below:
        dense = B @ np.eye(n)
        w = np.linalg.eigvalsh(0.5 * (dense + dense.T))
        return w[:k], float(w[-1])
    lmax = float(eigsh(B, k=1, which="LA", return_eigenvectors=False, tol=1e-6)[0])
    shifted = LinearOperator(B.shape, matvec=lambda x: lmax * np.ravel(x) - B @ np.ravel(x), dtype=np.float64)
    try:
        top = eigsh(
            shifted, k=k, which="LA", return_eigenvectors=False, tol=tol, ncv=min(n - 1, max(4 * k, 40)), maxiter=3000
        )
    except ArpackNoConvergence as exc:
        top = exc.eigenvalues if len(exc.eigenvalues) else np.array([lmax])
    return np.sort(lmax - np.asarray(top)), lmax


def smallest_eigenvalue_ratio(region) -> float:
    """lambda_min / lambda_max of B (0 up to round-off for a free body, < 0 if indefinite)."""
    w, lmax = extreme_eigenvalues(region, k=1)
    return float(w[0] / lmax)


def check_definite(region, key: str = "lattice.shear", value: str = "paper") -> float:
    """Raise a SceneError naming ``key`` if the model's K has a negative eigenvalue; return the ratio."""
    ratio = smallest_eigenvalue_ratio(region)
    if ratio < -INDEFINITE_RATIO:
        raise SceneError(
            key,
            value,
            f"makes this model's stiffness indefinite (smallest/largest eigenvalue "
            f"{ratio:.3g}): with nu > 0.25 the paper's negative shear springs are unstable where "
            "a neighbourhood is incomplete (free faces, joints, rotation, jitter); use "
            "shear = 'hybrid' (the default) or 'volumetric', stable for every nu",
        )
    return ratio


def scene_materials(scene) -> list:
    """Every material of a scene ([material] and [materials.<volume>])."""
    mats = [] if scene.material is None else [scene.material]
    return mats + list(getattr(scene, "materials", {}).values())


def check_scene_region(scene, region):
    """``region`` after :func:`check_definite` where the scene's bond law says the model may be
    indefinite and its certificate (cheap; the DLSM's star certificate with the paper's own
    springs) does not prove it definite; only then is the spectrum computed."""
    law = registry.get(registry.BOND_LAWS, getattr(scene, "bond_law", "dlsm"), "lattice.bond_law")
    if law.may_be_indefinite(getattr(scene, "shear", law.default_formulation), scene_materials(scene)):
        part = getattr(region, "particles", region)  # the particle part of a coupled region
        if part is None or not law.certified_definite(part):
            check_definite(region)
    return region


__all__ = [
    "INDEFINITE_RATIO",
    "check_definite",
    "check_scene_region",
    "extreme_eigenvalues",
    "mass_scaled_operator",
    "scene_materials",
    "smallest_eigenvalue_ratio",
]
