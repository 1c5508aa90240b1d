"""Joint laws with state and ``[initial_stress]`` beyond the periodic box columns: the validation
cases of :mod:`dlsm_plugin.validation.cases` (Barton-Bandis P joints, Coulomb S joints) on gmsh
surface joints and in the particle part of coupled columns, against the same exact references
(used by tests/coupling/test_joint_laws_coupled.py).

* :func:`coupled_coulomb_run` - the Coulomb S-wave column as a ``[fem]`` box column: particles
  ``margin_d`` d around the joint, FE beyond, one element (d) wide; sides hold what the plane S wave
  polarised along x needs (faces normal to x hold y and z, faces normal to z hold z), the normal
  stress from ``[initial_stress]``; against :func:`dlsm_plugin.analytic.coulomb_s.s_transient`.
* :func:`gmsh_barton_bandis_run` - the Barton-Bandis P-wave column drawn in gmsh
  (:func:`coupling.studies.gmsh_column`), the joint a gmsh surface, all particles or FE beyond
  ``margin_d`` d; against :func:`dlsm_plugin.analytic.nonlinear_p.p_transient`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.validation import cases

from .studies import _run, fem_layers, gmsh_column, jointed_scene


@dataclass
class LawResult:
    """A column run against its reference: |T| (peak transmitted / peak incident) of both, the
    final slip (m, Coulomb; 0 otherwise) of both, the transmitted waveforms on the run's clock and
    the run's summary."""

    T: float
    T_ref: float
    slip: float
    slip_ref: float
    time: np.ndarray
    v_transmitted: np.ndarray
    v_ref: np.ndarray
    summary: dict

    @property
    def T_error(self) -> float:
        return self.T / self.T_ref - 1.0

    @property
    def waveform_l2(self) -> float:
        return float(np.linalg.norm(self.v_transmitted - self.v_ref) / np.linalg.norm(self.v_ref))


def _particle_core(y_joints, d: float, margin_d: int) -> tuple[float, float]:
    """The lattice planes ``margin_d`` d below the lowest and above the highest joint."""
    a = math.floor((min(y_joints) - margin_d * d) / d + 1e-9) * d
    b = math.ceil((max(y_joints) + margin_d * d) / d - 1e-9) * d
    return a, b


def coulomb_coupled_scene(margin_d: int = 10, coupled: bool = True, **case) -> tuple[dict, dict]:
    """:func:`dlsm_plugin.validation.cases.coulomb_scene` (of the keywords ``case``) as a box column
    one d wide (module docstring); ``coupled=False``: the same column all particles. The joint probe is dropped (a
    coupled scene has point probes only): the slip is read from the joint's state."""
    scene, info = cases.coulomb_scene(**case)
    lay, d = info["layout"], info["d"]
    scene["probes"] = [p for p in scene["probes"] if "joint" not in p]
    scene["domain"]["box"][1][0] = scene["domain"]["box"][1][2] = d
    for p in scene["probes"]:
        p["point"][0] = p["point"][2] = d / 2
    scene["boundaries"].update(xmin="fixed-yz", xmax="fixed-yz", zmin="roller", zmax="roller")
    if coupled:
        L = scene["domain"]["box"][1][1]
        scene["fem"] = fem_layers(d, L, d, [_particle_core(lay.joints, d, margin_d)])
    return scene, info


def joint_slip(sim) -> np.ndarray:
    """(3,) the area-weighted mean plastic slip of the joint bonds with state of a run's particles
    (the + side against the - side, :data:`dlsm_plugin.joints.stateful.STATE_COLUMNS`)."""
    region = sim.region
    particles = getattr(region, "particles", None) or region
    g = particles.pairs.groups[0]
    return (g.area[:, None] * g.state[:, 1:4]).sum(axis=0) / g.area.sum()


def coupled_coulomb_run(
    ks: float,
    normal_stress: float,
    friction_angle_deg: float = 30.0,
    amplitude: float = 1.0,
    lr: float = 1 / 100,
    margin_d: int = 10,
    coupled: bool = True,
) -> LawResult:
    """Run :func:`coulomb_coupled_scene`; |T| and the final slip against the reference."""
    from dlsm_plugin.analytic.coulomb_s import Coulomb

    scene, info = coulomb_coupled_scene(
        margin_d,
        coupled,
        ks=ks,
        normal_stress=normal_stress,
        friction_angle_deg=friction_angle_deg,
        amplitude=amplitude,
        lr=lr,
    )
    lay = info["layout"]
    sim, r = _run(scene)
    slip = joint_slip(sim)
    law = Coulomb(ks, normal_stress, friction_angle_deg)
    probes = dict(r.probes, joint={"slip": np.tile(slip, (len(r.time), 1))})  # the final slip only
    T, _, s, ref, v_tr, v_ref, _ = cases.coulomb_transmission(r.time, probes, lay, law, amplitude, lay.length)
    return LawResult(T, ref.T, s, float(ref.slip[0][-1]), r.time, v_tr, v_ref, r.summary)


def gmsh_barton_bandis_scene(
    kn: float, max_closure: float, amplitude: float, lr: float = 1 / 100, margin_d: int = 10, coupled: bool = False
) -> tuple[dict, dict]:
    """The Barton-Bandis column (:func:`dlsm_plugin.validation.cases.barton_bandis_scene`'s joint
    and pulse) drawn in gmsh, 2 d wide with roller sides, the joint the gmsh surface ``joint0``;
    ``coupled``: FE volumes (gmsh tetrahedra of d) beyond ``margin_d`` d of the joint."""
    scene, info = jointed_scene(kn, 1, 0.0, lr, coupling=None)
    lay, L, d = info["layout"], info["length"], info["d"]
    w = 2 * d
    scene["domain"]["box"][1][0] = scene["domain"]["box"][1][2] = w
    for p in scene["probes"]:
        p["point"][0] = p["point"][2] = w / 2
    a, b = _particle_core(lay.joints, d, margin_d)
    layers = [("fem_low", 0.0, a), ("rock", a, b), ("fem_high", b, L)]
    scene = gmsh_column(scene, layers, ["fem_low", "fem_high"], d, d)
    if not coupled:
        del scene["fem"]
    scene["source"]["amplitude"] = amplitude
    scene["joints"][0].update(law="barton-bandis", max_closure=max_closure)
    return scene, info


def gmsh_barton_bandis_run(
    kn: float, max_closure: float, amplitude: float, lr: float = 1 / 100, margin_d: int = 10, coupled: bool = False
) -> LawResult:
    """Run :func:`gmsh_barton_bandis_scene`; |T| and the waveform against the reference."""
    from dlsm_plugin.analytic.nonlinear_p import BartonBandis

    scene, info = gmsh_barton_bandis_scene(kn, max_closure, amplitude, lr, margin_d, coupled)
    _, r = _run(scene)
    law = BartonBandis(kn, max_closure)
    T, _, ref, v_tr, v_ref = cases.barton_bandis_transmission(
        r.time, r.probes, info["layout"], law, amplitude, info["length"]
    )
    return LawResult(T, ref.T, 0.0, 0.0, r.time, v_tr, v_ref, r.summary)


#: the Coulomb S joint of the validation suite: ks = 0.5 omega Zs at F_PAPER
KS_SUITE = 0.5 * 2 * math.pi * cases.F_PAPER * PAPER_ROCK.Zs

__all__ = [
    "KS_SUITE",
    "LawResult",
    "coulomb_coupled_scene",
    "coupled_coulomb_run",
    "gmsh_barton_bandis_run",
    "gmsh_barton_bandis_scene",
    "joint_slip",
]
