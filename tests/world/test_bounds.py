"""The one off-table rule: an object's true shape at its full pose, on hand-made bodies whose
extents are worked out by hand."""

import math

import numpy as np
import pytest

from tsjax import geometry
from tsjax.world import bounds
from tsjax.world.scene import Instance, Part, PlacedObject, Scene


def _box(length, width, height):
  """A box resting on the table, its long side along its body x."""
  part = Part("box", (length / 2, width / 2, height / 2), (0.0, 0.0, height / 2))
  return Instance("box", 0, (part,), 0.2, (length, width), height)


def _disc(radius, height):
  """A flat cylinder (24 rim points, one at body angle 0) resting on the table."""
  part = Part("cylinder", (radius, height / 2), (0.0, 0.0, height / 2))
  return Instance("coaster", 0, (part,), 0.05, (2 * radius, 2 * radius), height)


def test_body_points_are_the_parts_at_the_full_pose():
  """A 10 x 4 x 2 cm box at (0.1, -0.2), yaw 90°: its x extent is the width, its y extent
  the length; laid on its side (90° about x) its height runs along y."""
  p = bounds.body_points(PlacedObject(_box(0.10, 0.04, 0.02), 0.1, -0.2, 90.0))
  np.testing.assert_allclose(p.min(0), [0.08, -0.25, 0.0], atol=1e-12)
  np.testing.assert_allclose(p.max(0), [0.12, -0.15, 0.02], atol=1e-12)
  side = geometry.quat_axis_angle((1.0, 0.0, 0.0), math.pi / 2)
  p = bounds.body_points(PlacedObject(_box(0.10, 0.04, 0.02), 0.0, 0.0, 0.0, 0.02, side))
  np.testing.assert_allclose(p.min(0), [-0.05, -0.02, 0.0], atol=1e-12)
  np.testing.assert_allclose(p.max(0), [0.05, 0.0, 0.04], atol=1e-12)


@pytest.mark.parametrize("yaw,half", [(0.0, 0.05), (90.0, 0.02),
                                      (45.0, 0.07 / math.sqrt(2))])
def test_off_workspace_at_the_table_edge(yaw, half):
  """The 10 x 4 cm box reaches ``half`` along x at ``yaw``: 1 mm inside the edge x = 0.3 it
  is on the table, 1 mm past it off, and within a 2 mm tolerance on again."""
  box = _box(0.10, 0.04, 0.02)
  inside = Scene("office", (PlacedObject(box, 0.3 - half - 0.001, 0.0, yaw),))
  past = Scene("office", (PlacedObject(box, 0.3 - half + 0.001, 0.0, yaw),))
  assert bounds.off_workspace(inside) == []
  assert bounds.off_workspace(past) == [0]
  assert bounds.off_workspace(past, tolerance=0.002) == []
  near = Scene("office", (PlacedObject(box, 0.0, -0.4 + half + 0.001, yaw + 90.0),))
  assert bounds.off_workspace(near) == [] and bounds.off_workspace(near, -0.002) == [0]


def test_off_workspace_measures_the_true_shape_not_the_footprint_box():
  """A disc of radius 5 cm turned by 45° (a rim point at 0°): its centre 5.2 cm from the
  edge, the rim stays 2 mm on the table although its footprint box's corner reaches
  5·√2 = 7.1 cm; its centre 4.8 cm from the edge, the rim is 2 mm past it."""
  disc = _disc(0.05, 0.005)
  on = Scene("coffee", (PlacedObject(disc, 0.3 - 0.052, 0.0, 45.0),))
  off = Scene("coffee", (PlacedObject(disc, 0.3 - 0.048, 0.0, 45.0),))
  assert bounds.off_workspace(on) == [] and bounds.off_workspace(off) == [0]


def test_off_workspace_of_boxes_along_the_axes():
  """Boxes 10 x 6 cm at yaw 0 and 90: the body is its box, so it is off exactly where the
  box passes the edge."""
  box = _box(0.1, 0.06, 0.04)
  scene = Scene("mixed", (PlacedObject(box, 0.0, 0.0, 0.0),
                          PlacedObject(box, 0.26, 0.0, 0.0),  # reaches x = 0.31
                          PlacedObject(box, 0.0, 0.36, 0.0),  # y to 0.39: inside
                          PlacedObject(box, 0.0, 0.36, 90.0)))  # y to 0.41: off
  assert bounds.off_workspace(scene) == [1, 3]
