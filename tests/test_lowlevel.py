"""Low-level planner (grasp, place rotation) and the simulated Panda executors."""

import dataclasses
import math

import numpy as np
import pytest

from tsjax import geometry
from tsjax import lowlevel
from tsjax import camera
from tsjax.types import Action
from tsjax.world.scene import Instance, Part, PlacedObject, Scene

SIZE = (240, 320)  # fine pixels for the synthetic tests: 2.9 mm per pixel


def _box(length, width, height, mass=0.2, category="box"):
  part = Part("box", (length / 2, width / 2, height / 2), (0.0, 0.0, height / 2),
              rgba=(0.8, 0.2, 0.2, 1.0))
  return Instance(category, 0, (part,), mass, (length, width), height)


def _synthetic(boxes, size=SIZE):
  """seg and depth of boxes seen from above with their tops only (no sides): pixel (r, c)
  belongs to a box if its ray meets the box's top rectangle. boxes: (x, y, yaw, L, W, h)."""
  rows, cols = np.indices(size)
  seg = np.zeros(size, np.int16)
  depth = np.full(size, camera.HEIGHT, np.float32)
  for i, (x0, y0, yaw, length, width, h) in enumerate(boxes):
    x, y = lowlevel.pixel_to_table_at_height(rows + 0.5, cols + 0.5, h, size)
    t = math.radians(yaw)
    u = (x - x0) * math.cos(t) + (y - y0) * math.sin(t)
    v = -(x - x0) * math.sin(t) + (y - y0) * math.cos(t)
    inside = (np.abs(u) <= length / 2) & (np.abs(v) <= width / 2)
    seg[inside] = i + 1
    depth[inside] = camera.HEIGHT - h
  return seg, depth


# --------------------------------------------------------------------------- arithmetic


@pytest.mark.parametrize("current, target, expected", [
    (10.0, 100.0, 90.0),     # a quarter turn
    (10.0, 20.0, 10.0),
    (170.0, 10.0, 20.0),     # 170 -> 190 is the same axis as 10
    (10.0, 170.0, -20.0),
    (0.0, 135.0, -45.0),     # -45 beats +135
    (0.0, 90.0, 90.0),       # the tie goes to +90: the range is (-90, 90]
    (30.0, 30.0, 0.0),
    (179.0, 1.0, 2.0),
])
def test_place_rotation_takes_the_shorter_way(current, target, expected):
  r = lowlevel.place_rotation(current, target)
  assert r == pytest.approx(expected, abs=1e-9)
  assert -90.0 < r <= 90.0
  # Turning the axis by r lands on the target axis (mod 180).
  assert geometry.wrap_deg(current + r - target, 180.0) == pytest.approx(0.0, abs=1e-9)


def test_back_projection_inverts_the_camera():
  x, y, z = 0.21, -0.33, 0.12
  row, col = camera.project(x, y, z, SIZE)
  assert lowlevel.pixel_to_table_at_height(row, col, z, SIZE) == pytest.approx((x, y))
  # At the table plane it is the camera's own inverse.
  assert lowlevel.pixel_to_table_at_height(10.0, 20.0, 0.0, SIZE) == pytest.approx(
      camera.pixel_to_table(10.0, 20.0, SIZE))


# --------------------------------------------------------------------------- grasp plan


@pytest.mark.parametrize("yaw", [0.0, 30.0, 100.0])
def test_grasp_on_synthetic_box(yaw):
  x0, y0, length, width, h = 0.12, -0.2, 0.12, 0.05, 0.06
  seg, depth = _synthetic([(x0, y0, yaw, length, width, h)])
  g, major = lowlevel.plan_grasp(seg, depth, 0)
  mpp = camera.metres_per_pixel(SIZE)[0]
  assert (g.x, g.y) == pytest.approx((x0, y0), abs=mpp)  # the centroid
  assert geometry.wrap_deg(major - yaw, 180.0) == pytest.approx(0.0, abs=2.0)
  # The fingers close across the minor axis; the width is the box's width.
  assert geometry.wrap_deg(g.yaw_deg - (yaw + 90.0), 180.0) == pytest.approx(0.0, abs=2.0)
  assert g.width == pytest.approx(width, abs=2 * mpp)
  assert g.top_z == pytest.approx(h, abs=1e-4)
  # A flat-topped box alone: grasp_depth below the top, but the palm (0.039 above the
  # grasp point) keeps palm_clearance (0.01) over the lid: 0.06 - min(0.035, 0.029).
  assert g.z == pytest.approx(h - 0.029, abs=1e-4)


def test_grasp_height_clamped_above_the_table_and_raised_for_the_palm():
  cfg = lowlevel.PlannerConfig()
  seg, depth = _synthetic([(0.0, 0.0, 0.0, 0.15, 0.02, 0.004)])  # a fork-like flat thing
  g, _ = lowlevel.plan_grasp(seg, depth, 0)
  assert g.z == pytest.approx(cfg.min_grasp_height)
  # A tall box 6 cm away along the closing direction (+y here) is under the palm.
  seg, depth = _synthetic([(0.0, 0.0, 0.0, 0.15, 0.02, 0.004),
                           (0.0, 0.06, 0.0, 0.03, 0.03, 0.15)])
  g, _ = lowlevel.plan_grasp(seg, depth, 0)
  assert g.z == pytest.approx(0.15 - lowlevel.PALM_ABOVE_GRASP + cfg.palm_clearance,
                              abs=1e-4)


def test_centroid_corrected_for_perspective():
  """A tall box far off the optical axis shows one side; its mask centroid moves towards
  the image centre but the top-band centroid does not."""
  from tsjax import perception
  seg, depth = _synthetic([(0.2, 0.3, 0.0, 0.05, 0.05, 0.2)])
  # Paint the visible side as the object too, at lower heights (the inner side faces +x?
  # no: the camera is at the origin, so the sides facing the origin, -x and -y, show).
  rows, cols = np.indices(SIZE)
  for z in np.linspace(0.0, 0.2, 41):
    x, y = lowlevel.pixel_to_table_at_height(rows + 0.5, cols + 0.5, z, SIZE)
    side = (np.abs(x - 0.2) <= 0.025) & (np.abs(y - 0.3) <= 0.025) & (seg == 0)
    seg[side] = 1
    depth[side] = camera.HEIGHT - z
  ell = perception.fit_ellipse(seg == 1)
  naive = lowlevel.pixel_to_table_at_height(*ell.center, 0.2, SIZE)
  g, _ = lowlevel.plan_grasp(seg, depth, 0)
  mpp = camera.metres_per_pixel(SIZE)[0]
  assert math.dist(naive, (0.2, 0.3)) > 0.01  # the plain centroid is off by > 1 cm
  assert (g.x, g.y) == pytest.approx((0.2, 0.3), abs=1.5 * mpp)


def test_narrow_objects_keep_the_centroid_grasp():
  seg, depth = _synthetic([(0.1, -0.05, 30.0, 0.12, 0.05, 0.06)])
  g, _ = lowlevel.plan_grasp(seg, depth, 0)
  assert g.strategy == "centroid"
  assert (g.x, g.y) == pytest.approx((0.1, -0.05), abs=camera.metres_per_pixel(SIZE)[0])


def test_wide_flat_box_is_sucked_at_its_centre_and_has_no_jaw_grasp():
  seg, depth = _synthetic([(0.05, 0.0, 0.0, 0.14, 0.12, 0.04)],  # a 12 cm wide block
                          camera.DEFAULT_SIZE)
  g, _ = lowlevel.plan_grasp(seg, depth, 0)
  assert g.strategy == "suction" and g.width == 0.0
  mpp = camera.metres_per_pixel(camera.DEFAULT_SIZE)[0]
  assert (g.x, g.y) == pytest.approx((0.05, 0.0), abs=1.5 * mpp)  # its centre: no torque
  assert g.top_z == pytest.approx(0.04, abs=1e-3)
  # The closed fingertips press suction_press into the top; the grasp point is above them.
  cfg = lowlevel.PlannerConfig()
  assert g.z == pytest.approx(0.04 - cfg.suction_press + lowlevel.FINGERTIP_BELOW_GRASP,
                              abs=1e-3)
  g, _ = lowlevel.plan_grasp(seg, depth, 0, lowlevel.PlannerConfig(suction=False))
  assert g.strategy == "none"
  old, _ = lowlevel.plan_grasp(seg, depth, 0, lowlevel.PlannerConfig(grasp_mode="centroid"))
  assert old.strategy == "centroid" and old.width > lowlevel.GRIPPER_MAX_OPENING
  with pytest.raises(lowlevel.PlanError, match="grasp_mode"):
    lowlevel.plan_grasp(seg, depth, 0, lowlevel.PlannerConfig(grasp_mode="rim"))


def test_suction_seals_only_on_a_flat_part_and_the_hand_must_clear_its_neighbours():
  size = camera.DEFAULT_SIZE
  mpp = camera.metres_per_pixel(size)[0]
  # A 16 x 14 cm tray 2 cm high, with a 3 cm wide, 1 cm high ridge along its middle.
  tray = [(0.0, 0.0, 0.0, 0.16, 0.14, 0.02), (0.0, 0.0, 0.0, 0.16, 0.03, 0.03)]
  seg, depth = _synthetic(tray, size)
  seg = (seg > 0).astype(np.int16)
  cfg = lowlevel.PlannerConfig()
  xy, heights = lowlevel.backproject(depth)
  g = lowlevel.plan_suction(xy, heights, seg == 1, (0.0, 0.0), 0.0, cfg)
  assert g.strategy == "suction"
  # The ridge's top is 3 cm wide, more than the 2.4 cm cup: the cup sits on it, at the
  # centre (the cheapest), with the ridge's height.
  assert g.top_z == pytest.approx(0.03, abs=1e-3) and abs(g.y) <= 1.5 * mpp
  # A ridge 1.5 cm wide is too narrow to seal on and makes the tray's top uneven near it:
  # the cup goes on the tray's flat floor, a cup radius plus a pixel beside the ridge.
  seg, depth = _synthetic([tray[0], (0.0, 0.0, 0.0, 0.16, 0.015, 0.03)], size)
  seg = (seg > 0).astype(np.int16)
  xy, heights = lowlevel.backproject(depth)
  g = lowlevel.plan_suction(xy, heights, seg == 1, (0.0, 0.0), 0.0, cfg)
  assert g.top_z == pytest.approx(0.02, abs=1e-3)
  assert abs(g.y) >= 0.0075 + cfg.suction_radius - mpp
  # A 20 cm tower beside a small tray: the hand cannot come down on the tray there.
  seg, depth = _synthetic([(0.0, 0.0, 0.0, 0.09, 0.09, 0.02),
                           (0.0, 0.075, 0.0, 0.04, 0.04, 0.20)], size)
  xy, heights = lowlevel.backproject(depth)
  along_y = lowlevel.plan_suction(xy, heights, seg == 1, (0.0, 0.0), 90.0, cfg)
  along_x = lowlevel.plan_suction(xy, heights, seg == 1, (0.0, 0.0), 0.0, cfg)
  assert along_y is None  # the hand, 21 cm along its closing direction, meets the tower
  assert along_x is not None and along_x.strategy == "suction"
  # No flat disc at all (a 1.2 cm wide bar): no suction grasp.
  seg, depth = _synthetic([(0.0, 0.0, 0.0, 0.16, 0.012, 0.01)], size)
  xy, heights = lowlevel.backproject(depth)
  assert lowlevel.plan_suction(xy, heights, seg == 1, (0.0, 0.0), 0.0, cfg) is None


def _open_box(x0, y0, side, wall, h):
  """Four walls of a square open box (no floor seen: the table shows inside)."""
  c = side / 2 - wall / 2
  return [(x0 + c, y0, 0.0, wall, side, h), (x0 - c, y0, 0.0, wall, side, h),
          (x0, y0 + c, 0.0, side, wall, h), (x0, y0 - c, 0.0, side, wall, h)]


def test_rim_grasp_straddles_the_wall_of_a_wide_container():
  x0, y0, side, wall, h = 0.05, 0.05, 0.14, 0.008, 0.05
  size = camera.DEFAULT_SIZE  # 7.3 mm pixels: the wall is about one pixel wide
  seg, depth = _synthetic(_open_box(x0, y0, side, wall, h), size)
  seg = (seg > 0).astype(np.int16)  # one object
  g, _ = lowlevel.plan_grasp(seg, depth, 0)
  assert g.strategy == "rim"
  # On a wall's centre line, closing across it (along x for the x walls, y for the y ones).
  c = side / 2 - wall / 2
  mpp = camera.metres_per_pixel(size)[0]
  on_x_wall = abs(abs(g.x - x0) - c) <= 1.5 * mpp and abs(g.yaw_deg % 180.0) < 1.0
  on_y_wall = abs(abs(g.y - y0) - c) <= 1.5 * mpp and abs(g.yaw_deg - 90.0) < 1.0
  assert on_x_wall or on_y_wall, g
  assert g.width == pytest.approx(wall, abs=2 * mpp)
  # The inner finger goes down inside: the fingertips below the rim, above the table.
  assert 0.0 < g.z - lowlevel.FINGERTIP_BELOW_GRASP < h - 0.02
  # The nearest wall to the robot (base at x = -0.46) wins: the -x wall.
  assert on_x_wall and g.x < x0


def test_plan_pick_place_fields():
  seg, depth = _synthetic([(0.1, -0.1, 20.0, 0.12, 0.05, 0.06),
                           (-0.1, 0.2, 0.0, 0.05, 0.05, 0.10)])
  plan = lowlevel.plan_pick_place(seg, depth, 0, -0.05, 0.05, 170.0)
  assert plan.obj == 0
  assert plan.rotation_deg == pytest.approx(150.0 - 180.0, abs=2.0)
  assert plan.target_major_yaw_deg == pytest.approx(170.0)
  assert plan.support_z == 0.0
  assert plan.place_z == pytest.approx(plan.grasp.z + 0.005)
  # Carried with its bottom (grasp.z below the grasp point) 4 cm over the 10 cm box.
  assert plan.travel_z == pytest.approx(0.10 + plan.grasp.z + 0.04, abs=1e-4)
  # The camera sees only the box's top, 6 cm up: put where the camera sees (-0.05, 0.05)
  # on the table, the top's centre is at (-0.05, 0.05) · (1.2 - 0.06) / 1.2.
  seen = (-0.05 * 0.95, 0.05 * 0.95)
  assert (plan.target_x, plan.target_y) == pytest.approx(seen, abs=1e-6)
  assert plan.gripper_target == pytest.approx(seen, abs=1e-6)  # grasp at the centre
  off = plan._replace(center_x=plan.grasp.x - 0.01, rotation_deg=90.0)
  assert off.gripper_target == pytest.approx((seen[0], seen[1] + 0.01))  # the offset turns


def test_plan_action_goes_through_the_camera():
  seg, depth = _synthetic([(0.1, -0.1, 20.0, 0.12, 0.05, 0.06)])
  act = Action(obj=np.int32(0), row=np.int32(3), col=np.int32(11), rot=np.int32(1))
  plan = lowlevel.plan_action(seg, depth, act, num_bins=2)
  # The box's top (all the camera sees of it, 6 cm up) goes where the cell centre is seen.
  seen = camera.project(plan.target_x, plan.target_y, 0.06, SIZE)
  assert seen == pytest.approx(camera.cell_center_pixel(3, 11, SIZE, camera.DEFAULT_GRID))
  assert plan.target_major_yaw_deg == pytest.approx(90.0)


def test_plan_errors_name_the_problem():
  seg, depth = _synthetic([(0.1, -0.1, 20.0, 0.12, 0.05, 0.06)])
  with pytest.raises(lowlevel.PlanError, match="object 3 is not visible"):
    lowlevel.plan_pick_place(seg, depth, 3, 0.0, 0.0, 0.0)
  with pytest.raises(lowlevel.PlanError, match="same"):
    lowlevel.plan_grasp(seg, depth[:-1], 0)
  with pytest.raises(ValueError, match="unknown executor"):
    lowlevel.make_executor("gantry")
  with pytest.raises(ValueError, match="unknown fallback"):
    lowlevel.make_executor("pybullet", fallback="magic")


# --------------------------------------------------------------------------- reports


def _scene(*objs):
  return Scene("mixed", tuple(objs))


def test_teleport_places_exactly():
  box = _box(0.12, 0.05, 0.06)
  scene = _scene(PlacedObject(box, 0.1, -0.1, 20.0), PlacedObject(box, -0.1, 0.2, 0.0))
  seg, depth = _synthetic([(0.1, -0.1, 20.0, 0.12, 0.05, 0.06),
                           (-0.1, 0.2, 0.0, 0.12, 0.05, 0.06)])
  plan = lowlevel.plan_pick_place(seg, depth, 0, 0.0, 0.1, 90.0)
  new, rep = lowlevel.TeleportExecutor().execute(scene, plan)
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
  config = lowlevel.PlannerConfig(depth_axis=depth_axis)
  plan = lowlevel.plan_action(obs.seg, obs.depth, Action(0, 6, 8, 0), 2, camera.DEFAULT_GRID,
                              config)
  new, rep = lowlevel.TeleportExecutor().execute(scene, plan)
  off = abs(float(geometry.wrap_deg(geometry.object_yaw(new.objects[0]), 180.0)))
  off = min(off, 180.0 - off)
  assert (off < 3.0) if depth_axis else (off > 10.0), off


def test_report_flags_a_displaced_neighbour():
  box = _box(0.12, 0.05, 0.06)
  before = _scene(PlacedObject(box, 0.1, -0.1, 0.0), PlacedObject(box, -0.1, 0.2, 0.0))
  after = _scene(PlacedObject(box, 0.0, 0.1, 90.0), PlacedObject(box, -0.1, 0.215, 0.0))
  g = lowlevel.Grasp(0.1, -0.1, 0.03, 90.0, 0.05, 0.06)
  plan = lowlevel.PlacePlan(0, g, 0.1, -0.1, 0.0, 0.0, 0.1, 90.0, 90.0, 0.035, 0.2, 0.0)
  rep = lowlevel.make_report(before, after, plan, placed=True)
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
    rep = lowlevel.make_report(before, _scene(obj, before.objects[1]), plan, placed=True)
    assert rep.toppled == fell


# --------------------------------------------------------------------------- simulators


@pytest.fixture(scope="module")
def pybullet_arm():
  from tsjax.robot.pybullet_arm import PyBulletArm
  arm = PyBulletArm()
  yield arm
  arm.close()


def _observe(scene):
  from tsjax.render import render
  obs = render(scene)
  return obs.seg, obs.depth


def _box_scene():
  box, other = _box(0.10, 0.05, 0.06), _box(0.06, 0.06, 0.08, category="block")
  return _scene(PlacedObject(box, 0.05, -0.1, 30.0), PlacedObject(other, 0.2, 0.15, 10.0))


def test_hand_conventions_agree_with_pybullet_kinematics(pybullet_arm):
  from tsjax.robot import motion
  sim = pybullet_arm._sim
  assert sim._hand_yaw_at(motion.HOME_Q) == pytest.approx(motion.HOME_YAW, abs=0.1)
  q = sim.ik((0.1, 0.1, 0.05), 30.0, motion.HOME_Q)
  pos, _ = sim._fk(q)
  assert pos - (0, 0, sim.cfg.table_z) == pytest.approx((0.1, 0.1, 0.05), abs=1e-3)
  assert sim._hand_yaw_at(q) == pytest.approx(30.0, abs=1.0)


def test_pybullet_pick_and_place_box(pybullet_arm):
  scene = pybullet_arm.settle(_box_scene())
  seg, depth = _observe(scene)
  target = (scene.objects[0].x - 0.05, scene.objects[0].y + 0.19)  # ~0.2 m away
  plan = lowlevel.plan_pick_place(seg, depth, 0, *target, 90.0)
  new, rep = pybullet_arm.execute(scene, plan)
  assert rep.success, rep
  assert rep.position_error < 0.02 and rep.origin_error < 0.02
  assert rep.yaw_error < 10.0 and rep.major_yaw_error < 10.0
  assert rep.max_displacement < 0.01
  o = new.objects[0]
  assert abs(o.z) < 0.005 and o.quat is not None
  # Same plan, same world: the same outcome (the executor is deterministic).
  new2, rep2 = pybullet_arm.execute(scene, plan)
  assert (new2.objects[0].x, new2.objects[0].y) == pytest.approx((o.x, o.y), abs=1e-6)


def test_pybullet_too_wide_object_is_a_missed_grasp(pybullet_arm):
  wide = _box(0.14, 0.12, 0.04)
  scene = pybullet_arm.settle(_scene(PlacedObject(wide, 0.05, 0.0, 0.0)))
  no_suction = lowlevel.PlannerConfig(suction=False)
  plan = lowlevel.plan_pick_place(*_observe(scene), 0, 0.05, 0.2, 0.0, no_suction)
  assert plan.grasp.width > lowlevel.GRIPPER_MAX_OPENING
  _, rep = pybullet_arm.execute(scene, plan)
  assert rep.grasp_missed and not rep.success


@pytest.mark.parametrize("category, yaw", [("plate", 20.0), ("book", 30.0),
                                           ("keyboard", -60.0)])
def test_pybullet_suction_moves_what_the_fingers_cannot_hold(pybullet_arm, category, yaw):
  from tsjax.world import objects
  inst = objects.instances(category)[1]
  box = _box(0.10, 0.05, 0.06)
  scene = pybullet_arm.settle(_scene(PlacedObject(inst, 0.0, -0.12, 20.0),
                                     PlacedObject(box, 0.15, 0.25, 0.0)))
  plan = lowlevel.plan_pick_place(*_observe(scene), 0, 0.05, 0.08, yaw)
  assert plan.grasp.strategy == "suction"
  new, rep = pybullet_arm.execute(scene, plan)
  assert rep.success and rep.reason == "ok" and rep.grasp_strategy == "suction", rep
  assert rep.position_error < 0.015 and rep.yaw_error < 5.0 and not rep.teleported
  assert rep.max_displacement < 0.01
  o = new.objects[0]
  assert math.hypot(o.x - scene.objects[0].x, o.y - scene.objects[0].y) > 0.15
  assert abs(o.z - scene.objects[0].z) < 0.005  # put down, not dropped on its side
  # Off the object the cup holds nothing: a missed grasp, nothing moved.
  g = plan.grasp
  off = plan._replace(grasp=g._replace(y=g.y - 0.2))
  new, rep = pybullet_arm.execute(scene, off)
  assert rep.grasp_missed and rep.reason == "grasp_missed" and not rep.success
  assert (new.objects[0].x, new.objects[0].y) == pytest.approx(
      (scene.objects[0].x, scene.objects[0].y), abs=0.005)


def hollow_bowl(r=0.07, h=0.05, wall=0.008, n=12):
  """A container with a real cavity (the kit's are solid hulls): a floor disc and n wall
  boxes, 0.2 kg."""
  white = (0.9, 0.9, 0.9, 1.0)
  parts = [Part("cylinder", (r, 0.003), (0.0, 0.0, 0.003), rgba=white)]
  seg = 2 * r * math.tan(math.pi / n) + 0.002
  for k in range(n):
    a = 2 * math.pi * k / n
    c = r - wall / 2
    parts.append(Part("box", (wall / 2, seg / 2, h / 2), (c * math.cos(a), c * math.sin(a),
                                                           h / 2),
                      (0.0, 0.0, math.sin(a / 2), math.cos(a / 2)), white))
  return Instance("bowl", 99, tuple(parts), 0.2, (2 * r, 2 * r), h)


@pytest.mark.parametrize("x, y, dy", [(0.05, -0.1, 0.19), (0.1, 0.1, -0.2)])
def test_pybullet_rim_grasp_moves_a_hollow_bowl(pybullet_arm, x, y, dy):
  scene = pybullet_arm.settle(_scene(PlacedObject(hollow_bowl(), x, y, 10.0)))
  o = scene.objects[0]
  plan = lowlevel.plan_pick_place(*_observe(scene), 0, o.x, o.y + dy, 0.0)
  assert plan.grasp.strategy == "rim"
  assert math.hypot(plan.grasp.x - o.x, plan.grasp.y - o.y) > 0.05  # on the rim
  new, rep = pybullet_arm.execute(scene, plan)
  assert rep.success and rep.reason == "ok" and rep.grasp_strategy == "rim", rep
  assert rep.position_error < 0.03 and not rep.teleported
  assert math.hypot(new.objects[0].x - o.x, new.objects[0].y - o.y) > 0.17


def test_pybullet_kit_mug_by_its_wall_or_handle(pybullet_arm):
  from tsjax.world import objects
  mug = objects.instances("mug")[1]
  scene = pybullet_arm.settle(_scene(PlacedObject(mug, 0.05, -0.05, 0.0)))
  o = scene.objects[0]
  plan = lowlevel.plan_pick_place(*_observe(scene), 0, 0.05, 0.15, 0.0)
  assert plan.grasp.strategy in ("rim", "part")  # 8.2 cm across: no centroid grasp
  _, rep = pybullet_arm.execute(scene, plan)
  assert rep.success, rep
  assert rep.position_error < 0.03


def test_fallback_teleports_only_what_the_arm_cannot_grasp(pybullet_arm):
  from tsjax.world import objects
  plate = objects.instances("plate")[0]
  box = _box(0.10, 0.05, 0.06)
  scene = pybullet_arm.settle(_scene(PlacedObject(plate, 0.0, -0.1, 0.0),
                                     PlacedObject(box, 0.1, 0.2, 0.0)))
  seg, depth = _observe(scene)
  no_suction = lowlevel.PlannerConfig(suction=False)
  plan = lowlevel.plan_pick_place(seg, depth, 0, 0.05, 0.05, 0.0, no_suction)
  assert plan.grasp.strategy == "none"
  # The arm alone tries the centroid grasp, misses and says why.
  new, rep = pybullet_arm.execute(scene, plan)
  assert not rep.success and rep.reason == "no_grasp" and rep.grasp_missed
  assert not rep.teleported and rep.grasp_strategy == "none"
  assert (new.objects[0].x, new.objects[0].y) == pytest.approx(
      (scene.objects[0].x, scene.objects[0].y), abs=0.01)
  # ... or does not try at all.
  from tsjax.robot.motion import ArmConfig
  from tsjax.robot.pybullet_arm import PyBulletArm
  with PyBulletArm(ArmConfig(attempt_without_grasp=False)) as lazy:
    _, rep = lazy.execute(scene, plan)
  assert rep.reason == "no_grasp" and rep.sim_steps < 100
  both = lowlevel.FallbackExecutor(pybullet_arm, lowlevel.TeleportExecutor())
  new, rep = both.execute(scene, plan)
  assert rep.success and rep.teleported and rep.reason == "no_grasp"
  assert (new.objects[0].x, new.objects[0].y) == pytest.approx((0.05, 0.05), abs=0.01)
  # A graspable object still goes to the arm.
  plan = lowlevel.plan_pick_place(seg, depth, 1, 0.15, 0.1, 90.0)  # clear of the plate
  assert plan.grasp.strategy == "centroid"
  _, rep = both.execute(scene, plan)
  assert rep.success and not rep.teleported and rep.sim_steps > 1000
  arm = lowlevel.make_executor("pybullet", fallback="teleport")
  assert isinstance(arm, lowlevel.FallbackExecutor)
  arm.close()
  # An arm without the suction cup does not try a suction plan; the fallback teleports.
  sucked = lowlevel.plan_pick_place(seg, depth, 0, 0.05, 0.05, 0.0)
  assert sucked.grasp.strategy == "suction"
  with PyBulletArm(ArmConfig(suction=False)) as fingers_only:
    _, rep = fingers_only.execute(scene, sucked)
    assert rep.reason == "no_grasp" and not rep.success and rep.sim_steps < 100
    new, rep = lowlevel.FallbackExecutor(fingers_only, lowlevel.TeleportExecutor()).execute(
        scene, sucked)
  assert rep.success and rep.teleported


def test_pybullet_grasp_off_the_object_is_a_missed_grasp(pybullet_arm):
  scene = pybullet_arm.settle(_box_scene())
  plan = lowlevel.plan_pick_place(*_observe(scene), 0, 0.0, 0.1, 0.0)
  g = plan.grasp
  off = plan._replace(grasp=g._replace(x=g.x + 0.12))  # 12 cm beside the box
  new, rep = pybullet_arm.execute(scene, off)
  assert rep.grasp_missed and not rep.success and not rep.collision
  assert rep.reason == "grasp_missed" and rep.grasp_strategy == "centroid"
  assert math.isnan(rep.position_error)
  assert (new.objects[0].x, new.objects[0].y) == pytest.approx(
      (scene.objects[0].x, scene.objects[0].y), abs=0.005)


def test_pybullet_unreachable_target_is_an_ik_failure(pybullet_arm):
  scene = pybullet_arm.settle(_box_scene())
  plan = lowlevel.plan_pick_place(*_observe(scene), 0, 0.9, 0.0, 0.0)  # 1.36 m from base
  new, rep = pybullet_arm.execute(scene, plan)
  assert rep.ik_failed and not rep.success
  assert new.objects[0].x == pytest.approx(scene.objects[0].x, abs=1e-3)


def test_mujoco_pick_and_place_box():
  from tsjax.robot.mujoco_arm import MujocoArm
  arm = MujocoArm()
  scene = arm.settle(_box_scene())
  seg, depth = _observe(scene)
  target = (scene.objects[0].x - 0.05, scene.objects[0].y + 0.19)
  plan = lowlevel.plan_pick_place(seg, depth, 0, *target, 90.0)
  new, rep = arm.execute(scene, plan)
  assert rep.success, rep
  assert rep.position_error < 0.02 and rep.yaw_error < 10.0
  assert rep.max_displacement < 0.01


def test_mujoco_suction_moves_a_plate():
  from tsjax.robot.mujoco_arm import MujocoArm
  from tsjax.world import objects
  arm = MujocoArm()
  plate = objects.instances("plate")[0]
  scene = arm.settle(_scene(PlacedObject(plate, 0.0, -0.12, 0.0),
                            PlacedObject(_box(0.10, 0.05, 0.06), 0.15, 0.25, 0.0)))
  plan = lowlevel.plan_pick_place(*_observe(scene), 0, 0.05, 0.08, 45.0)
  assert plan.grasp.strategy == "suction"
  new, rep = arm.execute(scene, plan)
  assert rep.success and rep.grasp_strategy == "suction", rep
  assert rep.position_error < 0.015 and rep.max_displacement < 0.01
  assert math.hypot(new.objects[0].x - 0.0, new.objects[0].y + 0.12) > 0.15
  off = plan._replace(grasp=plan.grasp._replace(y=plan.grasp.y - 0.2))
  _, rep = arm.execute(scene, off)
  assert rep.reason == "grasp_missed"


def test_mujoco_and_pybullet_share_the_arm_kinematics(pybullet_arm):
  from tsjax.robot import motion
  from tsjax.robot.mujoco_arm import _Sim, default_config
  mj = _Sim(_box_scene(), default_config())
  q = np.array([0.3, 0.2, -0.1, -2.0, 0.1, 2.3, 0.4])
  p_mj, r_mj, _ = mj._fk_jac(q)
  p_pb, o_pb = pybullet_arm._sim._fk(q)
  assert p_mj == pytest.approx(p_pb, abs=1e-5)
  # mj_jacSite's linear part is the derivative of the site position.
  _, _, jac = mj._fk_jac(q)
  eps = 1e-6
  num = np.stack([(mj._fk_jac(q + eps * np.eye(7)[k])[0] - p_mj) / eps for k in range(7)], 1)
  assert jac[:3] == pytest.approx(num, abs=1e-4)
  # Damped least squares on it reaches a top-down pose, as PyBullet's IK does.
  q2 = mj.ik((0.1, 0.1, 0.05), 30.0, motion.HOME_Q)
  p2, r2, _ = mj._fk_jac(q2)
  assert p2 == pytest.approx((0.1, 0.1, 0.05 + mj.cfg.table_z), abs=1e-3)
  assert r2[:, 2] == pytest.approx((0.0, 0.0, -1.0), abs=0.02)  # the hand points down
  assert math.degrees(math.atan2(r2[1, 1], r2[0, 1])) == pytest.approx(30.0, abs=1.0)


@pytest.mark.parametrize("strict", [False, True])
def test_mujoco_moves_end_within_half_a_millimetre_of_their_target(strict):
  """A free-space move to a pre-grasp pose, tracked as the script does: with MuJoCo's
  settle tolerance the hand ends within 0.5 mm of the IK target; with the looser tolerance
  PyBullet's motors reach it at, MuJoCo's servos stop over a millimetre short."""
  from tsjax.robot import motion
  from tsjax.robot.mujoco_arm import _Sim, default_config
  cfg = default_config() if strict else motion.ArmConfig(time_step=0.002)
  mj = _Sim(_box_scene(), cfg)
  target = np.array([0.05, -0.12, 0.15])
  q = mj.ik(target, 60.0, motion.HOME_Q)
  mj.track([motion.HOME_Q + t * (q - motion.HOME_Q) for t in np.linspace(0.1, 1.0, 10)],
           40, 0.08, 40.0)
  error = np.linalg.norm(mj.grasp_point() - mj._fk_jac(q)[0] + (0, 0, cfg.table_z))
  assert (error < 5e-4) == strict, error


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["pybullet", "mujoco"])
def test_random_pick_and_places_with_kit_objects(kind):
  """Ten random pick-and-places of graspable kit objects among two others."""
  from tsjax.world import objects
  rng = np.random.default_rng(0)
  arm = lowlevel.make_executor(kind)
  cats = ["can_drink", "stapler", "remote", "soap", "toothpaste", "mouse", "glass", "fork",
          "marker", "shampoo"]
  reports = []
  for cat in cats:
    inst = objects.instances(cat)[int(rng.integers(3))]
    others = [objects.instances(c)[0] for c in ("bowl", "book")]
    while True:
      pos = rng.uniform((-0.2, -0.3), (0.25, 0.3), (4, 2))
      insts = [inst] + others
      rad = [0.5 * math.hypot(*i.footprint) for i in insts] + [0.5 * math.hypot(*inst.footprint)]
      if all(math.dist(pos[i], pos[j]) > rad[i] + rad[j] + 0.02 for i in range(4)
             for j in range(i) if (i, j) != (3, 0)) and math.dist(pos[3], pos[0]) > 0.15:
        break
    scene = _scene(*(PlacedObject(i, p[0], p[1], rng.uniform(-180, 180))
                     for i, p in zip(insts, pos[:3])))
    scene = arm.settle(scene)
    plan = lowlevel.plan_pick_place(*_observe(scene), 0, *pos[3], rng.uniform(0, 180))
    reports.append(arm.execute(scene, plan)[1])
  ok = [r for r in reports if r.success]
  assert len(ok) >= 8, reports
  assert np.mean([r.position_error for r in ok]) < 0.015


def _tower_scene(arm):
  box, tower = _box(0.10, 0.05, 0.06), _box(0.04, 0.04, 0.15, category="tower")
  return arm.settle(_scene(PlacedObject(box, 0.05, -0.15, 0.0),
                           PlacedObject(tower, 0.0, 0.15, 0.0)))


def test_pybullet_palm_hitting_a_tall_neighbour_is_a_collision(pybullet_arm):
  """Placing beside a 15 cm block without the place check: the 21 cm long hand, closing
  towards the block, comes down on it (the high-level planner only checks that the
  footprints do not overlap), and place_clearance says so beforehand."""
  scene = _tower_scene(pybullet_arm)
  seg, depth = _observe(scene)
  # Major axis along x at the target, so the fingers close along y, towards the tower.
  config = lowlevel.PlannerConfig(place_check=False)
  plan = lowlevel.plan_pick_place(seg, depth, 0, 0.0, 0.07, 0.0, config)
  assert plan.grasp.strategy == "centroid" and plan.hand_clearance < -0.03
  xy, heights = lowlevel.backproject(depth)
  assert lowlevel.place_clearance(xy, heights, seg == 2, plan) == plan.hand_clearance
  # grasp_mode="centroid" keeps the centroid grasp, checked or not.
  centroid = lowlevel.PlannerConfig(grasp_mode="centroid")
  assert lowlevel.plan_pick_place(seg, depth, 0, 0.0, 0.07, 0.0, centroid).grasp == plan.grasp
  _, rep = pybullet_arm.execute(scene, plan)
  assert rep.collision and not rep.success


def test_pybullet_place_check_turns_the_hand_away_from_a_tall_neighbour(pybullet_arm):
  """The same move with the place check: another grasp, whose hand at the place does not
  reach over the tower, is taken, and the move goes through with the tower untouched."""
  scene = _tower_scene(pybullet_arm)
  seg, depth = _observe(scene)
  plan = lowlevel.plan_pick_place(seg, depth, 0, 0.0, 0.07, 0.0)
  assert plan.hand_clearance >= 0.0 and plan.grasp.strategy != "centroid"
  new, rep = pybullet_arm.execute(scene, plan)
  assert rep.success and not rep.collision, rep
  assert rep.position_error < 0.02 and rep.max_displacement < 0.01


def test_place_clearance_by_hand():
  """A 10 x 5 x 6 cm box held across its width at (0, 0) by a grasp 3.5 cm below its
  top (z = 0.025): the palm's underside is at 0.025 + 0.005 + 0.039 = 0.069 at release,
  the fingertips at 0.03 - 0.007 = 0.023.
  * A 15 cm tower 9 cm away along the closing direction is under the hand (half length
    10.5 cm): slack 0.069 - 0.01 - 0.15 = -0.091.
  * Turned a quarter, it is 9 cm across the hand (half width 3.5 cm), out of the
    footprint: the palm's slack is 0.069 - 0.01 = 0.059, the fingertips' over the table
    0.023 - 0.004 = 0.019, the smaller.
  * The hand's yaw is the grasp's plus the rotation: a tower at 45 degrees, 8.5 cm away,
    is under the hand turned by +45 and out of it turned by -45.
  * A 3 cm block beside the object, in the fingers' band only (u from 2.5 cm to the
    opening's half, 3.7 cm, plus a finger, 1.4 cm): 0.023 - 0.004 - 0.03 = -0.011."""
  g = lowlevel.Grasp(0.0, 0.0, 0.025, 90.0, 0.05, 0.06)
  plan = lowlevel.PlacePlan(0, g, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.03, 0.2, 0.0)
  turned = plan._replace(grasp=g._replace(yaw_deg=0.0))

  def slack(boxes, p):
    seg, depth = _synthetic(boxes)
    xy, heights = lowlevel.backproject(depth)
    return lowlevel.place_clearance(xy, heights, seg >= 1, p)

  tower = [(0.0, 0.09, 0.0, 0.04, 0.04, 0.15)]
  assert slack(tower, plan) == pytest.approx(-0.091, abs=1e-6)
  assert slack(tower, turned) == pytest.approx(0.019, abs=1e-6)
  d = 0.085 / math.sqrt(2.0)
  diagonal = [(d, d, 45.0, 0.03, 0.03, 0.15)]
  assert slack(diagonal, turned._replace(rotation_deg=45.0)) == pytest.approx(-0.091, abs=1e-6)
  assert slack(diagonal, turned._replace(rotation_deg=-45.0)) == pytest.approx(0.019, abs=1e-6)
  beside = [(0.0, 0.045, 0.0, 0.03, 0.012, 0.03)]  # across y: the fingers of yaw 90
  assert slack(beside, plan) == pytest.approx(-0.011, abs=1e-6)
  assert slack(beside, turned) == pytest.approx(0.019, abs=1e-6)


def test_jaw_and_suction_grasps_agree_with_the_single_grasp_samplers():
  """jaw_grasps: one grasp per closing direction, cheapest first, the first being
  sample_grasps'; suction_grasps over several yaws: plan_suction's grasp at each."""
  seg, depth = _synthetic([(0.05, -0.1, 20.0, 0.05, 0.05, 0.06)])
  xy, heights = lowlevel.backproject(depth)
  mask = seg == 1
  jaws = lowlevel.jaw_grasps(xy, heights, mask, (0.05, -0.1))
  assert len(jaws) >= 2 and jaws[0] == lowlevel.sample_grasps(xy, heights, mask, (0.05, -0.1))
  assert len({g.yaw_deg for g in jaws}) == len(jaws)
  cost = [math.hypot(g.x - 0.05, g.y + 0.1) + 0.3 * math.hypot(g.x + 0.46, g.y)
          - min(g.top_z - (g.z - lowlevel.FINGERTIP_BELOW_GRASP), 0.03) for g in jaws]
  assert cost == sorted(cost)
  yaws = (0.0, 45.0, 100.0)
  sucked = lowlevel.suction_grasps(xy, heights, mask, (0.05, -0.1), yaws)
  assert [g.yaw_deg for g in sucked] == list(yaws)
  for g, y in zip(sucked, yaws):
    assert g == lowlevel.plan_suction(xy, heights, mask, (0.05, -0.1), y)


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
  scene = _scene(PlacedObject(inst, *start, yaw))
  cfg = agent.AgentConfig(max_objects=2)
  obs, ps = agent.observe(scene, cfg)
  for rot in (0, 1):
    action = jnp.array([0, *cell, rot])
    predicted = np.asarray(dynamics.occupancy(ps, dynamics.apply(ps, ps.poses, action)))
    plan = agent.action_to_plan(obs, action, cfg)
    moved, rep = lowlevel.TeleportExecutor().execute(scene, plan)
    seen, _ = agent.observe(moved, cfg)
    seen = seen.seg == 1
    err = np.linalg.norm(np.argwhere(seen).mean(0) - np.argwhere(predicted).mean(0))
    assert err < 1.5, (rot, err)
    assert (seen & predicted).sum() / (seen | predicted).sum() > 0.6, rot


def test_patches_and_robot_turn_an_object_the_same_way_round():
  """A spoon at 150° goes to bin 0: +30° and -150° both put its axis there, but only one
  puts the bowl where the patch has it. The patch and the robot both take the smaller
  (``perception.axis_rotation``), so the predicted bowl is where the bowl lands."""
  import jax.numpy as jnp
  from tsjax import agent, dynamics
  from tsjax.world import objects
  scene = _scene(PlacedObject(objects.instances("spoon")[0], -0.15, 0.1, 150.0))
  cfg = agent.AgentConfig(max_objects=2)
  obs, ps = agent.observe(scene, cfg)
  action = jnp.array([0, 3, 12, 0])
  predicted = np.asarray(dynamics.occupancy(ps, dynamics.apply(ps, ps.poses, action)))
  plan = agent.action_to_plan(obs, action, cfg)
  assert plan.rotation_deg == pytest.approx(30.0, abs=2.0)
  moved, _ = lowlevel.TeleportExecutor().execute(scene, plan)
  seen = agent.observe(moved, cfg)[0].seg == 1
  assert (seen & predicted).sum() / (seen | predicted).sum() > 0.6
  # The bowl is the wide end: the half of each mask with more pixels is the same half.
  mid = int(np.argwhere(seen)[:, 0].mean())
  assert (seen[:mid].sum() > seen[mid:].sum()) == (predicted[:mid].sum() > predicted[mid:].sum())


def test_same_grasp_compares_kind_position_and_closing_direction():
  g = lowlevel.Grasp(0.0, 0.0, 0.03, 10.0, 0.05, 0.06, "centroid")
  assert lowlevel.same_grasp(g, g._replace(strategy="part", x=0.008, yaw_deg=178.0))
  assert not lowlevel.same_grasp(g, g._replace(x=0.02))  # 2 cm away
  assert not lowlevel.same_grasp(g, g._replace(yaw_deg=40.0))  # 30 degrees turned
  assert not lowlevel.same_grasp(g, g._replace(strategy="suction"))
  s = g._replace(strategy="suction")
  assert lowlevel.same_grasp(s, s._replace(yaw_deg=100.0))  # a cup is round


def test_avoided_grasps_are_replaced_by_the_next_one():
  """A 5 x 5 x 6 cm block: its first grasp, avoided, gives way to another grasp that is
  not the same; avoiding that one too gives a third; with every jaw and suction grasp
  avoided, the first is kept (there is nothing else to try)."""
  seg, depth = _synthetic([(0.05, -0.1, 20.0, 0.05, 0.05, 0.06)])
  plan = lowlevel.plan_pick_place(seg, depth, 0, -0.1, 0.15, 90.0)
  second = lowlevel.plan_pick_place(seg, depth, 0, -0.1, 0.15, 90.0, avoid=[plan.grasp])
  assert not lowlevel.same_grasp(second.grasp, plan.grasp)
  third = lowlevel.plan_pick_place(seg, depth, 0, -0.1, 0.15, 90.0,
                                   avoid=[plan.grasp, second.grasp])
  assert not any(lowlevel.same_grasp(third.grasp, g) for g in (plan.grasp, second.grasp))
  xy, heights = lowlevel.backproject(depth)
  every = (lowlevel.jaw_grasps(xy, heights, seg == 1, (0.05, -0.1))
           + lowlevel.suction_grasps(xy, heights, seg == 1, (0.05, -0.1),
                                     [15.0 * k for k in range(12)]) + [plan.grasp])
  assert lowlevel.plan_pick_place(seg, depth, 0, -0.1, 0.15, 90.0, avoid=every
                                  ).grasp == plan.grasp
