"""The one camera model of tsjax: a fixed pinhole camera looking straight down at the table.

Table frame: x, y on the table surface (metres, origin at the table centre), z up from the
surface. "Front" is -x (the robot's and viewer's side), "left" is +y. The image is what a
person at the front sees from above: row 0 is the far edge (+x), column 0 is the left (+y).

Every module converts table metres <-> pixels <-> grid cells through these functions and
never re-derives them. Because the image plane is parallel to the table, the map from the
table plane (z = 0) to pixels is affine; points above the table project further out by the
factor ``HEIGHT / (HEIGHT - z)`` (see ``project``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

HEIGHT = 1.2  # camera centre above the table surface, metres
VIEW_X = 0.35  # half extent of the view along table x at z = 0 (rows), metres
VIEW_Y = VIEW_X * 4.0 / 3.0  # half extent along table y (columns), metres; 3:4 aspect
TABLE_X = (-0.3, 0.3)  # default table (workspace) extent, metres
TABLE_Y = (-0.4, 0.4)
DEFAULT_SIZE = (96, 128)  # (H, W) pixels; the paper preset uses (360, 480)
DEFAULT_GRID = (12, 16)  # (Hg, Wg) placement grid rows and columns
NEAR, FAR = 0.05, 3.0  # clipping planes for the renderers, metres


class Intrinsics(NamedTuple):
  height: int  # H pixels
  width: int  # W pixels
  fy: float  # focal length in pixels along rows
  fx: float  # focal length in pixels along columns
  fovy_deg: float  # vertical field of view, degrees (rows span table x)


def intrinsics(size: tuple[int, int] = DEFAULT_SIZE) -> Intrinsics:
  """Pinhole intrinsics for an image of ``size`` = (H, W) that frames the view extents."""
  h, w = size
  fy = (h / 2.0) * HEIGHT / VIEW_X
  fx = (w / 2.0) * HEIGHT / VIEW_Y
  fovy = 2.0 * math.degrees(math.atan(VIEW_X / HEIGHT))
  return Intrinsics(h, w, fy, fx, fovy)


def table_to_pixel(x, y, size: tuple[int, int] = DEFAULT_SIZE):
  """Table-plane metres (z = 0) -> continuous pixel (row, col); pixel centres at k + 0.5."""
  h, w = size
  row = (VIEW_X - np.asarray(x)) / (2 * VIEW_X) * h
  col = (VIEW_Y - np.asarray(y)) / (2 * VIEW_Y) * w
  return row, col


def pixel_to_table(row, col, size: tuple[int, int] = DEFAULT_SIZE):
  """Continuous pixel (row, col) -> table-plane metres (x, y); inverse of table_to_pixel."""
  h, w = size
  x = VIEW_X - np.asarray(row) / h * (2 * VIEW_X)
  y = VIEW_Y - np.asarray(col) / w * (2 * VIEW_Y)
  return x, y


def project(x, y, z, size: tuple[int, int] = DEFAULT_SIZE):
  """A 3-D point in the table frame -> continuous pixel (row, col) through the pinhole."""
  s = HEIGHT / (HEIGHT - np.asarray(z))
  return table_to_pixel(np.asarray(x) * s, np.asarray(y) * s, size)


def pixel_to_table_at_height(row, col, z, size: tuple[int, int] = DEFAULT_SIZE):
  """Continuous pixel (row, col) of a point at height ``z`` -> its table (x, y): the
  inverse of ``project`` for a known height."""
  x0, y0 = pixel_to_table(row, col, size)
  s = (HEIGHT - np.asarray(z)) / HEIGHT
  return x0 * s, y0 * s


def metres_per_pixel(size: tuple[int, int] = DEFAULT_SIZE) -> tuple[float, float]:
  """(metres per row, metres per column) on the table plane."""
  h, w = size
  return 2 * VIEW_X / h, 2 * VIEW_Y / w


def cell_center_pixel(row, col, size: tuple[int, int] = DEFAULT_SIZE,
                      grid: tuple[int, int] = DEFAULT_GRID):
  """Grid cell (row, col) -> its centre as a continuous pixel (row, col)."""
  h, w = size
  hg, wg = grid
  return (np.asarray(row) + 0.5) * h / hg, (np.asarray(col) + 0.5) * w / wg


def cell_to_table(row, col, size: tuple[int, int] = DEFAULT_SIZE,
                  grid: tuple[int, int] = DEFAULT_GRID):
  """Grid cell -> table metres (x, y) of its centre."""
  return pixel_to_table(*cell_center_pixel(row, col, size, grid), size)


def table_to_cell(x, y, size: tuple[int, int] = DEFAULT_SIZE,
                  grid: tuple[int, int] = DEFAULT_GRID):
  """Table metres -> the grid cell (row, col) that contains the point, clipped to the grid."""
  h, w = size
  hg, wg = grid
  r, c = table_to_pixel(x, y, size)
  gr = np.clip(np.floor(np.asarray(r) * hg / h), 0, hg - 1).astype(np.int32)
  gc = np.clip(np.floor(np.asarray(c) * wg / w), 0, wg - 1).astype(np.int32)
  return gr, gc


def image_angle_to_yaw(theta_img_deg):
  """Angle of a direction in the image (degrees, from the +column axis towards +row, as
  OpenCV's ellipse angles are measured) -> the same direction's angle in the table frame
  (degrees from +x towards +y).

  +col is -y and +row is -x, so the image direction (dc, dr) = (cos t, sin t) is the table
  direction (dx, dy) = (-sin t, -cos t), whose angle is atan2(-cos t, -sin t) = -90 - t.
  """
  return (-90.0 - np.asarray(theta_img_deg) + 180.0) % 360.0 - 180.0


def bin_angle_deg(rot_bin, num_bins: int):
  """Rotation bin -> angle of the object's major axis from the table's x axis, degrees.

  Bins split the 180 degrees an ellipse axis can take: bin 0 aligns the major axis with x,
  and with R = 2 bin 1 aligns it with y (the published code's phi and phi + 90).
  """
  return np.asarray(rot_bin) * 180.0 / num_bins


def eye_target_up():
  """Camera pose in the table frame for the renderers: eye, look-at target and up vector.

  Up is +x so that image row 0 is the far edge; the image's right is then -y.
  """
  return (0.0, 0.0, HEIGHT), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)
