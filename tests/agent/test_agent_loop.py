"""The closed loop with a toy scorer whose goal is known: episodes, the stop rules, the
pool of rows, observation and the execute step."""

import dataclasses
import math

import jax
import numpy as np
import pytest

from agent_toys import CFG, left_half_score, two_object_scene, with_plan, with_search
from tsjax import agent, camera, geometry, render, robot
from tsjax.agent import loop
from tsjax.world import objects
from tsjax.world.scene import PlacedObject, Scene


def test_toy_goal_reached_with_teleport():
  eps = [agent.Episode("a", "coffee", two_object_scene()),
         agent.Episode("b", "coffee", two_object_scene(-0.1, -0.25))]
  planner = agent.make_planner("uniform_prior", left_half_score, None, CFG)
  compiled = agent.compile_planner(planner, CFG, judge_fn=left_half_score)
  agent.run_episodes(eps, compiled, CFG, robot.TeleportExecutor(), jax.random.PRNGKey(0))
  for e in eps:
    assert e.success and e.failure == "" and 1 <= e.steps <= CFG.max_steps
    assert e.final_score >= CFG.xi and e.judge_success(CFG.xi)
    assert all(o.y > 0.0 for o in e.scene.objects)  # everything moved to the left half
    assert len(e.frames) == e.steps + 1 and e.frames[-1].action is None
    assert e.frames[0].observed_score < 0.5  # the start is on the right
    for f in e.frames[:-1]:  # Fig. 8: a prediction for every move, with its score
      assert f.predicted.shape == CFG.size + (3,) and f.predicted.dtype == np.uint8
      assert 0.0 <= f.predicted_score <= 1.0
    rec = e.record("uniform_prior", CFG.xi)
    assert rec["success"] and rec["steps"] == e.steps
    trace = rec["trace"]  # one entry per observed state; a move at every one but the last
    assert len(trace) == e.steps + 1 and trace[-1]["action"] is None
    assert all(len(t["action"]) == 4 for t in trace[:-1])
    assert trace[-1]["score"] == pytest.approx(e.final_score, abs=1e-4)
    assert trace[0]["judge"] == pytest.approx(e.frames[0].judge_score, abs=1e-4)
    # Every state after a move says how the move was executed (teleport: exactly).
    assert "execution" not in trace[0]
    for t, rep in zip(trace[1:], e.reports):
      assert t["execution"]["reason"] == rep.reason and not t["execution"]["teleported"]
      assert t["execution"]["position_error"] == pytest.approx(0.0, abs=1e-3)
    assert [o["category"] for o in rec["final_objects"]] == ["mug", "book"]


def _step_once(action_fn):
  """One executed move of a fresh episode: action_fn(PatchScene) -> (obj, row, col, bin)."""
  e = agent.Episode("x", "coffee", two_object_scene())
  obs, ps = agent.observe(e.scene, CFG)
  e.frames.append(agent.Frame(obs.rgb, 0.0, 0.0, None, None, float("nan")))
  action = np.asarray(action_fn(ps), np.int32)
  loop._execute(e, obs, action, np.zeros(CFG.size + (3,), np.float32), 0.0, CFG,
                 robot.TeleportExecutor())
  return e


def test_move_off_the_table_fails():
  # Cell (0, 0) is the far left corner: its centre (0.32, 0.44) m is beyond the table.
  assert camera.cell_to_table(0, 0, CFG.size, CFG.grid)[0] > 0.3
  e = _step_once(lambda ps: (0, 0, 0, 0))
  assert e.done and e.failure == "off_workspace" and e.steps == 1
  assert not e.success and not e.judge_success(CFG.xi)


def test_move_onto_another_object_fails():
  e = _step_once(lambda ps: (0, *np.asarray(ps.poses[1])))  # the mug onto the book's cell
  assert e.done and e.failure == "overlap" and e.collisions == 1
  assert not e.success


def test_no_valid_action_ends_the_episode():
  e = _step_once(lambda ps: (-1, -1, -1, -1))
  assert e.done and e.failure == "no_valid_action" and e.steps == 0


def _three_episodes():
  return [agent.Episode(n, "coffee", two_object_scene(y0, y1))
          for n, y0, y1 in (("a", -0.2, -0.2), ("b", -0.1, -0.25), ("c", -0.25, -0.1))]


def _moves(eps):
  return [[f.action for f in e.frames] for e in eps]


def test_pool_refills_rows_and_each_episode_is_independent_of_the_batch():
  """run_pool on 1, 2 and 3 rows: every episode makes the same moves (its keys are its
  own), each ends once, and with 2 rows the third episode starts in the row the first to
  end frees, so the pool plans fewer times than lockstep chunks would, which idle until
  their longest episode ends."""
  small = with_search(CFG, num_simulations=8, num_candidates=4)
  planner = agent.make_planner("uniform_prior", left_half_score, None, small)
  runs, plans, done = [], [], []
  for b in (1, 2, 3):
    cfg = dataclasses.replace(small, batch=b)
    compiled = agent.compile_planner(planner, cfg, judge_fn=left_half_score)
    eps, count = _three_episodes(), []
    hooks = agent.Hooks(on_plan=lambda *a: count.append(a[1]), on_done=done.append)
    agent.run_pool(eps, compiled, cfg, robot.TeleportExecutor(), jax.random.PRNGKey(0),
                   hooks)
    assert all(e.success and e.done for e in eps)
    runs.append(_moves(eps))
    plans.append(len(count))
    if b == 2:
      rows = [[e.name if e is not None else None for e in row] for row in count]
      assert rows[0] == ["a", "b"] and any("c" in r for r in rows)
  assert runs[0] == runs[1] == runs[2]
  assert len(done) == 9 and sorted(e.name for e in done) == sorted("abc" * 3)
  m = [len(f) - 1 for f in runs[0]]  # moves planned per episode: [3, 6, 3] here
  assert plans[0] == sum(m)  # one row: one plan per move
  # Two rows: "c" takes the row "a" frees, where lockstep chunks ((a, b), (c,)) would plan
  # max(m_a, m_b) + m_c times.
  assert plans[1] == max(m[0] + m[2], m[1]) < max(m[0], m[1]) + m[2]


@pytest.mark.parametrize("stop_xi,score,step,expect", [
    (None, 0.9, 0, ("done", True, "")),  # the paper: stop at ξ
    (0.95, 0.9, 0, ("acting", False, "")),  # tidy by ξ, but not yet as tidy as asked
    (0.95, 0.96, 0, ("done", True, "")),
    (0.95, 0.9, CFG.max_steps, ("done", True, "")),  # out of steps: tidy by ξ is success
    (0.95, 0.8, CFG.max_steps, ("done", False, "step_limit")),
])
def test_stop_threshold(stop_xi, score, step, expect):
  cfg = dataclasses.replace(with_plan(CFG, stop_xi=stop_xi), batch=1)
  fixed = lambda rgb, mask: np.full((rgb.shape[0],), score, np.float32)
  compiled = agent.Compiled(plan=None, score=fixed, judge=None, predict=None)
  e = agent.Episode("x", "coffee", two_object_scene())
  e.frames = [agent.Frame(None, 0.5, 0.5, (0, 0, 0, 0), None, 0.5)] * step  # earlier steps
  acting = loop._observe_all([e], cfg, compiled)
  state = "acting" if 0 in acting else "done"
  assert (state, e.tidy, e.failure) == expect
  assert e.success == (expect[1] and not expect[2])


@pytest.mark.parametrize("predicted,moves", [(0.90, 0), (0.95, 1)])
def test_a_tidy_table_skips_a_last_move_that_promises_no_gain(predicted, moves):
  """stop_xi 0.95, one step allowed and a table at 0.90 (tidy by ξ): a last move predicted
  to give no more is not played (the episode ends tidy); one predicted to give more is."""
  cfg = dataclasses.replace(with_plan(CFG, stop_xi=0.95), batch=1, max_steps=1,
                            keep_frames=False)
  row, col = camera.table_to_cell(0.15, -0.2, cfg.size, cfg.grid)  # the mug's own cell
  action = np.array([[0, int(row), int(col), 0]], np.int32)
  compiled = agent.Compiled(
      plan=lambda scenes, key: (action, None),
      score=lambda rgb, mask: np.full((rgb.shape[0],), 0.90, np.float32), judge=None,
      predict=lambda scenes, a: (np.zeros((1,) + cfg.size + (3,), np.float32),
                                 np.full((1,), predicted, np.float32)))
  e = agent.Episode("x", "coffee", two_object_scene())
  agent.run_episodes([e], compiled, cfg, robot.TeleportExecutor(), jax.random.PRNGKey(0))
  assert e.steps == moves and e.success and e.failure == ""
  assert len(e.frames) == moves + 1 and e.frames[-1].action is None
  off = dataclasses.replace(cfg, stop_on_no_gain=False)
  assert not agent.no_gain(0.90, predicted, 0, off)
  assert agent.no_gain(0.90, 0.90, 0, cfg) and not agent.no_gain(0.80, 0.70, 0, cfg)
  more = dataclasses.replace(cfg, max_steps=3)  # only the last move is held back
  assert not agent.no_gain(0.90, 0.85, 1, more) and agent.no_gain(0.90, 0.85, 2, more)


def test_depth_axis_reaches_the_patches_and_the_arm_alike():
  """With ``depth_axis`` the perceived patches and the low-level plan both take a tall
  object's axis from its footprint; without, both from its mask (they must agree, or the
  arm turns the object other than the search predicted)."""
  from tsjax import ellipse, perception
  from tsjax.world import physics
  mug = objects.instances("mug")[0]  # its mask's axis is 22° off its footprint's there
  scene = physics.settle(Scene("office", (PlacedObject(mug, -0.15, 0.25, 0.0),)))
  for depth_axis in (False, True):
    config = with_plan(agent.AgentConfig(max_objects=2, compact=False), depth_axis=depth_axis)
    obs, ps = agent.observe(scene, config)
    mask = obs.seg == 1
    e = ellipse.fit_ellipse(mask, obs.depth if depth_axis else None)
    patches, _ = perception.object_patches(obs.rgb, mask, config.num_bins,
                                           ps.patches.shape[2], obs.depth if depth_axis else None)
    np.testing.assert_array_equal(np.asarray(ps.patches[0]), patches)
    plan = agent.action_to_plan(obs, (0, 6, 8, 0), config)
    assert plan.major_yaw_deg == pytest.approx(e.major_yaw_deg)
  turn = ellipse.fit_ellipse(mask).major_yaw_deg - e.major_yaw_deg
  assert abs(float(geometry.wrap_deg(turn, 180.0))) > 10.0  # the two axes differ here


def test_action_to_plan_applies_the_place_check_switch():
  """A 10 x 5 cm box moved to the cell nearest (0, 0.07), 5-8 cm from a 15 cm tower, its
  major axis along x: the centroid grasp closes along y, towards the tower. With the
  check the plan takes another grasp whose hand clears the tower; without it, it keeps
  the centroid grasp and its hand clearance says it would hit."""
  from tsjax.render import render
  from tsjax.world.scene import Instance, Part

  def box(length, width, height, category):
    part = Part("box", (length / 2, width / 2, height / 2), (0.0, 0.0, height / 2))
    return Instance(category, 0, (part,), 0.2, (length, width), height)

  scene = Scene("office", (
      PlacedObject(box(0.10, 0.05, 0.06, "box"), 0.05, -0.15, 0.0),
      PlacedObject(box(0.04, 0.04, 0.15, "tower"), 0.0, 0.15, 0.0)))
  obs = render(scene)
  row, col = camera.table_to_pixel(0.0, 0.07)
  cell = (int(row * camera.DEFAULT_GRID[0] / obs.seg.shape[0]),
          int(col * camera.DEFAULT_GRID[1] / obs.seg.shape[1]))
  action = (0, cell[0], cell[1], 0)  # bin 0: major axis along the table's x
  checked = agent.action_to_plan(obs, action, agent.AgentConfig())
  unchecked = agent.action_to_plan(obs, action, agent.AgentConfig(place_check=False))
  assert unchecked.hand_clearance < 0.0 and unchecked.grasp.strategy == "centroid"
  assert checked.hand_clearance >= 0.0 and checked.grasp != unchecked.grasp


class _MissingArm:
  """An executor whose every grasp misses: the scene stays as it was."""

  def __init__(self):
    self.plans = []

  def execute(self, scene, plan):
    self.plans.append(plan)
    report = robot.ExecutionReport(False, math.nan, math.nan, math.nan, math.nan, True,
                                      False, False, False, False, 0.0, 0.0, 0,
                                      plan.grasp.strategy, "grasp_missed")
    return scene, report


@pytest.mark.parametrize("retry", [True, False])
def test_a_missed_grasp_is_not_planned_again_for_the_same_object(retry):
  from tsjax.render import render
  scene = two_object_scene()
  obs = render(scene)
  arm = _MissingArm()
  e = agent.Episode("t", "office", scene)
  e.frames.append(agent.Frame(None, 0.5, math.nan, None, None, math.nan))
  config = agent.AgentConfig(grasp_retry=retry)
  for _ in range(2):
    loop._execute(e, obs, np.array([0, 6, 8, 0]), np.zeros((2, 2, 3)), 0.5, config, arm)
  first, second = arm.plans[0].grasp, arm.plans[1].grasp
  assert robot.same_grasp(first, second) == (not retry)
  assert e.missed[0][0] == first


class _ScriptedArm:
  """An executor that reports the given reasons in turn; nothing moves."""

  def __init__(self, reasons):
    self.reasons = list(reasons)

  def execute(self, scene, plan):
    reason = self.reasons.pop(0)
    report = robot.ExecutionReport(reason == "ok", 0.0, 0.0, 0.0, 0.0,
                                   reason == "grasp_missed", False, False,
                                   reason == "ik_failed", False, 0.0, 0.0, 0,
                                   plan.grasp.strategy, reason)
    return scene, report


def test_an_object_the_arm_cannot_move_is_left_alone_until_it_is_seen_to_move():
  """After an unreachable plan (``ik_failed``: nothing moved, so the same plan would fail
  again) or a second missed grasp, the object is ``stuck`` where its mask was; moves of
  others do not free it, being seen 2 pixels or more from there does."""
  from tsjax.render import render
  scene = two_object_scene()
  obs = render(scene)
  e = agent.Episode("t", "office", scene)
  e.frames.append(agent.Frame(None, 0.5, math.nan, None, None, math.nan))
  arm = _ScriptedArm(["ik_failed", "ok", "grasp_missed", "grasp_missed"])
  config = agent.AgentConfig()
  act = lambda obj: loop._execute(e, obs, np.array([obj, 6, 8, 0]), np.zeros((2, 2, 3)), 0.5,
                                  config, arm)
  act(0)
  assert set(e.stuck) == {0}
  assert e.stuck[0] == pytest.approx(loop.mask_centre(obs.seg, 0))
  act(1)  # carried out: object 0 is where it was
  assert set(e.stuck) == {0}
  act(1)
  assert set(e.stuck) == {0}  # one miss: tried again
  act(1)
  assert set(e.stuck) == {0, 1}
  loop.unstick(e, obs.seg)
  assert set(e.stuck) == {0, 1}
  moved = np.zeros_like(obs.seg)
  moved[2:] = obs.seg[:-2]  # everything seen 2 rows further down
  moved[moved == 2] = 0  # object 1 out of sight
  e.stuck[0] = (e.stuck[0][0] + 0.5, e.stuck[0][1])  # 1.5 rows: not yet moved
  loop.unstick(e, moved)
  assert set(e.stuck) == {0}
  loop.unstick(e, np.roll(moved, 1, axis=0))
  assert set(e.stuck) == set()
  # Observed with the hand check, a stuck object has no hand, so no valid move.
  zeros = lambda rgb, mask: np.zeros(len(rgb), np.float32)
  checked = with_search(dataclasses.replace(CFG, batch=1), hand_check=True)
  e.stuck, e.pending = {0: loop.mask_centre(obs.seg, 0)}, True
  _, ps = loop._observe_all([e], checked, agent.Compiled(None, zeros, None, None))[0]
  assert not np.asarray(ps.hands[0]).any() and np.asarray(ps.hands[1]).any()
  assert set(e.stuck) == {0}


def test_the_judge_grades_through_its_own_renderer():
  """Observed through MuJoCo, judged through PyBullet (``evaluate --observer mujoco``): the
  planner's scorer sees MuJoCo's image, the judge PyBullet's, of the same state."""
  seen = {}

  def recorder(name):
    def fn(rgb, mask):
      seen[name] = np.asarray(rgb)[0]
      return np.zeros(len(rgb), np.float32)
    return fn

  cfg = dataclasses.replace(CFG, renderer="mujoco", judge_renderer="pybullet", batch=1)
  compiled = agent.Compiled(None, recorder("score"), recorder("judge"), None)
  e = agent.Episode("x", "coffee", two_object_scene())
  acting = loop._observe_all([e], cfg, compiled)
  assert list(acting) == [0]
  mj = render.render(e.scene, cfg.size, "mujoco").rgb
  pb = render.render(e.scene, cfg.size, "pybullet").rgb
  assert np.abs(mj.astype(int) - pb).mean() > 1  # the two renderers differ
  np.testing.assert_array_equal(seen["score"], mj)
  np.testing.assert_array_equal(seen["judge"], pb)
  np.testing.assert_array_equal(acting[0][0].rgb, mj)  # what the planner plans on
  seen.clear()
  loop._observe_all([agent.Episode("y", "coffee", two_object_scene())],
                    dataclasses.replace(cfg, judge_renderer=None), compiled)
  np.testing.assert_array_equal(seen["judge"], mj)  # by default the judge sees the same


def test_hands_are_perceived_only_with_the_hand_check():
  """With the search's ``hand_check`` every observed PatchScene carries the grasps'
  footprints (``tsjax.hands``), for the compact scene the search plans on too; without it
  none is computed."""
  scene = two_object_scene()
  off = agent.AgentConfig(max_objects=3)
  on = with_search(off, hand_check=True)
  _, plain = agent.observe(scene, off)
  obs, checked = agent.observe(scene, on)
  assert plain.hands is None
  assert checked.hands.shape == checked.patches.shape[:-1]
  hands = np.asarray(checked.hands)
  assert hands[:2].any((1, 2, 3)).all() and not hands[2].any()  # the mug, the book; a slot
  np.testing.assert_array_equal(np.asarray(checked.valid), np.asarray(plain.valid))


def test_a_move_whose_hand_cannot_clear_its_place_gives_way_to_the_next_candidate():
  """A 20 x 1.5 cm blade, 1 cm high, turned along y in cell (7, 5), 5.5 cm beside a 15 cm
  tower: no suction disc fits on it, and its centroid grasp's palm, 4.7 cm above the
  table, 21 cm long across the blade, comes down on the tower, which the search's
  mask-level hand check does not see. With the hand check the root's next candidate,
  cell (7, 7), is played instead; without it (teleport) the most visited one."""
  from tsjax.mcts import tree as tree_lib
  from tsjax.render import render
  from tsjax.types import ROOT
  from tsjax.world.scene import Instance, Part

  def box(length, width, height, category):
    part = Part("box", (length / 2, width / 2, height / 2), (0.0, 0.0, height / 2))
    return Instance(category, 0, (part,), 0.2, (length, width), height)

  scene = Scene("office", (PlacedObject(box(0.20, 0.015, 0.01, "blade"), 0.05, -0.15, 0.0),
                           PlacedObject(box(0.04, 0.04, 0.15, "tower"), 0.0, 0.15, 0.0)))
  obs = render(scene)
  beside, far = np.array([0, 7, 5, 1], np.int32), np.array([0, 7, 7, 1], np.int32)
  e = agent.Episode("t", "office", scene)
  checked = with_search(agent.AgentConfig(), hand_check=True)
  assert not loop._clears(loop._plan(obs, beside, e, checked))
  assert loop._clears(loop._plan(obs, far, e, checked))
  t = jax.tree.map(np.array, jax.vmap(lambda q: tree_lib.init(q, 3, 2))(
      np.zeros((1, 2, 3), np.int32)))
  t.child_action[0, ROOT] = [beside, far]
  t.child_valid[0, ROOT] = True
  t.child_visits[0, ROOT] = [5, 2]
  acting = {0: (obs, None)}
  played, plans = loop.placeable({0: e}, acting, beside[None], t, checked)
  np.testing.assert_array_equal(played[0], far)
  assert loop._clears(plans[0])  # the played move's plan, for _execute
  kept, _ = loop.placeable({0: e}, acting, beside[None], t, agent.AgentConfig())
  np.testing.assert_array_equal(kept[0], beside)
  t.child_valid[0, ROOT] = [True, False]  # no other candidate: the move is kept
  np.testing.assert_array_equal(loop.placeable({0: e}, acting, beside[None], t, checked)[0][0],
                                beside)
