"""Ellipse fits of object masks (OpenCV) -> base angles (paper §V-B).

The ellipse fit gives each object its default rotation axis: rotation bins are measured
from the major axis (see ``tsjax.camera.bin_angle_deg``). With a depth image the
axis is fitted to the object's footprint (``to_footprint``: the mask back-projected onto
the table), not to the mask: off the optical axis the camera sees a tall object's side, which
skews its mask's ellipse by up to 25° (a laptop's screen) or more (a mug). A footprint
about as wide as long (a square coaster) takes its minimum-area rectangle's side instead of
its ellipse's angle, which is noise there (``ISOTROPIC``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import cv2
import numpy as np

from tsjax import camera


class Ellipse(NamedTuple):
  center: tuple[float, float]  # (row, col) continuous pixel of the mask's centroid
  major: float  # full major axis length, pixels
  minor: float  # full minor axis length, pixels
  major_yaw_deg: float  # angle of the major axis from the table's +x axis, in [0, 180)


def mask_center(mask: np.ndarray) -> tuple[float, float]:
  """(row, col) continuous centroid of a non-empty boolean mask (pixel k spans [k, k + 1))."""
  rows, cols = np.nonzero(mask)
  return float(rows.mean()) + 0.5, float(cols.mean()) + 0.5


def _moments(points: np.ndarray) -> tuple[float, float, float]:
  """(major, minor, image angle) of the second moments of pixel points [n, 2] = (col, row),
  each a unit square (variance 1/12 along each axis); see ``moment_ellipse``."""
  cov = np.cov(points, rowvar=False, bias=True) if len(points) > 1 else np.zeros((2, 2))
  vals, vecs = np.linalg.eigh(cov + np.eye(2) / 12.0)
  angle = math.degrees(math.atan2(vecs[1, -1], vecs[0, -1]))
  return 4.0 * math.sqrt(vals[-1]), 4.0 * math.sqrt(vals[0]), angle


def moment_ellipse(mask: np.ndarray) -> tuple[float, float, float]:
  """(major, minor, image angle) of the ellipse with a non-empty mask's second moments:
  full axis lengths 4·sqrt(eigenvalue) of the pixel covariance (a pixel counts as a unit
  square, variance 1/12 along each axis), the angle of the major axis in degrees from +col
  towards +row (OpenCV's convention)."""
  rows, cols = np.nonzero(mask)
  return _moments(np.stack([cols, rows], axis=1).astype(np.float64))


def to_footprint(points: np.ndarray, depth: np.ndarray) -> np.ndarray:
  """Pixel points [n, 2] = (col, row) of a depth image [H, W] (pixel k spans [k, k + 1))
  -> where the camera would see the table point under each: [n, 2] continuous (col, row).

  A top-down pinhole camera shows a point at height z further from the optical axis by
  ``camera.HEIGHT / (camera.HEIGHT - z)``; this undoes it, so a box's visible side falls
  onto its edge and a laptop's raised screen onto its footprint, an orthographic top view
  in the image's own pixel grid. A flat object only shrinks uniformly (by under 1 % at
  1 cm), which leaves its ellipse's angle as it was.
  """
  size = depth.shape
  cols, rows = points[:, 0], points[:, 1]
  d = depth[np.clip(rows.astype(int), 0, size[0] - 1), np.clip(cols.astype(int), 0, size[1] - 1)]
  z = camera.HEIGHT - np.clip(d, 0.0, camera.HEIGHT)  # height above the table, in [0, HEIGHT]
  x, y = camera.pixel_to_table_at_height(rows + 0.5, cols + 0.5, z, size)
  r, c = camera.table_to_pixel(x, y, size)
  return np.stack([c - 0.5, r - 0.5], axis=1)


ISOTROPIC = 0.9  # minor / major at which an ellipse's angle says nothing (squares, discs)


def _rect_angle(contour: np.ndarray) -> float:
  """Image angle (degrees, from +col towards +row) of the longer side of the minimum-area
  rectangle around contour points [n, 2] = (col, row) (cv2.minAreaRect); for a square,
  one of its sides."""
  (_, _), (w, h), angle = cv2.minAreaRect(contour.astype(np.float32))
  return float(angle) if w >= h else float(angle) + 90.0


def fit_ellipse(mask: np.ndarray, depth: np.ndarray | None = None) -> Ellipse:
  """Least-squares ellipse fit of one object's boolean mask [H, W] (cv2.fitEllipse on the
  largest contour, paper §V-B). With ``depth`` [H, W] (metres from the camera) the contour
  and the pixels are first carried onto the object's footprint (``to_footprint``), so the
  axes and the angle are the footprint's: off the optical axis the camera sees a tall
  object's side, which skews its mask's ellipse (a laptop's by up to 25°); the centre
  stays the mask's centroid, where the patches are cut and pasted.

  A mask too small for a fit (a contour of < 5 points), one whose contour OpenCV can only
  fit after jittering it at random (``_contour_fit``), or one so thin that the fit
  degenerates (a knife seen edge-on: OpenCV can return axes of 1 and 0 pixels at an
  arbitrary angle), gets the ellipse of its second moments (``moment_ellipse``) instead:
  the fit is used only when finite, at least a pixel across, and no shorter than half the
  moments' major axis. The result is a function of the mask (and depth) alone.

  An ellipse with minor ≥ ``ISOTROPIC``·major has no meaningful angle: a square coaster's
  came out anywhere in 0–45° of its sides, so "bin 0" never squared it with the table.
  There the angle is that of the minimum-area rectangle's longer side (``_rect_angle``),
  which for a square is one of its sides and for a disc is as arbitrary as before.

  Raises:
    ValueError: if the mask is empty, or ``depth`` is not the mask's shape.
  """
  mask = np.asarray(mask, bool)
  if not mask.any():
    raise ValueError("fit_ellipse: the mask is empty")
  if depth is not None and np.shape(depth) != mask.shape:
    raise ValueError(f"fit_ellipse: depth {np.shape(depth)} and mask {mask.shape} differ")
  center = mask_center(mask)
  rows, cols = np.nonzero(mask)
  pixels = np.stack([cols, rows], axis=1).astype(np.float64)
  contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                 cv2.CHAIN_APPROX_NONE)
  contour = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
  if depth is not None:
    depth = np.asarray(depth, np.float64)
    pixels, contour = to_footprint(pixels, depth), to_footprint(contour, depth)
  moments = _moments(pixels)
  major, minor, major_img = moments
  box = _contour_fit(contour) if len(contour) >= 5 else None
  if box is not None:
    (_, _), (d1, d2), angle = box
    # OpenCV's angle rotates the first axis (length d1) from +col towards +row.
    fit = (d1, d2, angle) if d1 >= d2 else (d2, d1, angle + 90.0)
    if all(map(math.isfinite, fit)) and fit[1] >= 1.0 and fit[0] >= 0.5 * moments[0]:
      major, minor, major_img = fit
  if minor >= ISOTROPIC * major and len(contour) >= 3:
    major_img = _rect_angle(contour)
  yaw = float(camera.image_angle_to_yaw(major_img)) % 180.0
  return Ellipse(center, float(major), float(minor), yaw)


def _contour_fit(contour: np.ndarray):
  """``cv2.fitEllipse`` of a contour [n, 2] (n >= 5), or None where it is degenerate.

  On a contour of nearly collinear points (a pen 1 px wide) OpenCV jitters the points with
  its global random generator and fits again, so the result depended on how many such fits
  the process had made before (one cached patch of the policy differed between two runs of
  the same job). Fitted under two seeds, a contour whose fit is the same both times is one
  OpenCV fits as it is; one whose fits differ is degenerate, and gets the moments.
  """
  points = contour.astype(np.float32)
  fits = []
  for seed in (0, 1):
    cv2.setRNGSeed(seed)
    fits.append(cv2.fitEllipse(points))
  return fits[0] if fits[0] == fits[1] else None


def axis_rotation(current_major_yaw_deg: float, target_major_yaw_deg: float) -> float:
  """The rotation about z, in (-90, 90] degrees, that takes a major axis at the current yaw
  to the target yaw. An axis is a line, so r and r + 180 both do it; the smaller wins. The
  patches (``object_patches``) and the robot (``tsjax.robot.place_rotation``) both
  turn by it, so an object that is not symmetric end to end (scissors, a spoon) is not
  predicted the wrong way round."""
  d = float(target_major_yaw_deg) - float(current_major_yaw_deg)
  return 90.0 - (90.0 - d) % 180.0


def rotation_bin(major_yaw_deg: float, num_bins: int) -> int:
  """The rotation bin nearest to a major-axis angle (degrees from table +x, mod 180)."""
  step = 180.0 / num_bins
  return int(np.round((major_yaw_deg % 180.0) / step)) % num_bins
