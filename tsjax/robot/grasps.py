"""Top-down grasps from an object's mask and the depth image (paper §V-B).

The paper picks with Contact-GraspNet. Here the grasp is a top-down parallel-jaw grasp at the
centroid of the object's mask, the fingers closing across the major axis, at a height read
from the depth image (``plan_grasp``). The mask is back-projected with the depth image
(``tsjax.robot.depth``), which removes the perspective of tall objects seen off the optical
axis: the grasp's centroid is that of the object's top band and its axis the principal axis
of the visible surface.

Objects wider than the gripper (``GRIPPER_MAX_OPENING``) across the minor axis, and
objects the centroid grasp cannot reach (``reaches``: its hand, raised to clear a taller
neighbour, would close its fingers above the object), get a grasp from ``sample_grasps``:
parallel-jaw candidates over the object's surface points and closing directions, checked
on the back-projected height map like a real tabletop robot's depth-based grasp sampler:
the object's slice between the fingertips and its top must fit between the fingers, both
fingers must come down on free space (heights below the fingertips: a rim grasp's inner
finger goes inside a hollow container, a handle grasp's fingers beside the handle), the
palm must clear everything under the hand, and the grasp must lie near the footprint's
centroid (``max_lever``). The best one is a ``"rim"`` grasp (the object continues beyond
one finger: a container wall, a plate's raised rim) or a ``"part"`` grasp (a handle, a
knob, a lid, a neck). If none is feasible, ``suction.suction_grasps`` looks for a ``"suction"``
grasp (the hand turned as little as needed to clear the neighbours): the closed fingertips
carry a suction cup, pressed on a flat part of the top (plates, books, keyboards, trays;
the arms hold the object by a force-limited rigid attachment while the cup is on, as
simulated suction usually is). Suction also wins over a jaw grasp farther than
``suction_lever`` from the footprint's centroid (a mug's handle), where the object would
hang off the pads. If that fails too (or ``PlannerConfig(suction=False)``),
the grasp's ``strategy`` is ``"none"`` (its other fields are the centroid grasp's): the
arm executors try that anyway (``ArmConfig.attempt_without_grasp``) and a miss is
reported as ``reason="no_grasp"``; ``make_executor(..., fallback="teleport")`` teleports
such objects instead. ``PlannerConfig(grasp_mode="centroid")`` keeps the centroid grasp
always.
"""

from __future__ import annotations

import math
import numpy as np

from tsjax import camera, ellipse
from tsjax.geometry import wrap_deg
from tsjax.robot.config import PlannerConfig
from tsjax.robot.depth import backproject, object_mask, outward_normals
from tsjax.robot.hand import (FINGER_HALF_WIDTH, FINGER_THICKNESS, FINGERTIP_BELOW_GRASP,
                              GRIPPER_MAX_OPENING, HAND_HALF_LENGTH, HAND_HALF_WIDTH,
                              PALM_ABOVE_GRASP, finger_opening, fingers_down, hand_frame,
                              hand_windows, under_hand)
from tsjax.robot.suction import suction_grasps
from tsjax.robot.types import Grasp, PlanError


def _extent_along(points: np.ndarray, yaw_deg: float, pixel_m: float) -> float:
  """Extent of a point set [n, 2] along a table direction, counting whole pixels."""
  t = math.radians(yaw_deg)
  proj = points @ np.array([math.cos(t), math.sin(t)])
  return float(proj.max() - proj.min() + pixel_m)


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
  (``axis="mask"``, ``ellipse.fit_ellipse``). The fingers close across it; ``width`` is
  the surface's extent along the closing direction. The grasp height is ``grasp_depth``
  below the top near the grasp point, raised if needed so that the palm clears everything
  under the hand's footprint and the fingertips, pre-shaped to the width plus
  ``finger_margin`` a side, clear what lies where they come down (``fingers_at``) by
  ``finger_clearance``, and never below ``min_grasp_height``. If the object is too
  wide for that grasp, or the raise leaves its fingertips above the object (``reaches``),
  the samplers of ``grasp_order`` look for another; ``strategy="none"`` if they find none.
  A centroid grasp that reaches but pinches less than ``min_pinch`` of the object's side
  (``pinches``: a knife or a fork lying flat) is kept only if no suction grasp is found.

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
  mask = object_mask(seg, depth, obj_index)
  grasp, major, _, _ = plan_grasp_on(*backproject(depth), mask, config)
  return grasp, major


def plan_grasp_on(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray,
                  config: PlannerConfig) -> tuple[Grasp, float, float, tuple[float, float]]:
  """``plan_grasp`` on back-projected images (``backproject``).

  Returns:
    (grasp, major-axis yaw, the object's robust top height, the top band's centroid, from
    which sampled grasps are costed).
  """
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
    major = ellipse.fit_ellipse(mask).major_yaw_deg
  close_yaw = (major + 90.0) % 180.0
  pixel_m = float(np.mean(camera.metres_per_pixel(mask.shape)))
  width = _extent_along(pts, close_yaw, pixel_m * (camera.HEIGHT - top_z) / camera.HEIGHT)
  # The palm (PALM_ABOVE_GRASP over the grasp point) must clear what lies under the hand.
  under = under_hand(xy.reshape(-1, 2) - (x, y), close_yaw)
  highest = float(heights.reshape(-1)[under].max(initial=0.0))
  z = max(top_z - config.grasp_depth, highest - PALM_ABOVE_GRASP + config.palm_clearance,
          config.min_grasp_height)
  # The fingers come down beside the object at the pre-shaped opening: raised to clear
  # what stands there.
  landing = fingers_at(xy.reshape(-1, 2) - (x, y), close_yaw, width, config)
  h_land = heights.reshape(-1)[landing]
  below = float(h_land[stands(h_land, config)].max(initial=0.0))
  if below > 0.0:
    z = max(z, below + config.finger_clearance + FINGERTIP_BELOW_GRASP)
  grasp = Grasp(float(x), float(y), float(z), float(close_yaw), width, top_z)
  centre = (float(x), float(y))
  fits = width + 2.0 * config.min_finger_margin <= GRIPPER_MAX_OPENING

  def sucked() -> Grasp | None:
    found = suction_grasps(xy, heights, mask, centre, hand_turns(close_yaw, config), config)
    return found[0] if found else None

  def hangs(g: Grasp) -> bool:
    """A sampled jaw grasp that suction replaces where it seals: farther than
    ``suction_lever`` from the footprint's centroid (``jaw_grasps``' max_lever's; a
    handle), or ``tight``."""
    middle = pts.mean(axis=0)
    return (math.hypot(g.x - middle[0], g.y - middle[1]) > config.suction_lever
            or tight(g.width, pixel_m, config))

  if config.grasp_mode == "centroid":
    return grasp, float(major), top_all, centre
  if fits and reaches(grasp, config):
    # A thin thing's side (a knife's blade) slips out of the pads, and fingers that may
    # not fit knock a glass over; a cup on its top holds.
    weak = not pinches(grasp, config) or tight(width, pixel_m, config)
    held = sucked() if config.suction and weak else None
    return (grasp if held is None else held), float(major), top_all, centre
  order = grasp_order(top_all, config)
  for kind in order:
    if kind == "suction":
      found = sucked()
    else:
      found = sample_grasps(xy, heights, mask, centre, config)
      if found is not None and order[-1] == "suction" and hangs(found):
        found = sucked() or found
    if found is not None:
      return found, float(major), top_all, centre
  return grasp._replace(strategy="none"), float(major), top_all, centre


def tight(width: float, pixel_m: float, config: PlannerConfig) -> bool:
  """Whether a jaw grasp's fingers may not fit around a slice of estimated ``width`` with
  ``min_finger_margin`` a side: a width counted in pixels may be a pixel short (each edge
  lies between an end pixel's centre and the next one's). Such grasps give way to suction
  where it seals: a glass 7.4 cm across, read as 7.1 cm at 6 mm pixels, was knocked over
  by fingers that open to 8 cm."""
  return width + pixel_m + 2.0 * config.min_finger_margin > GRIPPER_MAX_OPENING


def fingers_at(d: np.ndarray, yaw_deg: float, width: float, config: PlannerConfig
               ) -> np.ndarray:
  """[...] bool: which points ``d`` [..., 2] (table offsets from the grasp point) lie under
  the two fingers as they come down (``hand.fingers_down``), closing along ``yaw_deg``."""
  return fingers_down(*hand_frame(d, yaw_deg), width, config)


def stands(heights: np.ndarray, config: PlannerConfig) -> np.ndarray:
  """[...] bool: which heights are something the fingertips must clear: above
  ``finger_clearance`` (lower is the table, where the fingertips of a thin thing's grasp
  come down)."""
  return heights > config.finger_clearance


def lowest_tip(config: PlannerConfig) -> float:
  """The fingertips' lowest height (the grasp point at ``min_grasp_height``), metres."""
  return config.min_grasp_height - FINGERTIP_BELOW_GRASP


def reaches(grasp: Grasp, config: PlannerConfig) -> bool:
  """Whether a jaw grasp's fingertips come down onto the object: ``min_engagement`` below
  its top, or as low as they ever go (``lowest_tip``: a fork 4 mm thin). The palm rule
  raises a grasp whose hand would land on a taller neighbour; raised above the object's
  top, the fingers close on air."""
  tip = grasp.z - FINGERTIP_BELOW_GRASP
  return tip <= max(grasp.top_z - config.min_engagement, lowest_tip(config)) + 1e-9


def pinches(grasp: Grasp, config: PlannerConfig) -> bool:
  """Whether a jaw grasp's pads squeeze at least ``min_pinch`` of the object's side (its
  top above the fingertips). A knife's blade, 2 mm above the lowest the fingertips go, is
  pinched by its upper edge; MuJoCo's pads let it slide out on the lift."""
  return grasp.top_z - (grasp.z - FINGERTIP_BELOW_GRASP) >= config.min_pinch - 1e-9


def hand_turns(yaw_deg: float, config: PlannerConfig) -> list[float]:
  """Hand yaws every ``180 / sample_yaws`` degrees from ``yaw_deg``, the smallest turns
  first (a suction cup is round: only the hand's footprint turns)."""
  turns = sorted(range(config.sample_yaws),
                 key=lambda k: abs(wrap_deg(180.0 * k / config.sample_yaws, 180.0)))
  return [(yaw_deg + 180.0 * k / config.sample_yaws) % 180.0 for k in turns]


def grasp_order(top_all: float, config: PlannerConfig) -> tuple[str, ...]:
  """Which samplers to try when the centroid grasp does not fit: suction first for flat
  objects (the fingers would pinch a few mm of side), else the jaw sampler first."""
  if not config.suction:
    return ("jaw",)
  return ("suction", "jaw") if top_all <= config.suction_first_below else ("jaw", "suction")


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


def contact_tilt(edge: np.ndarray, normals: np.ndarray, eu: np.ndarray, ev: np.ndarray,
                 side: float) -> np.ndarray:
  """Per candidate row, tan of the angle between a pad's closing direction and the face
  it squeezes: the mean outward normal (``depth.outward_normals``) of the slice's
  outermost points on ``side`` (+1: the pad at largest u, -1: smallest). 0 for a face
  square to the closing direction, tan(asin(d / r)) for a chord of a circle of radius r at
  distance d from its centre; infinite for a face turned away from the pad. Rows with no
  normal there (a flat map) give 0.

  Args:
    edge: [C, M] bool, the slice's outermost points on that side; normals: [C, M, 2] their
      outward normals; eu, ev: [2] the closing direction and across it; side: +1 or -1.

  Returns:
    [C] tan of the tilt.
  """
  n = np.where(edge[..., None], normals, 0.0).sum(axis=1)  # [C, 2]
  along, across = side * (n @ eu), np.abs(n @ ev)
  flat = np.hypot(along, across) <= 1e-9
  with np.errstate(invalid="ignore", divide="ignore"):
    tilt = np.where(along > 0.0, across / along, np.inf)
  return np.where(flat, 0.0, tilt)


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
      opening: ``hand.fingers_down``) must come down on free space: whatever stands there
      (``stands``: not the table) ``finger_clearance`` below the fingertips, raising the
      grasp (once) if that keeps ``min_engagement`` (or, for a thing thinner than that,
      the fingertips as low as they go, as ``reaches`` allows the centroid grasp);
    * antipodal: the slice's two halves across the fingers (v < 0, v >= 0) end within
      ``contact_tolerance`` of each other on both sides, so the faces the pads squeeze
      run across them (no corners, no tangent caps of round edges), and the slice's
      outermost points stand ``min_engagement`` above the fingertips (faces, not the
      rounded top of a fruit squeezed above its equator);
    * friction: the outward normal of each face the pads squeeze (``contact_tilt``, from
      the height map's gradient blurred over ``normal_blur``) turns at most
      ``friction_angle`` from the closing direction, so that the squeeze stays inside the
      friction cone (a chord of a round glass does not); slices no wider than twice the
      blur (handles) are left to the antipodal test;
    * the grasp point lies within ``max_lever`` of the footprint's centroid (the mask's
      back-projected points: about the centre of mass), since the pads resist little
      torque: a laptop pinched by its lid's edge swings out of them.
  Per closing direction the cheapest feasible one is kept: distance from the object's
  centre (torque) plus ``base_weight`` times the distance from the robot's base, less the
  engagement depth. Grasp quality beyond these tests is not weighed; at 6 mm pixels a
  face's tilt is read to within several degrees.

  Args:
    xy: [H, W_, 2] back-projected table (x, y) of every pixel; heights: [H, W_].
    mask: [H, W_] bool, the object's pixels; centre: its perceived centre (x, y).
    config: planner constants.

  Returns:
    Grasps (strategy "rim" or "part"), at most one per closing direction, by cost; empty
    if no candidate is feasible.
  """
  pixel_m = float(np.mean(camera.metres_per_pixel(mask.shape)))
  normals = outward_normals(heights, mask, config.normal_blur / pixel_m)
  win = hand_windows(xy, heights, mask, config, fields=(normals,))
  if win is None:
    return []
  cand, _, d, hh, obj, (nrm,) = win
  middle = xy[mask].mean(axis=0)  # the footprint's centroid: about the centre of mass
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
      finger = fingers_down(np.abs(u - shift[:, None]), np.abs(v), width[:, None], config)
      fh = np.where(finger & stands(hh, config), hh, -np.inf).max(axis=1)
      # Antipodal: the slice's halves across the fingers (v < 0, v >= 0) end at the same
      # faces, else the pads squeeze a corner or a curved edge, which slips out.
      lo_half, hi_half = grasped & (v < 0.0), grasped & (v >= 0.0)
      with np.errstate(invalid="ignore"):
        skew = np.maximum(
            np.abs(np.where(lo_half, u, np.inf).min(1) - np.where(hi_half, u, np.inf).min(1)),
            np.abs(np.where(lo_half, u, -np.inf).max(1)
                   - np.where(hi_half, u, -np.inf).max(1)))
      edge_lo = grasped & (u <= umin[:, None] + pixel_m)
      edge_hi = grasped & (u >= umax[:, None] - pixel_m)
      # Friction: each face the pads squeeze turns at most friction_angle from square to
      # the closing direction (a chord of a round body pushes it out of the fingers). A
      # slice within twice the blur (a handle) has no faces the blurred map can tell
      # apart: the antipodal test below stands for it.
      tilt = np.maximum(contact_tilt(edge_hi, nrm, eu, ev, +1.0),
                        contact_tilt(edge_lo, nrm, eu, ev, -1.0))
      # Faces, not a rounded top: the slice's outermost points stand min_engagement above
      # the fingertips (a lid's or a wall's edge), else the pads squeeze above a bulge.
      face = np.minimum(np.where(edge_lo, hh, -np.inf).max(1),
                        np.where(edge_hi, hh, -np.inf).max(1)) - tip
      # A thin thing (scissors' blades) engages less: its fingertips go as low as they go.
      low = tip <= lowest_tip(config) + 1e-9
      ok = (np.isfinite(top) & lo_half.any(axis=1) & hi_half.any(axis=1)
            & ((face >= config.min_engagement) | (low & (face > 0.0)))
            & (width + 2.0 * config.min_finger_margin <= GRIPPER_MAX_OPENING)
            & ((top - tip >= config.min_engagement) | low)
            & (skew <= config.contact_tolerance)
            & ((tilt <= math.tan(math.radians(config.friction_angle)) + 1e-9)
               | (width <= 2.0 * config.normal_blur)))
      clear = fh <= tip - config.finger_clearance
      if np.all(clear | ~ok):
        break
      tip = np.where(ok & ~clear, fh + config.finger_clearance, tip)
    ok &= fh <= tip - config.finger_clearance + 1e-9
    if not ok.any():
      continue
    gx = cand[:, 0] + shift * eu[0]
    gy = cand[:, 1] + shift * eu[1]
    ok &= np.hypot(gx - middle[0], gy - middle[1]) <= config.max_lever
    if not ok.any():
      continue
    cost = (np.hypot(gx - centre[0], gy - centre[1])
            + config.base_weight * np.hypot(gx - config.robot_base[0],
                                            gy - config.robot_base[1])
            - np.minimum(top - tip, 0.03))
    cost = np.where(ok, cost, np.inf)
    i = int(np.argmin(cost))
    # A rim: the object goes on beyond exactly one finger (its wall's other side).
    uu = u[i] - shift[i]
    beyond = obj[i] & in_v[i] & (
        np.abs(uu) > finger_opening(width[i], config) / 2.0 + FINGER_THICKNESS)
    sides = int(np.any(beyond & (uu > 0))) + int(np.any(beyond & (uu < 0)))
    found.append((float(cost[i]), k, Grasp(
        float(gx[i]), float(gy[i]), float(tip[i] + FINGERTIP_BELOW_GRASP), float(yaw),
        float(width[i]), float(top[i]), "rim" if sides == 1 else "part")))
  return [g for _, _, g in sorted(found, key=lambda f: f[:2])]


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
