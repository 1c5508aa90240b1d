"""Joints by the virtual joint plane method (paper Eqs 5-6, in the series form of docs/theory.md).

A bond whose segment crosses a joint plane (inside the joint's polygon, if it has one) is cut:
it leaves the rock bonds (and the strain fits), takes the joint normal n as its direction and
becomes a pair spring

    f_i = kn_b ((u_j - u_i).n) n + ks_b ((u_j - u_i) - ((u_j - u_i).n) n).

The cut bonds over the joint area A must reproduce the displacement-discontinuity law
sigma = kn [u_n], tau = ks [u_s]. A cut bond spans a joint plus rock of thickness l* = |dx.n|
(the mapped bond length, Eq 5): the rock layer the bond replaced has compliance l*/M in normal
strain (M = lambda + 2G, the constrained modulus of a plane P wave) and l*/G in shear. With
A_b = A w_b / sum(w_b) the bond's share of the joint area (w_b the bond's boundary weight),

    kn_b = A_b / (1/kn + l*/M),        ks_b = A_b / (1/ks + l*/G).

For kn << M/l* this is the paper's kn_b = kn A / n_cut (Eq 5 with l* read as the conversion of a
strain-based bond law); for kn -> infinity the cut bonds give back the intact layer stiffness
M/l*, so very stiff joints converge to intact rock. Several joints cutting one bond add their
compliances in series.
"""

from __future__ import annotations

import numpy as np

from dlsm_plugin.errors import SceneError
from dlsm_plugin.joints.laws import has_state
from dlsm_plugin.joints.pairs import PairBonds
from dlsm_plugin.ranks import SERIAL, Ranks

#: A particle within ON_PLANE d of a joint's plane is on it (see :func:`cut_bonds`).
ON_PLANE = 1e-9


def _plane_frame(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.eye(3)[np.argmin(np.abs(normal))]
    t1 = np.cross(normal, a)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(normal, t1)


def _clip(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Keep the part of a planar polygon with x.normal <= offset (Sutherland-Hodgman)."""
    out = []
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        da, db = a @ normal - offset, b @ normal - offset
        if da <= 0:
            out.append(a)
        if da * db < 0:
            out.append(a + (b - a) * (da / (da - db)))
    return np.array(out) if out else np.zeros((0, 3))


def polygon_area(poly: np.ndarray) -> float:
    if len(poly) < 3:
        return 0.0
    s = np.zeros(3)
    for i in range(len(poly)):
        s += np.cross(poly[i], poly[(i + 1) % len(poly)])
    return 0.5 * float(np.linalg.norm(s))


def joint_polygon_in_box(joint, box) -> np.ndarray:
    """The joint's surface inside the box: its polygon (or its whole plane) clipped to the box."""
    p0 = np.asarray(joint.point, float)
    n = np.asarray(joint.normal, float)
    if joint.polygon is not None:
        poly = np.array(joint.polygon, float)
    else:
        t1, t2 = _plane_frame(n)
        big = 4.0 * float(np.linalg.norm(box.size)) + float(np.linalg.norm(p0 - 0.5 * (box.bounds[0] + box.bounds[1])))
        poly = np.array([p0 + big * (sx * t1 + sy * t2) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    lo, hi = box.bounds
    for axis in range(3):
        e = np.eye(3)[axis]
        poly = _clip(poly, e, hi[axis])
        if len(poly):
            poly = _clip(poly, -e, -lo[axis])
    return poly


def _in_polygon(points: np.ndarray, poly: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Points (already in the polygon's plane) inside the convex-or-not planar polygon."""
    t1, t2 = _plane_frame(normal)
    P = np.stack([poly @ t1, poly @ t2], axis=1)
    x, y = points @ t1, points @ t2
    inside = np.zeros(len(points), dtype=bool)
    k = len(P)
    for i in range(k):
        (x1, y1), (x2, y2) = P[i], P[(i + 1) % k]
        cond = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= cond & (x < xc)
    return inside


def cut_bonds(
    lattice, joints, material, domain, material_of=None, materials=None, ranks: Ranks = SERIAL
) -> tuple[np.ndarray | None, PairBonds]:
    """Find the bonds the joints cut; return the rock-bond mask (CSR entries) and joint pair bonds.

    A joint with a ``surface`` (a planar gmsh physical surface, looked up in ``domain``) cuts only
    the bonds whose segment crosses one of its triangles, and its area A is the surface's real
    area. With ``material_of`` and ``materials`` (heterogeneous rock), the rock layer a cut bond
    replaces is half in each end's material: l*/M -> l*/2 (1/M_i + 1/M_j), likewise for G.

    Works per CSR entry of the owned particles: an owned-owned bond has two entries, a bond to a
    periodic ghost has two entries too (one in each owner's row), so sums over entries count every
    physical bond twice.

    Particles on a joint's plane (within ``ON_PLANE`` d): a point/normal joint through particle
    centres (inside its polygon) is refused, naming ``joints[k].point`` (move it by d/2); a gmsh
    surface joint keeps them on the + side of its normal (``GmshDomain.surface_plane`` points it
    along +x, +y or +z, its largest component), so the bonds from them to the - side are cut,
    whatever the round-off of the mesh.

    ``ranks``: under MPI a joint's area is shared over the cut bonds of every rank (each counted
    in the rows of the particles the rank owns, ``lattice.n_core``).
    """
    if not joints:
        return None, PairBonds.empty()
    from dlsm_plugin.lattice.kernels import sign_change_entries

    indptr = np.asarray(lattice.indptr, np.int64)
    cols = lattice.neighbours
    w = lattice.bond_weight
    X = lattice.positions
    keeps = [_keeps_state(jt) for jt in joints]
    tol = ON_PLANE * lattice.diameter
    cut: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # per joint: its entries, their rows, shares
    seen, seen_joint = np.zeros(0, np.int64), np.zeros(0, np.int64)  # the entries cut so far, their first joint
    for k, jt in enumerate(joints):
        n = np.asarray(jt.normal, float)
        p0 = np.asarray(jt.point, float)
        s = (X - p0) @ n  # signed distance of every particle to the plane
        on = np.abs(s) <= tol
        surface = getattr(jt, "surface", "")
        if on.any() and not surface:
            _refuse_on_plane(k, jt, X, on, lattice.diameter)
        s[on] = 0.0  # on the plane: the + side, whatever the round-off
        idx, row = sign_change_entries(indptr, np.asarray(cols, np.int64), s)
        if idx.size and jt.polygon is not None:
            si, sj = s[row], s[cols[idx]]
            t = si / (si - sj)
            xs = X[row] + t[:, None] * (X[cols[idx]] - X[row])
            inside = _in_polygon(xs, np.array(jt.polygon, float), n)
            idx, row = idx[inside], row[inside]
        if idx.size and surface:
            inside = domain.segments_cross(surface, X[row], X[cols[idx]], p0, n, tol=tol)
            idx, row = idx[inside], row[inside]

        if (ranks.sum(int(idx.size)) if ranks.distributed else idx.size) == 0:
            if surface:
                raise SceneError(
                    f"joints[{k}].surface",
                    surface,
                    "cuts no bond of the lattice (a joint smaller "
                    f"than the particle spacing d = {lattice.diameter:g} m, or outside the volumes?)",
                )
            raise SceneError(
                f"joints[{k}]",
                {"point": list(jt.point), "normal": list(jt.normal)},
                "cuts no bond of the lattice (is it inside the domain?)",
            )
        if surface:
            A = domain.surface_area(surface)
        else:
            A = polygon_area(joint_polygon_in_box(jt, domain)) if hasattr(domain, "size") else 0.0
        if A <= 0:
            # bulk density of cut bonds per area on this lattice: sum over bond families |dx.n| / d^3
            A = (
                0.5
                * _entry_total(w, idx, row, lattice.n_core, ranks)
                * lattice.diameter**3
                / _crossings_per_cell(lattice, n)
            )
        share = A * w[idx] / (0.5 * _entry_total(w, idx, row, lattice.n_core, ranks))
        pos = np.minimum(np.searchsorted(seen, idx), max(seen.size - 1, 0))
        again = seen[pos] == idx if seen.size else np.zeros(idx.size, bool)
        _refuse_shared(k, jt, keeps, seen_joint[pos[again]], ranks)
        seen = np.concatenate([seen, idx[~again]])
        seen_joint = np.concatenate([seen_joint, np.full(int(np.count_nonzero(~again)), k, np.int64)])
        order = np.argsort(seen, kind="stable")
        seen, seen_joint = seen[order], seen_joint[order]
        cut.append((idx, row, share))
    # the cut entries (in CSR order) and, per cut entry, its summed joint compliances 1/kn, 1/ks
    # [m/Pa], and the normal and area share of the first joint that cuts it (a state law's bonds
    # have one joint: joint_of)
    c, joint_of = seen, seen_joint
    comp_n, comp_s = np.zeros(c.size), np.zeros(c.size)
    normal, area = np.zeros((c.size, 3)), np.zeros(c.size)
    rows_c = np.zeros(c.size, np.int64)
    for k, (jt, (idx, row, share)) in enumerate(zip(joints, cut)):
        p = np.searchsorted(c, idx)
        first = joint_of[p] == k
        normal[p[first]] = np.asarray(jt.normal, float)
        area[p[first]] = share[first]
        comp_n[p] += 1.0 / jt.kn
        comp_s[p] += np.inf if jt.ks == 0 else 1.0 / jt.ks
        rows_c[p] = row
    cols_c = cols[c]
    lstar = np.abs(np.einsum("ij,ij->i", X[cols_c] - X[rows_c], normal))
    if material_of is not None and materials is not None and len(materials) > 1:
        inv_M = np.array([1.0 / m.p_modulus for m in materials])
        inv_G = np.array([1.0 / m.G for m in materials])
        mi, mj = material_of[rows_c], material_of[cols_c]
        rock_n = 0.5 * lstar * (inv_M[mi] + inv_M[mj])
        rock_s = 0.5 * lstar * (inv_G[mi] + inv_G[mj])
    else:
        m0 = material if materials is None or material_of is None else materials[0]
        rock_n, rock_s = lstar / m0.p_modulus, lstar / m0.G
    kn_b = area / (comp_n + rock_n)
    ks_b = area / (comp_s + rock_s)
    i, j, nrm = rows_c, cols_c.astype(np.int64), normal
    rock = np.ones(cols.shape[0], dtype=bool)
    rock[c] = False
    if not any(keeps):
        return rock, PairBonds(i=i, j=j, normal=nrm, kn=kn_b, ks=ks_b)
    side = np.sign(np.einsum("ij,ij->i", X[j] - X[i], nrm))
    groups = state_groups(joints, keeps, joint_of, i, j, nrm, side, area, rock_n, rock_s, kn_b, ks_b)
    return rock, PairBonds(i=i, j=j, normal=nrm, kn=kn_b, ks=ks_b, groups=groups)


def _keeps_state(jt) -> bool:
    """Whether a joint's bonds run on its law's state kernel: a law with state, or one whose state
    is asked for (``Joint.tracked``: a joint probe or field) and that has a kernel."""
    law = getattr(jt, "law", None)
    return has_state(law) or (bool(getattr(jt, "tracked", False)) and getattr(law, "kernel", None) is not None)


def _refuse_shared(k: int, jt, keeps: list[bool], others: np.ndarray, ranks: Ranks) -> None:
    """A bond cut by two joints adds their compliances in series, which a state law cannot share
    (decided over every rank: each refuses)."""
    others = np.unique(others[others >= 0])
    bad = [int(o) for o in others if keeps[k] or keeps[int(o)]]
    o = int(ranks.min(bad[0] if bad else len(keeps))) if ranks.distributed else (bad[0] if bad else len(keeps))
    if o < len(keeps):
        raise SceneError(
            f"joints[{k}]",
            {"point": list(jt.point), "normal": list(jt.normal)},
            f"cuts bonds that joints[{o}] cuts too (joints closer than the particle spacing); a joint law "
            "with state needs its own cut bonds: move the joints apart (at least d) or use a smaller d",
        )


def state_groups(joints, keeps, joint, i, j, normal, side, area, rock_n, rock_s, kn_b, ks_b) -> tuple:
    """The :class:`StatefulBonds` of the joints that keep state (one group per kernel), their
    state set up from each joint's ``preload`` (sigma_n, tau of ``[initial_stress]``) and settled;
    ``kn_b``, ``ks_b`` of their entries become the stiffest the law reaches (in place)."""
    from dlsm_plugin.joints.pairs import StatefulBonds

    kernels: list = []
    for k, jt in enumerate(joints):
        if keeps[k] and not any(jt.law.kernel is q for q in kernels):
            kernels.append(jt.law.kernel)
    groups = []
    for kernel in kernels:
        on = [k for k, jt in enumerate(joints) if keeps[k] and jt.law.kernel is kernel]
        rows = np.flatnonzero(np.isin(joint, on))
        jk = joint[rows]
        params = np.array([joints[k].law.parameters() for k in on], float)[np.searchsorted(on, jk)]
        pre = np.array([getattr(joints[k], "preload", None) or (0.0, 0.0, 0.0, 0.0) for k in on], float)
        pre = pre[np.searchsorted(on, jk)]
        stiff = np.array([joints[k].law.stiffest() for k in on], float)[np.searchsorted(on, jk)]
        with np.errstate(divide="ignore"):
            kn_b[rows] = area[rows] / (1.0 / stiff[:, 0] + rock_n[rows])
            ks_b[rows] = area[rows] / (1.0 / stiff[:, 1] + rock_s[rows])
        c = np.ascontiguousarray
        g = StatefulBonds(
            kernel=kernel,
            entries=rows,
            joint=jk,
            i=c(i[rows]),
            j=c(j[rows]),
            normal=c(normal[rows]),
            side=c(side[rows]),
            area=c(area[rows]),
            rock_n=c(rock_n[rows]),
            rock_s=c(rock_s[rows]),
            params=c(params),
            state=c(kernel.initial_state(params, pre[:, 0], pre[:, 1:], rock_n[rows], rock_s[rows])),
        )
        g.settle()
        groups.append(g)
    return tuple(groups)


def _entry_total(w: np.ndarray, idx: np.ndarray, row: np.ndarray, n_core: int, ranks: Ranks) -> float:
    """sum(w[idx]) over the whole model (``row``: the rows of the entries ``idx``): under MPI the
    entries of the rows each rank owns, over ranks."""
    if not ranks.distributed:
        return float(np.sum(w[idx]))
    return float(ranks.sum(float(np.sum(w[idx][row < n_core]))))


def _refuse_on_plane(k: int, jt, X: np.ndarray, on: np.ndarray, d: float) -> None:
    """A point/normal joint through particle centres (inside its polygon, if it has one) is refused."""
    idx = np.flatnonzero(on)
    if jt.polygon is not None:
        idx = idx[_in_polygon(X[idx], np.array(jt.polygon, float), np.asarray(jt.normal, float))]
    if idx.size:
        raise SceneError(
            f"joints[{k}].point",
            list(jt.point),
            f"puts the joint plane through {idx.size} particle centres (e.g. "
            f"{[float(f'{c:.6g}') for c in X[idx[0]]]}, within {ON_PLANE:g} d of the plane), whose side "
            f"round-off would decide; move the joint off the lattice plane, e.g. by d/2 = {0.5 * d:g} m "
            "along its normal (halfway between lattice planes, as in the validated scenes)",
        )


def _crossings_per_cell(lattice, n: np.ndarray) -> float:
    from dlsm_plugin.lattice.cubic import CUBIC_OFFSETS

    dx = (CUBIC_OFFSETS * lattice.diameter) @ lattice.rotation.T
    return 0.5 * float(np.sum(np.abs(dx @ n)))


__all__ = ["ON_PLANE", "cut_bonds", "joint_polygon_in_box", "polygon_area", "state_groups"]
