"""Pictures of a run: particle snapshots (pyvista, off-screen) and probe histories (matplotlib).

    from dlsm_plugin.io.plots import render_snapshot, plot_probes
    render_snapshot("out/fields.xdmf", "out/snap.png", field="velocity", index=-1)
    plot_probes("out/probes.h5", "out/probes.png", quantity="velocity")

Both return the PNG path. pyvista and matplotlib are imported inside the functions (optional
``viz`` extra); rendering is always off-screen, so it works without a display.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dlsm_plugin.errors import SceneError

COMPONENTS = {"magnitude": None, "x": 0, "y": 1, "z": 2}
# Tensor6 columns in the XDMF files (xx, xy, xz, yy, yz, zz); probes.h5 uses (xx, yy, zz, yz, xz, xy)
_T6_XDMF = {"xx": 0, "xy": 1, "xz": 2, "yy": 3, "yz": 4, "zz": 5}
_T6_PROBES = {"xx": 0, "yy": 1, "zz": 2, "yz": 3, "xz": 4, "xy": 5}


def _scalar(data: np.ndarray, component: str, t6: dict) -> np.ndarray:
    if data.ndim == 1:
        return data
    if data.shape[1] == 6:
        if component in ("magnitude", "mises", "von_mises"):
            xx, xy, xz, yy, yz, zz = (data[:, t6[k]] for k in ("xx", "xy", "xz", "yy", "yz", "zz"))
            return np.sqrt(0.5 * ((xx - yy) ** 2 + (yy - zz) ** 2 + (zz - xx) ** 2) + 3 * (xy**2 + yz**2 + xz**2))
        if component not in t6:
            raise SceneError("--component", component, f"for a tensor field allowed: mises, {', '.join(t6)}")
        return data[:, t6[component]]
    if component not in COMPONENTS:
        raise SceneError("--component", component, f"allowed: {', '.join(COMPONENTS)}")
    c = COMPONENTS[component]
    return np.linalg.norm(data, axis=1) if c is None else data[:, c]


def render_snapshot(
    xdmf: str | Path,
    png: str | Path,
    field: str = "velocity",
    index: int = -1,
    time: float | None = None,
    component: str = "magnitude",
    joints: str | Path | None = "auto",
    window_size=(1200, 800),
    point_size: float | None = None,
    clim=None,
    camera: str = "iso",
    clip: str | None = "octant",
) -> Path:
    """Render one snapshot of a field series to PNG (off-screen).

    Args:
        xdmf: the ``fields.xdmf`` of a run.
        png: output image.
        field: a point field of the series (displacement, velocity, strain, stress, material).
        index: snapshot number (negative from the end); ``time`` picks the nearest snapshot instead.
        component: magnitude, x, y, z (vectors); mises, xx, yy, zz, xy, xz, yz (tensors).
        joints: a joint surface mesh to overlay; "auto" takes ``joints.vtu`` beside the XDMF.
        camera: "iso", or "x" / "y" / "z" to look down that axis (onto the cut of ``clip``).
        clip: "octant" cuts away the octant facing an iso camera; "x", "y" or "z" keeps the half
            below the middle along that axis (a section through the specimen); None keeps all.
    """
    import pyvista as pv

    from dlsm_plugin.io.fields import read_fields

    xdmf = Path(xdmf)
    if not xdmf.is_file():
        raise SceneError("fields", str(xdmf), "no such field series (run with [output] fields_every = k)")
    points, steps = read_fields(xdmf)
    if not steps:
        raise SceneError("fields", str(xdmf), "holds no snapshot")
    if time is not None:
        index = int(np.argmin([abs(t - time) for t, _ in steps]))
    if not -len(steps) <= index < len(steps):
        raise SceneError("--index", index, f"allowed -{len(steps)} <= index < {len(steps)}")
    t, data = steps[index]
    if field not in data:
        raise SceneError("--field", field, f"this series has: {', '.join(sorted(data))}")
    values = _scalar(np.asarray(data[field]), component, _T6_XDMF)
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    pv.OFF_SCREEN = True
    cloud = pv.PolyData(np.asarray(points, float))
    cloud[f"{field} {component}"] = values
    fem = _fem_snapshot(xdmf.parent / "fem_fields.xdmf", t, field, component)  # a coupled run's FE mesh
    lo, hi = points.min(axis=0), points.max(axis=0)
    if fem is not None:
        lo, hi = np.minimum(lo, fem.points.min(axis=0)), np.maximum(hi, fem.points.max(axis=0))
    c = 0.5 * (lo + hi)
    if clip == "octant" and np.all(hi - lo > 0):
        keep = ~((points[:, 0] > c[0]) & (points[:, 1] > c[1]) & (points[:, 2] > c[2]))
        cloud = cloud.extract_points(np.flatnonzero(keep), adjacent_cells=False)
    elif clip in ("x", "y", "z"):
        a = "xyz".index(clip)
        keep = points[:, a] <= c[a] + 1e-9 * float(np.linalg.norm(hi - lo))
        cloud = cloud.extract_points(np.flatnonzero(keep), adjacent_cells=False)
    elif clip is not None and clip != "octant":
        raise SceneError("clip", clip, "allowed: octant, x, y, z, None")
    if point_size is None:
        d = float(np.cbrt(np.prod(np.maximum(hi - lo, 1e-12)) / max(len(points), 1)))
        point_size = max(2.0, min(12.0, 0.6 * window_size[1] * d / max(float(np.linalg.norm(hi - lo)), 1e-12)))
    plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
    plotter.set_background("white")
    vmax = float(np.abs(values).max()) if values.size else 1.0
    if fem is not None:
        vmax = max(vmax, float(np.abs(fem[f"{field} {component}"]).max(initial=0.0)))
    if clim is None:
        clim = (-vmax, vmax) if component not in ("magnitude", "mises") and values.min() < 0 else (0.0, vmax or 1.0)
    plotter.add_mesh(
        cloud,
        scalars=f"{field} {component}",
        render_points_as_spheres=True,
        point_size=point_size,
        cmap="coolwarm" if clim[0] < 0 else "viridis",
        clim=clim,
        scalar_bar_args={
            "title": f"{field} ({component})",
            "color": "black",
            "vertical": True,
            "position_x": 0.87,
            "position_y": 0.2,
            "height": 0.6,
        },
    )
    if fem is not None:
        if clip in ("x", "y", "z"):
            fem = fem.clip(normal="xyz"[("xyz".index(clip))], origin=c, invert=True)
        elif clip == "octant":
            fem = fem.clip_box([c[0], hi[0], c[1], hi[1], c[2], hi[2]], invert=True)
        plotter.add_mesh(
            fem,
            scalars=f"{field} {component}",
            cmap="coolwarm" if clim[0] < 0 else "viridis",
            clim=clim,
            show_edges=True,
            edge_color="gray",
            line_width=0.3,
            show_scalar_bar=False,
        )
    jpath = xdmf.parent / "joints.vtu" if joints == "auto" else (Path(joints) if joints else None)
    if jpath is not None and jpath.is_file():
        jmesh = pv.read(str(jpath))
        plotter.add_mesh(jmesh, color="orange", opacity=0.35, show_edges=False)
        if clip in ("x", "y", "z"):  # the joints' trace on the section, just in front of it
            a = "xyz".index(clip)
            normal = np.eye(3)[a]
            trace = jmesh.slice(normal=normal, origin=c)
            if trace.n_points:
                d = float(np.cbrt(np.prod(np.maximum(hi - lo, 1e-12)) / max(len(points), 1)))
                trace = trace.translate(normal * 0.8 * d, inplace=False)
                plotter.add_mesh(trace, color="black", line_width=4)
    plotter.add_text(f"t = {t * 1e6:.2f} us", color="black", font_size=12)
    if camera == "iso":
        plotter.view_isometric()
    elif camera in ("x", "y", "z"):
        a = "xyz".index(camera)
        view = np.zeros(3)
        view[a] = 1.0
        up = np.eye(3)[2] if a != 2 else np.eye(3)[1]
        plotter.view_vector(view, viewup=up)
        plotter.enable_parallel_projection()
    else:
        raise SceneError("camera", camera, "allowed: iso, x, y, z")
    plotter.show_axes()
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    plotter.screenshot(str(png))
    plotter.close()
    return png


def _fem_snapshot(xdmf: Path, t: float, field: str, component: str):
    """The FE mesh of a coupled run (``fem_fields.xdmf``) at the snapshot nearest ``t``, its
    ``field`` as the scalar "<field> <component>" (a pyvista grid), or None without such a series."""
    if not xdmf.is_file():
        return None
    import meshio
    import pyvista as pv

    with meshio.xdmf.TimeSeriesReader(str(xdmf)) as reader:
        points, cells = reader.read_points_cells()
        times = [reader.read_data(k)[0] for k in range(reader.num_steps)]
        if not times:
            return None
        _, pdata, _ = reader.read_data(int(np.argmin([abs(x - t) for x in times])))
    if field not in pdata:
        return None
    grid = pv.from_meshio(meshio.Mesh(points, cells))
    grid[f"{field} {component}"] = _scalar(np.asarray(pdata[field]), component, _T6_XDMF)
    return grid


def plot_probes(
    h5: str | Path,
    png: str | Path,
    quantity: str = "velocity",
    component: str | None = None,
    probes=None,
    time_unit: float = 1e-6,
) -> Path:
    """Probe histories from ``probes.h5`` (one line per probe) to PNG.

    Args:
        quantity: velocity, displacement or stress; for joint probes closure, slip, normal_stress,
            shear_stress or dissipated.
        component: x, y, z (vectors) or xx, yy, zz, yz, xz, xy (stress); default: the component
            with the largest peak over all probes.
        probes: names to plot (default all that record ``quantity``).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dlsm_plugin.io.files import PROBE_UNITS as UNITS
    from dlsm_plugin.io.files import read_probes_h5

    h5 = Path(h5)
    if not h5.is_file():
        raise SceneError("probes", str(h5), "no such file")
    time, data = read_probes_h5(h5)
    if quantity not in UNITS:
        raise SceneError("--quantity", quantity, f"allowed: {', '.join(UNITS)}")
    names = [n for n in data if quantity in data[n]] if probes is None else list(probes)
    for n in names:
        if n not in data:
            raise SceneError("--probes", n, f"known probes: {', '.join(data)}")
        if quantity not in data[n]:
            raise SceneError("--probes", n, f"records no {quantity} (it records {', '.join(data[n])})")
    data = {n: {quantity: np.asarray(data[n][quantity]).reshape(time.size, -1)} for n in names}
    labels: tuple[str, ...] = ("xx", "yy", "zz", "yz", "xz", "xy") if quantity == "stress" else ("x", "y", "z")
    if names and data[names[0]][quantity].shape[1] == 1:
        labels = ("",)  # a scalar (a joint's closure, normal stress, dissipation)
    if component is None:
        peaks = np.max([np.abs(data[n][quantity]).max(axis=0) for n in names], axis=0) if names else np.zeros(3)
        c = int(np.argmax(peaks))
    else:
        if component not in labels:
            raise SceneError("--component", component, f"allowed for {quantity}: {', '.join(labels)}")
        c = labels.index(component)
    units = UNITS[quantity]
    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    for n in names:
        ax.plot(time / time_unit, data[n][quantity][:, c], label=n)
    ax.set_xlabel("time (us)" if time_unit == 1e-6 else f"time (x {time_unit:g} s)")
    ax.set_ylabel(f"{quantity} {labels[c]} ({units})".replace("  ", " "))
    ax.grid(alpha=0.3)
    if names:
        ax.legend()
    fig.tight_layout()
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png)
    plt.close(fig)
    return png


__all__ = ["COMPONENTS", "plot_probes", "render_snapshot"]
