"""The policy's offline data: transitions (s_t, a_t, s_{t+1}, r_t) of the TTU trajectories.

Transitions come from ``store.transitions`` in the tidying direction, with the recorded action
(object, row, col, bin) and the sparse reward r_t (``sparse_reward``, paper eq. 4). Every
state of a part of a dataset (``tsjax.data.parts``) is kept as a *compact scene*
(``tsjax.policy.cache`` prepares them once per dataset, ``tsjax.policy.preparation`` observes
them): the background pooled by ``IQLConfig.downsample`` (uint8), each real object's
observed RGBA patch pooled and cut to the bounding box of its footprint (uint8), where that
crop goes in the pooled image, and the object's bin-0 patch at the encoder's size.

This module holds the pytrees (``OfflineData``, memory-mapped ``Shard`` s, the dense
``Scenes`` and ``SceneBatch`` of one batch, the composited ``Batch``), ``gather``, which
copies the compact scenes of one batch out of the shards (dense: every crop in a buffer of
``OfflineData.side``), so host memory does not grow with the dataset and the device holds
one batch, and ``composite``, which makes the images the networks see, I_{-o_i} of every
object and the scene images of s and s', from them inside the jitted step (with
``prior.removed_images``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import dynamics
from tsjax.config import IQLConfig, PolicyError
from tsjax.policy.prior import removed_images
from tsjax.types import AS_OBSERVED, Array, PatchScene


class Scenes(NamedTuple):
  """Compact scenes of B observed states (every object ``AS_OBSERVED``), dense: what
  compositing their images needs (``scenes_of``)."""

  background: Array  # [B, H', W', 3] uint8 the table without objects, pooled by f
  observed: Array  # [B, N, S, S, 4] uint8 RGBA of each object's pooled observed patch:
  #                  RGB premultiplied by the mask, alpha k / f^2 as round(255 k / f^2)
  origin: Array  # [B, N, 2] int32 top-left pixel of ``observed`` in the pooled image
  objects: Array  # [B, N] bool, real (observed) objects


class SceneBatch(NamedTuple):
  """The transitions of one training step as ``gather`` copies them out (host or device)."""

  scenes: Scenes  # [B] the states s
  next_scenes: Scenes  # [B] the states s'
  patches: Array  # [B, N, p, p, 4] uint8 RGBA bin-0 patches resized to p = patch_size
  action: Array  # [B, 4] int32 (object, row, col, bin) recorded from s to s'
  reward: Array  # [B] float32
  done: Array  # [B] bool


class Batch(NamedTuple):
  """The transitions of one training step with their images (``composite``)."""

  images: Array  # [B, N, H', W', 3 or 4] float32 I_{-o_i} of s (4: o_i's footprint)
  patches: Array  # [B, N, p, p, 4] uint8
  objects: Array  # [B, N] bool
  scene: Array  # [B, H', W', 3] float32 image of s
  next_scene: Array  # [B, H', W', 3] float32 image of s'
  action: Array  # [B, 4] int32
  reward: Array  # [B] float32
  done: Array  # [B] bool


class Shard(NamedTuple):
  """One prepared cache shard (f states, o real objects), arrays memory-mapped
  (``tsjax.policy.cache.load_data``)."""

  background: np.ndarray  # [f, H', W', 3] uint8
  rows: np.ndarray  # [f, N] int32 slot n's row in the object arrays, -1 for padding
  valid: np.ndarray | None  # [f, N, Hg, Wg, R] bool validity.valid_actions, or None
  patches: np.ndarray  # [o, p, p, 4] uint8 encoder patches
  crop_at: np.ndarray  # [o] int64 offset of the object's crop in ``pixels``
  crop_size: np.ndarray  # [o, 2] int32 (rows, cols) of the crop
  crop_origin: np.ndarray  # [o, 2] int32 top-left pixel of the crop in the pooled image
  pixels: np.ndarray  # [x] uint8 the crops' RGBA pixels, row-major, one after another


class OfflineData(NamedTuple):
  """The transitions of one part of a dataset; state f is the state s of transition f."""

  shards: tuple  # Shard, one per non-empty cache shard, in the dataset's shard order
  start: np.ndarray  # [K + 1] int64 first transition of each shard (the last: F)
  side: int  # S, side of the dense buffers ``gather`` puts each crop in
  next_frame: np.ndarray  # [F] int32 the transition of s' (f itself when done)
  action: np.ndarray  # [F, 4] int32 (object, row, col, bin) recorded from f to s'
  reward: np.ndarray  # [F] float32 r_t, 1 when s' is the tidy frame (``sparse_reward``)
  done: np.ndarray  # [F] bool, s' is the tidy frame


def sparse_reward(done: np.ndarray) -> np.ndarray:
  """r_t of the paper's eq. 4: 1 when the episode ends (s_{t+1} is the tidy frame s_T),
  else 0.

  Args:
    done: [E] bool, s_{t+1} of transition t is the last frame of its trajectory.

  Returns:
    [E] float32.
  """
  return np.asarray(done, bool).astype(np.float32)


# ----------------------------------------------------------------- compositing (device)


def decode_scenes(scenes: Scenes, factor: int) -> PatchScene:
  """Compact scenes -> a batched PatchScene of float images, every object ``AS_OBSERVED``
  (its observed patch at its origin; one rotation bin, unused).

  Colours are k / 255 through ``dynamics.to_unit`` (numpy's float32 division, as
  ``perception.observe`` makes the patches and the background); alpha snaps back to the
  multiple of 1 / f^2 it was stored from (exact while f^2 < 255), so footprints (alpha >
  ``dynamics.ALPHA_ON``) are those of the pooled observation.
  """
  f2 = float(factor * factor)
  x = scenes.observed
  alpha = jnp.round(x[..., 3:].astype(jnp.float32) * (f2 / 255.0)) * (1.0 / f2)
  observed = jnp.concatenate([dynamics.to_unit(x[..., :3]), alpha], -1)
  b, n = scenes.objects.shape
  poses = jnp.zeros((b, n, 3), jnp.int32).at[..., 2].set(AS_OBSERVED)
  return PatchScene(background=dynamics.to_unit(scenes.background),
                    patches=observed[:, :, None], valid=scenes.objects, poses=poses,
                    observed=observed, origin=scenes.origin)


def scene_images(scenes: PatchScene, grid: tuple[int, int]) -> Array:
  """[B, H', W', 3] float32: the composite of every object of each state (V's input)."""
  lay = jax.vmap(dynamics.layers)(scenes)
  return dynamics.paint_batch(lay, scenes.poses[:, None], grid)[0][:, 0]


def composite(batch: SceneBatch, config: IQLConfig) -> Batch:
  """The images of a batch of transitions, from their compact scenes (jit it; config
  static): I_{-o_i} of s for every object (``prior.removed_images``, with o_i's footprint
  as a 4th channel under ``IQLConfig.locate``) and the scene images of s and s'.

  They equal the images of ``perception.observe``'s PatchScene pooled by ``pool_scene`` and
  composited: exactly for ``downsample`` 1 (every stored value is a uint8 of the
  observation), and within 0.5 / 255 per channel otherwise (the pooled RGB of the
  background and the patches is stored rounded to uint8; a composite is a convex
  combination of them, and alphas are exact).
  """
  s = decode_scenes(batch.scenes, config.downsample)
  s2 = decode_scenes(batch.next_scenes, config.downsample)
  images = removed_images(s, s.poses, config.grid, locate=config.locate)
  return Batch(images=images, patches=batch.patches, objects=batch.scenes.objects,
               scene=scene_images(s, config.grid), next_scene=scene_images(s2, config.grid),
               action=batch.action, reward=batch.reward, done=batch.done)


# ------------------------------------------------------------------ gathering (host)


def _locate(data: OfflineData, f: int) -> tuple[Shard, int]:
  k = int(np.searchsorted(data.start, f, side="right")) - 1
  return data.shards[k], f - int(data.start[k])


def scenes_of(data: OfflineData, idx: np.ndarray) -> tuple[Scenes, np.ndarray]:
  """The dense compact scenes of transitions ``idx`` [B] and their encoder patches
  [B, N, p, p, 4] (numpy, copied out of the memory-mapped shards).

  A crop of c rows whose top row is y goes in its S-row buffer at row y - T, with the
  buffer's top row T = min(y, H' - S): a pooled crop starts no higher than row -1 and ends
  inside the image, so the buffer lies in rows [-1, H'), which ``dynamics.paint``'s canvas
  holds; likewise for columns.
  """
  idx = np.asarray(idx)
  sh0 = data.shards[0]
  h, w = sh0.background.shape[1:3]
  n, s = sh0.rows.shape[1], data.side
  p = sh0.patches.shape[1:]
  bg = np.zeros((idx.size, h, w, 3), np.uint8)
  observed = np.zeros((idx.size, n, s, s, 4), np.uint8)
  origin = np.zeros((idx.size, n, 2), np.int32)
  objects = np.zeros((idx.size, n), bool)
  patches = np.zeros((idx.size, n) + p, np.uint8)
  for b, f in enumerate(idx):
    sh, j = _locate(data, int(f))
    bg[b] = sh.background[j]
    for slot, r in enumerate(sh.rows[j]):
      if r < 0:
        continue
      (ch, cw), (y, x) = sh.crop_size[r], sh.crop_origin[r]
      at = int(sh.crop_at[r])
      top, left = min(int(y), h - s), min(int(x), w - s)
      observed[b, slot, y - top:y - top + ch, x - left:x - left + cw] = (
          sh.pixels[at:at + ch * cw * 4].reshape(ch, cw, 4))
      origin[b, slot] = (top, left)
      objects[b, slot] = True
      patches[b, slot] = sh.patches[r]
  return Scenes(bg, observed, origin, objects), patches


def gather(data: OfflineData, idx: np.ndarray) -> SceneBatch:
  """The transitions ``idx`` [B] of ``data`` and the compact scenes of their successors."""
  idx = np.asarray(idx)
  scenes, patches = scenes_of(data, idx)
  next_scenes, _ = scenes_of(data, data.next_frame[idx])
  return SceneBatch(scenes=scenes, next_scenes=next_scenes, patches=patches,
                    action=data.action[idx], reward=data.reward[idx], done=data.done[idx])


def valid_of(data: OfflineData, idx: np.ndarray) -> np.ndarray:
  """[B, N, Hg, Wg, R] bool valid actions of transitions ``idx`` (prepared with validity).

  Raises:
    PolicyError: the data was prepared without validity.
  """
  if data.shards[0].valid is None:
    raise PolicyError("the policy data was prepared without validity (validity=True)")
  out = []
  for f in np.asarray(idx):
    sh, j = _locate(data, int(f))
    out.append(np.asarray(sh.valid[j]))
  return np.stack(out)


def batch_indices(seed: int, step: int, batch: int, size: int) -> np.ndarray:
  """[batch] int32 transitions of step ``step``, uniform with replacement; a function of
  (seed, step) only, so a resumed run draws what an uninterrupted one would."""
  return np.random.default_rng([seed, step]).integers(0, size, batch).astype(np.int32)


def nbytes(data: OfflineData) -> int:
  """Bytes of the prepared arrays of ``data`` (on disk, memory-mapped)."""
  shards = sum(a.nbytes for sh in data.shards for a in sh if a is not None)
  return shards + sum(a.nbytes for a in (data.next_frame, data.action, data.reward,
                                         data.done))

