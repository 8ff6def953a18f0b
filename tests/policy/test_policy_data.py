import jax.numpy as jnp
import numpy as np
import pytest

from policy_cases import CFG, GRID, SIZE, fake_trajectories
from tsjax import dynamics, perception
from tsjax import validity
from tsjax.config import PolicyError
from tsjax.policy import data as data_lib
from tsjax.policy import prior


def test_sparse_reward_is_one_at_the_end_of_an_episode_only():
  """r_t (eq. 4) of two trajectories of T = 4 frames: 1 on each one's last transition."""
  done = np.array([False, False, True, False, False, True])
  reward = data_lib.sparse_reward(done)
  assert reward.dtype == np.float32
  np.testing.assert_array_equal(reward, [0, 0, 1, 0, 0, 1])


def test_prepare_data_caches_removed_images_and_transitions():
  traj = fake_trajectories()
  data = data_lib.prepare_data(traj, CFG, validity=True, progress=False, chunk=3)
  f = 4  # 2 trajectories x (T - 1) transitions
  h, w = SIZE[0] // 2, SIZE[1] // 2  # tiny pools by 2
  assert data.images.shape == (f, 3, h, w, 3) and data.images.dtype == np.uint8
  assert data.scene.shape == (f, h, w, 3)
  assert data.patches.shape == (f, 3, 16, 16, 4)
  assert data.valid.shape == (f, 3, *GRID, 2)
  np.testing.assert_array_equal(data.objects, [[True, True, False]] * f)
  np.testing.assert_array_equal(data.next_frame, [1, 1, 3, 3])  # done frames point at self
  np.testing.assert_array_equal(data.done, [False, True, False, True])
  np.testing.assert_array_equal(data.reward, [0.0, 1.0, 0.0, 1.0])
  np.testing.assert_array_equal(data.action, traj.actions.reshape(-1, 4))
  # Frame 2 (trajectory 1, t = 0): I_{-o_0} is the composite of the pooled scene with
  # object 0 hidden, and close to the full-size composite pooled.
  scene = perception.observe(traj.rgb[1, 0], traj.seg[1, 0], 3, 2, grid=GRID)
  hidden = np.asarray([False, True, True])
  ref = dynamics.composite(prior.pool_scene(scene, 2), scene.poses, hidden, GRID)[0]
  np.testing.assert_allclose(data.images[2, 0] / 255.0, ref, atol=0.5 / 255 + 1e-6)
  full = prior.pool(dynamics.composite(scene, scene.poses, hidden, GRID)[0], 2)
  assert float(jnp.mean(jnp.abs(full - ref))) < 0.02
  np.testing.assert_allclose(data.scene[2] / 255.0, dynamics.composite(
      prior.pool_scene(scene, 2), scene.poses, None, GRID)[0], atol=0.5 / 255 + 1e-6)
  ref_valid = validity.valid_actions(scene, scene.poses, grid=GRID)
  np.testing.assert_array_equal(data.valid[2], ref_valid)
  # A bad action is refused with the transition named.
  bad = traj._replace(actions=traj.actions.copy())
  bad.actions[0, 1, 1] = GRID[0]
  with pytest.raises(PolicyError, match="transition 1"):
    data_lib.prepare_data(bad, CFG, progress=False)
