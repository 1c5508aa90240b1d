"""Output files, written atomically (temporary file in the same folder, then os.replace)."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["PROBE_UNITS", "atomic_path", "read_probes_h5", "write_json", "write_probes_h5"]


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    return obj


#: probe quantities and their units (a joint probe's: solver.probes.JOINT_QUANTITIES)
PROBE_UNITS = {
    "velocity": "m/s",
    "displacement": "m",
    "stress": "Pa",
    "closure": "m",
    "slip": "m",
    "normal_stress": "Pa",
    "shear_stress": "Pa",
    "dissipated": "J/m^2",
}


def write_json(path: str | Path, data: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(_jsonable(data), indent=2, sort_keys=False) + "\n")


def write_probes_h5(path: str | Path, time: np.ndarray, probes: dict, attrs: dict | None = None) -> None:
    """``time`` (nt,) and ``probes/<name>/{velocity,displacement,stress}`` with units attributes."""
    import h5py

    units = PROBE_UNITS
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as h5:
            ds = h5.create_dataset("time", data=np.asarray(time, float))
            ds.attrs["units"] = "s"
            grp = h5.create_group("probes")
            for name, fields in probes.items():
                g = grp.create_group(name)
                for key, arr in fields.items():
                    if key == "point":
                        g.attrs["point"] = np.asarray(arr, float)
                        continue
                    d = g.create_dataset(key, data=np.asarray(arr, float))
                    d.attrs["units"] = units.get(key, "")
                    if key == "stress":
                        d.attrs["components"] = "xx,yy,zz,yz,xz,xy"
            for k, v in (attrs or {}).items():
                h5.attrs[k] = v


def read_probes_h5(path: str | Path) -> tuple[np.ndarray, dict]:
    import h5py

    with h5py.File(path, "r") as h5:
        time = h5["time"][...]
        probes = {name: {k: g[k][...] for k in g} for name, g in h5["probes"].items()}
    return time, probes
