"""Place planning: a high-level pick-and-place action -> a ``PlacePlan`` (paper §V-B).

The place rotation is the smaller of the two rotations (they differ by 180 degrees) that
bring the object's current major axis onto the target one (``place_rotation``). What is
carried to the target is the point the high-level planner moved (``image_centre``): the
mask centroid, seen from the object's mean height, turned about by the rotation of the mask
ellipse's axis. The grasp comes from ``tsjax.robot.grasps``.

The high-level planner checks only the moved object's footprint at the target;
``plan_pick_place`` also checks the hand's there (``place_clearance``) and, if it would come
down on another object, takes another of the object's grasps whose hand clears it.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from tsjax import camera, ellipse
from tsjax.camera import pixel_to_table_at_height
from tsjax.robot.config import PlannerConfig
from tsjax.robot.depth import backproject, heights_from_depth, object_mask
from tsjax.robot.grasps import grasp_order, hand_turns, jaw_grasps, plan_grasp_on, same_grasp
from tsjax.robot.hand import (FINGERTIP_BELOW_GRASP, HAND_HALF_LENGTH, HAND_HALF_WIDTH,
                              PALM_ABOVE_GRASP, finger_sweep, hand_frame)
from tsjax.robot.suction import suction_grasps
from tsjax.robot.types import Grasp, PlacePlan


def place_rotation(current_major_yaw_deg: float, target_major_yaw_deg: float) -> float:
  """The rotation about z, in (-90, 90] degrees, that takes a major axis at the current yaw
  to the target yaw (``ellipse.axis_rotation``, the rotation the planner's patches
  were made with)."""
  return ellipse.axis_rotation(current_major_yaw_deg, target_major_yaw_deg)


def image_centre(obs_seg: np.ndarray, obs_depth: np.ndarray, obj_index: int
                 ) -> tuple[float, float, float]:
  """The object's centre as the planner sees it: (x, y, z) of the point at the mask's
  mean surface height z whose image is the mask centroid.

  The patch-shift dynamics paste an object's patch with its mask centroid on the target
  cell's centre and turn it about that centroid, so this is the point a move carries to
  the target and turns about. For a flat object it is the mask centroid on the table; a
  tall one seen off the optical axis shows a side too, and its centroid is seen from about
  its mean height.
  """
  seg, depth = np.asarray(obs_seg), np.asarray(obs_depth, np.float64)
  mask = object_mask(seg, depth, obj_index)
  z = float(np.maximum(heights_from_depth(depth[mask]), 0.0).mean())
  row, col = ellipse.mask_center(mask)
  x, y = pixel_to_table_at_height(row, col, z, seg.shape)
  return float(x), float(y), z


def seen_at_height(x: float, y: float, z: float) -> tuple[float, float]:
  """The point at height ``z`` that the camera sees where it sees the table point (x, y):
  a centre seen from height z lands on a target's pixel when it is put here."""
  row, col = camera.table_to_pixel(x, y)
  sx, sy = pixel_to_table_at_height(row, col, z, camera.DEFAULT_SIZE)
  return float(sx), float(sy)


def place_clearance(xy: np.ndarray, heights: np.ndarray, others: np.ndarray,
                    plan: PlacePlan, config: PlannerConfig = PlannerConfig()) -> float:
  """How far the hand stays clear of the other objects as it lowers ``plan``'s object
  onto its target, beyond the clearances asked for (metres; < 0: it comes down on one).

  At the release the hand is at ``gripper_target``, turned to the grasp's yaw plus the
  rotation, with the grasp point at ``place_z``. Its palm must stand ``palm_clearance``
  above every other object's point under the hand's footprint there; for a jaw grasp the
  fingers, at the pre-shaped opening either side of the object's slice, must stand
  ``finger_clearance`` above what is under them.

  The opening is ``PlannerConfig.finger_margin``'s, which is the executors' pre-shape when
  ``ArmConfig.finger_margin`` has its default (both 12 mm).

  Args:
    xy: [H, W_, 2] back-projected table (x, y) of every pixel; heights: [H, W_].
    others: [H, W_] bool, the pixels of every object but the one moved.
    plan: the pick-and-place.
    config: planner constants.

  Returns:
    The smaller slack (palm, fingers) in metres; NaN only if a height is NaN.
  """
  tx, ty = plan.gripper_target
  yaw = plan.grasp.yaw_deg + plan.rotation_deg
  d, h = xy[others] - (tx, ty), heights[others]
  u, v = hand_frame(d, yaw)
  palm = plan.place_z + PALM_ABOVE_GRASP - config.palm_clearance
  slack = palm - float(h[(u <= HAND_HALF_LENGTH) & (v <= HAND_HALF_WIDTH)].max(initial=0.0))
  if plan.grasp.strategy == "suction":
    return slack  # the fingers are closed, on the object
  finger = finger_sweep(u, v, plan.grasp.width, config)
  tips = plan.place_z - FINGERTIP_BELOW_GRASP - config.finger_clearance
  return min(slack, tips - float(h[finger].max(initial=0.0)))


def plan_pick_place(obs_seg: np.ndarray, obs_depth: np.ndarray, obj_index: int,
                    target_x: float, target_y: float, target_major_yaw_deg: float,
                    config: PlannerConfig = PlannerConfig(),
                    avoid: Sequence[Grasp] = ()) -> PlacePlan:
  """High-level action (object, place position in metres, major-axis yaw) -> PlacePlan.

  The plan realises what the planner predicted (``tsjax.dynamics``): the object's image
  centre (``image_centre``) goes where the camera sees the target, i.e. to
  ``seen_at_height(target, z)``, and the object turns about it by
  ``place_rotation(φ, target yaw)`` with φ the major axis of the mask's ellipse (of its
  footprint with ``config.depth_axis``), the axis the planner's patches were rotated from
  (paper §V-B, Fig. 4). The grasp is
  ``plan_grasp``'s; it is usually off that centre (a cup's rim centre, a handle) and
  ``gripper_target`` turns the offset with the object. The support under the target is
  the height seen there if another object covers it, else the table. The object is
  carried with its bottom ``travel_clearance`` above the highest other object seen.

  The high-level planner checks only the object's footprint at the target, not the
  hand's, and a hand 21 cm long comes down beside the object. ``hand_clearance`` is the
  plan's ``place_clearance`` (< 0: the hand would come down on another object). With
  ``place_check`` (and ``grasp_mode="auto"``), if it is < 0, the object's other grasps are
  tried in ``plan_grasp``'s order of samplers (suction first for flat objects): the jaw
  grasps (``jaw_grasps``, one per closing direction, cheapest first) and suction with the
  hand turned every ``180 / sample_yaws`` degrees, nearest turns first. The first whose
  hand clears the place is taken; if none does, the first grasp is kept.

  ``avoid``: grasps that failed on this object before (``same_grasp``). If the first grasp
  is one of them, the others are tried in the same order, skipping every avoided one, and
  the first that is not avoided (and, with ``place_check``, clears the place) is taken; if
  there is none, the first grasp is kept. (A real robot retries a missed pick with another
  grasp; the scene has not changed, so the same grasp would miss again.)
  """
  seg, depth = np.asarray(obs_seg), np.asarray(obs_depth, np.float64)
  mask = object_mask(seg, depth, obj_index)
  xy, heights = backproject(depth)
  grasp, _, top_all, centre = plan_grasp_on(xy, heights, mask, config)
  size = seg.shape
  cx, cy, cz = image_centre(seg, depth, obj_index)
  major = ellipse.fit_ellipse(mask, depth if config.depth_axis else None).major_yaw_deg
  target_x, target_y = seen_at_height(target_x, target_y, cz)
  row, col = camera.table_to_pixel(target_x, target_y, size)
  r = int(np.clip(np.floor(row), 0, size[0] - 1))
  c = int(np.clip(np.floor(col), 0, size[1] - 1))
  under = seg[r, c]
  support_z = float(heights[r, c]) if under > 0 and under != obj_index + 1 else 0.0
  others = (seg > 0) & ~mask
  highest = float(heights[others].max()) if others.any() else 0.0

  def with_grasp(g: Grasp) -> PlacePlan:
    hang = g.z  # grasp point above the object's bottom (it rests on the table)
    travel_z = max(highest, support_z) + hang + config.travel_clearance
    travel_z = min(max(travel_z, g.z + config.min_lift), config.max_travel_height)
    plan = PlacePlan(
        obj=int(obj_index), grasp=g, center_x=cx, center_y=cy,
        major_yaw_deg=major, target_x=float(target_x), target_y=float(target_y),
        target_major_yaw_deg=float(target_major_yaw_deg % 180.0),
        rotation_deg=place_rotation(major, target_major_yaw_deg),
        place_z=support_z + hang + config.release_clearance, travel_z=float(travel_z),
        support_z=support_z)
    return plan._replace(hand_clearance=place_clearance(xy, heights, others, plan, config))

  plan = with_grasp(grasp)
  avoided = lambda g: any(same_grasp(g, a, config) for a in avoid)
  check = config.place_check and plan.hand_clearance < 0.0
  if (config.grasp_mode == "centroid" or grasp.strategy == "none"
      or not (check or avoided(grasp))):
    return plan
  yaws = hand_turns(grasp.yaw_deg, config)
  for kind in grasp_order(top_all, config):
    if kind == "suction":
      found = suction_grasps(xy, heights, mask, centre, yaws, config)
    else:
      found = jaw_grasps(xy, heights, mask, centre, config)
    for g in found:
      if avoided(g):
        continue
      other = with_grasp(g)
      if not config.place_check or other.hand_clearance >= 0.0:
        return other
  return plan


def plan_action(obs_seg: np.ndarray, obs_depth: np.ndarray, action, num_bins: int,
                grid: tuple[int, int] = camera.DEFAULT_GRID,
                config: PlannerConfig = PlannerConfig(),
                avoid: Sequence[Grasp] = ()) -> PlacePlan:
  """A grid action ``tsjax.types.Action`` (object, cell row, cell col, rotation bin) ->
  PlacePlan: the cell centre in metres and the bin's major-axis yaw via the camera."""
  size = np.asarray(obs_seg).shape
  x, y = camera.cell_to_table(int(action.row), int(action.col), size, grid)
  yaw = float(camera.bin_angle_deg(int(action.rot), num_bins))
  return plan_pick_place(obs_seg, obs_depth, int(action.obj), float(x), float(y), yaw, config,
                         avoid)
