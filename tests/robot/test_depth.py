"""The depth image in the table frame: back-projection at a height, and an object's mask."""

import numpy as np
import pytest

from tsjax import camera
from tsjax.robot.depth import backproject, object_mask, outward_normals
from tsjax.robot.types import PlanError

from robot_scenes import SIZE, add_disc


def test_back_projection_inverts_the_camera():
  x, y, z = 0.21, -0.33, 0.12
  row, col = camera.project(x, y, z, SIZE)
  assert camera.pixel_to_table_at_height(row, col, z, SIZE) == pytest.approx((x, y))
  # At the table plane it is the camera's own inverse.
  assert camera.pixel_to_table_at_height(10.0, 20.0, 0.0, SIZE) == pytest.approx(
      camera.pixel_to_table(10.0, 20.0, SIZE))


def test_backproject_puts_each_pixel_at_its_height():
  """A flat top 5 cm up, and depth beyond the table (clipped to the table) in the first
  rows: every pixel centre's point projects back onto that pixel centre."""
  depth = np.full(SIZE, camera.HEIGHT - 0.05)
  depth[:10] = camera.HEIGHT + 0.01
  xy, heights = backproject(depth)
  assert xy.shape == SIZE + (2,) and heights.shape == SIZE
  assert np.all(heights[:10] == 0.0)
  assert heights[10:] == pytest.approx(0.05, abs=1e-12)
  for r, c in ((5, 7), (120, 160), (200, 30)):
    row, col = camera.project(xy[r, c, 0], xy[r, c, 1], heights[r, c], SIZE)
    assert (row, col) == pytest.approx((r + 0.5, c + 0.5), abs=1e-9)


def test_object_mask_refuses_what_it_cannot_see():
  seg = np.zeros(SIZE, np.int16)
  seg[10:20, 30:40] = 2
  depth = np.full(SIZE, camera.HEIGHT)
  mask = object_mask(seg, depth, 1)
  assert mask.sum() == 100 and mask[15, 35]
  with pytest.raises(PlanError, match="object 0 is not visible"):
    object_mask(seg, depth, 0)
  with pytest.raises(PlanError, match="same"):
    object_mask(seg, depth[:-1], 1)


@pytest.mark.parametrize("size", [camera.DEFAULT_SIZE, SIZE])
def test_outward_normals_of_a_disc_point_away_from_its_centre(size):
  """At the outline pixels of a 3.8 cm disc's top the normal is radial: within 10 degrees
  at the closed loop's 7.3 mm pixels, the blur (11 mm) smoothing their staircase."""
  seg = np.zeros(size, np.int16)
  depth = np.full(size, camera.HEIGHT, np.float32)
  x0, y0, r = 0.05, -0.1, 0.038
  add_disc(seg, depth, x0, y0, r, 0.1, 1)
  xy, h = backproject(depth)
  mask = seg == 1
  pixel_m = camera.metres_per_pixel(size)[0]
  n = outward_normals(h, mask, 0.011 / pixel_m)
  inner = mask[1:-1, 1:-1] & mask[:-2, 1:-1] & mask[2:, 1:-1] & mask[1:-1, :-2] & mask[1:-1, 2:]
  outline = mask & ~np.pad(inner, 1)
  radial = xy[outline] - (x0, y0)
  radial /= np.linalg.norm(radial, axis=1, keepdims=True)
  angle = np.degrees(np.arccos(np.clip(np.sum(n[outline] * radial, axis=1), -1.0, 1.0)))
  assert outline.sum() > 20 and angle.max() < 10.0 and angle.mean() < 5.0
  assert np.all(n[0, 0] == 0.0)  # far from the object the map is flat
