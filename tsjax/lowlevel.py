"""A re-export of ``tsjax.robot`` for modules not yet moved: the low-level planner's and the
executors' public names, each defined in one module of ``tsjax.robot`` (``types``,
``config``, ``depth``, ``hand``, ``grasps``, ``places``, ``executor``), and the camera's
``pixel_to_table_at_height``. New code imports them from there.
"""

from __future__ import annotations

from tsjax.camera import pixel_to_table_at_height
from tsjax.robot.config import PlannerConfig
from tsjax.robot.depth import backproject, heights_from_depth
from tsjax.robot.executor import (FallbackExecutor, TeleportExecutor, execute_action,
                                  make_executor)
from tsjax.robot.grasps import (jaw_grasps, plan_grasp, plan_suction, principal_yaw,
                                same_grasp, sample_grasps, suction_grasps)
from tsjax.robot.hand import (FINGER_HALF_WIDTH, FINGER_THICKNESS, FINGERTIP_BELOW_GRASP,
                              GRIPPER_MAX_OPENING, HAND_HALF_LENGTH, HAND_HALF_WIDTH,
                              PALM_ABOVE_GRASP)
from tsjax.robot.places import (image_centre, place_clearance, place_rotation, plan_action,
                                plan_pick_place, seen_at_height)
from tsjax.robot.types import (GRASP_STRATEGIES, REASONS, ExecutionReport, Executor, Grasp,
                               PlacePlan, PlanError, make_report, top_height)

__all__ = [
    "ExecutionReport", "Executor", "FallbackExecutor", "GRASP_STRATEGIES",
    "GRIPPER_MAX_OPENING", "Grasp", "PlacePlan", "PlanError", "PlannerConfig", "REASONS",
    "TeleportExecutor", "backproject", "execute_action", "image_centre", "jaw_grasps",
    "make_executor", "make_report", "pixel_to_table_at_height", "place_clearance",
    "place_rotation", "plan_action", "plan_grasp", "plan_pick_place", "plan_suction",
    "same_grasp",
    "sample_grasps", "seen_at_height", "suction_grasps",
    "FINGER_HALF_WIDTH", "FINGER_THICKNESS", "FINGERTIP_BELOW_GRASP", "HAND_HALF_LENGTH",
    "HAND_HALF_WIDTH", "PALM_ABOVE_GRASP", "heights_from_depth", "principal_yaw",
    "top_height",
]
