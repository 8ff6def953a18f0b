"""Low-level planner: a high-level pick-and-place action -> a top-down grasp and a place pose
(paper §V-B), and the report an executor gives back.

The paper picks with Contact-GraspNet and places by turning the object from its ellipse's
major axis to the target axis. Here the grasp is a top-down parallel-jaw grasp at the
centroid of the object's mask, the fingers closing across the major axis, at a height read
from the depth image; the place rotation is the smaller of the two rotations (they differ
by 180 degrees) that bring the current major axis onto the target one.

Objects wider than the gripper (``GRIPPER_MAX_OPENING``) across the minor axis get a
grasp from ``sample_grasps``: parallel-jaw candidates over the object's surface points and
closing directions, checked on the back-projected height map like a real tabletop robot's
depth-based grasp sampler: the object's slice between the fingertips and its top must fit
between the fingers, both fingers must come down on free space (heights below the
fingertips: a rim grasp's inner finger goes inside a hollow container, a handle grasp's
fingers beside the handle), and the palm must clear everything under the hand. The best
one is a ``"rim"`` grasp (the object continues beyond one finger: a container wall, a
plate's raised rim) or a ``"part"`` grasp (a handle, a knob, a lid, a neck). If none is
feasible, ``plan_suction`` looks for a ``"suction"`` grasp: the closed fingertips carry a
suction cup, pressed on a flat part of the top (plates, books, keyboards, trays; the arms
hold the object by a force-limited rigid attachment while the cup is on, as simulated
suction usually is). If that fails too (or ``PlannerConfig(suction=False)``), the grasp's
``strategy`` is ``"none"`` (its other fields are the centroid grasp's): the arm executors
try that anyway (``ArmConfig.attempt_without_grasp``) and a miss is reported as
``reason="no_grasp"``; ``make_executor(..., fallback="teleport")`` teleports such objects
instead. ``PlannerConfig(grasp_mode="centroid")`` keeps the centroid grasp always.

The high-level planner checks only the moved object's footprint at the target;
``plan_pick_place`` also checks the hand's there (``place_clearance``) and, if it would come
down on another object, takes another of the object's grasps whose hand clears it.

The mask is back-projected with the depth image (a pixel of depth d sees a surface at
height ``camera.HEIGHT - d``; every pixel <-> metre conversion goes through
``tsjax.camera``), which removes the perspective of tall objects seen off the
optical axis: the grasp's centroid is that of the object's top band and its axis the
principal axis of the visible surface. What is carried to the target is another point, the
one the planner moved (``image_centre``): the mask centroid, seen from the object's mean
height, turned about by the rotation of the mask ellipse's axis.

Executors (``execute(scene, plan) -> (new_scene, ExecutionReport)``):
  ``TeleportExecutor`` (here): puts the object exactly at the planned pose, no physics.
  ``tsjax.robot.pybullet_arm.PyBulletArm``: a Franka Panda on a table, with physics.
  ``tsjax.robot.mujoco_arm.MujocoArm``: the same Panda and objects in MuJoCo.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple, Protocol, Sequence

import numpy as np

from tsjax import perception
from tsjax.geometry import (object_yaw, quat_from_yaw, quat_mul, quat_to_matrix, wrap_deg,
                            yaw_from_quat)
from tsjax import camera
from tsjax.world.scene import PlacedObject, Scene

__all__ = [
    "ExecutionReport", "Executor", "FallbackExecutor", "GRASP_STRATEGIES",
    "GRIPPER_MAX_OPENING", "Grasp", "PlacePlan", "PlanError", "PlannerConfig", "REASONS",
    "TeleportExecutor", "backproject", "execute_action", "image_centre", "jaw_grasps",
    "make_executor", "make_report", "pixel_to_table_at_height", "place_clearance",
    "place_rotation", "plan_action", "plan_grasp", "plan_pick_place", "plan_suction",
    "same_grasp", "sample_grasps", "seen_at_height", "suction_grasps",
]

GRIPPER_MAX_OPENING = 0.08  # Franka hand: 2 x 0.04 m finger travel
PALM_ABOVE_GRASP = 0.039  # Franka hand: the palm's underside above the grasp point, metres
HAND_HALF_LENGTH = 0.105  # the hand's half extent along the closing direction, metres
HAND_HALF_WIDTH = 0.035  # and across it
FINGERTIP_BELOW_GRASP = 0.007  # fingertips below the grasp point (panda_grasptarget)
FINGER_HALF_WIDTH = 0.011  # a finger's half extent across the closing direction, metres
FINGER_THICKNESS = 0.014  # a finger's extent along the closing direction, metres

# Grasp.strategy: "centroid" (top-down at the mask centroid, across the minor axis), "rim"
# (fingers straddling a wall or rim, the object continuing beyond one finger), "part" (a
# narrower section elsewhere: a handle, knob, lid), "suction" (a suction cup at the closed
# fingertips on a flat part of the top: plates, books, trays), "none" (nothing feasible).
GRASP_STRATEGIES = ("centroid", "rim", "part", "suction", "none")
# ExecutionReport.reason: why it went as it did, the first that applies in this order.
REASONS = ("ok", "ik_failed", "no_grasp", "grasp_missed", "dropped", "collision", "toppled",
           "not_placed")


class PlanError(ValueError):
  """A high-level action the low-level planner cannot turn into a grasp."""


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
  grasp_depth: float = 0.035  # grasp point below the object's top, metres
  min_grasp_height: float = 0.0085  # grasp point never lower (fingertips 7 mm below it)
  top_radius: float = 0.015  # the top is read within this radius of the grasp point, metres
  top_band: float = 0.01  # surface this close to the object's top is its top face, metres
  axis: str = "surface"  # the grasp's major axis: back-projected "surface" or "mask" ellipse
  palm_clearance: float = 0.01  # palm at least this far above anything under the hand
  top_quantile: float = 0.9  # robust "top": this quantile of the heights there
  travel_clearance: float = 0.04  # carried object's bottom above everything else, metres
  min_lift: float = 0.08  # grasp point at least this far above the grasp height in transit
  max_travel_height: float = 0.32  # cap on the transit height of the grasp point, metres
  release_clearance: float = 0.005  # object bottom above its support when released
  grasp_mode: str = "auto"  # "auto": centroid if it fits, else sample_grasps; "centroid"
  finger_margin: float = 0.012  # fingers open this much wider than the object per side
  min_finger_margin: float = 0.004  # ... and at least this much (opening permitting)
  finger_clearance: float = 0.004  # fingertips at least this far above what is under them
  min_engagement: float = 0.008  # fingertips at least this far below the grasped top
  sample_spacing: float = 0.008  # spacing of sampled grasp points, metres
  sample_yaws: int = 12  # closing directions sampled over [0, 180)
  max_candidates: int = 250  # at most this many sampled grasp points (coarser grid if more)
  contact_tolerance: float = 0.004  # antipodal test: face misalignment allowed, metres
  robot_base: tuple[float, float] = (-0.46, 0.0)  # table (x, y) of the arm's base
  base_weight: float = 0.3  # cost per metre of distance from the base (prefer near rims)
  suction: bool = True  # no parallel-jaw grasp: a suction grasp on a flat top (plan_suction)
  suction_radius: float = 0.012  # the cup's seal: a flat disc of the object this wide, metres
  suction_flatness: float = 0.004  # heights in that disc within this of each other, metres
  suction_press: float = 0.002  # the closed fingertips go this far below the top, metres
  suction_first_below: float = 0.04  # objects this low try suction before sample_grasps
  place_check: bool = True  # pick a grasp whose hand clears the other objects at the place
  depth_axis: bool = False  # the rotation axis φ is the footprint's ellipse (the mask
  #                           back-projected with depth, ``perception.to_footprint``), as the
  #                           planner's patches (``AgentConfig.depth_axis``); else the mask's
  same_grasp_distance: float = 0.01  # grasps this close (metres) ... are the same grasp
  same_grasp_yaw: float = 20.0  # ... with closing directions this close (degrees)


class Grasp(NamedTuple):
  """A top-down parallel-jaw grasp in the table frame (metres, degrees)."""

  x: float  # grasp point (between the fingertip pads)
  y: float
  z: float  # height of the grasp point above the table
  yaw_deg: float  # direction the fingers close along, from table +x towards +y, [0, 180)
  width: float  # the object's extent along the closing direction, metres
  top_z: float  # the object's top near the grasp point, metres
  strategy: str = "centroid"  # one of GRASP_STRATEGIES


class PlacePlan(NamedTuple):
  """Pick ``obj`` with ``grasp``, move its centre to ``target`` and turn it by
  ``rotation_deg``; heights are those of the grasp point."""

  obj: int  # object index in the scene (segmentation id obj + 1)
  grasp: Grasp
  center_x: float  # the object's centre as the planner sees it (``image_centre``), metres
  center_y: float
  major_yaw_deg: float  # major-axis yaw of the mask's ellipse (the planner's axis), [0, 180)
  target_x: float  # where the centre should end up (``seen_at_height``), metres
  target_y: float
  target_major_yaw_deg: float  # where its major axis should point, [0, 180)
  rotation_deg: float  # rotation about z to apply, (-90, 90]
  place_z: float  # grasp-point height at release
  travel_z: float  # grasp-point height while carrying
  support_z: float  # surface height under the target (0 = the table)
  hand_clearance: float = math.nan  # place_clearance of this plan (NaN: not computed)

  @property
  def gripper_target(self) -> tuple[float, float]:
    """Where the grasp point goes so that the perceived centre lands on the target: the
    grasp's offset from the centre turns with the object."""
    t = math.radians(self.rotation_deg)
    dx, dy = self.grasp.x - self.center_x, self.grasp.y - self.center_y
    return (self.target_x + math.cos(t) * dx - math.sin(t) * dy,
            self.target_y + math.sin(t) * dx + math.cos(t) * dy)


class ExecutionReport(NamedTuple):
  """What happened when a plan was executed. Errors are NaN when nothing was placed."""

  success: bool  # placed, and no failure flag
  position_error: float  # |final position of the perceived centre - target|, metres
  origin_error: float  # |final body origin (footprint centre) - target|, metres
  yaw_error: float  # |applied rotation - planned rotation|, degrees (mod 180)
  major_yaw_error: float  # |final body x axis - target major axis|, degrees (mod 180)
  grasp_missed: bool  # the object was not lifted
  dropped: bool  # lost during transport
  collision: bool  # another object was displaced, or the arm was stopped by something
  ik_failed: bool  # a key pose was out of reach; nothing was executed
  toppled: bool  # the placed object's top moved by > max(1.5 cm, 25 %): it fell over
  max_displacement: float  # largest displacement of any other object, metres
  seconds: float  # wall time of the execution
  sim_steps: int  # physics steps taken
  grasp_strategy: str = "centroid"  # the plan's Grasp.strategy (GRASP_STRATEGIES)
  reason: str = "ok"  # the first of REASONS that applies ("ok": success)
  teleported: bool = False  # placed by teleporting (the arm had no feasible grasp)


class Executor(Protocol):
  def execute(self, scene: Scene, plan: PlacePlan) -> tuple[Scene, ExecutionReport]:
    ...


def place_rotation(current_major_yaw_deg: float, target_major_yaw_deg: float) -> float:
  """The rotation about z, in (-90, 90] degrees, that takes a major axis at the current yaw
  to the target yaw (``perception.axis_rotation``, the rotation the planner's patches
  were made with)."""
  return perception.axis_rotation(current_major_yaw_deg, target_major_yaw_deg)


def heights_from_depth(depth: np.ndarray) -> np.ndarray:
  """Depth [H, W] (z-distance from the top-down camera) -> height above the table [H, W]."""
  return camera.HEIGHT - np.asarray(depth, np.float64)


pixel_to_table_at_height = camera.pixel_to_table_at_height  # the camera model's, re-exported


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
  mask = _check_images(seg, depth, obj_index)
  z = float(np.maximum(heights_from_depth(depth[mask]), 0.0).mean())
  row, col = perception.mask_center(mask)
  x, y = pixel_to_table_at_height(row, col, z, seg.shape)
  return float(x), float(y), z


def seen_at_height(x: float, y: float, z: float) -> tuple[float, float]:
  """The point at height ``z`` that the camera sees where it sees the table point (x, y):
  a centre seen from height z lands on a target's pixel when it is put here."""
  row, col = camera.table_to_pixel(x, y)
  sx, sy = pixel_to_table_at_height(row, col, z, camera.DEFAULT_SIZE)
  return float(sx), float(sy)


def _extent_along(points: np.ndarray, yaw_deg: float, pixel_m: float) -> float:
  """Extent of a point set [n, 2] along a table direction, counting whole pixels."""
  t = math.radians(yaw_deg)
  proj = points @ np.array([math.cos(t), math.sin(t)])
  return float(proj.max() - proj.min() + pixel_m)


def backproject(depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
  """Every pixel's surface point, from depth [H, W_]: table (x, y) [H, W_, 2] and height
  above the table [H, W_] (clipped at 0)."""
  size = depth.shape
  h = np.maximum(heights_from_depth(depth), 0.0)
  rows, cols = np.indices(size)
  x, y = pixel_to_table_at_height(rows + 0.5, cols + 0.5, h, size)
  return np.stack([x, y], axis=-1), h


def _check_images(seg: np.ndarray, depth: np.ndarray, obj_index: int) -> np.ndarray:
  if seg.ndim != 2 or seg.shape != depth.shape:
    raise PlanError(f"plan_grasp: seg {seg.shape} and depth {depth.shape} must be the same "
                    "[H, W] shape")
  mask = seg == obj_index + 1
  if not mask.any():
    raise PlanError(f"plan_grasp: object {obj_index} is not visible (no pixel with "
                    f"segmentation id {obj_index + 1})")
  return mask


def principal_yaw(points: np.ndarray) -> float:
  """Yaw in [0, 180) of the principal (largest-variance) axis of points [n, 2]."""
  p = points - points.mean(axis=0)
  _, vecs = np.linalg.eigh(p.T @ p)
  return math.degrees(math.atan2(vecs[1, -1], vecs[0, -1])) % 180.0


def plan_grasp(obs_seg: np.ndarray, obs_depth: np.ndarray, obj_index: int,
               config: PlannerConfig = PlannerConfig()) -> tuple[Grasp, float]:
  """A top-down grasp at the centroid of object ``obj_index``'s mask (paper §V-B).

  Off the optical axis the camera sees a tall object's top and one side, which pulls the
  plain mask centroid and distorts its ellipse. So every mask pixel is back-projected with
  its depth to a surface point. The grasp point is the centroid of the top band (points
  within ``top_band`` of the object's top): the centre of a box's lid or a cup's rim; for a
  flat object the whole mask, i.e. the mask centroid. The major axis is the principal axis
  of the surface points (``axis="surface"``, perspective-free) or the mask ellipse's
  (``axis="mask"``, ``perception.fit_ellipse``). The fingers close across it; ``width`` is
  the surface's extent along the closing direction. The grasp height is ``grasp_depth``
  below the top near the grasp point, raised if needed so that the palm clears everything
  under the hand's footprint, and never below ``min_grasp_height``.

  Args:
    obs_seg: [H, W_] int segmentation (object i has id i + 1).
    obs_depth: [H, W_] float depth in metres.
    obj_index: the object to grasp.
    config: planner constants.

  Returns:
    (grasp, major-axis yaw in degrees [0, 180)).

  Raises:
    PlanError: if the object is not visible or the images disagree in shape.
  """
  seg, depth = np.asarray(obs_seg), np.asarray(obs_depth, np.float64)
  mask = _check_images(seg, depth, obj_index)
  grasp, major, _, _ = _grasp_on(*backproject(depth), mask, config)
  return grasp, major


def _grasp_on(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray,
              config: PlannerConfig) -> tuple[Grasp, float, float, tuple[float, float]]:
  """``plan_grasp`` on back-projected images (``backproject``): (grasp, major-axis yaw,
  the object's robust top height, the top band's centroid, from which sampled grasps are
  costed)."""
  if config.axis not in ("surface", "mask"):
    raise PlanError(f"PlannerConfig.axis must be 'surface' or 'mask', got {config.axis!r}")
  if config.grasp_mode not in ("auto", "centroid"):
    raise PlanError("PlannerConfig.grasp_mode must be 'auto' or 'centroid', got "
                    f"{config.grasp_mode!r}")
  pts, h = xy[mask], heights[mask]
  top_all = float(np.quantile(h, config.top_quantile))
  band = h >= top_all - max(config.top_band, 0.25 * top_all)
  x, y = pts[band].mean(axis=0)
  near = np.sum((pts - (x, y)) ** 2, axis=1) <= config.top_radius ** 2
  top_z = float(np.quantile(h[near] if near.any() else h, config.top_quantile))
  if config.axis == "surface":
    major = principal_yaw(pts)
  else:
    major = perception.fit_ellipse(mask).major_yaw_deg
  close_yaw = (major + 90.0) % 180.0
  pixel_m = float(np.mean(camera.metres_per_pixel(mask.shape)))
  width = _extent_along(pts, close_yaw, pixel_m * (camera.HEIGHT - top_z) / camera.HEIGHT)
  # The palm (PALM_ABOVE_GRASP over the grasp point) must clear what lies under the hand.
  under = _under_hand(xy.reshape(-1, 2) - (x, y), close_yaw)
  highest = float(heights.reshape(-1)[under].max(initial=0.0))
  z = max(top_z - config.grasp_depth, highest - PALM_ABOVE_GRASP + config.palm_clearance,
          config.min_grasp_height)
  grasp = Grasp(float(x), float(y), float(z), float(close_yaw), width, top_z)
  centre = (float(x), float(y))
  if (config.grasp_mode == "centroid"
      or width + 2.0 * config.min_finger_margin <= GRIPPER_MAX_OPENING):
    return grasp, float(major), top_all, centre
  for kind in _grasp_order(top_all, config):
    if kind == "suction":
      found = plan_suction(xy, heights, mask, centre, close_yaw, config)
    else:
      found = sample_grasps(xy, heights, mask, centre, config)
    if found is not None:
      return found, float(major), top_all, centre
  return grasp._replace(strategy="none"), float(major), top_all, centre


def _grasp_order(top_all: float, config: PlannerConfig) -> tuple[str, ...]:
  """Which samplers to try when the centroid grasp does not fit: suction first for flat
  objects (the fingers would pinch a few mm of side), else the jaw sampler first."""
  if not config.suction:
    return ("jaw",)
  return ("suction", "jaw") if top_all <= config.suction_first_below else ("jaw", "suction")


def _finger_opening(width, config: PlannerConfig):
  """The pre-shaped opening for an object slice of ``width``: ``finger_margin`` per side,
  less if the gripper cannot open that far (the executors use the same rule)."""
  return np.minimum(width + 2.0 * config.finger_margin, GRIPPER_MAX_OPENING)


def _run_through_zero(sel: np.ndarray, u: np.ndarray, gap: float) -> np.ndarray:
  """Per row of ``sel`` [C, M] (points at coordinates ``u`` [C, M]), the selected points of
  the run through u = 0: consecutive selected points (sorted by u) closer than ``gap``. A
  row whose u = 0 falls in a gap of at least ``gap`` (a finger fits there) selects nothing."""
  s = np.sort(np.where(sel, u, np.inf), axis=1)
  nxt = s[:, 1:]
  with np.errstate(invalid="ignore"):
    split = (nxt - s[:, :-1] >= gap) & np.isfinite(nxt)
  lo = np.where(split & (nxt <= 0.0), nxt, -np.inf).max(axis=1)
  hi = np.where(split & (s[:, :-1] >= 0.0), s[:, :-1], np.inf).min(axis=1)
  in_gap = np.any(split & (s[:, :-1] < 0.0) & (nxt > 0.0), axis=1)
  return sel & (u >= lo[:, None]) & (u <= hi[:, None]) & ~in_gap[:, None]


def _hand_frame(d: np.ndarray, yaw_deg: float) -> tuple[np.ndarray, np.ndarray]:
  """(|along|, |across|) [...]: the distances of points ``d`` [..., 2] (table offsets from
  the grasp point) along and across the closing direction ``yaw_deg``."""
  t = math.radians(yaw_deg)
  return (np.abs(d @ np.array([math.cos(t), math.sin(t)])),
          np.abs(d @ np.array([-math.sin(t), math.cos(t)])))


def _under_hand(d: np.ndarray, yaw_deg: float) -> np.ndarray:
  """[...] bool: which points ``d`` [..., 2] (table offsets from the grasp point) lie under
  the hand's footprint when its fingers close along ``yaw_deg``."""
  along, across = _hand_frame(d, yaw_deg)
  return (along <= HAND_HALF_LENGTH) & (across <= HAND_HALF_WIDTH)


def _hand_windows(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray,
                  config: PlannerConfig):
  """Grasp candidates and what the hand could cover at each: the object's pixels on a
  grid of about ``sample_spacing`` (at most ``max_candidates`` of them) and, for each,
  the window of pixels within reach of the hand (off-image pixels are far away).

  Returns:
    None if the mask is empty, else (cand [C, 2] table (x, y), cand_h [C] heights,
    d [C, M, 2] the window's points relative to the candidate, hh [C, M] their heights,
    obj [C, M] bool whether they are the object's).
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
  return (cand, heights[rows, cols], d, h_p[wr, wc].reshape(len(rows), -1),
          obj_p[wr, wc].reshape(len(rows), -1))


def sample_grasps(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray, centre,
                  config: PlannerConfig = PlannerConfig()) -> Grasp | None:
  """The best feasible top-down parallel-jaw grasp of one object (the cheapest of
  ``jaw_grasps``), or None if no candidate is feasible."""
  found = jaw_grasps(xy, heights, mask, centre, config)
  return found[0] if found else None


def jaw_grasps(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray, centre,
               config: PlannerConfig = PlannerConfig()) -> list[Grasp]:
  """Feasible top-down parallel-jaw grasps of one object, checked on the height map: the
  cheapest for each closing direction that has one, cheapest first.

  Candidates: the object's surface points on a ``sample_spacing`` grid times
  ``sample_yaws`` closing directions. In a candidate's frame (u along the closing
  direction, v across it), with the fingertips ``FINGERTIP_BELOW_GRASP`` under the grasp
  point:
    * the grasp point is ``grasp_depth`` below the top of the object's slab
      (|v| <= FINGER_HALF_WIDTH, |u| <= HAND_HALF_LENGTH), raised until the palm
      clears everything under the hand by ``palm_clearance`` (as ``plan_grasp``);
    * the grasped slice is the run of the slab's points above the fingertips through the
      candidate (gaps a finger fits in end it: a container's far wall is not in the
      slice of a rim grasp); the grasp point moves
      to the middle of its u-extent and its width must leave ``min_finger_margin`` per side;
    * both fingers (|v| <= FINGER_HALF_WIDTH, FINGER_THICKNESS thick, at the pre-shaped
      opening) must come down on free space: every height there ``finger_clearance``
      below the fingertips, raising the grasp (once) if that keeps ``min_engagement``;
    * antipodal: the slice's two halves across the fingers (v < 0, v >= 0) end within
      ``contact_tolerance`` of each other on both sides, so the faces the pads squeeze
      run across them (no corners, no tangent caps of round edges), and the slice's
      outermost points stand ``min_engagement`` above the fingertips (faces, not the
      rounded top of a fruit squeezed above its equator).
  Per closing direction the cheapest feasible one is kept: distance from the object's
  centre (torque) plus ``base_weight`` times the distance from the robot's base, less the
  engagement depth. Grasp quality beyond these tests is not weighed: at 6 mm pixels a
  slice up to about 30 degrees off a box's face normal can pass the antipodal test.

  Args:
    xy: [H, W_, 2] back-projected table (x, y) of every pixel; heights: [H, W_].
    mask: [H, W_] bool, the object's pixels; centre: its perceived centre (x, y).
    config: planner constants.

  Returns:
    Grasps (strategy "rim" or "part"), at most one per closing direction, by cost; empty
    if no candidate is feasible.
  """
  pixel_m = float(np.mean(camera.metres_per_pixel(mask.shape)))
  win = _hand_windows(xy, heights, mask, config)
  if win is None:
    return []
  cand, _, d, hh, obj = win
  found = []  # (cost, yaw index, grasp), one per closing direction
  for k in range(config.sample_yaws):
    yaw = 180.0 * k / config.sample_yaws
    t = math.radians(yaw)
    eu, ev = np.array([math.cos(t), math.sin(t)]), np.array([-math.sin(t), math.cos(t)])
    u, v = d @ eu, d @ ev  # [C, M]
    in_v = np.abs(v) <= FINGER_HALF_WIDTH
    slab = obj & in_v & (np.abs(u) <= HAND_HALF_LENGTH)
    top = np.where(slab, hh, -np.inf).max(axis=1)
    under_hand = (np.abs(u) <= HAND_HALF_LENGTH) & (np.abs(v) <= HAND_HALF_WIDTH)
    highest = np.where(under_hand, hh, 0.0).max(axis=1)
    z = np.maximum.reduce([top - config.grasp_depth,
                           highest - PALM_ABOVE_GRASP + config.palm_clearance,
                           np.full_like(top, config.min_grasp_height)])
    tip = z - FINGERTIP_BELOW_GRASP
    shift = width = ok = fh = None
    for _ in range(2):  # check the fingers; if they land on something, raise the grasp once
      grasped = _run_through_zero(slab & (hh > tip[:, None]), u,
                                  FINGER_THICKNESS + config.min_finger_margin)
      umin = np.where(grasped, u, np.inf).min(axis=1)
      umax = np.where(grasped, u, -np.inf).max(axis=1)
      with np.errstate(invalid="ignore"):
        # Pixel centres: the surface reaches about half a pixel beyond each extreme one.
        shift, width = (umin + umax) / 2.0, umax - umin + pixel_m
      opening = _finger_opening(width, config)
      uu = np.abs(u - shift[:, None])
      finger = in_v & (uu >= opening[:, None] / 2.0) & (
          uu <= opening[:, None] / 2.0 + FINGER_THICKNESS)
      fh = np.where(finger, hh, 0.0).max(axis=1)
      # Antipodal: the slice's halves across the fingers (v < 0, v >= 0) end at the same
      # faces, else the pads squeeze a corner or a curved edge, which slips out.
      lo_half, hi_half = grasped & (v < 0.0), grasped & (v >= 0.0)
      with np.errstate(invalid="ignore"):
        skew = np.maximum(
            np.abs(np.where(lo_half, u, np.inf).min(1) - np.where(hi_half, u, np.inf).min(1)),
            np.abs(np.where(lo_half, u, -np.inf).max(1)
                   - np.where(hi_half, u, -np.inf).max(1)))
      # Faces, not a rounded top: the slice's outermost points stand min_engagement above
      # the fingertips (a lid's or a wall's edge), else the pads squeeze above a bulge.
      edge_lo = grasped & (u <= umin[:, None] + pixel_m)
      edge_hi = grasped & (u >= umax[:, None] - pixel_m)
      face = np.minimum(np.where(edge_lo, hh, -np.inf).max(1),
                        np.where(edge_hi, hh, -np.inf).max(1)) - tip
      ok = (np.isfinite(top) & lo_half.any(axis=1) & hi_half.any(axis=1)
            & (face >= config.min_engagement)
            & (width + 2.0 * config.min_finger_margin <= GRIPPER_MAX_OPENING)
            & (top - tip >= config.min_engagement)
            & (skew <= config.contact_tolerance))
      clear = fh <= tip - config.finger_clearance
      if np.all(clear | ~ok):
        break
      tip = np.where(ok & ~clear, fh + config.finger_clearance, tip)
    ok &= fh <= tip - config.finger_clearance + 1e-9
    if not ok.any():
      continue
    gx = cand[:, 0] + shift * eu[0]
    gy = cand[:, 1] + shift * eu[1]
    cost = (np.hypot(gx - centre[0], gy - centre[1])
            + config.base_weight * np.hypot(gx - config.robot_base[0],
                                            gy - config.robot_base[1])
            - np.minimum(top - tip, 0.03))
    cost = np.where(ok, cost, np.inf)
    i = int(np.argmin(cost))
    # A rim: the object goes on beyond exactly one finger (its wall's other side).
    uu = u[i] - shift[i]
    beyond = obj[i] & in_v[i] & (
        np.abs(uu) > _finger_opening(width[i], config) / 2.0 + FINGER_THICKNESS)
    sides = int(np.any(beyond & (uu > 0))) + int(np.any(beyond & (uu < 0)))
    found.append((float(cost[i]), k, Grasp(
        float(gx[i]), float(gy[i]), float(tip[i] + FINGERTIP_BELOW_GRASP), float(yaw),
        float(width[i]), float(top[i]), "rim" if sides == 1 else "part")))
  return [g for _, _, g in sorted(found, key=lambda f: f[:2])]


def plan_suction(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray, centre,
                 yaw_deg: float, config: PlannerConfig = PlannerConfig()) -> Grasp | None:
  """A suction grasp: the closed fingertips, carrying a suction cup, pressed on a flat
  part of the object's top (for objects no parallel-jaw grasp fits: plates, books, trays).

  Candidates are the object's surface points on a ``sample_spacing`` grid. One is
  feasible if the cup seals there: every back-projected surface point within
  ``suction_radius`` of it belongs to the object and lies within ``suction_flatness`` of
  its height; and if the hand fits: nothing under the hand's footprint (turned to
  ``yaw_deg``) stands higher than ``palm_clearance`` below the palm. The cheapest wins,
  with ``sample_grasps``' cost (distance from the centre, ``base_weight`` times distance
  from the robot's base). The grasp point is ``FINGERTIP_BELOW_GRASP`` above the
  fingertips, which go ``suction_press`` below the top.

  Args:
    xy: [H, W_, 2] back-projected table (x, y) of every pixel; heights: [H, W_].
    mask: [H, W_] bool, the object's pixels; centre: its perceived centre (x, y).
    yaw_deg: the hand's closing direction (the fingers are closed; it sets the footprint).
    config: planner constants.

  Returns:
    The grasp (strategy "suction", width 0), or None if no candidate is feasible.
  """
  found = suction_grasps(xy, heights, mask, centre, (yaw_deg,), config)
  return found[0] if found else None


def suction_grasps(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray, centre,
                   yaws_deg: Sequence[float], config: PlannerConfig = PlannerConfig()
                   ) -> list[Grasp]:
  """``plan_suction``'s grasp for each hand yaw that has one (the cup is round: only the
  hand's footprint turns with the yaw).

  Args:
    xy: [H, W_, 2] back-projected table (x, y) of every pixel; heights: [H, W_].
    mask: [H, W_] bool, the object's pixels; centre: its perceived centre (x, y).
    yaws_deg: the hand yaws to try, degrees, in order.
    config: planner constants.

  Returns:
    Suction grasps, in the order of their yaws; empty if none is feasible.
  """
  win = _hand_windows(xy, heights, mask, config)
  if win is None:
    return []
  cand, hc, d, hh, obj = win
  disc = np.hypot(d[..., 0], d[..., 1]) <= config.suction_radius
  seals = np.all(~disc | (obj & (np.abs(hh - hc[:, None]) <= config.suction_flatness)), 1)
  tip = hc - config.suction_press
  cost = (np.hypot(cand[:, 0] - centre[0], cand[:, 1] - centre[1])
          + config.base_weight * np.hypot(cand[:, 0] - config.robot_base[0],
                                          cand[:, 1] - config.robot_base[1]))
  found = []
  for yaw in yaws_deg:
    highest = np.where(_under_hand(d, yaw), hh, 0.0).max(axis=1)
    ok = seals & (highest <= tip + FINGERTIP_BELOW_GRASP + PALM_ABOVE_GRASP
                  - config.palm_clearance)
    if ok.any():
      i = int(np.argmin(np.where(ok, cost, np.inf)))
      found.append(Grasp(float(cand[i, 0]), float(cand[i, 1]),
                         float(tip[i] + FINGERTIP_BELOW_GRASP), float(yaw % 180.0), 0.0,
                         float(hc[i]), "suction"))
  return found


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
  u, v = _hand_frame(d, yaw)
  palm = plan.place_z + PALM_ABOVE_GRASP - config.palm_clearance
  slack = palm - float(h[(u <= HAND_HALF_LENGTH) & (v <= HAND_HALF_WIDTH)].max(initial=0.0))
  if plan.grasp.strategy == "suction":
    return slack  # the fingers are closed, on the object
  half = float(_finger_opening(plan.grasp.width, config)) / 2.0
  finger = (v <= FINGER_HALF_WIDTH) & (u >= plan.grasp.width / 2.0) & (
      u <= half + FINGER_THICKNESS)
  tips = plan.place_z - FINGERTIP_BELOW_GRASP - config.finger_clearance
  return min(slack, tips - float(h[finger].max(initial=0.0)))


def same_grasp(a: Grasp, b: Grasp, config: PlannerConfig = PlannerConfig()) -> bool:
  """Whether two grasps are the same in effect: both suction or both jaw grasps (a
  "centroid", "rim" or "part" grasp: the label does not change what the fingers do),
  grasp points within ``same_grasp_distance`` and, for jaws, closing directions within
  ``same_grasp_yaw``."""
  if (a.strategy == "suction") != (b.strategy == "suction"):
    return False
  if math.hypot(a.x - b.x, a.y - b.y) > config.same_grasp_distance:
    return False
  return a.strategy == "suction" or abs(float(wrap_deg(a.yaw_deg - b.yaw_deg, 180.0))
                                        ) <= config.same_grasp_yaw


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
  mask = _check_images(seg, depth, obj_index)
  xy, heights = backproject(depth)
  grasp, _, top_all, centre = _grasp_on(xy, heights, mask, config)
  size = seg.shape
  cx, cy, cz = image_centre(seg, depth, obj_index)
  major = perception.fit_ellipse(mask, depth if config.depth_axis else None).major_yaw_deg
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
  turns = sorted(range(config.sample_yaws),
                 key=lambda k: abs(wrap_deg(180.0 * k / config.sample_yaws, 180.0)))
  yaws = [(grasp.yaw_deg + 180.0 * k / config.sample_yaws) % 180.0 for k in turns]
  for kind in _grasp_order(top_all, config):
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


# ------------------------------------------------------------------ executor helpers


def top_height(obj: PlacedObject) -> float:
  """Height of the object's highest point above the table at its (full 3-D) pose."""
  from tsjax.world.objects import part_points
  quat = obj.quat if obj.quat is not None else quat_from_yaw(obj.yaw)
  pts = np.concatenate([part_points(p) for p in obj.instance.parts])
  return float((pts @ quat_to_matrix(quat).T)[:, 2].max() + obj.z)


def _rotate(v, yaw_deg: float) -> np.ndarray:
  t = math.radians(yaw_deg)
  return np.array([math.cos(t) * v[0] - math.sin(t) * v[1],
                   math.sin(t) * v[0] + math.cos(t) * v[1]])


def make_report(before: Scene, after: Scene, plan: PlacePlan, *, placed: bool,
                grasp_missed: bool = False, dropped: bool = False, ik_failed: bool = False,
                blocked: bool = False, collision_threshold: float = 0.01,
                seconds: float = 0.0, sim_steps: int = 0, no_grasp: bool = False,
                teleported: bool = False) -> ExecutionReport:
  """Compare the scenes before and after executing ``plan``.

  The position error follows the object-fixed point that was perceived as the centre
  (``plan.center_x, center_y``): that point was planned to land on the target. A collision
  is another object displaced by more than ``collision_threshold``, or the arm ``blocked``
  short of a waypoint. ``no_grasp``: the planner found no feasible grasp
  (``Grasp.strategy == "none"``) and the arm did not try, or tried the centroid grasp and
  missed; it also counts as a missed grasp. ``reason`` is the first of ``REASONS`` that
  applies.
  """
  no_grasp = no_grasp or (plan.grasp.strategy == "none" and grasp_missed)
  grasp_missed = grasp_missed or no_grasp
  disp = [math.hypot(a.x - b.x, a.y - b.y) for i, (b, a) in
          enumerate(zip(before.objects, after.objects)) if i != plan.obj]
  max_disp = max(disp, default=0.0)
  collision = max_disp > collision_threshold or blocked
  toppled = False
  if placed:
    o0, o1 = before.objects[plan.obj], after.objects[plan.obj]
    local = _rotate((plan.center_x - o0.x, plan.center_y - o0.y), -object_yaw(o0))
    point = np.array([o1.x, o1.y]) + _rotate(local, object_yaw(o1))
    pos_err = float(np.hypot(*(point - (plan.target_x, plan.target_y))))
    origin_err = math.hypot(o1.x - plan.target_x, o1.y - plan.target_y)
    turned = object_yaw(o1) - object_yaw(o0)
    yaw_err = abs(float(wrap_deg(turned - plan.rotation_deg, 180.0)))
    major_err = abs(float(wrap_deg(object_yaw(o1) - plan.target_major_yaw_deg, 180.0)))
    h0, h1 = top_height(o0), top_height(o1)
    toppled = abs(h1 - h0) > max(0.015, 0.25 * h0)
  else:
    pos_err = origin_err = yaw_err = major_err = float("nan")
  failed = grasp_missed or dropped or ik_failed or collision or toppled
  flags = (ik_failed, no_grasp, grasp_missed, dropped, collision, toppled, not placed)
  reason = next((r for r, f in zip(REASONS[1:], flags) if f), "ok")
  return ExecutionReport(bool(placed and not failed), pos_err, origin_err, yaw_err,
                         major_err, bool(grasp_missed), bool(dropped), bool(collision),
                         bool(ik_failed), bool(toppled), float(max_disp), float(seconds),
                         int(sim_steps), plan.grasp.strategy, reason, bool(teleported))


def _replace_object(scene: Scene, index: int, obj: PlacedObject) -> Scene:
  objs = list(scene.objects)
  objs[index] = obj
  return dataclasses.replace(scene, objects=tuple(objs))


class TeleportExecutor:
  """Places the object exactly at the planned pose (no physics): its perceived centre
  (``plan.center_x, center_y``) on the target, the body turned about that centre by the
  planned rotation, resting on the planned support. The fast evaluator and
  the 'perfect robot' ablation."""

  def execute(self, scene: Scene, plan: PlacePlan) -> tuple[Scene, ExecutionReport]:
    if not 0 <= plan.obj < len(scene.objects):
      raise PlanError(f"execute: object {plan.obj} is not in a scene of "
                      f"{len(scene.objects)} objects")
    o = scene.objects[plan.obj]
    yaw = object_yaw(o) + plan.rotation_deg
    quat = None
    if o.quat is not None:
      quat = quat_mul(quat_from_yaw(plan.rotation_deg), o.quat)
    x, y = np.array([plan.target_x, plan.target_y]) + _rotate(
        (o.x - plan.center_x, o.y - plan.center_y), plan.rotation_deg)
    new = dataclasses.replace(o, x=float(x), y=float(y),
                              yaw=float(wrap_deg(yaw)), z=plan.support_z, quat=quat)
    after = _replace_object(scene, plan.obj, new)
    return after, make_report(scene, after, plan, placed=True)


def execute_action(executor: Executor, scene: Scene, action, num_bins: int,
                   size: tuple[int, int] = camera.DEFAULT_SIZE,
                   grid: tuple[int, int] = camera.DEFAULT_GRID, backend: str = "pybullet",
                   config: PlannerConfig = PlannerConfig()):
  """One closed-loop step: render ``scene`` (``tsjax.render``), plan the grid ``action``
  (``plan_action``) and execute it. Returns (new_scene, report, plan)."""
  from tsjax.render import render
  obs = render(scene, size, backend)
  plan = plan_action(obs.seg, obs.depth, action, num_bins, grid, config)
  new_scene, report = executor.execute(scene, plan)
  return new_scene, report, plan


class FallbackExecutor:
  """An arm that hands the objects it cannot grasp to another executor (a
  ``TeleportExecutor``): those with no feasible grasp (``plan.grasp.strategy == "none"``)
  that the arm then missed, or with a suction grasp for an arm without the cup
  (``ArmConfig(suction=False)``): ``reason == "no_grasp"``, nothing else displaced. Their
  reports say ``teleported=True``, ``reason="no_grasp"`` and the arm's time and steps
  (``seconds``, ``sim_steps``). Everything else is the arm's, failures included."""

  def __init__(self, arm: Executor, fallback: Executor):
    self.arm, self.fallback = arm, fallback

  def execute(self, scene: Scene, plan: PlacePlan) -> tuple[Scene, ExecutionReport]:
    after, report = self.arm.execute(scene, plan)
    if report.reason != "no_grasp" or report.collision:
      return after, report
    placed, teleported = self.fallback.execute(after, plan)
    return placed, teleported._replace(teleported=True, reason="no_grasp",
                                       seconds=report.seconds, sim_steps=report.sim_steps)

  def settle(self, scene: Scene, *args, **kwargs) -> Scene:
    return self.arm.settle(scene, *args, **kwargs)

  def close(self):
    if hasattr(self.arm, "close"):
      self.arm.close()


def make_executor(kind: str = "pybullet", fallback: str | None = None,
                  **kwargs) -> Executor:
  """'teleport' | 'pybullet' | 'mujoco' -> an executor.

  ``fallback="teleport"`` (arms only): objects with no feasible grasp that the arm misses
  are teleported (``FallbackExecutor``) instead of reported as ``no_grasp`` failures, so
  closed-loop evaluation with the arm runs whole episodes. ``None`` (default): the arm.
  """
  if fallback not in (None, "teleport"):
    raise ValueError(f"make_executor: unknown fallback {fallback!r} (None, 'teleport')")
  if kind == "teleport":
    return TeleportExecutor()
  if kind == "pybullet":
    from tsjax.robot.pybullet_arm import PyBulletArm
    arm = PyBulletArm(**kwargs)
  elif kind == "mujoco":
    from tsjax.robot.mujoco_arm import MujocoArm
    arm = MujocoArm(**kwargs)
  else:
    raise ValueError(f"make_executor: unknown executor {kind!r} (teleport, pybullet, "
                     "mujoco)")
  return arm if fallback is None else FallbackExecutor(arm, TeleportExecutor())
