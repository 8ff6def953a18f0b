"""The planners of Table II: one maker per method, the methods' actions, the plan functions."""

import dataclasses
import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from agent_toys import CFG, left_half_score, two_object_scene, with_search
from tsjax import agent, mcts, names, validity
from tsjax.agent import planners


def test_one_maker_per_method():
  """Each method of Table II has its maker; the IQL methods use the policy given (and say
  so without one, falling back to the uniform prior); ``uniform_prior`` never does."""
  assert tuple(planners.PLANNERS) == names.METHODS
  policy = lambda scenes, poses: None
  for method in names.METHODS:
    with_policy = agent.make_planner(method, left_half_score, policy, CFG, notes="n")
    without = agent.make_planner(method, left_half_score, None, CFG)
    assert with_policy.method == without.method == method
    assert with_policy.score_fn is left_half_score
    assert with_policy.params == mcts.SearchParams() and with_policy.notes == "n"
    assert (with_policy.prior_fn is policy) == (method != "uniform_prior")
    assert isinstance(without.prior_fn, functools.partial)
    assert without.prior_fn.func is mcts.uniform_prior
    assert without.prior_fn.keywords == {"grid": CFG.grid}
    assert without.notes == (f"{method}: no policy, uniform prior"
                             if method in names.POLICY_METHODS else "")
  joined = agent.make_planner("tsmcts", left_half_score, None, CFG, notes="n").notes
  assert joined == "n; tsmcts: no policy, uniform prior"
  params = mcts.SearchParams(c=2.0, lam=0.5)
  assert agent.make_planner("random", left_half_score, None, CFG, params).params is params


def test_greedy_and_random_choose_valid_actions():
  _, ps = agent.observe(two_object_scene(), CFG)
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
  valid = jax.jit(jax.vmap(lambda s, p: validity.valid_actions(s, p, None, CFG.grid)))
  valid = np.asarray(valid(scenes, scenes.poses))
  for b in range(2):
    assert valid[b][tuple(rand[b])] and valid[b][tuple(first_valid[b])]
  flat = valid[0].reshape(-1)  # a uniform "policy": greedy takes the first valid action
  assert np.ravel_multi_index(tuple(first_valid[0]), valid[0].shape) == np.argmax(flat)
  with pytest.raises(agent.AgentError, match="unknown method"):
    agent.make_planner("mcts", left_half_score, None, CFG)
  assert "uniform prior" in agent.make_planner("tsmcts", left_half_score, None, CFG).notes


def test_keyed_rows_plan_each_row_by_its_own_key():
  """plan_rows: a row's move and tree depend on its scene and key, not its row."""
  cfg = with_search(CFG, num_simulations=8, num_candidates=4)
  _, ps = agent.observe(two_object_scene(), cfg)
  _, ps2 = agent.observe(two_object_scene(-0.1, -0.25), cfg)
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
  cfg = with_search(CFG, num_simulations=4, num_candidates=2)
  _, ps = agent.observe(two_object_scene(), cfg)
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
  cfg = with_search(agent.AgentConfig(batch=2, max_objects=3), num_simulations=8,
                    num_candidates=4)
  _, ps = agent.observe(two_object_scene(), cfg)
  _, ps2 = agent.observe(two_object_scene(-0.1, -0.25), cfg)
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


SHARDED = """
import sys
import numpy as np, jax
sys.path.insert(0, sys.argv[1])
from agent_toys import CFG, left_half_score, two_object_scene, with_search
from tsjax import agent, mcts, parallel
from tsjax.agent.weighted import Weighted

cfg = with_search(CFG, num_simulations=4, num_candidates=2)
starts = ((-0.2, -0.2), (-0.1, -0.25), (-0.25, -0.15))
batch = agent.stack([agent.observe(two_object_scene(*y), cfg)[1] for y in starts])
score = Weighted(lambda w, rgb, mask: left_half_score(rgb, mask) * w, np.float32(1.0))
alone = agent.make_planner("uniform_prior", score, None, cfg, mcts.SearchParams(1.0, 0.3))
swept = agent.make_planner("uniform_prior", score, None, cfg, mcts.SearchParams(
    c=np.array([0.1, 1.0, 5.0]), lam=np.array([0.0, 0.3, 1.0]),
    simulations=np.array([2, 4, 4]), candidates=np.array([1, 2, 2])))
keys = jax.random.split(jax.random.PRNGKey(5), 3)
groups = jax.random.split(jax.random.PRNGKey(6), 3)  # three key groups of one setting each
got = {}
for d in (1, 4):
  m = jax.sharding.Mesh(np.asarray(jax.devices()[:d]), (parallel.AXIS,))
  rows = agent.make_plan_fn(alone, cfg, keyed_rows=True, mesh=m)(batch, keys)
  grouped = agent.make_plan_fn(swept, cfg, settings=3, mesh=m)(batch, groups)
  psi = agent.make_batch_score(score, m)(np.zeros((3, 8, 8, 3)), np.eye(8, dtype=bool)[None]
                                         .repeat(3, 0))
  got[d] = jax.tree.map(np.asarray, (rows, grouped, psi))
assert got[4][0][0].shape == (3, 4) and got[4][0][1].visits.shape[0] == 3  # padding dropped
for a, b in zip(jax.tree.leaves(got[1]), jax.tree.leaves(got[4])):
  assert a.shape == b.shape and np.array_equal(a, b)
visits = got[4][1][1].child_visits[:, 0]  # the root's: budgets 2, 4, 4
assert visits.sum(-1).tolist() == [2, 4, 4] and (visits[0, 1:] == 0).all(), visits
print("ok")
"""


def test_plans_sharded_over_four_devices_equal_one_device():
  """The plan functions on 4 forced CPU devices, a batch of 3 trees padded to 4 (the
  padding dropped), with a ``Weighted`` scorer: the same moves, trees and scores as on one
  device; per-tree c, λ, budgets and candidates (settings, one key group each) too."""
  from tests.test_parallel import run_python
  proc = run_python(SHARDED, devices=4, args=[os.path.dirname(os.path.abspath(__file__))])
  assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-3000:]
