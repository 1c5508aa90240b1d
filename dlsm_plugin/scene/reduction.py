"""Model only what a scene needs: shrink a plane-wave scene to its smallest exact cross-section.

A plane wave entering normally through a face of a column whose sides are periodic is the same on
every lattice period across the column: the answer of a column k periods wide is that of one
period, to round-off. :func:`reduce_scene` detects such scenes (periodic sides, one material, the
source on the faces normal to the column, unbounded joints parallel to the source face, no field
output that would show the width, no scene section that forbids it, e.g. [fem]) and returns the
one-period scene, with probe points moved into it by the period.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dlsm_plugin import registry
from dlsm_plugin.geometry.box import Box
from dlsm_plugin.lattice.cubic import lattice_period, rotation_z


def _min_period(size: float, axis: int, d: float, rot: np.ndarray) -> float | None:
    """The shortest lattice period along ``axis`` dividing ``size``, or None."""
    p = lattice_period(size, axis, d, rot, "domain.box")
    g = int(np.gcd.reduce(np.abs(p[p != 0]))) if np.any(p) else 0
    return size / g if g > 1 else None


def _sections_reducible(scene) -> bool:
    """Whether every section of the scene allows the reduction (a section's ``reducible``, default true)."""
    return all(
        getattr(registry.get(registry.SCENE_SECTIONS, name, name), "reducible", True)
        for name in (getattr(scene, "sections", None) or {})
    )


def reduce_scene(scene):
    """Return (scene, info): the one-period scene and how much smaller it is, or the scene unchanged."""
    info = {"reduced": False, "factor": 1.0}
    if scene.source is None or getattr(scene, "geometry", None) is not None or not _sections_reducible(scene):
        return scene, info
    if getattr(scene, "materials", None) or scene.output.fields_every or scene.jitter:
        return scene, info
    axis = "xyz".index(scene.source.face[0])
    normal = np.eye(3)[axis]
    for j in scene.joints:
        if j.polygon is not None or abs(abs(np.dot(j.normal, normal)) - 1.0) > 1e-12:
            return scene, info
    lo, hi = (np.array(v, float) for v in scene.domain.bounds)
    new_hi = hi.copy()
    rot = rotation_z(scene.rotation_deg)
    for a in range(3):
        if a == axis:
            continue
        if scene.boundaries[f"{'xyz'[a]}min"] != "periodic":
            return scene, info
        period = _min_period(hi[a] - lo[a], a, scene.diameter, rot)
        if period is not None:
            new_hi[a] = lo[a] + period
    if np.allclose(new_hi, hi):
        return scene, info
    size = new_hi - lo
    probes = tuple(
        replace(
            p,
            point=tuple(
                float(c)
                for c in lo
                + np.where(np.arange(3) == axis, np.asarray(p.point) - lo, np.mod(np.asarray(p.point) - lo, size))
            ),
        )
        for p in scene.probes
    )
    factor = float(np.prod((hi - lo) / size))
    reduced = replace(scene, domain=Box(tuple(lo), tuple(new_hi)), probes=probes)
    return reduced, {"reduced": True, "factor": factor, "box": [lo.tolist(), new_hi.tolist()]}


__all__ = ["reduce_scene"]
