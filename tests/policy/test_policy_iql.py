import dataclasses

import jax
import numpy as np
import pytest

from policy_cases import CFG, random_batch, train_step
from tsjax import losses
from tsjax.policy import iql
from tsjax.policy.network import Network

# A large Polyak rate, so that the target's move is far above float32 rounding.
STEP_CFG = dataclasses.replace(CFG, target_rate=0.5)


def _leaves(tree) -> list[np.ndarray]:
  return [np.asarray(x, np.float64) for x in jax.tree_util.tree_leaves(tree)]


def test_train_step_lowers_the_losses_and_moves_the_target_by_polyak():
  """Twenty-five real jitted steps on one fixed batch of four transitions (one of them
  done), its images composited from random compact scenes.

  Every step moves the target to target + rate * (critic - target), with the critic after
  that step (computed here in float64 from the states). On the fixed batch the three
  networks fit it: the losses settle far below their start (measured: V 0.086 -> ~0.003,
  Q 0.19 -> ~0.011, pi 4.5 -> ~1.5 over the last five steps).
  """
  batch = jax.device_put(random_batch())
  state = iql.init(jax.random.PRNGKey(1), STEP_CFG)
  rate = STEP_CFG.target_rate
  history = []
  for _ in range(25):
    new, metrics = train_step(state, batch, STEP_CFG)
    history.append({k: float(v) for k, v in metrics.items()})
    moved = 0.0
    for got, t, o in zip(_leaves(new.target), _leaves(state.target), _leaves(new.critic[:2])):
      np.testing.assert_allclose(got, t + rate * (o - t), rtol=1e-6, atol=1e-6)
      moved = max(moved, float(np.max(np.abs(got - t), initial=0.0)))
    assert moved > 1e-4  # 100 times the tolerance: the check would see a missing step
    assert int(new.step) == int(state.step) + 1
    state = new
  assert all(np.isfinite(v) for m in history for v in m.values())
  last = lambda name: np.mean([m[name] for m in history[-5:]])
  for name in ("v_loss", "q_loss", "actor_loss"):
    assert last(name) < 0.5 * history[0][name], (name, [m[name] for m in history])
  assert last("log_prob") > history[0]["log_prob"]  # the recorded actions became likelier


@pytest.mark.slow  # compiles the whole IQL step (three ResNet-18 gradients): ~1-5 min here
def test_train_step_updates_every_network():
  batch = jax.device_put(random_batch())
  state = iql.init(jax.random.PRNGKey(1), CFG)
  new, metrics = train_step(state, batch, CFG)
  assert int(new.step) == 1
  assert all(np.isfinite(float(v)) for v in metrics.values())
  assert set(metrics) >= {"v_loss", "q_loss", "actor_loss", "awr_weight"}
  changed = lambda a, b: any(
      not np.array_equal(x, y) for x, y in zip(jax.tree_util.tree_leaves(a),
                                               jax.tree_util.tree_leaves(b)))
  assert changed(new.actor.params, state.actor.params)
  assert changed(new.critic.params, state.critic.params)
  assert changed(new.value.params, state.value.params)
  assert changed(new.actor.bn, state.actor.bn)  # train-mode BN updates running statistics
  # The target moved by exactly one Polyak step towards the new critic.
  online = Network(new.critic.params, new.critic.bn)
  expect = losses.polyak(state.target, online, CFG.target_rate)
  for x, y in zip(jax.tree_util.tree_leaves(new.target), jax.tree_util.tree_leaves(expect)):
    np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)
  # The same transitions give the same step (determinism).
  again, _ = train_step(state, batch, CFG)
  for x, y in zip(jax.tree_util.tree_leaves(new), jax.tree_util.tree_leaves(again)):
    np.testing.assert_array_equal(x, y)
