"""The low-level planner's constants (``tsjax.robot.grasps``, ``tsjax.robot.places``) and the
simulated arms' (``tsjax.robot.motion``, ``pybullet_arm``, ``mujoco_arm``)."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
  """The low-level planner's constants: grasp heights and clearances, the grasp samplers,
  suction, transit, and the place check (metres and degrees)."""

  grasp_depth: float = 0.035  # grasp point below the object's top, metres
  min_grasp_height: float = 0.0085  # grasp point never lower (fingertips 7 mm below it)
  top_radius: float = 0.015  # the top is read within this radius of the grasp point, metres
  top_band: float = 0.01  # surface this close to the object's top is its top face, metres
  axis: str = "surface"  # the grasp's major axis: back-projected "surface" or "mask" ellipse
  palm_clearance: float = 0.01  # palm at least this far above anything under the hand
  top_quantile: float = 0.9  # robust "top": this quantile of the heights there
  travel_clearance: float = 0.04  # carried object's bottom above everything else, metres
  min_lift: float = 0.08  # grasp point at least this far above the grasp height in transit
  # Cap on the transit height of the grasp point, metres. The carried object's bottom
  # clears everything else by travel_clearance below it: a 24 cm cleanser held 3.5 cm
  # under its top needs 0.49 m beside another (at 0.32 it swept 3 of 30 tall bottles'
  # neighbours); ``ArmConfig.low_travel_z`` is the fallback where the arm cannot reach.
  max_travel_height: float = 0.5
  release_clearance: float = 0.005  # object bottom above its support when released
  grasp_mode: str = "auto"  # "auto": centroid if it fits, else sample_grasps; "centroid"
  finger_margin: float = 0.012  # fingers open this much wider than the object per side
  min_finger_margin: float = 0.004  # ... and at least this much (opening permitting)
  finger_clearance: float = 0.004  # fingertips at least this far above what is under them
  min_engagement: float = 0.008  # fingertips at least this far below the grasped top
  min_pinch: float = 0.003  # a centroid grasp pinching less of the side goes to suction
  sample_spacing: float = 0.008  # spacing of sampled grasp points, metres
  sample_yaws: int = 12  # closing directions sampled over [0, 180)
  max_candidates: int = 250  # at most this many sampled grasp points (coarser grid if more)
  contact_tolerance: float = 0.004  # antipodal test: face misalignment allowed, metres
  friction_angle: float = 20.0  # each squeezed face at most this far from square to the
  #                               closing direction (within the pads' friction cone), degrees
  normal_blur: float = 0.011  # the height map is blurred over this before faces' normals
  #                             are read from its gradient, metres
  max_lever: float = 0.08  # sampled jaw grasps this close to the footprint's centroid:
  #                          the pads resist little torque (a laptop held by its lid's
  #                          edge swings out of them), metres
  # A sampled jaw grasp farther than this from the footprint's centroid (a handle) gives
  # way to a suction grasp on the top where one seals: the object hangs off the pads and
  # swings in them (cups and mugs by their handles were placed up to 3 cm and 30 degrees
  # off), and a pad can slip through a loop handle's hole and hook it (MuJoCo), metres.
  suction_lever: float = 0.025
  robot_base: tuple[float, float] = (-0.46, 0.0)  # table (x, y) of the arm's base
  base_weight: float = 0.3  # cost per metre of distance from the base (prefer near rims)
  suction: bool = True  # no parallel-jaw grasp: a suction grasp on a flat top (plan_suction)
  suction_radius: float = 0.012  # the cup's seal: a flat disc of the object this wide, metres
  suction_flatness: float = 0.004  # heights in that disc within this of each other, metres
  suction_press: float = 0.002  # the closed fingertips go this far below the top, metres
  suction_first_below: float = 0.04  # objects this low try suction before sample_grasps
  place_check: bool = True  # pick a grasp whose hand clears the other objects at the place
  depth_axis: bool = False  # the rotation axis φ is the footprint's ellipse (the mask
  #                           back-projected with depth, ``ellipse.to_footprint``), as the
  #                           planner's patches (``AgentConfig.depth_axis``); else the mask's
  same_grasp_distance: float = 0.01  # grasps this close (metres) ... are the same grasp
  same_grasp_yaw: float = 20.0  # ... with closing directions this close (degrees)


@dataclasses.dataclass(frozen=True)
class ArmConfig:
  table_z: float = 0.626  # world height of the table top (pybullet_data table.urdf)
  base_x: float = -0.46  # Panda base in the table frame: in front of the workspace, facing +x
  base_y: float = 0.0
  time_step: float = 1.0 / 240.0
  speed: float = 0.3  # Cartesian speed of the hand, m/s
  turn_speed: float = 90.0  # wrist turning speed, degrees/s
  waypoint: float = 0.01  # spacing of IK waypoints along a line, metres
  joint_speed: float = 1.5  # rad/s for joint-space moves
  pregrasp: float = 0.10  # approach and retreat distance above the grasp / place, metres
  grip_force: float = 40.0  # N per finger
  finger_margin: float = 0.012  # fingers open this much wider than the object on each side
  release_margin: float = 0.004  # ... and at the place, letting go, only this much
  close_seconds: float = 0.5
  open_seconds: float = 0.3
  settle_tolerance: float = 0.003  # rad, joint error that ends a move
  settle_steps: int = 120  # at most this many extra steps to reach a segment's end
  lift_check: float = 0.02  # the object counts as lifted if it rose this much, metres
  hold_tolerance: float = 0.03  # carried object within this of where it was in the hand
  min_finger_gap: float = 0.002  # fingers closed tighter than this hold nothing
  collision_threshold: float = 0.01  # another object moved more than this: collision
  block_tolerance: float = 0.015  # grasp point this far from a reached waypoint: blocked
  # A line's waypoints (1 cm or 5 degrees apart, each solved from the one before) may
  # turn a joint at most this much from one to the next; more is a jump to another IK
  # branch, not a path along the line.
  max_joint_step: float = 0.5
  low_travel_z: float = 0.32  # a path out of reach at the plan's travel height: this one
  ik_position_tolerance: float = 0.003
  ik_angle_tolerance: float = 3.0  # degrees
  ik_restarts: int = 16  # random IK seeds for the hover pose, after the structured ones:
  #                        near the base 4 found no path for 3 of 4 objects, 16 for 2
  # A plan with no feasible grasp (Grasp.strategy "none") still carries the centroid
  # grasp: try it anyway (objects a little wider than the opening sometimes hold), or not.
  attempt_without_grasp: bool = True
  # A suction cup at the closed fingertips (plans of Grasp.strategy "suction"): it holds
  # the object it touches (within suction_reach) by a rigid attachment of at most
  # suction_force newtons; False: such plans are not attempted (reported "no_grasp").
  suction: bool = True
  suction_force: float = 60.0
  suction_reach: float = 0.006
  # At the place the hand goes on down below the planned release height, at most
  # place_probe (and no further than the plan's hand_clearance, so that the fingers open
  # clear of the neighbours), place_step at a time at place_speed, until the object
  # touches its support: pushed up in the hand by contact_rise, or the hand held back
  # (down by less than half a step).
  place_probe: float = 0.03
  place_step: float = 0.002
  place_speed: float = 0.05
  contact_rise: float = 0.001
