"""The stability matrix: hard small models, their smallest eigenvalues and 1e4-step energy.

Each *case* is a small scene (a 6 d cube unless stated) built for a Poisson's ratio; :func:`cell`
builds its model, finds the smallest eigenvalues of B = M^-1/2 K M^-1/2 (dense: the models have
<= 3000 free dofs) and runs 1e4 undamped central-difference steps from a random displacement
(every mode excited) at 0.8 dt_crit. Bounded means: the kinetic energy never exceeds the
discrete energy H[1/2] by more than 1 / (1 - 0.8^2) = 2.78 (the largest KE/H of a stable mode at
0.8 dt_crit), and H is conserved. An indefinite K makes KE grow without bound.

Joints with state (Barton-Bandis, Coulomb) are on the matrix too. Their bonds are nonlinear, so
the energy is followed through the scheme's exact identity KE[n+1/2] - KE[n-1/2] =
f[n].(u[n+1] - u[n-1]) / 2: the joints' share of it is the work A[n] the motion has done on them,
and H[n+1/2] + A[n] (H the shadow energy of the rock) is conserved to round-off. Bounded means
as above (KE / E0 <= 2.78, E0 the start's energy, the joints' share included); the mechanical
energy left at the end (H + what the joints store) is at most E0 up to the scheme's error on the
nonlinear bonds (a few per cent from a random start, whose top modes the scheme integrates at
omega dt ~ 1.6), the rest being what slip and breaks dissipated; the work A agrees with what the
joints store and count as dissipated to the same error; no Barton-Bandis joint reaches its
max_closure. (That slip creates no energy is shown exactly, quasi-statically, in
tests/joints/test_stateful.py.)

Used by tests/validation/test_stability_matrix.py (a subset) and ``benchmarks/stability_matrix.py`` (the table of
docs/validation.md).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

D = 1e-3
N = 6  # cells per side of the cube cases


def _material(nu: float) -> dict:
    return {"density": 2500.0, "youngs_modulus": 30e9, "poisson_ratio": nu}


def _cube(nu: float, rot: float = 0.0, faces: dict | None = None, joints=(), lattice=None) -> dict:
    s: dict[str, Any] = {
        "material": _material(nu),
        "lattice": {"kind": "cubic", "diameter": D, "rotation_deg": rot},
        "domain": {"box": [[0.0, 0.0, 0.0], [N * D, N * D, N * D]], "reduce": False},
        "boundaries": {f: "free" for f in ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")},
        "time": {"duration": 1e-5},
    }
    s["boundaries"].update(faces or {})
    s["lattice"].update(lattice or {})
    if joints:
        s["joints"] = [dict(j) for j in joints]
    return s


def _M_over_d(nu: float) -> float:
    E = 30e9
    return E * (1 - nu) / ((1 + nu) * (1 - 2 * nu)) / D


def _joint(nu, factor, normal=(0.0, 1.0, 0.0), point=(0.0, 3.5 * D, 0.0), polygon=None, **law):
    k = factor * _M_over_d(nu)
    j = {"point": list(point), "normal": list(normal), "kn": k, "ks": k, **law}
    if polygon is not None:
        j["polygon"] = polygon
    return j


#: the random start's displacement scale [m] (energy_run): the joint laws' limits are set against it
U0 = 1e-9


#: name -> scene builder (nu -> scene dict)
CASES = {
    "free faces": lambda nu: _cube(nu),
    "free faces, 30 deg lattice": lambda nu: _cube(nu, rot=30.0),
    "fixed / roller / viscous / periodic faces": lambda nu: _cube(
        nu, faces={"xmin": "fixed", "xmax": "roller", "ymin": "viscous", "zmin": "periodic", "zmax": "periodic"}
    ),
    "soft joint 1e-3 M/d, free faces": lambda nu: _cube(nu, joints=[_joint(nu, 1e-3)]),
    "stiff joint 1e3 M/d, 45 deg lattice": lambda nu: _cube(
        nu, rot=45.0, joints=[_joint(nu, 1e3, point=(0, 3.3 * D, 0))]
    ),
    "oblique joint (normal 1,1,0), M/d": lambda nu: _cube(
        nu, joints=[_joint(nu, 1.0, normal=(1.0, 1.0, 0.0), point=(3.3 * D, 3.0 * D, 0.0))]
    ),
    "finite joint, 15 deg lattice": lambda nu: _cube(
        nu,
        rot=15.0,
        joints=[
            _joint(
                nu,
                1e-2,
                point=(0, 3.4 * D, 0),
                polygon=[
                    [1.2 * D, 3.4 * D, 1.2 * D],
                    [4.8 * D, 3.4 * D, 1.2 * D],
                    [4.8 * D, 3.4 * D, 4.8 * D],
                    [1.2 * D, 3.4 * D, 4.8 * D],
                ],
            )
        ],
    ),
    "irregular packing (jitter 0.15 d)": lambda nu: _cube(nu, lattice={"jitter": 0.15, "seed": 1}),
    # joint laws with state: strongly nonlinear at the start's 1e-9 m (closures of a few U0)
    "Barton-Bandis joint (max closure 2 U0), 30 deg lattice": lambda nu: _cube(
        nu, rot=30.0, joints=[_joint(nu, 1e-2, law="barton-bandis", max_closure=2 * U0)]
    ),
    "Coulomb joint, slipping and dilating (oblique)": lambda nu: _cube(
        nu,
        joints=[
            _joint(
                nu,
                1.0,
                normal=(1.0, 1.0, 0.0),
                point=(3.3 * D, 3.0 * D, 0.0),
                law="coulomb",
                friction_angle_deg=30.0,
                dilation_angle_deg=10.0,
                cohesion=1e-3 * _M_over_d(nu) * U0,
            )
        ],
    ),
    "Coulomb on Barton-Bandis, tensile break": lambda nu: _cube(
        nu,
        joints=[
            _joint(
                nu,
                1e-1,
                law="coulomb",
                friction_angle_deg=20.0,
                normal_law="barton-bandis",
                max_closure=3 * U0,
                tensile_strength=1e-2 * _M_over_d(nu) * U0,
            )
        ],
    ),
}


def gmsh_case(nu: float) -> dict:
    """A gmsh cylinder (radius 3.5 d, length 7 d, curved free mantle, a 20 deg lattice), the
    curved-surface case."""
    from pathlib import Path

    return {
        "geometry": {
            "builder": f"{Path(__file__).with_name('gmsh_cases.py')}:cylinder",
            "parameters": {"radius": 3.5 * D, "length": 7 * D},
        },
        "material": _material(nu),
        "lattice": {"kind": "cubic", "diameter": D, "rotation_deg": 20.0},
        "time": {"duration": 1e-5},
    }


def coupled_case(nu: float) -> dict:
    """FEM | particles | FEM roller column (Q1 at h = 2 d), the coupled interface case."""
    from coupling.studies import sandwich_column

    s, _ = sandwich_column(2, pulse_d=20.0, d=D, core_d=8)
    s["material"] = _material(nu)
    s.pop("source", None)
    s["boundaries"]["ymin"] = "free"
    s["probes"] = []
    return s


def build(scene_dict: dict, shear: str = "hybrid"):
    """The region of a case (the paper's formulation is built without its refusal, to be measured)."""
    from dlsm_plugin.scene.parse import parse_scene
    from dlsm_plugin.solver.build import build_particles, scene_geometry
    from dlsm_plugin.solver.simulation import Simulation

    s = {**scene_dict, "lattice": {**scene_dict["lattice"], "shear": shear}}
    scene = parse_scene(s)
    if scene.fem is not None:  # coupled: built as a run builds it (the paper's form is checked there)
        return Simulation(scene).region
    return build_particles(scene, scene_geometry(scene))


def energy_run(region, steps: int = 10_000, safety: float = 0.8, seed: int = 0) -> dict:
    """Undamped central differences from a random displacement: max KE / H[1/2] and the drift of H."""
    if steps < 2:
        raise ValueError(f"energy_run: steps = {steps}; the energy drift needs steps >= 2")
    from dlsm_plugin.solver.integrator import CentralDifference, shadow_energy

    region.damping[:] = 0.0  # undamped: H must be conserved exactly
    dt = safety * region.stable_dt()
    integ = CentralDifference(region, dt)
    rng = np.random.default_rng(seed)
    free = ~region.fixed & (region.mass > 0)
    integ.u[free] = U0 * rng.standard_normal(int(free.sum()))
    if getattr(getattr(region, "pairs", None), "groups", ()):
        return _joint_energy_run(region, integ, steps)
    f_next = np.zeros(region.n_dof)
    integ.compute_force()
    u0 = integ.u.copy()
    integ.advance()
    region.internal_force(integ.u, f_next)
    H0 = shadow_energy(region.mass, integ.v, u0, f_next)
    integ.f[:] = f_next
    ke_max = 0.0
    for n in range(1, steps):
        if n % 50 == 0:
            ke = 0.5 * float(np.dot(region.mass * integ.v, integ.v))
            if not np.isfinite(ke) or ke > 1e6 * H0:
                return {"ke_over_H": float("inf"), "H_drift": float("inf"), "steps": n, "dt": dt}
            ke_max = max(ke_max, ke)
        un = integ.u.copy() if n == steps - 1 else None
        integ.advance()
        region.internal_force(integ.u, integ.f)
    assert un is not None  # copied at the last step, n = steps - 1
    H = shadow_energy(region.mass, integ.v, un, integ.f)
    return {"ke_over_H": ke_max / H0, "H_drift": abs(H / H0 - 1.0), "steps": steps, "dt": dt}


def _joint_energy_run(region, integ, steps: int) -> dict:
    """:func:`energy_run` of a region with joints of state (module docstring).

    With fj[n] the joints' forces at u[n] and u[-1] = u[0] (the start from rest), the work done on
    the joints is A[n] = -sum_{m<=n} fj[m].(u[m+1] - u[m-1]) / 2, and H_R[n+1/2] + A[n] = u[0].K u[0] / 2
    exactly (H_R: the rock's shadow energy, K its stiffness). At the end A + W[0] - W (W: their
    stored energy) is what they dissipated: the kernel's own count, to the scheme's error."""
    from dlsm_plugin.solver.integrator import shadow_energy

    pairs, own, n = region.pairs, region.n_owned, region.n_particles

    def joint_force(u):  # at the u the run has just evaluated: its state changes nothing
        fj = np.zeros((n, 3))
        pairs.add_forces(u.reshape(-1, 3), fj)
        return fj.reshape(-1)

    def closure_ratio() -> float:
        out = 0.0
        for g in pairs.groups:
            dm = g.params[:, 1]
            bb = np.isfinite(dm)
            out = max(out, float(np.max(g.state[bb, 0] / dm[bb]))) if bb.any() else out
        return out

    u_prev = integ.u.copy()
    integ.compute_force()
    fj = joint_force(integ.u)
    w0 = pairs.energy(own)[0]
    rock0 = -0.5 * float(np.dot(integ.u, integ.f - fj))  # u[0].K u[0] / 2
    E0 = rock0 + w0
    work, ke_max, ratio = 0.0, 0.0, closure_ratio()
    for k in range(steps):
        un = integ.u.copy()
        integ.advance()
        work -= 0.5 * float(np.dot(fj, integ.u - u_prev))
        u_prev = un
        region.internal_force(integ.u, integ.f)
        fj = joint_force(integ.u)
        ratio = max(ratio, closure_ratio())
        if k % 50 == 0:
            ke = 0.5 * float(np.dot(region.mass * integ.v, integ.v))
            if not np.isfinite(ke) or ke > 1e6 * E0:
                return {"ke_over_H": float("inf"), "H_drift": float("inf"), "steps": k, "dt": integ.dt}
            ke_max = max(ke_max, ke)
    H_R = shadow_energy(region.mass, integ.v, un, integ.f - fj)
    stored, dissipated = pairs.energy(own)
    return {
        "ke_over_H": ke_max / E0,
        "H_drift": abs(H_R + work - rock0) / E0,  # the identity: round-off
        "steps": steps,
        "dt": integ.dt,
        "joint_balance": abs(work + w0 - stored - dissipated) / E0,  # the kernel's dissipation, from the work
        "dissipated": dissipated / E0,
        "energy_end": (H_R + stored) / E0,  # the mechanical energy left: at most 1
        "closure_ratio": ratio,  # max closure / max_closure over the run (< 1)
    }


def cell(scene_dict: dict, shear: str = "hybrid", steps: int = 10_000) -> dict:
    """Smallest eigenvalue ratio, and (if not indefinite) the energy run, of one case."""
    from dlsm_plugin.regions.stability import extreme_eigenvalues

    t0 = time.perf_counter()
    region = build(scene_dict, shear)
    w, lmax = extreme_eigenvalues(region, k=1, dense_below=3500)
    part = getattr(region, "particles", region)  # a coupled region's particle part
    out = {
        "shear": shear,
        "n_particles": int(part.n_owned),
        "min_ratio": float(w[0] / lmax),
        "paper_particles": int(part.paper_particle[: part.n_owned].sum()),
    }
    out.update(energy_run(region, steps) if steps else {})
    out["wall_s"] = time.perf_counter() - t0
    return out


#: the largest KE / H[1/2] of a stable mode at 0.8 dt_crit: 1 / (1 - (omega dt / 2)^2) with
#: omega dt / 2 <= 0.8 (dt_crit is at most 2 / omega_max: the bound's, or Lanczos' lowered by its 1 % margin)
KE_BOUND = 1.0 / (1.0 - 0.8**2)


__all__ = ["CASES", "KE_BOUND", "build", "cell", "coupled_case", "energy_run", "gmsh_case"]
