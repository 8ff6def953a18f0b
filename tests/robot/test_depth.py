"""The depth image in the table frame: back-projection at a height, and an object's mask."""

import numpy as np
import pytest

from tsjax import camera
from tsjax.robot.depth import backproject, object_mask
from tsjax.robot.types import PlanError

from robot_scenes import SIZE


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
