import cv2
import numpy as np
import pytest

from tsjax import perception


def _rect_mask(center_rc, length, width, yaw_deg, size=(96, 128)):
  """A filled rectangle whose long side points along table yaw ``yaw_deg``."""
  mask = np.zeros(size, np.uint8)
  # Table yaw -> image direction: table (cos, sin) = (dx, dy); row = -dx, col = -dy.
  t = np.radians(yaw_deg)
  d_row, d_col = -np.cos(t), -np.sin(t)
  angle_img = np.degrees(np.arctan2(d_row, d_col))  # from +col towards +row
  box = cv2.boxPoints(((center_rc[1], center_rc[0]), (length, width), angle_img))
  cv2.fillPoly(mask, [np.round(box).astype(np.int32)], 1)
  return mask.astype(bool)


@pytest.mark.parametrize("yaw", [0.0, 30.0, 90.0, 135.0])
def test_fit_ellipse_recovers_major_axis(yaw):
  e = perception.fit_ellipse(_rect_mask((48, 64), 40, 10, yaw))
  diff = (e.major_yaw_deg - yaw + 90.0) % 180.0 - 90.0
  assert abs(diff) < 3.0
  assert e.major > 2 * e.minor
  assert abs(e.center[0] - 48) < 1.5 and abs(e.center[1] - 64) < 1.5


def test_rotation_bins():
  assert perception.rotation_bin(2.0, 2) == 0
  assert perception.rotation_bin(88.0, 2) == 1
  assert perception.rotation_bin(178.0, 2) == 0
  assert perception.rotation_bin(44.0, 4) == 1


def test_empty_mask_is_an_error():
  with pytest.raises(ValueError, match="empty"):
    perception.fit_ellipse(np.zeros((8, 8), bool))


def test_tiny_mask_falls_back():
  m = np.zeros((10, 10), bool)
  m[4, 3:6] = True
  e = perception.fit_ellipse(m)
  assert e.major >= e.minor
