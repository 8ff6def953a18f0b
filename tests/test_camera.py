import numpy as np

from tsjax import camera


def test_table_pixel_round_trip():
  rng = np.random.default_rng(0)
  x = rng.uniform(-0.3, 0.3, 50)
  y = rng.uniform(-0.4, 0.4, 50)
  for size in [(96, 128), (360, 480)]:
    r, c = camera.table_to_pixel(x, y, size)
    x2, y2 = camera.pixel_to_table(r, c, size)
    np.testing.assert_allclose(x2, x, atol=1e-12)
    np.testing.assert_allclose(y2, y, atol=1e-12)


def test_orientation_far_edge_on_top_left_is_plus_y():
  r_far, _ = camera.table_to_pixel(0.3, 0.0)
  r_near, _ = camera.table_to_pixel(-0.3, 0.0)
  _, c_left = camera.table_to_pixel(0.0, 0.4)
  _, c_right = camera.table_to_pixel(0.0, -0.4)
  assert r_far < r_near and c_left < c_right
  # The table centre is the image centre.
  np.testing.assert_allclose(camera.table_to_pixel(0.0, 0.0), (48.0, 64.0))


def test_cells_cover_the_image_and_round_trip():
  hg, wg = camera.DEFAULT_GRID
  rows, cols = np.meshgrid(np.arange(hg), np.arange(wg), indexing="ij")
  x, y = camera.cell_to_table(rows, cols)
  r2, c2 = camera.table_to_cell(x, y)
  np.testing.assert_array_equal(r2, rows)
  np.testing.assert_array_equal(c2, cols)


def test_projection_of_raised_points_moves_outwards():
  r0, c0 = camera.project(0.2, 0.2, 0.0)
  r1, c1 = camera.project(0.2, 0.2, 0.1)
  assert r1 < r0 and c1 < c0  # further from the centre (48, 64), towards the top-left


def test_image_angle_to_yaw():
  # Image +col is table -y (yaw -90); image +row is table -x (yaw 180 == -180).
  np.testing.assert_allclose(camera.image_angle_to_yaw(0.0), -90.0)
  assert abs(abs(camera.image_angle_to_yaw(90.0)) - 180.0) < 1e-9
