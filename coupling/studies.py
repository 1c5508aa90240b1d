"""Scenes and measurements of the coupled FEM-DLSM model (used by tests/coupling/test_coupling.py and
benchmarks/coupling_study.py).

* :func:`sandwich_column` - FEM | DLSM | FEM plane-wave column (roller sides) as a scene dict.
* :func:`interface_reflection` - spurious reflection at both interfaces of an intact sandwich,
  measured against an all-FEM column with the same h and dt (the difference is what the
  interfaces send back; :func:`reflection_ratios` for runs of one's own).
* :func:`jointed_run` - the paper's jointed columns (dlsm_plugin.validation.cases) with FEM
  outside a DLSM core around the joints (or around each joint), |T| against VWS.
* :func:`patch_scene` - a 3D block with a square velocity source on part of one face, for
  DLSM-versus-FEM waveforms at several distances and angles.
* :func:`free_block`, :func:`energy_history` - a closed coupled block and the discrete energy
  central differences conserve in it.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.sources.pulses import HalfSine, Ricker
from dlsm_plugin.validation import cases

CP = PAPER_ROCK.Cp


def material_table(m=PAPER_ROCK) -> dict:
    return {"density": m.rho, "youngs_modulus": m.E, "poisson_ratio": m.nu}


def column(
    length: float,
    d: float,
    width: float,
    frequency: float,
    duration: float,
    probes: dict,
    pulse: str = "half-sine",
    joints=(),
    kn: float = 0.0,
) -> dict:
    """A roller column along y (source on ymax, viscous ymin) as a scene dict."""
    s = {
        "material": material_table(),
        "lattice": {"kind": "cubic", "diameter": d},
        "domain": {"box": [[0.0, 0.0, 0.0], [width, length, width]]},
        "source": {"face": "ymax", "quantity": "velocity", "pulse": pulse, "frequency": frequency, "amplitude": 1.0},
        "boundaries": {"ymin": "viscous", "xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller"},
        "probes": [{"name": n, "point": [width / 2, y, width / 2], "average": "plane"} for n, y in probes.items()],
        "time": {"duration": duration, "safety": 0.8},
    }
    if joints:
        s["joints"] = [{"point": [0.0, y, 0.0], "normal": [0.0, 1.0, 0.0], "kn": kn, "ks": kn} for y in joints]
    return s


def fem_layers(
    width: float,
    length: float,
    h: float,
    particle_slabs,
    cell: str = "hexahedron",
    degree: int = 1,
    hy: float | None = None,
) -> dict:
    """A ``[fem]`` table: FEM everywhere along the column except the given particle slabs.

    Args:
        particle_slabs: ``[(y0, y1), ...]`` ranges (on the grid of ``hy``) kept as particles.
        h: in-plane element size (the column width must be a multiple); hy: along y (default h).
    """
    hy = h if hy is None else hy
    cuts = [0.0]
    for y0, y1 in sorted(particle_slabs):
        cuts += [y0, y1]
    cuts.append(length)
    regions = [{"box": [[0.0, a, 0.0], [width, b, width]]} for a, b in zip(cuts[::2], cuts[1::2]) if b > a + 1e-12]
    return {"h": [h, hy, h], "cell": cell, "degree": degree, "regions": regions}


def free_block(
    width: int = 8,
    length: int = 16,
    fem_y: int = 8,
    h: int = 1,
    cell: str = "hexahedron",
    degree: int = 1,
    d: float = 1e-3,
) -> dict:
    """A free block ``width x length x width`` d (no source) as a scene dict: FEM (h = ``h`` d)
    below y = ``fem_y`` d, particles above."""
    s = column(length * d, d, width * d, 1.0, 1.0, {})
    s["boundaries"] = {}
    del s["source"]
    s["fem"] = {
        "h": h * d,
        "cell": cell,
        "degree": degree,
        "regions": [{"box": [[0, 0, 0], [width * d, fem_y * d, width * d]]}],
    }
    return s


def energy_history(model, centre, radius: float, n_steps: int = 10_000) -> np.ndarray:
    """The discrete energy H[n] (:func:`dlsm_plugin.solver.integrator.shadow_energy`) of a closed coupled
    model over ``n_steps`` steps of 0.8 dt_crit, from rest at a smooth displacement: a Gaussian
    bump (1 um peak, width ``radius`` m, along (1, 0.5, -0.3)) at ``centre``.
    """
    from dlsm_plugin.solver.integrator import CentralDifference, shadow_energy
    from dlsm_plugin.solver.simulation import StepLoop

    R = model.region
    c = np.asarray(centre)

    def bump(X):
        return (1e-6 * np.exp(-np.sum((X - c) ** 2, axis=1) / radius**2)[:, None] * np.array([1.0, 0.5, -0.3])).ravel()

    integ = CentralDifference(R, 0.8 * R.stable_dt())
    integ.u[:] = np.concatenate([bump(model.particles.X), bump(model.fem.node_coordinates)])
    integ.u[R.fixed] = 0.0
    H = np.zeros(n_steps)
    u_prev = integ.u
    with StepLoop(integ, n_steps + 1, progress=False) as loop:
        for n in loop:  # the force at u[n] is in integ.f (closed: f_int only)
            if n:
                H[n - 1] = shadow_energy(R.mass, integ.v, u_prev, integ.f)
            if n == n_steps:
                break
            u_prev = integ.u.copy()
            integ.advance()
    return H


def _run(scene: dict):
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver.simulation import Simulation

    t0, c0 = time.perf_counter(), time.process_time()
    sim = Simulation(parse_scene(scene))
    t1, c1 = time.perf_counter(), time.process_time()
    r = sim.run(progress=False)
    if r.failure is not None:
        from dlsm_plugin.errors import RunFailed

        raise RunFailed(r.failure)
    r.summary["setup_s"] = t1 - t0
    r.summary["total_wall_s"] = time.perf_counter() - t0
    # CPU time of this process: on a shared machine it moves much less with the others' load
    r.summary["loop_cpu_s"] = time.process_time() - c1
    r.summary["total_cpu_s"] = time.process_time() - c0
    return sim, r


# --------------------------------------------------------------------------------------------
# Spurious reflection of an intact FEM | DLSM | FEM column
# --------------------------------------------------------------------------------------------
def sandwich_column(
    h_over_d: int,
    pulse_d: float = 20.0,
    d: float = 1e-3,
    cell: str = "hexahedron",
    degree: int = 1,
    pulse: str = "half-sine",
    core_d: int = 40,
    all_fem: bool = False,
) -> tuple[dict, dict]:
    """FEM | DLSM | FEM intact plane-wave column (roller sides, one element of h = ``h_over_d`` d wide).

    FEM 40 d above and below a DLSM core ``core_d`` d long; a half-sine ``pulse_d`` lattice
    spacings long enters through ymax (viscous ymin); a plane probe "top" 20 d above the upper
    interface. ``all_fem``: the same column with FEM everywhere (the reference).

    Returns:
        The scene and ``{"t_first", "t_second", "t_end", "frequency", "length"}``: the times (s)
        the probe sees the reflection from the first interface (FEM -> DLSM) and from the second
        (DLSM -> FEM, 2 core / Cp later), and the end of that window (the scene's duration).
    """
    h = h_over_d * d
    top = bottom = 40 * d
    core = core_d * d
    L = top + core + bottom
    a = 20 * d
    f = CP / (2 * pulse_d * d)
    y_probe = bottom + core + a
    t_first = (L - y_probe + 2 * a) / CP
    t_second = t_first + 2 * core / CP
    duration = t_second + (pulse_d + 10) * d / CP
    scene = column(L, d, h, f, duration, {"top": y_probe}, pulse=pulse)
    scene["fem"] = fem_layers(h, L, h, [] if all_fem else [(bottom, bottom + core)], cell, degree)
    return scene, {"t_first": t_first, "t_second": t_second, "t_end": duration, "frequency": f, "length": L}


@dataclass
class Reflection:
    h_over_d: int
    pulse_d: float
    R_fem_to_dlsm: float  # max |reflected| / max |incident|, first interface (FEM above DLSM)
    R_dlsm_to_fem: float  # second interface (DLSM above FEM), seen after crossing the first
    dt: float
    wall_s: float


def reflection_ratios(
    t: np.ndarray, v: np.ndarray, v_ref: np.ndarray, times: dict, d: float = 1e-3
) -> tuple[float, float]:
    """(FEM -> DLSM, DLSM -> FEM) spurious reflection seen by the sandwich column's probe.

    Args:
        t, v: record times and the probe's velocity along y in the coupled column.
        v_ref: the same in the all-FEM reference run at the same step; compared over the
            reference's length (the coupled run may go on longer).
        times: the window times from :func:`sandwich_column`.

    Returns:
        max |v - v_ref| / max |v_ref| in the window of each interface's reflection.
    """
    n = min(v.size, v_ref.size)
    t = t[:n]
    diff = np.abs(v[:n] - v_ref[:n])
    inc = float(np.abs(v_ref[:n]).max())
    guard = 5 * d / CP
    w1 = (t >= times["t_first"] - guard) & (t < times["t_second"] - guard)
    w2 = t >= times["t_second"] - guard
    return float(diff[w1].max() / inc), float(diff[w2].max() / inc)


def interface_reflection(
    h_over_d: int,
    pulse_d: float = 20.0,
    d: float = 1e-3,
    cell: str = "hexahedron",
    degree: int = 1,
    pulse: str = "half-sine",
    core_d: int = 40,
) -> Reflection:
    """Spurious reflection at the two interfaces of an intact sandwich column (:func:`sandwich_column`).

    The pulse enters through ymax in the upper FEM layer; the probe sits 20 d above the first
    interface. The reference is an all-FEM column with the same mesh and step, so the difference
    at the probe is exactly what comes back from the interfaces: first from FEM -> DLSM, then,
    2 core / Cp later, from DLSM -> FEM (:func:`reflection_ratios`).
    """
    column = functools.partial(sandwich_column, d=d, cell=cell, degree=degree, pulse=pulse, core_d=core_d)
    scene, times = column(h_over_d, pulse_d)
    sim, r = _run(scene)
    ref, _ = column(h_over_d, pulse_d, all_fem=True)
    ref["time"]["dt"] = sim.dt
    _, r0 = _run(ref)
    R1, R2 = reflection_ratios(r.time, r.probes["top"]["velocity"][:, 1], r0.probes["top"]["velocity"][:, 1], times, d)
    return Reflection(h_over_d, pulse_d, R1, R2, sim.dt, r.summary["wall_time_s"])


# --------------------------------------------------------------------------------------------
# Jointed columns against VWS
# --------------------------------------------------------------------------------------------
@dataclass
class JointedResult:
    T: float
    T_vws: float
    T_error: float
    time: np.ndarray
    v_transmitted: np.ndarray
    v_vws: np.ndarray
    summary: dict
    layout: object
    d: float

    @property
    def waveform_l2(self) -> float:
        return float(np.linalg.norm(self.v_transmitted - self.v_vws) / np.linalg.norm(self.v_vws))

    def l2_against(self, other: "JointedResult") -> float:
        """Relative L2 difference of the transmitted waveform against ``other``'s (on its times)."""
        v = np.interp(other.time, self.time, self.v_transmitted)
        return float(np.linalg.norm(v - other.v_transmitted) / np.linalg.norm(other.v_transmitted))


def jointed_scene(
    kn: float,
    n_joints: int = 1,
    spacing: float = 0.0,
    lr: float = cases.LR_PAPER,
    coupling: str | None = "core",
    h_over_d: int = 1,
    hy_over_d: int | None = None,
    margin_d: int = 10,
    cell: str = "hexahedron",
    tail_pulses: float = 1.5,
) -> tuple[dict, dict]:
    """The paper's jointed column (layout of ``dlsm_plugin.validation.cases.jointed_layout``) with
    roller sides, one element wide, and FEM outside the particles.

    Args:
        coupling: ``None`` (all DLSM, same column as the coupled one), ``"core"`` (DLSM from ``margin_d`` below the lowest to
            ``margin_d`` above the highest joint) or ``"joints"`` (a DLSM slab of +-``margin_d``
            around each joint, FEM between them too).
        h_over_d: element size in the cross-section (= column width) / d.
        hy_over_d: element size along the column / d (default h_over_d).
    """
    wavelength = CP / cases.F_PAPER
    d = lr * wavelength
    lay = cases.jointed_layout(n_joints, spacing if n_joints > 1 else 0.0, d)
    w = h_over_d * d
    hy = (hy_over_d or h_over_d) * d
    L = math.ceil(lay.length / hy - 1e-9) * hy  # the same column for every coupling choice
    dur = (L - lay.transmitted_probe) / CP + (1.0 + tail_pulses) * 0.5 / cases.F_PAPER
    probes = {"incident": lay.incident_probe, "transmitted": lay.transmitted_probe}
    scene = column(L, d, w, cases.F_PAPER, dur, probes, joints=lay.joints[::-1], kn=kn)
    if coupling is not None:
        js = sorted(lay.joints)
        groups = [(js[0], js[-1])] if coupling == "core" else [(y, y) for y in js]
        slabs = [
            (math.floor((a - margin_d * d) / hy + 1e-9) * hy, math.ceil((b + margin_d * d) / hy - 1e-9) * hy)
            for a, b in groups
        ]
        scene["fem"] = fem_layers(w, L, w, slabs, cell, hy=hy)
    return scene, {"layout": lay, "d": d, "length": L}


def jointed_run(kn: float, n_joints: int = 1, spacing: float = 0.0, lr: float = cases.LR_PAPER, **kw) -> JointedResult:
    """Run :func:`jointed_scene`; |T| = peak transmitted / peak incident, against VWS."""
    scene, info = jointed_scene(kn, n_joints, spacing, lr, **kw)
    lay, L = info["layout"], info["length"]
    _, r = _run(scene)
    T, _, ref, v_tr, v_ref = cases.jointed_transmission(r.time, r.probes, lay, kn, L)
    return JointedResult(T, ref.T, T / ref.T - 1.0, r.time, v_tr, v_ref, r.summary, lay, info["d"])


def patch_test_residual(model, lo: float, hi: float) -> tuple[float, int]:
    """(max |f| on interface dofs / max one-sided FE force, nodes checked) under a uniform strain.

    The interface nodes checked are those with lo < x, z < hi in the lattice's axes (away from the
    free edges, where the lattice itself leaves a residual); ``model``: a
    :class:`coupling.model.CoupledModel`.
    """
    R = model.region
    E = np.array([[1.0, 0.3, -0.2], [0.1, -0.5, 0.4], [0.2, 0.0, 0.7]]) * 1e-4
    u = np.concatenate([(model.particles.X @ E.T).ravel(), (model.fem.node_coordinates @ E.T).ravel()])
    f = np.zeros(R.n_dof)
    R.internal_force(u, f)
    Xn = model.fem.node_coordinates[R.interface.nodes] @ model.particles.lattice.rotation  # lattice axes
    away = np.all((Xn[:, [0, 2]] > lo) & (Xn[:, [0, 2]] < hi), axis=1)
    dofs = (R.n_p3 + 3 * R.interface.nodes[away][:, None] + np.arange(3)).ravel()
    one_side = np.abs(model.fem.K @ u[R.n_p3 :]).max()
    return float(np.abs(f[dofs]).max(initial=0.0) / one_side), int(away.sum())


# --------------------------------------------------------------------------------------------
# The same columns drawn in gmsh: graded tetrahedra from gmsh, particles in named volumes
# --------------------------------------------------------------------------------------------
GMSH_COLUMN_BUILDER = f"{Path(__file__).with_name('gmsh_columns.py')}:column"


def gmsh_column(scene: dict, layers, fem_volumes, mesh_size: float, interface_h: float | None = None):
    """``scene`` (a :func:`column` dict) drawn in gmsh: the column cut into the named ``layers``
    ``[(name, y0, y1), ...]`` (:func:`coupling.gmsh_columns.column`), the ``fem_volumes`` meshed
    by gmsh (tetrahedra of at most ``mesh_size``, the interface a grid of ``interface_h``), joint
    planes as gmsh surfaces at the scene's joint y."""
    (x0, y0, z0), (w, length, _) = scene.pop("domain")["box"]
    joints = scene.pop("joints", [])
    scene["geometry"] = {
        "builder": GMSH_COLUMN_BUILDER,
        "parameters": {
            "length": length,
            "width": w,
            "layers": [list(x) for x in layers],
            "joints": [j["point"][1] for j in joints],
            "mesh_size": mesh_size,
            "grid": interface_h if interface_h is not None else scene["lattice"]["diameter"],
        },
    }
    scene["lattice"]["origin"] = [0.0, 0.0, 0.0]
    scene["source"] = {k: v for k, v in scene["source"].items() if k != "face"} | {"surface": "ymax"}
    scene["fem"] = {"volumes": list(fem_volumes)}
    if interface_h is not None:
        scene["fem"]["interface_h"] = interface_h
    if joints:
        scene["joints"] = [{"surface": f"joint{k}", "kn": j["kn"], "ks": j["ks"]} for k, j in enumerate(joints)]
    return scene


def gmsh_sandwich_column(
    pulse_d: float = 20.0, mesh_over_d: float = 1.0, interface_h_over_d: int = 1, d: float = 1e-3, all_fem: bool = False
) -> tuple[dict, dict]:
    """:func:`sandwich_column` (h = d) drawn in gmsh: FEM volumes ``fem_low``, ``fem_high`` of gmsh
    tetrahedra (at most ``mesh_over_d`` d) around the particle volume ``rock``, the interfaces grids
    of ``interface_h_over_d`` d; ``all_fem``: the reference, all three volumes the same gmsh mesh."""
    scene, times = sandwich_column(1, pulse_d, d=d, cell="tetrahedron")
    del scene["fem"]
    L = times["length"]
    layers = [("fem_low", 0.0, 40 * d), ("rock", 40 * d, L - 40 * d), ("fem_high", L - 40 * d, L)]
    scene["domain"]["box"][1][0] = scene["domain"]["box"][1][2] = 4 * d  # 4 d wide: a 4 x 4 interface grid
    for p in scene["probes"]:
        p["point"][0] = p["point"][2] = 2 * d
    vols = [n for n, _, _ in layers] if all_fem else ["fem_low", "fem_high"]
    return gmsh_column(scene, layers, vols, mesh_over_d * d, interface_h_over_d * d), times


def gmsh_interface_reflection(
    pulse_d: float = 20.0, mesh_over_d: float = 1.0, interface_h_over_d: int = 1
) -> Reflection:
    """Spurious reflection of the gmsh sandwich column (:func:`gmsh_sandwich_column`): the same
    measure as :func:`interface_reflection`, against the all-FEM gmsh column at one step (the
    smaller of the two critical steps)."""
    column = functools.partial(
        gmsh_sandwich_column, pulse_d, mesh_over_d=mesh_over_d, interface_h_over_d=interface_h_over_d
    )
    ref, times = column(all_fem=True)
    sim0, r0 = _run(ref)
    scene, _ = column()
    scene["time"]["dt"] = sim0.dt  # the all-FEM gmsh mesh of "rock" may need the smaller step
    sim, r = _run(scene)
    d = scene["lattice"]["diameter"]
    R1, R2 = reflection_ratios(r.time, r.probes["top"]["velocity"][:, 1], r0.probes["top"]["velocity"][:, 1], times, d)
    return Reflection(interface_h_over_d, pulse_d, R1, R2, sim.dt, r.summary["wall_time_s"])


def gmsh_jointed_run(
    kn: float,
    n_joints: int = 1,
    spacing: float = 0.0,
    lr: float = cases.LR_PAPER,
    margin_d: int = 10,
    mesh_over_d: float = 1.0,
) -> JointedResult:
    """The paper's jointed column (:func:`jointed_scene`, all particles) drawn in gmsh with FEM
    volumes of gmsh tetrahedra (at most ``mesh_over_d`` d) outside a particle core from
    ``margin_d`` below the lowest to ``margin_d`` above the highest joint; |T| against VWS."""
    scene, info = jointed_scene(kn, n_joints, spacing, lr, coupling=None)
    lay, L, d = info["layout"], info["length"], info["d"]
    js = sorted(lay.joints)
    a = math.floor((js[0] - margin_d * d) / d + 1e-9) * d
    b = math.ceil((js[-1] + margin_d * d) / d - 1e-9) * d
    w = 2 * d
    scene["domain"]["box"][1][0] = scene["domain"]["box"][1][2] = w
    for p in scene["probes"]:
        p["point"][0] = p["point"][2] = w / 2
    layers = [("fem_low", 0.0, a), ("rock", a, b), ("fem_high", b, L)]
    scene = gmsh_column(scene, layers, ["fem_low", "fem_high"], mesh_over_d * d, d)
    _, r = _run(scene)
    T, _, ref, v_tr, v_ref = cases.jointed_transmission(r.time, r.probes, lay, kn, L)
    return JointedResult(T, ref.T, T / ref.T - 1.0, r.time, v_tr, v_ref, r.summary, lay, d)


# --------------------------------------------------------------------------------------------
# 3D patch source: DLSM against FEM
# --------------------------------------------------------------------------------------------
def patch_scene(
    d: float,
    n: int = 36,
    depth: int = 36,
    patch: int = 16,
    pulse_d: float = 40.0,
    probes=None,
    pulse: str = "half-sine",
    radii=(10, 20),
    angles=(0, 30, 45),
) -> tuple[dict, dict]:
    """A quarter of a block with a square velocity source centred on its ymax face.

    The block is ``n d x depth d x n d``; xmin and zmin are the symmetry planes (rollers) through
    the centre of the source patch (``patch d`` square in the full model, so ``patch/2`` here);
    the other faces and the rest of ymax are viscous (Lysmer). The source is the plane-wave
    traction 2 Z v_in(t) on the patch only (:mod:`coupling.sources`), so it is not in the scene
    dict. Probes lie in the diagonal plane x = z at the given distances (in d) from the patch
    centre and angles from the -y axis, snapped to lattice nodes.

    Args:
        pulse_d: half-sine length (or Ricker peak wavelength) in d. The S waves the patch edges
            radiate are Cs/Cp = 0.53 times shorter, so keep pulse_d >= 40 for both models to agree.
    """
    W, H = n * d, depth * d
    # half-sine: pulse_d d long; Ricker: peak wavelength pulse_d d
    f = CP / (2 * pulse_d * d) if pulse == "half-sine" else CP / (pulse_d * d)
    src = HalfSine(f) if pulse == "half-sine" else Ricker(f)
    if probes is None:
        probes = {}
        for r_d in radii:
            for ang in angles:
                a = math.radians(ang)
                p = np.array([math.sin(a) / math.sqrt(2), 0.0, math.sin(a) / math.sqrt(2)]) * r_d * d
                p[1] = H - r_d * d * math.cos(a)
                probes[f"r{r_d}_a{ang}"] = [float(x) for x in (np.round(p / d) * d)]
    r_far = max(np.linalg.norm(np.asarray(p) - np.array([0.0, H, 0.0])) for p in probes.values())
    t_end = r_far / PAPER_ROCK.Cs + src.duration
    s = {
        "material": material_table(),
        "lattice": {"kind": "cubic", "diameter": d},
        "domain": {"box": [[0.0, 0.0, 0.0], [W, H, W]]},
        "boundaries": {
            "xmin": "roller",
            "zmin": "roller",
            "xmax": "viscous",
            "zmax": "viscous",
            "ymin": "viscous",
            "ymax": "viscous",
        },
        "probes": [{"name": k, "point": v} for k, v in probes.items()],
        "time": {"duration": t_end, "safety": 0.8},
    }
    half = 0.5 * patch * d
    return s, {"frequency": f, "pulse": src, "patch": ((0.0, 0.0), (half, half)), "probes": probes}


@dataclass
class PatchComparison:
    names: list
    points: dict
    time: np.ndarray
    v_dlsm: np.ndarray  # (n_t, k, 3)
    v_fem: np.ndarray
    l2: dict  # probe -> relative L2 of the velocity vector, DLSM vs FEM
    peak: dict  # probe -> max |v| (FEM)
    sizes: dict
    wall: dict


def _record(integ, n_steps, P):
    """The next ``n_steps`` steps of ``integ``; velocities P @ v at whole steps (mean of the half
    steps around t_n), (n_steps, k, 3)."""
    from dlsm_plugin.solver.simulation import StepLoop

    k = P.shape[0] // 3
    out = np.zeros((n_steps, k, 3))
    first = integ.step_index
    with StepLoop(integ, first + n_steps, progress=False) as loop:
        for n in loop:
            vb = P @ integ.v
            integ.advance()
            out[n - first] = (0.5 * (vb + P @ integ.v)).reshape(k, 3)
    return out


def patch_comparison(
    d: float = 1e-3,
    n: int = 36,
    depth: int = 36,
    patch: int = 16,
    pulse_d: float = 40.0,
    fem_h_over_d: float = 1.0,
    cell: str = "hexahedron",
    degree: int = 1,
    pulse: str = "half-sine",
    **scene_kw,
) -> PatchComparison:
    """DLSM and FEM on the same intact block with a square patch source (see :func:`patch_scene`).

    Both run at the same step (0.8 of the smaller critical step); probes are the nearest particle
    and the FE interpolant at the same points (lattice nodes).
    """
    import scipy.sparse as sp

    from dlsm_plugin.geometry.box import Box
    from dlsm_plugin.solver.integrator import CentralDifference
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver.build import build_region

    from . import fem as cf
    from .interface import CoupledRegion
    from .sources import add_particle_patch_source, fem_patch_force

    s, info = patch_scene(d, n, depth, patch, pulse_d, pulse=pulse, **scene_kw)
    scene = parse_scene(s)
    assert isinstance(scene.domain, Box)  # patch_scene is a box scene
    source_pulse = info["pulse"]  # the pulse object of the ``pulse`` name
    names = list(info["probes"])
    pts = np.array([info["probes"][k] for k in names])
    t0 = time.perf_counter()
    P = build_region(scene)
    add_particle_patch_source(P, scene.domain, "ymax", info["patch"], source_pulse)
    t1 = time.perf_counter()
    fmesh = cf.box_mesh((scene.domain.lo, scene.domain.hi), fem_h_over_d * d, cell=cell)
    F = cf.FEMRegion(fmesh, scene.material, degree=degree, boundaries={k: scene.boundaries[k] for k in cf.BOX_FACES})
    C = CoupledRegion(None, F)
    dofs, vals = fem_patch_force(F, scene.domain, "ymax", info["patch"], scene.material.Z)
    C.add_force(source_pulse, dofs, vals)
    t2 = time.perf_counter()
    dt = 0.8 * min(P.stable_dt(), C.stable_dt())
    n_steps = int(math.ceil(scene.time.duration / dt))
    near = [int(np.argmin(np.sum((P.X - p) ** 2, axis=1))) for p in pts]
    rows = np.arange(3 * len(near))
    cols = np.concatenate([[3 * i, 3 * i + 1, 3 * i + 2] for i in near])
    Pp = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(rows.size, P.n_dof))
    Pf = C.fem_rows(F.probe_operator(pts))
    t3 = time.perf_counter()
    vd = _record(CentralDifference(P, dt), n_steps, Pp)
    t4 = time.perf_counter()
    vf = _record(CentralDifference(C, dt), n_steps, Pf)
    t5 = time.perf_counter()
    l2 = {k: float(np.linalg.norm(vd[:, i] - vf[:, i]) / np.linalg.norm(vf[:, i])) for i, k in enumerate(names)}
    peak = {k: float(np.abs(vf[:, i]).max()) for i, k in enumerate(names)}
    return PatchComparison(
        names,
        info["probes"],
        dt * np.arange(n_steps),
        vd,
        vf,
        l2,
        peak,
        {"n_particles": P.n_particles, "n_fem_nodes": F.n_nodes, "n_steps": n_steps, "dt": dt},
        {"dlsm_build_s": t1 - t0, "fem_build_s": t2 - t1, "dlsm_run_s": t4 - t3, "fem_run_s": t5 - t4},
    )


__all__ = [
    "JointedResult",
    "PatchComparison",
    "Reflection",
    "column",
    "energy_history",
    "fem_layers",
    "free_block",
    "interface_reflection",
    "jointed_run",
    "jointed_scene",
    "material_table",
    "patch_comparison",
    "patch_scene",
    "reflection_ratios",
    "sandwich_column",
]
