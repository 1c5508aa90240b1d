"""Plain NumPy reference of the DLSM internal force and its energy (no numba; for tests).

Same conventions as :mod:`dlsm_plugin.bonds.dlsm.kernels`: CSR rows ``indptr``/``nbr`` with both entries of
every bond, per-entry stiffnesses ``kn``/``ks`` (equal in both entries of a bond), dx = X_j - X_i,
strains (n, 6) as xx, yy, zz, yz, xz, xy. Written from the formulation, not from the kernels:

    eps_i = sym( sum_j (u_j - u_i) (x) dx_ij  A_i^-1 ),       A_i = sum_j dx_ij (x) dx_ij
    U(u)  = sum_bonds 1/2 kn (du.n)^2 + 1/2 ks l^2 |P (eps_ij n)|^2,   eps_ij = (eps_i + eps_j)/2

with P = I - n n, plus the volumetric energy sum_i 1/2 cv_i (tr eps_i)^2 (cv_i = lambda_v V_i; the
volumetric formulation of docs/theory.md), and the force f = -dU/du assembled by the chain rule
through eps: f_i = sum_j kn (du.n) n + sum_j (Q_i + Q_j) dx_ij with Q_i = (dU/d eps_i) A_i^-1.
Everything is vectorized over CSR entries; memory is O(nnz), fine for tests up to ~10^5 bonds.
"""

from __future__ import annotations

import numpy as np

VOIGT = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def _rows(indptr: np.ndarray) -> np.ndarray:
    return np.repeat(np.arange(indptr.shape[0] - 1), np.diff(indptr))


def _row_sum(rows: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """sum over entries of each row of values (nnz, ...) -> (n, ...)."""
    out = np.zeros((n,) + values.shape[1:])
    np.add.at(out, rows, values)
    return out


def to_voigt(t: np.ndarray) -> np.ndarray:
    """(..., 3, 3) symmetric tensors -> (..., 6) (xx, yy, zz, yz, xz, xy)."""
    return np.stack([t[..., a, b] for a, b in VOIGT], axis=-1)


def from_voigt(v: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3) symmetric."""
    t = np.empty(v.shape[:-1] + (3, 3))
    for k, (a, b) in enumerate(VOIGT):
        t[..., a, b] = v[..., k]
        t[..., b, a] = v[..., k]
    return t


def fit_inverse(X: np.ndarray, indptr: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    """A_i^-1 (n, 3, 3) of the least-squares strain fit (nan for singular rows)."""
    n = X.shape[0]
    rows = _rows(indptr)
    dx = X[nbr] - X[rows]
    A = _row_sum(rows, dx[:, :, None] * dx[:, None, :], n)
    out = np.full((n, 3, 3), np.nan)
    ok = np.abs(np.linalg.det(A)) > 0
    out[ok] = np.linalg.inv(A[ok])
    return out


def strain(X, indptr, nbr, u) -> np.ndarray:
    """Least-squares strain eps_i (n, 6) of the displacement u (n, 3)."""
    X = np.asarray(X, float)
    u = np.asarray(u, float).reshape(-1, 3)
    n = X.shape[0]
    rows = _rows(indptr)
    dx = X[nbr] - X[rows]
    du = u[nbr] - u[rows]
    G = _row_sum(rows, du[:, :, None] * dx[:, None, :], n)  # sum du (x) dx
    H = np.einsum("iab,ibc->iac", G, fit_inverse(X, indptr, nbr))
    return to_voigt(0.5 * (H + np.swapaxes(H, 1, 2)))


def energy(X, indptr, nbr, kn, ks, u, cv=None, one_sided=None) -> float:
    """U(u) = sum_bonds 1/2 kn (du.n)^2 + 1/2 ks l^2 |P eps_b n|^2 (each bond once) + sum_i 1/2 cv_i tr(eps_i)^2
    + sum_one-sided (kappa/4) |P eps_i dx|^2 (``one_sided`` = (particle, kappa, dx) arrays)."""
    X = np.asarray(X, float)
    u = np.asarray(u, float).reshape(-1, 3)
    rows = _rows(indptr)
    dx = X[nbr] - X[rows]
    du = u[nbr] - u[rows]
    l2 = np.einsum("ij,ij->i", dx, dx)
    nrm = dx / np.sqrt(l2)[:, None]
    eps = from_voigt(strain(X, indptr, nbr, u))
    eb = 0.5 * (eps[rows] + eps[nbr])
    t = np.einsum("iab,ib->ia", eb, nrm)  # eps_b n
    w = t - np.einsum("ia,ia->i", t, nrm)[:, None] * nrm  # P eps_b n
    kn = np.asarray(kn, float)
    ks = np.asarray(ks, float)
    per_entry = 0.5 * kn * np.einsum("ia,ia->i", du, nrm) ** 2 + 0.5 * ks * l2 * np.einsum("ia,ia->i", w, w)
    vol = 0.0 if cv is None else 0.5 * float(np.dot(cv, np.trace(eps, axis1=1, axis2=2) ** 2))
    if one_sided is not None and len(one_sided[0]):
        i, kappa, dxo = one_sided
        l2o = np.einsum("ij,ij->i", dxo, dxo)
        t = np.einsum("iab,ib->ia", eps[i], dxo)
        w = t - (np.einsum("ia,ia->i", t, dxo) / l2o)[:, None] * dxo  # P eps_i dx
        vol += float(np.sum(0.25 * kappa * np.einsum("ia,ia->i", w, w)))
    return float(0.5 * per_entry.sum()) + vol  # every bond has 2 entries


def internal_force(X, indptr, nbr, kn, ks, u, cv=None, one_sided=None) -> np.ndarray:
    """f = -dU/du (n, 3) of the rock bonds (and the volumetric energy, given ``cv``)."""
    X = np.asarray(X, float)
    u = np.asarray(u, float).reshape(-1, 3)
    n = X.shape[0]
    rows = _rows(indptr)
    dx = X[nbr] - X[rows]
    du = u[nbr] - u[rows]
    l2 = np.einsum("ij,ij->i", dx, dx)
    kn = np.asarray(kn, float)
    ks = np.asarray(ks, float)
    # normal springs: -d/du_i of 1/2 kn (du.n)^2 summed over both entries, halved
    fn = _row_sum(rows, (kn * np.einsum("ia,ia->i", du, dx) / l2)[:, None] * dx, n)
    # shear: S_i = dU_s/d eps_i = sum_j (ks/2) sym((P eps_b dx) (x) dx)   (eps_b = mean strain)
    Ainv = fit_inverse(X, indptr, nbr)
    eps = from_voigt(strain(X, indptr, nbr, u))
    eb = 0.5 * (eps[rows] + eps[nbr])
    t = np.einsum("iab,ib->ia", eb, dx)
    w = t - (np.einsum("ia,ia->i", t, dx) / l2)[:, None] * dx
    M = 0.5 * ks[:, None, None] * w[:, :, None] * dx[:, None, :]
    S = _row_sum(rows, 0.5 * (M + np.swapaxes(M, 1, 2)), n)
    if cv is not None:  # dU_v/d eps_i = cv_i tr(eps_i) I
        S += (np.asarray(cv, float) * np.trace(eps, axis1=1, axis2=2))[:, None, None] * np.eye(3)
    if one_sided is not None and len(one_sided[0]):  # dU/d eps_i = (kappa/2) sym((P eps_i dx) (x) dx)
        i, kappa, dxo = one_sided
        l2o = np.einsum("ij,ij->i", dxo, dxo)
        t = np.einsum("iab,ib->ia", eps[i], dxo)
        w = t - (np.einsum("ia,ia->i", t, dxo) / l2o)[:, None] * dxo
        Mo = 0.5 * np.asarray(kappa)[:, None, None] * w[:, :, None] * dxo[:, None, :]
        np.add.at(S, i, 0.5 * (Mo + np.swapaxes(Mo, 1, 2)))
    Q = np.einsum("iab,ibc->iac", S, Ainv)
    fs = _row_sum(rows, np.einsum("iab,ib->ia", Q[rows] + Q[nbr], dx), n)
    return fn + fs


def stiffness_apply(X, indptr, nbr, kn, ks, u, cv=None, one_sided=None) -> np.ndarray:
    """K u = -f(u) (the model is linear)."""
    return -internal_force(X, indptr, nbr, kn, ks, u, cv, one_sided)


__all__ = ["VOIGT", "energy", "fit_inverse", "from_voigt", "internal_force", "stiffness_apply", "strain", "to_voigt"]
