"""Geometry from a gmsh model: physical volumes are filled with particles, physical surfaces carry
boundary conditions, the source and joints.

A scene names the model in ``[geometry]``::

    [geometry]
    gmsh = "specimen.geo"                 # a .geo script (meshed here) or a .msh file
    # builder = "specimen.py:build"       # or a Python function that builds the model with the gmsh API
    # parameters = { length = 0.1 }       # keyword arguments for the builder
    mesh_size = 0.004                     # optional: Mesh.MeshSizeMax [m] when meshing here

The physical groups carry the meaning (names as in ``Physical Volume("rock") = {...}``):

* physical volumes (dim 3): filled with particles; ``[materials.<volume name>]`` gives each its
  material (``[material]`` is the default for the others);
* physical surfaces (dim 2): ``[boundaries] <name> = "viscous"``, ``[source] surface = "<name>"``,
  ``[[joints]] surface = "<name>"`` (a planar surface; finite joints cut only the bonds that cross
  their triangles).

The tetrahedral mesh only answers geometric questions: which volume holds a point (a vectorised
barycentric test over the tets of a bucket grid, :func:`_locate`), and how far a point is from a
named surface (exact point-triangle distances, :func:`_nearest_triangle`). The lattice needs
nothing but :attr:`GmshDomain.bounds` and :meth:`GmshDomain.contains`.

gmsh itself is imported only inside :func:`load_gmsh_model` (optional dependency).

Boundary conditions on surfaces (``apply_surface_boundary``): a surface's layer is every particle
within d/2 of its triangles; the surface's real area is shared over the layer in proportion to the
particles' tributary volumes (as :func:`dlsm_plugin.boundaries.faces.face_layer` does for box faces) and
each particle takes the outward normal n of its nearest triangle. A viscous surface gives every
layer particle the 3x3 dashpot

    C_i = A_i (rho Cp n n^T + rho Cs (I - n n^T)).

The integrator takes a diagonal dashpot only: the diagonal of C_i goes there (treated implicitly,
averaged over the half steps, as for box faces), and the off-diagonal rest C_off is applied
explicitly as the force -C_off v[n] with v[n] extrapolated from the two previous half steps,
(3 v[n-1/2] - v[n-3/2]) / 2 (:class:`OffDiagonalDashpot`, a small numba kernel hooked into
``ParticleRegion.force_terms``). The split is second order in dt (the plain lagged v[n-1/2] would
be first order: 1.6 % against 0.9 % at lambda = 15 d) and stable because C_off is bounded by the
diagonal part (|C_off| dt / m ~ (Cp - Cs) dt / d < 1 at the Courant limit). A block rotated 30 deg
with its lattice, every x/y face inclined, reproduces the aligned block's probe histories to 0.5 %
at lambda = 30 d (tests/test_gmsh.py). On an axis-aligned face C_off vanishes and the result is
exactly the box-face dashpot. Rotating the dofs of surface particles into the face frame would
make it exact but needs a per-particle frame in the integrator, which is shared by all regions.
"""

from __future__ import annotations

import difflib
import hashlib
import importlib.util
import itertools
import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit, prange

from dlsm_plugin.errors import SceneError

log = logging.getLogger(__name__)

# ----------------------------------------------------------------------------------------------
# Kernels (plain arrays in, no checks)
# ----------------------------------------------------------------------------------------------


@njit(cache=True)
def _bucket(lo, inv_h, shape, bb_lo, bb_hi):
    """CSR of the items (boxes bb_lo..bb_hi) overlapping each cell of a uniform grid."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    m = bb_lo.shape[0]
    counts = np.zeros(nx * ny * nz + 1, np.int64)
    for pass_ in range(2):
        if pass_ == 1:
            for c in range(1, counts.shape[0]):
                counts[c] += counts[c - 1]
            items = np.empty(counts[-1], np.int64)
            fill = counts[:-1].copy()
        for e in range(m):
            i0 = min(max(int((bb_lo[e, 0] - lo[0]) * inv_h), 0), nx - 1)
            i1 = min(max(int((bb_hi[e, 0] - lo[0]) * inv_h), 0), nx - 1)
            j0 = min(max(int((bb_lo[e, 1] - lo[1]) * inv_h), 0), ny - 1)
            j1 = min(max(int((bb_hi[e, 1] - lo[1]) * inv_h), 0), ny - 1)
            k0 = min(max(int((bb_lo[e, 2] - lo[2]) * inv_h), 0), nz - 1)
            k1 = min(max(int((bb_hi[e, 2] - lo[2]) * inv_h), 0), nz - 1)
            for i in range(i0, i1 + 1):
                for j in range(j0, j1 + 1):
                    for k in range(k0, k1 + 1):
                        c = (i * ny + j) * nz + k
                        if pass_ == 0:
                            counts[c + 1] += 1
                        else:
                            items[fill[c]] = e
                            fill[c] += 1
    return counts, items


@njit(parallel=True, cache=True)
def _locate(points, lo, inv_h, shape, indptr, items, v0, Tinv, gradn, tet_group, tol, out):
    """out[p] = group of the tet that holds point p best (largest min face distance), or -1.

    For a tet, lambda_k / |grad lambda_k| is the signed distance to the plane of face k; the
    point is inside when the smallest of the four is >= -tol.
    """
    nx, ny, nz = shape[0], shape[1], shape[2]
    for p in prange(points.shape[0]):
        x0 = points[p, 0]
        x1 = points[p, 1]
        x2 = points[p, 2]
        i = int(np.floor((x0 - lo[0]) * inv_h))
        j = int(np.floor((x1 - lo[1]) * inv_h))
        k = int(np.floor((x2 - lo[2]) * inv_h))
        out[p] = -1
        if i < 0 or j < 0 or k < 0 or i >= nx or j >= ny or k >= nz:
            continue
        c = (i * ny + j) * nz + k
        best = -1e300
        gid = -1
        for q in range(indptr[c], indptr[c + 1]):
            e = items[q]
            d0 = x0 - v0[e, 0]
            d1 = x1 - v0[e, 1]
            d2 = x2 - v0[e, 2]
            l1 = Tinv[e, 0, 0] * d0 + Tinv[e, 0, 1] * d1 + Tinv[e, 0, 2] * d2
            l2 = Tinv[e, 1, 0] * d0 + Tinv[e, 1, 1] * d1 + Tinv[e, 1, 2] * d2
            l3 = Tinv[e, 2, 0] * d0 + Tinv[e, 2, 1] * d1 + Tinv[e, 2, 2] * d2
            l0 = 1.0 - l1 - l2 - l3
            s = min(min(l0 * gradn[e, 0], l1 * gradn[e, 1]), min(l2 * gradn[e, 2], l3 * gradn[e, 3]))
            if s > best:
                best = s
                gid = tet_group[e]
        if best >= -tol:
            out[p] = gid


@njit(cache=True)
def _closest_on_triangle(px, py, pz, a, b, c):
    """Closest point to p on triangle abc (Ericson, Real-Time Collision Detection 5.1.5)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        return a[0], a[1], a[2]
    bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
    d3 = abx * bpx + aby * bpy + abz * bpz
    d4 = acx * bpx + acy * bpy + acz * bpz
    if d3 >= 0.0 and d4 <= d3:
        return b[0], b[1], b[2]
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        return a[0] + v * abx, a[1] + v * aby, a[2] + v * abz
    cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
    d5 = abx * cpx + aby * cpy + abz * cpz
    d6 = acx * cpx + acy * cpy + acz * cpz
    if d6 >= 0.0 and d5 <= d6:
        return c[0], c[1], c[2]
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        return a[0] + w * acx, a[1] + w * acy, a[2] + w * acz
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        return b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])
    denom = 1.0 / (va + vb + vc)
    v = vb * denom
    w = vc * denom
    return a[0] + abx * v + acx * w, a[1] + aby * v + acy * w, a[2] + abz * v + acz * w


@njit(parallel=True, cache=True)
def _nearest_triangle(points, lo, inv_h, shape, indptr, items, tri, out_d, out_t):
    """Distance from each point to the nearest bucketed triangle (inf / -1 when none is listed)."""
    nx, ny, nz = shape[0], shape[1], shape[2]
    for p in prange(points.shape[0]):
        x0 = points[p, 0]
        x1 = points[p, 1]
        x2 = points[p, 2]
        out_d[p] = np.inf
        out_t[p] = -1
        i = int(np.floor((x0 - lo[0]) * inv_h))
        j = int(np.floor((x1 - lo[1]) * inv_h))
        k = int(np.floor((x2 - lo[2]) * inv_h))
        if i < 0 or j < 0 or k < 0 or i >= nx or j >= ny or k >= nz:
            continue
        c = (i * ny + j) * nz + k
        for q in range(indptr[c], indptr[c + 1]):
            e = items[q]
            qx, qy, qz = _closest_on_triangle(x0, x1, x2, tri[e, 0], tri[e, 1], tri[e, 2])
            dd = (qx - x0) ** 2 + (qy - x1) ** 2 + (qz - x2) ** 2
            if dd < out_d[p]:
                out_d[p] = dd
                out_t[p] = e
        if out_t[p] >= 0:
            out_d[p] = np.sqrt(out_d[p])


@njit(cache=True)
def _off_diagonal_dashpot(particles, C, v, v_prev, f):
    """f_i -= C_i (3 v_i - v_prev_i) / 2 for the explicit off-diagonal dashpot blocks C (k, 3, 3).

    ``v`` is the flat v[n-1/2]; ``v_prev`` (k, 3) holds v[n-3/2] of the listed particles, so
    (3 v[n-1/2] - v[n-3/2]) / 2 is v[n] to second order.
    """
    for q in range(particles.shape[0]):
        i = particles[q]
        for a in range(3):
            s = 0.0
            for b in range(3):
                s += C[q, a, b] * (1.5 * v[3 * i + b] - 0.5 * v_prev[q, b])
            f[3 * i + a] -= s


# ----------------------------------------------------------------------------------------------
# The model: nodes, tets per physical volume, triangles per physical surface
# ----------------------------------------------------------------------------------------------


@dataclass
class GmshModel:
    """Plain arrays read from gmsh (SI units assumed: the model is in metres)."""

    nodes: np.ndarray                                   # (N, 3)
    volumes: dict[str, np.ndarray]                      # name -> (k, 4) node indices
    surfaces: dict[str, np.ndarray]                     # name -> (k, 3) node indices
    source: str = ""                                    # what it was read from
    surface_blocks: dict = field(default_factory=dict)  # name -> [(k_i, 3), ...] per geometric entity


class _Grid:
    """Uniform bucket grid over a box for items with bounding boxes."""

    def __init__(self, lo, hi, h, bb_lo, bb_hi):
        self.lo = np.asarray(lo, float) - 1e-9 * max(h, 1e-300)
        self.h = float(h)
        self.inv_h = 1.0 / self.h
        span = np.asarray(hi, float) - self.lo
        self.shape = np.maximum(np.ceil(span * self.inv_h).astype(np.int64) + 1, 1)
        self.indptr, self.items = _bucket(self.lo, self.inv_h, self.shape, np.ascontiguousarray(bb_lo),
                                          np.ascontiguousarray(bb_hi))


def _grid_size(lo, hi, n_items: int, typical: float) -> float:
    """A bucket edge near the typical item size, limited to about 4 cells per item overall."""
    span = np.maximum(np.asarray(hi) - np.asarray(lo), 1e-300)
    h_min = (np.prod(span) / max(4 * n_items, 1)) ** (1 / 3)
    return float(max(typical, h_min, 1e-12 * span.max()))


class GmshDomain:
    """Physical volumes and surfaces of a gmsh model, with the lattice's domain interface.

    Attributes:
        volume_names: physical volume names, in the order of :meth:`locate`'s indices.
        surface_names: physical surface names.
    """

    def __init__(self, model: GmshModel):
        self.model = model
        self.nodes = np.ascontiguousarray(model.nodes, dtype=float)
        self.volume_names = list(model.volumes)
        self.surface_names = list(model.surfaces)
        tets = [model.volumes[n] for n in self.volume_names]
        self._tets = np.concatenate(tets).astype(np.int64) if tets else np.zeros((0, 4), np.int64)
        self._tet_group = np.concatenate([np.full(len(t), k, np.int32) for k, t in enumerate(tets)]) \
            if tets else np.zeros(0, np.int32)
        used = self.nodes[np.unique(self._tets)] if self._tets.size else self.nodes
        self._lo, self._hi = used.min(axis=0), used.max(axis=0)
        V = self.nodes[self._tets]                              # (m, 4, 3)
        T = np.stack([V[:, 1] - V[:, 0], V[:, 2] - V[:, 0], V[:, 3] - V[:, 0]], axis=2)  # columns
        det = np.linalg.det(T) if len(T) else np.zeros(0)
        self._tet_volume = np.abs(det) / 6.0
        ok = np.abs(det) > 1e-300
        Tinv = np.zeros_like(T)
        Tinv[ok] = np.linalg.inv(T[ok])
        g = np.concatenate([-Tinv.sum(axis=1, keepdims=True), Tinv], axis=1)    # (m, 4, 3) grad lambda
        gn = np.linalg.norm(g, axis=2)
        self._gradn = np.where(gn > 0, 1.0 / np.maximum(gn, 1e-300), 0.0)        # face distance per lambda
        self._v0 = np.ascontiguousarray(V[:, 0]) if len(V) else np.zeros((0, 3))
        self._Tinv = np.ascontiguousarray(Tinv)
        if len(V):
            typical = 0.5 * float(np.median(np.ptp(V, axis=1).max(axis=1)))
            h = _grid_size(self._lo, self._hi, len(V), typical)
            self._grid = _Grid(self._lo, self._hi, h, V.min(axis=1), V.max(axis=1))
        else:
            self._grid = None
        self._scale = float(np.linalg.norm(self._hi - self._lo))
        self._surface_cache: dict = {}

    # --- the lattice's domain interface ---------------------------------------------------
    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self._lo.copy(), self._hi.copy()

    def locate(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """(n,) index into :attr:`volume_names` of the volume holding each point, -1 outside."""
        p = np.ascontiguousarray(np.asarray(points, float).reshape(-1, 3))
        out = np.full(p.shape[0], -1, np.int32)
        if self._grid is None or p.shape[0] == 0:
            return out
        g = self._grid
        _locate(p, g.lo, g.inv_h, g.shape, g.indptr, g.items, self._v0, self._Tinv, self._gradn,
                self._tet_group, float(tol) + 1e-12 * self._scale, out)
        return out

    def contains(self, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
        return self.locate(points, tol) >= 0

    # --- volumes ---------------------------------------------------------------------------
    def volume_of(self, name: str) -> float:
        return float(self._tet_volume[self._tet_group == self.volume_names.index(name)].sum())

    @property
    def volume(self) -> float:
        return float(self._tet_volume.sum())

    # --- surfaces --------------------------------------------------------------------------
    def triangles(self, name: str) -> np.ndarray:
        """(k, 3, 3) vertex coordinates of a physical surface's (or surface part's) triangles."""
        conn = self.model.surfaces[name] if name in self.model.surfaces else self._parts[name]
        return self.nodes[conn]

    def surface_parts(self, name: str) -> list[str]:
        """The surface split into its planes (coplanar gmsh entities merged) and one curved rest.

        Boundary conditions are applied per part, so the faces of a group such as "sides" behave
        like separate box faces (an edge particle gets the dashpot or roller of both).
        """
        if not hasattr(self, "_parts"):
            self._parts, self._part_names = {}, {}
        if name in self._part_names:
            return self._part_names[name]
        blocks = self.model.surface_blocks.get(name) or [self.model.surfaces[name]]
        planes, curved = [], []
        for b in blocks:
            pts = self.nodes[np.unique(b)]
            c = pts.mean(axis=0)
            n = np.linalg.svd(pts - c, full_matrices=False)[2][-1]
            ext = float(np.ptp(pts, axis=0).max())
            if ext == 0 or np.abs((pts - c) @ n).max() > 1e-6 * ext:
                curved.append(b)
                continue
            n = n if n[int(np.argmax(np.abs(n)))] > 0 else -n
            for p in planes:
                if abs(abs(p[1] @ n) - 1) < 1e-9 and abs((c - p[0]) @ n) < 1e-6 * max(ext, self._scale * 1e-3):
                    p[2].append(b)
                    break
            else:
                planes.append((c, n, [b]))
        groups = [np.concatenate(p[2]) for p in planes] + ([np.concatenate(curved)] if curved else [])
        if len(groups) == 1:
            names = [name]
        else:
            names = [f"{name}#{k}" for k in range(len(groups))]
            for k, g in zip(names, groups):
                self._parts[k] = g
        self._part_names[name] = names
        return names

    def surface_area(self, name: str) -> float:
        t = self.triangles(name)
        return float(0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum())

    def surface_plane(self, name: str, rtol: float = 1e-6) -> tuple[np.ndarray, np.ndarray] | None:
        """(point, unit normal) of a planar surface (least-squares plane), None if not planar."""
        pts = self.nodes[np.unique(self.model.surfaces[name])]
        c = pts.mean(axis=0)
        _, s, vt = np.linalg.svd(pts - c, full_matrices=False)
        n = vt[-1]
        extent = float(np.ptp(pts, axis=0).max())
        if extent == 0 or np.abs((pts - c) @ n).max() > rtol * extent:
            return None
        k = int(np.argmax(np.abs(n)))
        return c, (n if n[k] > 0 else -n)

    def _surface_data(self, name: str) -> dict:
        """Triangles, their outward normals and whether each lies on the boundary of the volumes."""
        if name in self._surface_cache:
            return self._surface_cache[name]
        t = self.triangles(name)
        nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        area2 = np.linalg.norm(nrm, axis=1)
        nrm = nrm / np.maximum(area2, 1e-300)[:, None]
        cen = t.mean(axis=1)
        size = np.sqrt(np.maximum(area2, 1e-300))
        delta = (0.05 * size)[:, None]
        plus = self.contains(cen + delta * nrm)
        minus = self.contains(cen - delta * nrm)
        flip = plus & ~minus               # inside lies along +n: the outward normal is -n
        nrm[flip] *= -1.0
        data = {"tri": np.ascontiguousarray(t), "normal": nrm, "on_boundary": plus != minus,
                "area": 0.5 * area2}
        self._surface_cache[name] = data
        return data

    def on_boundary_fraction(self, name: str) -> float:
        """Area fraction of a surface that has the volumes on one side only (an outer face)."""
        d = self._surface_data(name)
        return float(d["area"][d["on_boundary"]].sum() / max(d["area"].sum(), 1e-300))

    def surface_distance(self, name: str, points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
        """Distance (m) from each point to the surface and the outward normal of the nearest triangle.

        Only distances up to ``radius`` are exact; farther points get ``inf`` and a zero normal.
        """
        data = self._surface_data(name)
        tri = data["tri"]
        p = np.ascontiguousarray(np.asarray(points, float).reshape(-1, 3))
        lo = tri.min(axis=(0, 1)) - radius
        hi = tri.max(axis=(0, 1)) + radius
        typical = 0.5 * float(np.median(np.ptp(tri, axis=1).max(axis=1))) + radius
        grid = _Grid(lo, hi, _grid_size(lo, hi, len(tri), typical), tri.min(axis=1) - radius,
                     tri.max(axis=1) + radius)
        dist = np.full(p.shape[0], np.inf)
        tid = np.full(p.shape[0], -1, np.int64)
        _nearest_triangle(p, grid.lo, grid.inv_h, grid.shape, grid.indptr, grid.items, tri, dist, tid)
        dist[dist > radius] = np.inf
        normal = np.zeros_like(p)
        hit = np.isfinite(dist)
        normal[hit] = data["normal"][tid[hit]]
        return dist, normal

    def segments_cross(self, name: str, a: np.ndarray, b: np.ndarray, point: np.ndarray,
                       normal: np.ndarray, tol: float = 0.0) -> np.ndarray:
        """Which segments a-b cross the planar surface ``name`` (through its triangles, not the plane).

        A segment crosses when its ends lie on opposite sides of the plane (an end within ``tol``
        of the plane counts as on it, and on the plane as the + side, as for plane joints) and the
        crossing point lies in a triangle.
        """
        sa = (a - point) @ normal
        sb = (b - point) @ normal
        sa[np.abs(sa) <= tol] = 0.0
        sb[np.abs(sb) <= tol] = 0.0
        cut = np.flatnonzero((sa >= 0) != (sb >= 0))
        hit = np.zeros(len(a), bool)
        if cut.size == 0:
            return hit
        t = sa[cut] / (sa[cut] - sb[cut])
        xs = a[cut] + t[:, None] * (b[cut] - a[cut])
        tri = self.triangles(name)
        tol = 1e-9 * float(np.ptp(tri.reshape(-1, 3), axis=0).max())
        dist, _ = self.surface_distance(name, xs, radius=max(tol, 1e-300))
        hit[cut[dist <= tol]] = True
        return hit


# ----------------------------------------------------------------------------------------------
# Loading (.geo, .msh, Python builder), cached per file version
# ----------------------------------------------------------------------------------------------

_CACHE: dict = {}
_TET_TYPES = {4: 4, 11: 4, 29: 4, 30: 4}       # gmsh element type -> corner nodes used
_TRI_TYPES = {2: 3, 9: 3, 20: 3, 21: 3}


def resolve_path(spec: str, base_dir: Path, key: str) -> Path:
    """A file relative to the scene's folder (then to the working folder)."""
    if not isinstance(spec, str) or not spec:
        raise SceneError(key, spec, "must be a file name (string)")
    for base in (Path(base_dir), Path.cwd()):
        p = (base / spec).resolve()
        if p.is_file():
            return p
    raise SceneError(key, spec, f"no such file (looked in {Path(base_dir).resolve()} and {Path.cwd()})")


def load_gmsh_model(gmsh_file: str | None = None, builder: str | None = None, base_dir: Path | str = ".",
                    mesh_size: float | None = None, parameters: dict | None = None) -> GmshModel:
    """Read a gmsh model (``.geo`` meshed here, ``.msh``) or build one with ``"file.py:function"``.

    The builder is called as ``function(**parameters)`` with gmsh initialised and an empty model;
    it creates the geometry and the physical groups, and may mesh it (else it is meshed here).

    Raises :class:`SceneError` naming ``geometry.gmsh`` / ``geometry.builder`` when the file is
    missing or gmsh cannot read it, and when the model has no physical volume.
    """
    base_dir = Path(base_dir)
    if (gmsh_file is None) == (builder is None):
        raise SceneError("geometry", {"gmsh": gmsh_file, "builder": builder}, "give exactly one of gmsh or builder")
    if gmsh_file is not None:
        key = "geometry.gmsh"
        path = resolve_path(gmsh_file, base_dir, key)
        if path.suffix.lower() not in (".geo", ".msh"):
            raise SceneError(key, gmsh_file, "must be a .geo or .msh file")
        func = None
    else:
        key = "geometry.builder"
        if not isinstance(builder, str) or ":" not in builder:
            raise SceneError(key, builder, "must be 'file.py:function'")
        fname, func = builder.rsplit(":", 1)
        path = resolve_path(fname, base_dir, key)
        if path.suffix != ".py" or not func.isidentifier():
            raise SceneError(key, builder, "must be 'file.py:function'")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    import json

    cache_key = (str(path), digest, func, mesh_size, json.dumps(parameters or {}, sort_keys=True, default=str))
    if cache_key in _CACHE:
        return _CACHE[cache_key]
    try:
        import gmsh
    except ImportError:  # pragma: no cover - optional dependency
        raise SceneError(key, str(path), "needs the gmsh Python package (pip install dlsm-plugin[gmsh])") from None
    started = not gmsh.isInitialized()
    if started:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("dlsm")
        if mesh_size is not None:
            gmsh.option.setNumber("Mesh.MeshSizeMax", float(mesh_size))
        if func is None:
            try:
                gmsh.open(str(path))
            except Exception as exc:
                raise SceneError(key, gmsh_file, f"gmsh could not read it ({exc})") from None
        else:
            _run_builder(path, func, builder, key, parameters or {})
        if gmsh.model.getDimension() < 3 and not gmsh.model.getEntities(3):
            raise SceneError(key, gmsh_file or builder, "the model has no volume (dimension 3 entity)")
        if not _has_elements(gmsh, 3):
            if mesh_size is not None:
                b = np.array(gmsh.model.getBoundingBox(-1, -1), float)
                n_est = float(np.prod(np.maximum(b[3:] - b[:3], mesh_size))) / mesh_size**3 * 6.0
                if n_est > 2e7:
                    raise SceneError("geometry.mesh_size", mesh_size, f"would make about {n_est:.2g} tetrahedra "
                                     f"for a model of {np.round(b[3:] - b[:3], 6).tolist()} m; use a larger size")
            try:
                gmsh.model.mesh.generate(3)
            except Exception as exc:
                raise SceneError(key, gmsh_file or builder, f"gmsh could not mesh it ({exc})") from None
        model = _extract(gmsh, str(path))
    finally:
        if started:
            gmsh.finalize()
    if not model.volumes:
        raise SceneError(key, gmsh_file or builder, "defines no physical volume (Physical Volume(\"name\") = {...})")
    _CACHE[cache_key] = model
    return model


def _run_builder(path: Path, func: str, spec: str, key: str, parameters: dict) -> None:
    name = f"_dlsm_builder_{hashlib.sha1(str(path).encode()).hexdigest()[:12]}"
    modspec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(modspec)
    sys.modules[name] = module
    try:
        modspec.loader.exec_module(module)
        fn = getattr(module, func, None)
        if fn is None or not callable(fn):
            raise SceneError(key, spec, f"{path.name} has no function '{func}'")
        fn(**parameters)
    except SceneError:
        raise
    except Exception as exc:
        raise SceneError(key, spec, f"the builder raised {type(exc).__name__}: {exc}") from None
    finally:
        sys.modules.pop(name, None)
    import gmsh

    gmsh.model.occ.synchronize()
    gmsh.model.geo.synchronize()


def _has_elements(gmsh, dim: int) -> bool:
    for _, tag in gmsh.model.getEntities(dim):
        types, _, _ = gmsh.model.mesh.getElements(dim, tag)
        if len(types):
            return True
    return False


def _extract(gmsh, source: str) -> GmshModel:
    tags, coords, _ = gmsh.model.mesh.getNodes()
    tags = np.asarray(tags, np.int64)
    nodes = np.asarray(coords, float).reshape(-1, 3)
    index = np.full(int(tags.max()) + 1 if tags.size else 1, -1, np.int64)
    index[tags] = np.arange(tags.size)
    volumes: dict[str, np.ndarray] = {}
    surfaces: dict[str, np.ndarray] = {}
    surface_blocks: dict[str, list] = {}
    for dim, ptag in gmsh.model.getPhysicalGroups():
        if dim not in (2, 3):
            continue
        name = gmsh.model.getPhysicalName(dim, ptag) or str(ptag)
        table = _TET_TYPES if dim == 3 else _TRI_TYPES
        blocks = []
        for ent in gmsh.model.getEntitiesForPhysicalGroup(dim, ptag):
            types, _, enodes = gmsh.model.mesh.getElements(dim, int(ent))
            ent_blocks = []
            for etype, en in zip(types, enodes):
                etype = int(etype)
                if etype not in table:
                    continue
                nper = gmsh.model.mesh.getElementProperties(etype)[3]
                conn = np.asarray(en, np.int64).reshape(-1, nper)[:, :table[etype]]
                ent_blocks.append(index[conn])
            if ent_blocks:
                blocks.append(np.concatenate(ent_blocks))
                if dim == 2:
                    surface_blocks.setdefault(name, []).append(blocks[-1])
        arr = np.concatenate(blocks) if blocks else np.zeros((0, 4 if dim == 3 else 3), np.int64)
        target = volumes if dim == 3 else surfaces
        target[name] = np.concatenate([target[name], arr]) if name in target else arr
    return GmshModel(nodes=nodes, volumes=volumes, surfaces=surfaces, source=source, surface_blocks=surface_blocks)


def load_domain(table: dict, base_dir: Path | str = ".") -> GmshDomain:
    """The ``[geometry]`` table of a scene -> :class:`GmshDomain` (validated)."""
    mesh_size = table.get("mesh_size")
    if mesh_size is not None:
        from dlsm_plugin.errors import require_range

        mesh_size = require_range("geometry.mesh_size", mesh_size, 0.0, None)
    params = table.get("parameters", {})
    if not isinstance(params, dict):
        raise SceneError("geometry.parameters", params, "must be a table of keyword arguments for the builder")
    if params and "builder" not in table:
        raise SceneError("geometry.parameters", params, "are arguments for a builder; a gmsh file takes none")
    model = load_gmsh_model(table.get("gmsh"), table.get("builder"), base_dir, mesh_size, params)
    key = "geometry.gmsh" if "gmsh" in table else "geometry.builder"
    for name, tets in model.volumes.items():
        if len(tets) == 0:
            raise SceneError(key, table.get("gmsh") or table.get("builder"),
                             f"physical volume '{name}' is empty (no tetrahedra)")
    return GmshDomain(model)


def check_name(domain: GmshDomain, key: str, name, kind: str, value=None, as_key: bool = False) -> str:
    """A physical surface/volume name that exists, or a SceneError suggesting the nearest.

    ``as_key``: the name is the last part of ``key`` (``boundaries.<name> = value``).
    """
    names = domain.surface_names if kind == "surface" else domain.volume_names
    if not isinstance(name, str) or name not in names:
        near = difflib.get_close_matches(str(name), names, n=1)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        what = f"no physical {kind} '{name}'" if as_key else f"no physical {kind} of this name"
        raise SceneError(key, value if as_key else name, f"the gmsh model has {what}{hint} "
                                                         f"(known: {', '.join(names) or 'none'})")
    return name


# ----------------------------------------------------------------------------------------------
# Lattice helpers for gmsh volumes
# ----------------------------------------------------------------------------------------------


def cell_density(domain: GmshDomain, positions: np.ndarray, d: float, rotation: np.ndarray,
                 rho_of_volume: np.ndarray, rho_particle: np.ndarray, subsamples: int = 4) -> np.ndarray:
    """Density of each particle's cell averaged over the volumes it overlaps (interface cells)."""
    corners = np.array(list(itertools.product((-0.5, 0.5), repeat=3))) * d @ rotation.T
    ids = np.stack([domain.locate(positions + c) for c in corners], axis=1)
    mixed = np.flatnonzero(np.any(ids != ids[:, :1], axis=1) | np.any(ids < 0, axis=1))
    rho = rho_particle.astype(float).copy()
    if mixed.size == 0:
        return rho
    s = (np.arange(subsamples) + 0.5) / subsamples - 0.5
    sub = np.array(list(itertools.product(s, s, s))) * d @ rotation.T
    for start in range(0, mixed.size, 16384):
        idx = mixed[start:start + 16384]
        loc = domain.locate((positions[idx, None, :] + sub[None]).reshape(-1, 3)).reshape(len(idx), -1)
        inside = loc >= 0
        r = np.where(inside, rho_of_volume[np.maximum(loc, 0)], 0.0)
        cnt = inside.sum(axis=1)
        ok = cnt > 0
        rho[idx[ok]] = r[ok].sum(axis=1) / cnt[ok]
    return rho


def prune_lattice(lattice):
    """Drop particles whose bonds do not span 3D (no strain fit), e.g. a node in a sharp corner.

    Returns the lattice itself when nothing is dropped, else a new one (ids renumbered).
    """
    from dlsm_plugin.lattice.cubic import Lattice, fit_matrices

    lat = lattice
    for _ in range(10):
        rows = lat.rows()
        det = np.linalg.det(fit_matrices(lat.positions, rows, lat.neighbours, lat.n_particles))
        bad = det <= 1e-9 * lat.diameter**6
        if not bad.any():
            return lat
        keep = np.flatnonzero(~bad)
        new_id = np.full(lat.n_particles, -1, np.int64)
        new_id[keep] = np.arange(keep.size)
        ok = ~bad[rows] & ~bad[lat.neighbours]
        r, c = new_id[rows[ok]], new_id[lat.neighbours[ok]]
        counts = np.bincount(r, minlength=keep.size)
        indptr = np.zeros(keep.size + 1, np.int64)
        np.cumsum(counts, out=indptr[1:])
        log.info("dropped %d particles without a 3D bond star", int(bad.sum()))
        lat = Lattice(positions=lat.positions[keep], volume=lat.volume[keep], grid_index=lat.grid_index[keep],
                      indptr=indptr, neighbours=c, bond_weight=lat.bond_weight[ok], diameter=lat.diameter,
                      rotation=lat.rotation, global_id=lat.global_id[keep])
    return lat


# ----------------------------------------------------------------------------------------------
# Boundary conditions and sources on named surfaces
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SurfaceLayer:
    """Particles within d/2 of a surface, their tributary areas and outward unit normals."""

    particles: np.ndarray     # (k,) int64
    area: np.ndarray          # (k,) m^2, summing to the surface area
    normals: np.ndarray       # (k, 3)
    name: str = ""

    @property
    def normal(self) -> np.ndarray:
        """The mean outward normal (the normal of a planar surface)."""
        n = self.normals.mean(axis=0)
        return n / np.linalg.norm(n)

    def is_planar(self, tol: float = 1e-6) -> bool:
        return bool(np.all(self.normals @ self.normal > 1.0 - tol))


def surface_layer(region, domain: GmshDomain, name: str, key: str) -> SurfaceLayer:
    d = region.lattice.diameter
    dist, nrm = domain.surface_distance(name, region.X, radius=0.5 * d)
    idx = np.flatnonzero(dist < 0.5 * d * (1.0 - 1e-9))
    if idx.size == 0:
        raise SceneError(key, name, f"no particle lies within d/2 = {0.5 * d:g} m of this surface")
    vol = region.lattice.volume[idx]
    area = domain.surface_area(name) * vol / vol.sum()
    return SurfaceLayer(idx, area, nrm[idx], name)


@dataclass
class OffDiagonalDashpot:
    """Explicit force -C_off v[n] of the off-diagonal dashpot blocks (see the module docstring).

    v[n] is extrapolated from the two previous half steps, (3 v[n-1/2] - v[n-3/2]) / 2, second
    order like the scheme. Registered in ``region.force_terms``; :meth:`bind` gives it the
    integrator's velocity array. Its one piece of state, v[n-3/2] of its particles, goes into
    checkpoints through :meth:`state` / :meth:`load_state`. Calls at the same ``t`` are idempotent.
    """

    particles: np.ndarray          # (k,) int64
    C: np.ndarray                  # (k, 3, 3) off-diagonal parts, zero diagonal
    v: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self):
        self._v_prev = np.zeros((len(self.particles), 3))
        self._v_last = np.zeros((len(self.particles), 3))
        self._t_last = None

    def bind(self, integrator) -> None:
        self.v = integrator.v

    def __call__(self, t: float, f: np.ndarray) -> None:
        if self.v is None:
            return
        if t != self._t_last:
            if self._t_last is not None:
                self._v_prev[:] = self._v_last
            self._v_last[:] = self.v.reshape(-1, 3)[self.particles]
            self._t_last = t
        _off_diagonal_dashpot(self.particles, self.C, self.v, self._v_prev, f)

    def state(self) -> dict:
        return {"v_prev": self._v_prev.copy(), "v_last": self._v_last.copy(),
                "t_last": np.float64(np.nan if self._t_last is None else self._t_last)}

    def load_state(self, state: dict) -> None:
        self._v_prev[:] = state["v_prev"]
        self._v_last[:] = state["v_last"]
        t = float(state["t_last"])
        self._t_last = None if np.isnan(t) else t


def dashpot_blocks(layer: SurfaceLayer, Z: np.ndarray, Zs: np.ndarray) -> np.ndarray:
    """(k, 3, 3) C_i = A_i (Z n n^T + Zs (I - n n^T))."""
    n = layer.normals
    nn = n[:, :, None] * n[:, None, :]
    return layer.area[:, None, None] * (Z[:, None, None] * nn + Zs[:, None, None] * (np.eye(3) - nn))


def apply_surface_boundary(region, layer: SurfaceLayer, kind: str, key: str) -> None:
    """free | viscous (3x3 blocks) | roller (axis-aligned planar) | fixed | fixed-<components>."""
    from dlsm_plugin.boundaries.faces import BOUNDARY_KINDS, COMPONENT_KINDS, is_boundary_kind

    if not is_boundary_kind(kind):
        raise SceneError(key, kind, f"allowed: {', '.join(BOUNDARY_KINDS + COMPONENT_KINDS)}")
    p = layer.particles
    if kind == "free":
        return
    if kind.startswith("fixed-"):
        for c in kind[6:]:
            region.fixed[3 * p + "xyz".index(c)] = True
        return
    if kind == "fixed":
        for c in range(3):
            region.fixed[3 * p + c] = True
        return
    if kind == "roller":
        n = layer.normal
        axis = int(np.argmax(np.abs(n)))
        if not layer.is_planar() or abs(abs(n[axis]) - 1.0) > 1e-6:
            raise SceneError(key, kind, f"a roller needs a planar surface normal to x, y or z (surface "
                                        f"'{layer.name}' has normal {np.round(n, 4).tolist()}); use viscous, fixed or free")
        region.fixed[3 * p + axis] = True
        return
    # viscous
    mat = region.material_of[p]
    Z = np.array([m.Z for m in region.materials])[mat]
    Zs = np.array([m.Zs for m in region.materials])[mat]
    C = dashpot_blocks(layer, Z, Zs)
    for c in range(3):
        region.damping[3 * p + c] += C[:, c, c]
    off = C.copy()
    off[:, [0, 1, 2], [0, 1, 2]] = 0.0
    big = np.abs(off).max(axis=(1, 2)) > 1e-12 * np.abs(C).max()
    if big.any():
        if not hasattr(region, "force_terms"):
            raise RuntimeError("this ParticleRegion has no force_terms hook for inclined dashpots")
        region.force_terms.append(OffDiagonalDashpot(p[big].astype(np.int64), np.ascontiguousarray(off[big])))


__all__ = ["GmshModel", "GmshDomain", "load_gmsh_model", "load_domain", "check_name", "surface_layer",
           "SurfaceLayer", "apply_surface_boundary", "OffDiagonalDashpot", "dashpot_blocks", "cell_density",
           "prune_lattice"]


# ----------------------------------------------------------------------------------------------
# A scene's particle region (called by solver.build.build_region for gmsh scenes)
# ----------------------------------------------------------------------------------------------


def build_gmsh_region(scene):
    """Lattice filling the physical volumes, a material per volume, joints, surface BCs, source."""
    from dlsm_plugin.boundaries.faces import FaceLayer, add_plane_wave_source
    from dlsm_plugin.joints.cut import cut_bonds
    from dlsm_plugin.lattice.cubic import cubic_lattice
    from dlsm_plugin.regions.particles import ParticleRegion

    dom: GmshDomain = scene.geometry
    d = scene.diameter
    lattice = cubic_lattice(dom, d, scene.rotation_deg, origin=scene.lattice_origin, jitter=scene.jitter,
                            seed=scene.jitter_seed)
    if lattice.ghost_master.size == 0:
        lattice = prune_lattice(lattice)
    vid = dom.locate(lattice.positions, tol=1e-9 * d)
    if np.any(vid < 0):   # cannot happen for nodes the lattice kept; be safe at tolerance edges
        vid[vid < 0] = 0
    counts = np.bincount(vid, minlength=len(dom.volume_names))
    for k, name in enumerate(dom.volume_names):
        if counts[k] == 0:
            raise SceneError("lattice.diameter", d, f"physical volume '{name}' (volume {dom.volume_of(name):.3g} m^3) "
                                                    "holds no particle; use a smaller d")
    materials, mat_of_volume = [], np.zeros(len(dom.volume_names), np.int32)
    for k, name in enumerate(dom.volume_names):
        m = scene.materials.get(name, scene.material)
        if m not in materials:
            materials.append(m)
        mat_of_volume[k] = materials.index(m)
    material_of = mat_of_volume[vid]
    rock_mask, pairs = cut_bonds(lattice, scene.joints, scene.material, dom, material_of=material_of,
                                 materials=materials)
    try:
        region = ParticleRegion(lattice, material_of, materials, pairs=pairs, rock_mask=rock_mask,
                                shear=scene.shear, defer_formulation=True)
    except ValueError as exc:
        raise SceneError("lattice.diameter", d, f"leaves a particle without a 3D bond star ({exc}); "
                                                "try another d or lattice.origin") from None
    if len(materials) > 1:
        rho_v = np.array([m.rho for m in materials])[mat_of_volume]
        rho = cell_density(dom, lattice.positions, d, lattice.rotation, rho_v,
                           np.array([m.rho for m in materials])[material_of])
        region.mass3 = rho * lattice.volume
        region.mass = np.repeat(region.mass3, 3)
    for name, kind in scene.boundaries.items():
        if kind == "free":
            continue
        for part in dom.surface_parts(name):
            layer = surface_layer(region, dom, part, f"boundaries.{name}")
            apply_surface_boundary(region, layer, kind, f"boundaries.{name}")
    region.update_formulation()      # held dofs can certify paper particles beside them (hybrid)
    if scene.source is not None:
        name = scene.source.surface
        layer = surface_layer(region, dom, name, "source.surface")
        face = FaceLayer(layer.particles, layer.area, np.asarray(scene.source.normal, float))
        add_plane_wave_source(region, face, scene.source.pulse, scene.source.quantity, scene.source.polarization)
    return region
