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
from typing import TYPE_CHECKING, Protocol, cast

import numpy as np

from dlsm_plugin import registry
from dlsm_plugin.boundaries.kinds import boundary_kind, kind_names
from dlsm_plugin.scene.initial_stress import KEYS as INITIAL_STRESS_KEYS
from dlsm_plugin.scene.initial_stress import (
    check_faces,
    check_materials,
    check_surfaces,
    parse_initial_stress,
    plane_stress,
)
from dlsm_plugin.errors import SceneError, check_keys, require_range
from dlsm_plugin.geometry.box import FACES, Box
from dlsm_plugin.material import Material
from dlsm_plugin.sources.pulses import make_pulse

if TYPE_CHECKING:
    from dlsm_plugin.bonds.law import BondLaw
    from dlsm_plugin.geometry.gmsh import GmshDomain

SECTIONS = {
    "material": {"density", "youngs_modulus", "poisson_ratio", "name"},
    "lattice": {"kind", "diameter", "rotation_deg", "origin", "shear", "jitter", "seed", "bond_law"},
    "domain": {"box", "reduce"},
    "source": {
        "face",
        "surface",
        "quantity",
        "pulse",
        "frequency",
        "amplitude",
        "cycles",
        "file",
        "delay",
        "polarization",
    },
    "boundaries": set(FACES),
    "probes": {"name", "point", "average", "joint"},
    "time": {"duration", "safety", "dt", "record_every"},
    "joints": {"point", "normal", "kn", "ks", "polygon", "name", "surface"},
    "initial_stress": INITIAL_STRESS_KEYS,  # scene.initial_stress
    "output": {"fields_every", "fields", "checkpoint_every"},
    "solver": {"path", "joint_shares"},  # the force path (bonds.dlsm.paths); the cut bonds' shares
    # gmsh geometry (see dlsm_plugin.geometry.gmsh): physical volumes / surfaces by name
    "geometry": {"gmsh", "builder", "mesh_size", "parameters"},
    "materials": set(),  # [materials.<physical volume>]: keys as [material]
}
# Sections the core does not know (e.g. [fem], coupling.scene_fem) are parts named in the entry-point
# group dlsm_plugin.scene_sections (registry.SCENE_SECTIONS): an object with ``name``,
# ``parse(table, scene) -> value`` (scene: the rest of the scene, parsed), and optionally ``model``
# (the dlsm_plugin.regions builder it selects), ``memory(value, scene)`` (solver.memory) and
# ``reducible`` (scene.reduction). Their values are Scene.sections[name].
FIELD_NAMES = ("displacement", "velocity", "strain", "stress", "joint_closure", "joint_slip")
#: fields that ask for the joints' state (their joints keep it: Joint.tracked)
JOINT_FIELDS = ("joint_closure", "joint_slip")
PROBE_AVERAGES = ("particle", "plane")


class SceneSection(Protocol):
    """A registered scene section (see the comment above; ``model``, ``memory``, ``reducible`` optional)."""

    name: str

    def parse(self, table: dict, scene: Scene) -> object:
        """The section's value (Scene.sections[name]) from its table, checked against the rest of the scene."""


@dataclass(frozen=True)
class Source:
    face: str  # a box face, or "" for a gmsh surface source
    pulse: object
    quantity: str = "velocity"
    polarization: object = "p"  # "p" or a 3-vector for a shear wave
    surface: str = ""  # a gmsh physical surface (planar)
    normal: tuple | None = None  # outward unit normal of the source surface

    def axis(self) -> int:
        """The axis closest to the propagation direction (plane-averaged probes use it)."""
        if self.face:
            return "xyz".index(self.face[0])
        return int(np.argmax(np.abs(self.normal))) if self.normal is not None else 1


@dataclass(frozen=True)
class Probe:
    name: str
    point: tuple[float, float, float]
    average: str = "particle"  # nearest particle, or the lattice plane across the column
    joint: str = ""  # a joint probe: the joint's name (its mean state; point is the joint's point)


@dataclass(frozen=True)
class Joint:
    """A planar joint (virtual joint plane): a point, a unit normal, stiffnesses in Pa/m."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    kn: float
    ks: float
    polygon: tuple | None = None  # optional finite extent: vertices (m) in the plane
    name: str = ""
    surface: str = ""  # a planar gmsh physical surface (finite: cuts only bonds through it)
    law: object = None  # its joint law (registry.JOINT_LAWS); kn, ks are the law's stiffnesses
    tracked: bool = False  # its state is asked for (a joint probe or field): it keeps state
    preload: tuple | None = None  # (sigma_n, tau_x, tau_y, tau_z) Pa of [initial_stress] on its plane


@dataclass(frozen=True)
class TimeControl:
    duration: float
    safety: float = 0.8
    dt: float | None = None
    record_every: int = 1


@dataclass(frozen=True)
class Output:
    fields_every: int = 0  # 0: no field output
    fields: tuple[str, ...] = ("displacement", "velocity")
    checkpoint_every: int = 0  # 0: checkpoints only on SIGINT/SIGTERM


@dataclass(frozen=True)
class Scene:
    material: Material
    diameter: float
    domain: Box | GmshDomain  # a gmsh scene's domain is its geometry
    source: Source | None
    boundaries: dict
    probes: tuple[Probe, ...]
    time: TimeControl
    rotation_deg: float = 0.0
    lattice_kind: str = "cubic"
    joints: tuple[Joint, ...] = ()
    output: Output = field(default_factory=Output)
    geometry: object | None = None  # a geometry.gmsh.GmshDomain (then domain is the same object)
    materials: dict = field(default_factory=dict)  # physical volume name -> Material (gmsh)
    lattice_origin: tuple | None = None
    sections: dict = field(default_factory=dict)  # scene sections by name (registry.SCENE_SECTIONS) -> value
    path: str | None = None
    raw: dict | None = field(default=None, repr=False, compare=False)
    reduce: bool = True  # [domain] reduce: shrink periodic plane-wave columns (reduction.py)
    shear: str = "hybrid"  # [lattice] shear: the lattice formulation (formulation.py)
    jitter: float = 0.0  # [lattice] jitter: irregular packing, particles moved by up to jitter d
    jitter_seed: int = 0  # [lattice] seed of the jitter
    bond_law: str = "dlsm"  # [lattice] bond_law: the rock bonds' law (registry.BOND_LAWS)
    solver_path: str = "auto"  # [solver] path: the force path (auto, csr, stencil; bonds.dlsm.paths)
    joint_shares: str = "area"  # [solver] joint_shares: "area" (A w_b / sum w_b) or "balanced" (joints.shares)
    initial_stress: tuple | None = None  # [initial_stress] sigma (xx, yy, zz, yz, xz, xy) Pa, tension positive

    def with_(self, **changes) -> "Scene":
        return replace(self, **changes)

    @property
    def fem(self):
        """``sections.get("fem")`` (the [fem] section's coupling.scene_fem.FEMSpec), read only."""
        return self.sections.get("fem")


def _vec3(key: str, value) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SceneError(key, value, "must be three numbers [x, y, z]") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise SceneError(key, value, "must be three finite numbers [x, y, z]")
    return _xyz(arr)


def _xyz(a) -> tuple[float, float, float]:
    """The three entries of a 3-vector as floats."""
    return float(a[0]), float(a[1]), float(a[2])


def _require(section: str, table: dict, key: str):
    if key not in table:
        raise SceneError(f"{section}.{key}", None, "is required")
    return table[key]


def parse_scene(data: dict, base_dir: Path | None = None, path: str | None = None) -> Scene:
    """Validate a scene given as a dict (the parsed TOML) and return a :class:`Scene`."""
    base_dir = Path(".") if base_dir is None else Path(base_dir)
    if not isinstance(data, dict):
        raise SceneError("scene", data, "must be a TOML table")
    extra = [sec for sec in data if sec not in SECTIONS]
    known = list(SECTIONS) + registry.names(registry.SCENE_SECTIONS) if extra else list(SECTIONS)
    for sec in extra:
        if sec not in known:
            near = difflib.get_close_matches(sec, sorted(known), n=1)
            hint = f"; did you mean '[{near[0]}]'?" if near else ""
            raise SceneError(sec, "[...]", f"unknown section{hint} (known: {', '.join(known)})")
    gmsh_scene = "geometry" in data
    if gmsh_scene and "domain" in data:
        raise SceneError("domain", "[...]", "give either [domain] box = ... or [geometry] gmsh = ..., not both")
    if "materials" in data and not gmsh_scene:
        raise SceneError(
            "materials",
            "[...]",
            "[materials.<volume>] names gmsh physical volumes: it needs [geometry]; a box scene has one [material]",
        )
    required = ("lattice", "time") + (() if gmsh_scene else ("domain", "material"))
    for sec in required:
        if sec not in data:
            raise SceneError(sec, None, "section is required")
    if gmsh_scene and "material" not in data and "materials" not in data:
        raise SceneError("material", None, "section is required (or [materials.<volume>] tables)")

    material = _material("material", data["material"]) if "material" in data else None

    lat = data["lattice"]
    check_keys("lattice", lat, SECTIONS["lattice"])
    kind = lat.get("kind", "cubic")
    if not isinstance(kind, str) or kind not in registry.names(registry.LATTICES):
        raise SceneError("lattice.kind", kind, f"allowed: {', '.join(registry.names(registry.LATTICES))}")
    d = require_range("lattice.diameter", _require("lattice", lat, "diameter"), 0.0, None)
    rot = require_range("lattice.rotation_deg", lat.get("rotation_deg", 0.0), -360.0, 360.0)
    origin = _vec3("lattice.origin", lat["origin"]) if "origin" in lat else None
    lattice_opts = _lattice_options(lat)

    if gmsh_scene:
        return _with_sections(
            replace(
                _parse_gmsh_scene(data, base_dir, path, material, d, rot, kind, origin),
                **lattice_opts,
                solver_path=_parse_solver(data, "the geometry is a gmsh model, not a box"),
                joint_shares=_parse_joint_shares(data),
            ),
            data,
            extra,
        )
    assert material is not None  # [material] is required without [geometry]

    dom = data["domain"]
    check_keys("domain", dom, SECTIONS["domain"])
    box_v = _require("domain", dom, "box")
    if not (isinstance(box_v, list) and len(box_v) == 2):
        raise SceneError("domain.box", box_v, "must be [[xmin, ymin, zmin], [xmax, ymax, zmax]]")
    box = Box(_vec3("domain.box[0]", box_v[0]), _vec3("domain.box[1]", box_v[1]))
    reduce = dom.get("reduce", True)
    if not isinstance(reduce, bool):
        raise SceneError("domain.reduce", reduce, "must be true or false")
    if np.any(box.size < d * (1 - 1e-9)):
        raise SceneError("lattice.diameter", d, f"must not exceed the smallest box side {box.size.min():g} m")

    bnd = data.get("boundaries", {})
    check_keys("boundaries", bnd, set(FACES))
    boundaries = {}
    for face in FACES:
        kindb = bnd.get(face, "free")
        boundary_kind(kindb, f"boundaries.{face}")  # a registered kind (dlsm_plugin.boundaries)
        boundaries[face] = kindb
    for axis in "xyz":
        lo_k, hi_k = boundaries[f"{axis}min"], boundaries[f"{axis}max"]
        lo_p, hi_p = (boundary_kind(k, "boundaries").periodic for k in (lo_k, hi_k))
        if lo_p != hi_p:
            raise SceneError(
                f"boundaries.{axis}min" if not lo_p else f"boundaries.{axis}max",
                lo_k if not lo_p else hi_k,
                f"must be '{lo_k if lo_p else hi_k}' like its opposite face {axis}min/{axis}max",
            )

    source = _parse_source(data, base_dir, boundaries, "face", _box_source_face)
    # a probe outside the box by round-off (1e-9 d, or 1e-12 of the largest side) is on its face
    probe_tol = max(1e-9 * d, 1e-12 * max(box.size))
    probes = _parse_probes(
        data,
        box,
        lambda p: box.contains(p[None, :], tol=probe_tol)[0],
        f"must lie inside domain.box {[list(box.lo), list(box.hi)]}",
    )
    time_control = _parse_time(data)

    joints = []
    for k, key, j in _joint_tables(data):
        if "surface" in j:
            raise SceneError(
                f"{key}.surface",
                j["surface"],
                "names a gmsh surface: it needs [geometry]; a box scene gives point, normal (and polygon)",
            )
        point, normal = _joint_plane(key, j)
        normal = tuple(float(x) for x in normal)
        law = _joint_law(key, j).from_params(j, key)
        kn, ks = float(law.kn), float(law.ks)
        poly = j.get("polygon")
        if poly is not None:
            if not isinstance(poly, list) or len(poly) < 3:
                raise SceneError(f"{key}.polygon", poly, "must list at least 3 vertices [[x,y,z], ...]")
            poly = tuple(_vec3(f"{key}.polygon[{i}]", v) for i, v in enumerate(poly))
        joints.append(Joint(point, normal, kn, ks, poly, str(j.get("name", f"joint{k}")), law=law))
    output = _parse_output(data)
    sigma = parse_initial_stress(data, check_keys)
    check_faces(sigma, boundaries, boundary_kind)
    joints, probes = _joint_states(joints, probes, output, sigma)

    return _with_sections(
        Scene(
            material=material,
            diameter=d,
            domain=box,
            source=source,
            boundaries=boundaries,
            probes=probes,
            time=time_control,
            rotation_deg=rot,
            lattice_kind=kind,
            joints=tuple(joints),
            output=output,
            lattice_origin=origin,
            path=path,
            raw=data,
            reduce=reduce,
            initial_stress=None if sigma is None else _voigt(sigma),
            **lattice_opts,
            solver_path=_parse_solver(data, _stencil_refusal(rot, lattice_opts, boundaries, joints)),
            joint_shares=_parse_joint_shares(data),
        ),
        data,
        extra,
    )


def _stencil_refusal(rot: float, lattice_opts: dict, boundaries: dict, joints) -> str | None:
    """What of a box scene rules out the stencil force path (None: nothing seen yet)."""
    if rot % 90.0 != 0.0:
        return f"lattice.rotation_deg = {rot:g}: the lattice is not axis-aligned"
    if lattice_opts.get("jitter", 0.0) > 0.0:
        return "lattice.jitter > 0: the packing is irregular"
    if joints:
        return "the model has joints (joint-cut bonds run on the csr path)"
    periodic = [f for f, k in boundaries.items() if boundary_kind(k, f"boundaries.{f}").periodic]
    if periodic:
        return f"periodic faces ({', '.join(periodic)}) have ghost particles"
    return None


def _parse_solver(data: dict, refusal: str | None) -> str:
    """``[solver] path`` ("auto", "csr", "stencil"); "stencil" refused where ``refusal`` says why."""
    from dlsm_plugin.bonds.dlsm.paths import PATHS

    sol = data.get("solver", {})
    check_keys("solver", sol, SECTIONS["solver"])
    value = sol.get("path", "auto")
    if not isinstance(value, str) or value not in PATHS:
        raise SceneError("solver.path", value, f"allowed: {', '.join(PATHS)}")
    if value == "stencil" and refusal is not None:
        raise SceneError(
            "solver.path", value, f"the stencil path cannot run this model: {refusal} (use 'auto' or 'csr')"
        )
    return value


#: ``[solver] joint_shares``: how a joint's area is shared over its cut bonds (docs/theory.md, "Joints")
JOINT_SHARES = ("area", "balanced")


def _parse_joint_shares(data: dict) -> str:
    """``[solver] joint_shares``: "area" (each cut bond A w_b / sum w_b, exact on aligned lattices)
    or "balanced" (joints.shares: every particle beside the joint balanced in the static plane wave;
    for rotated lattices, at a set-up cost of seconds per 1e4 particles beside the joint)."""
    value = data.get("solver", {}).get("joint_shares", "area")
    if not isinstance(value, str) or value not in JOINT_SHARES:
        raise SceneError("solver.joint_shares", value, f"allowed: {', '.join(JOINT_SHARES)}")
    return value


def _with_sections(scene: Scene, data: dict, names) -> Scene:
    """The scene with its registered sections parsed (each against the rest of the scene)."""
    if not names:
        return scene
    sections = {name: _section(name).parse(data[name], scene) for name in names}
    return replace(scene, sections=sections)


def _voigt(sigma: np.ndarray) -> tuple:
    """(xx, yy, zz, yz, xz, xy) of a symmetric 3 x 3 tensor."""
    return tuple(float(sigma[a, b]) for a, b in ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1)))


def _joint_states(joints: list, probes, output: Output, sigma) -> tuple[list, tuple]:
    """(joints, probes): the joints with what their state needs (a joint probe's joint, by name,
    and with a joint field every joint are ``tracked``; ``preload`` is the initial stress on each
    plane, checked against its law's ``check_preload``) and the probes (a joint probe at its
    joint's point)."""
    names = [jt.name for jt in joints]
    fields = any(f in JOINT_FIELDS for f in output.fields) and output.fields_every > 0
    tracked = set(range(len(joints))) if fields else set()
    for k, p in enumerate(probes):
        if not p.joint:
            continue
        if names.count(p.joint) != 1:
            known = ", ".join(dict.fromkeys(names)) or "none"
            why = "names two joints (give them unique names)" if names.count(p.joint) else f"known joints: {known}"
            raise SceneError(f"probes[{k}].joint", p.joint, why)
        tracked.add(names.index(p.joint))
    probes = tuple(replace(p, point=joints[names.index(p.joint)].point) if p.joint else p for p in probes)
    out = []
    for k, jt in enumerate(joints):
        if k in tracked and getattr(jt.law, "kernel", None) is None:
            raise SceneError(
                f"joints[{k}].law",
                getattr(jt.law, "name", type(jt.law).__name__),
                "keeps no state for a joint probe or field (its law has no kernel)",
            )
        pre = plane_stress(sigma, jt.normal) if sigma is not None else None
        if pre is not None and hasattr(jt.law, "check_preload"):
            jt.law.check_preload(pre[0], float(np.linalg.norm(pre[1:])), f"joints[{k}]")
        out.append(replace(jt, tracked=k in tracked, preload=pre))
    return out, probes


def _section(name: str) -> SceneSection:
    """The registered scene section ``name`` (registry.SCENE_SECTIONS)."""
    return cast(SceneSection, registry.get(registry.SCENE_SECTIONS, name, name))


def _lattice_options(lat: dict) -> dict:
    """[lattice] bond_law, shear, jitter, seed -> the Scene fields ``bond_law``, ``shear``, ``jitter``,
    ``jitter_seed``. The bond law is a registered part (its object loads no kernels); ``shear`` is one
    of its formulations (a law without any refuses the key)."""
    bond_law = lat.get("bond_law", "dlsm")
    law = cast("BondLaw", registry.get(registry.BOND_LAWS, bond_law, "lattice.bond_law"))
    forms = tuple(law.formulations)
    if not forms and "shear" in lat:
        raise SceneError(
            "lattice.shear", lat["shear"], f"the bond law {bond_law!r} has no shear formulations: leave the key out"
        )
    shear = lat.get("shear", law.default_formulation)
    if forms and shear not in forms:
        raise SceneError(
            "lattice.shear",
            shear,
            f"allowed: {', '.join(repr(x) for x in forms)} "
            + getattr(law, "formulation_help", f"(the formulations of bond_law = {bond_law!r})"),
        )
    jitter = require_range("lattice.jitter", lat.get("jitter", 0.0), 0.0, 0.3, lo_open=False, hi_open=False)
    seed = lat.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SceneError("lattice.seed", seed, "must be a whole number >= 0")
    if "seed" in lat and not jitter:
        raise SceneError("lattice.seed", seed, "seeds the jitter: give lattice.jitter > 0 too")
    return {"bond_law": bond_law, "shear": shear, "jitter": jitter, "jitter_seed": seed}


def _material(key: str, table) -> Material:
    """A [material] / [materials.<volume>] table -> Material, errors naming ``key``."""
    check_keys(key, table, SECTIONS["material"])
    vals = {
        k: require_range(f"{key}.{k}", _require(key, table, k), *lim)
        for k, lim in (("density", (0.0, None)), ("youngs_modulus", (0.0, None)), ("poisson_ratio", (-1.0, 0.5)))
    }
    name = table.get("name", "rock")
    if not isinstance(name, str):
        raise SceneError(f"{key}.name", name, "must be a string")
    return Material(density=vals["density"], youngs_modulus=vals["youngs_modulus"], poisson_ratio=vals["poisson_ratio"])


def _int_at_least(key: str, value, lo: int, what: str = "") -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < lo:
        raise SceneError(key, value, f"must be an integer >= {lo}{what}")
    return value


def _parse_probes(data: dict, domain, inside, outside_msg: str) -> tuple:
    probes = []
    plist = data.get("probes", [])
    if not isinstance(plist, list):
        raise SceneError("probes", plist, "must be an array of tables [[probes]]")
    names = set()
    for k, p in enumerate(plist):
        key = f"probes[{k}]"
        check_keys(key, p, SECTIONS["probes"])
        name = p.get("name", f"probe{k}")
        if not isinstance(name, str) or not name or "/" in name:
            raise SceneError(f"{key}.name", name, "must be a non-empty string without '/'")
        if name in names:
            raise SceneError(f"{key}.name", name, "probe names must be unique")
        names.add(name)
        if "joint" in p:
            joint = p["joint"]
            if not isinstance(joint, str) or not joint:
                raise SceneError(f"{key}.joint", joint, "must be a joint's name")
            for other in ("point", "average"):
                if other in p:
                    raise SceneError(f"{key}.{other}", p[other], "a joint probe records its joint: leave it out")
            probes.append(Probe(name, (0.0, 0.0, 0.0), "particle", joint))
            continue
        point = _vec3(f"{key}.point", _require(key, p, "point"))
        if not inside(np.asarray(point)):
            raise SceneError(f"{key}.point", list(point), outside_msg)
        avg = p.get("average", "particle")
        if not isinstance(avg, str) or avg not in PROBE_AVERAGES:
            raise SceneError(f"{key}.average", avg, f"allowed: {', '.join(PROBE_AVERAGES)}")
        probes.append(Probe(name, point, avg))
    return tuple(probes)


def _parse_time(data: dict) -> TimeControl:
    t = data["time"]
    check_keys("time", t, SECTIONS["time"])
    duration = require_range("time.duration", _require("time", t, "duration"), 0.0, None)
    safety = require_range("time.safety", t.get("safety", 0.8), 0.0, 1.0, hi_open=False)
    dt = t.get("dt")
    if dt is not None:
        dt = require_range("time.dt", dt, 0.0, None)
    rec = _int_at_least("time.record_every", t.get("record_every", 1), 1)
    return TimeControl(duration, safety, dt, rec)


def _parse_source(data: dict, base_dir: Path, boundaries: dict, where: str, locate) -> Source | None:
    """[source] -> Source (None without one), for both kinds of scene; its boundary becomes viscous.

    ``locate(table)`` checks where the source stands and returns its boundary name, the inward
    normal and the Source fields that place it; ``where`` ("face", "surface") names it in errors.
    """
    if "source" not in data:
        return None
    s = data["source"]
    check_keys("source", s, SECTIONS["source"])
    bname, inward, place = locate(s)
    pulse, quantity = _parse_pulse(s, base_dir)
    pol = _polarization(s.get("polarization", "p"), inward)
    if boundaries.get(bname, "free") not in ("free", "viscous"):
        raise SceneError(
            f"boundaries.{bname}", boundaries[bname], f"the source {where} must be viscous or free (it absorbs)"
        )
    boundaries[bname] = "viscous"
    return Source(pulse=pulse, quantity=quantity, polarization=pol, **place)


def _box_source_face(s: dict):
    """``locate`` of :func:`_parse_source` in a box scene: source.face."""
    if "surface" in s:
        raise SceneError(
            "source.surface",
            s["surface"],
            f"names a gmsh surface: it needs [geometry]; a box scene uses source.face ({', '.join(FACES)})",
        )
    face = _require("source", s, "face")
    if not isinstance(face, str) or face not in FACES:
        raise SceneError("source.face", face, f"allowed: {', '.join(FACES)}")
    return face, np.eye(3)["xyz".index(face[0])], {"face": face}


def _gmsh_source_surface(dom, s: dict):
    """``locate`` of :func:`_parse_source` in a gmsh scene: source.surface, a planar outer face."""
    from dlsm_plugin.geometry.gmsh import check_name

    if "face" in s:
        raise SceneError("source.face", s["face"], "a gmsh scene names a physical surface: source.surface = '<name>'")
    sname = check_name(dom, "source.surface", _require("source", s, "surface"), "surface")
    plane = dom.surface_plane(sname)
    if plane is None:
        raise SceneError("source.surface", sname, "must be a planar surface (a plane-wave source)")
    if dom.on_boundary_fraction(sname) < 0.5:
        raise SceneError("source.surface", sname, "must be an outer face of the volumes")
    outward = _outward(dom, sname, plane[1])
    return sname, -outward, {"face": "", "surface": sname, "normal": tuple(outward)}


def _joint_tables(data: dict):
    """The [[joints]] tables as ``(k, "joints[k]", table)``, keys checked: the placement keys,
    ``law`` and the keys of the joint's law (:func:`_joint_law`)."""
    jlist = data.get("joints", [])
    if not isinstance(jlist, list):
        raise SceneError("joints", jlist, "must be an array of tables [[joints]]")
    for k, j in enumerate(jlist):
        key = f"joints[{k}]"
        if not isinstance(j, dict):
            raise SceneError(key, j, "must be a table")
        place = SECTIONS["joints"] - {"kn", "ks"}
        check_keys(key, j, place | {"law"} | set(_joint_law(key, j).keys))
        yield k, key, j


def _joint_law(key: str, j: dict):
    """The joint law class named by ``law`` (default "linear"; registry.JOINT_LAWS, unknown names
    refused with the known ones listed)."""
    return registry.get(registry.JOINT_LAWS, j.get("law", "linear"), f"{key}.law")


def _joint_plane(key: str, j: dict):
    """A joint's point and unit normal (an array) from its point and normal keys."""
    point = _vec3(f"{key}.point", _require(key, j, "point"))
    normal = np.asarray(_vec3(f"{key}.normal", _require(key, j, "normal")))
    if not np.any(normal):
        raise SceneError(f"{key}.normal", [float(x) for x in normal], "must be a non-zero vector")
    return point, _unit(normal)


def _unit(v: np.ndarray) -> np.ndarray:
    """A non-zero vector's direction, without overflow or underflow: scaled by its largest
    component first ([1e200, 1e200, 0] and [1e-200, 1e-200, 0] are both [0.7071, 0.7071, 0])."""
    v = v / np.abs(v).max()
    return v / np.linalg.norm(v)


def _parse_output(data: dict) -> Output:
    out = data.get("output", {})
    check_keys("output", out, SECTIONS["output"])
    every = _int_at_least("output.fields_every", out.get("fields_every", 0), 0, " (0: no field output)")
    fields = out.get("fields", ["displacement", "velocity"])
    if isinstance(fields, str):
        fields = [fields]
    if not isinstance(fields, (list, tuple)) or not fields:
        raise SceneError("output.fields", fields, f"must be a non-empty list of: {', '.join(FIELD_NAMES)}")
    for fname in fields:
        if not isinstance(fname, str) or fname not in FIELD_NAMES:
            raise SceneError("output.fields", fname, f"allowed: {', '.join(FIELD_NAMES)}")
    ckpt = _int_at_least(
        "output.checkpoint_every",
        out.get("checkpoint_every", 0),
        0,
        " (steps between checkpoints; 0: only on SIGINT/SIGTERM)",
    )
    return Output(every, tuple(dict.fromkeys(fields)), ckpt)


def _parse_pulse(s: dict, base_dir: Path):
    quantity = s.get("quantity", "velocity")
    if not isinstance(quantity, str) or quantity not in ("velocity", "stress"):
        raise SceneError("source.quantity", quantity, "allowed: velocity, stress")
    pname = s.get("pulse", "half-sine")  # a registered pulse (make_pulse refuses others)
    file = s.get("file")
    if file is not None:
        if not isinstance(file, str):
            raise SceneError("source.file", file, "must be a file name (string)")
        file = str((base_dir / file).resolve())
    pulse = make_pulse(
        pname,
        frequency=s.get("frequency"),
        amplitude=s.get("amplitude", 1.0),
        cycles=s.get("cycles", 1.0),
        file=file,
        delay=s.get("delay"),
    )
    return pulse, quantity


def _polarization(pol, inward_normal: np.ndarray):
    if isinstance(pol, str) and pol == "p":
        return "p"
    polv = np.asarray(_vec3("source.polarization", pol))
    if not np.any(polv):
        raise SceneError("source.polarization", pol, "'p', or a vector with a component along the face")
    polv = _unit(polv)
    polv = polv - np.dot(polv, inward_normal) * inward_normal
    if np.linalg.norm(polv) < 1e-12:
        raise SceneError("source.polarization", pol, "'p', or a vector with a component along the face")
    return tuple(_unit(polv))


def _parse_gmsh_scene(data: dict, base_dir: Path, path, material, d, rot, kind, origin) -> Scene:
    """The gmsh part of :func:`parse_scene`: [geometry], [materials.*], surfaces by name."""
    from dlsm_plugin.geometry.gmsh import check_name
    from dlsm_plugin.geometry.gmsh_file import load_domain

    geo = data["geometry"]
    check_keys("geometry", geo, SECTIONS["geometry"])
    if ("gmsh" in geo) == ("builder" in geo):
        raise SceneError(
            "geometry",
            {k: geo[k] for k in ("gmsh", "builder") if k in geo},
            "give exactly one of gmsh = 'model.geo' (or .msh) and builder = 'file.py:function'",
        )
    dom = load_domain(geo, base_dir, _structured_interface(data, d, rot, origin))
    lo, hi = dom.bounds
    if np.any(hi - lo < d * (1 - 1e-9)):
        raise SceneError(
            "lattice.diameter", d, f"must not exceed the smallest extent {float((hi - lo).min()):g} m of the gmsh model"
        )

    mats_t = data.get("materials", {})
    if not isinstance(mats_t, dict):
        raise SceneError("materials", mats_t, "must be tables [materials.<physical volume name>]")
    materials = {}
    for vname, table in mats_t.items():
        check_name(dom, f"materials.{vname}", vname, "volume", value="[...]", as_key=True)
        materials[vname] = _material(f"materials.{vname}", table)
    for vname in dom.volume_names:
        if vname not in materials:
            if material is None:
                raise SceneError(
                    f"materials.{vname}",
                    None,
                    f"physical volume '{vname}' has no material: add [materials.{vname}] or a default [material]",
                )
            materials[vname] = material
    if material is None:
        material = materials[dom.volume_names[0]]

    bnd = data.get("boundaries", {})
    if not isinstance(bnd, dict):
        raise SceneError("boundaries", bnd, "must be a table of <physical surface> = <kind>")
    boundaries = {}
    allowed_kinds = kind_names(periodic=False)  # periodic sides need a box
    for sname, kindb in bnd.items():
        key = f"boundaries.{sname}"
        check_name(dom, key, sname, "surface", value=kindb, as_key=True)
        if not isinstance(kindb, str) or kindb not in allowed_kinds:
            raise SceneError(key, kindb, f"allowed: {', '.join(allowed_kinds)}")
        if boundary_kind(kindb, key).acts and dom.on_boundary_fraction(sname) < 0.5:
            raise SceneError(key, kindb, f"surface '{sname}' lies inside the volumes, not on their boundary")
        boundaries[sname] = kindb

    source = _parse_source(data, base_dir, boundaries, "surface", lambda s: _gmsh_source_surface(dom, s))
    tol = 1e-9 * d
    probes = _parse_probes(
        data,
        dom,
        lambda p: bool(dom.contains(p[None, :], tol=tol)[0]),
        "lies outside every physical volume of the gmsh model",
    )
    time_control = _parse_time(data)

    joints = []
    for k, key, j in _joint_tables(data):
        law = _joint_law(key, j).from_params(j, key)
        kn, ks = float(law.kn), float(law.ks)
        name = j.get("name", j.get("surface", f"joint{k}"))
        if not isinstance(name, str):
            raise SceneError(f"{key}.name", name, "must be a string")
        if "surface" in j:
            for other in ("point", "normal", "polygon"):
                if other in j:
                    raise SceneError(
                        f"{key}.{other}", j[other], "give either surface or point/normal/polygon, not both"
                    )
            sname = check_name(dom, f"{key}.surface", j["surface"], "surface")
            plane = dom.surface_plane(sname)
            if plane is None:
                raise SceneError(f"{key}.surface", sname, "a joint must be a planar surface")
            joints.append(Joint(_xyz(plane[0]), _xyz(plane[1]), kn, ks, None, name, sname, law))
            continue
        point, normal = _joint_plane(key, j)
        if "polygon" in j:
            raise SceneError(f"{key}.polygon", j["polygon"], "with [geometry] give a finite joint as a gmsh surface")
        joints.append(Joint(point, tuple(normal), kn, ks, None, name, law=law))
    output = _parse_output(data)
    sigma = parse_initial_stress(data, check_keys)
    check_surfaces(sigma, dom, boundaries, boundary_kind)
    check_materials(sigma, dom, materials)
    joints, probes = _joint_states(joints, probes, output, sigma)

    return Scene(
        material=material,
        diameter=d,
        domain=dom,
        source=source,
        boundaries=boundaries,
        probes=probes,
        time=time_control,
        rotation_deg=rot,
        lattice_kind=kind,
        joints=tuple(joints),
        output=output,
        geometry=dom,
        materials=materials,
        lattice_origin=origin,
        path=path,
        raw=data,
        initial_stress=None if sigma is None else _voigt(sigma),
    )


def _structured_interface(data: dict, d: float, rot: float, origin):
    """What the finite-element volumes of a coupled gmsh scene (``[fem] volumes``, meshed here, not
    ``[fem] mesh``) ask of the mesher: their surfaces with the particle volumes as lattice-aligned
    grids of ``fem.interface_h`` (default d). The [fem] section validates its keys afterwards."""
    from dlsm_plugin.geometry.gmsh_file import StructuredInterface

    fem = data.get("fem")
    if not isinstance(fem, dict) or not isinstance(fem.get("volumes"), list) or "mesh" in fem:
        return None
    h = fem.get("interface_h", d)
    if isinstance(h, bool) or not isinstance(h, (int, float)) or not h > 0:
        return None  # refused by the section with its key
    return StructuredInterface(
        tuple(str(v) for v in fem["volumes"]),
        float(h),
        d,
        None if origin is None else (float(origin[0]), float(origin[1]), float(origin[2])),
        float(rot),
    )


def _outward(dom, sname: str, normal) -> np.ndarray:
    """The outward orientation of a planar boundary surface's normal."""
    data = dom._surface_data(sname)
    w = data["area"] * (data["normal"] @ np.asarray(normal))
    return np.asarray(normal) if w.sum() >= 0 else -np.asarray(normal)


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


__all__ = [
    "FIELD_NAMES",
    "Joint",
    "Output",
    "PROBE_AVERAGES",
    "Probe",
    "SECTIONS",
    "Scene",
    "Source",
    "TimeControl",
    "load_scene",
    "parse_scene",
]
