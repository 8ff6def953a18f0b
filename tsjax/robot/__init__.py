"""Simulated robots that execute ``tsjax.lowlevel`` pick-and-place plans.

``pybullet_arm.PyBulletArm`` and ``mujoco_arm.MujocoArm``: a Franka Panda (the
``pybullet_data`` model) on a table, top-down grasps, physics throughout. Both follow
``tsjax.lowlevel.Executor``: ``execute(scene, plan) -> (new_scene, ExecutionReport)``.
"""
