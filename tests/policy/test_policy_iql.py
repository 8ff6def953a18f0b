import jax
import jax.numpy as jnp
import numpy as np
import pytest

from policy_cases import CFG, random_data, train_step
from tsjax import losses
from tsjax.policy import data as data_lib
from tsjax.policy import iql
from tsjax.policy.network import Network


@pytest.mark.slow  # compiles the whole IQL step (three ResNet-18 gradients): ~1-5 min here
def test_train_step_updates_every_network():
  data = random_data()
  state = iql.init(jax.random.PRNGKey(1), CFG)
  idx = jnp.asarray(data_lib.batch_indices(CFG.seed, 0, CFG.batch, data.action.shape[0]))
  new, metrics = train_step(state, jax.device_put(data), idx, CFG)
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
  again, _ = train_step(state, jax.device_put(data), idx, CFG)
  for x, y in zip(jax.tree_util.tree_leaves(new), jax.tree_util.tree_leaves(again)):
    np.testing.assert_array_equal(x, y)
