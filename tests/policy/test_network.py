import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from policy_cases import CFG, GRID
from tsjax.config import TRUNK_STAGES
from tsjax.policy import network


def test_patch_input_normalises_rgb_and_masks_it_by_alpha():
  p = np.zeros((2, 4, 4, 4), np.uint8)
  p[:, ..., :3] = (255, 0, 51)  # RGB (1, 0, 0.2)
  p[0, ..., 3] = 255  # opaque
  x = np.asarray(network.patch_input(jnp.asarray(p), 4))
  # (rgb - ImageNet mean) / ImageNet std: (1 - 0.485) / 0.229, -0.456 / 0.224, -0.206 / 0.225.
  np.testing.assert_allclose(x[0, ..., :3], np.broadcast_to([2.2489083, -2.0357143, -0.9155556],
                                                            (4, 4, 3)), rtol=1e-5)
  np.testing.assert_array_equal(x[0, ..., 3], 1.0)
  np.testing.assert_array_equal(x[1], 0.0)  # transparent: nothing of the object is seen
  assert network.patch_input(jnp.asarray(p), 8).shape == (2, 8, 8, 4)


@pytest.mark.parametrize("stride", sorted(TRUNK_STAGES))
def test_map_network_keeps_the_stages_of_its_trunk_stride(stride):
  for locate in (False, True):
    cfg = dataclasses.replace(CFG, trunk_stride=stride, locate=locate)
    net = network.init_map_network(jax.random.PRNGKey(0), cfg)
    assert len(net.params["trunk"]["stages"]) == TRUNK_STAGES[stride]
    assert network.trunk_channels(cfg) == (4 if locate else 3)


def test_action_maps_are_per_object_and_resized_to_the_grid():
  """A stride-32 trunk on 24×32 images gives a 1×1 map, resized to the 6×8 grid."""
  cfg = dataclasses.replace(CFG, trunk_stride=32)
  net = network.init_map_network(jax.random.PRNGKey(0), cfg)
  rng = np.random.default_rng(0)
  images = jnp.asarray(rng.uniform(size=(2, 3, 24, 32, 3)), jnp.float32)
  patches = network.patch_input(jnp.asarray(rng.uniform(size=(2, 3, 16, 16, 4)), jnp.float32),
                                cfg.patch_size)
  maps_fn = jax.jit(network.all_object_maps, static_argnames=("grid", "train"))
  maps, _ = maps_fn(net.params, net.bn, images, patches, GRID, False)
  assert maps.shape == (2, 3, *GRID, cfg.num_bins)
  feats, _ = jax.jit(network.object_features, static_argnames="train")(
      net.params, net.bn, patches.reshape(6, 16, 16, 4), False)
  assert feats.shape == (6, cfg.feature_dim) and bool(jnp.all(jnp.abs(feats) < 1))
  given, _ = maps_fn(net.params, net.bn, images, patches, GRID, False, feats.reshape(2, 3, -1))
  np.testing.assert_allclose(given, maps, rtol=1e-5, atol=1e-5)
  # Running statistics: one object's map does not depend on the rest of the batch.
  alone, _ = maps_fn(net.params, net.bn, images[1:, 2:], patches[1:, 2:], GRID, False)
  np.testing.assert_allclose(alone[0, 0], maps[1, 2], rtol=1e-4, atol=1e-5)


def test_value_is_one_scalar_per_scene_of_uint8_or_unit_images():
  net = network.init_value_network(jax.random.PRNGKey(0), CFG)
  images = np.random.default_rng(1).integers(0, 256, (3, 24, 32, 3), np.uint8)
  value = jax.jit(network.value, static_argnames="train")
  v, bn = value(net.params, net.bn, jnp.asarray(images), False)
  assert v.shape == (3,)
  for new, old in zip(jax.tree_util.tree_leaves(bn), jax.tree_util.tree_leaves(net.bn)):
    np.testing.assert_array_equal(new, old)  # running statistics are read, not updated
  unit, _ = value(net.params, net.bn, jnp.asarray(images / 255.0, jnp.float32), False)
  np.testing.assert_allclose(unit, v, rtol=1e-5, atol=1e-6)


def test_bfloat16_maps_are_float32_and_close_to_float32():
  """The actor's maps of the same weights computing in bf16, with batch statistics (6
  images, whose stride-4 trunk map has 48 pixels each): float32 maps and statistics within
  a few percent of the float32 ones. (V is ``resnet.apply``, checked in tests/nn.)"""
  net = network.init_map_network(jax.random.PRNGKey(0), CFG)
  rng = np.random.default_rng(0)
  images = jnp.asarray(rng.uniform(size=(2, 3, 24, 32, 3)), jnp.float32)
  patches = network.patch_input(jnp.asarray(rng.uniform(size=(2, 3, 16, 16, 4)), jnp.float32),
                                CFG.patch_size)
  maps_fn = jax.jit(network.all_object_maps, static_argnames=("grid", "train", "dtype"))
  want, want_bn = maps_fn(net.params, net.bn, images, patches, GRID, True)
  got, got_bn = maps_fn(net.params, net.bn, images, patches, GRID, True, dtype="bfloat16")
  assert got.dtype == jnp.float32 and not np.array_equal(got, want)
  np.testing.assert_allclose(got, want, atol=0.05 * float(np.abs(want).max()))
  for a, b in zip(jax.tree_util.tree_leaves(got_bn), jax.tree_util.tree_leaves(want_bn)):
    assert a.dtype == jnp.float32
    np.testing.assert_allclose(a, b, atol=0.05 * float(np.abs(b).max()))
