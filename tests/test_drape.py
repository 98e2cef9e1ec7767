"""The working shape of the SPC loop (spcwarp.project.drape): draped over the solved maps."""

from __future__ import annotations

import numpy as np

from spcwarp.core.lmaptype import LMap
from spcwarp.core.mesh import TriangleMesh
from spcwarp.project.drape import drape_shape, refine_mesh


def _plane(half: float = 30.0) -> TriangleMesh:
    v = [[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]]
    return refine_mesh(TriangleMesh(v, [[0, 1, 2], [0, 2, 3]]), 1.0)


def _tilted_map(center_z: float) -> LMap:
    """A 0.1-slope map whose surface passes z = 2 at its centre, with its frame origin at ``center_z``."""
    lm = LMap([0.0, 0.0, center_z], np.eye(3), 1.0, 8)
    x1, _x2 = lm.coordinates()
    return lm.replace(heights=2.0 - center_z + 0.1 * x1)


def test_drape_follows_the_map_surface_wherever_the_map_frame_sits():
    """The draped vertices lie on the map surface whether the map's frame origin is on it or 20 m above.

    A map's heights are relative to its centre V; the loop moves V with the landmark solution, so V
    need not lie on the surface.
    """
    plane = _plane()
    for z in (0.0, 2.0, 20.0):
        lm = _tilted_map(z)
        v = drape_shape(plane, [lm]).vertices
        inside = (np.abs(v[:, 0]) <= 8) & (np.abs(v[:, 1]) <= 8)
        np.testing.assert_allclose(v[inside, 2], 2.0 + 0.1 * v[inside, 0], atol=1e-9)
        far = (np.abs(v[:, 0]) > 9.5) | (np.abs(v[:, 1]) > 9.5)
        assert np.all(v[far, 2] == 0.0)


def test_drape_leaves_the_far_side_of_a_closed_body_alone():
    """A vertex far from the map surface along u3 (the other side of a body) is not under the map."""
    plane = _plane(10.0)
    far_side = TriangleMesh(plane.vertices - np.array([0.0, 0.0, 40.0]), plane.triangles)
    lm = _tilted_map(0.0)
    np.testing.assert_array_equal(drape_shape(far_side, [lm]).vertices, far_side.vertices)
