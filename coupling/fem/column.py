"""The FEM-only plane-wave column: the reference the particle model is compared against.

A roller column (source on ymax, absorbing ymin) run by the one time loop:
:class:`~dlsm_plugin.solver.integrator.CentralDifference` stepped by
:class:`~dlsm_plugin.solver.simulation.StepLoop` (whose run guard stops a run that goes wrong).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from dlsm_plugin.errors import SceneError
from dlsm_plugin.material import PAPER_ROCK, Material
from dlsm_plugin.solver.integrator import CentralDifference
from dlsm_plugin.solver.run_guard import RunFailure
from dlsm_plugin.solver.simulation import StepLoop

from .boundaries import PlaneWaveSource
from .mesh import box_mesh
from .output import FEMFieldWriter
from .region import FEMRegion

log = logging.getLogger(__name__)

__all__ = ["ColumnResult", "run_fem_column"]


@dataclass
class ColumnResult:
    """Probe histories of a plane-wave column run; velocities along the propagation direction.

    Attributes:
        y: probe heights [m]; y_source: the source face (ymax) [m].
        t_v, v: times (n + 1/2) dt and particle velocity [m/s] (n_t, n_probes).
        t_u, u: times (n + 1) dt and displacement [m] (n_t, n_probes).
        energy: kinetic(t_v) + potential(t_u) [J] at each sample (n_t,).
        dt, dt_crit: the step used and the critical step [s]; n_dof; wall_time [s] of the loop.
        pulse, Cp: the incident pulse and the P-wave speed used for the exact solution.
        fields: path of the field series' index ``fem_fields.xdmf`` (or None).
        failure: where the run guard stopped a run that went wrong (then the histories end
            there), else None.
    """

    y: np.ndarray
    y_source: float
    t_v: np.ndarray
    v: np.ndarray
    t_u: np.ndarray
    u: np.ndarray
    energy: np.ndarray
    dt: float
    dt_crit: float
    n_dof: int
    wall_time: float
    pulse: Callable
    Cp: float
    fields: Path | None = None
    failure: RunFailure | None = None

    def exact_velocity(self) -> np.ndarray:
        """The delayed incident pulse v_in(t - (y_source - y) / Cp) at each probe."""
        lag = (self.y_source - self.y) / self.Cp
        return np.asarray(self.pulse(self.t_v[:, None] - lag[None, :]), dtype=float)

    def errors(self) -> dict[str, np.ndarray]:
        """Per probe: relative peak error (|max v| vs |max v_exact|) and relative L2 error."""
        ve = self.exact_velocity()
        pk = np.abs(self.v).max(axis=0)
        pe = np.abs(ve).max(axis=0)
        l2 = np.linalg.norm(self.v - ve, axis=0) / np.linalg.norm(ve, axis=0)
        return {"peak": np.abs(pk - pe) / pe, "l2": l2}


def run_fem_column(
    pulse,
    *,
    length: float,
    h: float,
    material: Material = PAPER_ROCK,
    width_cells: int = 2,
    cell: str = "hexahedron",
    degree: int = 1,
    probes_y: Sequence[float] | None = None,
    t_end: float | None = None,
    dt_factor: float = 0.9,
    plane_average: bool = False,
    output: str | os.PathLike | None = None,
    output_every: int = 10,
    wave_boundary: str = "viscous",
) -> ColumnResult:
    """FEM-only plane P-wave column: source on ymax, absorbing ymin, rollers on the four sides.

    The box is ``[0, w] x [0, length] x [0, w]`` with w = width_cells * h. Runs
    :class:`~dlsm_plugin.solver.integrator.CentralDifference` at ``dt_factor * stable_dt``.

    Args:
        pulse: incident particle velocity v_in(t) [m/s] (with ``.duration`` unless t_end given).
        length: column length along y [m]; h: element size [m].
        material, width_cells, cell, degree: the model.
        probes_y: probe heights [m] (default 0.75, 0.5, 0.25 of the length), on the column axis.
        t_end: run time [s]; default 1.2 length / Cp + pulse duration (the pulse has left).
        dt_factor: fraction of the critical step.
        plane_average: probe the mean over the node plane instead of the axis point.
        output: folder for the field series every ``output_every`` steps (None: no fields).
        wave_boundary: kind of the ymin face (``"viscous"``; ``"fixed"``/``"free"`` reflect).

    Returns:
        ColumnResult with the probe histories and the energy history.
    """
    if not 0 < dt_factor <= 1:
        raise SceneError("fem.dt_factor", dt_factor, "allowed 0 < dt_factor <= 1")
    if probes_y is None:
        probes_y = (0.75 * length, 0.5 * length, 0.25 * length)
    y = np.asarray(probes_y, dtype=float).reshape(-1)
    if np.any((y < 0) | (y > length)):
        raise SceneError("probe.y", y.tolist(), f"allowed 0 <= y <= length = {length:g}")
    if t_end is None:
        dur = getattr(pulse, "duration", None)
        if dur is None:
            raise SceneError("fem.t_end", None, "needed for a pulse without a duration")
        t_end = 1.2 * length / material.Cp + float(dur)
    w = width_cells * h
    fmesh = box_mesh(((0.0, 0.0, 0.0), (w, length, w)), (h, h, h), cell=cell)
    bnd = {"xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller", "ymin": wave_boundary}
    region = FEMRegion(fmesh, material, degree=degree, boundaries=bnd, sources=[PlaneWaveSource("ymax", pulse, "P")])
    if plane_average:
        P = sp.vstack([region.plane_probe_operator("y", yy)[1] for yy in y]).tocsr()
    else:
        pts = np.column_stack([np.full(y.size, 0.5 * w), y, np.full(y.size, 0.5 * w)])
        P = region.probe_operator(pts)[1::3]  # y components
    sign = -1.0  # propagation along -y (inward from ymax)
    dt_crit = region.stable_dt()
    dt = dt_factor * dt_crit
    n_steps = int(math.ceil(t_end / dt))
    integ = CentralDifference(region, dt)
    U = np.empty((n_steps, y.size))
    Vv = np.empty((n_steps, y.size))
    E = np.empty(n_steps)
    writer = FEMFieldWriter(region, output, every=output_every) if output is not None else None
    loop = StepLoop(integ, n_steps, progress=False, dt_critical=dt_crit)
    try:
        with loop:
            for n in loop:  # the forces at u[n] are computed: advance to n + 1
                due = writer is not None and writer.due(n)
                if due:
                    u_n, v_before = integ.u.copy(), integ.v.copy()
                integ.advance()
                U[n] = sign * (P @ integ.u)
                Vv[n] = sign * (P @ integ.v)
                E[n] = region.kinetic_energy(integ.v) - 0.5 * float(np.dot(integ.u, _fint(region, integ.u)))
                if due and writer is not None:  # step n at t = n dt: u[n], v[n] = (v[n-1/2] + v[n+1/2]) / 2
                    writer.write(n, n * dt, u_n, 0.5 * (v_before + integ.v))
    finally:
        if writer is not None:
            writer.close()
    wall = time.perf_counter() - loop.t_start
    done = integ.step_index
    if loop.failure is not None:
        log.warning("FEM column: %s", loop.failure.message())
    log.info("FEM column: %d steps of %.4g s, %d dofs, %.2f s", done, dt, region.n_dof, wall)
    t_u = dt * np.arange(1, done + 1)
    return ColumnResult(
        y=y,
        y_source=float(length),
        t_v=t_u - 0.5 * dt,
        v=Vv[:done],
        t_u=t_u,
        u=U[:done],
        energy=E[:done],
        dt=dt,
        dt_crit=dt_crit,
        n_dof=region.n_dof,
        wall_time=wall,
        pulse=pulse,
        Cp=material.Cp,
        fields=None if writer is None else writer.path,
        failure=loop.failure,
    )


def _fint(region: FEMRegion, u: np.ndarray) -> np.ndarray:
    f = np.empty(region.n_dof)
    region.internal_force(u, f)
    return f
