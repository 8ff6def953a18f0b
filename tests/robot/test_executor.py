"""The teleport executor and the reports: exact placement, the rotation axis from depth,
the patch-shift prediction realised, displaced and toppled objects."""

import dataclasses
import math

import numpy as np
import pytest

from tsjax import camera, geometry
from tsjax.robot import executor, places, types
from tsjax.robot.config import PlannerConfig
from tsjax.types import Action
from tsjax.world.scene import PlacedObject, Scene

from robot_scenes import box_instance, make_scene, synthetic


def test_teleport_places_exactly():
  box = box_instance(0.12, 0.05, 0.06)
  scene = make_scene(PlacedObject(box, 0.1, -0.1, 20.0), PlacedObject(box, -0.1, 0.2, 0.0))
  seg, depth = synthetic([(0.1, -0.1, 20.0, 0.12, 0.05, 0.06),
                          (-0.1, 0.2, 0.0, 0.12, 0.05, 0.06)])
  plan = places.plan_pick_place(seg, depth, 0, 0.0, 0.1, 90.0)
  new, rep = executor.TeleportExecutor().execute(scene, plan)
  o = new.objects[0]
  # The perceived centre lands on the target exactly; it is the box's centre to within a
  # fraction of a pixel, and the target is (0, 0.1) seen from the box's top, 6 cm up.
  assert rep.position_error == pytest.approx(0.0, abs=1e-9)
  assert (o.x, o.y) == pytest.approx((0.0, 0.1 * 0.95), abs=1e-3)
  assert o.yaw == pytest.approx(20.0 + plan.rotation_deg)
  assert new.objects[1] == scene.objects[1]
  assert rep.success and rep.yaw_error == pytest.approx(0.0, abs=1e-9)
  assert rep.major_yaw_error < 2.0  # 20 + ~70 = 90
  assert not (rep.collision or rep.grasp_missed or rep.dropped or rep.ik_failed)


@pytest.mark.parametrize("depth_axis", [False, True])
def test_depth_axis_turns_a_tall_object_onto_the_bin(depth_axis):
  """A laptop off the optical axis, turned to bin 0 (major axis along table x) at a cell
  near the middle: from its footprint's axis (``depth_axis``) the move leaves the body
  within 3° of x; from its mask's, the raised screen's skew stays in the turn."""
  from tsjax import render
  from tsjax.world import objects, physics
  inst = objects.instances("laptop")[0]
  scene = physics.settle(Scene("office", (PlacedObject(inst, -0.15, 0.0, 0.0),)))
  obs = render.render(scene, camera.DEFAULT_SIZE, "pybullet")
  config = PlannerConfig(depth_axis=depth_axis)
  plan = places.plan_action(obs.seg, obs.depth, Action(0, 6, 8, 0), 2, camera.DEFAULT_GRID,
                            config)
  new, rep = executor.TeleportExecutor().execute(scene, plan)
  off = abs(float(geometry.wrap_deg(geometry.object_yaw(new.objects[0]), 180.0)))
  off = min(off, 180.0 - off)
  assert (off < 3.0) if depth_axis else (off > 10.0), off


def test_report_flags_a_displaced_neighbour():
  box = box_instance(0.12, 0.05, 0.06)
  before = make_scene(PlacedObject(box, 0.1, -0.1, 0.0), PlacedObject(box, -0.1, 0.2, 0.0))
  after = make_scene(PlacedObject(box, 0.0, 0.1, 90.0), PlacedObject(box, -0.1, 0.215, 0.0))
  g = types.Grasp(0.1, -0.1, 0.03, 90.0, 0.05, 0.06)
  plan = types.PlacePlan(0, g, 0.1, -0.1, 0.0, 0.0, 0.1, 90.0, 90.0, 0.035, 0.2, 0.0)
  rep = types.make_report(before, after, plan, placed=True)
  assert rep.collision and not rep.success
  assert rep.max_displacement == pytest.approx(0.015)
  assert rep.position_error == pytest.approx(0.0, abs=1e-12)
  assert not rep.toppled
  # Rolled onto its long side (90 deg about x, resting): its top drops from 6 to 5 cm,
  # less than max(1.5 cm, 25 %): not toppled. Stood on its end (90 deg about y): toppled.
  h = math.sqrt(0.5)
  rolled = dataclasses.replace(after.objects[0], z=0.025, quat=(h, 0.0, 0.0, h))
  on_end = dataclasses.replace(after.objects[0], z=0.06, quat=(0.0, h, 0.0, h))
  for obj, fell in ((rolled, False), (on_end, True)):
    rep = types.make_report(before, make_scene(obj, before.objects[1]), plan, placed=True)
    assert rep.toppled == fell


@pytest.mark.parametrize("category, start, yaw, cell", [
    ("cup", (0.2, 0.3), 35.0, (9, 2)),  # a tall object from one corner of the view to another
    ("spoon", (-0.15, 0.1), 35.0, (3, 12)),  # a flat one whose origin is not its centroid
    ("knife", (0.0, -0.2), 35.0, (6, 4)),
])
def test_teleport_realises_the_patch_shift_prediction(category, start, yaw, cell):
  """What the planner predicts for a move (the object's patch pasted with its mask centroid
  on the cell centre, turned to the bin) is what the executor does: the re-observed mask
  lands within a pixel and a half of the predicted one and overlaps it. (Most of what is
  left is the patch's rotation: a thin part such as a spoon's handle, warped bilinearly,
  loses pixels under the footprint's alpha threshold; the spoon's centroid moves 1.4 px.
  Carrying the origin instead of the perceived centre was off by 2-4 px.)"""
  import jax.numpy as jnp
  from tsjax import agent, dynamics
  from tsjax.world import objects
  inst = objects.instances(category)[0]
  scene = make_scene(PlacedObject(inst, *start, yaw))
  cfg = agent.AgentConfig(max_objects=2)
  obs, ps = agent.observe(scene, cfg)
  for rot in (0, 1):
    action = jnp.array([0, *cell, rot])
    predicted = np.asarray(dynamics.occupancy(ps, dynamics.apply(ps, ps.poses, action)))
    plan = agent.action_to_plan(obs, action, cfg)
    moved, rep = executor.TeleportExecutor().execute(scene, plan)
    seen, _ = agent.observe(moved, cfg)
    seen = seen.seg == 1
    err = np.linalg.norm(np.argwhere(seen).mean(0) - np.argwhere(predicted).mean(0))
    assert err < 1.5, (rot, err)
    assert (seen & predicted).sum() / (seen | predicted).sum() > 0.6, rot


def test_patches_and_robot_turn_an_object_the_same_way_round():
  """A spoon at 150° goes to bin 0: +30° and -150° both put its axis there, but only one
  puts the bowl where the patch has it. The patch and the robot both take the smaller
  (``ellipse.axis_rotation``), so the predicted bowl is where the bowl lands."""
  import jax.numpy as jnp
  from tsjax import agent, dynamics
  from tsjax.world import objects
  scene = make_scene(PlacedObject(objects.instances("spoon")[0], -0.15, 0.1, 150.0))
  cfg = agent.AgentConfig(max_objects=2)
  obs, ps = agent.observe(scene, cfg)
  action = jnp.array([0, 3, 12, 0])
  predicted = np.asarray(dynamics.occupancy(ps, dynamics.apply(ps, ps.poses, action)))
  plan = agent.action_to_plan(obs, action, cfg)
  assert plan.rotation_deg == pytest.approx(30.0, abs=2.0)
  moved, _ = executor.TeleportExecutor().execute(scene, plan)
  seen = agent.observe(moved, cfg)[0].seg == 1
  assert (seen & predicted).sum() / (seen | predicted).sum() > 0.6
  # The bowl is the wide end: the half of each mask with more pixels is the same half.
  mid = int(np.argwhere(seen)[:, 0].mean())
  assert (seen[:mid].sum() > seen[mid:].sum()) == (predicted[:mid].sum() > predicted[mid:].sum())
