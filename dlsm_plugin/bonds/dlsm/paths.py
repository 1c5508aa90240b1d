"""Which force path a DLSM region runs (``[solver] path``): the box stencil or the general CSR plan.

* ``"csr"``: :func:`dlsm_plugin.bonds.dlsm.csr_plan.plan_region`, any lattice, joints, ghosts;
* ``"stencil"``: :mod:`dlsm_plugin.bonds.dlsm.kernels_stencil` (fused passes A-C on a padded grid,
  ~1.8x the csr force in ``dlsm bench``) for an axis-aligned box lattice without joint bonds or
  periodic ghosts; all three lattice formulations (the hybrid's volumetric particles and one-sided
  shear shares beside box edges included) are exact on it;
* ``"auto"`` (default): the stencil where the model allows it and it pays (at least
  :data:`STENCIL_MIN_PARTICLES` owned particles: smaller models step in compiled spans on the csr
  plan, :mod:`dlsm_plugin.solver.fused`), else csr.

:class:`StencilForce` keeps the region's particle order and state: each step scatters u onto the
grid and gathers f back (~2 x 48 B per particle, part of the measured step; docs/performance.md),
so probes, fields, sources, dashpots, checkpoints and the run guard see the same arrays on both
paths. The two paths sum the same terms in another order: forces agree to round-off (~1e-15
relative).
"""

from __future__ import annotations

import logging

import numpy as np

from dlsm_plugin.errors import SceneError

log = logging.getLogger(__name__)

#: the values of ``[solver] path``
PATHS = ("auto", "csr", "stencil")
#: "auto" runs the stencil from this many owned particles on (below, the fused csr spans win)
STENCIL_MIN_PARTICLES = 20000


class StencilForce:
    """The bond plan of the stencil path (:class:`~dlsm_plugin.bonds.law.BondPlan`): f = -K u in the
    region's order, through the grid fields ``U``, ``F`` of a
    :class:`~dlsm_plugin.bonds.dlsm.kernels_stencil.StencilPlan`."""

    path = "stencil"

    def __init__(self, st):
        self.st = st
        self.U = st.field()  # u of the last force evaluation, on the grid (padding stays 0)
        self.F = st.field()

    def force(self, u: np.ndarray, f: np.ndarray) -> None:
        """f = -K u, (n, 3) arrays in the region's order (f overwritten)."""
        from dlsm_plugin.bonds.dlsm.kernels_stencil import gather_from_grid, scatter_to_grid

        st = self.st
        scatter_to_grid(np.ascontiguousarray(u.reshape(st.n, 3)), st.idx, self.U)
        st.force(self.U, self.F)
        gather_from_grid(self.F, st.idx, f.reshape(st.n, 3))

    def strain(self, particles=None) -> np.ndarray:
        """(k, 6) strain (xx, yy, zz, yz, xz, xy) of the last force evaluation."""
        idx = self.st.idx if particles is None else self.st.idx[np.asarray(particles)]
        return self.st.strain_at(self.U, idx.reshape(-1))


def stencil_refusal(region) -> str | None:
    """Why the stencil cannot run this region's model (None: it may; the plan itself checks the
    lattice: an axis-aligned box filled with the complete 6+12 bond set of one spacing)."""
    pairs = getattr(region, "pairs", None)
    if pairs is not None and pairs.i.size:
        return "the model has joint bonds (joints run on the csr path)"
    if getattr(region, "halo", None) is not None:
        return "an MPI rank's part of the model (its halo is filled between the csr passes)"
    if getattr(region, "n_owned", region.n_particles) != region.n_particles:
        return "the model has periodic ghost particles (periodic faces run on the csr path)"
    lat = getattr(region, "lattice", None)
    if lat is None or getattr(lat, "grid_index", None) is None:
        return "the lattice has no grid index (not a cubic lattice)"
    return None


def plan_path(plan) -> str:
    """ "stencil" or "csr": the path of a region's bond plan."""
    return getattr(plan, "path", "csr")


def choose_plan(region, path: str, csr_plan):
    """The region's bond plan on ``path`` (:data:`PATHS`); ``csr_plan()`` builds the csr one.

    "stencil" raises a SceneError naming ``solver.path`` with the property of the model that rules
    it out; "auto" falls back to csr there (logged)."""
    if path not in PATHS:
        raise SceneError("solver.path", path, f"allowed: {', '.join(PATHS)}")
    if path == "csr":
        return csr_plan()
    if path == "auto" and region.n_owned < STENCIL_MIN_PARTICLES:
        return csr_plan()
    why = stencil_refusal(region)
    if why is None:
        from dlsm_plugin.bonds.dlsm.kernels_stencil import stencil_plan_from_region

        try:
            return StencilForce(stencil_plan_from_region(region))
        except ValueError as e:
            why = str(e).removeprefix("stencil path: ")
    if path == "stencil":
        raise SceneError("solver.path", path, f"the stencil path cannot run this model: {why} (use 'auto' or 'csr')")
    log.info("force path: csr (the stencil cannot run this model: %s)", why)
    return csr_plan()


__all__ = ["PATHS", "STENCIL_MIN_PARTICLES", "StencilForce", "choose_plan", "plan_path", "stencil_refusal"]
