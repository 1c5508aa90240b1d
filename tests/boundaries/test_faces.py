"""The one face-layer function (dlsm_plugin.boundaries.faces): box faces and parts of a box."""

from __future__ import annotations


import numpy as np
import pytest

from dlsm_plugin.boundaries.faces import face_layer
from dlsm_plugin.errors import SceneError
from dlsm_plugin.geometry.box import Box, BoxPart
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region

from tests.support import column_scene

D = 1e-3


def test_face_layers_share_the_face_area():
    """Box face: A V_i / sum V; the particle part of a coupled scene: 2 V_i / d (the same areas on an
    aligned lattice filling the box); a part that does not reach the face: no layer."""
    s = parse_scene(column_scene(length=0.006, width_cells=3, d=D))
    region = build_region(s)
    box = s.domain
    for face in ("xmin", "ymax"):
        full = face_layer(region, box, face)
        part = face_layer(region, BoxPart(box, box), face)
        assert np.array_equal(full.particles, part.particles)
        assert np.allclose(full.area, part.area, rtol=1e-12) and np.isclose(full.area.sum(), box.face_area(face))
        assert set(np.round(full.area / D**2, 12)) == {0.25, 0.5, 1.0}
    low = Box((0.0, 0.0, 0.0), (0.003, 0.003, 0.003))
    assert face_layer(region, BoxPart(box, low), "ymax") is not None
    empty = build_region(parse_scene(column_scene(length=0.006, width_cells=3, d=D)))
    empty.X = empty.X - np.array([0.0, 0.1, 0.0])  # moved off the ymax plane
    assert face_layer(empty, BoxPart(box, low), "ymax") is None
    with pytest.raises(SceneError, match=r"boundaries\.ymax = 'ymax': no particle lies on this face"):
        face_layer(empty, box, "ymax")
