"""Executors (``execute(scene, plan) -> (new_scene, ExecutionReport)``) and the one place
that makes them (``make_executor``):

  ``TeleportExecutor``: puts the object exactly at the planned pose, no physics.
  ``tsjax.robot.pybullet_arm.PyBulletArm``: a Franka Panda on a table, with physics.
  ``tsjax.robot.mujoco_arm.MujocoArm``: the same Panda and objects in MuJoCo.
  ``FallbackExecutor``: an arm that hands what it cannot grasp to the teleport executor.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from tsjax import camera
from tsjax.geometry import object_yaw, quat_from_yaw, quat_mul, wrap_deg
from tsjax.robot.config import PlannerConfig
from tsjax.robot.places import plan_action
from tsjax.robot.types import (ExecutionReport, Executor, PlacePlan, PlanError, make_report,
                               rotate_xy)
from tsjax.world.scene import PlacedObject, Scene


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
    x, y = np.array([plan.target_x, plan.target_y]) + rotate_xy(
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
