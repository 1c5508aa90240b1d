"""Plain NumPy force and energy of central springs (for tests): CSR rows with both entries of every
bond, per-entry kn, dx = X_j - X_i, du = u_j - u_i.

    U = sum_bonds 1/2 kn (du.dx)^2 / l^2,     f_i = sum_j kn (du.dx) dx / l^2
"""

from __future__ import annotations

import numpy as np


def _entries(X, indptr, nbr, u):
    X = np.asarray(X, float)
    u = np.asarray(u, float).reshape(-1, 3)
    rows = np.repeat(np.arange(indptr.shape[0] - 1), np.diff(indptr))
    dx = X[nbr] - X[rows]
    du = u[nbr] - u[rows]
    return rows, dx, np.einsum("ia,ia->i", du, dx) / np.einsum("ia,ia->i", dx, dx)


def internal_force(X, indptr, nbr, kn, u) -> np.ndarray:
    """f = -dU/du (n, 3)."""
    rows, dx, c = _entries(X, indptr, nbr, u)
    f = np.zeros((indptr.shape[0] - 1, 3))
    np.add.at(f, rows, (np.asarray(kn, float) * c)[:, None] * dx)
    return f


def energy(X, indptr, nbr, kn, u) -> float:
    """U(u) (every bond has two entries: half of the entry sum)."""
    _, dx, c = _entries(X, indptr, nbr, u)
    l2 = np.einsum("ia,ia->i", dx, dx)
    return float(0.25 * np.sum(np.asarray(kn, float) * c * c * l2))


__all__ = ["energy", "internal_force"]
