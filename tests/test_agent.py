"""The closed loop with a toy scorer whose goal is known, and the failure rules."""

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tsjax import geometry
from tsjax import agent, lowlevel
from tsjax import camera
from tsjax.world import objects
from tsjax.world.scene import PlacedObject, Scene


def left_half_score(rgb, mask):
  """Toy Ψ: the share of object pixels in the image's left half (table y > 0)."""
  del rgb
  w = mask.shape[-1]
  m = mask.astype(jnp.float32)
  return (m * (jnp.arange(w) < w // 2)).sum((-1, -2)) / jnp.maximum(m.sum((-1, -2)), 1.0)


CFG = agent.AgentConfig(batch=2, simulations=32, candidates=8, max_objects=3, max_steps=8)


def _two_object_scene(y0=-0.2, y1=-0.2):
  """A mug and a book on the right half (table y < 0), both well inside the table."""
  mug = objects.instances("mug")[0]
  book = objects.instances("book")[0]
  scene = Scene("coffee", (PlacedObject(mug, 0.15, y0, 30.0),
                           PlacedObject(book, -0.1, y1, 70.0)))
  assert agent.failures(scene) == ([], [], [])
  return scene


def test_toy_goal_reached_with_teleport():
  eps = [agent.Episode("a", "coffee", _two_object_scene()),
         agent.Episode("b", "coffee", _two_object_scene(-0.1, -0.25))]
  planner = agent.make_planner("uniform_prior", left_half_score, None, CFG)
  compiled = agent.compile_planner(planner, CFG, judge_fn=left_half_score)
  agent.run_episodes(eps, compiled, CFG, lowlevel.TeleportExecutor(), jax.random.PRNGKey(0))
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


def test_failure_rules_flag_off_table_and_overlap():
  scene = _two_object_scene()
  mug, book = scene.objects
  off = Scene("coffee", (PlacedObject(mug.instance, 0.29, -0.2, 0.0), book))
  assert agent.failures(off).off == [0]
  assert agent.failures(off, off_tolerance=0.05).off == []
  inside = Scene("coffee", (PlacedObject(mug.instance, book.x, book.y, 0.0), book))
  assert agent.failures(inside).overlapping == [(0, 1)] and agent.failures(inside).overlap
  on_top = Scene("coffee", (PlacedObject(mug.instance, book.x, book.y, 0.0,
                                         z=book.instance.height), book))
  assert agent.failures(on_top).stacked == [0] and agent.failures(on_top).overlap


def _step_once(action_fn):
  """One executed move of a fresh episode: action_fn(PatchScene) -> (obj, row, col, bin)."""
  e = agent.Episode("x", "coffee", _two_object_scene())
  obs, ps = agent.observe(e.scene, CFG)
  e.frames.append(agent.Frame(obs.rgb, 0.0, 0.0, None, None, float("nan")))
  action = np.asarray(action_fn(ps), np.int32)
  agent._execute(e, obs, action, np.zeros(CFG.size + (3,), np.float32), 0.0, CFG,
                 lowlevel.TeleportExecutor())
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


def test_greedy_and_random_choose_valid_actions():
  _, ps = agent.observe(_two_object_scene(), CFG)
  scenes = agent.stack([ps, ps])
  target = (1, 5, 4, 1)

  def prior(scenes, poses):  # a policy that loves one action
    logits = jnp.zeros((poses.shape[0], 3) + CFG.grid + (2,))
    return logits.at[:, target[0], target[1], target[2], target[3]].set(10.0)

  greedy = jax.jit(lambda s, p: agent.greedy_actions(p, s, s.poses, CFG.grid), static_argnums=1)
  assert np.asarray(greedy(scenes, prior)).tolist() == [list(target)] * 2
  no_policy = agent.make_planner("greedy_policy", left_half_score, None, CFG).prior_fn
  first_valid = np.asarray(greedy(scenes, no_policy))  # unmasked zeros: masking is greedy's
  rand = jax.jit(lambda k, s: agent.random_actions(k, s, s.poses, CFG.grid))
  rand = np.asarray(rand(jax.random.PRNGKey(1), scenes))
  valid = jax.jit(jax.vmap(lambda s, p: agent.dynamics.valid_actions(s, p, None, CFG.grid)))
  valid = np.asarray(valid(scenes, scenes.poses))
  for b in range(2):
    assert valid[b][tuple(rand[b])] and valid[b][tuple(first_valid[b])]
  flat = valid[0].reshape(-1)  # a uniform "policy": greedy takes the first valid action
  assert np.ravel_multi_index(tuple(first_valid[0]), valid[0].shape) == np.argmax(flat)
  with pytest.raises(agent.AgentError, match="unknown method"):
    agent.make_planner("mcts", left_half_score, None, CFG)
  assert "uniform prior" in agent.make_planner("tsmcts", left_half_score, None, CFG).notes


def _three_episodes():
  return [agent.Episode(n, "coffee", _two_object_scene(y0, y1))
          for n, y0, y1 in (("a", -0.2, -0.2), ("b", -0.1, -0.25), ("c", -0.25, -0.1))]


def _moves(eps):
  return [[f.action for f in e.frames] for e in eps]


def test_pool_refills_rows_and_each_episode_is_independent_of_the_batch():
  """run_pool on 1, 2 and 3 rows: every episode makes the same moves (its keys are its
  own), each ends once, and with 2 rows the third episode starts in the row the first to
  end frees, so the pool plans fewer times than lockstep chunks would, which idle until
  their longest episode ends."""
  small = dataclasses.replace(CFG, simulations=8, candidates=4)
  planner = agent.make_planner("uniform_prior", left_half_score, None, small)
  runs, plans, done = [], [], []
  for b in (1, 2, 3):
    cfg = dataclasses.replace(small, batch=b)
    compiled = agent.compile_planner(planner, cfg, judge_fn=left_half_score)
    eps, count = _three_episodes(), []
    hooks = agent.Hooks(on_plan=lambda *a: count.append(a[1]), on_done=done.append)
    agent.run_pool(eps, compiled, cfg, lowlevel.TeleportExecutor(), jax.random.PRNGKey(0),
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


def test_keyed_rows_plan_each_row_by_its_own_key():
  """plan_rows: a row's move and tree depend on its scene and key, not its row."""
  cfg = dataclasses.replace(CFG, simulations=8, candidates=4)
  _, ps = agent.observe(_two_object_scene(), cfg)
  _, ps2 = agent.observe(_two_object_scene(-0.1, -0.25), cfg)
  planner = agent.make_planner("uniform_prior", left_half_score, None, cfg)
  plan = agent.make_plan_fn(planner, cfg, keyed_rows=True)
  keys = jax.random.split(jax.random.PRNGKey(5), 2)
  a, t = plan(agent.stack([ps, ps2]), keys)
  b, u = plan(agent.stack([ps2, ps]), keys[::-1])
  assert np.asarray(a).tolist() == np.asarray(b)[::-1].tolist()
  np.testing.assert_array_equal(np.asarray(t.child_visits), np.asarray(u.child_visits)[::-1])
  rand = agent.make_plan_fn(agent.make_planner("random", left_half_score, None, cfg), cfg,
                            keyed_rows=True)
  r1, r2 = rand(agent.stack([ps, ps2]), keys)[0], rand(agent.stack([ps2, ps]), keys[::-1])[0]
  assert np.asarray(r1).tolist() == np.asarray(r2)[::-1].tolist()
  with pytest.raises(agent.AgentError, match="keyed_rows"):
    agent.make_plan_fn(planner, cfg, settings=2, keyed_rows=True)


def test_a_planner_with_lambda_zero_searches_without_rollouts():
  """λ = 0 (one setting): the plan traces no rollout policy calls, only the root's and the
  expansions'; with λ = 0.3 it traces the two rollout moves' as well."""
  from tsjax import mcts
  cfg = dataclasses.replace(CFG, simulations=4, candidates=2)
  _, ps = agent.observe(_two_object_scene(), cfg)
  uniform = functools.partial(mcts.uniform_prior, grid=cfg.grid)
  for lam, traced in ((0.0, 2), (0.3, 4)):
    calls = []
    prior = lambda scenes, poses: (calls.append(1), uniform(scenes, poses))[1]
    planner = agent.make_planner("tsmcts", left_half_score, prior, cfg,
                                 mcts.SearchParams(c=1.0, lam=lam))
    agent.make_plan_fn(planner, cfg)(agent.stack([ps]), jax.random.PRNGKey(0))
    assert len(calls) == traced, (lam, len(calls))


def test_grouped_search_keeps_each_groups_parameters():
  """A c × λ sweep's batch (settings=S) equals each group searched alone with its own
  (c, λ) and its own key: the parameters stay with their rows."""
  from tsjax import mcts
  cfg = agent.AgentConfig(batch=2, simulations=8, candidates=4, max_objects=3)
  _, ps = agent.observe(_two_object_scene(), cfg)
  _, ps2 = agent.observe(_two_object_scene(-0.1, -0.25), cfg)
  scenes = agent.stack([ps, ps2])
  params = mcts.SearchParams(c=jnp.asarray([0.1, 5.0]), lam=jnp.asarray([0.0, 1.0]))
  grouped = agent.make_planner("uniform_prior", left_half_score, None, cfg, params)
  key = jax.random.PRNGKey(3)
  actions, tree = agent.make_plan_fn(grouped, cfg, settings=2)(scenes, key)
  assert tree.visits.shape[0] == 2
  one = dataclasses.replace(cfg, batch=1)
  s = 1  # the second group: its row, its parameters and its key
  alone = agent.make_planner("uniform_prior", left_half_score, None, one,
                             mcts.SearchParams(c=params.c[s], lam=params.lam[s]))
  a, t = agent.make_plan_fn(alone, one)(agent.stack([ps2]), jax.random.split(key, 2)[s])
  assert np.asarray(a)[0].tolist() == np.asarray(actions)[s].tolist()
  np.testing.assert_allclose(np.asarray(t.child_value_sum[0]),
                             np.asarray(tree.child_value_sum[s]), rtol=1e-5, atol=1e-6)
  np.testing.assert_array_equal(np.asarray(t.child_visits[0]), np.asarray(tree.child_visits[s]))


@pytest.mark.parametrize("stop_xi,score,step,expect", [
    (None, 0.9, 0, ("done", True, "")),  # the paper: stop at ξ
    (0.95, 0.9, 0, ("acting", False, "")),  # tidy by ξ, but not yet as tidy as asked
    (0.95, 0.96, 0, ("done", True, "")),
    (0.95, 0.9, CFG.max_steps, ("done", True, "")),  # out of steps: tidy by ξ is success
    (0.95, 0.8, CFG.max_steps, ("done", False, "step_limit")),
])
def test_stop_threshold(stop_xi, score, step, expect):
  cfg = dataclasses.replace(CFG, stop_xi=stop_xi, batch=1)
  fixed = lambda rgb, mask: np.full((rgb.shape[0],), score, np.float32)
  compiled = agent.Compiled(plan=None, score=fixed, judge=None, predict=None)
  e = agent.Episode("x", "coffee", _two_object_scene())
  e.frames = [agent.Frame(None, 0.5, 0.5, (0, 0, 0, 0), None, 0.5)] * step  # earlier steps
  acting = agent._observe_all([e], cfg, compiled)
  state = "acting" if 0 in acting else "done"
  assert (state, e.tidy, e.failure) == expect
  assert e.success == (expect[1] and not expect[2])


@pytest.mark.parametrize("predicted,moves", [(0.90, 0), (0.95, 1)])
def test_a_tidy_table_skips_a_last_move_that_promises_no_gain(predicted, moves):
  """stop_xi 0.95, one step allowed and a table at 0.90 (tidy by ξ): a last move predicted
  to give no more is not played (the episode ends tidy); one predicted to give more is."""
  cfg = dataclasses.replace(CFG, stop_xi=0.95, batch=1, max_steps=1, keep_frames=False)
  row, col = camera.table_to_cell(0.15, -0.2, cfg.size, cfg.grid)  # the mug's own cell
  action = np.array([[0, int(row), int(col), 0]], np.int32)
  compiled = agent.Compiled(
      plan=lambda scenes, key: (action, None),
      score=lambda rgb, mask: np.full((rgb.shape[0],), 0.90, np.float32), judge=None,
      predict=lambda scenes, a: (np.zeros((1,) + cfg.size + (3,), np.float32),
                                 np.full((1,), predicted, np.float32)))
  e = agent.Episode("x", "coffee", _two_object_scene())
  agent.run_episodes([e], compiled, cfg, lowlevel.TeleportExecutor(), jax.random.PRNGKey(0))
  assert e.steps == moves and e.success and e.failure == ""
  assert len(e.frames) == moves + 1 and e.frames[-1].action is None
  off = dataclasses.replace(cfg, stop_on_no_gain=False)
  assert not agent.no_gain(0.90, predicted, 0, off)
  assert agent.no_gain(0.90, 0.90, 0, cfg) and not agent.no_gain(0.80, 0.70, 0, cfg)
  more = dataclasses.replace(cfg, max_steps=3)  # only the last move is held back
  assert not agent.no_gain(0.90, 0.85, 1, more) and agent.no_gain(0.90, 0.85, 2, more)


def test_stop_threshold_below_xi_is_refused():
  with pytest.raises(agent.AgentError, match="stop_xi"):
    agent.AgentConfig(stop_xi=0.5)


def test_leaves_per_step_must_divide_the_simulations_and_reach_the_search():
  with pytest.raises(agent.AgentError, match="leaves_per_step=3"):
    agent.AgentConfig(simulations=64, leaves_per_step=3)
  sc = agent.search_config(agent.AgentConfig(simulations=64, leaves_per_step=4))
  assert (sc.num_simulations, sc.leaves_per_step) == (64, 4)


def test_final_move_is_checked_and_reaches_the_search():
  with pytest.raises(agent.AgentError, match="final_move='best'"):
    agent.AgentConfig(final_move="best")
  assert agent.search_config(agent.AgentConfig(final_move="max")).final_move == "max"
  assert agent.search_config(agent.AgentConfig()).final_move == "visits"


def test_depth_axis_reaches_the_patches_and_the_arm_alike():
  """With ``depth_axis`` the perceived patches and the low-level plan both take a tall
  object's axis from its footprint; without, both from its mask (they must agree, or the
  arm turns the object other than the search predicted)."""
  from tsjax import perception
  from tsjax.world import physics
  mug = objects.instances("mug")[0]  # its mask's axis is 22° off its footprint's there
  scene = physics.settle(Scene("office", (PlacedObject(mug, -0.15, 0.25, 0.0),)))
  for depth_axis in (False, True):
    config = agent.AgentConfig(max_objects=2, depth_axis=depth_axis)
    obs, ps = agent.observe(scene, config)
    mask = obs.seg == 1
    e = perception.fit_ellipse(mask, obs.depth if depth_axis else None)
    patches, _ = perception.object_patches(obs.rgb, mask, config.num_bins,
                                           ps.patches.shape[2], obs.depth if depth_axis else None)
    np.testing.assert_array_equal(np.asarray(ps.patches[0]), patches)
    plan = agent.action_to_plan(obs, (0, 6, 8, 0), config)
    assert plan.major_yaw_deg == pytest.approx(e.major_yaw_deg)
  turn = perception.fit_ellipse(mask).major_yaw_deg - e.major_yaw_deg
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
    report = lowlevel.ExecutionReport(False, math.nan, math.nan, math.nan, math.nan, True,
                                      False, False, False, False, 0.0, 0.0, 0,
                                      plan.grasp.strategy, "grasp_missed")
    return scene, report


@pytest.mark.parametrize("retry", [True, False])
def test_a_missed_grasp_is_not_planned_again_for_the_same_object(retry):
  from tsjax.render import render
  scene = _two_object_scene()
  obs = render(scene)
  arm = _MissingArm()
  e = agent.Episode("t", "office", scene)
  e.frames.append(agent.Frame(None, 0.5, math.nan, None, None, math.nan))
  config = agent.AgentConfig(grasp_retry=retry)
  for _ in range(2):
    agent._execute(e, obs, np.array([0, 6, 8, 0]), np.zeros((2, 2, 3)), 0.5, config, arm)
  first, second = arm.plans[0].grasp, arm.plans[1].grasp
  assert lowlevel.same_grasp(first, second) == (not retry)
  assert e.missed[0][0] == first
