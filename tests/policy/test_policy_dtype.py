"""The policy's compute dtype (``IQLConfig.dtype``): a bf16 IQL step computes in bf16 and
keeps every parameter, optimiser moment and BN statistic float32; the planner's prior
computes in the configured dtype. Traced only (``jax.eval_shape``, ``make_jaxpr``): the
numbers of the bf16 networks are checked in test_network.py and tests/nn."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from policy_cases import CFG, blob_scene, random_batch
from tsjax.policy import iql, prior
from tsjax.policy.train import config_from_dict

BF16 = dataclasses.replace(CFG, dtype="bfloat16")


def _dtypes(tree):
  return [np.dtype(a.dtype) for a in jax.tree_util.tree_leaves(tree)]


def test_bfloat16_iql_step_keeps_the_float32_state():
  batch = jax.device_put(random_batch(b=BF16.batch))
  state = jax.eval_shape(lambda: iql.init(jax.random.PRNGKey(0), BF16))
  step = lambda s, cfg: iql.train_step(s, batch, cfg)
  new, metrics = jax.eval_shape(lambda s: step(s, BF16), state)
  assert jax.tree_util.tree_structure(new) == jax.tree_util.tree_structure(state)
  assert _dtypes(new) == _dtypes(state)
  floats = {d for d in _dtypes(new) if np.issubdtype(d, np.floating)}
  assert floats == {np.dtype(np.float32)}  # weights, Adam moments, BN statistics
  assert set(_dtypes(metrics)) == {np.dtype(np.float32)}
  assert "bf16[" in str(jax.make_jaxpr(lambda s: step(s, BF16))(state))
  assert "bf16[" not in str(jax.make_jaxpr(lambda s: step(s, CFG))(state))


def test_prior_computes_in_the_configured_dtype():
  scenes = jax.tree_util.tree_map(lambda *x: jnp.stack(x), blob_scene(0), blob_scene(1))
  net = jax.eval_shape(lambda: iql.init(jax.random.PRNGKey(0), BF16)).actor
  for cfg, bf16 in ((BF16, True), (CFG, False)):
    fn = lambda p, b, s, q: prior.make_prior_fn(p, b, cfg)(s, q)
    args = (net.params, net.bn, scenes, scenes.poses)
    out = jax.eval_shape(fn, *args)
    assert out.dtype == jnp.float32 and out.shape == (2, 3, *cfg.grid, cfg.num_bins)
    assert ("bf16[" in str(jax.make_jaxpr(fn)(*args))) == bf16


def test_a_saved_config_without_dtype_is_float32():
  saved = dataclasses.asdict(BF16)
  assert config_from_dict(saved) == BF16
  del saved["dtype"]
  assert config_from_dict(saved).dtype == "float32"
