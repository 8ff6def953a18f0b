"""The part builders: bounding points of a part, hull triangulation."""

import numpy as np

from tsjax.world import shapes
from tsjax.world.scene import Part


def test_hull_faces_of_a_cube_point_outwards():
  cube = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)] + [(0.5, 0.5, 0.5)]
  faces = shapes.hull_faces(cube)
  assert faces.shape == (12, 3)
  assert 8 not in faces  # the interior point
  v = np.asarray(cube, float)
  n = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
  assert np.all(((v[faces[:, 0]] - 0.5) * n).sum(1) > 0)


def test_part_points_of_a_cylinder_along_x():
  p = Part("cylinder", (0.01, 0.05), (0.0, 0.0, 0.01), shapes.Q_X)
  pts = shapes.part_points(p)
  np.testing.assert_allclose(pts.min(0), (-0.05, -0.01, 0.0), atol=1e-9)
  np.testing.assert_allclose(pts.max(0), (0.05, 0.01, 0.02), atol=1e-9)
