"""The tidying policy's networks (paper Fig. 5(c)): object features, action map, Q and V.

Pure functions over ``tsjax.nn.resnet``; the weights of one network are a ``Network``
(trainable parameters and batch-norm statistics). For each object o_i of a PatchScene:
  * a ResNet-18 trunk on the table image without o_i, I_{-o_i} (``prior.removed_images``
    of the PatchScene average-pooled by ``downsample``), gives a feature map of stride
    ``trunk_stride`` (the ResNet cut after the stage of that stride); a map coarser than the
    placement grid (stride 32 at 96×128 is 3×4) has the head's output resized bilinearly to
    the grid. The quick preset pools 96×128 to 48×64 and keeps the stride-4 map, exactly the
    12×16 grid;
  * a ResNet-18 encoder on its bin-0 patch P(o_i) (RGBA, resized to ``patch_size``) -> fc
    -> ``feature_dim`` (32), tanh (``object_features``);
  * the trunk map goes through a 1×1 conv to ``feature_dim`` channels (ReLU), the object
    feature is tiled over it and concatenated, and 1×1 convs give a map [Hg, Wg, R]
    (``action_map``).
All N objects run in one network batch: the action map is [N, Hg, Wg, R]
(``all_object_maps``). The actor pi_rho and the critic Q_phi are such map networks
(``init_map_network``): the actor's map holds logits, the critic's Q-values, Q(s, a) being
its map at a. V_varphi is a ResNet-18 with one output on the image of the whole scene
(``init_value_network``, ``value``).

Every apply function takes ``dtype`` (static; ``IQLConfig.dtype``), the compute dtype of the
ResNets and of the head's 1×1 convs; weights and batch-norm statistics stay float32, and
object features, action maps and V come out float32 (the head's last 1×1 conv and the
ResNets' heads are float32: ``resnet.apply``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from tsjax.config import TRUNK_STAGES, IQLConfig
from tsjax.nn import layers, resnet
from tsjax.nn.preprocess import normalise, to_unit
from tsjax.types import Array


class Network(NamedTuple):
  """The weights of one network."""

  params: dict  # trainable weights
  bn: dict  # batch-norm running statistics


def patch_input(patches: Array, size: int) -> Array:
  """Encoder input of objects: their RGBA patch resized, RGB normalised and alpha-masked.

  Args:
    patches: [..., P, P, 4] RGBA, float in [0, 1] or uint8 (the bin-0 patch: its major axis
      along the table's x axis, so the object feature does not depend on the state).
    size: side of the encoder input.

  Returns:
    [..., size, size, 4] float32.
  """
  p = to_unit(patches)
  if p.shape[-3:-1] != (size, size):
    p = jax.image.resize(p, p.shape[:-3] + (size, size, 4), "linear")
  alpha = p[..., 3:]
  return jnp.concatenate([normalise(p[..., :3]) * alpha, alpha], -1)


def init_map_network(key: Array, config: IQLConfig) -> Network:
  """Fresh actor / critic weights: trunk (stages cut at ``trunk_stride``), patch encoder,
  head. Consumes ``key``."""
  k_trunk, k_patch, k_red, k_hid, k_out = jax.random.split(key, 5)
  trunk_p, trunk_s = resnet.init(k_trunk, resnet.ResNetConfig(trunk_channels(config), 1,
                                                             config.width))
  keep = TRUNK_STAGES[config.trunk_stride]
  # resnet.features runs the stem and whatever stages the tree holds.
  trunk_p = {"stem": trunk_p["stem"], "stages": trunk_p["stages"][:keep]}
  trunk_s = {"stem": trunk_s["stem"], "stages": trunk_s["stages"][:keep]}
  patch_p, patch_s = resnet.init(
      k_patch, resnet.ResNetConfig(4, config.feature_dim, config.width))
  channels = config.width * resnet.MULTIPLIERS[keep - 1]
  d = config.feature_dim
  params = {"trunk": trunk_p, "patch": patch_p,
            "reduce": layers.dense_init(k_red, channels, d),
            "hidden": layers.dense_init(k_hid, 2 * d, config.hidden),
            "out": layers.dense_init(k_out, config.hidden, config.num_bins)}
  return Network(params, {"trunk": trunk_s, "patch": patch_s})


def trunk_channels(config: IQLConfig) -> int:
  """Channels of the map trunk's input: RGB of I_{-o_i}, and o_i's footprint if ``locate``."""
  return 4 if config.locate else 3


def trunk_input(images: Array) -> Array:
  """[..., 3 or 4] uint8 or [0, 1] images -> the trunk's input: RGB ImageNet-normalised,
  a 4th (footprint) channel kept in [0, 1]."""
  x = to_unit(images)
  rgb = normalise(x[..., :3])
  return rgb if x.shape[-1] == 3 else jnp.concatenate([rgb, x[..., 3:]], -1)


def init_value_network(key: Array, config: IQLConfig) -> Network:
  """Fresh V weights: a ResNet-18 (all stages) with one output. Consumes ``key``."""
  return Network(*resnet.init(key, resnet.ResNetConfig(3, 1, config.width)))


def object_features(params: dict, bn: dict, patches: Array, train: bool,
                    dtype: str = "float32"):
  """F(P(o)): the patch encoder, ResNet-18 -> fc -> tanh.

  Args:
    params, bn: a map network's (``init_map_network``).
    patches: [B, p, p, 4] from ``patch_input``.
    train: batch statistics (True) or running statistics (False).
    dtype: the encoder's compute dtype (static).

  Returns:
    (features [B, D] float32 in (-1, 1), new patch-encoder BN statistics).
  """
  out, new_bn = resnet.apply(params["patch"], bn["patch"], patches, train, dtype)
  return jnp.tanh(out), new_bn


def action_map(params: dict, bn: dict, images: Array, features: Array,
               grid: tuple[int, int], train: bool, dtype: str = "float32"):
  """The fully convolutional head over the trunk on I_{-o}: one map per (image, object).

  Args:
    params, bn: a map network's.
    images: [B, H, W_, 3 or 4] float32 in [0, 1] (or uint8), the table without the object
      (and the object's own footprint, ``IQLConfig.locate``).
    features: [B, D] the object's feature (``object_features``).
    grid: (Hg, Wg) of the output, static.
    train: batch statistics (True) or running statistics (False).
    dtype: compute dtype of the trunk and the hidden 1×1 convs (static); the last 1×1 conv
      and the map are float32.

  Returns:
    (map [B, Hg, Wg, R] float32, new trunk BN statistics).
  """
  fmap, new_bn = resnet.features(params["trunk"], bn["trunk"], trunk_input(images), train,
                                 dtype)
  f = layers.relu(layers.dense(params["reduce"], fmap))  # [B, h, w, D]
  z = jnp.broadcast_to(layers.cast(features, f.dtype)[:, None, None, :],
                       f.shape[:3] + features.shape[-1:])
  y = layers.relu(layers.dense(params["hidden"], jnp.concatenate([f, z], -1)))
  out = layers.dense(params["out"], layers.cast(y, jnp.float32))  # [B, h, w, R]
  if out.shape[1:3] != tuple(grid):
    out = jax.image.resize(out, (out.shape[0], *grid, out.shape[-1]), "linear")
  return out, new_bn


def all_object_maps(params: dict, bn: dict, images: Array, patches: Array,
                    grid: tuple[int, int], train: bool, features: Array | None = None,
                    dtype: str = "float32"):
  """Maps of every object of every state, the N objects folded into the batch.

  Args:
    images: [B, N, H, W_, 3 or 4] I_{-o_i} per object (``removed_images``).
    patches: [B, N, p, p, 4] encoder inputs (unused when ``features`` is given).
    features: optional [B, N, D] precomputed object features.
    dtype: the networks' compute dtype (static).

  Returns:
    (maps [B, N, Hg, Wg, R] float32, new BN statistics of the map network).
  """
  b, n = images.shape[:2]
  new_bn = dict(bn)
  if features is None:
    features, new_bn["patch"] = object_features(
        params, bn, patches.reshape(b * n, *patches.shape[2:]), train, dtype)
  else:
    features = features.reshape(b * n, -1)
  maps, new_bn["trunk"] = action_map(params, bn, images.reshape(b * n, *images.shape[2:]),
                                     features, grid, train, dtype)
  return maps.reshape(b, n, *maps.shape[1:]), new_bn


def value(params: dict, bn: dict, images: Array, train: bool, dtype: str = "float32"):
  """V(s): [B, H, W_, 3] scene images -> ([B] float32, new BN statistics), the ResNet
  computing in ``dtype`` (static)."""
  out, new_bn = resnet.apply(params, bn, normalise(to_unit(images)), train, dtype)
  return out[:, 0], new_bn
