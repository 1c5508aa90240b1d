"""Couple your own dolfinx model to a DLSM particle region from Python (no scene file).

A plane P wave (20 kHz half-sine) enters the top of a roller column. The upper half is the
user's dolfinx mesh (their own mesh, facet tags, function space and material); the lower half is
a DLSM particle block with one joint (kn = 2000 GPa/m, the paper's Fig 8 case). The FE mesh is
twice as coarse as the lattice (h = 2 d), so every other interface particle is tied to the FE face
by the shape functions. The transmitted peak below the joint is checked against VWS (|T1|).

    NUMBA_THREADING_LAYER=omp .venv/bin/python examples/coupled_from_python.py [--out DIR]

With --out, the fields of both regions are written every 50 steps (u[n] and the whole-step v[n]):
open DIR/fields.xdmf (particles) and DIR/fem_fields.xdmf (FE mesh) together in ParaView.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

import dolfinx_solver  # noqa: E402,F401  (before dolfinx / petsc4py)

import numpy as np  # noqa: E402
from dolfinx import fem, mesh  # noqa: E402
from mpi4py import MPI  # noqa: E402

from coupling import FEMMesh, FEMRegion, PlaneWaveSource, couple  # noqa: E402
from dlsm_plugin.analytic import vws  # noqa: E402
from dlsm_plugin.boundaries.apply import apply_boundary  # noqa: E402
from dlsm_plugin.boundaries.faces import face_layer  # noqa: E402
from dlsm_plugin.geometry.box import Box  # noqa: E402
from dlsm_plugin.solver.integrator import CentralDifference  # noqa: E402
from dlsm_plugin.solver.simulation import StepLoop  # noqa: E402
from dlsm_plugin.joints.cut import cut_bonds  # noqa: E402
from dlsm_plugin.lattice.cubic import cubic_lattice  # noqa: E402
from dlsm_plugin.material import Material  # noqa: E402
from dlsm_plugin.regions.particles import ParticleRegion  # noqa: E402
from dlsm_plugin.sources.pulses import HalfSine  # noqa: E402
from dlsm_plugin.scene.parse import Joint  # noqa: E402

F_HZ = 20e3
KN = 2000e9  # joint normal stiffness [Pa/m]


def main(out: str | None = None) -> float:
    rock = Material(density=2120.0, youngs_modulus=27.878e9, poisson_ratio=0.2987)  # the paper's rock
    wavelength = rock.Cp / F_HZ  # 0.21 m
    d = wavelength / 100  # lattice spacing
    h = 2 * d  # FE size: the FE face is coarser than the lattice
    w = h  # column width (one element)
    y_itf, L = 150 * d, 300 * d  # interface height, column top

    # 1. The user's dolfinx model: their mesh, facet tags, function space and material.
    msh = mesh.create_box(
        MPI.COMM_WORLD, [[0.0, y_itf, 0.0], [w, L, w]], [1, round((L - y_itf) / h), 1], mesh.CellType.hexahedron
    )
    fdim = msh.topology.dim - 1
    msh.topology.create_connectivity(fdim, msh.topology.dim)
    faces = {
        "top": (1, lambda x: np.isclose(x[1], L)),
        "sides": (
            2,
            lambda x: np.isclose(x[0], 0.0) | np.isclose(x[0], w) | np.isclose(x[2], 0.0) | np.isclose(x[2], w),
        ),
    }
    idx, val = [], []
    for tag, marker in faces.values():
        f = mesh.locate_entities_boundary(msh, fdim, marker)
        idx.append(f)
        val.append(np.full(f.size, tag, np.int32))
    idx, val = np.concatenate(idx), np.concatenate(val)
    idx, first = np.unique(idx, return_index=True)  # a facet belongs to one face
    tags = mesh.meshtags(msh, fdim, idx.astype(np.int32), val[first])
    V = fem.functionspace(msh, ("Lagrange", 1, (3,)))
    fem_region = FEMRegion(
        FEMMesh(msh, tags, face_ids={"top": 1, "sides": 2}),
        rock,
        space=V,
        boundaries={"top": "viscous"},
        sources=[PlaneWaveSource("top", HalfSine(F_HZ), "P")],
    )
    # rollers on the sides (normal dofs only; the face "sides" has four normals)
    X = fem_region.node_coordinates
    for axis in (0, 2):
        on = np.isclose(X[:, axis], 0.0) | np.isclose(X[:, axis], w)
        fem_region.fixed[3 * np.flatnonzero(on) + axis] = True

    # 2. The DLSM block below, with one joint halfway between two lattice planes.
    box = Box((0.0, 0.0, 0.0), (w, y_itf, w))
    lattice = cubic_lattice(box, d)
    y_joint = (75 + 0.5) * d
    joint = Joint(point=(0.0, y_joint, 0.0), normal=(0.0, 1.0, 0.0), kn=KN, ks=KN)
    rock_mask, pairs = cut_bonds(lattice, [joint], rock, box)
    particles = ParticleRegion(
        lattice, np.zeros(lattice.n_particles, np.int32), [rock], pairs=pairs, rock_mask=rock_mask
    )
    for face, kind in (
        ("xmin", "roller"),
        ("xmax", "roller"),
        ("zmin", "roller"),
        ("zmax", "roller"),
        ("ymin", "viscous"),
    ):
        apply_boundary(particles, face_layer(particles, box, face), kind, face)

    # 3. Couple: the interface (particles on the FE mesh's boundary) is found here.
    coupled = couple(particles, fem_region)
    dt = 0.8 * coupled.stable_dt()
    integ = CentralDifference(coupled, dt)

    # probes: the FE interpolant 50 d above the interface, the particle plane 50 d below the joint
    P_inc = coupled.fem_rows(fem_region.probe_operator([[w / 2, y_itf + 50 * d, w / 2]]))[1]
    plane = np.flatnonzero(np.isclose(particles.X[:, 1], y_joint - 50.5 * d))
    P_tr = coupled.particle_rows(plane, np.full(plane.size, 1.0 / plane.size))[1]
    duration = (L - (y_joint - 50.5 * d)) / rock.Cp + 2.5 / F_HZ
    n_steps = int(np.ceil(duration / dt))
    v_inc, v_tr = np.zeros(n_steps), np.zeros(n_steps)
    writer = None
    if out is not None:
        from coupling.output import CoupledFieldWriter

        writer = CoupledFieldWriter(coupled, out, every=50)
    with StepLoop(integ, n_steps, progress=False) as loop:  # forces at u[n] computed for each step n
        for n in loop:
            snap = writer is not None and writer.due(n)
            if snap:
                u_n, v_before = integ.u.copy(), integ.v.copy()
            integ.advance()
            if snap:  # u[n] and v[n] = (v[n-1/2] + v[n+1/2]) / 2
                writer.write(n, n * dt, u_n, 0.5 * (v_before + integ.v))
            v_inc[n] = -(P_inc @ integ.v)[0]  # the wave travels along -y
            v_tr[n] = -(P_tr @ integ.v)[0]
    if writer is not None:
        print("fields:", writer.close())
    # |T1| is the peak ratio to the incident pulse (unit amplitude); the FE probe shows the incident
    # pulse as the coarse mesh carries it (its peak is ~1 % high at h = 2 d = lambda / 50)
    t_split = (L - (y_itf + 50 * d)) / rock.Cp + 0.6 / F_HZ
    t = (np.arange(n_steps) + 0.5) * dt
    T = float(np.abs(v_tr).max() / 1.0)
    T_vws = vws.transmitted_transient(HalfSine(F_HZ), dt, KN, [0.0], rock).T
    print(
        f"particles {coupled.n_particles}, FE nodes {coupled.n_nodes}, interface particles "
        f"{coupled.interface.n_particles} ({coupled.interface.coincident} on FE nodes), {n_steps} steps"
    )
    print(f"incident peak at the FE probe {np.abs(v_inc[t < t_split]).max():.4f}")
    print(f"|T1| coupled {T:.4f}, VWS {T_vws:.4f}, error {100 * (T / T_vws - 1):+.2f} %")
    assert abs(T / T_vws - 1) < 0.01, (T, T_vws)
    return T


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="write the FEM and particle fields here")
    main(ap.parse_args().out)
