"""The one boundary dispatcher (dlsm_plugin.boundaries.apply): the dashpot on aligned and inclined faces."""

from __future__ import annotations


import numpy as np
import pytest

from dlsm_plugin.boundaries.apply import apply_boundary
from dlsm_plugin.boundaries.faces import FaceLayer
from dlsm_plugin.errors import SceneError
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region

from tests.support import column_scene

D = 1e-3


def test_dashpot_on_an_inclined_face_is_the_rotated_aligned_one():
    """The one dispatcher: an aligned face gets the diagonal dashpot (rho Cp A normal, rho Cs A
    tangential) and no explicit term; an inclined one the 3x3 blocks, off-diagonal part explicit."""
    region = build_region(parse_scene(column_scene(length=0.004, width_cells=2, d=D, bottom="free")))
    region.damping[:] = 0.0
    p = np.array([0, 1])
    apply_boundary(region, FaceLayer(p, np.array([1e-6, 2e-6]), np.array([0.0, -1.0, 0.0])), "viscous", "k")
    m = region.materials[0]
    assert np.array_equal(region.damping.reshape(-1, 3)[p], np.array([[m.Zs, m.Z, m.Zs]]) * [[1e-6], [2e-6]])
    assert not region.force_terms
    region.damping[:] = 0.0
    n = np.array([[np.cos(0.5), np.sin(0.5), 0.0]] * 2)
    apply_boundary(region, FaceLayer(p, np.array([1e-6, 1e-6]), n, "tilted"), "viscous", "k")
    (term,) = region.force_terms
    C = 1e-6 * (m.Z * np.outer(n[0], n[0]) + m.Zs * (np.eye(3) - np.outer(n[0], n[0])))
    assert np.allclose(region.damping.reshape(-1, 3)[p], np.diag(C)) and np.allclose(term.C[0], C - np.diag(np.diag(C)))
    with pytest.raises(SceneError, match=r"k = 'roller': a roller needs a planar surface normal to x, y or z"):
        apply_boundary(region, FaceLayer(p, np.array([1e-6, 1e-6]), n, "tilted"), "roller", "k")
