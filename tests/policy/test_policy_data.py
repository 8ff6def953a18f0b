import dataclasses

import jax
import numpy as np
import pytest

from policy_cases import CFG, GRID, MAIN, SPLIT
from tsjax import dynamics, perception
from tsjax import validity
from tsjax.config import PolicyError
from tsjax.data import parts
from tsjax.policy import cache as cache_lib
from tsjax.policy import data as data_lib
from tsjax.policy import prior

_composite = jax.jit(data_lib.composite, static_argnames="config")


def _reference(scene, config):
  small = prior.pool_scene(scene, config.downsample)
  one = jax.tree_util.tree_map(lambda x: x[None], small)
  images = prior.removed_images(one, scene.poses[None], config.grid, locate=config.locate)[0]
  return images, dynamics.composite(small, scene.poses, None, config.grid)[0]


_reference_jit = jax.jit(_reference, static_argnames="config")


def _cached_images(rgb, seg, config):
  """What a cache of composited uint8 images holds for one observed state: I_{-o_i} of
  every object and the scene image, composited from the PatchScene pooled by
  ``pool_scene`` (the reference the compact scenes must reproduce)."""
  scene = perception.observe(rgb, seg, 3, config.num_bins, grid=config.grid)
  return (*_reference_jit(scene, config), scene)


def test_sparse_reward_is_one_at_the_end_of_an_episode_only():
  """r_t (eq. 4) of two trajectories of T = 4 frames: 1 on each one's last transition."""
  done = np.array([False, False, True, False, False, True])
  reward = data_lib.sparse_reward(done)
  assert reward.dtype == np.float32
  np.testing.assert_array_equal(reward, [0, 0, 1, 0, 0, 1])


@pytest.mark.parametrize("downsample,locate", [(1, True), (2, False)])
def test_batches_composited_on_the_device_equal_the_cached_images(dataset, tmp_path,
                                                                   downsample, locate):
  """The main part's compact scenes composite to the images a cache of composites held:
  bit for bit at downsample 1 (every stored value is a uint8 of the observation), and at
  downsample 2 within 0.5 / 255 of the float composite (the stored pooled RGB is rounded to
  uint8; alphas are exact), so within 1 / 255 of the cache's uint8 images."""
  data_dir, traj = dataset
  cfg = dataclasses.replace(CFG, downsample=downsample, locate=locate)
  data = cache_lib.prepare_data(data_dir, cfg, "main", str(tmp_path), judge_every=2,
                                progress=False, chunk=3)
  f = 2 * len(MAIN)  # (T - 1) transitions per trajectory
  assert data.action.shape == (f, 4)
  np.testing.assert_array_equal(data.action, traj.actions[MAIN].reshape(-1, 4))
  np.testing.assert_array_equal(data.done, [False, True, False, True])
  np.testing.assert_array_equal(data.reward, [0.0, 1.0, 0.0, 1.0])
  np.testing.assert_array_equal(data.next_frame, [1, 1, 3, 3])  # done frames point at self
  idx = np.array([0, 3, 2, 1])
  batch = _composite(jax.device_put(data_lib.gather(data, idx)), cfg)
  h, w = 48 // downsample, 64 // downsample
  assert batch.images.shape == (4, 3, h, w, 4 if locate else 3)
  for b, i in enumerate(idx):
    traj_i, t = MAIN[i // 2], i % 2  # T - 1 = 2 transitions a trajectory
    images, full, scene = _cached_images(traj.rgb[traj_i, t], traj.seg[traj_i, t], cfg)
    nxt = _cached_images(traj.rgb[traj_i, t + 1], traj.seg[traj_i, t + 1], cfg)[1]
    if t == 1:  # done: s' is s itself (its V(s') is never used)
      nxt = full
    got = [batch.images[b], batch.scene[b], batch.next_scene[b]]
    for g, want in zip(got, [images, full, nxt]):
      g, want = np.asarray(g), np.asarray(want)
      cached = np.round(np.clip(want, 0, 1) * 255).astype(np.uint8)
      if downsample == 1:
        np.testing.assert_array_equal(g, want)
        np.testing.assert_array_equal(np.round(g * 255).astype(np.uint8), cached)
      else:
        assert np.max(np.abs(g - want)) <= 0.5 / 255 + 1e-6
        assert np.max(np.abs(g - cached / 255.0)) <= 1 / 255 + 1e-6
        assert np.mean(np.abs(g - want)) > 0  # the bound is not an exact match in disguise
    np.testing.assert_array_equal(batch.objects[b], scene.valid)
    p = jax.image.resize(scene.patches[:, 0], (3, 16, 16, 4), "linear")
    np.testing.assert_array_equal(batch.patches[b], np.round(np.clip(p, 0, 1) * 255))


def test_the_val_part_keeps_valid_actions_and_the_policy_trains_on_main_only(dataset,
                                                                             tmp_path):
  data_dir, traj = dataset
  val = cache_lib.prepare_data(data_dir, CFG, "val", str(tmp_path), validity=True,
                               progress=False)
  np.testing.assert_array_equal(val.action, traj.actions[3])
  scene = perception.observe(traj.rgb[3, 1], traj.seg[3, 1], 3, 2, grid=GRID)
  np.testing.assert_array_equal(data_lib.valid_of(val, [1])[0],
                                validity.valid_actions(scene, scene.poses, grid=GRID))
  main = cache_lib.prepare_data(data_dir, CFG, "main", str(tmp_path), progress=False)
  with pytest.raises(PolicyError, match="validity"):
    data_lib.valid_of(main, [0])
  # The trajectories of "main" are the part the planner's scorers train on.
  mask = parts.part_mask(np.array(SPLIT), np.arange(4), "main", 2, np.zeros(4))
  np.testing.assert_array_equal(np.flatnonzero(mask), MAIN)
