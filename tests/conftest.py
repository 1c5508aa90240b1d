"""Shared builders for small, fast scenes (the paper-scale runs live in `dlsm validate`)."""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_THREADING_LAYER", "omp")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from dlsm_plugin.material import PAPER_ROCK  # noqa: E402


def column_scene(
    length=0.2,
    width_cells=1,
    d=1e-3,
    frequency=None,
    wavelength_d=60,
    pulse="half-sine",
    duration=None,
    probes=(),
    joints=(),
    rotation=0.0,
    bottom="viscous",
    **extra,
) -> dict:
    """A plane-wave column along -y (roller sides), as a scene dict."""
    Cp = PAPER_ROCK.Cp
    f = Cp / (wavelength_d * d) if frequency is None else frequency
    w = width_cells * d
    scene = {
        "material": {"density": PAPER_ROCK.rho, "youngs_modulus": PAPER_ROCK.E, "poisson_ratio": PAPER_ROCK.nu},
        "lattice": {"kind": "cubic", "diameter": d, "rotation_deg": rotation},
        "domain": {"box": [[0.0, 0.0, 0.0], [w, length, w]]},
        "source": {"face": "ymax", "quantity": "velocity", "pulse": pulse, "frequency": f, "amplitude": 1.0},
        "boundaries": {"ymin": bottom, "xmin": "roller", "xmax": "roller", "zmin": "roller", "zmax": "roller"},
        "probes": [{"name": n, "point": [w / 2, y, w / 2], "average": "plane"} for n, y in probes],
        "time": {"duration": duration if duration is not None else 1.05 * length / Cp + 1.0 / f, "safety": 0.8},
    }
    if joints:
        scene["joints"] = [dict(j) for j in joints]
    for k, v in extra.items():
        scene[k] = v
    return scene


def write_toml(path, data: dict) -> None:
    """A scene dict (tables, arrays of tables, numbers, strings, lists) as a TOML file, checked by re-reading."""
    import tomllib
    from pathlib import Path

    def val(v):
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)

    lines = []
    for sec, table in data.items():
        if isinstance(table, list):
            for row in table:
                lines.append(f"[[{sec}]]")
                lines += [f"{k} = {val(v)}" for k, v in row.items()]
        else:
            lines.append(f"[{sec}]")
            lines += [f"{k} = {val(v)}" for k, v in table.items()]
    Path(path).write_text("\n".join(lines) + "\n")
    tomllib.loads(Path(path).read_text())


def stiffness_matrix(region) -> np.ndarray:
    """Dense K (K u = -f_int(u)) of a small region, column by column."""
    n = region.n_dof
    K = np.zeros((n, n))
    e = np.zeros(n)
    f = np.zeros(n)
    for k in range(n):
        e[k] = 1.0
        region.internal_force(e, f)
        K[:, k] = -f
        e[k] = 0.0
    return K


@pytest.fixture
def paper_rock():
    return PAPER_ROCK
