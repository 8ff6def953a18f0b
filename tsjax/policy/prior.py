"""The policy as the search's prior: I_{-o} images, masked logits, the ``prior_fn``.

A state of a PatchScene is its poses; the actor (``network``) sees, for every object o_i,
the composite of the state with o_i hidden, I_{-o_i} (``removed_images``, on the PatchScene
pooled by ``IQLConfig.downsample``: ``pool_scene``), and o_i's patch. ``policy_logits`` gives
the logits of one state, ``batch_logits`` of a batch, ``make_prior_fn`` the batched
``prior_fn`` that ``tsjax.mcts`` samples its candidate actions from. Invalid actions have
the logit ``MASKED``; ``masked_log_softmax`` is log pi over the whole action space.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from tsjax import camera, dynamics, perception, planning_state
from tsjax import validity
from tsjax.config import IQLConfig, PolicyError
from tsjax.nn.preprocess import to_unit
from tsjax.policy.network import all_object_maps, object_features, patch_input
from tsjax.types import Array, PatchScene


MASKED = -1e30  # logit of an invalid action: probability exactly 0, no NaN if all are
CPU_IMAGES = 64  # images per network call at inference on CPU (see ``batch_logits``)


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


def pool(images: Array, factor: int) -> Array:
  """[..., H, W_, C] -> [..., H / factor, W_ / factor, C]: the mean of factor×factor blocks
  (a bilinear resize where ``factor`` does not divide the image).

  The mean is a sum of factor² strided slices: on CPU ~20× faster than a reshape-mean.
  uint8 images come out as float32 in [0, 1].
  """
  x = to_unit(images)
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


def encoder_patches(patches: Array, size: tuple[int, int]) -> Array:
  """Bin-0 patches [..., P, P, 4] at the side the encoder learned from, the default patch
  side of an image of ``size`` (``perception.default_patch_size``): centred zero padding
  (or cropping) by whole pixels, so a compact scene's tight patches (``planning_state.compact``)
  show the encoder its objects at the scale of its training data. An odd difference is
  left as it is."""
  ref = perception.default_patch_size(size)
  if (ref - patches.shape[-2]) % 2:
    return patches
  return planning_state.fit_side(patches, ref)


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
  size = scene.background.shape[:2]
  feats, _ = object_features(
      params, bn, patch_input(encoder_patches(scene.patches[:, 0], size), config.patch_size),
      False, config.dtype)
  return PolicyCache(feats, validity.footprints(scene, config.grid) if footprints else None)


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
  """[B, N, Hg, Wg, R] actor maps of B states in one network batch of B·N (eval-mode BN,
  computing in ``config.dtype``)."""
  images = removed_images(pool_scene(scenes, config.downsample), poses, config.grid,
                          locate=config.locate)
  size = scenes.background.shape[1:3]
  patches = patch_input(encoder_patches(scenes.patches[:, :, 0], size), config.patch_size)
  return all_object_maps(params, bn, images, patches, config.grid, False, features,
                         config.dtype)[0]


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
      None: ``CPU_IMAGES // N`` on CPU, where a narrow ResNet's throughput peaks at ~64 images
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
    valid = validity.valid_actions(scene, poses, cache.footprints, config.grid)[None]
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
      fp = validity.footprints_batch(scenes, config.grid)
      valid = jax.vmap(lambda s, f, q: validity.valid_actions(s, q, f, config.grid))(
          scenes, fp, poses)
    return batch_logits(params, bn, scenes, poses, None, config, valid)

  return prior_fn
