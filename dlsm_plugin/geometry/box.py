"""Domains that particles fill: a box here; gmsh volumes plug in through the same interface.

A domain answers ``contains(points) -> bool array`` and ``bounds`` ((3,) min, (3,) max corner);
named boundary faces give, for a point set, the distance to the face and its outward normal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dlsm_plugin.errors import SceneError

FACES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")


def face_axis_side(face: str) -> tuple[int, int]:
    """'ymax' -> (1, +1): the axis and the side (-1 min, +1 max) of a box face."""
    if face not in FACES:
        raise SceneError("face", face, f"known faces: {', '.join(FACES)}")
    return "xyz".index(face[0]), (1 if face.endswith("max") else -1)


@dataclass(frozen=True)
class Box:
    """Axis-aligned box [lo, hi] (m)."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self):
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)):
            raise SceneError("domain.box", [list(self.lo), list(self.hi)], "two finite 3-vectors [[x,y,z],[x,y,z]]")
        if np.any(hi <= lo):
            raise SceneError("domain.box", [list(self.lo), list(self.hi)], "need min < max on every axis")

    @property
    def bounds(self):
        return np.asarray(self.lo, float), np.asarray(self.hi, float)

    @property
    def size(self) -> np.ndarray:
        lo, hi = self.bounds
        return hi - lo

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        lo, hi = self.bounds
        p = np.asarray(points, float)
        return np.all((p >= lo - tol) & (p <= hi + tol), axis=-1)

    def face_distance(self, face: str, points: np.ndarray) -> np.ndarray:
        """Distance (m) from each point to the plane of ``face``, positive inside."""
        axis, side = face_axis_side(face)
        lo, hi = self.bounds
        p = np.asarray(points, float)[:, axis]
        return hi[axis] - p if side > 0 else p - lo[axis]

    def face_normal(self, face: str) -> np.ndarray:
        """Outward unit normal of ``face``."""
        axis, side = face_axis_side(face)
        n = np.zeros(3)
        n[axis] = side
        return n

    def face_area(self, face: str) -> float:
        axis, _ = face_axis_side(face)
        s = self.size
        return float(np.prod(np.delete(s, axis)))

    def surface_parts(self, face: str) -> list[str]:
        """A box face is one plane: ``[face]`` (as :meth:`GmshDomain.surface_parts` for surfaces)."""
        face_axis_side(face)
        return [face]


@dataclass(frozen=True)
class BoxPart:
    """The part of a box that particles fill, the rest being another discretisation (the FE cells
    of a coupled scene).

    The lattice sees the part (``bounds``, ``contains``) with its nodes on the box's lattice
    (origin: the box's min corner, :attr:`lattice_origin`); the named faces are the box's, of
    which the part may hold only a share (or none).

    Attributes:
        box: the scene's box (its faces carry the boundary conditions and the source).
        part: the particle domain inside it (``bounds``, ``contains(points, tol)``).
    """

    box: Box
    part: Any

    @property
    def bounds(self):
        return self.part.bounds

    @property
    def lattice_origin(self) -> np.ndarray:
        return np.asarray(self.box.lo, float)

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        return self.part.contains(points, tol=tol)

    def surface_parts(self, face: str) -> list[str]:
        return self.box.surface_parts(face)


__all__ = ["FACES", "face_axis_side", "Box", "BoxPart"]
