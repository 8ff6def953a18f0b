import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from policy_cases import CFG, GRID, SIZE, blob_scene
from tsjax import dynamics
from tsjax import validity
from tsjax.config import PolicyError
from tsjax.policy import iql, prior


@pytest.fixture(scope="module")
def actor():
  state = iql.init(jax.random.PRNGKey(0), CFG)
  return state.actor.params, state.actor.bn


_logits = jax.jit(prior.policy_logits, static_argnames=("config", "mask"))


def test_policy_logits_shape_and_masking(actor):
  params, bn = actor
  scene = blob_scene(0)
  logits = _logits(params, bn, scene, scene.poses, None, CFG)
  assert logits.shape == (3, *GRID, 2)
  valid = validity.valid_actions(scene, scene.poses, grid=GRID)
  assert not bool(valid[2].any())  # the padding slot has no action
  assert int(valid.sum()) > 10
  p = jax.nn.softmax(logits.reshape(-1)).reshape(logits.shape)
  np.testing.assert_array_equal(np.asarray(p)[~np.asarray(valid)], 0.0)
  np.testing.assert_allclose(float(p[valid].sum()), 1.0, rtol=1e-5)
  # The cached per-scene constants give the same logits.
  cache = prior.prepare(params, bn, scene, CFG)
  np.testing.assert_allclose(_logits(params, bn, scene, scene.poses, cache, CFG), logits,
                             rtol=1e-5, atol=1e-5)
  with pytest.raises(PolicyError, match="one state"):
    prior.policy_logits(params, bn, scene, scene.poses[None], None, CFG)


def test_prior_fn_is_batch_independent(actor):
  params, bn = actor
  scenes = [blob_scene(1), blob_scene(2, valid=(True, False, True))]
  batched = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *scenes)
  prior_fn = jax.jit(prior.make_prior_fn(params, bn, CFG, mask=True))
  out = prior_fn(batched, batched.poses)
  assert out.shape == (2, 3, *GRID, 2)
  for b, s in enumerate(scenes):
    one = _logits(params, bn, s, s.poses, None, CFG)
    np.testing.assert_allclose(out[b], one, rtol=1e-4, atol=1e-4)
  assert bool(jnp.all(out[1, 1] == prior.MASKED))  # padded object 1 of the second scene


def test_removed_images_hide_one_object_each():
  scenes = [blob_scene(3), blob_scene(4, valid=(True, True, True))]
  batched = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *scenes)
  removed = jax.jit(prior.removed_images, static_argnames=("grid", "use_map"))
  loop = removed(batched, batched.poses, GRID, use_map=True)
  vmapped = removed(batched, batched.poses, GRID, use_map=False)
  assert loop.shape == (2, 3, *SIZE, 3)
  np.testing.assert_allclose(loop, vmapped, atol=1e-6)
  composite = jax.jit(lambda s, v: dynamics.composite(s, s.poses, v, GRID)[0])
  for b, s in enumerate(scenes):
    for i in range(3):
      np.testing.assert_allclose(loop[b, i], composite(s, jnp.arange(3) != i), atol=1e-6)
  # Hiding the padding object of scene 0 changes nothing: its I_{-o_2} is the full scene.
  np.testing.assert_allclose(loop[0, 2], composite(scenes[0], jnp.ones(3, bool)), atol=1e-6)


def test_removed_images_locate_the_hidden_object():
  """With ``locate``, channel 3 of I_{-o_i} is o_i's own footprint where it stands, and the
  RGB channels are unchanged; a policy with the 4-channel trunk runs on it."""
  scenes = [blob_scene(5), blob_scene(6)]
  batched = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *scenes)
  removed = jax.jit(prior.removed_images, static_argnames=("grid", "use_map", "locate"))
  plain = removed(batched, batched.poses, GRID)
  for use_map in (True, False):
    four = removed(batched, batched.poses, GRID, use_map=use_map, locate=True)
    assert four.shape == (2, 3, *SIZE, 4)
    np.testing.assert_allclose(four[..., :3], plain, atol=1e-6)
    for b, s in enumerate(scenes):
      for i in range(3):
        own = dynamics.occupancy(s, s.poses, jnp.arange(3) == i, GRID)
        np.testing.assert_array_equal(np.asarray(four[b, i, ..., 3]) > 0.5, np.asarray(own))
  assert float(four[0, 0, ..., 3].sum()) > 0  # object 0 is real and visible
  cfg = dataclasses.replace(CFG, locate=True)
  state = iql.init(jax.random.PRNGKey(1), cfg)
  logits = jax.jit(prior.make_prior_fn(state.actor.params, state.actor.bn, cfg))(
      batched, batched.poses)
  assert logits.shape == (2, 3, *GRID, 2) and bool(jnp.all(jnp.isfinite(logits[:, :2])))


def test_pool_is_the_block_mean():
  x = jnp.arange(2 * 4 * 6 * 3, dtype=jnp.float32).reshape(2, 4, 6, 3)
  ref = np.asarray(x).reshape(2, 2, 2, 3, 2, 3).mean((2, 4))
  np.testing.assert_allclose(prior.pool(x, 2), ref, rtol=1e-6)
  np.testing.assert_array_equal(prior.pool(x, 1), x)
  u8 = jnp.full((4, 4, 3), 255, jnp.uint8)
  np.testing.assert_allclose(prior.pool(u8, 2), 1.0)  # uint8 comes out in [0, 1]


def test_masked_log_softmax():
  logits = jnp.asarray(np.random.default_rng(0).normal(size=(2, 3, 4, 2)), jnp.float32)
  valid = jnp.zeros(logits.shape, bool).at[0, 1].set(True).at[1, 2, 3, 1].set(True)
  lp = prior.masked_log_softmax(logits, valid)
  p = jnp.exp(lp)
  np.testing.assert_allclose(float(p.sum()), 1.0, rtol=1e-6)
  assert float(p[~valid].sum()) == 0.0
  # Relative probabilities of valid actions are the softmax over those logits only.
  ref = jax.nn.log_softmax(logits[valid])
  np.testing.assert_allclose(lp[valid], ref, rtol=1e-5)
  # Nothing valid (a terminal state): uniform, finite.
  none = prior.masked_log_softmax(logits, jnp.zeros(logits.shape, bool))
  np.testing.assert_allclose(none, -np.log(logits.size), rtol=1e-6)
