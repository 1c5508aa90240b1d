"""Shared builders for the tests: small, fast scenes and their checks (the paper-scale runs live in
`dlsm validate`). Imported as ``from tests.support import ...`` (tests/ is a package: test files in
different layers may share a basename)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dlsm_plugin.cli import main
from dlsm_plugin.material import PAPER_ROCK

__all__ = [
    "ROOT",
    "TESTS",
    "VALID_SCENE",
    "column_scene",
    "run_refused",
    "stateful_joint_column",
    "stiffness_matrix",
    "write_toml",
]

#: tests/ (bad_scenes/, gmsh_models.py) and the repository root above it (examples/).
TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent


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


def stateful_joint_column() -> dict:
    """A small periodic column under an initial stress with joints of every built-in law with
    state: an inclined Coulomb joint on a Barton-Bandis normal law with a tensile strength and a
    Barton-Bandis joint, joint probes on both; a -1 m/s P pulse (tension, 8.9 MPa against the
    2 MPa preload: the inclined joint unloads, slips under its initial shear and breaks; the
    other sees the compression behind it)."""
    s = column_scene(length=0.04, width_cells=2, d=1e-3, probes=[("in", 0.035), ("out", 0.005)])
    s["boundaries"].update({f"{a}{e}": "periodic" for a in "xz" for e in ("min", "max")})
    s["initial_stress"] = {"sigma": [-1e6, -2e6, -1e6, 0.0, 0.0, 0.0]}
    s["joints"] = [
        {
            "point": [0.0, 0.0255, 0.0],
            "normal": [0.3, 1.0, 0.0],
            "name": "slip",
            "law": "coulomb",
            "kn": 4e11,
            "ks": 2e11,
            "friction_angle_deg": 25.0,
            "dilation_angle_deg": 5.0,
            "normal_law": "barton-bandis",
            "max_closure": 2e-6,
            "tensile_strength": 1e6,
        },
        {
            "point": [0.0, 0.0125, 0.0],
            "normal": [0.0, 1.0, 0.0],
            "name": "bb",
            "law": "barton-bandis",
            "kn": 3e11,
            "max_closure": 3e-6,
            "tensile_strength": 5e5,
        },
    ]
    s["probes"] += [{"name": "state_slip", "joint": "slip"}, {"name": "state_bb", "joint": "bb"}]
    s["source"]["amplitude"] = -1.0
    return s


def write_toml(path, data: dict) -> None:
    """A scene dict (tables, arrays of tables, inline tables, numbers, strings, lists) as a TOML file, checked by re-reading."""
    import tomllib
    from pathlib import Path

    def val(v):
        if isinstance(v, str):
            return '"' + v + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):  # an inline table
            return "{ " + ", ".join(f"{k} = {val(x)}" for k, x in v.items()) + " }"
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


#: A small valid jointed scene (4 x 10 x 4 d) that bad-input tests mutate (deep-copy it first).
VALID_SCENE = {
    "material": {"density": 2120.0, "youngs_modulus": 27.878e9, "poisson_ratio": 0.2987},
    "lattice": {"kind": "cubic", "diameter": 1e-3, "rotation_deg": 0.0},
    "domain": {"box": [[0.0, 0.0, 0.0], [0.004, 0.01, 0.004]]},
    "source": {"face": "ymax", "quantity": "velocity", "pulse": "half-sine", "frequency": 1e5, "amplitude": 1.0},
    "boundaries": {"ymin": "viscous", "xmin": "roller", "xmax": "roller"},
    "probes": [{"name": "a", "point": [0.002, 0.005, 0.002], "average": "plane"}],
    "time": {"duration": 1e-5, "safety": 0.8, "record_every": 1},
    "joints": [{"point": [0.0, 0.0055, 0.0], "normal": [0.0, 1.0, 0.0], "kn": 1e12, "ks": 5e11}],
    "output": {"fields_every": 10, "fields": ["velocity"], "checkpoint_every": 0},
}


def run_refused(text: str, tmp_path, capsys) -> str:
    """Run the scene ``text`` through ``dlsm run``: refused (exit 2) with one error line; that line."""
    path = tmp_path / "scene.toml"
    path.write_text(text)
    rc = main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    assert not (tmp_path / "out" / "probes.h5").exists()
    return err


def with_threads(k: int, f, *args):
    """f(*args) with k kernel threads (Numba's setting, which dlsm_plugin.workers follows)."""
    import numba

    old = numba.get_num_threads()
    numba.set_num_threads(min(k, numba.config.NUMBA_NUM_THREADS))
    try:
        return f(*args)
    finally:
        numba.set_num_threads(old)
