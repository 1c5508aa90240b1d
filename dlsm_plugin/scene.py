"""Scene files (TOML): parse and validate everything into a frozen :class:`Scene` before any kernel runs.

Every wrong value raises :class:`~dlsm_plugin.errors.SceneError` naming the key, the value and
what is allowed; unknown keys are refused with the nearest valid key suggested. The sections and
keys are the user interface (see docs/user-guide.md): extend, don't rename.
"""

from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .boundaries import BOUNDARY_KINDS, COMPONENT_KINDS, is_boundary_kind
from .errors import SceneError, require_range
from .geometry import FACES, Box
from .material import Material
from .pulses import PULSES, make_pulse

SECTIONS = {
    "material": {"density", "youngs_modulus", "poisson_ratio", "name"},
    "lattice": {"kind", "diameter", "rotation_deg"},
    "domain": {"box"},
    "source": {"face", "quantity", "pulse", "frequency", "amplitude", "cycles", "file", "delay", "polarization"},
    "boundaries": set(FACES),
    "probes": {"name", "point", "average"},
    "time": {"duration", "safety", "dt", "record_every"},
    "joints": {"point", "normal", "kn", "ks", "polygon", "name"},
    "output": {"fields_every", "fields"},
}
LATTICE_KINDS = ("cubic",)
PROBE_AVERAGES = ("particle", "plane")


@dataclass(frozen=True)
class Source:
    face: str
    pulse: object
    quantity: str = "velocity"
    polarization: object = "p"   # "p" or a 3-vector for a shear wave


@dataclass(frozen=True)
class Probe:
    name: str
    point: tuple[float, float, float]
    average: str = "particle"    # nearest particle, or the lattice plane across the column


@dataclass(frozen=True)
class Joint:
    """A planar joint (virtual joint plane): a point, a unit normal, stiffnesses in Pa/m."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    kn: float
    ks: float
    polygon: tuple | None = None   # optional finite extent: vertices (m) in the plane
    name: str = ""


@dataclass(frozen=True)
class TimeControl:
    duration: float
    safety: float = 0.8
    dt: float | None = None
    record_every: int = 1


@dataclass(frozen=True)
class Output:
    fields_every: int = 0            # 0: no field output
    fields: tuple[str, ...] = ("displacement", "velocity")


@dataclass(frozen=True)
class Scene:
    material: Material
    diameter: float
    domain: Box
    source: Source | None
    boundaries: dict
    probes: tuple[Probe, ...]
    time: TimeControl
    rotation_deg: float = 0.0
    lattice_kind: str = "cubic"
    joints: tuple[Joint, ...] = ()
    output: Output = field(default_factory=Output)
    path: str | None = None
    raw: dict | None = field(default=None, repr=False, compare=False)

    def with_(self, **changes) -> "Scene":
        return replace(self, **changes)


def _check_keys(section: str, table: dict, allowed: set[str]) -> None:
    if not isinstance(table, dict):
        raise SceneError(section, table, "must be a table")
    for key in table:
        if key not in allowed:
            near = difflib.get_close_matches(key, sorted(allowed), n=1)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            raise SceneError(f"{section}.{key}", table[key], f"unknown key{hint} (known: {', '.join(sorted(allowed))})")


def _vec3(key: str, value) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SceneError(key, value, "must be three numbers [x, y, z]") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise SceneError(key, value, "must be three finite numbers [x, y, z]")
    return tuple(float(x) for x in arr)


def _require(section: str, table: dict, key: str):
    if key not in table:
        raise SceneError(f"{section}.{key}", None, "is required")
    return table[key]


def parse_scene(data: dict, base_dir: Path | None = None, path: str | None = None) -> Scene:
    """Validate a scene given as a dict (the parsed TOML) and return a :class:`Scene`."""
    base_dir = Path(".") if base_dir is None else Path(base_dir)
    if not isinstance(data, dict):
        raise SceneError("scene", data, "must be a TOML table")
    for sec in data:
        if sec not in SECTIONS:
            near = difflib.get_close_matches(sec, sorted(SECTIONS), n=1)
            hint = f"; did you mean '[{near[0]}]'?" if near else ""
            raise SceneError(sec, "[...]", f"unknown section{hint} (known: {', '.join(SECTIONS)})")
    for sec in ("material", "lattice", "domain", "time"):
        if sec not in data:
            raise SceneError(sec, None, "section is required")

    m = data["material"]
    _check_keys("material", m, SECTIONS["material"])
    material = Material(density=_require("material", m, "density"),
                        youngs_modulus=_require("material", m, "youngs_modulus"),
                        poisson_ratio=_require("material", m, "poisson_ratio"))

    lat = data["lattice"]
    _check_keys("lattice", lat, SECTIONS["lattice"])
    kind = lat.get("kind", "cubic")
    if kind not in LATTICE_KINDS:
        raise SceneError("lattice.kind", kind, f"allowed: {', '.join(LATTICE_KINDS)}")
    d = require_range("lattice.diameter", _require("lattice", lat, "diameter"), 0.0, None)
    rot = require_range("lattice.rotation_deg", lat.get("rotation_deg", 0.0), -360.0, 360.0)

    dom = data["domain"]
    _check_keys("domain", dom, SECTIONS["domain"])
    box_v = _require("domain", dom, "box")
    if not (isinstance(box_v, list) and len(box_v) == 2):
        raise SceneError("domain.box", box_v, "must be [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
    box = Box(_vec3("domain.box[0]", box_v[0]), _vec3("domain.box[1]", box_v[1]))
    if np.any(box.size < d * (1 - 1e-9)):
        raise SceneError("lattice.diameter", d, f"must not exceed the smallest box side {box.size.min():g} m")

    bnd = data.get("boundaries", {})
    _check_keys("boundaries", bnd, set(FACES))
    boundaries = {}
    for face in FACES:
        kindb = bnd.get(face, "free")
        if not is_boundary_kind(kindb):
            raise SceneError(f"boundaries.{face}", kindb, f"allowed: {', '.join(BOUNDARY_KINDS + COMPONENT_KINDS)}")
        boundaries[face] = kindb
    for axis in "xyz":
        lo_k, hi_k = boundaries[f"{axis}min"], boundaries[f"{axis}max"]
        if (lo_k == "periodic") != (hi_k == "periodic"):
            raise SceneError(f"boundaries.{axis}min" if lo_k != "periodic" else f"boundaries.{axis}max",
                             lo_k if lo_k != "periodic" else hi_k, f"must be 'periodic' like its opposite face {axis}min/{axis}max")

    source = None
    if "source" in data:
        s = data["source"]
        _check_keys("source", s, SECTIONS["source"])
        face = _require("source", s, "face")
        if face not in FACES:
            raise SceneError("source.face", face, f"allowed: {', '.join(FACES)}")
        quantity = s.get("quantity", "velocity")
        if quantity not in ("velocity", "stress"):
            raise SceneError("source.quantity", quantity, "allowed: velocity, stress")
        pname = s.get("pulse", "half-sine")
        if pname not in PULSES:
            raise SceneError("source.pulse", pname, f"allowed: {', '.join(PULSES)}")
        file = s.get("file")
        if file is not None:
            file = str((base_dir / file).resolve())
        pulse = make_pulse(pname, frequency=s.get("frequency"), amplitude=s.get("amplitude", 1.0),
                           cycles=s.get("cycles", 1.0), file=file, delay=s.get("delay"))
        pol = s.get("polarization", "p")
        if pol != "p":
            polv = np.asarray(_vec3("source.polarization", pol))
            n_axis = "xyz".index(face[0])
            polv[n_axis] = 0.0
            if np.linalg.norm(polv) == 0:
                raise SceneError("source.polarization", pol, "'p', or a vector with a component along the face")
            pol = tuple(polv / np.linalg.norm(polv))
        source = Source(face=face, pulse=pulse, quantity=quantity, polarization=pol)
        if boundaries[face] not in ("free", "viscous"):
            raise SceneError(f"boundaries.{face}", boundaries[face], "the source face must be viscous or free (it absorbs)")
        boundaries[face] = "viscous"

    probes = []
    plist = data.get("probes", [])
    if not isinstance(plist, list):
        raise SceneError("probes", plist, "must be an array of tables [[probes]]")
    names = set()
    for k, p in enumerate(plist):
        key = f"probes[{k}]"
        _check_keys(key, p, SECTIONS["probes"])
        name = str(p.get("name", f"probe{k}"))
        if name in names:
            raise SceneError(f"{key}.name", name, "probe names must be unique")
        names.add(name)
        point = _vec3(f"{key}.point", _require(key, p, "point"))
        if not box.contains(np.asarray(point)[None, :], tol=1e-12 * max(box.size))[0]:
            raise SceneError(f"{key}.point", list(point), f"must lie inside domain.box {[list(box.lo), list(box.hi)]}")
        avg = p.get("average", "particle")
        if avg not in PROBE_AVERAGES:
            raise SceneError(f"{key}.average", avg, f"allowed: {', '.join(PROBE_AVERAGES)}")
        probes.append(Probe(name, point, avg))

    t = data["time"]
    _check_keys("time", t, SECTIONS["time"])
    duration = require_range("time.duration", _require("time", t, "duration"), 0.0, None)
    safety = require_range("time.safety", t.get("safety", 0.8), 0.0, 1.0, hi_open=False)
    dt = t.get("dt")
    if dt is not None:
        dt = require_range("time.dt", dt, 0.0, None)
    rec = t.get("record_every", 1)
    if not isinstance(rec, int) or isinstance(rec, bool) or rec < 1:
        raise SceneError("time.record_every", rec, "must be an integer >= 1")

    joints = []
    jlist = data.get("joints", [])
    if not isinstance(jlist, list):
        raise SceneError("joints", jlist, "must be an array of tables [[joints]]")
    for k, j in enumerate(jlist):
        key = f"joints[{k}]"
        _check_keys(key, j, SECTIONS["joints"])
        point = _vec3(f"{key}.point", _require(key, j, "point"))
        normal = np.asarray(_vec3(f"{key}.normal", _require(key, j, "normal")))
        if np.linalg.norm(normal) == 0:
            raise SceneError(f"{key}.normal", list(normal), "must be a non-zero vector")
        normal = tuple(normal / np.linalg.norm(normal))
        kn = require_range(f"{key}.kn", _require(key, j, "kn"), 0.0, None)
        ks = require_range(f"{key}.ks", j.get("ks", kn), 0.0, None, lo_open=False)
        poly = j.get("polygon")
        if poly is not None:
            if not isinstance(poly, list) or len(poly) < 3:
                raise SceneError(f"{key}.polygon", poly, "must list at least 3 vertices [[x,y,z], ...]")
            poly = tuple(_vec3(f"{key}.polygon[{i}]", v) for i, v in enumerate(poly))
        joints.append(Joint(point, normal, kn, ks, poly, str(j.get("name", f"joint{k}"))))

    out = data.get("output", {})
    _check_keys("output", out, SECTIONS["output"])
    every = out.get("fields_every", 0)
    if not isinstance(every, int) or isinstance(every, bool) or every < 0:
        raise SceneError("output.fields_every", every, "must be an integer >= 0 (0: no field output)")
    fields = tuple(out.get("fields", ("displacement", "velocity")))
    for fname in fields:
        if fname not in ("displacement", "velocity", "strain", "stress"):
            raise SceneError("output.fields", fname, "allowed: displacement, velocity, strain, stress")

    return Scene(material=material, diameter=d, domain=box, source=source, boundaries=boundaries,
                 probes=tuple(probes), time=TimeControl(duration, safety, dt, rec), rotation_deg=rot,
                 lattice_kind=kind, joints=tuple(joints), output=Output(every, fields), path=path, raw=data)


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene TOML file."""
    path = Path(path)
    if not path.is_file():
        raise SceneError("scene", str(path), "must be an existing TOML file")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise SceneError("scene", str(path), f"is not valid TOML ({exc})") from None
    return parse_scene(data, base_dir=path.parent, path=str(path))
