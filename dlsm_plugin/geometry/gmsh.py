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

The model is read by :mod:`dlsm_plugin.geometry.gmsh_file` (the only place that imports gmsh, an
optional dependency). This module answers questions about it; filling it is elsewhere: the lattice
(:mod:`dlsm_plugin.lattice.volumes`), surface layers and their conditions
(:mod:`dlsm_plugin.boundaries.faces`, :mod:`dlsm_plugin.boundaries.apply`, the inclined dashpot
in :mod:`dlsm_plugin.boundaries.dashpot`) and the region (:mod:`dlsm_plugin.solver.build`).
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from dlsm_plugin.errors import SceneError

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


# ----------------------------------------------------------------------------------------------
# The model: nodes, tets per physical volume, triangles per physical surface
# ----------------------------------------------------------------------------------------------


@dataclass
class GmshModel:
    """Plain arrays read from gmsh (SI units assumed: the model is in metres)."""

    nodes: np.ndarray  # (N, 3)
    volumes: dict[str, np.ndarray]  # name -> (k, 4) node indices
    surfaces: dict[str, np.ndarray]  # name -> (k, 3) node indices
    source: str = ""  # what it was read from
    surface_blocks: dict = field(default_factory=dict)  # name -> [(k_i, 3), ...] per geometric entity
    hexahedra: dict = field(default_factory=dict)  # name -> (k, 8) corners (gmsh order), also split in volumes
    quadrangles: dict = field(default_factory=dict)  # name -> (k, 4) corners, also split in surfaces


class _Grid:
    """Uniform bucket grid over a box for items with bounding boxes."""

    def __init__(self, lo, hi, h, bb_lo, bb_hi):
        self.lo = np.asarray(lo, float) - 1e-9 * max(h, 1e-300)
        self.h = float(h)
        self.inv_h = 1.0 / self.h
        span = np.asarray(hi, float) - self.lo
        self.shape = np.maximum(np.ceil(span * self.inv_h).astype(np.int64) + 1, 1)
        self.indptr, self.items = _bucket(
            self.lo, self.inv_h, self.shape, np.ascontiguousarray(bb_lo), np.ascontiguousarray(bb_hi)
        )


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
        self._tet_group = (
            np.concatenate([np.full(len(t), k, np.int32) for k, t in enumerate(tets)])
            if tets
            else np.zeros(0, np.int32)
        )
        used = self.nodes[np.unique(self._tets)] if self._tets.size else self.nodes
        self._lo, self._hi = used.min(axis=0), used.max(axis=0)
        V = self.nodes[self._tets]  # (m, 4, 3)
        T = np.stack([V[:, 1] - V[:, 0], V[:, 2] - V[:, 0], V[:, 3] - V[:, 0]], axis=2)  # columns
        det = np.linalg.det(T) if len(T) else np.zeros(0)
        self._tet_volume = np.abs(det) / 6.0
        ok = np.abs(det) > 1e-300
        Tinv = np.zeros_like(T)
        Tinv[ok] = np.linalg.inv(T[ok])
        g = np.concatenate([-Tinv.sum(axis=1, keepdims=True), Tinv], axis=1)  # (m, 4, 3) grad lambda
        gn = np.linalg.norm(g, axis=2)
        self._gradn = np.where(gn > 0, 1.0 / np.maximum(gn, 1e-300), 0.0)  # face distance per lambda
        self._v0 = np.ascontiguousarray(V[:, 0]) if len(V) else np.zeros((0, 3))
        self._Tinv = np.ascontiguousarray(Tinv)
        if len(V):
            typical = 0.5 * float(np.median(np.ptp(V, axis=1).max(axis=1)))
            h = _grid_size(self._lo, self._hi, len(V), typical)
            self._grid: _Grid | None = _Grid(self._lo, self._hi, h, V.min(axis=1), V.max(axis=1))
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
        _locate(
            p,
            g.lo,
            g.inv_h,
            g.shape,
            g.indptr,
            g.items,
            self._v0,
            self._Tinv,
            self._gradn,
            self._tet_group,
            float(tol) + 1e-12 * self._scale,
            out,
        )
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
            self._parts: dict[str, np.ndarray] = {}  # part name -> its triangles (node indices)
            self._part_names: dict[str, list[str]] = {}  # surface -> its part names
        if name in self._part_names:
            return self._part_names[name]
        blocks = self.model.surface_blocks.get(name) or [self.model.surfaces[name]]
        planes: list[tuple[np.ndarray, np.ndarray, list[np.ndarray]]] = []  # (point, normal, blocks)
        curved: list[np.ndarray] = []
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
        flip = plus & ~minus  # inside lies along +n: the outward normal is -n
        nrm[flip] *= -1.0
        data = {"tri": np.ascontiguousarray(t), "normal": nrm, "on_boundary": plus != minus, "area": 0.5 * area2}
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
        grid = _Grid(lo, hi, _grid_size(lo, hi, len(tri), typical), tri.min(axis=1) - radius, tri.max(axis=1) + radius)
        dist = np.full(p.shape[0], np.inf)
        tid = np.full(p.shape[0], -1, np.int64)
        _nearest_triangle(p, grid.lo, grid.inv_h, grid.shape, grid.indptr, grid.items, tri, dist, tid)
        dist[dist > radius] = np.inf
        normal = np.zeros_like(p)
        hit = np.isfinite(dist)
        normal[hit] = data["normal"][tid[hit]]
        return dist, normal

    def segments_cross(
        self, name: str, a: np.ndarray, b: np.ndarray, point: np.ndarray, normal: np.ndarray, tol: float = 0.0
    ) -> np.ndarray:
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


#: The faces of a tetrahedron (gmsh corner order), outward for a positively oriented one.
TET_FACES = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def single_faces(cells: np.ndarray, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(faces, cell): the faces (``local``: each cell's faces as corner positions) that belong to
    one cell of ``cells`` (k, corners) only, and that cell."""
    faces = cells[:, local].reshape(-1, local.shape[1])
    owner = np.repeat(np.arange(len(cells)), local.shape[0])
    key = np.sort(faces, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    once = counts[inv.ravel()] == 1
    return faces[once], owner[once]


#: Neighbouring boundary triangles whose normals differ by more than this angle meet at an edge
#: of the model (not on one smooth curved surface).
CREASE_DEG = 30.0


def outer_faces(domain: GmshDomain) -> dict:
    """The triangles that bound the union of the physical volumes: the tetrahedron faces of one
    tetrahedron with no volume just beyond them (a face shared by two volumes meshed apart has a
    volume on both sides). Keys: ``centroid`` (k, 3), ``normal`` (k, 3, outward, unit), ``area``
    (k,) and ``facet`` (k,): the largest |n - n_v| over the triangle's corners, n_v the area-weighted
    mean normal there of the triangles within :data:`CREASE_DEG` of it (0 on a plane; on a curved
    surface about the angle its facets turn by, the error of n against the surface's own normal)."""
    if not len(domain._tets):
        z = np.zeros((0, 3))
        return {"centroid": z, "normal": z, "area": np.zeros(0), "facet": np.zeros(0)}
    faces, _ = single_faces(domain._tets, TET_FACES)
    t = domain.nodes[faces]
    cen = t.mean(axis=1)
    nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    area2 = np.linalg.norm(nrm, axis=1)
    nrm = nrm / np.maximum(area2, 1e-300)[:, None]
    delta = (0.05 * np.sqrt(np.maximum(area2, 1e-300)))[:, None]
    plus, minus = domain.contains(cen + delta * nrm), domain.contains(cen - delta * nrm)
    nrm[plus & ~minus] *= -1.0
    outer = plus != minus
    faces, nrm, area = faces[outer], nrm[outer], 0.5 * area2[outer]
    return {"centroid": cen[outer], "normal": nrm, "area": area, "facet": _facet_error(faces, nrm, area)}


def _facet_error(faces: np.ndarray, nrm: np.ndarray, area: np.ndarray) -> np.ndarray:
    """The ``facet`` of :func:`outer_faces`: per (triangle, corner, triangle at that corner)
    triples, no loop over triangles."""
    k = len(faces)
    corner = faces.ravel()  # (3 k,) the node of each (triangle, corner)
    order = np.argsort(corner, kind="stable")
    at = order // 3  # the triangles at each node, grouped by node
    start = np.searchsorted(corner[order], corner)  # where each corner's node starts in ``at``
    count = np.bincount(corner)[corner]
    pair = np.repeat(np.arange(3 * k), count)  # (triangle, corner) of each triple
    offset = np.arange(pair.size) - np.repeat(np.cumsum(count) - count, count)
    other = at[start[pair] + offset]  # a triangle at that corner
    tri = pair // 3
    w = np.where(np.einsum("ij,ij->i", nrm[tri], nrm[other]) > np.cos(np.radians(CREASE_DEG)), area[other], 0.0)
    mean = np.zeros((3 * k, 3))
    np.add.at(mean, pair, w[:, None] * nrm[other])
    mean /= np.maximum(np.linalg.norm(mean, axis=1), 1e-300)[:, None]
    return np.linalg.norm(mean - np.repeat(nrm, 3, axis=0), axis=1).reshape(k, 3).max(axis=1)


def volume_interfaces(domain: GmshDomain) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(centroids (k, 3), unit normals (k, 3), a (k,), b (k,)): the tetrahedron faces two
    tetrahedra of different physical volumes share (``a``, ``b``: their indices into
    :attr:`GmshDomain.volume_names`; volumes meshed apart, with nodes of their own, share none)."""
    tets, group = domain._tets, domain._tet_group
    faces = tets[:, TET_FACES].reshape(-1, 3)
    owner = np.repeat(group, 4)
    order = np.lexsort(np.sort(faces, axis=1).T)
    key = np.sort(faces, axis=1)[order]
    pair = np.flatnonzero(np.all(key[1:] == key[:-1], axis=1))  # face order[p] == face order[p + 1]
    a, b = owner[order[pair]], owner[order[pair + 1]]
    keep = a != b
    f = faces[order[pair[keep]]]
    t = domain.nodes[f]
    nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    nrm = nrm / np.maximum(np.linalg.norm(nrm, axis=1), 1e-300)[:, None]
    return t.mean(axis=1), nrm, a[keep], b[keep]


def check_name(domain: GmshDomain, key: str, name, kind: str, value=None, as_key: bool = False) -> str:
    """A physical surface/volume name that exists, or a SceneError suggesting the nearest.

    ``as_key``: the name is the last part of ``key`` (``boundaries.<name> = value``).
    """
    names = domain.surface_names if kind == "surface" else domain.volume_names
    if not isinstance(name, str) or name not in names:
        near = difflib.get_close_matches(str(name), names, n=1)
        hint = f"; did you mean '{near[0]}'?" if near else ""
        what = f"no physical {kind} '{name}'" if as_key else f"no physical {kind} of this name"
        raise SceneError(
            key, value if as_key else name, f"the gmsh model has {what}{hint} (known: {', '.join(names) or 'none'})"
        )
    return name


def triangle_sides(domain: GmshDomain, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(plus, minus): the volume index (-1: none) on either side of each triangle ``tri`` (k, 3, 3),
    located a twentieth of the triangle's size off its centroid along its normal."""
    t = np.asarray(tri, float)
    nrm = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    area2 = np.linalg.norm(nrm, axis=1)
    nrm = nrm / np.maximum(area2, 1e-300)[:, None]
    delta = (0.05 * np.sqrt(np.maximum(area2, 1e-300)))[:, None]
    cen = t.mean(axis=1)
    return domain.locate(cen + delta * nrm), domain.locate(cen - delta * nrm)


def restrict(domain: GmshDomain, volumes: list[str]) -> GmshDomain:
    """The part of ``domain`` in the physical ``volumes``: their tetrahedra (and hexahedra), and the
    triangles of every physical surface that have one of them on a side (surfaces with none left
    are dropped). The particle part of a coupled scene (``[fem] volumes``)."""
    model = domain.model
    keep = np.array([domain.volume_names.index(v) for v in volumes], np.int64)
    surfaces: dict[str, np.ndarray] = {}
    blocks: dict[str, list] = {}
    for name in domain.surface_names:
        parts = model.surface_blocks.get(name) or [model.surfaces[name]]
        kept = []
        for b in parts:
            plus, minus = triangle_sides(domain, domain.nodes[b])
            mask = np.isin(plus, keep) | np.isin(minus, keep)
            if mask.any():
                kept.append(b[mask])
        if kept:
            surfaces[name] = np.concatenate(kept)
            blocks[name] = kept
    sub = GmshModel(
        nodes=model.nodes,
        volumes={v: model.volumes[v] for v in volumes},
        surfaces=surfaces,
        source=model.source,
        surface_blocks=blocks,
        hexahedra={v: h for v, h in model.hexahedra.items() if v in volumes},
    )
    return GmshDomain(sub)


__all__ = [
    "GmshModel",
    "GmshDomain",
    "CREASE_DEG",
    "TET_FACES",
    "check_name",
    "outer_faces",
    "restrict",
    "single_faces",
    "triangle_sides",
    "volume_interfaces",
]
