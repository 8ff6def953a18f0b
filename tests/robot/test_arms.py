"""The simulated Panda executors (PyBullet and MuJoCo): picks and places with the jaw,
rim and suction grasps, failures and their reasons, the fallback to teleporting, and the
shared arm kinematics."""

import math

import numpy as np
import pytest

from tsjax.robot import executor, hand, places
from tsjax.robot import ik
from tsjax.robot.config import ArmConfig, PlannerConfig
from tsjax.robot.depth import backproject
from tsjax.world.scene import Instance, Part, PlacedObject

from robot_scenes import box_instance, make_scene, observe

# Held by their handles (suction on their tops is preferred where it seals).
BY_HANDLE = PlannerConfig(suction_lever=math.inf)


@pytest.fixture(scope="module")
def pybullet_arm():
  from tsjax.robot.pybullet_arm import PyBulletArm
  arm = PyBulletArm()
  yield arm
  arm.close()


def _box_scene():
  box, other = box_instance(0.10, 0.05, 0.06), box_instance(0.06, 0.06, 0.08, category="block")
  return make_scene(PlacedObject(box, 0.05, -0.1, 30.0), PlacedObject(other, 0.2, 0.15, 10.0))


def test_hand_conventions_agree_with_pybullet_kinematics(pybullet_arm):
  sim = pybullet_arm._sim
  assert sim._hand_yaw_at(ik.HOME_Q) == pytest.approx(ik.HOME_YAW, abs=0.1)
  q = sim.ik((0.1, 0.1, 0.05), 30.0, ik.HOME_Q)
  pos, _ = sim._fk(q)
  assert pos - (0, 0, sim.cfg.table_z) == pytest.approx((0.1, 0.1, 0.05), abs=1e-3)
  assert sim._hand_yaw_at(q) == pytest.approx(30.0, abs=1.0)


def test_pybullet_pick_and_place_box(pybullet_arm):
  scene = pybullet_arm.settle(_box_scene())
  seg, depth = observe(scene)
  target = (scene.objects[0].x - 0.05, scene.objects[0].y + 0.19)  # ~0.2 m away
  plan = places.plan_pick_place(seg, depth, 0, *target, 90.0)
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
  wide = box_instance(0.14, 0.12, 0.04)
  scene = pybullet_arm.settle(make_scene(PlacedObject(wide, 0.05, 0.0, 0.0)))
  no_suction = PlannerConfig(suction=False)
  plan = places.plan_pick_place(*observe(scene), 0, 0.05, 0.2, 0.0, no_suction)
  assert plan.grasp.width > hand.GRIPPER_MAX_OPENING
  _, rep = pybullet_arm.execute(scene, plan)
  assert rep.grasp_missed and not rep.success


@pytest.mark.parametrize("category, yaw", [("plate", 20.0), ("book", 30.0),
                                           ("keyboard", -60.0)])
def test_pybullet_suction_moves_what_the_fingers_cannot_hold(pybullet_arm, category, yaw):
  from tsjax.world import objects
  inst = objects.instances(category)[1]
  box = box_instance(0.10, 0.05, 0.06)
  scene = pybullet_arm.settle(make_scene(PlacedObject(inst, 0.0, -0.12, 20.0),
                                         PlacedObject(box, 0.15, 0.25, 0.0)))
  plan = places.plan_pick_place(*observe(scene), 0, 0.05, 0.08, yaw)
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
  scene = pybullet_arm.settle(make_scene(PlacedObject(hollow_bowl(), x, y, 10.0)))
  o = scene.objects[0]
  plan = places.plan_pick_place(*observe(scene), 0, o.x, o.y + dy, 0.0)
  assert plan.grasp.strategy == "rim"
  assert math.hypot(plan.grasp.x - o.x, plan.grasp.y - o.y) > 0.05  # on the rim
  new, rep = pybullet_arm.execute(scene, plan)
  assert rep.success and rep.reason == "ok" and rep.grasp_strategy == "rim", rep
  assert rep.position_error < 0.03 and not rep.teleported
  assert math.hypot(new.objects[0].x - o.x, new.objects[0].y - o.y) > 0.17


def test_pybullet_kit_mug_by_its_wall_or_handle(pybullet_arm):
  from tsjax.world import objects
  mug = objects.instances("mug")[1]
  scene = pybullet_arm.settle(make_scene(PlacedObject(mug, 0.05, -0.05, 0.0)))
  plan = places.plan_pick_place(*observe(scene), 0, 0.05, 0.15, 0.0, BY_HANDLE)
  assert plan.grasp.strategy in ("rim", "part")  # 8.2 cm across: no centroid grasp
  _, rep = pybullet_arm.execute(scene, plan)
  assert rep.success, rep
  assert rep.position_error < 0.03


def test_fallback_teleports_only_what_the_arm_cannot_grasp(pybullet_arm):
  from tsjax.world import objects
  plate = objects.instances("plate")[0]
  box = box_instance(0.10, 0.05, 0.06)
  scene = pybullet_arm.settle(make_scene(PlacedObject(plate, 0.0, -0.1, 0.0),
                                         PlacedObject(box, 0.1, 0.2, 0.0)))
  seg, depth = observe(scene)
  no_suction = PlannerConfig(suction=False)
  plan = places.plan_pick_place(seg, depth, 0, 0.05, 0.05, 0.0, no_suction)
  assert plan.grasp.strategy == "none"
  # The arm alone tries the centroid grasp, misses and says why.
  new, rep = pybullet_arm.execute(scene, plan)
  assert not rep.success and rep.reason == "no_grasp" and rep.grasp_missed
  assert not rep.teleported and rep.grasp_strategy == "none"
  assert (new.objects[0].x, new.objects[0].y) == pytest.approx(
      (scene.objects[0].x, scene.objects[0].y), abs=0.01)
  # ... or does not try at all.
  from tsjax.robot.pybullet_arm import PyBulletArm
  with PyBulletArm(ArmConfig(attempt_without_grasp=False)) as lazy:
    _, rep = lazy.execute(scene, plan)
  assert rep.reason == "no_grasp" and rep.sim_steps < 100
  both = executor.FallbackExecutor(pybullet_arm, executor.TeleportExecutor())
  new, rep = both.execute(scene, plan)
  assert rep.success and rep.teleported and rep.reason == "no_grasp"
  assert (new.objects[0].x, new.objects[0].y) == pytest.approx((0.05, 0.05), abs=0.01)
  # A graspable object still goes to the arm.
  plan = places.plan_pick_place(seg, depth, 1, 0.15, 0.1, 90.0)  # clear of the plate
  assert plan.grasp.strategy == "centroid"
  _, rep = both.execute(scene, plan)
  assert rep.success and not rep.teleported and rep.sim_steps > 1000
  arm = executor.make_executor("pybullet", fallback="teleport")
  assert isinstance(arm, executor.FallbackExecutor)
  arm.close()
  # An arm without the suction cup does not try a suction plan; the fallback teleports.
  sucked = places.plan_pick_place(seg, depth, 0, 0.05, 0.05, 0.0)
  assert sucked.grasp.strategy == "suction"
  with PyBulletArm(ArmConfig(suction=False)) as fingers_only:
    _, rep = fingers_only.execute(scene, sucked)
    assert rep.reason == "no_grasp" and not rep.success and rep.sim_steps < 100
    new, rep = executor.FallbackExecutor(fingers_only, executor.TeleportExecutor()).execute(
        scene, sucked)
  assert rep.success and rep.teleported


def test_pybullet_grasp_off_the_object_is_a_missed_grasp(pybullet_arm):
  scene = pybullet_arm.settle(_box_scene())
  plan = places.plan_pick_place(*observe(scene), 0, 0.0, 0.1, 0.0)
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
  plan = places.plan_pick_place(*observe(scene), 0, 0.9, 0.0, 0.0)  # 1.36 m from base
  new, rep = pybullet_arm.execute(scene, plan)
  assert rep.ik_failed and not rep.success
  assert new.objects[0].x == pytest.approx(scene.objects[0].x, abs=1e-3)


def test_mujoco_pick_and_place_box():
  from tsjax.robot.mujoco_arm import MujocoArm
  arm = MujocoArm()
  scene = arm.settle(_box_scene())
  seg, depth = observe(scene)
  target = (scene.objects[0].x - 0.05, scene.objects[0].y + 0.19)
  plan = places.plan_pick_place(seg, depth, 0, *target, 90.0)
  new, rep = arm.execute(scene, plan)
  assert rep.success, rep
  assert rep.position_error < 0.02 and rep.yaw_error < 10.0
  assert rep.max_displacement < 0.01


def test_mujoco_suction_moves_a_plate():
  from tsjax.robot.mujoco_arm import MujocoArm
  from tsjax.world import objects
  arm = MujocoArm()
  plate = objects.instances("plate")[0]
  scene = arm.settle(make_scene(PlacedObject(plate, 0.0, -0.12, 0.0),
                                PlacedObject(box_instance(0.10, 0.05, 0.06), 0.15, 0.25, 0.0)))
  plan = places.plan_pick_place(*observe(scene), 0, 0.05, 0.08, 45.0)
  assert plan.grasp.strategy == "suction"
  new, rep = arm.execute(scene, plan)
  assert rep.success and rep.grasp_strategy == "suction", rep
  assert rep.position_error < 0.015 and rep.max_displacement < 0.01
  assert math.hypot(new.objects[0].x - 0.0, new.objects[0].y + 0.12) > 0.15
  off = plan._replace(grasp=plan.grasp._replace(y=plan.grasp.y - 0.2))
  _, rep = arm.execute(scene, off)
  assert rep.reason == "grasp_missed"


def _move_alone(arm, instance, yaw, target_yaw=30.0, config=PlannerConfig()):
  """``instance`` settled alone on the table at (0.05, -0.1), turned by ``yaw``, and the
  plan that moves it to (0.05, 0.12) with its major axis at ``target_yaw``."""
  scene = arm.settle(make_scene(PlacedObject(instance, 0.05, -0.1, yaw)))
  return scene, places.plan_pick_place(*observe(scene), 0, 0.05, 0.12, target_yaw, config)


def test_mujoco_pads_squeeze_with_the_grip_force(monkeypatch):
  """Each pad presses on what it holds with ``grip_force`` (the URDF's 20 N effort limit
  on the finger joint had left 10 N a pad, and a mug by its handle swung in them)."""
  import mujoco
  from tsjax.robot import mujoco_arm
  squeeze = []
  grip = mujoco_arm._Sim.grip

  def recorded(sim, width, force, seconds):
    grip(sim, width, force, seconds)
    if width > 0.0:
      return
    m, d, f = sim.model, sim.data, np.zeros(6)
    pads = {}
    for c in d.contact[:d.ncon]:
      for g in (c.geom1, c.geom2):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if name.endswith("finger_pad"):
          mujoco.mj_contactForce(m, d, list(d.contact).index(c), f)
          pads[name] = pads.get(name, 0.0) + f[0]
    squeeze.append(pads)

  monkeypatch.setattr(mujoco_arm._Sim, "grip", recorded)
  arm = mujoco_arm.MujocoArm()
  scene, plan = _move_alone(arm, box_instance(0.08, 0.02, 0.05), 0.0, target_yaw=0.0)
  assert plan.grasp.strategy == "centroid"
  _, rep = arm.execute(scene, plan)
  assert rep.success, rep
  (pads,) = squeeze
  assert len(pads) == 2
  for force in pads.values():
    assert abs(force - arm.config.grip_force) < 0.15 * arm.config.grip_force, pads


@pytest.mark.parametrize("category, index, yaw", [("pitcher", 2, 0.0), ("pitcher", 2, 180.0),
                                                  ("teapot", 0, 180.0)])
def test_mujoco_carries_heavy_things_by_their_handles(category, index, yaw):
  """A 0.7-0.8 kg pitcher or teapot held 5-7 cm from its centre of mass by the handle
  stays in the pads (with 10 N a pad they dropped it or swung it into the table)."""
  from tsjax.robot.mujoco_arm import MujocoArm
  from tsjax.world import objects
  arm = MujocoArm()
  scene, plan = _move_alone(arm, objects.instances(category)[index], yaw, config=BY_HANDLE)
  o = scene.objects[0]
  assert plan.grasp.strategy == "part"
  assert math.hypot(plan.grasp.x - o.x, plan.grasp.y - o.y) > 0.04  # by the handle
  _, rep = arm.execute(scene, plan)
  assert rep.success, rep
  assert rep.position_error < 0.01 and rep.yaw_error < 2.0


def test_mujoco_puts_a_cup_down_again_when_it_comes_up_with_the_fingers():
  """A finger at a cup's thin handle catches on it; let go narrowly, the cup came up with
  the hand and toppled. The script puts it down again and opens wider."""
  from tsjax.robot.mujoco_arm import MujocoArm
  from tsjax.world import objects
  arm = MujocoArm()
  scene, plan = _move_alone(arm, objects.instances("cup")[0], 90.0, config=BY_HANDLE)
  assert plan.grasp.strategy == "part"
  new, rep = arm.execute(scene, plan)
  assert rep.success and not rep.toppled, rep
  assert rep.position_error < 0.02
  assert abs(new.objects[0].z) < 0.005  # on the table, not in the hand


@pytest.mark.parametrize("index, yaw", [(3, 180.0), (4, 180.0)])
def test_mujoco_sucks_a_cup_on_its_top_rather_than_by_its_handle(index, yaw):
  """Pinched 2 cm under its top, a cup's 8 mm handle let a pad slip through its loop's
  hole and hook it: both cups toppled. Sucked on the flat top they are placed within
  5 mm and 1 degree."""
  from tsjax.robot.mujoco_arm import MujocoArm
  from tsjax.world import objects
  arm = MujocoArm()
  scene, plan = _move_alone(arm, objects.instances("cup")[index], yaw)
  assert plan.grasp.strategy == "suction"
  new, rep = arm.execute(scene, plan)
  assert rep.success and not rep.toppled, rep
  assert rep.position_error < 0.005 and rep.yaw_error < 1.0


def test_mujoco_and_pybullet_share_the_arm_kinematics(pybullet_arm):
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
  q2 = mj.ik((0.1, 0.1, 0.05), 30.0, ik.HOME_Q)
  p2, r2, _ = mj._fk_jac(q2)
  assert p2 == pytest.approx((0.1, 0.1, 0.05 + mj.cfg.table_z), abs=1e-3)
  assert r2[:, 2] == pytest.approx((0.0, 0.0, -1.0), abs=0.02)  # the hand points down
  assert math.degrees(math.atan2(r2[1, 1], r2[0, 1])) == pytest.approx(30.0, abs=1.0)


@pytest.mark.parametrize("strict", [False, True])
def test_mujoco_moves_end_within_half_a_millimetre_of_their_target(strict):
  """A free-space move to a pre-grasp pose, tracked as the script does: with MuJoCo's
  settle tolerance the hand ends within 0.5 mm of the IK target; with the looser tolerance
  PyBullet's motors reach it at, MuJoCo's servos stop over a millimetre short."""
  from tsjax.robot.mujoco_arm import _Sim, default_config
  cfg = default_config() if strict else ArmConfig(time_step=0.002)
  mj = _Sim(_box_scene(), cfg)
  target = np.array([0.05, -0.12, 0.15])
  q = mj.ik(target, 60.0, ik.HOME_Q)
  mj.track([ik.HOME_Q + t * (q - ik.HOME_Q) for t in np.linspace(0.1, 1.0, 10)],
           40, 0.08, 40.0)
  error = np.linalg.norm(mj.grasp_point() - mj._fk_jac(q)[0] + (0, 0, cfg.table_z))
  assert (error < 5e-4) == strict, error


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["pybullet", "mujoco"])
def test_random_pick_and_places_with_kit_objects(kind):
  """Ten random pick-and-places of graspable kit objects among two others."""
  from tsjax.world import objects
  rng = np.random.default_rng(0)
  arm = executor.make_executor(kind)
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
    scene = make_scene(*(PlacedObject(i, p[0], p[1], rng.uniform(-180, 180))
                         for i, p in zip(insts, pos[:3])))
    scene = arm.settle(scene)
    plan = places.plan_pick_place(*observe(scene), 0, *pos[3], rng.uniform(0, 180))
    reports.append(arm.execute(scene, plan)[1])
  ok = [r for r in reports if r.success]
  assert len(ok) >= 8, reports
  assert np.mean([r.position_error for r in ok]) < 0.015


def _tower_scene(arm):
  box, tower = box_instance(0.10, 0.05, 0.06), box_instance(0.04, 0.04, 0.15, category="tower")
  return arm.settle(make_scene(PlacedObject(box, 0.05, -0.15, 0.0),
                               PlacedObject(tower, 0.0, 0.15, 0.0)))


def test_pybullet_palm_hitting_a_tall_neighbour_is_a_collision(pybullet_arm):
  """Placing beside a 15 cm block without the place check: the 21 cm long hand, closing
  towards the block, comes down on it (the high-level planner only checks that the
  footprints do not overlap), and place_clearance says so beforehand."""
  scene = _tower_scene(pybullet_arm)
  seg, depth = observe(scene)
  # Major axis along x at the target, so the fingers close along y, towards the tower.
  config = PlannerConfig(place_check=False)
  plan = places.plan_pick_place(seg, depth, 0, 0.0, 0.07, 0.0, config)
  assert plan.grasp.strategy == "centroid" and plan.hand_clearance < -0.03
  xy, heights = backproject(depth)
  assert places.place_clearance(xy, heights, seg == 2, plan) == plan.hand_clearance
  # grasp_mode="centroid" keeps the centroid grasp, checked or not.
  centroid = PlannerConfig(grasp_mode="centroid")
  assert places.plan_pick_place(seg, depth, 0, 0.0, 0.07, 0.0, centroid).grasp == plan.grasp
  _, rep = pybullet_arm.execute(scene, plan)
  assert rep.collision and not rep.success


def test_pybullet_place_check_turns_the_hand_away_from_a_tall_neighbour(pybullet_arm):
  """The same move with the place check: another grasp, whose hand at the place does not
  reach over the tower, is taken, and the move goes through with the tower untouched."""
  scene = _tower_scene(pybullet_arm)
  seg, depth = observe(scene)
  plan = places.plan_pick_place(seg, depth, 0, 0.0, 0.07, 0.0)
  assert plan.hand_clearance >= 0.0 and plan.grasp.strategy != "centroid"
  new, rep = pybullet_arm.execute(scene, plan)
  assert rep.success and not rep.collision, rep
  assert rep.position_error < 0.02 and rep.max_displacement < 0.01


def test_pybullet_picks_a_toothpaste_beside_a_tall_bottle(pybullet_arm):
  """The kit's toothpaste with a shampoo bottle 8.5 cm beyond it along the closing
  direction: the centroid grasp's hand would land on the bottle, so the palm rule raises
  it above the tube and the fingers close on air (``grasp_mode="centroid"``); the planned
  grasp reaches the tube and moves it."""
  from tsjax.world import objects
  tube, bottle = objects.instances("toothpaste")[0], objects.instances("shampoo")[0]
  scene = pybullet_arm.settle(make_scene(PlacedObject(tube, 0.05, -0.05, 90.0),
                                         PlacedObject(bottle, 0.135, -0.05, 0.0)))
  obs = observe(scene)
  raised = places.plan_pick_place(*obs, 0, -0.1, -0.05, 0.0,
                                  PlannerConfig(grasp_mode="centroid"))
  _, rep = pybullet_arm.execute(scene, raised)
  assert rep.reason == "grasp_missed", rep
  plan = places.plan_pick_place(*obs, 0, -0.1, -0.05, 0.0)
  assert plan.grasp.z < raised.grasp.z - 0.1
  new, rep = pybullet_arm.execute(scene, plan)
  assert rep.success, rep
  assert rep.position_error < 0.01 and rep.max_displacement < 0.01
  assert math.hypot(new.objects[0].x + 0.1, new.objects[0].y + 0.05) < 0.02


def test_pybullet_carries_a_tall_bottle_high_enough_to_clear_another(pybullet_arm):
  """A 24 cm cleanser carried across another, held 3.5 cm under its top: its bottom clears
  the other's top by travel_clearance at a 0.49 m transit. Capped at 0.32 m (the
  fallback where the arm cannot reach higher) it knocks the other over."""
  from tsjax.world import objects
  bottle = objects.instances("cleanser")[0]
  scene = pybullet_arm.settle(make_scene(PlacedObject(bottle, 0.0, -0.15, 0.0),
                                         PlacedObject(bottle, 0.0, 0.0, 0.0)))
  obs = observe(scene)
  plan = places.plan_pick_place(*obs, 0, 0.0, 0.15, 0.0)
  assert plan.travel_z > 0.45
  new, rep = pybullet_arm.execute(scene, plan)
  assert rep.success and not rep.collision, rep
  assert rep.max_displacement < 0.005
  _, low = pybullet_arm.execute(scene, plan._replace(travel_z=ArmConfig().low_travel_z))
  assert low.collision


class _ReleaseHeight:
  """An ``ArmSim`` that notes the held object's height when the fingers open or the cup
  lets go."""

  def __init__(self, sim, obj):
    self._sim, self._obj, self.released_at = sim, obj, []

  def __getattr__(self, name):
    return getattr(self._sim, name)

  def grip(self, width, force, seconds):
    if width > 0.0:
      self.released_at.append(float(self._sim.object_position(self._obj)[2]))
    self._sim.grip(width, force, seconds)


@pytest.mark.parametrize("kind", ["pybullet", "mujoco"])
def test_arms_lower_the_object_onto_its_support_before_letting_go(kind, pybullet_arm):
  """A plan whose release height is 2 cm too high (a misread support): the hand goes on
  down until the box touches the table and only then opens, so the box is put down, not
  dropped; with ``place_probe=0`` it opens 2 cm up."""
  import dataclasses
  from tsjax.robot import motion
  from tsjax.robot import mujoco_arm
  scene = pybullet_arm.settle(_box_scene())
  target = (scene.objects[0].x - 0.05, scene.objects[0].y + 0.19)
  plan = places.plan_pick_place(*observe(scene), 0, *target, 90.0)
  high = plan._replace(place_z=plan.place_z + 0.02)
  base = pybullet_arm.config if kind == "pybullet" else mujoco_arm.default_config()
  heights = []
  for cfg in (base, dataclasses.replace(base, place_probe=0.0)):
    if kind == "pybullet":
      sim = pybullet_arm._sim
      sim.steps = 0
      sim.reset_arm()
      sim.load(scene)
    else:
      sim = mujoco_arm._Sim(scene, cfg)
    probe = _ReleaseHeight(sim, 0)
    _, rep = motion.execute_with(probe, scene, high, cfg, 0.1, 0.0)
    assert rep.success, rep
    heights.append(probe.released_at[0])
  assert heights[0] < 0.004 and heights[1] > 0.015, heights


def test_pybullet_fingers_let_go_without_sweeping_a_neighbour_beside_the_target(pybullet_arm):
  """A box put down 10 mm from a low block along its closing direction (the place check
  off): opened to the 12 mm pre-shape the fingers push the block; opened release_margin
  = 4 mm they leave it."""
  import dataclasses
  box, block = box_instance(0.10, 0.05, 0.06), box_instance(0.08, 0.03, 0.03, mass=0.05,
                                                             category="block")
  # The box is placed at (0, 0.1), yaw 0: fingers close along y, its sides at y = 0.075 and
  # 0.125; the block's near side at y = 0.135.
  scene = pybullet_arm.settle(make_scene(PlacedObject(box, 0.05, -0.15, 0.0),
                                         PlacedObject(block, 0.0, 0.15, 0.0)))
  plan = places.plan_pick_place(*observe(scene), 0, 0.0, 0.1, 0.0,
                                PlannerConfig(place_check=False))
  assert plan.grasp.yaw_deg % 180.0 == pytest.approx(90.0, abs=1.0)
  narrow, wide = ArmConfig().release_margin, ArmConfig().finger_margin  # 4 and 12 mm
  reps = {}
  for margin in (narrow, wide):
    arm = executor.make_executor("pybullet")
    arm.config = dataclasses.replace(arm.config, release_margin=margin)
    reps[margin] = arm.execute(scene, plan)[1]
    arm.close()
  assert reps[narrow].success and reps[narrow].max_displacement < 0.005, reps[narrow]
  assert reps[wide].max_displacement > 0.005, reps[wide]


def test_probe_depth_stays_within_the_place_checks_clearance():
  """Below the planned release height the hand goes down at most ``place_probe`` and no
  further than the slack the place check measured there (so the opening fingers stay
  clear of the neighbours); an unmeasured slack leaves ``place_probe``."""
  from tsjax.robot import motion, types
  cfg = ArmConfig()
  g = types.Grasp(0.0, 0.0, 0.03, 0.0, 0.04, 0.06)
  plan = types.PlacePlan(0, g, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.035, 0.2, 0.0)
  assert motion.probe_depth(plan, cfg) == cfg.place_probe == 0.03  # hand_clearance NaN
  assert motion.probe_depth(plan._replace(hand_clearance=0.012), cfg) == 0.012
  assert motion.probe_depth(plan._replace(hand_clearance=0.5), cfg) == 0.03
  assert motion.probe_depth(plan._replace(hand_clearance=-0.01), cfg) == 0.0


def _lowest_hand_away_from(sim, seg, column, radius=0.05):
  """Lowest height of the hand's links (the hand, the fingers) along a move's joint targets,
  over the points more than ``radius`` from the (x, y) ``column`` (the hover point's)."""
  import pybullet as pb
  low = math.inf
  for q in seg.targets:
    for j, v in enumerate(q):
      pb.resetJointState(sim.ik_robot, j, v, physicsClientId=sim.ik_client)
    for link in range(7, pb.getNumJoints(sim.ik_robot, physicsClientId=sim.ik_client)):
      p = pb.getLinkState(sim.ik_robot, link, computeForwardKinematics=True,
                          physicsClientId=sim.ik_client)[4]
      if math.hypot(p[0] - column[0], p[1] - column[1]) > radius:
        low = min(low, p[2] - sim.cfg.table_z)
  return low


@pytest.mark.parametrize("kind", ["pybullet", "mujoco"])
def test_hand_stays_high_on_its_way_to_an_object_near_the_base(kind, pybullet_arm):
  # Office scenario 4 of seed 0: the planner moves the stapler, 0.26 m from the base,
  # towards the table's centre. A joint-space move from home to its hover pose swings the
  # hand down to 2 cm above the table near the base and sweeps the stapler off the
  # table; the level transit keeps the hand at the home height until above it.
  from tsjax import scenarios
  from tsjax.agent import loop
  from tsjax.agent.config import AgentConfig
  from tsjax.config import search_preset
  from tsjax.robot import motion
  config = AgentConfig(plan=search_preset("tuned"), size=(96, 128))
  scene = scenarios.scenario(0, "office", 4).scene
  assert scene.objects[0].instance.category == "stapler"
  obs, _ = loop.observe(scene, config)
  plan = loop.action_to_plan(obs, (0, 6, 8, 1), config)
  sim = pybullet_arm._sim
  sim.reset_arm()
  path = motion.plan_path(sim, plan, pybullet_arm.config)
  assert path is not None
  assert _lowest_hand_away_from(sim, path[0], path[0].end[:2]) > 0.12
  arm = pybullet_arm if kind == "pybullet" else executor.make_executor("mujoco")
  _, rep = arm.execute(scene, plan)
  assert rep.success, rep.reason
  assert rep.position_error < 0.01 and not rep.collision
