"""The depth image in the table frame: heights, back-projected surface points and one
object's mask, for the low-level planner.

A pixel of depth d sees a surface at height ``camera.HEIGHT - d``; every pixel <-> metre
conversion goes through ``tsjax.camera``.
"""

from __future__ import annotations

import cv2
import numpy as np

from tsjax import camera
from tsjax.camera import pixel_to_table_at_height
from tsjax.robot.types import PlanError


def heights_from_depth(depth: np.ndarray) -> np.ndarray:
  """Depth [H, W] (z-distance from the top-down camera) -> height above the table [H, W]."""
  return camera.HEIGHT - np.asarray(depth, np.float64)


def backproject(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """Every pixel's surface point, from depth [H, W_]: table (x, y) [H, W_, 2] and height
  above the table [H, W_] (clipped at 0)."""
  size = depth.shape
  h = np.maximum(heights_from_depth(depth), 0.0)
  rows, cols = np.indices(size)
  x, y = pixel_to_table_at_height(rows + 0.5, cols + 0.5, h, size)
  return np.stack([x, y], axis=-1), h


def object_mask(seg: np.ndarray, depth: np.ndarray, obj_index: int) -> np.ndarray:
  """Object ``obj_index``'s pixels [H, W] bool (segmentation id ``obj_index + 1``).

  Raises:
    PlanError: if seg and depth are not of one [H, W] shape, or the object is not visible.
  """
  if seg.ndim != 2 or seg.shape != depth.shape:
    raise PlanError(f"plan_grasp: seg {seg.shape} and depth {depth.shape} must be the same "
                    "[H, W] shape")
  mask = seg == obj_index + 1
  if not mask.any():
    raise PlanError(f"plan_grasp: object {obj_index} is not visible (no pixel with "
                    f"segmentation id {obj_index + 1})")
  return mask


def outward_normals(heights: np.ndarray, mask: np.ndarray, sigma_px: float = 1.0
                    ) -> np.ndarray:
  """[H, W, 2] unit table-frame (x, y) directions in which one object's height falls: the
  outward normal of its outline and of the steps inside it (a lid's knob), read from the
  gradient of its height map (other pixels 0) blurred by ``sigma_px``, which smooths the
  pixels' staircase into the outline's direction. 0 where the blurred map is flat.

  Args:
    heights: [H, W] heights above the table (``backproject``); mask: [H, W] bool, the
      object's pixels; sigma_px: the blur, pixels.
  """
  h = cv2.GaussianBlur(np.where(mask, heights, 0.0).astype(np.float32), (0, 0), sigma_px)
  g_row, g_col = np.gradient(h.astype(np.float64))
  size = mask.shape
  r, c = size[0] / 2.0, size[1] / 2.0
  at = np.array(camera.pixel_to_table(r, c, size))
  jac = np.stack([np.array(camera.pixel_to_table(r + 1.0, c, size)) - at,
                  np.array(camera.pixel_to_table(r, c + 1.0, size)) - at])  # d(x, y)/d(row, col)
  g = np.linalg.solve(jac, np.stack([g_row.ravel(), g_col.ravel()])).T.reshape(size + (2,))
  norm = np.linalg.norm(g, axis=-1, keepdims=True)
  return np.where(norm > 1e-6, -g / np.maximum(norm, 1e-12), 0.0)
