"""The robot: the low-level pick-and-place planner and the executors (paper §V-B).

  ``types``: what the planner and the executors exchange (``Grasp``, ``PlacePlan``,
      ``ExecutionReport``, the ``Executor`` protocol, ``make_report``).
  ``config``: ``PlannerConfig``, the planner's constants.
  ``depth``: the depth image in the table frame (heights, back-projection, an object's mask).
  ``hand``: the Franka hand's geometry (opening, palm, fingers, footprint).
  ``grasps``: top-down parallel-jaw and suction grasps from a mask and the depth image.
  ``places``: a high-level action -> a ``PlacePlan`` (``plan_action``, ``plan_pick_place``).
  ``executor``: ``TeleportExecutor``, ``FallbackExecutor``, ``make_executor``,
      ``execute_action``.
  ``motion``, ``pybullet_arm``, ``mujoco_arm``: a Franka Panda (the ``pybullet_data``
      model) on a table executing plans with physics, in PyBullet and in MuJoCo; both follow
      ``types.Executor``: ``execute(scene, plan) -> (new_scene, ExecutionReport)``.
"""
