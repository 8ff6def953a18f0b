"""The robot: the low-level pick-and-place planner and the executors (paper §V-B).

  ``types``: what the planner and the executors exchange (``Grasp``, ``PlacePlan``,
      ``ExecutionReport``, the ``Executor`` protocol, ``make_report``).
  ``config``: ``PlannerConfig``, the planner's constants; ``ArmConfig``, the arms'.
  ``depth``: the depth image in the table frame (heights, back-projection, an object's mask).
  ``hand``: the Franka hand's geometry (opening, palm, fingers, footprint).
  ``grasps``: top-down grasps from a mask and the depth image (parallel-jaw; ``suction``:
      the suction cup's).
  ``places``: a high-level action -> a ``PlacePlan`` (``plan_action``, ``plan_pick_place``).
  ``executor``: ``TeleportExecutor``, ``FallbackExecutor``, ``make_executor``,
      ``execute_action``.
  ``ik``: the Panda's inverse kinematics for a top-down hand (damped least squares, seeds).
  ``motion``, ``pybullet_arm``, ``mujoco_arm``: a Franka Panda (the ``pybullet_data``
      model) on a table executing plans with physics, in PyBullet and in MuJoCo; both follow
      ``types.Executor``: ``execute(scene, plan) -> (new_scene, ExecutionReport)``.
"""

from __future__ import annotations

from tsjax.robot.config import PlannerConfig
from tsjax.robot.depth import backproject, heights_from_depth
from tsjax.robot.executor import (FallbackExecutor, TeleportExecutor, execute_action,
                                  make_executor)
from tsjax.robot.grasps import jaw_grasps, plan_grasp, principal_yaw, same_grasp, sample_grasps
from tsjax.robot.hand import (FINGER_HALF_WIDTH, FINGER_THICKNESS, FINGERTIP_BELOW_GRASP,
                              GRIPPER_MAX_OPENING, HAND_HALF_LENGTH, HAND_HALF_WIDTH,
                              PALM_ABOVE_GRASP)
from tsjax.robot.suction import plan_suction, suction_grasps
from tsjax.robot.places import (image_centre, place_clearance, place_rotation, plan_action,
                                plan_pick_place, seen_at_height)
from tsjax.robot.types import (GRASP_STRATEGIES, REASONS, ExecutionReport, Executor, Grasp,
                               PlacePlan, PlanError, make_report, top_height)

__all__ = [
    "ExecutionReport", "Executor", "FallbackExecutor", "GRASP_STRATEGIES",
    "GRIPPER_MAX_OPENING", "Grasp", "PlacePlan", "PlanError", "PlannerConfig", "REASONS",
    "TeleportExecutor", "backproject", "execute_action", "image_centre", "jaw_grasps",
    "make_executor", "make_report", "place_clearance",
    "place_rotation", "plan_action", "plan_grasp", "plan_pick_place", "plan_suction",
    "same_grasp",
    "sample_grasps", "seen_at_height", "suction_grasps",
    "FINGER_HALF_WIDTH", "FINGER_THICKNESS", "FINGERTIP_BELOW_GRASP", "HAND_HALF_LENGTH",
    "HAND_HALF_WIDTH", "PALM_ABOVE_GRASP", "heights_from_depth", "principal_yaw",
    "top_height",
]
