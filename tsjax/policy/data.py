"""The policy's offline data: transitions (s_t, a_t, s_{t+1}, r_t) of the TTU trajectories.

Transitions come from ``store.transitions`` in the tidying direction, with the recorded action
(object, row, col, bin) and the sparse reward r_t (``sparse_reward``, paper eq. 4). Every
state of a split is observed once (``prepare_data``: ``perception.observe``, then the
I_{-o_i} images, the scene image and the patches cached as uint8 arrays), so a training step
only gathers (``gather_batch``) and runs networks. This is the policy's only module that
reads images through ``tsjax.perception``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from tsjax import dynamics, perception
from tsjax.data import store
from tsjax import validity as validity_lib  # ``validity`` names a flag here
from tsjax.config import IQLConfig, PolicyError
from tsjax.policy.prior import pool_scene, removed_images
from tsjax.types import Array, PatchScene


class OfflineData(NamedTuple):
  """The cached transitions of a dataset split; frame f is the state s of transition f."""

  images: Array  # [F, N, H', W', 3 or 4] uint8 I_{-o_i} of frame f (``pool_scene``-d
  #                composites; 4: o_i's footprint as 0 / 255, ``IQLConfig.locate``)
  scene: Array  # [F, H', W', 3] uint8, the composite of every object (V's input)
  patches: Array  # [F, N, p, p, 4] uint8 RGBA bin-0 patches resized to p = patch_size
  objects: Array  # [F, N] bool, real (observed) objects of frame f
  valid: Array | None  # [F, N, Hg, Wg, R] bool validity_lib.valid_actions of frame f, or None
  next_frame: Array  # [F] int32, the frame of s' (f itself when done)
  action: Array  # [F, 4] int32 (object, row, col, bin) recorded from f to s'
  reward: Array  # [F] float32 r_t, 1 when s' is the tidy frame (``sparse_reward``)
  done: Array  # [F] bool, s' is the tidy frame


class Batch(NamedTuple):
  """The transitions of one training step (``gather_batch``)."""

  images: Array  # [B, N, H', W', 3 or 4] uint8 I_{-o_i} of s
  patches: Array  # [B, N, p, p, 4] uint8
  objects: Array  # [B, N] bool
  scene: Array  # [B, H, W_, 3] uint8 image of s
  next_scene: Array  # [B, H, W_, 3] uint8 image of s'
  action: Array  # [B, 4] int32
  reward: Array  # [B] float32
  done: Array  # [B] bool


def sparse_reward(done: np.ndarray) -> np.ndarray:
  """r_t of the paper's eq. 4: 1 when the episode ends (s_{t+1} is the tidy frame s_T),
  else 0.

  Args:
    done: [E] bool, s_{t+1} of transition t is the last frame of its trajectory.

  Returns:
    [E] float32.
  """
  return np.asarray(done, bool).astype(np.float32)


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
    validity: also cache ``validity_lib.valid_actions`` of every state (for evaluation; ~0.1 s
      a state on 2 cores, training does not need it).
    progress: a tqdm bar over the states.
    chunk: states observed and composited per jitted call.

  Raises:
    PolicyError: the split is empty, or a recorded action is off the grid.
  """
  from tqdm import tqdm  # pylint: disable=import-outside-toplevel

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
                     action=act, reward=sparse_reward(done), done=done)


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
