"""Picture of examples/coupled_jointed_core.toml: the FE block and the particle core, cut open.

Runs the scene part way (the pulse inside the core), then renders off-screen with pyvista: the FE
mesh (a dolfinx.plot grid) and the particles, both coloured by the particle-velocity magnitude,
the half z > 24 mm removed, and the joints as grey surfaces.

    PYVISTA_OFF_SCREEN=true NUMBA_THREADING_LAYER=omp .venv/bin/python examples/coupled_jointed_core_render.py \\
        [--out docs/img/coupled_jointed_core.png] [--fraction 0.62]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")
os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")

import dolfinx_solver  # noqa: E402,F401

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent


def render(out: Path, fraction: float = 0.62) -> Path:
    import pyvista as pv
    from dolfinx import plot

    from dlsm_plugin.io.fields import joint_surfaces
    from dlsm_plugin.scene.parse import load_scene
    from dlsm_plugin.solver.simulation import Simulation

    scene = load_scene(HERE / "coupled_jointed_core.toml")
    sim = Simulation(scene)
    sim.run(progress=False, stop_after_steps=int(fraction * sim.n_steps))
    region, integ = sim.region, sim.integrator
    zcut = 0.5 * (scene.domain.lo[2] + scene.domain.hi[2])

    cells, types, x = plot.vtk_mesh(region.fem.V)
    grid = pv.UnstructuredGrid(cells, types, x)
    vf = region.fem_part(integ.v).reshape(-1, 3)
    grid.point_data["|v| (m/s)"] = np.linalg.norm(vf, axis=1)
    fe = grid.clip(normal=(0, 0, 1), origin=(0, 0, zcut), invert=True)

    vp = region.particle_displacement(integ.v).reshape(-1, 3)
    X = region.particles.X
    keep = X[:, 2] <= zcut + 1e-9
    pts = pv.PolyData(X[keep])
    pts.point_data["|v| (m/s)"] = np.linalg.norm(vp[keep], axis=1)

    pl = pv.Plotter(off_screen=True, window_size=(1100, 1300))
    clim = (0.0, 1.0)
    pl.add_mesh(
        fe,
        scalars="|v| (m/s)",
        cmap="viridis",
        clim=clim,
        show_edges=True,
        edge_color="#444444",
        line_width=0.3,
        scalar_bar_args={"title": "|v| (m/s)", "vertical": True, "position_x": 0.86, "position_y": 0.25},
    )
    pl.add_mesh(
        pts,
        scalars="|v| (m/s)",
        cmap="viridis",
        clim=clim,
        point_size=7,
        render_points_as_spheres=True,
        show_scalar_bar=False,
    )
    for _name, tri, _, _ in joint_surfaces(scene):
        surf = pv.PolyData(
            tri.reshape(-1, 3), np.hstack([np.full((len(tri), 1), 3), np.arange(3 * len(tri)).reshape(-1, 3)])
        )
        pl.add_mesh(surf.clip(normal=(0, 0, 1), origin=(0, 0, zcut), invert=True), color="#dddddd", opacity=0.6)
    pl.add_text(
        f"FEM block (Q1, h = 2 d) around a DLSM core with 3 joints\n"
        f"half-sine P wave from the top, t = {integ.t * 1e6:.1f} us; cut at z = {zcut * 1e3:.0f} mm",
        font_size=10,
    )
    pl.camera_position = [(0.13, 0.14, 0.16), (0.024, 0.048, 0.018), (0.0, 1.0, 0.0)]
    out.parent.mkdir(parents=True, exist_ok=True)
    pl.screenshot(str(out))
    pl.close()
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(HERE.parent / "docs" / "img" / "coupled_jointed_core.png"))
    ap.add_argument("--fraction", type=float, default=0.62, help="fraction of the run to advance")
    args = ap.parse_args()
    print(render(Path(args.out), args.fraction))
