"""Perception: object masks -> ellipse fits (OpenCV) -> base angles (paper §V-B).

The ellipse fit gives each object its default rotation axis: rotation bins are measured
from the major axis (see ``tsjax.render.camera.bin_angle_deg``).
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from tsjax.render import camera


class Ellipse(NamedTuple):
  center: tuple[float, float]  # (row, col) continuous pixel of the mask's centroid
  major: float  # full major axis length, pixels
  minor: float  # full minor axis length, pixels
  major_yaw_deg: float  # angle of the major axis from the table's +x axis, in [0, 180)


def fit_ellipse(mask: np.ndarray) -> Ellipse:
  """Least-squares ellipse fit of one object's boolean mask [H, W] (cv2.fitEllipse on the
  largest contour), falling back to cv2.minAreaRect for masks too small to fit.

  Raises:
    ValueError: if the mask is empty.
  """
  mask = np.asarray(mask, bool)
  rows, cols = np.nonzero(mask)
  if rows.size == 0:
    raise ValueError("fit_ellipse: the mask is empty")
  center = (float(rows.mean()) + 0.5, float(cols.mean()) + 0.5)
  contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                 cv2.CHAIN_APPROX_NONE)
  contour = max(contours, key=cv2.contourArea)
  if len(contour) >= 5:
    (_, _), (d1, d2), angle = cv2.fitEllipse(contour)
  else:
    points = np.stack([cols, rows], axis=1).astype(np.float32)
    (_, _), (d1, d2), angle = cv2.minAreaRect(points)
  # OpenCV's angle rotates the first axis (length d1) from +col towards +row.
  if d1 >= d2:
    major, minor, major_img = d1, d2, angle
  else:
    major, minor, major_img = d2, d1, angle + 90.0
  yaw = float(camera.image_angle_to_yaw(major_img)) % 180.0
  return Ellipse(center, float(major), float(minor), yaw)


def rotation_bin(major_yaw_deg: float, num_bins: int) -> int:
  """The rotation bin nearest to a major-axis angle (degrees from table +x, mod 180)."""
  step = 180.0 / num_bins
  return int(np.round((major_yaw_deg % 180.0) / step)) % num_bins
