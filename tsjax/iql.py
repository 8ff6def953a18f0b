"""The tidying policy pi_rho, trained offline by implicit Q-learning (paper §V-A, Fig. 5(c)).

Networks (pure functions over ``tsjax.nn.resnet``). For each object o_i of a PatchScene:
  * a ResNet-18 trunk on the table image without o_i, I_{-o_i} (``dynamics.paint`` of the
    PatchScene average-pooled by ``downsample``, o_i hidden), gives a feature map of
    stride ``trunk_stride`` (the ResNet cut after the stage of that stride); a map coarser than
    the placement grid (stride 32 at 96×128 is 3×4) has the head's output resized
    bilinearly to the grid. The quick preset pools 96×128 to 48×64 and keeps the stride-4
    map, exactly the 12×16 grid;
  * a ResNet-18 encoder on its bin-0 patch P(o_i) (RGBA, resized to ``patch_size``) -> fc
    -> ``feature_dim`` (32), tanh;
  * the trunk map goes through a 1×1 conv to ``feature_dim`` channels (ReLU), the object
    feature is tiled over it and concatenated, and 1×1 convs give a map [Hg, Wg, R].
All N objects run in one network batch: the action map is [N, Hg, Wg, R]. The actor's map
holds logits (a log-softmax over the whole action space, invalid actions masked); the critic
Q has the same form, Q(s, a) being its map at a; V is a ResNet-18 with one output on the
image of the whole scene.

Training (eqs. 5-7, ``tsjax.losses``): transitions s_t -> s_{t+1} of the TTU trajectories
(``store.transitions``) with the recorded action (object, row, col, bin) and the sparse reward
r = 1 when s_{t+1} is the tidy frame (done). One step, in the order of Kostrikov et al.'s
reference: V by expectile regression on the target critic, pi by advantage-weighted
regression with the new V, Q by TD on the new V(s'), then a Polyak step of the target.

Every state of the dataset is observed once (``prepare_data``: ``perception.observe``, then
the I_{-o_i} images and patches cached as uint8 arrays), so a training step only gathers
and runs networks.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import dynamics, losses, perception
from tsjax import validity as validity_lib  # ``validity`` names prepare_data's flag
from tsjax.nn import checkpoint, layers, optim, resnet
from tsjax import camera
from tsjax.scorer import IMAGENET_MEAN, IMAGENET_STD
from tsjax.types import Array, PatchScene

__all__ = [
    "IQLConfig", "IQLState", "Network", "OfflineData", "PolicyCache", "PolicyError", "MASKED",
    "quick", "paper", "tiny", "init", "policy_logits", "batch_logits", "make_prior_fn",
    "prepare", "removed_images", "pool_scene", "masked_log_softmax", "update_v",
    "update_actor", "update_q", "train_step", "prepare_data", "fit", "evaluate_policy",
    "placement_metrics", "train_policy", "load_policy", "save_state", "load_state",
]

MASKED = -1e30  # logit of an invalid action: probability exactly 0, no NaN if all are
STAGES = {4: 1, 8: 2, 16: 3, 32: 4}  # trunk stride -> ResNet-18 stages kept
CPU_IMAGES = 64  # images per network call at inference on CPU (see ``batch_logits``)
CHECKPOINT = "policy.ckpt"


class PolicyError(ValueError):
  """Bad policy input: a config value, a dataset that does not fit, a checkpoint mismatch."""


@dataclasses.dataclass(frozen=True)
class IQLConfig:
  """Implicit Q-learning for the tidying policy; defaults are the published values.

  gamma, tau, beta, target_rate are IQL's (paper §V-A: tau = 0.7, beta = 3); Adam(W) at
  lr 1e-4 with weight decay 1e-5; ResNet-18 trunks of width 64 as in the paper.
  """

  gamma: float = 0.9  # discount of eq. 6
  tau: float = 0.7  # expectile of eq. 5
  beta: float = 3.0  # inverse temperature of eq. 7
  target_rate: float = 0.005  # Polyak step of the target critic
  lr: float = 1e-4  # AdamW learning rate (peak of the schedule)
  weight_decay: float = 1e-5
  schedule: str = "constant"  # "constant" or "warmup_cosine" (decays to 0 at ``steps``)
  warmup: int = 0  # warmup_cosine: warm-up steps
  batch: int = 16  # transitions per step
  steps: int = 20000
  width: int = 64  # ResNet-18 base width (stage widths width * [1, 2, 4, 8])
  downsample: int = 1  # trunk and V see the images average-pooled by this factor
  trunk_stride: int = 8  # of the trunk's map on its input: 4, 8, 16 or 32 (stages 1..4)
  patch_size: int = 32  # side the bin-0 object patch is resized to for its encoder
  feature_dim: int = 32  # object feature and reduced trunk channels (paper: 32)
  hidden: int = 64  # channels of the hidden 1×1 conv of the head
  locate: bool = False  # a 4th trunk channel: o_i's own footprint where it stands now (not
  #                       in the paper, whose I_{-o_i} hides where the object is)
  grid: tuple[int, int] = camera.DEFAULT_GRID  # (Hg, Wg)
  num_bins: int = 2  # R rotation bins
  seed: int = 0
  checkpoint_every: int = 200  # steps between checkpoints
  eval_batch: int = 16  # states per evaluation call

  def __post_init__(self):
    def check(ok, msg):
      if not ok:
        raise PolicyError(f"IQLConfig.{msg}")
    check(0.0 <= self.gamma <= 1.0, f"gamma: expected in [0, 1], got {self.gamma!r}")
    check(0.0 <= self.tau <= 1.0, f"tau: expected in [0, 1], got {self.tau!r}")
    check(self.beta >= 0.0, f"beta: expected >= 0, got {self.beta!r}")
    check(0.0 < self.target_rate <= 1.0,
          f"target_rate: expected in (0, 1], got {self.target_rate!r}")
    check(self.lr > 0.0, f"lr: expected > 0, got {self.lr!r}")
    check(self.schedule in ("constant", "warmup_cosine"),
          f"schedule: expected 'constant' or 'warmup_cosine', got {self.schedule!r}")
    check(self.schedule == "constant" or 0 <= self.warmup < self.steps,
          f"warmup: expected 0 <= warmup < steps, got {self.warmup!r}")
    check(self.batch > 0 and self.steps >= 0, "batch / steps: expected batch > 0, steps >= 0")
    check(self.width > 0, f"width: expected > 0, got {self.width!r}")
    check(self.trunk_stride in STAGES,
          f"trunk_stride: expected one of {sorted(STAGES)}, got {self.trunk_stride!r}")
    check(self.downsample >= 1, f"downsample: expected >= 1, got {self.downsample!r}")
    check(self.patch_size >= 8, f"patch_size: expected >= 8, got {self.patch_size!r}")
    check(len(self.grid) == 2 and min(self.grid) > 0, f"grid: bad value {self.grid!r}")
    check(self.num_bins >= 1, f"num_bins: expected >= 1, got {self.num_bins!r}")
    check(self.checkpoint_every > 0 and self.eval_batch > 0,
          "checkpoint_every / eval_batch: expected > 0")


def quick() -> IQLConfig:
  """The quick preset: the policy stage in <= ~12 min on 2 CPU cores (data caching included).

  Width-16 ResNet-18s; the trunk and V see the 96×128 images pooled to 48×64 and the trunk
  stops after stage 1, whose stride-4 map is the 12×16 grid: the receptive field in table
  pixels of the full image's stride-8 map at half the cost per step, and as accurate
  (measured: top5 0.117 vs 0.094 after 200 steps; the stride-32 map upsampled: see the
  issue's note). A larger, warm-up-cosine learning rate than the published 1e-4, which is
  too slow for ~1k steps; batch 8 (as good as 16 per step here, at half the cost).
  1,600 steps: about one pass over the quick dataset's transitions. ``locate``: with the
  object's own footprint as a 4th trunk channel, val top5 0.221 and object_top1 0.301
  against 0.195 and 0.276 without (chance 0.019 and 0.242; 2,264 val transitions).
  """
  return IQLConfig(width=16, downsample=2, trunk_stride=4, batch=8, steps=1600, lr=1e-3,
                   schedule="warmup_cosine", warmup=80, checkpoint_every=100, locate=True)


def paper() -> IQLConfig:
  """The published scale: ResNet-18s of width 64 on the full image, stride-32 trunk (12×15
  at 360×480, resized to the grid), Adam(W) 1e-4."""
  return IQLConfig(width=64, downsample=1, trunk_stride=32, batch=16, steps=50000,
                   checkpoint_every=1000)


def tiny() -> IQLConfig:
  """Tests and CI: width 8, a handful of steps."""
  return IQLConfig(width=8, downsample=2, trunk_stride=4, batch=4, steps=4, lr=1e-3,
                   checkpoint_every=2, eval_batch=4)


# ================================================================================ networks


class Network(NamedTuple):
  params: dict  # trainable weights
  bn: dict  # batch-norm running statistics


class TrainState(NamedTuple):
  params: dict
  bn: dict
  opt: Any  # optimiser state (optim.AdamState)


class IQLState(NamedTuple):
  actor: TrainState  # pi_rho: action-map network, logits
  critic: TrainState  # Q_phi: action-map network, Q-values
  target: Network  # Q_phi-hat: Polyak average of the critic (params and BN statistics)
  value: TrainState  # V_varphi: scalar network on the scene image
  step: Array  # [] int32 training steps taken


def _to_unit(x: Array) -> Array:
  """uint8 [0, 255] or float [0, 1] -> float32 [0, 1]."""
  return x.astype(jnp.float32) / 255.0 if x.dtype == jnp.uint8 else x.astype(jnp.float32)


def _normalise(rgb01: Array) -> Array:
  return (rgb01 - jnp.asarray(IMAGENET_MEAN)) / jnp.asarray(IMAGENET_STD)


def pool(images: Array, factor: int) -> Array:
  """[..., H, W_, C] -> [..., H / factor, W_ / factor, C]: the mean of factor×factor blocks
  (a bilinear resize where ``factor`` does not divide the image).

  The mean is a sum of factor² strided slices: on CPU ~20× faster than a reshape-mean.
  uint8 images come out as float32 in [0, 1].
  """
  x = _to_unit(images)
  if factor == 1:
    return x
  *lead, h, w, c = images.shape
  if h % factor or w % factor:
    return jax.image.resize(x, (*lead, h // factor, w // factor, c), "linear")
  total = sum(x[..., i::factor, j::factor, :] for i in range(factor) for j in range(factor))
  return total * (1.0 / factor ** 2)


def pool_scene(scene: PatchScene, factor: int) -> PatchScene:
  """The PatchScene at 1/factor resolution: background and patches ``pool``-ed.

  Its composites are the policy's input images: pasting the pooled patches at the cell
  centres of the pooled image (and the observed ones at their origins / factor) costs
  1/factor² of pasting at full size and then pooling, and differs from that by at most
  half a pooled pixel of placement. Any batch shape.
  """
  if factor == 1:
    return scene
  small = scene._replace(background=pool(scene.background, factor),
                         patches=pool(scene.patches, factor))
  if scene.observed is None:
    return small
  return small._replace(observed=pool(scene.observed, factor),
                        origin=jnp.floor_divide(scene.origin, factor))


def patch_input(patches: Array, size: int) -> Array:
  """Encoder input of objects: their RGBA patch resized, RGB normalised and alpha-masked.

  Args:
    patches: [..., P, P, 4] RGBA, float in [0, 1] or uint8 (the bin-0 patch: its major axis
      along the table's x axis, so the object feature does not depend on the state).
    size: side of the encoder input.

  Returns:
    [..., size, size, 4] float32.
  """
  p = _to_unit(patches)
  if p.shape[-3:-1] != (size, size):
    p = jax.image.resize(p, p.shape[:-3] + (size, size, 4), "linear")
  alpha = p[..., 3:]
  return jnp.concatenate([_normalise(p[..., :3]) * alpha, alpha], -1)


def init_map_network(key: Array, config: IQLConfig) -> Network:
  """Fresh actor / critic weights: trunk (stages cut at ``trunk_stride``), patch encoder,
  head. Consumes ``key``."""
  k_trunk, k_patch, k_red, k_hid, k_out = jax.random.split(key, 5)
  trunk_p, trunk_s = resnet.init(k_trunk, resnet.ResNetConfig(trunk_channels(config), 1,
                                                             config.width))
  keep = STAGES[config.trunk_stride]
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
  x = _to_unit(images)
  rgb = _normalise(x[..., :3])
  return rgb if x.shape[-1] == 3 else jnp.concatenate([rgb, x[..., 3:]], -1)


def init_value_network(key: Array, config: IQLConfig) -> Network:
  """Fresh V weights: a ResNet-18 (all stages) with one output. Consumes ``key``."""
  return Network(*resnet.init(key, resnet.ResNetConfig(3, 1, config.width)))


def object_features(params: dict, bn: dict, patches: Array, train: bool):
  """F(P(o)): the patch encoder, ResNet-18 -> fc -> tanh.

  Args:
    params, bn: a map network's (``init_map_network``).
    patches: [B, p, p, 4] from ``patch_input``.
    train: batch statistics (True) or running statistics (False).

  Returns:
    (features [B, D] in (-1, 1), new patch-encoder BN statistics).
  """
  out, new_bn = resnet.apply(params["patch"], bn["patch"], patches, train)
  return jnp.tanh(out), new_bn


def action_map(params: dict, bn: dict, images: Array, features: Array,
               grid: tuple[int, int], train: bool):
  """The fully convolutional head over the trunk on I_{-o}: one map per (image, object).

  Args:
    params, bn: a map network's.
    images: [B, H, W_, 3 or 4] float32 in [0, 1] (or uint8), the table without the object
      (and the object's own footprint, ``IQLConfig.locate``).
    features: [B, D] the object's feature (``object_features``).
    grid: (Hg, Wg) of the output, static.
    train: batch statistics (True) or running statistics (False).

  Returns:
    (map [B, Hg, Wg, R], new trunk BN statistics).
  """
  fmap, new_bn = resnet.features(params["trunk"], bn["trunk"], trunk_input(images), train)
  f = layers.relu(layers.dense(params["reduce"], fmap))  # [B, h, w, D]
  z = jnp.broadcast_to(features[:, None, None, :], f.shape[:3] + features.shape[-1:])
  y = layers.relu(layers.dense(params["hidden"], jnp.concatenate([f, z], -1)))
  out = layers.dense(params["out"], y)  # [B, h, w, R]
  if out.shape[1:3] != tuple(grid):
    out = jax.image.resize(out, (out.shape[0], *grid, out.shape[-1]), "linear")
  return out, new_bn


def all_object_maps(params: dict, bn: dict, images: Array, patches: Array,
                    grid: tuple[int, int], train: bool, features: Array | None = None):
  """Maps of every object of every state, the N objects folded into the batch.

  Args:
    images: [B, N, H, W_, 3 or 4] I_{-o_i} per object (``removed_images``).
    patches: [B, N, p, p, 4] encoder inputs (unused when ``features`` is given).
    features: optional [B, N, D] precomputed object features.

  Returns:
    (maps [B, N, Hg, Wg, R], new BN statistics of the map network).
  """
  b, n = images.shape[:2]
  new_bn = dict(bn)
  if features is None:
    features, new_bn["patch"] = object_features(
        params, bn, patches.reshape(b * n, *patches.shape[2:]), train)
  else:
    features = features.reshape(b * n, -1)
  maps, new_bn["trunk"] = action_map(params, bn, images.reshape(b * n, *images.shape[2:]),
                                     features, grid, train)
  return maps.reshape(b, n, *maps.shape[1:]), new_bn


def value(params: dict, bn: dict, images: Array, train: bool):
  """V(s): [B, H, W_, 3] scene images -> ([B], new BN statistics)."""
  out, new_bn = resnet.apply(params, bn, _normalise(_to_unit(images)), train)
  return out[:, 0], new_bn


def masked_log_softmax(logits: Array, valid: Array) -> Array:
  """log pi over the whole action space (all objects, cells, bins) with invalid actions at
  probability 0.

  Args:
    logits: [..., N, Hg, Wg, R].
    valid: [..., N, Hg, Wg, R] bool.

  Returns:
    [..., N, Hg, Wg, R] log-probabilities (about MASKED where invalid; uniform over the
    whole space if nothing is valid).
  """
  shape = logits.shape
  flat = jnp.where(valid, logits, MASKED).reshape(*shape[:-4], -1)
  return jax.nn.log_softmax(flat, -1).reshape(shape)


# =============================================================== the policy on PatchScenes


class PolicyCache(NamedTuple):
  """What a policy evaluation needs of a PatchScene that no move changes (compute once)."""

  features: Array  # [N, D] object features F(P(o_i)), eval-mode BN
  footprints: Any  # validity.Footprints of the scene (validity masks), or None


def prepare(params: dict, bn: dict, scene: PatchScene, config: IQLConfig = IQLConfig(),
            footprints: bool = True) -> PolicyCache:
  """The per-scene constants of ``policy_logits`` for ONE PatchScene.

  Args:
    params, bn: the actor.
    scene: one PatchScene.
    config: the policy's config (static).
    footprints: also the scene's footprint tables (only a masked evaluation needs them).
  """
  feats, _ = object_features(params, bn, patch_input(scene.patches[:, 0], config.patch_size),
                             False)
  return PolicyCache(feats, validity_lib.footprints(scene, config.grid) if footprints else None)


def removed_images(scenes: PatchScene, poses: Array,
                   grid: tuple[int, int] = camera.DEFAULT_GRID,
                   use_map: bool | None = None, locate: bool = False) -> Array:
  """I_{-o_i} of a batch of states: [B, N, H, W_, 3] float32, the composite of state b with
  object i hidden, for every i (with ``locate``, [B, N, H, W_, 4]: a 4th channel, 1 on
  object i's own footprint where it stands in the state).

  Args:
    scenes: PatchScenes with a leading batch axis B.
    poses: [B, N, 3] int32.
    grid: (Hg, Wg), static.
    use_map: paint the B·N images one after another (``lax.map`` over states, a
      ``fori_loop`` over objects: in-place pastes, the fast way on CPU, see
      ``dynamics.paint_batch``) rather than as a vmap (scatters, ~2× slower there); None
      picks it on CPU.
    locate: add the footprint channel (``IQLConfig.locate``).
  """
  b, n = poses.shape[:2]
  lay = jax.vmap(dynamics.layers)(scenes)
  shown = ~jnp.eye(n, dtype=bool)  # row i: every object but i
  c = 4 if locate else 3

  def one_image(l, q, i):
    rgb = dynamics.paint(l, q, shown[i], grid)[0]
    if not locate:
      return rgb
    own = dynamics.footprint(l, q, i, grid)
    return jnp.concatenate([rgb, own[..., None].astype(rgb.dtype)], -1)

  if use_map is None:
    use_map = jax.default_backend() == "cpu"
  if not use_map:
    one = lambda l, q: jax.vmap(lambda i: one_image(l, q, i))(jnp.arange(n))
    return jax.vmap(one)(lay, poses)
  h, w = scenes.background.shape[1:3]

  def one_state(x):  # the N images of one state, painted one after another in place
    l, q = x
    body = lambda i, out: out.at[i].set(one_image(l, q, i))
    return jax.lax.fori_loop(0, n, body, jnp.zeros((n, h, w, c), jnp.float32))

  return jax.lax.map(one_state, (lay, poses))


def _maps(params: dict, bn: dict, scenes: PatchScene, poses: Array, features: Array | None,
          config: IQLConfig) -> Array:
  """[B, N, Hg, Wg, R] actor maps of B states in one network batch of B·N (eval-mode BN)."""
  images = removed_images(pool_scene(scenes, config.downsample), poses, config.grid,
                          locate=config.locate)
  patches = patch_input(scenes.patches[:, :, 0], config.patch_size)
  return all_object_maps(params, bn, images, patches, config.grid, False, features)[0]


def batch_logits(params: dict, bn: dict, scenes: PatchScene, poses: Array,
                 features: Array | None = None, config: IQLConfig = IQLConfig(),
                 valid: Array | None = None, chunk: int | None = None) -> Array:
  """Policy logits of a batch of states (paper Fig. 5(c)); the N objects of the states run
  as one network batch.

  Args:
    params, bn: the actor (eval-mode BN).
    scenes: PatchScenes with a leading batch axis B.
    poses: [B, N, 3] int32.
    features: optional [B, N, D] object features (``prepare``), else computed here.
    config: the policy's config (static).
    valid: optional [B, N, Hg, Wg, R] bool mask; None masks only the padding objects.
    chunk: states per network call, evaluated one chunk after another (``lax.map``);
      None: ``CPU_CHUNK`` on CPU, where a narrow ResNet's throughput peaks at ~64 images
      a call (cache-resident activations: 1.8× batch 512 at width 16), else all at once.

  Returns:
    [B, N, Hg, Wg, R] logits, MASKED where not valid.
  """
  if poses.ndim != 3:
    raise PolicyError(f"batch_logits: poses must be [B, N, 3], got {poses.shape}")
  b, n = poses.shape[:2]
  if chunk is None:
    chunk = max(1, CPU_IMAGES // n) if jax.default_backend() == "cpu" else b
  if b <= chunk:
    maps = _maps(params, bn, scenes, poses, features, config)
  else:
    k = -(-b // chunk)
    fill = lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], k * chunk - b, 0)]).reshape(
        k, chunk, *x.shape[1:])
    xs = jax.tree_util.tree_map(fill, (scenes, poses, features))
    maps = jax.lax.map(lambda x: _maps(params, bn, *x, config), xs)
    maps = maps.reshape(k * chunk, *maps.shape[2:])[:b]
  if valid is None:
    valid = jnp.broadcast_to(scenes.valid[:, :, None, None, None], maps.shape)
  return jnp.where(valid, maps, MASKED)


def policy_logits(params: dict, bn: dict, scene: PatchScene, poses: Array,
                  cache: PolicyCache | None = None, config: IQLConfig = IQLConfig(),
                  mask: bool = True) -> Array:
  """Policy logits of ONE state (paper Fig. 5(c)); vmap for a batch.

  Args:
    params, bn: the actor (``IQLState.actor``'s weights and BN statistics; eval-mode BN).
    scene: one PatchScene.
    poses: [N, 3] int32 state.
    cache: ``prepare(params, bn, scene, config)`` if already computed: the object features
      (and footprints) never change during a search, so compute them once per root.
    config: the policy's config (static: grid, patch size, pooling).
    mask: MASKED where ``validity.valid_actions`` is False, so a softmax over the flattened
      map is zero there and sums to 1 over the valid actions; False masks only the padding
      objects (for a caller that masks with its own footprints, like ``tsjax.mcts``).

  Returns:
    [N, Hg, Wg, R] logits.
  """
  if poses.ndim != 2:
    raise PolicyError(f"policy_logits: poses must be [N, 3] (one state), got {poses.shape}")
  if cache is None:
    cache = prepare(params, bn, scene, config, footprints=mask)
  valid = None
  if mask:
    valid = validity_lib.valid_actions(scene, poses, cache.footprints, config.grid)[None]
  one = jax.tree_util.tree_map(lambda x: x[None], scene)
  return batch_logits(params, bn, one, poses[None], cache.features[None], config, valid)[0]


def make_prior_fn(params: dict, bn: dict, config: IQLConfig = IQLConfig(), mask: bool = False
                  ) -> Callable[[PatchScene, Array], Array]:
  """The search's ``prior_fn(scenes, poses [B, N, 3]) -> logits [B, N, Hg, Wg, R]`` over a
  batched PatchScene (leading axis B on every field).

  ``tsjax.mcts.search`` masks invalid actions itself with footprints it computes once per
  search, so by default only padding objects are masked here (``mask=True`` recomputes the
  footprints of every scene on every call: ~0.1 s a scene on 2 CPU cores).
  """

  def prior_fn(scenes: PatchScene, poses: Array) -> Array:
    valid = None
    if mask:
      fp = validity_lib.footprints_batch(scenes, config.grid)
      valid = jax.vmap(lambda s, f, q: validity_lib.valid_actions(s, q, f, config.grid))(
          scenes, fp, poses)
    return batch_logits(params, bn, scenes, poses, None, config, valid)

  return prior_fn


# ================================================================================ training


class OfflineData(NamedTuple):
  """The cached transitions of a dataset split; frame f is the state s of transition f."""

  images: Array  # [F, N, H', W', 3 or 4] uint8 I_{-o_i} of frame f (``pool_scene``-d
  #                composites; 4: o_i's footprint as 0 / 255, ``IQLConfig.locate``)
  scene: Array  # [F, H', W', 3] uint8, the composite of every object (V's input)
  patches: Array  # [F, N, p, p, 4] uint8 RGBA bin-0 patches resized to p = patch_size
  objects: Array  # [F, N] bool, real (observed) objects of frame f
  valid: Array | None  # [F, N, Hg, Wg, R] bool validity.valid_actions of frame f, or None
  next_frame: Array  # [F] int32, the frame of s' (f itself when done)
  action: Array  # [F, 4] int32 (object, row, col, bin) recorded from f to s'
  reward: Array  # [F] float32, 1 when s' is the tidy frame
  done: Array  # [F] bool, s' is the tidy frame


class Batch(NamedTuple):
  images: Array  # [B, N, H', W', 3 or 4] uint8 I_{-o_i} of s
  patches: Array  # [B, N, p, p, 4] uint8
  objects: Array  # [B, N] bool
  scene: Array  # [B, H, W_, 3] uint8 image of s
  next_scene: Array  # [B, H, W_, 3] uint8 image of s'
  action: Array  # [B, 4] int32
  reward: Array  # [B] float32
  done: Array  # [B] bool


def init(key: Array, config: IQLConfig) -> IQLState:
  """Fresh networks and optimiser states; the target starts as a copy of the critic.
  Consumes ``key``."""
  k_actor, k_critic, k_value = jax.random.split(key, 3)
  opt = _optimizer(config)
  actor = init_map_network(k_actor, config)
  critic = init_map_network(k_critic, config)
  val = init_value_network(k_value, config)
  ts = lambda net: TrainState(net.params, net.bn, opt.init(net.params))
  return IQLState(actor=ts(actor), critic=ts(critic), target=critic, value=ts(val),
                  step=jnp.zeros([], jnp.int32))


def _optimizer(config: IQLConfig) -> optim.Optimizer:
  if config.schedule == "warmup_cosine":
    lr = optim.warmup_cosine(config.lr, config.warmup, max(config.steps, config.warmup + 1))
  else:
    lr = config.lr
  return optim.adamw(lr, weight_decay=config.weight_decay)


def batch_indices(seed: int, step: int, batch: int, size: int) -> np.ndarray:
  """[batch] int32 transitions of step ``step``, uniform with replacement; a function of
  (seed, step) only, so a resumed run draws what an uninterrupted one would."""
  return np.random.default_rng([seed, step]).integers(0, size, batch).astype(np.int32)


def gather_batch(data: OfflineData, idx: Array) -> Batch:
  """The transitions ``idx`` [B] of ``data`` (and the images of their successors)."""
  nxt = data.next_frame[idx]
  return Batch(images=data.images[idx], patches=data.patches[idx], objects=data.objects[idx],
               scene=data.scene[idx], next_scene=data.scene[nxt], action=data.action[idx],
               reward=data.reward[idx], done=data.done[idx])


def _at_action(maps: Array, action: Array) -> Array:
  """maps [B, Hg, Wg, R] of the moved object, action [B, 4] -> [B] values at (row, col, bin)."""
  b = jnp.arange(maps.shape[0])
  return maps[b, action[:, 1], action[:, 2], action[:, 3]]


def _moved(batch: Batch) -> tuple[Array, Array]:
  """The moved object's I_{-o} [B, H, W_, 3] and patch [B, p, p, 4]."""
  b = jnp.arange(batch.action.shape[0])
  o = batch.action[:, 0]
  return batch.images[b, o], batch.patches[b, o]


def critic_q(params: dict, bn: dict, batch: Batch, grid, patch_size: int, train: bool):
  """Q(s, a) at the recorded actions: the map of the moved object only. -> ([B], new bn)."""
  images, patches = _moved(batch)
  new_bn = dict(bn)
  feats, new_bn["patch"] = object_features(params, bn, patch_input(patches, patch_size), train)
  maps, new_bn["trunk"] = action_map(params, bn, images, feats, grid, train)
  return _at_action(maps, batch.action), new_bn


def _apply_grads(ts: TrainState, grads, new_bn, config: IQLConfig) -> TrainState:
  updates, opt = _optimizer(config).update(grads, ts.opt, ts.params)
  return TrainState(optim.apply_updates(ts.params, updates), new_bn, opt)


def update_v(state: IQLState, batch: Batch, q_target: Array, config: IQLConfig):
  """One step on L_V = E[L_2^tau(Q_hat(s, a) - V(s))] (eq. 5).

  Args:
    q_target: [B] Q_hat(s, a) of the target critic (``critic_q`` on ``state.target``).

  Returns:
    (new_state, metrics).
  """
  def loss_fn(params):
    v, new_bn = value(params, state.value.bn, batch.scene, True)
    return jnp.mean(losses.expectile_loss(q_target - v, config.tau)), (new_bn, v)

  (loss, (new_bn, v)), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.value.params)
  new = state._replace(value=_apply_grads(state.value, grads, new_bn, config))
  return new, {"v_loss": loss, "v": jnp.mean(v)}


def update_actor(state: IQLState, batch: Batch, advantage: Array, config: IQLConfig):
  """One step on L_pi = -E[min(exp(beta * (Q_hat - V)), 100) log pi(a|s)] (eq. 7).

  log pi normalises over every action of the real objects. Inference masks the actions
  the patch-shift dynamics refuse and renormalises, which keeps the ranking of the valid
  ones; training does not need that mask (nor its per-state footprint tables, the costliest
  part of caching a state), and keeps the demonstrations it would refuse (an object put
  *on* another: 12-16 % of the moves of our TTU data).

  Args:
    advantage: [B] Q_hat(s, a) - V(s).

  Returns:
    (new_state, metrics).
  """
  w = losses.awr_weights(advantage, 0.0, config.beta)
  b = jnp.arange(batch.action.shape[0])
  a = batch.action

  def loss_fn(params):
    maps, new_bn = all_object_maps(params, state.actor.bn, batch.images,
                                   patch_input(batch.patches, config.patch_size),
                                   config.grid, True)
    real = jnp.broadcast_to(batch.objects[:, :, None, None, None], maps.shape)
    logp = masked_log_softmax(maps, real)
    lp = logp[b, a[:, 0], a[:, 1], a[:, 2], a[:, 3]]
    return jnp.mean(losses.awr_loss(w, lp)), (new_bn, lp)

  (loss, (new_bn, lp)), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.actor.params)
  new = state._replace(actor=_apply_grads(state.actor, grads, new_bn, config))
  return new, {"actor_loss": loss, "log_prob": jnp.mean(lp), "awr_weight": jnp.mean(w),
               "advantage": jnp.mean(advantage)}


def update_q(state: IQLState, batch: Batch, target: Array, config: IQLConfig):
  """One step on L_Q = E[(r + gamma * V(s') - Q(s, a))^2] (eq. 6).

  Args:
    target: [B] ``losses.td_target`` with the new V(s').

  Returns:
    (new_state, metrics).
  """
  def loss_fn(params):
    q, new_bn = critic_q(params, state.critic.bn, batch, config.grid, config.patch_size, True)
    return jnp.mean(losses.q_loss(q, target)), (new_bn, q)

  (loss, (new_bn, q)), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.critic.params)
  new = state._replace(critic=_apply_grads(state.critic, grads, new_bn, config))
  return new, {"q_loss": loss, "q": jnp.mean(q)}


def _train_step(state: IQLState, data: OfflineData, idx: Array, config: IQLConfig):
  """Update V, pi, Q in IQL's order on the transitions ``idx`` [B], then the target critic.

  Targets use batch statistics, as the online networks do in training (running
  statistics are only for inference); they never update any BN state.
  """
  batch = gather_batch(data, idx)
  q_hat, _ = critic_q(state.target.params, state.target.bn, batch, config.grid,
                      config.patch_size, True)
  q_hat = jax.lax.stop_gradient(q_hat)
  state, m_v = update_v(state, batch, q_hat, config)
  v, _ = value(state.value.params, state.value.bn, batch.scene, True)
  v_next, _ = value(state.value.params, state.value.bn, batch.next_scene, True)
  state, m_pi = update_actor(state, batch, q_hat - v, config)
  y = losses.td_target(batch.reward, jax.lax.stop_gradient(v_next), config.gamma, batch.done)
  state, m_q = update_q(state, batch, y, config)
  online = Network(state.critic.params, state.critic.bn)
  state = state._replace(target=losses.polyak(state.target, online, config.target_rate),
                         step=state.step + 1)
  return state, {**m_v, **m_pi, **m_q}


train_step = jax.jit(_train_step, static_argnames="config")
train_step.__doc__ = _train_step.__doc__


# ==================================================================== data, fit, evaluation


def _frame_arrays(scenes: PatchScene, config: IQLConfig, validity: bool) -> dict:
  """The cached inputs of a batch of observed states (at their observed poses)."""
  to_u8 = lambda x: jnp.round(jnp.clip(x, 0.0, 1.0) * 255.0).astype(jnp.uint8)
  small = pool_scene(scenes, config.downsample)
  images = removed_images(small, scenes.poses, config.grid, locate=config.locate)
  full = jax.vmap(lambda s: dynamics.composite(s, s.poses, None, config.grid)[0])(small)
  p = scenes.patches[:, :, 0]
  size = config.patch_size
  if p.shape[2:4] != (size, size):
    p = jax.image.resize(p, (*p.shape[:2], size, size, 4), "linear")
  out = {"images": to_u8(images), "scene": to_u8(full),
         "patches": to_u8(p), "objects": scenes.valid}
  if validity:
    fp = validity_lib.footprints_batch(scenes, config.grid)
    out["valid"] = jax.vmap(lambda s, f: validity_lib.valid_actions(s, s.poses, f, config.grid))(
        scenes, fp)
  return out


_frame_arrays_batch = jax.jit(_frame_arrays, static_argnames=("config", "validity"))


def prepare_data(traj, config: IQLConfig, validity: bool = False, progress: bool = True,
                 chunk: int = 32) -> OfflineData:
  """Observe every state of a split once and cache what training needs (numpy arrays).

  Args:
    traj: ``tsjax.data.store.Trajectories`` (one split).
    config: grid, bins, patch size and pooling of the cache.
    validity: also cache ``validity.valid_actions`` of every state (for evaluation; ~0.1 s
      a state on 2 cores, training does not need it).
    progress: a tqdm bar over the states.
    chunk: states observed and composited per jitted call.

  Raises:
    PolicyError: the split is empty, or a recorded action is off the grid.
  """
  from tqdm import tqdm  # pylint: disable=import-outside-toplevel

  from tsjax.data import store  # pylint: disable=import-outside-toplevel

  tr = store.transitions(traj)
  e = tr["action"].shape[0]
  if e == 0:
    raise PolicyError("prepare_data: the split holds no transitions")
  n_max = traj.poses.shape[2]
  act = np.asarray(tr["action"], np.int32)
  hg, wg = config.grid
  bad = np.nonzero((act[:, 0] < 0) | (act[:, 0] >= n_max) | (act[:, 1] < 0) | (act[:, 1] >= hg)
                   | (act[:, 2] < 0) | (act[:, 2] >= wg) | (act[:, 3] < 0)
                   | (act[:, 3] >= config.num_bins))[0]
  if bad.size:
    raise PolicyError(f"prepare_data: transition {bad[0]} has action {act[bad[0]].tolist()} "
                      f"outside N={n_max}, grid {config.grid}, R={config.num_bins}")
  parts: dict = {}
  bar = tqdm(total=e, desc="policy data", unit="state", disable=not progress)
  for start in range(0, e, chunk):
    idx = np.arange(start, start + chunk) % e  # the last chunk wraps around: one shape
    keep = min(chunk, e - start)
    scenes = [perception.observe(tr["s_rgb"][i], tr["s_seg"][i], n_max, config.num_bins,
                                 grid=config.grid) for i in idx[:keep]]
    scenes += scenes[:1] * (chunk - keep)
    batch = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *scenes)
    for k, v in _frame_arrays_batch(batch, config, validity).items():
      parts.setdefault(k, []).append(np.asarray(v)[:keep])
    bar.update(keep)
  bar.close()
  arrays = {k: np.concatenate(v) for k, v in parts.items()}
  done = np.asarray(tr["done"], bool)
  frame = np.arange(e, dtype=np.int32)
  return OfflineData(images=arrays["images"], scene=arrays["scene"],
                     patches=arrays["patches"], objects=arrays["objects"],
                     valid=arrays.get("valid"),
                     next_frame=np.where(done, frame, frame + 1).astype(np.int32),
                     action=act, reward=np.asarray(tr["reward"], np.float32), done=done)


def config_from_dict(d: dict) -> IQLConfig:
  """An IQLConfig from ``dataclasses.asdict`` / JSON (lists back to tuples)."""
  names = {f.name for f in dataclasses.fields(IQLConfig)}
  unknown = sorted(set(d) - names)
  if unknown:
    raise PolicyError(f"IQLConfig: unknown key {unknown[0]!r}")
  return IQLConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def save_state(path: str, state: IQLState, config: IQLConfig) -> None:
  """Checkpoint the whole training state (atomic, ``tsjax.nn.checkpoint``)."""
  checkpoint.save(path, jax.device_get(state), dataclasses.asdict(config))


def load_state(path: str, config: IQLConfig) -> IQLState:
  """Resume: the state saved by ``save_state`` with this exact config (a field the saved
  config lacks, one added to ``IQLConfig`` since, counts as its default).

  Raises:
    checkpoint.CheckpointError: missing / corrupt file, or saved with another config.
  """
  like = jax.eval_shape(lambda: init(jax.random.PRNGKey(0), config))
  tree, saved = checkpoint.load(path, like=like)
  saved_config = config_from_dict(saved)
  for field in dataclasses.fields(IQLConfig):
    old, new = getattr(saved_config, field.name), getattr(config, field.name)
    if old != new:
      raise checkpoint.CheckpointError(f"checkpoint {path}: config differs at "
                                       f"{field.name!r}: saved {old!r}, expected {new!r}")
  return jax.tree_util.tree_map(jnp.asarray, tree)


def load_policy(path: str) -> tuple[Network, IQLConfig]:
  """The actor of a policy checkpoint (a file, or a run folder holding ``policy.ckpt``)."""
  if os.path.isdir(path):
    path = os.path.join(path, CHECKPOINT)
  config = config_from_dict(checkpoint.read_config(path))
  state = load_state(path, config)
  return Network(state.actor.params, state.actor.bn), config


def fit(config: IQLConfig, train: OfflineData, run_dir: str | None, key: Array,
        progress: bool = True) -> tuple[IQLState, dict]:
  """Train for ``config.steps`` steps (resuming from ``run_dir/policy.ckpt`` if present).

  Batches are ``batch_indices(config.seed, step, ...)``, so an interrupted and resumed run
  takes the same steps as an uninterrupted one. ``key`` initialises the networks.

  Returns:
    (state, last step's metrics as floats).

  Raises:
    PolicyError: a loss became NaN / infinite (the last checkpoint is kept).
  """
  from tqdm import tqdm  # pylint: disable=import-outside-toplevel

  state = init(key, config)
  path = os.path.join(run_dir, CHECKPOINT) if run_dir else None
  if path and os.path.exists(path):
    state = load_state(path, config)
  data = jax.device_put(train)
  metrics: dict = {}
  start = int(state.step)
  bar = tqdm(range(start, config.steps), desc="policy", unit="step", disable=not progress,
             initial=start, total=config.steps)
  for step in bar:
    idx = batch_indices(config.seed, step, config.batch, train.action.shape[0])
    state, m = train_step(state, data, jnp.asarray(idx), config)
    last = step + 1 == config.steps
    if step % 10 == 0 or last or (path and (step + 1) % config.checkpoint_every == 0):
      metrics = {k: float(v) for k, v in m.items()}
      if not all(math.isfinite(v) for v in metrics.values()):
        raise PolicyError(f"policy: loss is not finite at step {step} ({metrics}); "
                          "training stopped, the last checkpoint is kept")
      bar.set_postfix(v=f"{metrics['v_loss']:.3g}", q=f"{metrics['q_loss']:.3g}",
                      pi=f"{metrics['actor_loss']:.3g}")
    if path and ((step + 1) % config.checkpoint_every == 0 or last):
      os.makedirs(run_dir, exist_ok=True)
      save_state(path, state, config)
  bar.close()
  if path and config.steps == 0:
    os.makedirs(run_dir, exist_ok=True)
    save_state(path, state, config)
  return state, metrics


def placement_metrics(logp: Array, valid: Array, action: Array) -> dict:
  """Per-transition imitation hits of the recorded placement (object, cell) under a policy.

  A placement's probability is summed over rotation bins; it is valid when some bin is.

  Args:
    logp: [B, N, Hg, Wg, R] log pi (``masked_log_softmax``).
    valid: [B, N, Hg, Wg, R] bool.
    action: [B, 4] int32 recorded (object, row, col, bin).

  Returns:
    dict of [B] arrays: "top1", "top5" (the recorded placement is valid and ranks first /
    in the first five among the valid ones), "chance_top5" (min(1, 5 / valid placements):
    a uniform policy's top5), "object_top1" (the most probable object is the moved one),
    "chance_object_top1" (1 / objects with a valid placement), "demo_valid" (the recorded
    action itself is valid).
  """
  b = jnp.arange(action.shape[0])
  o, row, col, rot = action[:, 0], action[:, 1], action[:, 2], action[:, 3]
  cell_valid = jnp.any(valid, -1)  # [B, N, Hg, Wg]
  cell = jnp.where(cell_valid, jax.scipy.special.logsumexp(logp, -1), -jnp.inf)
  target = cell[b, o, row, col]
  rank = jnp.sum(cell.reshape(cell.shape[0], -1) > target[:, None], -1)  # strictly better
  ok = cell_valid[b, o, row, col]
  obj = jnp.where(jnp.any(cell_valid, (2, 3)),
                  jax.scipy.special.logsumexp(cell, (2, 3)), -jnp.inf)  # [B, N]
  placements = jnp.sum(cell_valid, (1, 2, 3))
  movable = jnp.sum(jnp.any(cell_valid, (2, 3)), -1)
  return {"top1": ok & (rank < 1), "top5": ok & (rank < 5),
          "chance_top5": jnp.minimum(5.0 / jnp.maximum(placements, 1), 1.0),
          "object_top1": jnp.argmax(obj, -1) == o,
          "chance_object_top1": 1.0 / jnp.maximum(movable, 1),
          "demo_valid": valid[b, o, row, col, rot]}


def _eval_chunk(params: dict, bn: dict, images, patches, valid, action, config: IQLConfig):
  maps, _ = all_object_maps(params, bn, images, patch_input(patches, config.patch_size),
                            config.grid, False)
  return placement_metrics(masked_log_softmax(maps, valid), valid, action)


_eval_chunk_jit = jax.jit(_eval_chunk, static_argnames="config")


def evaluate_policy(params: dict, bn: dict, data: OfflineData, config: IQLConfig) -> dict:
  """Imitation accuracy of the masked policy on held-out transitions (``data`` prepared with
  ``validity=True``).

  The policy's probability of a placement (object, cell) is summed over rotation bins;
  the recorded (object, cell) is ranked among every valid pair of the state.

  Returns:
    {"top1", "top5": fraction of transitions whose recorded (object, cell) is the best /
    among the 5 best; "chance_top5": the mean of min(1, 5 / number of valid pairs), what a
    uniform policy scores; "object_top1": the most probable object is the moved one, and
    "chance_object_top1" its uniform-policy value; "demo_valid": the recorded action itself
    is valid under the patch-shift dynamics; "transitions"}.
  """
  if data.valid is None:
    raise PolicyError("evaluate_policy: prepare the data with validity=True")
  e = data.action.shape[0]
  out: dict = {}
  for start in range(0, e, config.eval_batch):
    idx = np.arange(start, start + config.eval_batch) % e  # the last chunk wraps around
    keep = min(config.eval_batch, e - start)
    r = _eval_chunk_jit(params, bn, data.images[idx], data.patches[idx], data.valid[idx],
                        data.action[idx], config)
    for k, v in r.items():
      out.setdefault(k, []).append(np.asarray(v, np.float64)[:keep])
  metrics = {k: float(np.mean(np.concatenate(v))) for k, v in out.items()}
  metrics["transitions"] = int(e)
  return metrics


def train_policy(config: IQLConfig, data_dir: str, run_dir: str, key: Array | None = None,
                 progress: bool = True) -> dict:
  """Train the tidying policy on a TTU dataset and evaluate it on its val split.

  Checkpoints to ``run_dir/policy.ckpt`` (resumable: rerunning continues where it stopped).

  Args:
    config: the IQL config.
    data_dir: a dataset folder (``tsjax.data.ttu``).
    run_dir: where the checkpoint goes.
    key: PRNG key (default ``PRNGKey(config.seed)``). Consumed.
    progress: tqdm bars.

  Returns:
    {"top1", "top5", "chance_top5", "object_top1", "demo_valid", "seconds", "steps",
    "train_transitions", "val_transitions", "final_losses"}.
  """
  from tsjax.data import store  # pylint: disable=import-outside-toplevel

  t0 = time.perf_counter()
  key = jax.random.PRNGKey(config.seed) if key is None else key
  train = prepare_data(store.load(data_dir, "train"), config, progress=progress)
  val = prepare_data(store.load(data_dir, "val"), config, validity=True, progress=progress)
  t_data = time.perf_counter() - t0
  state, last = fit(config, train, run_dir, key, progress)
  metrics = evaluate_policy(state.actor.params, state.actor.bn, val, config)
  metrics["val_transitions"] = metrics.pop("transitions")
  metrics.update(train_transitions=int(train.action.shape[0]), steps=int(state.step),
                 final_losses=last, data_seconds=round(t_data, 1),
                 seconds=round(time.perf_counter() - t0, 1))
  return metrics
