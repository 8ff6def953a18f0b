"""tsjax.ellipse: ellipse fits of masks, their footprints with depth, rotation bins."""

import math

import cv2
import numpy as np
import pytest

from tsjax import ellipse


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
  e = ellipse.fit_ellipse(_rect_mask((48, 64), 40, 10, yaw))
  diff = (e.major_yaw_deg - yaw + 90.0) % 180.0 - 90.0
  assert abs(diff) < 3.0
  assert e.major > 2 * e.minor
  assert abs(e.center[0] - 48) < 1.5 and abs(e.center[1] - 64) < 1.5


@pytest.mark.parametrize("yaw", [10.0, 25.0, 40.0, 70.0])
def test_a_square_gets_one_of_its_sides(yaw):
  """A square's ellipse is a circle and its fitted angle is noise (a square coaster's came
  out up to 45° off its sides); the minimum-area rectangle's is a side, so bins 0 and 1
  square it with the table."""
  e = ellipse.fit_ellipse(_rect_mask((48, 64), 24, 24, yaw))
  assert e.minor >= ellipse.ISOTROPIC * e.major
  assert abs((e.major_yaw_deg - yaw + 45.0) % 90.0 - 45.0) < 3.0


def test_an_oblong_keeps_its_ellipse_axis():
  """Below ``ISOTROPIC`` the ellipse decides: a 20 × 16 rectangle points along its long side,
  not along whichever side the rectangle fit lists first."""
  for yaw in (15.0, 60.0, 120.0):
    e = ellipse.fit_ellipse(_rect_mask((48, 64), 20, 16, yaw))
    assert e.minor < ellipse.ISOTROPIC * e.major
    assert abs((e.major_yaw_deg - yaw + 90.0) % 180.0 - 90.0) < 4.0


@pytest.mark.parametrize("yaw", [0.0, 90.0])
@pytest.mark.parametrize("width", [1, 2])
def test_thin_masks_keep_their_axis(yaw, width):
  """A knife seen edge-on is a bar 1-2 px wide; OpenCV's fit of such a contour can
  degenerate (axes 1 and 0 px at angle 0, i.e. the wrong axis for a bar along the
  columns), and the second-moment ellipse takes over."""
  m = np.zeros((96, 128), bool)
  if yaw == 0.0:  # along table x: the image rows
    m[20:50, 60:60 + width] = True
  else:
    m[40:40 + width, 30:60] = True
  e = ellipse.fit_ellipse(m)
  diff = (e.major_yaw_deg - yaw + 90.0) % 180.0 - 90.0
  assert abs(diff) < 1.0
  assert e.major == pytest.approx(30.0 * 2 / np.sqrt(3), rel=0.1) and e.minor < 3.0


def test_moment_ellipse_of_a_filled_rectangle():
  """Second moments of a 40 × 10 rectangle: variances (40² - 1)/12 + 1/12 and (10² - 1)/12
  + 1/12 along its sides, full axes 4·sqrt(var) = 80/sqrt(3) and 20/sqrt(3) (the
  ellipse with a rectangle's moments is longer than the rectangle)."""
  m = np.zeros((96, 128), bool)
  m[40:50, 20:60] = True  # 10 rows, 40 columns: long along +col
  major, minor, angle = ellipse.moment_ellipse(m)
  assert major == pytest.approx(80 / np.sqrt(3)) and minor == pytest.approx(20 / np.sqrt(3))
  assert abs((angle + 90.0) % 180.0 - 90.0) < 1e-6


@pytest.mark.parametrize("current, target, expected", [
    (30.0, 0.0, -30.0), (150.0, 0.0, 30.0), (150.0, 90.0, -60.0), (10.0, 90.0, 80.0),
    (0.0, 90.0, 90.0), (90.0, 0.0, 90.0), (179.0, 0.0, 1.0)])
def test_axis_rotation_takes_the_smaller_turn(current, target, expected):
  assert ellipse.axis_rotation(current, target) == pytest.approx(expected)


def test_rotation_bins():
  assert ellipse.rotation_bin(2.0, 2) == 0
  assert ellipse.rotation_bin(88.0, 2) == 1
  assert ellipse.rotation_bin(178.0, 2) == 0
  assert ellipse.rotation_bin(44.0, 4) == 1


def test_empty_mask_is_an_error():
  with pytest.raises(ValueError, match="empty"):
    ellipse.fit_ellipse(np.zeros((8, 8), bool))


def test_tiny_mask_falls_back():
  m = np.zeros((10, 10), bool)
  m[4, 3:6] = True
  e = ellipse.fit_ellipse(m)
  assert e.major >= e.minor


def _axis_error(yaw_deg: float, body_yaw_deg: float) -> float:
  """Degrees between an ellipse's major axis and the nearest body axis (mod 90)."""
  d = (yaw_deg - body_yaw_deg) % 90.0
  return min(d, 90.0 - d)


def _render_alone(category, x, y, yaw):
  from tsjax import render
  from tsjax import camera
  from tsjax.world import objects, physics
  from tsjax.world.scene import PlacedObject, Scene
  inst = objects.instances(category)[0]
  scene = physics.settle(Scene("office", (PlacedObject(inst, x, y, yaw),)))
  return render.render(scene, camera.DEFAULT_SIZE, "pybullet")


def test_depth_footprint_removes_the_perspective_skew_of_a_tall_object(monkeypatch):
  """A laptop (raised screen) and a mug off the optical axis: the camera sees their sides,
  which turns the mask's ellipse by 10-25°; the footprint's is within 3° of the body. (The
  laptop's mask is near-isotropic there, so ``plain`` is the ellipse's angle with the
  rectangle rule switched off.)"""
  for category, x, y in (("laptop", -0.15, -0.25), ("laptop", 0.15, -0.25), ("mug", -0.15, 0.25)):
    obs = _render_alone(category, x, y, 0.0)
    mask = obs.seg == 1
    with monkeypatch.context() as m:
      m.setattr(ellipse, "ISOTROPIC", math.inf)
      plain = _axis_error(ellipse.fit_ellipse(mask).major_yaw_deg, 0.0)
    e = ellipse.fit_ellipse(mask, obs.depth)
    assert plain > 10.0, (category, plain)
    assert _axis_error(e.major_yaw_deg, 0.0) < 3.0, (category, e.major_yaw_deg)
    assert e.center == ellipse.mask_center(mask)  # patches are still cut at the centroid


def test_depth_footprint_keeps_a_flat_object_on_its_axis():
  """A book (a few cm thick) and a knife: the footprint's axis stays on the body axis,
  and its length is the mask's to a few per cent."""
  for category, x, y, yaw in (("book", 0.15, 0.25, 0.0), ("book", -0.2, 0.1, 30.0),
                              ("knife", -0.15, -0.25, 60.0)):
    obs = _render_alone(category, x, y, yaw)
    mask = obs.seg == 1
    plain, deep = ellipse.fit_ellipse(mask), ellipse.fit_ellipse(mask, obs.depth)
    assert _axis_error(deep.major_yaw_deg, yaw) < 1.0, (category, deep.major_yaw_deg)
    assert deep.major == pytest.approx(plain.major, rel=0.05)
  with pytest.raises(ValueError, match="depth"):
    ellipse.fit_ellipse(mask, obs.depth[:-1])


def _pen_mask():
  """A pen seen from above at 96×128 (from the quick dataset): a column of 18 pixels and
  one pixel beside its end, a contour OpenCV fits only after jittering it at random."""
  m = np.zeros((96, 128), bool)
  m[32:50, 68] = True
  m[49, 69] = True
  return m


def test_a_degenerate_contour_gets_the_moments_whatever_came_before():
  m = _pen_mask()
  contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL,
                                 cv2.CHAIN_APPROX_NONE)
  points = contours[0].reshape(-1, 2).astype(np.float32)
  cv2.setRNGSeed(3)
  a = cv2.fitEllipse(points)
  cv2.setRNGSeed(4)
  assert cv2.fitEllipse(points) != a  # OpenCV's own fit depends on its generator here
  fits = set()
  for seed in range(16):  # what earlier fits in the process left behind: before, seeds 10
    cv2.setRNGSeed(seed)  # and 12 made OpenCV's fit a 630 and an 800 px ellipse, accepted
    fits.add(ellipse.fit_ellipse(m))
  assert len(fits) == 1
  major, minor, angle = ellipse.moment_ellipse(m)
  e = fits.pop()
  assert (e.major, e.minor) == (major, minor)
  assert e.major_yaw_deg == pytest.approx(
      float(ellipse.camera.image_angle_to_yaw(angle)) % 180.0)


def test_a_regular_contour_keeps_opencvs_fit():
  m = _rect_mask((40, 60), 30, 9, 30.0)
  contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL,
                                 cv2.CHAIN_APPROX_NONE)
  (_, _), (d1, d2), _ = cv2.fitEllipse(contours[0].reshape(-1, 2).astype(np.float32))
  e = ellipse.fit_ellipse(m)
  assert e.major == pytest.approx(max(d1, d2)) and e.minor == pytest.approx(min(d1, d2))
