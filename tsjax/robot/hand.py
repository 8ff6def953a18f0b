"""The Franka hand's geometry as the low-level planner sees it (metres, table frame).

A top-down hand at a grasp point: its palm ``PALM_ABOVE_GRASP`` above the point, its
footprint ``2 * HAND_HALF_LENGTH`` along the closing direction by ``2 * HAND_HALF_WIDTH``
across it, its fingertips ``FINGERTIP_BELOW_GRASP`` below it (``panda_grasptarget``), and
two fingers ``FINGER_THICKNESS`` thick, ``2 * FINGER_HALF_WIDTH`` wide, opening at most
``GRIPPER_MAX_OPENING``. ``tsjax.robot.grasps`` checks grasps and ``tsjax.robot.places``
checks places against it.
"""

from __future__ import annotations

import math

import numpy as np

from tsjax import camera
from tsjax.robot.config import PlannerConfig

GRIPPER_MAX_OPENING = 0.08  # Franka hand: 2 x 0.04 m finger travel
PALM_ABOVE_GRASP = 0.039  # Franka hand: the palm's underside above the grasp point, metres
HAND_HALF_LENGTH = 0.105  # the hand's half extent along the closing direction, metres
HAND_HALF_WIDTH = 0.035  # and across it
FINGERTIP_BELOW_GRASP = 0.007  # fingertips below the grasp point (panda_grasptarget)
FINGER_HALF_WIDTH = 0.011  # a finger's half extent across the closing direction, metres
FINGER_THICKNESS = 0.014  # a finger's extent along the closing direction, metres


def finger_opening(width, config: PlannerConfig):
  """The pre-shaped opening for an object slice of ``width``: ``finger_margin`` per side,
  less if the gripper cannot open that far (the executors use the same rule)."""
  return np.minimum(width + 2.0 * config.finger_margin, GRIPPER_MAX_OPENING)


def hand_frame(d: np.ndarray, yaw_deg: float) -> tuple[np.ndarray, np.ndarray]:
  """(|along|, |across|) [...]: the distances of points ``d`` [..., 2] (table offsets from
  the grasp point) along and across the closing direction ``yaw_deg``."""
  t = math.radians(yaw_deg)
  return (np.abs(d @ np.array([math.cos(t), math.sin(t)])),
          np.abs(d @ np.array([-math.sin(t), math.cos(t)])))


def under_hand(d: np.ndarray, yaw_deg: float) -> np.ndarray:
  """[...] bool: which points ``d`` [..., 2] (table offsets from the grasp point) lie under
  the hand's footprint when its fingers close along ``yaw_deg``."""
  along, across = hand_frame(d, yaw_deg)
  return (along <= HAND_HALF_LENGTH) & (across <= HAND_HALF_WIDTH)


def finger_sweep(along, across, width, config: PlannerConfig):
  """[...] bool: which points, at distances ``along`` and ``across`` (``hand_frame``) from
  a jaw grasp's point, the fingers pass through as they open at a place: from the object's
  slice (``width / 2``) out to the pre-shaped opening (``finger_opening``) plus a
  finger's thickness, a finger's width across. ``places.place_clearance`` checks the
  heights there; ``tsjax.hands`` rasterises it for the search."""
  half = finger_opening(width, config) / 2.0
  return (across <= FINGER_HALF_WIDTH) & (along >= width / 2.0) & (
      along <= half + FINGER_THICKNESS)


def fingers_down(along, across, width, config: PlannerConfig):
  """[...] bool: which points, at distances ``along`` and ``across`` (``hand_frame``) from
  a jaw grasp's point, the two fingers come down through, pre-shaped to
  ``finger_opening(width)`` for an object slice of ``width``: a finger's width across, a
  finger's thickness beyond the opening. The grasp samplers check the heights there."""
  half = finger_opening(width, config) / 2.0
  return (across <= FINGER_HALF_WIDTH) & (along >= half) & (along <= half + FINGER_THICKNESS)


def hand_windows(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray,
                 config: PlannerConfig, fields: tuple[np.ndarray, ...] = ()):
  """Grasp candidates and what the hand could cover at each: the object's pixels on a
  grid of about ``sample_spacing`` (at most ``max_candidates`` of them) and, for each,
  the window of pixels within reach of the hand (off-image pixels are far away).

  Args:
    xy, heights: ``depth.backproject``'s [H, W_, 2] and [H, W_]; mask: [H, W_] bool, the
      object's pixels; config: planner constants; fields: more [H, W_, ...] images to read
      in the same windows (off-image pixels 0).

  Returns:
    None if the mask is empty, else (cand [C, 2] table (x, y), cand_h [C] heights,
    d [C, M, 2] the window's points relative to the candidate, hh [C, M] their heights,
    obj [C, M] bool whether they are the object's), and with ``fields`` a sixth item: the
    fields' windows, [C, M, ...] each.
  """
  pixel_m = float(np.mean(camera.metres_per_pixel(mask.shape)))
  rows, cols = np.nonzero(mask)
  stride = max(1, int(round(config.sample_spacing / pixel_m)))
  while ((rows % stride == 0) & (cols % stride == 0)).sum() > config.max_candidates:
    stride += 1
  keep = (rows % stride == 0) & (cols % stride == 0)
  rows, cols = rows[keep], cols[keep]
  if rows.size == 0:
    return None
  rad = int(math.ceil(1.3 * (HAND_HALF_LENGTH + 0.01) / pixel_m))
  far = np.array([1e3, 1e3])
  xy_p = np.pad(xy, ((rad, rad), (rad, rad), (0, 0)))
  xy_p[:rad], xy_p[-rad:], xy_p[:, :rad], xy_p[:, -rad:] = far, far, far, far
  h_p, obj_p = np.pad(heights, rad), np.pad(mask, rad)
  off = np.arange(-rad, rad + 1)
  wr = rows[:, None, None] + rad + off[None, :, None]  # [C, 2R+1, 1]
  wc = cols[:, None, None] + rad + off[None, None, :]  # [C, 1, 2R+1]
  cand = xy[rows, cols]
  d = xy_p[wr, wc].reshape(len(rows), -1, 2) - cand[:, None, :]
  out = (cand, heights[rows, cols], d, h_p[wr, wc].reshape(len(rows), -1),
         obj_p[wr, wc].reshape(len(rows), -1))
  if not fields:
    return out
  pad = lambda f: np.pad(f, ((rad, rad), (rad, rad)) + ((0, 0),) * (f.ndim - 2))
  return out + (tuple(pad(f)[wr, wc].reshape((len(rows), -1) + f.shape[2:])
                      for f in fields),)
